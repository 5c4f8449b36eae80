"""The saved trajectory of a flow in time: the save times, and the states of an accepted step
saved at those times, from the quadratic through the last three states (BDF2's own
interpolant)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .._validate import InputError
from ..fem.forms import Discretization
from .drive import BoundaryDrive

__all__ = ["check_save_times", "combine_states", "lagrange_weights", "save_step"]

State = tuple[np.ndarray, np.ndarray]


def check_save_times(save_times: Sequence[float] | None, t_end: float) -> np.ndarray | None:
    """``save_times`` (s) as an array, checked: finite, strictly increasing in
    ``(0, t_end]``; None stays None (every accepted step is saved)."""
    if save_times is None:
        return None
    ts = np.asarray(save_times, dtype=float)
    if ts.ndim != 1 or ts.size == 0 or not np.all(np.isfinite(ts)):
        raise InputError("save_times must be a non-empty sequence of finite times (s)")
    if np.any(ts <= 0) or np.any(ts > t_end) or np.any(np.diff(ts) <= 0):
        raise InputError(f"save_times must increase strictly within (0, {t_end!r}] s (t_end)")
    return ts


def lagrange_weights(ts: Sequence[float], t: float) -> list[float]:
    """The weights of the polynomial through the times ``ts`` evaluated at ``t``."""
    out = []
    for i, ti in enumerate(ts):
        w = 1.0
        for j, tj in enumerate(ts):
            if j != i:
                w *= (t - tj) / (ti - tj)
        out.append(w)
    return out


def combine_states(weights: Sequence[float], states: Sequence[State]) -> State:
    """The combination ``sum w_i x_i`` of the states ``(u, s)`` with ``weights``."""
    u = sum(w * x[0] for w, x in zip(weights, states))
    s = sum(w * x[1] for w, x in zip(weights, states))
    return np.asarray(u), np.asarray(s)


def save_step(
    saves: np.ndarray | None,
    saved_t: list[float],
    saved: list[State],
    hist: list[tuple[float, State]],
    t_from: float,
    drive: BoundaryDrive,
    disc: Discretization,
) -> None:
    """Save the states of the accepted step from ``t_from`` to ``hist[-1]``: that state
    itself, or the ones at the requested times in ``(t_from, hist[-1]]``, from the quadratic
    through the three states of ``hist`` (times in s), the boundary values from ``drive``.
    Appends to ``saved_t`` and ``saved``."""
    t_to = hist[-1][0]
    if saves is None:
        if hist[0][0] == 0.0 and len(saved_t) == 1:  # the first step: its half step too
            saved_t.append(hist[1][0])
            saved.append(hist[1][1])
        saved_t.append(t_to)
        saved.append(hist[-1][1])
        return
    ts = [t for t, _ in hist]
    for tau in saves[(saves > t_from) & (saves <= t_to * (1.0 + 1e-12))]:
        u, s = combine_states(lagrange_weights(ts, float(tau)), [x for _, x in hist])
        u = u.copy()
        u[disc.dirichlet] = drive.values(float(tau))
        saved_t.append(float(tau))
        saved.append((u, s))
