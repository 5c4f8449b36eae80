"""The subcommands that read a file: ``run`` (a case file) and ``calibrate`` (a CSV file of
surface flows)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from .calibrate_help import EXIT_UNIDENTIFIABLE
from .common import (
    check_out,
    material_of,
    solver_options,
    wrote_failure,
)
from .parser import PROG, UserError

if TYPE_CHECKING:
    from ..calibration.calibrate import CalibrationResult

if TYPE_CHECKING:
    from ..workflows.case_file import Case

__all__ = ["calibrate_command", "run_command"]


def _case_tips(case: Case) -> str:
    """The settings of a case file to try after a solve that did not converge."""
    tips = [f"a larger max_iter in [solve.options] (it was {case.options.max_iter})"]
    if case.options.linear_solver != "direct":
        tips.append('linear_solver = "direct" in [solve.options]')
    if case.form == "pnas2013":
        tips.append('form = "dynamic2014" in [solve]')
    return "What to try: " + ", ".join(tips) + "."


def run_command(args: argparse.Namespace) -> int:
    """The ``run`` subcommand on the parsed ``args``; returns the exit status."""
    import dataclasses as dc

    from ..numerics.newton import SolverError
    from ..results.solution import Solution
    from ..workflows.case_file import load_case
    from ..workflows.case_run import json_path, run_case
    from ..workflows.record_file import failed_record_path

    case = load_case(args.case)
    if args.out is not None:
        out = Path(args.out)
        if out.exists() and not out.is_dir():
            raise UserError(f"--out {str(out)!r} exists and is not a directory")
        case = dc.replace(case, out_dir=out)
    cell = case.cell
    print(
        f"case {str(case.path)!r}: {cell.kind} cell"
        + (f" (shape {case.shape})" if case.shape else "")
        + f", {cell.mesh.nelements} elements, refined {case.refine} times, element "
        f"{case.element or 'default'}, d = {case.d * 1e3:g} mm, form {case.form}",
        flush=True,
    )
    try:
        sol, summary, written = run_case(case, verbose=not args.quiet)
    except SolverError as err:  # run_case wrote the failed solve's record if the case asks
        path = json_path(case)
        if path is not None:
            wrote_failure(failed_record_path(path))
        raise SolverError(f"{err} {_case_tips(case)}", err.history, err.x) from err
    print(sol.summary())
    if not isinstance(sol, Solution):  # a flow in time ([time]): its summary and files
        if written:
            print("wrote " + ", ".join(str(p) for p in written))
        return 0 if sol.success else 1
    unit = "N/m" if cell.kind == "planar" else "N m"
    for tag, T in sol.boundary_torques().items():
        print(f"  {'force' if cell.kind == 'planar' else 'torque'} on {tag}: {T:.5g} {unit}")
    if case.erf_fit:
        print(
            f"surface flow: R_c = {summary['R_c_m'] * 1e3:.3f} mm, W = "
            f"{summary['W_m'] * 1e3:.3f} mm, erf misfit {summary['erf_max_misfit']:.4f}"
            + ("" if summary["erf_fit_success"] else f" (not a band: {summary['erf_fit_message']})")
        )
    for p in summary.get("points", []):
        print(
            f"  at (r, z) = ({p['r_m'] * 1e3:g}, {p['z_m'] * 1e3:g}) mm: omega = "
            f"{p['omega']:.4f}, g = {p['g']:.4g} 1/s"
        )
    if written:
        print("wrote " + ", ".join(str(p) for p in written))
    return 0 if sol.converged else 1


def _unidentifiable_text(fit: CalibrationResult, observations: list) -> str:
    """Why the fit is not identifiable, and what would help, in one line."""
    from ..calibration.observations import TorqueObservation, cell_key

    cells = {cell_key(ob.cell) for ob in observations}
    with_torque = {cell_key(ob.cell) for ob in observations if isinstance(ob, TorqueObservation)}
    helps = []
    if with_torque != cells:
        helps.append(
            "a torque per cell (the CSV columns torque and torque_sigma; with the surface "
            "flow it separates A and mu_s)"
        )
    if len(fit.params) > 1:
        helps.append("fixing a parameter (fit fewer --params, the others held at their flags)")
    helps.append("smaller uncertainties, more radii or cells of other fill heights")
    return (
        f"the fitted parameters {', '.join(fit.params)} are not identifiable from these data: "
        + " / ".join(fit.identifiability_problems)
        + ". What would help: "
        + "; ".join(helps)
        + "."
    )


def calibrate_command(args: argparse.Namespace) -> int:
    """The ``calibrate`` subcommand on the parsed ``args``; returns the exit status: 0, 1 when
    the fit does not converge, :data:`EXIT_UNIDENTIFIABLE` when the fitted parameters are not
    identifiable (unless ``--allow-unidentifiable``). The input is checked before anything
    is written; ``--out`` is made after the fit."""
    import warnings

    from ..calibration.calibrate import IdentifiabilityWarning
    from ..calibration.observations import TorqueObservation
    from ..calibration.report import calibrate_csv

    check_out(args)
    print(f"calibrate {', '.join(args.params)} to {args.data}", flush=True)
    with warnings.catch_warnings():
        # said below, with what would help
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        fit, observations, written = calibrate_csv(
            args.data,
            args.params,
            material=material_of(args),
            options=solver_options(args),
            h_over_d=args.h_over_d,
            form=args.form,
            max_nfev=args.max_nfev,
            out_dir=Path(args.out),
        )
    print(fit.table())
    if len(fit.params) > 1:
        print(
            "correlation: "
            + "; ".join(
                f"{a}-{b} {fit.corr[i, j]:+.4f}"
                for i, a in enumerate(fit.params)
                for j, b in enumerate(fit.params)
                if j > i
            )
        )
    for ob, model in zip(observations, fit.model_values):
        if isinstance(ob, TorqueObservation):  # the surface flows are in the plot
            print(
                f"torque (H = {ob.cell['H'] * 1e3:g} mm, d = {ob.cell['d'] * 1e3:g} mm): "
                f"measured {ob.torque:.5g}, model {float(model[0]):.5g} N m"
            )
    print("wrote " + ", ".join(map(str, written)))
    if not fit.success:
        return 1
    if not fit.identifiable:
        text = _unidentifiable_text(fit, observations)
        if args.allow_unidentifiable:
            print(f"{PROG}: warning: {text}", file=sys.stderr)
            return 0
        print(
            f'{PROG}: error: {text} The results are written, flagged ("identifiable": '
            f"false); --allow-unidentifiable exits 0 with them (exit status "
            f"{EXIT_UNIDENTIFIABLE}).",
            file=sys.stderr,
        )
        return EXIT_UNIDENTIFIABLE
    return 0
