"""The ``[time]`` table of a case file: the case is then a flow in time of its mesh cell
(:func:`~granular_fluidity.flows.transient.transient_mesh_cell`, the ``"dynamic2014"`` form).

Every value is SI (s)::

    [time]
    t_end = 0.05                # end time (s), required
    until_steady = false        # stop at a steady state (then solve the steady problem)
    save_every = 0.01           # save the state every 0.01 s (or save_times = [0.01, 0.02];
                                #   neither: every accepted step)
    start = "rest"              # or "steady": from the steady flow of the case (a stopping,
                                #   a step in the rate)
    u_tol = 1e-4                # any field of TimeOptions: u_tol, s_tol, first_step,
    max_step = 0.01             #   max_step, min_step, max_growth, max_rejections, max_steps,
                                #   newton_max_iter, seed_fluidity, steady_tol

    [time.drive]                # the factor on the boundary rates, piecewise linear in time
    all = [[0.0, 1.0], [0.01, 0.0]]   # [t, factor] pairs, t increasing: every rate ...
    # floor_moving = [[0.0, 0.0], [0.005, 1.0]]   # ... or one table per rough or plate tag
                                #   (the others keep their rates)

Before the first time of a table and after its last the factor is that of the first and the
last pair (:class:`PiecewiseLinear`, :func:`numpy.interp`). A TOML table cannot hold a
Python function; these tables are the drives of
:func:`~granular_fluidity.solve.transient.integrate`.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Collection, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..solve.transient import TIME_FORM, TimeOptions
from .case_tables import (
    check_keys,
    dataclass_from,
    non_default,
    table_error,
    table_number,
    table_of,
    toml_text,
)

__all__ = ["TIME_KEYS", "TIME_STARTS", "CaseTime", "PiecewiseLinear", "time_of"]

#: What a flow in time of a case starts from.
TIME_STARTS = ("rest", "steady")

_OWN_KEYS = ("t_end", "until_steady", "save_every", "save_times", "start", "drive")
#: The keys of ``[time]``: its own and the fields of TimeOptions.
TIME_KEYS = (*_OWN_KEYS, *(f.name for f in dataclasses.fields(TimeOptions)))


class PiecewiseLinear:
    """The piecewise-linear function through the pairs ``(t_i, f_i)`` (t in s, increasing),
    constant before the first and after the last.

    Parameters
    ----------
    points : sequence of (float, float)
        The ``(t, factor)`` pairs.
    """

    def __init__(self, points: Collection[tuple[float, float]]) -> None:
        arr = np.asarray(points, dtype=float).reshape(-1, 2)
        self.t, self.f = arr[:, 0].copy(), arr[:, 1].copy()

    def __call__(self, t: float) -> float:
        """The factor at time t (s)."""
        return float(np.interp(t, self.t, self.f))

    def __repr__(self) -> str:
        return f"PiecewiseLinear({[[float(a), float(b)] for a, b in zip(self.t, self.f)]})"


@dataclass(frozen=True)
class CaseTime:
    """The checked ``[time]`` table (see the module docstring).

    Attributes
    ----------
    t_end : float
        End time, s.
    until_steady : bool
        Stop at a steady state.
    save_times : tuple of float or None
        The times (s) at which states are saved; None: every accepted step.
    start : str
        ``"rest"`` or ``"steady"``.
    options : TimeOptions
        The integrator's options.
    drive : dict
        ``{"all" or tag: ((t, factor), ...)}``; empty: the cell's own rates.
    """

    t_end: float
    until_steady: bool = False
    save_times: tuple[float, ...] | None = None
    start: str = "rest"
    options: TimeOptions = field(default_factory=TimeOptions)
    drive: dict = field(default_factory=dict)

    def drive_argument(self) -> Any:
        """The ``drive`` of :func:`~granular_fluidity.solve.transient.integrate`: None, one
        :class:`PiecewiseLinear` for ``all``, or one per tag."""
        if not self.drive:
            return None
        if "all" in self.drive:
            return PiecewiseLinear(self.drive["all"])
        return {tag: PiecewiseLinear(pts) for tag, pts in self.drive.items()}

    def normalized(self) -> dict[str, Any]:
        """The table in canonical JSON form (the options that differ from their defaults)."""
        out: dict[str, Any] = {"t_end": self.t_end, "until_steady": self.until_steady}
        if self.save_times is not None:
            out["save_times"] = list(self.save_times)
        out["start"] = self.start
        out.update(non_default(self.options))
        if self.drive:
            out["drive"] = {k: [list(p) for p in v] for k, v in self.drive.items()}
        return out


def _drive_table(name: str, value: object) -> tuple[tuple[float, float], ...]:
    """The ``(t, factor)`` pairs of ``[time.drive] name``, checked."""
    want = "a list of [t, factor] pairs (t in s, increasing)"
    if not isinstance(value, list) or not value:
        raise table_error("time.drive", name, f"must be {want}, got {toml_text(value)}")
    pts = []
    for p in value:
        if not isinstance(p, list) or len(p) != 2:
            raise table_error("time.drive", name, f"must be {want}, got {toml_text(value)}")
        pts.append((table_number("time.drive", name, p[0]), table_number("time.drive", name, p[1])))
    ts = [t for t, _ in pts]
    if any(b <= a for a, b in itertools.pairwise(ts)):
        raise table_error("time.drive", name, f"the times must increase, got {toml_text(ts)}")
    return tuple(pts)


def _save_times(table: Mapping[str, Any], t_end: float) -> tuple[float, ...] | None:
    if "save_every" in table and "save_times" in table:
        raise table_error("time", "save_every", "give save_every or save_times, not both")
    if "save_every" in table:
        dt = table_number("time", "save_every", table["save_every"])
        if dt <= 0:
            raise table_error("time", "save_every", f"must be > 0 (s), got {toml_text(dt)}")
        n = int(t_end / dt * (1 + 1e-12))
        times = [k * dt for k in range(1, n + 1)]
        if not times or times[-1] < t_end * (1 - 1e-12):
            times.append(t_end)
        return tuple(min(t, t_end) for t in times)
    if "save_times" in table:
        raw = table["save_times"]
        if not isinstance(raw, list) or not raw:
            raise table_error(
                "time", "save_times", f"must be a list of times (s), got {toml_text(raw)}"
            )
        ts = [table_number("time", "save_times", v) for v in raw]
        if ts[0] <= 0 or ts[-1] > t_end or any(b <= a for a, b in itertools.pairwise(ts)):
            raise table_error(
                "time",
                "save_times",
                f"must increase strictly within (0, {t_end!r}] s (t_end), got {toml_text(raw)}",
            )
        return tuple(ts)
    return None


def time_of(
    data: Mapping[str, Any], form: str, moving: Collection[str] | None = None
) -> CaseTime | None:
    """The checked ``[time]`` table of the case tables ``data`` (None without one).

    Parameters
    ----------
    data : dict
        The case's tables.
    form : str
        The case's fluidity form (``[solve] form``): a flow in time needs ``"dynamic2014"``.
    moving : collection of str, optional
        The rough and plate tags of the cell, which ``[time.drive]`` may name; None: not
        checked (the cell is not built yet).

    Raises
    ------
    InputError
        Naming ``[time]`` or ``[time.drive]`` and the key.
    """
    if "time" not in data:
        return None
    table = table_of(data, "time")
    check_keys("time", table, TIME_KEYS)
    if form != TIME_FORM:
        raise table_error(
            "solve",
            "form",
            f'a flow in time ([time]) needs form = "{TIME_FORM}", got {toml_text(form)}',
        )
    if "t_end" not in table:
        raise table_error("time", "t_end", "the end time t_end (s) is required")
    t_end = table_number("time", "t_end", table["t_end"])
    if t_end <= 0:
        raise table_error("time", "t_end", f"must be > 0 (s), got {toml_text(t_end)}")
    until = table.get("until_steady", False)
    if not isinstance(until, bool):
        raise table_error("time", "until_steady", f"must be true or false, got {toml_text(until)}")
    start = table.get("start", "rest")
    if start not in TIME_STARTS:
        raise table_error("time", "start", f'must be "rest" or "steady", got {toml_text(start)}')
    opts = {k: v for k, v in table.items() if k not in _OWN_KEYS}
    options = dataclass_from("time", opts, TimeOptions)
    drive_raw = table_of(table, "drive")
    if "all" in drive_raw and len(drive_raw) > 1:
        raise table_error("time.drive", "all", "give all or tables per tag, not both")
    if moving is not None:
        check_keys("time.drive", drive_raw, ["all", *moving])
    drive = {k: _drive_table(k, v) for k, v in drive_raw.items()}
    return CaseTime(t_end, until, _save_times(table, t_end), start, options, drive)
