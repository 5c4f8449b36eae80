"""Figures in the style of the paper (Henann & Kamrin, PNAS 2013, Figs. 1-4).

Each function draws one panel from precomputed results (nothing is solved here) and returns
the figure it drew on: a new :class:`~matplotlib.figure.Figure`, or, with ``ax=`` (draw into
an existing axes, e.g. several panels in one figure, see :func:`figure_grid`), the figure that
holds that axes -- a :class:`~matplotlib.figure.SubFigure` if the axes lies in one (hence
the return type ``Figure | SubFigure``; a SubFigure's ``.figure`` is its top-level Figure).

Figures are built with :class:`matplotlib.figure.Figure` directly, not through ``pyplot``: no
GUI backend is touched, no global figure list grows, and the functions work the same in a
script, a test, a notebook (``display(fig)``) or a headless server. Save with
``fig.savefig(path)``.

Inputs
------
* r-z contours (:func:`plot_omega_rz`, :func:`plot_field`) take annular-cell or mesh-cell
  :class:`~granular_fluidity.Solution` objects (any mesh: triangles or quadrilaterals,
  linear or quadratic elements, drawn at the vertices); surface flows
  and the erf collapse take Solutions or light surface-flow dicts (``r_m``, ``omega``, optional
  ``R_c_m``, ``W_m``, ``H_m``; see :func:`surface_flow_item`).
* The scaling panels (R_c and W against H) take *records*: dicts such as
  :meth:`Solution.to_dict` gives (``d_m``, ``H_m``, ``R_c_m``, ``W_m``, optional ``Rs_m`` and
  ``converged``) or the benchmark JSON rows (``d_mm``, ``H_mm``, ``R_c_mm``, ``W_mm``).
  Solutions are accepted too. Records that did not converge, lack R_c/W or are flagged
  ``band_reaches_inner_wall`` are skipped (see :func:`records_by_d`).
* omega_p takes deep split-bottom points (:class:`~granular_fluidity.flows.height_sweeps.DeepSplitBottomPoint`,
  anything with ``Rs``, ``H``, ``omega_p`` in m), records with ``Rs_m``, ``H_m``, ``omega_p``,
  deep-cell Solutions, or a dict ``{Rs: [points]}`` as
  :func:`~granular_fluidity.flows.height_sweeps.paper_deep_sweeps` returns.
* The shear panels take :class:`~granular_fluidity.flows.annular_shear.AnnularShearResult` and
  :class:`~granular_fluidity.flows.linear_shear.LinearShearResult` (or anything with the same attributes).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure, SubFigure
from matplotlib.ticker import LogLocator, NullFormatter, ScalarFormatter
from matplotlib.tri import Triangulation
from scipy.special import erf

from .._validate import InputError
from ..cells.annular import AnnularCell
from ..results.erf_fit import BAND_MESSAGE, fit_erf, no_band
from ..results.solution import Solution

__all__ = [
    "figure_grid",
    "surface_flow_item",
    "records_by_d",
    "plot_omega_rz",
    "plot_field",
    "plot_surface_flows",
    "plot_erf_collapse",
    "plot_Rc_vs_H",
    "plot_W_vs_H",
    "plot_W_over_d_loglog",
    "plot_shallow_scaling",
    "plot_omega_p",
    "plot_annular_shear",
    "plot_linear_shear",
    "plot_shear_profiles",
]

_MM = 1e3


# ------------------------------------------------------------------------------ helpers
def figure_grid(
    nrows: int = 1,
    ncols: int = 1,
    *,
    figsize: tuple[float, float] | None = None,
    **kwargs: Any,
) -> tuple[Figure, np.ndarray]:
    """A new figure (not registered with pyplot) with an ``nrows x ncols`` array of axes,
    always a 2-D array, in constrained layout."""
    fig = Figure(figsize=figsize or (5.0 * ncols, 4.0 * nrows), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False, **kwargs)
    return fig, axes


def _fig_ax(ax: Axes | None, figsize: tuple[float, float]) -> tuple[Figure | SubFigure, Axes]:
    """A new figure and its single axes, or ``ax`` and the (sub)figure that holds it."""
    if ax is None:
        fig = Figure(figsize=figsize, layout="constrained")
        return fig, fig.subplots()
    return ax.figure, ax


def _triangulation(sol: Solution) -> Triangulation:
    """The mesh's vertices as a matplotlib triangulation in mm (quadrilaterals split in two;
    with quadratic elements the vertex values are drawn, linearly between them)."""
    t = sol.mesh.t
    nv = sol.mesh.p.shape[1]
    tris = t.T if t.shape[0] == 3 else np.vstack([t[[0, 1, 2]].T, t[[0, 2, 3]].T])
    return Triangulation(sol.r[:nv] * _MM, sol.z[:nv] * _MM, tris)


def _annular_cell(sol: Solution, what: str) -> AnnularCell:
    """The annular cell of ``sol``; TypeError if it is the Solution of another cell."""
    if sol.cell is None:
        raise TypeError(
            f"{what} needs annular-cell Solutions, got the Solution of a "
            + ("mesh cell" if sol.mesh_cell is not None else "column")
        )
    return sol.cell


def _need_2d(sol: Any, what: str) -> None:
    if not isinstance(sol, Solution) or (sol.cell is None and sol.mesh_cell is None):
        raise TypeError(
            f"{what} needs the Solution of an annular cell or a mesh cell, got "
            f"{type(sol).__name__}" + (" of a column" if isinstance(sol, Solution) else "")
        )


def _planar(sol: Solution) -> bool:
    return sol.mesh_cell is not None and sol.mesh_cell.kind == "planar"


def _moving_parts(sol: Solution, ax: Axes) -> None:
    """A mesh cell's rough and plate boundaries with a nonzero rate drawn in red (the moving
    parts), the fixed rough ones in black."""
    mc = sol.mesh_cell
    m = sol.mesh
    for tag, (kind, value) in mc.conditions.items():
        if kind not in ("rough", "plate") or tag not in (m.boundaries or {}):
            continue
        f = m.facets[:, m.boundaries[tag]]
        x, z = m.p[0, f] * _MM, m.p[1, f] * _MM
        segs = np.stack([np.column_stack([x[0], z[0]]), np.column_stack([x[1], z[1]])], axis=1)
        from matplotlib.collections import LineCollection

        ax.add_collection(
            LineCollection(
                list(segs),
                colors="tab:red" if value else "k",
                linewidths=3 if value else 1.5,
                zorder=4,
                capstyle="butt",
                clip_on=False,
            )
        )


def _extent(sol: Solution) -> tuple[float, float, float, float]:
    p = sol.mesh.p
    return (float(p[0].min()), float(p[0].max()), float(p[1].min()), float(p[1].max()))


def _get(rec: Mapping, base: str) -> float | None:
    """``rec[base_m]`` in m, else ``rec[base_mm]`` converted to m, else None."""
    for key, scale in ((f"{base}_m", 1.0), (f"{base}_mm", 1e-3)):
        v = rec.get(key)
        if v is not None:
            try:
                v = float(v)
            except (TypeError, ValueError):
                return None
            return v * scale if math.isfinite(v) else None
    return None


def _as_record(item: Any) -> dict:
    if isinstance(item, Solution):
        H = _annular_cell(item, "a record").H
        fit = item.fit_erf()
        rec = {
            "d_m": item.disc.d,
            "H_m": H,
            "R_c_m": fit.R_c,
            "W_m": fit.W,
            "converged": item.converged,
        }
        if "Rs_m" in item.params:
            rec["Rs_m"] = item.params["Rs_m"]
        return rec
    if isinstance(item, Mapping):
        return dict(item)
    raise TypeError(f"a record must be a dict (or a Solution), got {type(item).__name__}")


def records_by_d(records: Iterable[Any], *, drop_flagged: bool = True) -> dict[float, list[dict]]:
    """Group usable shallow records by grain size: ``{d (m): [record, ...]}`` sorted by d, each
    list sorted by H. Each record gets SI values under ``d_m``, ``H_m``, ``R_c_m``, ``W_m``.
    Records with ``converged`` False or without R_c/W are left out, and so, with
    ``drop_flagged``, are those flagged ``band_reaches_inner_wall`` (as the benchmark table
    marks them; the paper leaves such cases out)."""
    groups: dict[float, list[dict]] = {}
    for item in records:
        rec = _as_record(item)
        if rec.get("converged") is False:
            continue
        if drop_flagged and rec.get("band_reaches_inner_wall") is True:
            continue
        d, H, R_c, W = (_get(rec, k) for k in ("d", "H", "R_c", "W"))
        if d is None or H is None or R_c is None or W is None:
            continue
        rs = _get(rec, "Rs")
        out = {"d_m": d, "H_m": H, "R_c_m": R_c, "W_m": W}
        if rs is not None:
            out["Rs_m"] = rs
        key = round(d, 12)
        groups.setdefault(key, []).append(out)
    return {d: sorted(groups[d], key=lambda r: r["H_m"]) for d in sorted(groups)}


def _d_label(d: float) -> str:
    return f"d = {d * _MM:g} mm"


# ------------------------------------------------------------------------------ Figs. 1B/C, 3A-C
def plot_omega_rz(
    sol: Solution,
    *,
    levels: Sequence[float] = tuple(np.linspace(0.1, 0.9, 9)),
    ax: Axes | None = None,
    title: str | None = None,
    cmap: str = "viridis",
    colorbar: bool = True,
) -> Figure | SubFigure:
    """Contours of omega in the r-z plane (Figs. 1B/C, 3A-C), axes in mm, equal aspect.

    Filled contours (21 levels from 0 to 1) show the flow; black lines at ``levels`` (default
    0.1, 0.2, ..., 0.9) mark the shear band; the red line on the floor is the rotating part
    of the bottom and the triangle its split at ``R_s``. Two contour sets are drawn.

    A mesh cell's Solution (triangles or quadrilaterals, any shape) is drawn on its own
    mesh: the moving rough boundaries in red, the fixed ones in black; a planar cell's
    ``v/V`` against x and z.
    """
    _need_2d(sol, "plot_omega_rz")
    c = sol.cell
    x0, x1, z0, z1 = (c.Ri, c.Ro, 0.0, c.H) if c is not None else _extent(sol)
    width = 7.0
    height = width * max((z1 - z0) / max(x1 - x0, 1e-12), 0.2) + 1.4
    fig, ax = _fig_ax(ax, (width, height))
    tri = _triangulation(sol)
    nv = sol.mesh.p.shape[1]
    om = np.clip(sol.omega[:nv], 0.0, 1.0)
    fill_levels = np.linspace(0, 1, 21)
    fill_levels[0], fill_levels[-1] = -1e-9, 1 + 1e-9  # cells at exactly 0 or 1 are filled too
    cf = ax.tricontourf(tri, om, levels=fill_levels, cmap=cmap)
    ax.tricontour(tri, om, levels=list(levels), colors="k", linewidths=0.6)
    ax.set_aspect("equal")
    ax.set_xlim(x0 * _MM, x1 * _MM)
    ax.set_ylim(z0 * _MM, z1 * _MM)
    planar = _planar(sol)
    ax.set_xlabel("x (mm)" if planar else "r (mm)")
    ax.set_ylabel("z (mm)")
    Rs = sol.params.get("Rs_m") if c is not None else None
    if c is not None and Rs is not None:
        ax.plot(
            [Rs * _MM, c.Ro * _MM],
            [0, 0],
            color="tab:red",
            lw=3,
            clip_on=False,
            solid_capstyle="butt",
        )
        ax.plot([Rs * _MM], [0], marker="^", color="tab:red", ms=8, clip_on=False)
    if sol.mesh_cell is not None:
        _moving_parts(sol, ax)
    if colorbar:
        label = r"$v/V$" if planar else r"$\omega = v_\theta/(r\Omega)$"
        fig.colorbar(cf, ax=ax, label=label, shrink=0.8, ticks=np.linspace(0, 1, 6))
    if c is not None:
        rs = f", R_s = {Rs * _MM:g} mm" if Rs is not None else ""
        default = f"d = {sol.disc.d * _MM:g} mm, H = {c.H * _MM:g} mm{rs}"
    else:
        default = (
            f"{sol.mesh_cell.kind} cell, d = {sol.disc.d * _MM:g} mm, "
            f"{sol.params.get('element', '')} on {sol.mesh.nelements} elements"
        )
    ax.set_title(title or default)
    return fig


#: Field name -> (colour-bar label, logarithmic colour scale by default).
_FIELD_LABELS = {
    "omega": (r"$\omega$", False),
    "g": (r"fluidity $g$ (1/s)", True),
    "mu": (r"stress ratio $\mu$", False),
    "gamma_dot": (r"shear rate $\dot\gamma$ (1/s)", True),
    "I": (r"inertial number $I$", True),
    "P": (r"pressure $P$ (Pa)", False),
    "v_theta": (r"$v_\theta$ (m/s)", False),
}


def plot_field(
    sol: Solution,
    field: str = "g",
    *,
    log: bool | None = None,
    ax: Axes | None = None,
    title: str | None = None,
    cmap: str = "magma",
    colorbar: bool = True,
    vmin: float | None = None,
    vmax: float | None = None,
) -> Figure | SubFigure:
    """Any nodal field of an annular- or mesh-cell Solution in the r-z plane (mm), drawn with
    Gouraud shading on the mesh's triangles (``tripcolor``): ``"omega"``, ``"g"`` (1/s),
    ``"mu"``, ``"gamma_dot"`` (1/s), ``"I"``, ``"P"`` (Pa) or ``"v_theta"`` (m/s).

    ``log`` (default: on for g, gamma_dot and I, which span decades) draws ``log10`` of the
    field, its values floored at ``1e-12`` of the largest; ``vmin``/``vmax`` bound the colour
    scale (in the field's units)."""
    from matplotlib.colors import LogNorm, Normalize

    _need_2d(sol, "plot_field")
    if field not in _FIELD_LABELS:
        raise ValueError(
            f"field must be one of {', '.join(map(repr, _FIELD_LABELS))}, got {field!r}"
        )
    label, default_log = _FIELD_LABELS[field]
    log = default_log if log is None else bool(log)
    nv = sol.mesh.p.shape[1]
    vals = np.asarray(getattr(sol, field), dtype=float)[:nv]
    x0, x1, z0, z1 = _extent(sol)
    width = 7.0
    fig, ax = _fig_ax(ax, (width, width * max((z1 - z0) / max(x1 - x0, 1e-12), 0.2) + 1.4))
    norm: Normalize
    if log:
        top = float(np.max(vals)) if np.max(vals) > 0 else 1.0
        vals = np.maximum(vals, 1e-12 * top)
        norm = LogNorm(
            vmin=vmin if vmin is not None else float(vals.min()),
            vmax=vmax if vmax is not None else float(vals.max()),
        )
    else:
        norm = Normalize(vmin=vmin, vmax=vmax)
    pc = ax.tripcolor(_triangulation(sol), vals, shading="gouraud", cmap=cmap, norm=norm)
    ax.set_aspect("equal")
    ax.set_xlim(x0 * _MM, x1 * _MM)
    ax.set_ylim(z0 * _MM, z1 * _MM)
    ax.set_xlabel("x (mm)" if _planar(sol) else "r (mm)")
    ax.set_ylabel("z (mm)")
    if sol.mesh_cell is not None:
        _moving_parts(sol, ax)
    if colorbar:
        fig.colorbar(pc, ax=ax, label=label, shrink=0.8)
    ax.set_title(title or f"{field}, d = {sol.disc.d * _MM:g} mm")
    return fig


# ------------------------------------------------------------------------------ Fig. 1D
def surface_flow_item(item: Any) -> dict:
    """The surface flow of ``item`` as ``{"r_m", "omega", "R_c_m", "W_m", "erf_max_misfit",
    "erf_fit_success", "erf_fit_message", "H_m"}``. ``item`` is an annular-cell
    :class:`Solution`, or a dict with ``r_m`` and ``omega`` arrays (optionally ``R_c_m``,
    ``W_m``, ``H_m``; the erf fit is made when R_c or W is missing) -- a light stand-in to
    keep instead of a whole solution. ``erf_fit_success`` is False where the surface has no
    band (the ``success`` of :class:`~granular_fluidity.results.erf_fit.ErfFit`; for a given R_c,
    the same test, :func:`~granular_fluidity.results.erf_fit.no_band`)."""
    if isinstance(item, Solution):
        cell = _annular_cell(item, "a surface flow")
        r, om = item.surface_profile()
        f = item.fit_erf()
        return {
            "r_m": r,
            "omega": om,
            "R_c_m": f.R_c,
            "W_m": f.W,
            "erf_max_misfit": f.max_misfit,
            "erf_fit_success": f.success,
            "erf_fit_message": f.message,
            "H_m": cell.H,
        }
    if isinstance(item, Mapping) and "r_m" in item and "omega" in item:
        r = np.asarray(item["r_m"], dtype=float)
        om = np.asarray(item["omega"], dtype=float)
        k = np.argsort(r)
        r, om = r[k], om[k]
        Rc, W = item.get("R_c_m"), item.get("W_m")
        if Rc is None or W is None:
            f = fit_erf(r, om)
            Rc, W = f.R_c, f.W
        misfit = float(np.max(np.abs(0.5 + 0.5 * erf((r - Rc) / W) - om)))
        why = no_band(r, om, float(Rc))
        return {
            "r_m": r,
            "omega": om,
            "R_c_m": float(Rc),
            "W_m": float(W),
            "erf_max_misfit": misfit,
            "erf_fit_success": why is None,
            "erf_fit_message": BAND_MESSAGE if why is None else why,
            "H_m": item.get("H_m"),
        }
    raise TypeError(
        "a surface flow must be an annular-cell Solution or a dict with 'r_m' and "
        f"'omega', got {type(item).__name__}"
    )


def plot_surface_flows(
    sols: Sequence[Any], *, ax: Axes | None = None, fit: bool = True
) -> Figure | SubFigure:
    """Surface flow omega(r, z = H) of each solution (Fig. 1D), nodal values as markers and
    the erf fit (Eq. 5) dashed: ``len(sols)`` lines, and with ``fit`` one more for each
    surface with a band (a band-less one, ``erf_fit_success`` False, gets no curve and "no
    band" in its label). Items are Solutions or surface-flow dicts (see
    :func:`surface_flow_item`)."""
    fig, ax = _fig_ax(ax, (6.0, 4.0))
    for item in sols:
        sf = surface_flow_item(item)
        r, om = sf["r_m"], sf["omega"]
        label = f"H = {sf['H_m'] * _MM:g} mm" if sf.get("H_m") is not None else None
        if fit and not sf["erf_fit_success"]:
            label = "no band" if label is None else f"{label} (no band)"
        (line,) = ax.plot(r * _MM, om, "o", ms=3, label=label)
        if fit and sf["erf_fit_success"]:
            rr = np.linspace(r[0], r[-1], 400)
            ax.plot(
                rr * _MM,
                0.5 + 0.5 * erf((rr - sf["R_c_m"]) / sf["W_m"]),
                "--",
                color=line.get_color(),
                lw=1,
            )
    ax.set_xlabel("r (mm)")
    ax.set_ylabel(r"$\omega(r, z=H)$")
    ax.set_ylim(-0.05, 1.05)
    if any(_has_legend_label(line) for line in ax.lines):
        ax.legend(fontsize="small")
    ax.set_title("surface flows" + (" (dashed: erf fit, Eq. 5)" if fit else ""), fontsize="medium")
    return fig


def _has_legend_label(artist: Any) -> bool:
    """True if ``artist`` has a label the legend shows (non-empty, not starting with ``_``)."""
    label = artist.get_label()
    return isinstance(label, str) and bool(label) and not label.startswith("_")


# ------------------------------------------------------------------------------ Fig. 2A
def plot_erf_collapse(
    sols: Sequence[Any], *, ax: Axes | None = None, lam_range: tuple[float, float] = (-3.0, 3.0)
) -> Figure | SubFigure:
    """All surface flows against ``lambda = (r - R_c)/W`` (each with its own erf fit) and
    Eq. 5, ``omega = 1/2 + 1/2 erf(lambda)``, in green (Fig. 2A). Draws ``len(sols) + 1`` lines
    (markers for the simulations, the curve last). The largest misfit is in the legend.
    Items are Solutions or surface-flow dicts (see :func:`surface_flow_item`); a surface
    without a band has no lambda, and is a ValueError naming it."""
    fig, ax = _fig_ax(ax, (6.0, 4.5))
    worst = 0.0
    for i, item in enumerate(sols):
        sf = surface_flow_item(item)
        if not sf["erf_fit_success"]:
            raise InputError(f"sols[{i}] cannot be collapsed: {sf['erf_fit_message']}")
        worst = max(worst, sf["erf_max_misfit"])
        lam = (sf["r_m"] - sf["R_c_m"]) / sf["W_m"]
        ax.plot(lam, sf["omega"], ".", ms=3, alpha=0.8, zorder=3)
    lam = np.linspace(*lam_range, 400)
    ax.plot(
        lam,
        0.5 + 0.5 * erf(lam),
        "-",
        color="tab:green",
        lw=1.5,
        zorder=2,
        label=r"Eq. 5: $\frac{1}{2} + \frac{1}{2}\,\mathrm{erf}(\lambda)$",
    )
    ax.set_xlim(*lam_range)
    ax.set_ylim(-0.05, 1.05)
    ax.set_xlabel(r"$\lambda = (r - R_c)/W$")
    ax.set_ylabel(r"$\omega(r, z=H)$")
    ax.legend(
        loc="upper left",
        fontsize="small",
        title=f"{len(sols)} flows, largest misfit {worst:.3g}",
        title_fontsize="small",
    )
    return fig


def plot_Rc_vs_H(
    records: Iterable[Any],
    *,
    Rs: float | None = None,
    ax: Axes | None = None,
    drop_flagged: bool = True,
) -> Figure | SubFigure:
    """Shear-zone centre R_c against fill height H, one marker set per grain size, with the
    experimental law ``(R_s - R_c)/R_s = (H/R_s)^(5/2)`` (Fig. 2A inset). ``Rs`` (m) defaults
    to the records' ``Rs_m`` or else 85 mm. Draws ``n_d + 1`` lines. ``drop_flagged``: see
    :func:`records_by_d`."""
    groups = records_by_d(records, drop_flagged=drop_flagged)
    if Rs is None:
        found = [r["Rs_m"] for g in groups.values() for r in g if "Rs_m" in r]
        Rs = found[0] if found else 85e-3
    fig, ax = _fig_ax(ax, (5.0, 4.0))
    Hmax = 0.0
    for d, recs in groups.items():
        H = np.array([r["H_m"] for r in recs])
        Rc = np.array([r["R_c_m"] for r in recs])
        Hmax = max(Hmax, float(H.max()))
        ax.plot(H * _MM, Rc * _MM, "o", ms=4, label=_d_label(d))
    HH = np.linspace(0.0, max(Hmax * 1.1, 0.4 * Rs), 200)
    ax.plot(
        HH * _MM,
        Rs * (1.0 - (HH / Rs) ** 2.5) * _MM,
        "k-",
        lw=1,
        label=r"$(R_s - R_c)/R_s = (H/R_s)^{5/2}$",
    )
    ax.set_xlabel("H (mm)")
    ax.set_ylabel(r"$R_c$ (mm)")
    ax.legend(fontsize="small")
    return fig


# ------------------------------------------------------------------------------ Fig. 2B
def plot_W_vs_H(
    records: Iterable[Any], *, ax: Axes | None = None, drop_flagged: bool = True
) -> Figure | SubFigure:
    """Shear-zone width W against H, one line per grain size (Fig. 2B): ``n_d`` lines.
    ``drop_flagged``: see :func:`records_by_d`."""
    fig, ax = _fig_ax(ax, (5.0, 4.0))
    for d, recs in records_by_d(records, drop_flagged=drop_flagged).items():
        H = np.array([r["H_m"] for r in recs])
        W = np.array([r["W_m"] for r in recs])
        ax.plot(H * _MM, W * _MM, "o-", ms=4, label=_d_label(d))
    ax.set_xlabel("H (mm)")
    ax.set_ylabel("W (mm)")
    ax.set_xlim(left=0)
    ax.set_ylim(bottom=0)
    ax.legend(fontsize="small")
    return fig


def plot_W_over_d_loglog(
    records: Iterable[Any],
    *,
    slope: float = 2.0 / 3.0,
    ax: Axes | None = None,
    drop_flagged: bool = True,
) -> Figure | SubFigure:
    """``W/d`` against ``H/d`` on log-log axes, one marker set per grain size, with a reference
    power law of exponent ``slope`` (default 2/3) through the data's geometric centre (Fig. 2B
    inset). Draws ``n_d + 1`` lines. ``drop_flagged``: see :func:`records_by_d`."""
    fig, ax = _fig_ax(ax, (5.0, 4.0))
    xs, ys = [], []
    for d, recs in records_by_d(records, drop_flagged=drop_flagged).items():
        x = np.array([r["H_m"] / d for r in recs])
        y = np.array([r["W_m"] / d for r in recs])
        xs.append(x)
        ys.append(y)
        ax.plot(x, y, "o", ms=4, label=_d_label(d))
    if xs:
        x, y = np.concatenate(xs), np.concatenate(ys)
        lx, ly = np.log(x), np.log(y)
        xx = np.geomspace(x.min() / 1.3, x.max() * 1.3, 50)
        ax.plot(
            xx,
            np.exp(ly.mean() + slope * (np.log(xx) - lx.mean())),
            "k--",
            lw=1,
            label=f"slope {slope:.3g}",
        )
    ax.set_xscale("log")
    ax.set_yscale("log")
    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
        axis.set_major_formatter(ScalarFormatter())
        axis.set_minor_formatter(NullFormatter())
    ax.set_xlabel("H/d")
    ax.set_ylabel("W/d")
    ax.legend(fontsize="small")
    return fig


def plot_shallow_scaling(
    sols: Sequence[Solution], records: Iterable[Any] | None = None, *, Rs: float | None = None
) -> Figure:
    """Fig. 2 as four panels: (a) erf collapse of ``sols``, (b) R_c vs H, (c) W vs H,
    (d) W/d vs H/d log-log. ``records`` default to the records of ``sols``."""
    records = list(sols) if records is None else list(records)
    fig, axes = figure_grid(2, 2, figsize=(11, 8.5))
    plot_erf_collapse(sols, ax=axes[0, 0])
    plot_Rc_vs_H(records, Rs=Rs, ax=axes[0, 1])
    plot_W_vs_H(records, ax=axes[1, 0])
    plot_W_over_d_loglog(records, ax=axes[1, 1])
    for a, t in zip(axes.flat, "abcd"):
        a.set_title(f"({t})", loc="left")
    return fig


# ------------------------------------------------------------------------------ Fig. 3D
def _deep_items(points: Any) -> list[tuple[float, float, float]]:
    """(Rs, H, omega_p) in m for each usable item."""
    if isinstance(points, Mapping) and all(isinstance(v, (list, tuple)) for v in points.values()):
        items = [p for v in points.values() for p in v]
    else:
        items = list(points)
    out = []
    Rs: float | None
    H: float | None
    om: float | None
    for p in items:
        if isinstance(p, Solution):
            Rs, H, om, ok = (
                p.params.get("Rs_m"),
                _annular_cell(p, "omega_p").H,
                p.omega_p,
                p.converged,
            )
        elif isinstance(p, Mapping):
            Rs, H, om, ok = _get(p, "Rs"), _get(p, "H"), p.get("omega_p"), p.get("converged", True)
        else:
            Rs, H, om = p.Rs, p.H, p.omega_p
            ok = getattr(p, "converged", True)
        if not ok or Rs is None or H is None or om is None or not math.isfinite(float(om)):
            continue
        out.append((float(Rs), float(H), float(om)))
    return out


def plot_omega_p(points: Any, *, ax: Axes | None = None) -> Figure | SubFigure:
    """Rotation of the top centre point ``omega_p = omega(0, H)`` against ``H/R_s``, one line
    per split radius (Fig. 3D): ``n_Rs`` lines. Failed points are skipped."""
    fig, ax = _fig_ax(ax, (5.0, 4.0))
    groups: dict[float, list[tuple[float, float]]] = {}
    for Rs, H, om in _deep_items(points):
        groups.setdefault(round(Rs, 12), []).append((H / Rs, om))
    for Rs in sorted(groups):
        x, y = np.array(sorted(groups[Rs])).T
        ax.plot(x, y, "o-", ms=4, label=f"R_s = {Rs * _MM:g} mm")
    ax.set_xlabel(r"$H/R_s$")
    ax.set_ylabel(r"$\omega_p = \omega(r=0, z=H)$")
    ax.set_ylim(-0.05, 1.05)
    ax.legend(fontsize="small")
    return fig


# ------------------------------------------------------------------------------ Fig. 4
def _exp_fit_line(
    x: np.ndarray, v: np.ndarray, lam: float | None, window: Sequence[float]
) -> tuple[np.ndarray, np.ndarray] | None:
    """The fitted ``v = exp(a - x/lam)`` over the window's x range, or None."""
    if lam is None or not math.isfinite(lam) or lam <= 0:
        return None
    m = (v >= window[0]) & (v <= window[1])
    if np.count_nonzero(m) < 2:
        return None
    a = float(np.mean(np.log(v[m]) + x[m] / lam))
    xx = np.linspace(x[m].min(), x[m].max(), 50)
    return xx, np.exp(a - xx / lam)


def _semilog(ax: Axes, vmin: float) -> None:
    ax.set_yscale("log")
    ax.set_ylim(vmin, 1.5)
    ax.set_xlim(left=0)


def plot_annular_shear(
    res: Any,
    *,
    ax: Axes | None = None,
    fit: bool = True,
    vmin: float = 1e-5,
    title: str | None = None,
) -> Figure | SubFigure:
    """Annular shear (Fig. 4A): ``v_theta/(Omega R_i)`` against ``(r - R_i)/d`` on semi-log
    axes, at the free surface and at mid-height; with ``fit`` the exponential fitted to the
    mid-height profile dashed, its decay length in the legend. Draws 2 lines (+1 with fit)."""
    fig, ax = _fig_ax(ax, (5.0, 4.0))
    window = getattr(res, "fit_window", (1e-3, 0.5))
    surface_style: dict[str, Any] = {"ls": "none", "marker": "o", "ms": 6, "mfc": "none"}
    mid_style: dict[str, Any] = {"ls": "-", "marker": ".", "ms": 4, "lw": 1}
    for x, v, lab, style in (
        (res.x_surface, res.v_surface, "surface z = H", surface_style),
        (res.x_mid, res.v_mid, "mid-height z = H/2", mid_style),
    ):
        x, v = np.asarray(x), np.asarray(v)
        ax.plot(x, np.where(v > 0, v, np.nan), label=lab, **style)
    if fit:
        line = _exp_fit_line(np.asarray(res.x_mid), np.asarray(res.v_mid), res.decay_length, window)
        if line is not None:
            ax.plot(*line, "k--", lw=1, label=f"exp. fit, decay length {res.decay_length:.2f} d")
    _semilog(ax, vmin)
    ax.set_xlabel(r"$(r - R_i)/d$")
    ax.set_ylabel(r"$v_\theta / (\Omega R_i)$")
    ax.set_title(title or f"annular shear, d = {res.d * _MM:g} mm", fontsize="medium")
    ax.legend(fontsize="small")
    return fig


def plot_linear_shear(
    res: Any,
    *,
    ax: Axes | None = None,
    fit: bool = True,
    vmin: float = 1e-5,
    title: str | None = None,
) -> Figure | SubFigure:
    """Linear shear with gravity (Fig. 4B): ``v/V`` against depth below the plate in grain
    diameters on semi-log axes; with ``fit`` the fitted exponential dashed. Draws 1 line
    (+1 with fit)."""
    fig, ax = _fig_ax(ax, (5.0, 4.0))
    y, v = np.asarray(res.y), np.asarray(res.v)
    ax.plot(y, np.where(v > 0, v, np.nan), "o-", ms=3, lw=1, label="model")
    if fit:
        line = _exp_fit_line(y, v, res.decay_length, getattr(res, "fit_window", (1e-3, 0.5)))
        if line is not None:
            ax.plot(*line, "k--", lw=1, label=f"exp. fit, decay length {res.decay_length:.2f} d")
    _semilog(ax, vmin)
    ax.set_xlabel("depth below the plate / d")
    ax.set_ylabel(r"$v / V$")
    ax.set_title(title or f"linear shear with gravity, d = {res.d * _MM:g} mm", fontsize="medium")
    ax.legend(fontsize="small")
    return fig


def plot_shear_profiles(annular: Any, linear: Any, *, vmin: float = 1e-5) -> Figure:
    """Fig. 4 as two panels: annular shear and linear shear, semi-log."""
    fig, axes = figure_grid(1, 2, figsize=(10.5, 4.2))
    plot_annular_shear(
        annular, ax=axes[0, 0], vmin=vmin, title=f"(A) annular shear, d = {annular.d * _MM:g} mm"
    )
    plot_linear_shear(
        linear,
        ax=axes[0, 1],
        vmin=vmin,
        title=f"(B) linear shear with gravity, d = {linear.d * _MM:g} mm",
    )
    return fig
