"""The ``transient`` subcommand: the flow in time of a split-bottom cell
(:func:`~granular_fluidity.flows.transient.transient_split_bottom`), started from rest or
stopped from its steady flow, its record written (and its checkpoints, if asked)."""

from __future__ import annotations

import argparse
import math
from typing import TYPE_CHECKING, Any

from .common import failure_recorded, flow_inputs, named_flags, outdir, split_bottom_si
from .parser import UserError, count_type, number_type

if TYPE_CHECKING:
    from ..solve.transient import TimeOptions

__all__ = [
    "PROTOCOLS",
    "TIME_OPTION_FLAGS",
    "TRANSIENT_NAMED_FLAGS",
    "add_transient_flags",
    "time_options_of",
    "transient_command",
]

#: The protocols of ``transient``: a start-up from rest at the cell's rate, or the stopping
#: of the steady flow (every rate brought to 0 linearly over ``--stop-time``).
PROTOCOLS = ("start-up", "stop")

#: The flags of ``transient`` that enter its file names when they differ from their defaults
#: (besides d, H and t_end, always named); the save times, the checkpoints and the progress
#: line change no answer.
TRANSIENT_NAMED_FLAGS = {
    "protocol": "",
    "until_steady": "steady",
    "Ri": "Ri",
    "Rs": "Rs",
    "Ro": "Ro",
    "Omega": "Omega",
    "h_over_d": "h",
    "u_tol": "utol",
    "s_tol": "stol",
    "first_step": "first",
    "max_step": "maxstep",
    "max_iter": "newton",
    "max_steps": "maxsteps",
    "stop_time": "stop",
}

#: The default of ``--stop-time``, s: the time over which the stopping protocol brings the
#: rates to 0, short against the flow's stopping (a drive stops in a finite time);
#: ``--stop-time 0`` stops every rate at once (an impulsive stop).
STOP_TIME = 1e-3


#: The fields of :class:`~granular_fluidity.solve.transient.TimeOptions` that ``transient``
#: sets, in the order of its help: ``(field, flag, metavar, help)``, the metavar the kind of
#: value (``X`` a number, ``S`` a time in s, ``N`` a count), the help formatting the field's
#: default.
TIME_OPTION_FLAGS: tuple[tuple[str, str, str, str], ...] = (
    ("u_tol", "--u-tol", "X", "local error tolerance of the velocity u (default {:g})"),
    ("s_tol", "--s-tol", "X", "local error tolerance of s = ln g (default {:g})"),
    ("first_step", "--first-step", "S", "first step in s (default: from the rates at the start)"),
    ("max_step", "--max-step", "S", "largest step in s (default: no limit)"),
    ("newton_max_iter", "--max-iter", "N", "Newton iterations a step may take (default {})"),
    (
        "max_steps",
        "--max-steps",
        "N",
        "accepted steps that end the run, a failed one if before --t-end (default {})",
    ),
)


def time_options_of(args: argparse.Namespace) -> TimeOptions:
    """The :class:`~granular_fluidity.solve.transient.TimeOptions` of the flags of
    :data:`TIME_OPTION_FLAGS` (the other fields at their defaults)."""
    from ..solve.transient import TimeOptions

    return TimeOptions(
        **{
            field: getattr(args, flag[2:].replace("-", "_"))
            for field, flag, *_ in TIME_OPTION_FLAGS
        }
    )


def add_transient_flags(p: argparse.ArgumentParser) -> None:
    """The flags of ``transient`` besides the cell's (``--H``, ``--Ri``, ``--Rs``, ``--Ro``,
    ``--Omega``, ``--d``) and the material's, which the parser adds."""
    from ..solve.transient import TimeOptions

    topt = TimeOptions()
    seconds = number_type("s")
    p.add_argument(
        "--t-end", type=seconds, default=1.0, metavar="S", help="end time in s (default 1)"
    )
    p.add_argument(
        "--protocol",
        choices=list(PROTOCOLS),
        default="start-up",
        help="start-up from rest at the cell's rate (default), or stop: from the steady "
        "flow (the steady solve of the dynamic2014 form), every rate brought to 0 linearly "
        "over --stop-time",
    )
    p.add_argument(
        "--stop-time",
        type=number_type("s", 0.0, lo_open=False),
        default=STOP_TIME,
        metavar="S",
        help=f"time in s over which --protocol stop brings the rates to 0, 0 for an impulsive "
        f"stop (default {STOP_TIME:g})",
    )
    p.add_argument(
        "--until-steady",
        action="store_true",
        help="stop at the first steady state (rates below steady_tol) and solve the steady "
        "problem from it; not steady by --t-end is a failed run",
    )
    p.add_argument(
        "--h-over-d",
        type=number_type(""),
        default=0.25,
        metavar="X",
        help="element size in grain diameters (default 0.25, the paper's)",
    )
    save = p.add_mutually_exclusive_group()
    save.add_argument(
        "--save-every",
        type=seconds,
        default=None,
        metavar="S",
        help="save the state every S seconds (default: at every accepted step)",
    )
    save.add_argument(
        "--save-times",
        type=seconds,
        nargs="+",
        default=None,
        metavar="S",
        help="save the state at these times in s, increasing in (0, t_end] (default: none, "
        "see --save-every)",
    )
    types = {"X": number_type(""), "S": seconds, "N": count_type}
    for field, flag, metavar, text in TIME_OPTION_FLAGS:
        default = getattr(topt, field)
        p.add_argument(
            flag, type=types[metavar], default=default, metavar=metavar, help=text.format(default)
        )
    p.add_argument(
        "--checkpoint",
        default=None,
        metavar="FILE.npz",
        help="write the integrator's state to FILE.npz every --checkpoint-every steps and at "
        "the end, to resume the run from it (default: no checkpoints)",
    )
    p.add_argument(
        "--checkpoint-every",
        type=count_type,
        default=10,
        metavar="N",
        help="accepted steps between two checkpoints (default 10)",
    )
    p.add_argument(
        "--resume",
        default=None,
        metavar="FILE.npz",
        help="continue the run of the same cell from its checkpoint FILE.npz (default: a new run)",
    )
    p.add_argument("--out", default="out", metavar="DIR", help="output directory (default ./out)")
    p.add_argument(
        "--vtu-series",
        action="store_true",
        help="also write the state at every saved time as VTU files with a ParaView .pvd "
        "index (one file per saved time: with the default saving, every step)",
    )
    p.add_argument(
        "--quiet", action="store_true", help="no progress line (simulated time, step) on stderr"
    )


def _save_times(args: argparse.Namespace) -> list[float] | None:
    if args.save_times is not None:
        return list(args.save_times)
    if args.save_every is not None:
        n = math.floor(args.t_end / args.save_every * (1 + 1e-12))
        times = [k * args.save_every for k in range(1, n + 1)]
        return times if times and times[-1] >= args.t_end * (1 - 1e-12) else [*times, args.t_end]
    return None


def write_transient_outputs(tr: Any, out: Any, stem: str, series: bool) -> list[str]:
    """The files of a flow in time besides its JSON record
    (:func:`~granular_fluidity.workflows.transient_outputs.write_transient_files`): the NPZ
    archive and the two figures, and with ``series`` the VTU series; returns their names in
    ``out``."""
    from ..workflows.transient_outputs import write_transient_files

    kinds = ("npz", "png", "vtu") if series else ("npz", "png")
    return [p.name for p in write_transient_files(tr, out, stem, kinds)]


def transient_command(args: argparse.Namespace) -> int:
    """The ``transient`` subcommand on the parsed ``args``; returns the exit status."""
    from ..flows.split_bottom import solve_split_bottom
    from ..flows.transient import transient_split_bottom
    from ..workflows.record_file import write_record

    d, material, mat = flow_inputs(args)
    if not args.Ri < args.Rs < args.Ro:
        raise UserError(f"--Rs must be in ({args.Ri:g}, {args.Ro:g}) mm, got {args.Rs:g}")
    stem = f"transient_split_bottom_d{args.d:g}_H{args.H:g}_t{args.t_end:g}"
    stem += named_flags(args, TRANSIENT_NAMED_FLAGS)
    cell = {**split_bottom_si(args, d), "h": args.h_over_d * d}
    time_options = time_options_of(args)
    run: dict[str, Any] = {
        "until_steady": args.until_steady,
        "save_times": _save_times(args),
        "time_options": time_options,
        "progress": not args.quiet,
        "checkpoint": args.checkpoint,
        "checkpoint_every": args.checkpoint_every,
        "resume": args.resume,
    }
    inputs = {**cell, "t_end": args.t_end, "protocol": args.protocol}
    if args.protocol == "stop":
        inputs["stop_time"] = args.stop_time
    with failure_recorded(args, f"{stem}.json", case_SI=inputs, material=mat):
        if args.protocol == "stop":
            ramp = args.stop_time
            run["drive"] = (lambda t: 0.0) if ramp == 0.0 else (lambda t: max(0.0, 1.0 - t / ramp))
            if args.resume is None:
                run["start"] = solve_split_bottom(**cell, form="dynamic2014", material=material)
        tr = transient_split_bottom(
            cell.pop("H"), cell.pop("d"), args.t_end, material=material, **cell, **run
        )
    print(tr.summary())
    ke = tr.kinetic_energy()
    print(
        f"kinetic energy {ke[0]:.4g} J at t = 0, {ke[-1]:.4g} J at t = {tr.t[-1]:.6g} s; "
        f"{len(tr.t)} states saved"
    )
    record = {**tr.to_dict(), "case_SI": inputs, "material": mat}
    record["kinetic_energy_J"] = ke
    if tr.steady is not None:
        fit = tr.steady.fit_erf()
        print(f"steady surface flow: R_c = {fit.R_c * 1e3:.3f} mm, W = {fit.W * 1e3:.3f} mm")
    out = outdir(args)
    write_record(out / f"{stem}.json", record)
    names = [f"{stem}.json", *write_transient_outputs(tr, out, stem, args.vtu_series)]
    print("wrote " + ", ".join(str(out / n) for n in names))
    return 0
