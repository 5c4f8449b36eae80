"""A case of a case file solved (:func:`solve_case`), summarized (:func:`case_summary`) and
its outputs written (:func:`run_case`); the case itself is read and checked by
:mod:`granular_fluidity.workflows.case_file`."""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    pass
else:  # Python < 3.11
    pass

from ..results.solution import Solution, to_jsonable
from .case_file import Case

__all__ = ["case_summary", "mesh_info", "run_case", "solve_case"]


def solve_case(case: Case, *, verbose: bool = False) -> Solution:
    """Solve ``case`` (:func:`~granular_fluidity.flows.mesh_cells.solve_mesh_cell` with its
    arguments); writes nothing. ``verbose`` prints the Newton iterations."""
    from ..flows.mesh_cells import solve_mesh_cell

    options = dataclasses.replace(case.options, verbose=verbose)
    return solve_mesh_cell(
        case.cell,
        case.d,
        material=case.material,
        form=case.form,
        element=case.element,
        refine=case.refine,
        guards=case.guards,
        options=options,
        G=case.G,
    )


def mesh_info(case: Case, sol: Solution | None = None) -> dict[str, Any]:
    """The summary's ``"mesh"``: shape, kind, rate, conditions and (given the solution) the
    element and vertex counts of the mesh solved on."""
    cell = case.cell
    info: dict[str, Any] = {
        "shape": case.shape,
        "kind": cell.kind,
        "rate": cell.rate,
        "rate_unit": "rad/s" if cell.kind == "axisymmetric" else "m/s",
    }
    if sol is not None:
        info["elements"] = int(sol.mesh.nelements)
        info["vertices"] = int(sol.mesh.nvertices)
    info["conditions"] = {k: list(v) for k, v in cell.conditions.items()}
    return info


def case_summary(case: Case, sol: Solution) -> dict[str, Any]:
    """The JSON summary of ``case`` solved as ``sol`` (what :func:`run_case` writes).

    It holds :meth:`Solution.to_dict` (convergence, iteration and linear-solve counts, the
    torque or force per rough tag as ``boundary_<tag>_Nm`` or ``boundary_<tag>_N_per_m``,
    the inputs), ``"material"`` with its grain size, ``"mesh"`` (shape, kind, rate, element
    and vertex counts, the conditions by tag), the erf fit of the surface flow if
    ``case.erf_fit`` (``R_c_m``, ``W_m``, ``erf_max_misfit``, ``erf_fit_success``,
    ``erf_fit_message``, ``surface_r_m``, ``surface_omega``), the fields at ``case.points``
    (``"points"``: ``r_m``, ``z_m``, ``omega``, ``g``, ``mu``, ``P``) and ``"case"``, the
    tables as read. SI units.
    """
    summary = sol.to_dict()
    summary["material"] = dataclasses.asdict(case.material.with_grain_size(case.d))
    summary["mesh"] = mesh_info(case, sol)
    if case.erf_fit:
        fit = sol.fit_erf()
        r, om = sol.surface_profile()
        summary.update(
            {
                "R_c_m": fit.R_c,
                "W_m": fit.W,
                "erf_max_misfit": fit.max_misfit,
                "erf_fit_success": fit.success,
                "erf_fit_message": fit.message,
                "surface_r_m": r,
                "surface_omega": om,
            }
        )
    if case.points:
        summary["points"] = [
            {
                "r_m": ri,
                "z_m": zi,
                **{f: sol.value_at(f, ri, zi) for f in ("omega", "g", "mu", "P")},
            }
            for ri, zi in case.points
        ]
    summary["case"] = case.raw
    return summary


def run_case(case: Case, *, verbose: bool = False) -> tuple[Solution, dict[str, Any], list[Path]]:
    """Solve ``case`` and write its outputs into ``case.out_dir``.

    Returns ``(solution, summary, written)``: the :class:`~granular_fluidity.Solution`, the
    JSON summary dict (:func:`case_summary`; written if ``"json"`` is among the files) and
    the list of paths written.
    """
    sol = solve_case(case, verbose=verbose)
    summary = case_summary(case, sol)
    written: list[Path] = []
    if not case.files:
        return sol, summary, written
    case.out_dir.mkdir(parents=True, exist_ok=True)
    stem = case.out_dir / case.name
    if "json" in case.files:
        p = stem.with_suffix(".json")
        p.write_text(json.dumps(to_jsonable(summary), indent=2, allow_nan=False))
        written.append(p)
    if "vtu" in case.files:
        written.append(sol.save(stem.with_suffix(".vtu")))
    if "png" in case.files:
        from ..plotting.axes import figure_grid
        from ..plotting.fields import plot_field, plot_omega_rz

        fig, axes = figure_grid(1, 2, figsize=(12, 4.8))
        plot_omega_rz(sol, ax=axes[0, 0])
        plot_field(sol, "g", ax=axes[0, 1])
        p = stem.with_suffix(".png")
        fig.savefig(p, dpi=130, bbox_inches="tight")
        written.append(p)
    return sol, summary, written
