"""Flows in time: the torque (or force) on each moving boundary against time
(:func:`plot_torque_history`), and the surface flow, or the velocity profile of the column,
at a selection of saved times coloured by time (:func:`plot_profiles_in_time`). Both take a
:class:`~granular_fluidity.results.transient.TransientSolution`."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.cm import ScalarMappable
from matplotlib.colors import LogNorm, Normalize
from matplotlib.figure import Figure, SubFigure

from .._validate import InputError, check_int
from ..results.transient import TransientSolution
from .axes import MM, colorbar_beside, fig_ax

__all__ = ["plot_profiles_in_time", "plot_torque_history"]

_QUANTITY = {"Nm": "torque", "N_per_m": "force per unit length", "Pa": "shear stress"}


def _positive_times(tr: TransientSolution) -> np.ndarray:
    """The indices of the saved times after the start (a log time axis has no t = 0)."""
    return np.flatnonzero(tr.t > 0)


def plot_torque_history(
    tr: TransientSolution,
    *,
    ax: Axes | None = None,
    boundaries: Sequence[str] | None = None,
    inertia: bool = True,
    log_time: bool = True,
    log_torque: bool | None = None,
) -> Figure | SubFigure:
    """The torque (N m), force per unit length (N/m) or shear stress (Pa, the column) that
    each boundary exerts on the material against time (s), one line per boundary.

    Parameters
    ----------
    tr : TransientSolution
        The flow in time.
    ax : Axes, optional
        Draw into this axes (default: a new figure).
    boundaries : sequence of str, optional
        The boundaries' names (:meth:`TransientSolution.boundary_torques
        <granular_fluidity.results.transient.TransientSolution.boundary_torques>`); default
        the moving ones (a nonzero prescribed rate).
    inertia : bool
        With the inertia of the material next to the wall (default), or the stress alone.
    log_time : bool
        A logarithmic time axis (default; the start-up spans decades), without t = 0.
    log_torque : bool or None
        A logarithmic torque axis; None (default): when every value drawn is positive and
        they span more than two decades (a start from rest at the seed fluidity begins with
        a torque decades above the flow's).

    Returns
    -------
    Figure or SubFigure
        The figure drawn on: one line per boundary.
    """
    T = tr.boundary_torques(inertia)
    if boundaries is None:
        names = [n for n, (_, _, val) in tr.disc.boundaries.items() if val != 0.0]
    else:
        names = list(boundaries)
        unknown = [n for n in names if n not in T]
        if unknown:
            raise InputError(f"boundaries must be names of {sorted(T)}, got {unknown}")
    sc = tr.scales
    fig, ax = fig_ax(ax, (5.0, 4.0))
    k = _positive_times(tr) if log_time else np.arange(len(tr.t))
    drawn = [T[name][k] for name in names]
    for name, val in zip(names, drawn):
        ax.plot(tr.t[k], val, "-", lw=1.2, label=name)
    if log_time:
        ax.set_xscale("log")
    if log_torque is None:
        vals = np.concatenate(drawn) if drawn else np.zeros(0)
        log_torque = bool(vals.size and np.all(vals > 0) and vals.max() > 100 * vals.min())
    if log_torque:
        ax.set_yscale("log")
    ax.set_xlabel("t (s)")
    what = _QUANTITY[sc.key]
    ax.set_ylabel(f"{what} ({sc.force_unit})")
    ax.set_title(f"{what} on the boundaries" + ("" if inertia else " (stress alone)"))
    if names:
        ax.legend(fontsize="small")
    return fig


def _chosen(tr: TransientSolution, times: Sequence[float] | None, count: int) -> np.ndarray:
    """The indices of the saved times nearest to ``times`` (s), or of ``count`` times
    spaced evenly in log time from the first saved time after the start to the last."""
    t = tr.t
    if times is None:
        pos = _positive_times(tr)
        if pos.size == 0:
            return np.arange(len(t))
        want = np.geomspace(t[pos[0]], t[-1], count)
    else:
        want = np.asarray(times, dtype=float).ravel()
        if want.size == 0 or not np.all(np.isfinite(want)):
            raise InputError("times must be a non-empty sequence of finite times (s)")
    idx = np.abs(t[None, :] - want[:, None]).argmin(axis=1)
    return np.unique(idx)


def plot_profiles_in_time(
    tr: TransientSolution,
    *,
    times: Sequence[float] | None = None,
    count: int = 6,
    ax: Axes | None = None,
    cmap: str = "viridis",
) -> Figure | SubFigure:
    """The surface flow ``omega`` against r (mm) at a selection of saved times, or in the
    linear-shear column the velocity ``v/V`` against the height above the fixed bottom (mm),
    one line per time, coloured by time with a colour bar (s; logarithmic when every chosen
    time is after the start).

    Parameters
    ----------
    tr : TransientSolution
        The flow in time (an annular cell, a mesh cell with a free surface, or the column).
    times : sequence of float, optional
        Times (s): each draws the saved state nearest to it. Default: ``count`` times spaced
        evenly in log time from the first saved time after the start to the last.
    count : int
        How many times the default chooses, >= 1 (default 6).
    ax : Axes, optional
        Draw into this axes (default: a new figure).
    cmap : str
        The colour map of the times.

    Returns
    -------
    Figure or SubFigure
        The figure drawn on: one line per chosen saved time.
    """
    count = check_int("count", count, 1)
    idx = _chosen(tr, times, count)
    chosen_t = tr.t[idx]
    if np.all(chosen_t > 0) and chosen_t.size > 1:
        norm: Normalize = LogNorm(chosen_t.min(), chosen_t.max())
    else:
        norm = Normalize(chosen_t.min(), max(chosen_t.max(), chosen_t.min() + 1e-300))
    mappable = ScalarMappable(norm=norm, cmap=cmap)
    fig, ax = fig_ax(ax, (5.5, 4.0))
    if tr.scales.kind == "column":
        z = tr.disc.basis.doflocs[0]
        order = np.argsort(z)
        for k in idx:
            ax.plot(tr.u[k][order], z[order] * MM, color=mappable.to_rgba(tr.t[k]), lw=1.2)
        ax.set_xlabel(r"$v / V$")
        ax.set_ylabel("height above the bottom (mm)")
        ax.set_title("velocity profiles in time")
    else:
        r, om = tr.surface_profiles()
        for k in idx:
            ax.plot(r * MM, om[k], color=mappable.to_rgba(tr.t[k]), lw=1.2)
        ax.set_xlabel("r (mm)")
        ax.set_ylabel(r"surface $\omega$")
        ax.set_ylim(-0.05, 1.05)
        ax.set_title("surface flow in time")
    colorbar_beside(fig, mappable, ax, label="t (s)")
    return fig
