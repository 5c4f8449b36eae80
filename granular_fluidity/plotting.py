"""Figures in the style of the paper. Each function takes precomputed solutions and returns a
matplotlib Figure (nothing is solved here)."""

from __future__ import annotations

from typing import Sequence

import matplotlib


import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.tri import Triangulation  # noqa: E402
from scipy.special import erf  # noqa: E402

from .solution import Solution  # noqa: E402

__all__ = ["plot_omega_rz", "plot_surface_flows"]


def _triangulation(sol: Solution) -> Triangulation:
    t = sol.mesh.t
    tris = np.vstack([t[[0, 1, 2]].T, t[[0, 2, 3]].T])
    return Triangulation(sol.r * 1e3, sol.z * 1e3, tris)


def plot_omega_rz(sol: Solution, *, levels: Sequence[float] = tuple(np.linspace(0.05, 0.95, 10)),
                  ax=None, title: str | None = None) -> Figure:
    """Contours of omega in the r-z plane (Figs. 1B/C, 3A-C), axes in mm, equal aspect."""
    if ax is None:
        fig, ax = plt.subplots(figsize=(7, 7 * max(sol.cell.H / (sol.cell.Ro - sol.cell.Ri), 0.2) + 1.2))
    else:
        fig = ax.figure
    tri = _triangulation(sol)
    cf = ax.tricontourf(tri, sol.omega, levels=np.linspace(0, 1, 21), cmap="viridis")
    ax.tricontour(tri, sol.omega, levels=list(levels), colors="k", linewidths=0.6)
    ax.set_aspect("equal")
    ax.set_xlabel("r (mm)")
    ax.set_ylabel("z (mm)")
    fig.colorbar(cf, ax=ax, label=r"$\omega$", shrink=0.8)
    c = sol.cell
    ax.set_title(title or f"d = {sol.disc.d*1e3:g} mm, H = {c.H*1e3:g} mm ({sol.disc.form})")
    return fig


def plot_surface_flows(sols: Sequence[Solution], *, ax=None, fit: bool = True) -> Figure:
    """Surface flow omega(r, H) of each solution (Fig. 1D), with its erf fit dashed."""
    if ax is None:
        fig, ax = plt.subplots(figsize=(6, 4))
    else:
        fig = ax.figure
    for sol in sols:
        r, om = sol.surface_profile()
        line, = ax.plot(r * 1e3, om, "o", ms=3, label=f"H = {sol.cell.H*1e3:g} mm")
        if fit:
            f = sol.fit_erf()
            rr = np.linspace(r[0], r[-1], 400)
            ax.plot(rr * 1e3, 0.5 + 0.5 * erf((rr - f.R_c) / f.W), "--", color=line.get_color(), lw=1)
    ax.set_xlabel("r (mm)")
    ax.set_ylabel(r"$\omega(r, z=H)$")
    ax.legend()
    return fig
