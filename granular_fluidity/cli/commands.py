"""The ``granular-fluidity`` command line.

Subcommands (``granular-fluidity SUBCOMMAND --help`` lists every flag with its unit):

* ``split-bottom``  one shallow (or deep, ``--Ri 0``) split-bottom cell (Figs. 1-3)
* ``deep``          deep split-bottom cells without inner wall, omega_p against H/R_s (Fig. 3)
* ``annular-shear`` annular shear, the velocity decay from the rotating wall (Fig. 4A)
* ``linear-shear``  linear shear with gravity under a moving plate (Fig. 4B)
* ``sweep``         a table of shallow split-bottom cells, R_c and W against H and d (Fig. 2),
  or the split-bottom and mesh cells of a cases file (``--cases FILE``: a JSON list or TOML
  ``[[case]]`` tables, SI units, as :func:`granular_fluidity.workflows.sweep.sweep` takes them)
* ``calibrate``     fit A, mu_s, ... to measured surface flows from a CSV file (issue 12)
* ``run``           a cell from a TOML case file: a mesh file or a named shape, conditions by
  tag, material, solver and outputs (:mod:`granular_fluidity.workflows.case_file`; SI units there)

Lengths on the command line are in millimetres (the help says so); everything inside the
package is SI (and in ``run``'s case file, whose ``[material]`` section gives the material).
Every other subcommand takes the material as flags, one per
:class:`~granular_fluidity.Material` field (``--mu-s``, ``--b``, ``--A``, ``--rho-s``,
``--phi``; the field ``d`` is the ``--d`` flag), defaulting to
:data:`~granular_fluidity.GLASS_BEADS` and checked against the ranges the dataclass checks
(:data:`~granular_fluidity.model.materials.FIELD_RANGES`). Each subcommand writes to ``--out DIR``
a JSON summary (units in the key names, the material used under ``"material"``), a PNG and
the fields as .vtu (``sweep``: the records JSON, the W-H PNG and one JSON per case under
``DIR/cases``, each case's material in its ``"case"``). ``sweep`` shows a progress bar (tqdm:
rate and time left) on stderr when stderr is a terminal, and prints one line per case either
way.

Exit status, with a one-line message on stderr unless said otherwise:

* 0 on success;
* 1 when a solve does not converge;
* 2 for the user's mistake: a bad flag value (argparse) or an
  :class:`~granular_fluidity.InputError` from the package's validation;
* 70 (``EX_SOFTWARE``) for any other exception: a bug in the package, shown with its
  traceback and a request to report it;
* 130 when interrupted (Ctrl-C).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
import traceback
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn, TextIO

from .._validate import InputError
from ..model.materials import GLASS_BEADS, Material, check_field, field_range_text

if TYPE_CHECKING:
    from matplotlib.figure import Figure, SubFigure

    from ..solve.options import SolverOptions

__all__ = ["main", "build_parser", "EXIT_BUG", "ISSUES_URL"]

_PROG = "granular-fluidity"

#: Exit status of an unexpected exception, a bug in the package (sysexits.h EX_SOFTWARE).
EXIT_BUG = 70

#: Where to report a bug (placeholder: the project's issue tracker once it is public).
ISSUES_URL = "https://github.com/OWNER/granular-fluidity/issues"


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, exit status 2, no traceback
        self.exit(2, f"{self.prog}: error: {' '.join(str(message).split())}\n")


class _UserError(InputError):
    """A bad combination of flag values found after parsing (exit status 2); its message is
    in the command line's units."""


#: The ``action`` of a flag: an argparse action name or class.
_Action = str | type[argparse.Action]

#: What a ``sweep`` flag that builds the table of cases and ``--cases`` say when both are given.
_CASES_WHOLE = "a cases file gives every case whole; only --workers and --out go with it"


class _TableFlag(argparse.Action):
    """``store`` for a ``sweep`` flag that builds the table of cases (``--d``, ``--H``, the
    cell, solver and material flags): refused with ``--cases``, in either order, and noted in
    ``table_flags`` for ``--cases`` to refuse."""

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: str | Sequence[Any] | None,
        option_string: str | None = None,
    ) -> None:
        if getattr(namespace, "cases", None) is not None:
            parser.error(
                f"argument {option_string}: not allowed with argument --cases ({_CASES_WHOLE})"
            )
        setattr(namespace, self.dest, values)
        namespace.table_flags = (*getattr(namespace, "table_flags", ()), option_string)


class _CasesFlag(argparse.Action):
    """``store`` for ``sweep --cases``: refused after a flag that builds the table."""

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: str | Sequence[Any] | None,
        option_string: str | None = None,
    ) -> None:
        given = getattr(namespace, "table_flags", ())
        if given:
            parser.error(f"argument --cases: not allowed with argument {given[0]} ({_CASES_WHOLE})")
        setattr(namespace, self.dest, values)


# ------------------------------------------------------------------------------ flag types
def _number(unit: str, lo: float | None = 0.0, lo_open: bool = True) -> Callable[[str], float]:
    """An argparse type: a finite float ``> lo`` (``>= lo`` unless ``lo_open``)."""

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected a number{unit and ' in ' + unit}, got {text!r}"
            ) from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
        if lo is not None and (v < lo or (lo_open and v == lo)):
            op = ">" if lo_open else ">="
            raise argparse.ArgumentTypeError(
                f"must be {op} {lo:g}{unit and ' ' + unit}, got {text!r}"
            )
        return v

    parse.__name__ = "number"
    return parse


def _count(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text!r}")
    return v


_POS_MM = _number("mm")
_NONNEG_MM = _number("mm", lo_open=False)

#: Help text of each material flag (the range and the default come from materials.py).
_MATERIAL_HELP = {
    "mu_s": "static friction coefficient mu_s",
    "b": "slope b of the local rheology (Eq. 1)",
    "A": "nonlocal amplitude A (Eq. 4), the model's fitted parameter",
    "rho_s": "grain density rho_s",
    "phi": "packing fraction phi (bulk density phi rho_s)",
}

#: Material fields that have their own flag: all but ``d``, which is the ``--d`` flag (mm).
_MATERIAL_FLAGS = tuple(f.name for f in dataclasses.fields(Material) if f.name != "d")


def _material_value(name: str) -> Callable[[str], float]:
    """An argparse type: a number checked as the Material field ``name`` is checked."""

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        try:
            return check_field(name, v)
        except InputError as err:
            raise argparse.ArgumentTypeError(str(err)) from None

    parse.__name__ = name
    return parse


def _material_flags(p: argparse.ArgumentParser, action: _Action = "store") -> None:
    """One flag per Material field (``--mu-s``, ``--b``, ``--A``, ``--rho-s``, ``--phi``),
    defaults from GLASS_BEADS; ``action`` stores each (``_TableFlag`` for ``sweep``)."""
    g = p.add_argument_group("material (default: glass beads, Henann & Kamrin 2013)")
    for name in _MATERIAL_FLAGS:
        default = getattr(GLASS_BEADS, name)
        g.add_argument(
            "--" + name.replace("_", "-"),
            action=action,
            dest=name,
            type=_material_value(name),
            default=default,
            metavar="X",
            help=f"{_MATERIAL_HELP.get(name, name)}, in {field_range_text(name)} "
            f"(default {default:g})",
        )


def _common(
    p: argparse.ArgumentParser,
    *,
    d: float = 1.2,
    max_iter: int = 100,
    h_over_d: float | None = 0.25,
    h_help: str = "element size in grain diameters (default 0.25, the paper's)",
) -> None:
    """The flags of a single-solve subcommand: grain size, solver flags, output."""
    p.add_argument(
        "--d", type=_POS_MM, default=d, metavar="MM", help=f"grain diameter in mm (default {d:g})"
    )
    _solve_flags(p, max_iter=max_iter, h_over_d=h_over_d, h_help=h_help)
    _material_flags(p)
    p.add_argument("--out", default="out", metavar="DIR", help="output directory (default ./out)")
    p.add_argument("--quiet", action="store_true", help="do not print Newton iterations")


def _solve_flags(
    p: argparse.ArgumentParser,
    *,
    max_iter: int = 100,
    h_over_d: float | None = 0.25,
    h_help: str = "element size in grain diameters (default 0.25, the paper's)",
    action: _Action = "store",
) -> None:
    """Fluidity form, mesh size and nonlinear/linear solver flags (stored by ``action``)."""
    from ..model.rheology import FORMS
    from ..numerics.linear import LINEAR_SOLVERS
    from ..solve.options import SolverOptions

    p.add_argument(
        "--form",
        action=action,
        choices=list(FORMS),
        default="pnas2013",
        help="fluidity equation (default pnas2013, the paper's)",
    )
    p.add_argument(
        "--h-over-d",
        action=action,
        type=_number(""),
        default=h_over_d,
        metavar="X",
        help=h_help,
    )
    p.add_argument(
        "--max-iter",
        action=action,
        type=_count,
        default=max_iter,
        metavar="N",
        help=f"maximum number of Newton iterations per solve (default {max_iter})",
    )
    p.add_argument(
        "--linear-solver",
        action=action,
        choices=list(LINEAR_SOLVERS),
        default="auto",
        help="linear solver of the Newton steps: sparse LU (direct), AMG-"
        "preconditioned GMRES (amg), or auto (LU up to "
        f"{SolverOptions.amg_threshold:,} unknowns, AMG above; default)",
    )


def _split_cell_flags(
    p: argparse.ArgumentParser,
    *,
    inner_wall: bool = True,
    Rs: float = 85.0,
    action: _Action = "store",
) -> None:
    """Geometry and rotation of a split-bottom cell, in mm and rad/s (stored by ``action``)."""
    if inner_wall:
        p.add_argument(
            "--Ri",
            action=action,
            type=_NONNEG_MM,
            default=65.0,
            metavar="MM",
            help="inner wall radius in mm, 0 = none (default 65)",
        )
    p.add_argument(
        "--Rs",
        action=action,
        type=_POS_MM,
        default=Rs,
        metavar="MM",
        help=f"split radius in mm (default {Rs:g})",
    )
    p.add_argument(
        "--Ro",
        action=action,
        type=_POS_MM,
        default=105.0,
        metavar="MM",
        help="outer wall radius in mm (default 105)",
    )
    p.add_argument(
        "--Omega",
        action=action,
        type=_number("rad/s"),
        default=0.16,
        metavar="RAD_S",
        help="rotation rate in rad/s (default 0.16)",
    )


#: The end of ``sweep --help``: the two formats of a ``--cases`` file, by example (the same
#: two cases; tests/test_cli.py checks that they read as the same cases). Read as
#: reStructuredText by the docs (sphinx-argparse) and printed as is by ``--help``.
_CASES_EPILOG = """\
A cases file (--cases FILE, SI units) as JSON, FILE.json::

  [
    {"H": 0.02, "d": 0.0012, "h": 0.0003},
    {"mesh": {"shape": "channel", "H": 0.02, "width": 0.04, "V": 0.001, "h": 0.004},
     "material": {"d": 0.002, "A": 0.6},
     "solve": {"element": "P1"}}
  ]

or as TOML, FILE.toml::

  [[case]]            # a split-bottom cell: keyword arguments of solve_split_bottom
  H = 0.02            # fill height (m)
  d = 0.0012          # grain diameter (m)
  h = 0.0003          # element size (m)

  [[case]]            # a mesh cell: the tables of a case file ([mesh], [boundaries],
  [case.mesh]         #   [material], [solve], [output]), each as [case.<table>]
  shape = "channel"   # or file = "cell.msh" (relative to FILE), kind, rate
  H = 0.02
  width = 0.04
  V = 0.001
  h = 0.004
  [case.material]
  d = 0.002
  A = 0.6
  [case.solve]
  element = "P1"
"""


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``granular-fluidity``."""
    ap = _Parser(
        prog=_PROG,
        description="Nonlocal granular fluidity model (Henann & Kamrin, PNAS 2013). "
        "Lengths in mm, rates in rad/s.",
    )
    sub = ap.add_subparsers(
        dest="command", required=True, parser_class=_Parser, metavar="SUBCOMMAND"
    )

    sb = sub.add_parser(
        "split-bottom",
        help="shallow or deep split-bottom cell (Figs. 1-3)",
        description="One split-bottom cell: inner wall and floor r < Rs fixed, "
        "outer wall and floor r > Rs rotating at Omega, free top.",
    )
    sb.add_argument(
        "--H", type=_POS_MM, default=20.0, metavar="MM", help="fill height in mm (default 20)"
    )
    _split_cell_flags(sb)
    _common(sb)

    dp = sub.add_parser(
        "deep",
        help="deep split-bottom cells without inner wall: omega_p vs H/Rs (Fig. 3)",
        description="Split-bottom cells with no inner wall (Ri = 0), one per "
        "fill height; reports omega_p = omega(r=0, z=H).",
    )
    dp.add_argument(
        "--H",
        type=_POS_MM,
        nargs="+",
        default=[68.0],
        metavar="MM",
        help="fill height(s) in mm (default 68; the paper: 48-78 for Rs = 95, 40-52 for Rs = 65)",
    )
    _split_cell_flags(dp, inner_wall=False, Rs=95.0)
    _common(dp, max_iter=400)

    an = sub.add_parser(
        "annular-shear",
        help="annular shear: velocity decay from the rotating inner wall (Fig. 4A)",
        description="Rough inner wall rotating at Omega, rough fixed outer "
        "wall, smooth floor, free top (Losert et al.'s cell).",
    )
    an.add_argument(
        "--Ri",
        type=_POS_MM,
        default=51.0,
        metavar="MM",
        help="inner (rotating) wall radius in mm (default 51)",
    )
    an.add_argument(
        "--Ro",
        type=_POS_MM,
        default=63.0,
        metavar="MM",
        help="outer (fixed) wall radius in mm (default 63)",
    )
    an.add_argument(
        "--H", type=_POS_MM, default=10.0, metavar="MM", help="fill height in mm (default 10)"
    )
    an.add_argument(
        "--Omega",
        type=_number("rad/s"),
        default=1e-4,
        metavar="RAD_S",
        help="inner-wall rotation rate in rad/s (default 1e-4, the slow, rate-independent regime)",
    )
    an.add_argument(
        "--G",
        type=_number("m/s^2", lo_open=False),
        default=9.81,
        metavar="M_S2",
        help="gravitational acceleration in m/s^2 (default 9.81)",
    )
    _common(an, d=0.75)

    ls = sub.add_parser(
        "linear-shear",
        help="linear shear with gravity under a moving plate (Fig. 4B)",
        description="A planar layer on a fixed rough bottom, sheared by a "
        "rough plate moving at V and pressing with p_top.",
    )
    ls.add_argument(
        "--depth",
        type=_POS_MM,
        default=10.0,
        metavar="MM",
        help="layer depth in mm (default 10, the paper's)",
    )
    ls.add_argument(
        "--p-top",
        type=_number("Pa"),
        default=None,
        metavar="PA",
        help="plate pressure in Pa (default 6.67 phi rho_s G d)",
    )
    ls.add_argument(
        "--V",
        type=_number("mm/s"),
        default=None,
        metavar="MM_S",
        help="plate speed in mm/s (default 1e-3 sqrt(G d), slow flow)",
    )
    ls.add_argument(
        "--G",
        type=_number("m/s^2", lo_open=False),
        default=9.81,
        metavar="M_S2",
        help="gravitational acceleration in m/s^2 (default 9.81; "
        "0 = plane Couette, then --p-top and --V are needed)",
    )
    _common(
        ls,
        d=1.0,
        h_over_d=None,
        h_help="element size in grain diameters (default: min(depth/100, 0.25 d), the "
        "paper's 100 elements)",
    )

    sw = sub.add_parser(
        "sweep",
        help="table of shallow split-bottom cells: R_c and W vs H and d (Fig. 2); or the "
        "split-bottom and mesh cells of a cases file",
        description="Every (d, H) with H/d >= 5 in a shallow split-bottom cell (--d, --H and "
        "the cell, solver and material flags), or the cases of a file (--cases, SI units): "
        "split-bottom cells and mesh cells, mixed. One JSON per case under DIR/cases (a rerun "
        "resumes), then the records, the table of R_c and W of the split-bottom cases and "
        "their W-H plot.",
        epilog=_CASES_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sw.set_defaults(table_flags=())
    sw.add_argument(
        "--cases",
        action=_CasesFlag,
        default=None,
        metavar="FILE",
        help="sweep the cases of FILE instead of the --d/--H table: FILE.json, a JSON list of "
        "objects, or FILE.toml, one [[case]] table per case (examples below). Values in SI "
        "units, as granular_fluidity.workflows.sweep.sweep takes them. A case with a mesh table (or "
        "boundaries, solve, output) is a mesh cell: the tables of a case file (see run; its "
        "[output] takes only erf_fit and points; a relative mesh-file path is relative to "
        "FILE's directory). Any other case is the keyword arguments of solve_split_bottom (H and d "
        "required, the others default to the paper's cell and glass beads). Every case is "
        "checked before any is solved; errors name a case as cases[i], counting from 0 in "
        "the order of FILE. Not allowed with --d, --H or the cell, solver and material flags "
        "(each case gives its own); --workers and --out apply",
    )
    sw.add_argument(
        "--d",
        action=_TableFlag,
        type=_POS_MM,
        nargs="+",
        default=[0.35, 0.8, 1.2, 2.2],
        metavar="MM",
        help="grain diameters in mm (default 0.35 0.8 1.2 2.2)",
    )
    sw.add_argument(
        "--H",
        action=_TableFlag,
        type=_POS_MM,
        nargs="+",
        default=[5, 10, 15, 20, 25, 30, 35],
        metavar="MM",
        help="fill heights in mm (default 5 10 ... 35)",
    )
    _split_cell_flags(sw, action=_TableFlag)
    _solve_flags(sw, action=_TableFlag)
    _material_flags(sw, action=_TableFlag)
    sw.add_argument(
        "--workers",
        type=_count,
        default=None,
        metavar="N",
        help="worker processes (default: all cores; 1 = in this process)",
    )
    sw.add_argument("--out", default="out", metavar="DIR", help="output directory (default ./out)")

    rn = sub.add_parser(
        "run",
        help="a cell described by a case file (TOML): a mesh file or a "
        "named shape, conditions by tag, material, solver, outputs",
        description="Solve the mesh cell of a TOML case file (SI units; see "
        "granular_fluidity.workflows.case_file for its sections) and write "
        "the outputs it asks for.",
    )
    rn.add_argument("case", metavar="CASE.toml", help="the case file")
    rn.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="output directory (default: [output] directory of the case file, relative to it)",
    )
    rn.add_argument("--quiet", action="store_true", help="do not print Newton iterations")

    from ..calibration.calibrate import CALIBRATION_PARAMETERS

    ca = sub.add_parser(
        "calibrate",
        help="fit material parameters (A, mu_s, ...) to measured surface flows in a CSV file",
        description="Fit material parameters to the surface flows of split-"
        "bottom cells read from a CSV file (SI units; columns: "
        "granular_fluidity.calibration.calibrate.CSV_COLUMNS). The material "
        "flags give the start values of the fitted parameters and "
        "the values of the others. One line per evaluation (each "
        "solves every cell), then the table of fitted values.",
    )
    ca.add_argument("data", metavar="DATA.csv", help="the measured surface flows")
    ca.add_argument(
        "--params",
        nargs="+",
        choices=list(CALIBRATION_PARAMETERS),
        default=["A"],
        metavar="NAME",
        help=f"parameters to fit, among {', '.join(CALIBRATION_PARAMETERS)} (default A)",
    )
    ca.add_argument(
        "--max-nfev",
        type=_count,
        default=50,
        metavar="N",
        help="maximum number of evaluations (default 50)",
    )
    _solve_flags(
        ca,
        h_help="element size in grain diameters for the cells whose rows give "
        "no h (default 0.25, the paper's)",
    )
    _material_flags(ca)
    ca.add_argument("--out", default="out", metavar="DIR", help="output directory (default ./out)")
    return ap


# ------------------------------------------------------------------------------ helpers
def _check_out(args: argparse.Namespace) -> None:
    """Refuse an unusable --out before any solve (the directory is made after it)."""
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise _UserError(f"--out {str(out)!r} exists and is not a directory")


def _outdir(args: argparse.Namespace) -> Path:
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise _UserError(
            f"cannot create the output directory {str(out)!r}: {err.strerror}"
        ) from err
    return out


def _options(args: argparse.Namespace, **kw: Any) -> SolverOptions:
    from .. import SolverOptions

    return SolverOptions(
        verbose=not getattr(args, "quiet", True),
        max_iter=args.max_iter,
        linear_solver=args.linear_solver,
        **kw,
    )


def _material(args: argparse.Namespace) -> Material:
    """The Material of the material flags (each flag checked when parsed)."""
    return Material(**{name: getattr(args, name) for name in _MATERIAL_FLAGS})


def _material_json(material: Material, d: float | None = None) -> dict:
    """Every field of ``material`` for the JSON outputs; ``d`` (m) is the grain size used."""
    return dataclasses.asdict(material if d is None else material.with_grain_size(d))


def _write_json(path: Path, obj: Any) -> None:
    """Strict JSON (numpy values converted, non-finite values as null)."""
    from ..results.solution import to_jsonable

    path.write_text(json.dumps(to_jsonable(obj), indent=2, allow_nan=False))


def _save_fig(fig: Figure | SubFigure, path: Path) -> None:
    from matplotlib.figure import Figure

    # every figure saved here is drawn without ``ax=``, so it is a whole Figure (the plotting
    # functions return a SubFigure only when they draw into one)
    assert isinstance(fig, Figure), type(fig)
    fig.savefig(path, dpi=130, bbox_inches="tight")


def _wrote(out: Path, names: list[str]) -> None:
    print("wrote " + ", ".join(str(out / n) for n in names))


# ------------------------------------------------------------------------------ subcommands
def _split_bottom(args: argparse.Namespace) -> int:
    from .. import solve_split_bottom
    from ..plotting.fields import plot_omega_rz

    _check_out(args)
    d = args.d * 1e-3
    material = _material(args)
    sol = solve_split_bottom(
        H=args.H * 1e-3,
        d=d,
        Ri=args.Ri * 1e-3,
        Rs=args.Rs * 1e-3,
        Ro=args.Ro * 1e-3,
        Omega=args.Omega,
        material=material,
        form=args.form,
        h=args.h_over_d * d,
        options=_options(args),
    )
    print(sol.summary())
    out = _outdir(args)
    stem = f"split_bottom_d{args.d:g}_H{args.H:g}_{args.form}"
    _write_json(out / f"{stem}.json", {**sol.to_dict(), "material": _material_json(material, d)})
    _save_fig(plot_omega_rz(sol), out / f"{stem}.png")
    sol.save(out / f"{stem}.vtu")
    print(f"wrote {out / stem}.json, .png, .vtu")
    return 0


def _deep(args: argparse.Namespace) -> int:
    from ..flows.height_sweeps import deep_split_bottom_sweep
    from ..plotting.axes import figure_grid
    from ..plotting.fields import plot_omega_rz
    from ..plotting.surface import plot_omega_p

    if not args.Rs < args.Ro:
        raise _UserError(f"--Rs must be below --Ro = {args.Ro:g} mm, got {args.Rs:g}")
    material = _material(args)
    out = _outdir(args)
    d = args.d * 1e-3
    Rs = args.Rs * 1e-3
    opt = _options(args)
    points: list[dict[str, Any]] = []
    sols, names = [], []
    stem = f"deep_Rs{args.Rs:g}_d{args.d:g}_{args.form}"
    n = len(args.H)
    for k, H in enumerate(args.H, 1):
        print(
            f"[{k}/{n}] deep split-bottom cell Rs = {args.Rs:g} mm, H = {H:g} mm "
            f"(H/Rs = {H / args.Rs:.3f})",
            flush=True,
        )
        (p,) = deep_split_bottom_sweep(
            Rs,
            [H * 1e-3],
            d,
            Ro=args.Ro * 1e-3,
            Omega=args.Omega,
            h=args.h_over_d * d,
            form=args.form,
            material=material,
            options=opt,
            keep_solutions=True,
        )
        sol = p.solution
        assert sol is not None  # keep_solutions=True
        print(
            f"  {sol.message}, {sol.iterations_text}, {sol.wall_time:.1f} s, "
            f"{sol.disc.N} nodes: omega_p = {p.omega_p:.4f}, torque on the rotating part "
            f"{p.torque_rotating:.4g} N m",
            flush=True,
        )
        vtu = f"{stem}_H{H:g}.vtu"
        sol.save(out / vtu)
        names.append(vtu)
        sols.append(sol)
        points.append(
            {
                "Rs_m": p.Rs,
                "H_m": p.H,
                "H_over_Rs": p.H_over_Rs,
                "omega_p": p.omega_p,
                "converged": p.converged,
                "iterations": p.iterations,
                "wall_time_s": p.wall_time,
                "torque_rotating_Nm": p.torque_rotating,
                "message": p.message,
                "h_m": p.h,
            }
        )
    print("   H (mm)   H/Rs    omega_p")
    for q in points:
        print(f"  {q['H_m'] * 1e3:7.2f}  {q['H_over_Rs']:6.3f}  {q['omega_p']:8.4f}")
    summary = {
        "case": "deep_split_bottom",
        "Ri_m": 0.0,
        "Rs_m": Rs,
        "Ro_m": args.Ro * 1e-3,
        "Omega_rad_s": args.Omega,
        "d_m": d,
        "h_m": args.h_over_d * d,
        "form": args.form,
        "material": _material_json(material, d),
        "points": points,
        "solutions": [s.to_dict() for s in sols],
    }
    _write_json(out / f"{stem}.json", summary)
    ncol = n + (1 if n > 1 else 0)
    fig, axes = figure_grid(1, ncol, figsize=(5.5 * ncol, 4.6))
    for ax, sol in zip(axes[0], sols):
        plot_omega_rz(sol, ax=ax)
    if n > 1:
        plot_omega_p(points, ax=axes[0, -1])
    _save_fig(fig, out / f"{stem}.png")
    _wrote(out, [f"{stem}.json", f"{stem}.png", *names])
    return 0


def _annular_shear(args: argparse.Namespace) -> int:
    from ..flows.annular_shear import solve_annular_shear
    from ..plotting.shear import plot_annular_shear

    if not args.Ri < args.Ro:
        raise _UserError(f"--Ro must be above --Ri = {args.Ri:g} mm, got {args.Ro:g}")
    _check_out(args)
    d = args.d * 1e-3
    material = _material(args)
    res = solve_annular_shear(
        Ri=args.Ri * 1e-3,
        Ro=args.Ro * 1e-3,
        H=args.H * 1e-3,
        d=d,
        Omega=args.Omega,
        material=material,
        form=args.form,
        h=args.h_over_d * d,
        G=args.G,
        options=_options(args),
    )
    sol = res.solution
    print(
        f"annular shear Ri = {args.Ri:g} mm, Ro = {args.Ro:g} mm, H = {args.H:g} mm, "
        f"d = {args.d:g} mm, Omega = {args.Omega:g} rad/s: {sol.message}, "
        f"{sol.iterations_text}, {sol.wall_time:.2f} s"
    )
    print(
        f"decay length of v_theta/(Omega Ri): {res.decay_length:.3f} d at mid-height, "
        f"{res.decay_length_surface:.3f} d at the surface"
    )
    summary = sol.to_dict()
    summary.update(
        {
            "G_m_s2": args.G,
            "material": _material_json(material, d),
            "torque_inner_wall_Nm": sol.torque("rotating"),
            "decay_length_mid_d": res.decay_length,
            "decay_length_surface_d": res.decay_length_surface,
            "fit_window_v_over_wall_speed": list(res.fit_window),
            "distance_from_inner_wall_mid_d": res.x_mid,
            "v_over_wall_speed_mid": res.v_mid,
            "distance_from_inner_wall_surface_d": res.x_surface,
            "v_over_wall_speed_surface": res.v_surface,
        }
    )
    out = _outdir(args)
    stem = f"annular_shear_d{args.d:g}_{args.form}"
    _write_json(out / f"{stem}.json", summary)
    _save_fig(plot_annular_shear(res), out / f"{stem}.png")
    sol.save(out / f"{stem}.vtu")
    _wrote(out, [f"{stem}.json", f"{stem}.png", f"{stem}.vtu"])
    return 0


def _linear_shear(args: argparse.Namespace) -> int:
    from ..flows.linear_shear import solve_linear_shear
    from ..plotting.shear import plot_linear_shear

    _check_out(args)
    d = args.d * 1e-3
    depth = args.depth * 1e-3
    h = None if args.h_over_d is None else args.h_over_d * d
    V = None if args.V is None else args.V * 1e-3
    material = _material(args)
    res = solve_linear_shear(
        depth,
        d,
        p_top=args.p_top,
        V=V,
        G=args.G,
        material=material,
        form=args.form,
        h=h,
        options=_options(args),
    )
    sol = res.solution
    print(
        f"linear shear depth = {args.depth:g} mm, d = {args.d:g} mm, p_top = "
        f"{res.p_top:.4g} Pa, V = {res.V * 1e3:.4g} mm/s, G = {args.G:g} m/s^2: "
        f"{sol.message}, {sol.iterations_text}, {sol.wall_time:.2f} s"
    )
    print(
        f"shear stress {res.tau:.4g} Pa, mu at the plate {res.mu_plate:.4f}, decay length "
        f"of v/V {res.decay_length:.3f} d"
    )
    summary = sol.to_dict()
    summary.update(
        {
            "material": _material_json(material, d),
            "tau_Pa": res.tau,
            "mu_plate": res.mu_plate,
            "decay_length_d": res.decay_length,
            "fit_window_v_over_V": list(res.fit_window),
            "depth_below_plate_d": res.y,
            "v_over_V": res.v,
            "g_per_s": res.g,
            "mu": res.mu,
            "P_Pa": res.P,
        }
    )
    out = _outdir(args)
    stem = f"linear_shear_d{args.d:g}_depth{args.depth:g}_{args.form}"
    _write_json(out / f"{stem}.json", summary)
    _save_fig(plot_linear_shear(res), out / f"{stem}.png")
    sol.save(out / f"{stem}.vtu")
    _wrote(out, [f"{stem}.json", f"{stem}.png", f"{stem}.vtu"])
    return 0


def _read_cases(name: str) -> list[dict[str, Any]]:
    """The cases of a ``--cases`` file (see ``_CASES_EPILOG``): a JSON list of objects or the
    ``[[case]]`` tables of a TOML file, each a dict; a relative mesh-file path made relative to
    the file's directory. Raises :class:`_UserError` (one line naming the file) for a file that
    cannot be read or is not such a list; the cases themselves are checked by the sweep."""
    path = Path(name)
    where = f"--cases {name!r}"
    suffix = path.suffix.lower()
    if suffix not in (".json", ".toml"):
        raise _UserError(
            f"{where}: the file must be FILE.json (a JSON list of case objects) or FILE.toml "
            f"(one [[case]] table per case), got the suffix {path.suffix!r}"
        )
    try:
        text = path.read_bytes().decode("utf-8")
    except OSError as err:
        raise _UserError(f"{where}: cannot read the file: {err.strerror or err}") from None
    except UnicodeDecodeError as err:
        raise _UserError(f"{where}: not UTF-8 text: {err}") from None
    cases: object
    if suffix == ".json":
        try:
            cases = json.loads(text)
        except ValueError as err:
            raise _UserError(f"{where}: not valid JSON: {err}") from None
        if not isinstance(cases, list):
            raise _UserError(
                f"{where}: a JSON cases file holds a list of case objects, [{{...}}, ...], "
                f"got {_json_kind(cases)}"
            )
        kind = "an object"
    else:
        if sys.version_info >= (3, 11):
            import tomllib
        else:  # Python < 3.11
            import tomli as tomllib
        try:
            doc = tomllib.loads(text)
        except ValueError as err:  # tomllib.TOMLDecodeError
            raise _UserError(f"{where}: not valid TOML: {err}") from None
        other = [k for k in doc if k != "case"]
        if other:
            raise _UserError(
                f"{where}: unknown top-level key(s) {', '.join(map(repr, other))}: a TOML "
                "cases file holds only [[case]] tables"
            )
        cases = doc.get("case")
        if not isinstance(cases, list):
            raise _UserError(
                f"{where}: a TOML cases file holds one [[case]] table per case, got "
                + (
                    "none"
                    if cases is None
                    else "a single [case] table"
                    if isinstance(cases, dict)
                    else f"case = {cases!r}"
                )
            )
        kind = "a [[case]] table"
    if not cases:
        raise _UserError(f"{where}: the file holds no cases")
    base = path.resolve().parent
    out = []
    for i, case in enumerate(cases):
        if not isinstance(case, dict):
            raise _UserError(f"{where}: cases[{i}] must be {kind}, got {case!r}")
        mesh = case.get("mesh")
        if isinstance(mesh, dict) and _relative_path(mesh.get("file")):
            case = {**case, "mesh": {**mesh, "file": str(base / mesh["file"])}}
        out.append(case)
    return out


def _relative_path(value: object) -> bool:
    return isinstance(value, str) and not Path(value).is_absolute()


def _json_kind(value: object) -> str:
    """What a JSON value is, in JSON's words."""
    if isinstance(value, dict):
        return "an object"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, bool) or value is None:
        return json.dumps(value)
    return "a number"


def _check_cases(name: str, cases: list[dict[str, Any]]) -> None:
    """Check each case as the sweep will (:func:`~granular_fluidity.workflows.cases.case_id`), so
    that a bad case, whose error the sweep raises as a TypeError or a ValueError, is the
    user's mistake (exit status 2, values in SI units), not a bug; a mesh case's shape is
    meshed, and checked, by the sweep."""
    from ..workflows.cases import case_id

    for i, case in enumerate(cases):
        try:
            case_id(case)
        except (TypeError, ValueError) as err:  # InputError is a ValueError
            msg = " ".join(str(err).split()).removeprefix("case: ")
            raise InputError(f"--cases {name!r}: cases[{i}]: {msg}") from None


def _table_cases(args: argparse.Namespace, material: Material) -> list[dict[str, Any]]:
    """The sweep's cases from --d, --H and the cell, solver and material flags, in SI units."""
    # the material is part of each case, hence of its id: a rerun with another material
    # solves again instead of resuming from the first material's files
    cases = [
        {
            "H": H * 1e-3,
            "d": d * 1e-3,
            "h": args.h_over_d * d * 1e-3,
            "form": args.form,
            "Ri": args.Ri * 1e-3,
            "Rs": args.Rs * 1e-3,
            "Ro": args.Ro * 1e-3,
            "Omega": args.Omega,
            "material": _material_json(material, d * 1e-3),
        }
        for d in args.d
        for H in args.H
        if H >= 5.0 * d * (1.0 - 1e-12)
    ]
    if not cases:
        raise _UserError("no (d, H) pair with H >= 5 d: give larger --H or smaller --d")
    opts = {}
    if args.max_iter != 100:
        opts["max_iter"] = args.max_iter
    if args.linear_solver != "auto":
        opts["linear_solver"] = args.linear_solver
    if opts:
        for c in cases:
            c["options"] = dict(opts)
    return cases


def _is_mesh_case(case: dict[str, Any]) -> bool:
    from ..workflows.cases import MESH_CASE_KEYS

    return any(k in case for k in MESH_CASE_KEYS)


def _progress_line(rec: dict[str, Any]) -> str:
    """A finished case of a sweep, for its progress line: which case, and its result."""
    case = rec.get("case") or {}
    mesh = case.get("mesh")
    if isinstance(mesh, dict):  # a mesh case: its shape or mesh file, and its grain size
        what = mesh.get("shape") or Path(str(mesh.get("file", "?"))).name
        d = (case.get("material") or {}).get("d") or float("nan")
        label = f"mesh case {what}, d = {d * 1e3:g} mm"
    else:  # a failed solve's record has no d_m, H_m: its inputs do
        d_mm = (rec.get("d_m") or case.get("d") or float("nan")) * 1e3
        H_mm = (rec.get("H_m") or case.get("H") or float("nan")) * 1e3
        label = f"d = {d_mm:g} mm, H = {H_mm:g} mm"
    loads = [_load_text(k, v) for k, v in rec.items() if k.startswith("boundary_")]
    if rec.get("R_c_m") is not None and rec.get("W_m") is not None:
        res = (
            f"R_c = {rec['R_c_m'] * 1e3:.3f} mm, W = {rec['W_m'] * 1e3:.3f} mm, "
            f"misfit {rec.get('erf_max_misfit', float('nan')):.4f}"
            + (" (not a band)" if rec.get("erf_fit_success") is False else "")
        )
    elif rec.get("error") is None and any(loads):  # a mesh case without erf fit: its loads
        res = ", ".join(t for t in loads if t)
    else:
        res = "FAILED: " + " ".join(str(rec.get("message", "")).split())[:120]
    status = "" if rec.get("converged") else " (not converged)"
    return f"{label}: {res}{status}, {rec.get('wall_time_s') or 0:.1f} s"


def _load_text(key: str, value: Any) -> str:
    """A mesh case's torque ``boundary_<tag>_Nm`` or force ``boundary_<tag>_N_per_m`` as
    ``"<tag> <value> <unit>"`` ("" if it is not a number)."""
    if not isinstance(value, (int, float)):
        return ""
    for suffix, unit in (("_N_per_m", "N/m"), ("_Nm", "N m")):
        if key.endswith(suffix):
            return f"{key[len('boundary_') : -len(suffix)]} {value:.4g} {unit}"
    return ""


def _sweep(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from ..plotting.axes import figure_grid
    from ..plotting.surface import plot_W_over_d_loglog, plot_W_vs_H
    from ..workflows.fits import scaling_fit
    from ..workflows.sweep import sweep

    _check_out(args)
    out = Path(args.out)
    material: Material | None = None
    if args.cases is not None:
        cases = _read_cases(args.cases)
        _check_cases(args.cases, cases)
        n_mesh = sum(1 for c in cases if _is_mesh_case(c))
        about = f"from {args.cases} ({len(cases) - n_mesh} split-bottom, {n_mesh} mesh)"
        stem = f"sweep_{Path(args.cases).stem}"
    else:
        material = _material(args)
        cases = _table_cases(args, material)
        n_mesh = 0
        about = f"(H/d >= 5), h = {args.h_over_d:g} d, form {args.form}"
        stem = f"sweep_{args.form}_h{args.h_over_d:g}d"
    n = len(cases)
    print(f"sweep: {n} cases {about}; results in {out / 'cases'}", flush=True)
    t0 = time.perf_counter()
    # the bar (rate, time left) only on a terminal (disable=None: off when stderr is not a
    # tty, as in CI); the per-case lines go to stdout either way, around the bar
    bar = tqdm(
        total=n, desc="sweep", unit="case", file=sys.stderr, disable=None, dynamic_ncols=True
    )

    def progress(done: int, total: int, rec: dict[str, Any]) -> None:
        tqdm.write(
            f"{done}/{total} {_progress_line(rec)}  [{time.perf_counter() - t0:.0f} s elapsed]",
            file=sys.stdout,
        )
        sys.stdout.flush()
        bar.total = total
        bar.update(done - bar.n)

    try:
        with bar:
            records = sweep(cases, out / "cases", workers=args.workers, progress=progress)
    except InputError as err:  # a mesh case that its meshing refuses (before any solve)
        if args.cases is None:
            raise
        raise InputError(f"--cases {args.cases!r}: {err}") from None
    out = _outdir(args)
    # the table, the fit and the plots are about split-bottom cells: the records with H_m
    # (a mesh case's record has none, nor has a failed solve's)
    shallow = [r for r in records if r.get("H_m") is not None]
    Ri = args.Ri * 1e-3
    for r in shallow:  # the paper leaves out the cases whose band reaches the inner wall
        if r.get("R_c_m") is not None and r.get("W_m") is not None:
            r["band_reaches_inner_wall"] = bool(r["R_c_m"] - 2.0 * r["W_m"] < r.get("Ri_m", Ri))
    fit = scaling_fit([r for r in shallow if not r.get("band_reaches_inner_wall")])
    fits = [{"d_m": d, **f} for d, f in fit["per_d"].items()]
    ok = sum(1 for r in records if r.get("converged"))
    print(f"{ok}/{len(records)} converged")
    if n_mesh < n:
        print("   d (mm)  H (mm)   R_c (mm)   W (mm)    W/d    H/d")
    for r in shallow:
        if r.get("W_m") is None:
            continue
        note = "  band reaches the inner wall: not plotted" if r["band_reaches_inner_wall"] else ""
        print(
            f"  {r['d_m'] * 1e3:7.3g} {r['H_m'] * 1e3:7.3g}  {r['R_c_m'] * 1e3:9.3f} "
            f"{r['W_m'] * 1e3:8.3f} {r['W_m'] / r['d_m']:6.2f} {r['H_m'] / r['d_m']:6.2f}{note}"
        )
    if fit["all"]["alpha"] is not None:
        print(
            f"W/d = {fit['all']['prefactor']:.3f} (H/d)^{fit['all']['alpha']:.3f} "
            f"over the {fit['all']['n']} plotted cases (the paper: roughly 2/3)"
        )
    head: dict[str, Any] = (
        {"material": _material_json(material)}
        if material is not None
        else {"cases_file": str(Path(args.cases).resolve())}
    )
    _write_json(
        out / f"{stem}.json",
        {
            **head,
            "records": records,
            "power_law_W_over_d_vs_H_over_d": {"all": fit["all"], "per_d": fits},
        },
    )
    written = [f"{stem}.json"]
    if n_mesh < n:  # the W-H plot of the split-bottom cases (none in a sweep of mesh cases)
        fig, axes = figure_grid(1, 2, figsize=(10.5, 4.2))
        plot_W_vs_H(shallow, ax=axes[0, 0])
        plot_W_over_d_loglog(shallow, ax=axes[0, 1])
        _save_fig(fig, out / f"{stem}_W_vs_H.png")
        written.append(f"{stem}_W_vs_H.png")
    _wrote(out, [*written, "cases/"])
    return 0 if ok == len(records) else 1


def _run(args: argparse.Namespace) -> int:
    import dataclasses as dc

    from ..workflows.case_file import load_case
    from ..workflows.case_run import run_case

    case = load_case(args.case)
    if args.out is not None:
        out = Path(args.out)
        if out.exists() and not out.is_dir():
            raise _UserError(f"--out {str(out)!r} exists and is not a directory")
        case = dc.replace(case, out_dir=out)
    cell = case.cell
    print(
        f"case {str(case.path)!r}: {cell.kind} cell"
        + (f" (shape {case.shape})" if case.shape else "")
        + f", {cell.mesh.nelements} elements, refined {case.refine} times, element "
        f"{case.element or 'default'}, d = {case.d * 1e3:g} mm, form {case.form}",
        flush=True,
    )
    sol, summary, written = run_case(case, verbose=not args.quiet)
    print(sol.summary())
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


def _calibrate(args: argparse.Namespace) -> int:
    from ..calibration.report import calibrate_csv

    _check_out(args)
    print(f"calibrate {', '.join(args.params)} to {args.data}", flush=True)
    fit, _, written = calibrate_csv(
        args.data,
        args.params,
        material=_material(args),
        options=_options(args),
        h_over_d=args.h_over_d,
        form=args.form,
        max_nfev=args.max_nfev,
        out_dir=_outdir(args),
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
    print("wrote " + ", ".join(map(str, written)))
    return 0 if fit.success else 1


_COMMANDS = {
    "split-bottom": _split_bottom,
    "deep": _deep,
    "annular-shear": _annular_shear,
    "linear-shear": _linear_shear,
    "sweep": _sweep,
    "run": _run,
    "calibrate": _calibrate,
}


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split()) or type(err).__name__


def _show_warning(
    message: Warning | str,
    category: type[Warning],
    filename: str,
    lineno: int,
    file: TextIO | None = None,
    line: str | None = None,
) -> None:
    print(
        f"{_PROG}: warning: {_one_line(message) if isinstance(message, Warning) else message}",
        file=sys.stderr if file is None else file,
    )


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``granular-fluidity`` console script; returns the exit status."""
    args = build_parser().parse_args(argv)
    from ..numerics.newton import SolverError

    with warnings.catch_warnings():
        warnings.showwarning = _show_warning
        try:
            return _COMMANDS[args.command](args)
        except _UserError as err:
            print(f"{_PROG}: error: {_one_line(err)}", file=sys.stderr)
            return 2
        except InputError as err:  # the package's validation, whose values are SI
            print(
                f"{_PROG}: error: {_one_line(err)} (values in SI units: lengths in m)",
                file=sys.stderr,
            )
            return 2
        except SolverError as err:
            print(f"{_PROG}: the solve did not converge: {_one_line(err)}", file=sys.stderr)
            return 1
        except KeyboardInterrupt:
            print(f"{_PROG}: interrupted", file=sys.stderr)
            return 130
        except Exception:  # anything else is the package's fault, not the user's
            from .. import __version__

            traceback.print_exc()
            print(
                f"{_PROG}: internal error: this is a bug in granular-fluidity {__version__}, "
                f"not a mistake in the input; please report it, with the command line and "
                f"the traceback above, at {ISSUES_URL}",
                file=sys.stderr,
            )
            return EXIT_BUG


if __name__ == "__main__":
    sys.exit(main())
