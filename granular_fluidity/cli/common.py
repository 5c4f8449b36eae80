"""What the subcommands share: the output directory and the file names, the solver options
and the material from the flags, the record of a failed solve, the writing of JSON records
and figures, and the package's error messages in the units of the command line."""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import re
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..model.materials import Material
from .parser import MATERIAL_FLAGS, UserError, build_parser

if TYPE_CHECKING:
    from matplotlib.figure import Figure, SubFigure

    from ..results.solution import Solution
    from ..solve.options import SolverOptions

__all__ = [
    "MM_COMMANDS",
    "check_out",
    "error_text",
    "failure_recorded",
    "flow_inputs",
    "in_mm",
    "material_json",
    "material_of",
    "named_flags",
    "outdir",
    "save_fig",
    "solver_options",
    "split_bottom_si",
    "write_flow_files",
    "wrote",
    "wrote_failure",
]


def check_out(args: argparse.Namespace) -> None:
    """Refuse an unusable --out before any solve (the directory is made after it)."""
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {str(out)!r} exists and is not a directory")


def outdir(args: argparse.Namespace) -> Path:
    """The output directory ``--out``, made if it does not exist."""
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise UserError(f"cannot create the output directory {str(out)!r}: {err.strerror}") from err
    return out


def solver_options(args: argparse.Namespace, **kw: Any) -> SolverOptions:
    """The SolverOptions of the solver flags, with ``kw`` on top."""
    from .. import SolverOptions

    return SolverOptions(
        verbose=not getattr(args, "quiet", True),
        max_iter=args.max_iter,
        linear_solver=args.linear_solver,
        **kw,
    )


def material_of(args: argparse.Namespace) -> Material:
    """The Material of the material flags (each flag checked when parsed)."""
    return Material(**{name: getattr(args, name) for name in MATERIAL_FLAGS})


def material_json(material: Material, d: float | None = None) -> dict:
    """Every field of ``material`` for the JSON outputs; ``d`` (m) is the grain size used."""
    return dataclasses.asdict(material if d is None else material.with_grain_size(d))


def flow_inputs(args: argparse.Namespace) -> tuple[float, Material, dict]:
    """What a subcommand that solves a flow starts from, once an unusable ``--out`` is refused
    (:func:`check_out`): the grain diameter ``d`` in m (``--d`` is in mm), the Material of the
    material flags (:func:`material_of`) and its record at that ``d`` (:func:`material_json`)."""
    check_out(args)
    d = args.d * 1e-3
    material = material_of(args)
    return d, material, material_json(material, d)


def split_bottom_si(args: argparse.Namespace, d: float) -> dict[str, float]:
    """The split-bottom cell of the flags as the keywords of
    :func:`~granular_fluidity.flows.split_bottom.solve_split_bottom`, in SI units and in this
    order: ``H`` (m; ``--H`` in mm), ``d`` (m, given), ``Ri``, ``Rs``, ``Ro`` (m; the flags in
    mm) and ``Omega`` (rad/s)."""
    return {
        "H": args.H * 1e-3,
        "d": d,
        "Ri": args.Ri * 1e-3,
        "Rs": args.Rs * 1e-3,
        "Ro": args.Ro * 1e-3,
        "Omega": args.Omega,
    }


def _name_value(value: Any) -> str:
    """A flag's value in a file name: a number as ``%g``, a list as its numbers joined by
    ``-``, a choice as it is."""
    if isinstance(value, str):
        return value
    if isinstance(value, (list, tuple)):
        return "-".join(f"{v:g}" for v in value)
    return f"{value:g}"


def named_flags(args: argparse.Namespace, labels: Mapping[str, str]) -> str:
    """The part of a subcommand's file names that tells its run from the default one: each
    flag of ``labels`` (``{dest: label}``, the flags that change the answer besides those
    the name always holds) and each material flag whose value differs from the
    subcommand's default, as ``_<label><value>`` in that order; empty when all are at their
    defaults. Runs of different cells into one directory so keep their files, and a rerun
    of the same cell replaces its own."""
    defaults = vars(build_parser().parse_args([args.command]))
    names = {**labels, **{m: m for m in MATERIAL_FLAGS}}
    return "".join(
        f"_{label}{_name_value(getattr(args, flag))}"
        for flag, label in names.items()
        if getattr(args, flag) != defaults[flag]
    )


def wrote_failure(path: Path) -> None:
    """Print that the record of a failed solve is in ``path``."""
    print(f"wrote {path} (the record of the failed solve)")


@contextlib.contextmanager
def failure_recorded(args: argparse.Namespace, name: str, **inputs: Any) -> Iterator[None]:
    """Around a solve: a :class:`~granular_fluidity.numerics.newton.SolverError` inside
    writes the record of the failed solve
    (:func:`~granular_fluidity.workflows.record_file.failed_solve_record` with ``inputs``,
    SI units) beside where the result would have gone, ``<--out>/<name>`` with its stem
    suffixed ``_failed`` (:func:`~granular_fluidity.workflows.record_file.failed_record_path`),
    says so, and goes on (the entry point makes it exit status 1 with what to try)."""
    from ..numerics.newton import SolverError
    from ..workflows.record_file import failed_record_path, failed_solve_record, write_record

    try:
        yield
    except SolverError as err:
        path = failed_record_path(outdir(args) / name)
        write_record(path, failed_solve_record(err, **inputs))
        wrote_failure(path)
        raise


def save_fig(fig: Figure | SubFigure, path: Path) -> None:
    """Save the whole figure ``fig`` as a PNG at ``path`` (130 dpi)."""
    from matplotlib.figure import Figure

    # every figure saved here is drawn without ``ax=``, so it is a whole Figure (the plotting
    # functions return a SubFigure only when they draw into one)
    assert isinstance(fig, Figure), type(fig)
    fig.savefig(path, dpi=130, bbox_inches="tight")


def write_flow_files(
    args: argparse.Namespace,
    stem: str,
    record: dict[str, Any],
    fig: Figure | SubFigure,
    sol: Solution | None = None,
) -> None:
    """Write one flow's outputs into ``--out``: the JSON ``record``, the figure ``fig`` and,
    given the solution ``sol``, its fields, as ``<stem>.json``, ``.png`` and ``.vtu``; print
    what was written."""
    from ..workflows.record_file import write_record

    out = outdir(args)
    write_record(out / f"{stem}.json", record)
    save_fig(fig, out / f"{stem}.png")
    if sol is None:
        print(f"wrote {out / stem}.json, .png")
        return
    sol.save(out / f"{stem}.vtu")
    print(f"wrote {out / stem}.json, .png, .vtu")


def wrote(out: Path, names: list[str]) -> None:
    """Print the files written into ``out``."""
    print("wrote " + ", ".join(str(out / n) for n in names))


#: The subcommands whose lengths the command line takes in millimetres and passes to the
#: package in metres (``sweep`` without ``--cases``; a cases file is in SI units).
MM_COMMANDS = (
    "split-bottom",
    "deep",
    "annular-shear",
    "linear-shear",
    "sweep",
    "incline",
    "transient",
)

_NUMBER = r"-?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?"
_END = r"(?:-?inf|" + _NUMBER + r")"
#: A length or a speed as the package writes it: ``0.02 m``, ``0.001 m/s`` (not m^2, m/s^2).
_UNIT_M = r"m(/s)?(?![\w/^])"
_METRES = re.compile(rf"(?<![\w.])({_NUMBER}) {_UNIT_M}")
#: A range of lengths and the value checked against it: ``in (0, 0.105) m ..., got 0.2``.
_RANGE = re.compile(
    rf"([\[(])({_END}), ({_END})([\])]) {_UNIT_M}([^,;]*?)(, got )({_NUMBER})(?![\w.])"
)
_RANGE_ALONE = re.compile(rf"([\[(])({_END}), ({_END})([\])]) {_UNIT_M}")
#: The package's reminder that its lengths are in metres (its users type them in Python).
_METRES_HINT = re.compile(r"\s*\(all lengths in metres[^)]*\)")
#: A value with a unit in a message: a number or a range followed by one.
_UNIT = re.compile(rf"(?:{_NUMBER}|[\])]) (?:m|m/s|rad/s|Pa|kg/m\^3|m/s\^2|N m|N/m)(?![\w/^])")


def _mm(text: str) -> str:
    if "inf" in text:
        return text
    return f"{float(text) * 1e3:.6g}"


def in_mm(message: str) -> str:
    """``message`` of the package with its lengths in mm and its speeds in mm/s (``0.02 m``
    -> ``20 mm``; ranges, and the value checked against one, too), for a subcommand that
    took them so."""
    message = _METRES_HINT.sub("", message)
    message = _RANGE.sub(
        lambda m: f"{m[1]}{_mm(m[2])}, {_mm(m[3])}{m[4]} mm{m[5] or ''}{m[6]}{m[7]}{_mm(m[8])}",
        message,
    )
    message = _RANGE_ALONE.sub(
        lambda m: f"{m[1]}{_mm(m[2])}, {_mm(m[3])}{m[4]} mm{m[5] or ''}", message
    )
    return _METRES.sub(lambda m: f"{_mm(m[1])} mm{m[2] or ''}", message)


def error_text(message: str, args: argparse.Namespace) -> str:
    """The one line of the package's InputError ``message`` on the command line: in mm where
    the subcommand took its lengths in mm, else as the package says it (SI units, as in the
    case, cases and CSV files), with a note on the units only if it gives a value with a
    unit."""
    message = " ".join(message.split())
    if args.command in MM_COMMANDS and getattr(args, "cases", None) is None:
        return in_mm(message)
    if _UNIT.search(message):
        return f"{message} (values in SI units: lengths in m)"
    return message
