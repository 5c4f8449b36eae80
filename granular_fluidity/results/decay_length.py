"""Exponential decay lengths of a velocity profile (:func:`fit_decay_length`).

Away from a moving wall the nonlocal model gives a velocity that decays exponentially with a
length of a few grain diameters. :func:`fit_decay_length` fits ``ln v = a - x / lambda`` by
least squares over the nodes where the normalized velocity lies in a window, by default
``1e-3 <= v <= 0.5``: above 0.5 the profile is still bending (the band next to the wall, where
mu is near or above mu_s, is not exponential), below 1e-3 the fixed opposite boundary (which
forces v = 0) and the fluidity floor of :class:`~granular_fluidity.model.guards.Guards` start to
show. The result is in grain diameters.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .._validate import check_range

__all__ = ["check_window", "fit_decay_length"]


def check_window(window: Any, name: str = "fit_window") -> tuple[float, float]:
    """A velocity window ``(lo, hi)`` with ``0 < lo < hi``, checked under ``name``."""
    try:
        if isinstance(window, (str, bytes)):  # a pair of characters or bytes is no window
            raise TypeError
        lo, hi = window
    except (TypeError, ValueError):
        raise TypeError(
            f"{name} must be a pair (lo, hi) of normalized velocities, got {window!r}"
        ) from None
    lo = check_range(f"{name}[0]", lo, 0.0, None, lo_open=True)
    hi = check_range(f"{name}[1]", hi, lo, None, lo_open=True)
    return lo, hi


def fit_decay_length(
    x: np.ndarray, v: np.ndarray, window: tuple[float, float] = (1e-3, 0.5)
) -> float:
    """Least-squares fit of ``ln v = a - x / lambda`` over the points with ``window[0] <= v <=
    window[1]``; returns ``lambda`` in the units of ``x`` (here grain diameters).

    Returns ``nan`` when fewer than 3 points fall in the window.
    """
    lo, hi = check_window(window, "window")
    x = np.asarray(x, dtype=float)
    v = np.asarray(v, dtype=float)
    m = (v >= lo) & (v <= hi)
    if np.count_nonzero(m) < 3:
        return float("nan")
    slope = np.polyfit(x[m], np.log(v[m]), 1)[0]
    return float(-1.0 / slope) if slope < 0 else float("inf")
