"""A case of a case file solved (:func:`solve_case`), summarized (:func:`case_summary`) and
its outputs written (:func:`run_case`); the case itself is read and checked by
:mod:`granular_fluidity.workflows.case_file`. A case with a ``[time]`` table is a flow in time
(:func:`solve_time_case`, :func:`time_case_summary`;
:mod:`granular_fluidity.workflows.case_time`)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from ..numerics.newton import SolverError
from ..results.solution import Solution
from ..results.transient import TransientSolution
from .case_file import Case
from .record_file import failed_record_path, failed_solve_record, write_record

__all__ = [
    "case_material",
    "case_summary",
    "json_path",
    "mesh_info",
    "run_case",
    "solve_case",
    "solve_time_case",
    "time_case_summary",
    "write_time_outputs",
]


def solve_case(case: Case, *, verbose: bool = False) -> Solution:
    """Solve ``case`` (:func:`~granular_fluidity.flows.mesh_cells.solve_mesh_cell` with its
    arguments); writes nothing. ``verbose`` prints the Newton iterations."""
    from ..flows.mesh_cells import solve_mesh_cell

    kwargs = case.solve_kwargs()
    kwargs["options"] = dataclasses.replace(case.options, verbose=verbose)
    return solve_mesh_cell(case.cell, case.d, **kwargs)


def solve_time_case(case: Case, *, verbose: bool = False, **run: Any) -> TransientSolution:
    """The flow in time of ``case`` (its ``[time]`` table;
    :func:`~granular_fluidity.flows.transient.transient_mesh_cell` with its arguments); writes
    nothing. ``verbose`` prints a progress line on stderr; ``run`` goes to the integrator
    (``checkpoint``, ``resume``, ...). A ``start = "steady"`` case first solves the steady
    problem of its cell (:func:`solve_case`)."""
    from ..flows.transient import transient_mesh_cell

    tm = case.time
    if tm is None:
        raise ValueError("solve_time_case needs a case with a [time] table")
    kwargs = case.solve_kwargs()
    for key in ("form", "options", "theta"):  # no slope in time (workflows.case_incline)
        kwargs.pop(key)
    start = solve_case(case) if tm.start == "steady" and "resume" not in run else None
    return transient_mesh_cell(
        case.cell,
        case.d,
        tm.t_end,
        **kwargs,
        options=case.options,
        time_options=tm.options,
        start=start,
        drive=tm.drive_argument(),
        until_steady=tm.until_steady,
        save_times=tm.save_times,
        progress=verbose,
        **run,
    )


def time_case_summary(case: Case, tr: TransientSolution) -> dict[str, Any]:
    """The JSON summary of the flow in time ``tr`` of ``case``: :meth:`TransientSolution.to_dict`
    (outcome, work, saved times ``t_s`` and states, step records), the kinetic energy at the
    saved times (``kinetic_energy_J``; J/m for a planar cell, per unit length), the material,
    the mesh and the case's tables; with ``case.erf_fit`` the erf fit of the last state's
    surface flow (as :func:`case_summary`). SI units."""
    summary = tr.to_dict()
    summary["kinetic_energy_J"] = tr.kinetic_energy().tolist()
    if case.erf_fit:
        summary.update(tr.snapshot(-1).erf_record())
    summary["material"] = case_material(case)
    summary["mesh"] = mesh_info(case)
    summary["case"] = case.raw
    return summary


def write_time_outputs(case: Case, tr: TransientSolution) -> list[Path]:
    """The files of a flow in time besides its JSON summary
    (:func:`~granular_fluidity.workflows.transient_outputs.write_transient_files`): with
    ``"json"`` the NPZ archive of the saved states and observables, with ``"vtu"`` the VTU
    series of the saved states and its ``.pvd`` index, with ``"png"`` the last state's
    picture (as a steady case draws it), the torque against time and the profiles in time;
    returns their paths."""
    from .transient_outputs import write_transient_files

    kinds = [k for k, f in (("npz", "json"), ("vtu", "vtu"), ("png", "png")) if f in case.files]
    written = write_transient_files(tr, case.out_dir, case.name, kinds)
    if "png" in case.files:
        written += _write_fields(dataclasses.replace(case, files=("png",)), tr.snapshot(-1))
    return written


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


def case_material(case: Case) -> dict[str, Any]:
    """The summary's ``"material"``: every field of the case's material, with its grain size
    ``d`` (m)."""
    return dataclasses.asdict(case.material.with_grain_size(case.d))


def json_path(case: Case) -> Path | None:
    """The JSON file :func:`run_case` writes (the summary, or the record of a failed solve):
    ``<out_dir>/<name>`` with the suffix ``.json``; None if the case does not ask for ``"json"``."""
    return (case.out_dir / case.name).with_suffix(".json") if "json" in case.files else None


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
    summary["material"] = case_material(case)
    summary["mesh"] = mesh_info(case, sol)
    if case.erf_fit:
        summary.update(sol.erf_record())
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


def run_case(
    case: Case, *, verbose: bool = False
) -> tuple[Solution | TransientSolution, dict[str, Any], list[Path]]:
    """Solve ``case`` and write its outputs into ``case.out_dir``.

    Returns ``(solution, summary, written)``: the :class:`~granular_fluidity.Solution` (a
    :class:`~granular_fluidity.results.transient.TransientSolution` for a case with
    ``[time]``), the JSON summary dict (:func:`case_summary`, :func:`time_case_summary`;
    written to :func:`json_path` with the provenance fields,
    :func:`~granular_fluidity.workflows.record_file.write_record`, if ``"json"`` is among the
    files) and the list of paths written.

    Raises
    ------
    SolverError
        When the solve fails; first, if the case asks for ``"json"``, the record of the
        failed solve (:func:`~granular_fluidity.workflows.record_file.failed_solve_record`:
        ``success`` false, the message, the material, the mesh, the case's tables and every
        Newton step's record) is written beside :func:`json_path`, its stem suffixed
        ``_failed``.
    """
    path = json_path(case)
    try:
        sol: Solution | TransientSolution = (
            solve_case(case, verbose=verbose)
            if case.time is None
            else solve_time_case(case, verbose=verbose)
        )
    except SolverError as err:
        if path is not None:
            case.out_dir.mkdir(parents=True, exist_ok=True)
            record = failed_solve_record(
                err, material=case_material(case), mesh=mesh_info(case), case=case.raw
            )
            write_record(failed_record_path(path), record)
        raise
    if isinstance(sol, TransientSolution):
        summary = time_case_summary(case, sol)
    else:
        summary = case_summary(case, sol)
    written: list[Path] = []
    if not case.files:
        return sol, summary, written
    case.out_dir.mkdir(parents=True, exist_ok=True)
    if path is not None:
        write_record(path, summary)
        written.append(path)
    if isinstance(sol, TransientSolution):
        return sol, summary, written + write_time_outputs(case, sol)
    return sol, summary, written + _write_fields(case, sol)


def _write_fields(case: Case, sol: Solution) -> list[Path]:
    """The ``"vtu"`` and ``"png"`` files of ``case`` for the fields of ``sol``."""
    stem = case.out_dir / case.name
    written: list[Path] = []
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
    return written
