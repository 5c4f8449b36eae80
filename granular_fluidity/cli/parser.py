"""The ``granular-fluidity`` command line: its argument parser (:func:`build_parser`).

Subcommands (``granular-fluidity SUBCOMMAND --help`` lists every flag with its unit):

* ``split-bottom``  one shallow (or deep, ``--Ri 0``) split-bottom cell (Figs. 1-3)
* ``deep``          deep split-bottom cells without inner wall, omega_p against H/R_s (Fig. 3)
* ``annular-shear`` annular shear, the velocity decay from the rotating wall (Fig. 4A)
* ``linear-shear``  linear shear with gravity under a moving plate (Fig. 4B)
* ``sweep``         a table of shallow split-bottom cells, R_c and W against H and d (Fig. 2),
  or the split-bottom and mesh cells of a cases file (``--cases FILE``: a JSON list or TOML
  ``[[case]]`` tables, SI units, as :func:`granular_fluidity.workflows.sweep.sweep` takes them)
* ``incline``       a layer on a rough incline: its flow, Froude number and stopping height
* ``transient``     the flow in time of a split-bottom cell: start-up from rest or stopping
* ``calibrate``     fit A, mu_s, ... to measured surface flows from a CSV file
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
* 3 (``calibrate`` only, :data:`~granular_fluidity.cli.calibrate_help.EXIT_UNIDENTIFIABLE`):
  the fitted parameters are not identifiable from the data (the results are written,
  flagged; stderr says why and what would help); ``--allow-unidentifiable`` makes it 0;
* 70 (``EX_SOFTWARE``) for any other exception: a bug in the package, shown with its
  traceback and a request to report it;
* 130 when interrupted (Ctrl-C).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any, NoReturn

from .._validate import InputError
from ..cells.annular import PAPER_OMEGA, PAPER_RI, PAPER_RO, PAPER_RS
from ..model.materials import GLASS_BEADS, GRAVITY, Material, check_field, field_range_text
from .calibrate_help import EXIT_UNIDENTIFIABLE, calibrate_epilog
from .subcommands import SUBCOMMANDS

__all__ = [
    "CASES_EPILOG",
    "MATERIAL_FLAGS",
    "PROG",
    "UserError",
    "build_parser",
    "count_type",
    "number_type",
]

#: The program name, at the start of every message.
PROG = "granular-fluidity"


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, exit status 2, no traceback
        self.exit(2, f"{self.prog}: error: {' '.join(str(message).split())}\n")


class UserError(InputError):
    """A bad combination of flag values found after parsing (exit status 2); its message is
    in the command line's units."""


#: The ``action`` of a flag: an argparse action name or class.
_Action = str | type[argparse.Action]

#: What a ``sweep`` flag that builds the table of cases and ``--cases`` say when both are given.
_CASES_WHOLE = "a cases file gives every case whole; only --workers and --out go with it"


class _SweepFlag(argparse.Action):
    """``store`` for a ``sweep`` flag, after :meth:`refuse` (which calls ``parser.error``
    for a flag not allowed with those already given)."""

    def refuse(
        self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, option: str | None
    ) -> None:
        """Nothing: every flag is allowed."""

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: str | Sequence[Any] | None,
        option_string: str | None = None,
    ) -> None:
        self.refuse(parser, namespace, option_string)
        setattr(namespace, self.dest, values)


class _TableFlag(_SweepFlag):
    """``store`` for a ``sweep`` flag that builds the table of cases (``--d``, ``--H``, the
    cell, solver and material flags): refused with ``--cases``, in either order, and noted in
    ``table_flags`` for ``--cases`` to refuse."""

    def refuse(
        self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, option: str | None
    ) -> None:
        """Refuse the flag after ``--cases``; else note it in ``table_flags``."""
        if getattr(namespace, "cases", None) is not None:
            parser.error(f"argument {option}: not allowed with argument --cases ({_CASES_WHOLE})")
        namespace.table_flags = (*getattr(namespace, "table_flags", ()), option)


class _CasesFlag(_SweepFlag):
    """``store`` for ``sweep --cases``: refused after a flag that builds the table."""

    def refuse(
        self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, option: str | None
    ) -> None:
        """Refuse ``--cases`` after a flag noted in ``table_flags``."""
        given = getattr(namespace, "table_flags", ())
        if given:
            parser.error(f"argument --cases: not allowed with argument {given[0]} ({_CASES_WHOLE})")


# ------------------------------------------------------------------------------ flag types
def number_type(unit: str, lo: float | None = 0.0, lo_open: bool = True) -> Callable[[str], float]:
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


def count_type(text: str) -> int:
    """An argparse type: an integer >= 1."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text!r}")
    return v


_POS_MM = number_type("mm")
_NONNEG_MM = number_type("mm", lo_open=False)


def _angle_deg(text: str) -> float:
    """An argparse type: an inclination in degrees, in (0, 90)."""
    v = number_type("deg")(text)
    if not v < 90.0:
        raise argparse.ArgumentTypeError(f"must be in (0, 90) degrees, got {text!r}")
    return v


def _flag(
    p: argparse.ArgumentParser,
    flag: str,
    kind: Callable[[str], Any],
    default: Any,
    metavar: str,
    help: str,
    **kw: Any,
) -> None:
    """One flag that takes a value of type ``kind`` (``kw``: ``action``, ``nargs``)."""
    p.add_argument(flag, type=kind, default=default, metavar=metavar, help=help, **kw)


def _length_flag(
    p: argparse.ArgumentParser,
    flag: str,
    default: float | list[float],
    what: str,
    note: str = "",
    kind: Callable[[str], float] = _POS_MM,
    **kw: Any,
) -> None:
    """A length in mm (a list of lengths for ``nargs``): the help says what it is, the unit
    and the default (``note`` after the default)."""
    shown = " ".join(f"{v:g}" for v in default) if isinstance(default, list) else f"{default:g}"
    _flag(p, flag, kind, default, "MM", f"{what} in mm (default {shown}{note})", **kw)


def _rate_flag(
    p: argparse.ArgumentParser, default: float, help: str, action: _Action = "store"
) -> None:
    """``--Omega``, a rotation rate in rad/s."""
    _flag(p, "--Omega", number_type("rad/s"), default, "RAD_S", help, action=action)


def _gravity_flag(p: argparse.ArgumentParser, note: str = "") -> None:
    """``--G``, the gravitational acceleration in m/s^2 (default :data:`GRAVITY`)."""
    help = f"gravitational acceleration in m/s^2 (default {GRAVITY:g}{note})"
    _flag(p, "--G", number_type("m/s^2", lo_open=False), GRAVITY, "M_S2", help)


#: Help text of each material flag (the range and the default come from materials.py).
_MATERIAL_HELP = {
    "mu_s": "static friction coefficient mu_s",
    "b": "slope b of the local rheology (Eq. 1)",
    "A": "nonlocal amplitude A (Eq. 4), the model's fitted parameter",
    "rho_s": "grain density rho_s",
    "phi": "packing fraction phi (bulk density phi rho_s)",
}

#: Material fields that have their own flag: all but ``d``, which is the ``--d`` flag (mm),
#: and ``t0``, which only the flows in time use (the command line solves steady flows, whose
#: answers do not depend on it: a flag for it would change nothing).
MATERIAL_FLAGS = tuple(f.name for f in dataclasses.fields(Material) if f.name not in ("d", "t0"))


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
    for name in MATERIAL_FLAGS:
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
    _length_flag(p, "--d", d, "grain diameter")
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
    from ..numerics.direct import AMG_THRESHOLD
    from ..numerics.linear import LINEAR_SOLVERS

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
        type=number_type(""),
        default=h_over_d,
        metavar="X",
        help=h_help,
    )
    p.add_argument(
        "--max-iter",
        action=action,
        type=count_type,
        default=max_iter,
        metavar="N",
        help=f"maximum number of Newton iterations per solve (default {max_iter})",
    )
    p.add_argument(
        "--linear-solver",
        action=action,
        choices=list(LINEAR_SOLVERS),
        default="auto",
        help="linear solver of the Newton steps: sparse LU by SuperLU (direct, superlu) or by "
        "MKL PARDISO (pardiso, faster; needs the extra granular-fluidity[pardiso]), "
        "AMG-preconditioned GMRES (amg), or auto (SuperLU up to "
        f"{AMG_THRESHOLD['superlu']:,} unknowns, AMG above; default)",
    )


def _split_cell_flags(
    p: argparse.ArgumentParser,
    *,
    inner_wall: bool = True,
    Rs: float = PAPER_RS * 1e3,
    action: _Action = "store",
) -> None:
    """Geometry and rotation of a split-bottom cell, in mm and rad/s (stored by ``action``)."""
    if inner_wall:
        ri = PAPER_RI * 1e3
        _length_flag(p, "--Ri", ri, "inner wall radius", "; 0 = none", _NONNEG_MM, action=action)
    _length_flag(p, "--Rs", Rs, "split radius", action=action)
    _length_flag(p, "--Ro", PAPER_RO * 1e3, "outer wall radius", action=action)
    _rate_flag(p, PAPER_OMEGA, f"rotation rate in rad/s (default {PAPER_OMEGA:g})", action)


#: The end of ``sweep --help``: the two formats of a ``--cases`` file, by example (the same
#: two cases; tests/test_cli.py checks that they read as the same cases). Read as
#: reStructuredText by the docs (sphinx-argparse) and printed as is by ``--help``.
#: The epilog of ``sweep --help``: the formats of a cases file.
CASES_EPILOG = """\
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


def _subcommand(sub: Any, name: str, **kw: Any) -> argparse.ArgumentParser:
    """The parser of the subcommand ``name`` (:data:`SUBCOMMANDS`) in ``sub``."""
    help_line, description = SUBCOMMANDS[name]
    return sub.add_parser(name, help=help_line, description=description, **kw)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``granular-fluidity``."""
    ap = _Parser(
        prog=PROG,
        description="Nonlocal granular fluidity model (Henann & Kamrin, PNAS 2013). "
        "Lengths in mm, rates in rad/s.",
    )
    sub = ap.add_subparsers(
        dest="command", required=True, parser_class=_Parser, metavar="SUBCOMMAND"
    )

    sb = _subcommand(sub, "split-bottom")
    _length_flag(sb, "--H", 20.0, "fill height")
    _split_cell_flags(sb)
    _common(sb)

    dp = _subcommand(sub, "deep")
    deep_note = "; the paper: 48-78 for Rs = 95, 40-52 for Rs = 65"
    _length_flag(dp, "--H", [68.0], "fill height(s)", deep_note, nargs="+")
    _split_cell_flags(dp, inner_wall=False, Rs=95.0)
    _common(dp, max_iter=400)

    an = _subcommand(sub, "annular-shear")
    _length_flag(an, "--Ri", 51.0, "inner (rotating) wall radius")
    _length_flag(an, "--Ro", 63.0, "outer (fixed) wall radius")
    _length_flag(an, "--H", 10.0, "fill height")
    _rate_flag(
        an,
        1e-4,
        "inner-wall rotation rate in rad/s (default 1e-4, the slow, rate-independent regime)",
    )
    _gravity_flag(an)
    _common(an, d=0.75)

    ls = _subcommand(sub, "linear-shear")
    _length_flag(ls, "--depth", 10.0, "layer depth", ", the paper's")
    p_help = "plate pressure in Pa (default 6.67 phi rho_s G d)"
    _flag(ls, "--p-top", number_type("Pa"), None, "PA", p_help)
    v_help = "plate speed in mm/s (default 1e-3 sqrt(G d), slow flow)"
    _flag(ls, "--V", number_type("mm/s"), None, "MM_S", v_help)
    _gravity_flag(ls, "; 0 = plane Couette, then --p-top and --V are needed")
    _common(
        ls,
        d=1.0,
        h_over_d=None,
        h_help="element size in grain diameters (default: min(depth/100, 0.25 d), the "
        "paper's 100 elements)",
    )

    sw = _subcommand(
        sub, "sweep", epilog=CASES_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sw.set_defaults(table_flags=())
    sw.add_argument(
        "--cases",
        action=_CasesFlag,
        default=None,
        metavar="FILE",
        help="sweep the cases of FILE instead of the --d/--H table: FILE.json, a JSON list of "
        "objects, or FILE.toml, one [[case]] table per case (examples below). Values in SI "
        "units, as granular_fluidity.workflows.sweep.sweep takes them. A case with a mesh table "
        "(or "
        "boundaries, solve, output) is a mesh cell: the tables of a case file (see run; its "
        "[output] takes only erf_fit and points; a relative mesh-file path is relative to "
        "FILE's directory). Any other case is the keyword arguments of solve_split_bottom (H and d "
        "required, the others default to the paper's cell and glass beads). Every case is "
        "checked before any is solved; errors name a case as cases[i], counting from 0 in "
        "the order of FILE. Not allowed with --d, --H or the cell, solver and material flags "
        "(each case gives its own); --workers and --out apply",
    )
    table: dict[str, Any] = {"action": _TableFlag, "nargs": "+"}
    _length_flag(sw, "--d", [0.35, 0.8, 1.2, 2.2], "grain diameters", **table)
    _length_flag(sw, "--H", [5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0], "fill heights", **table)
    _split_cell_flags(sw, action=_TableFlag)
    _solve_flags(sw, action=_TableFlag)
    _material_flags(sw, action=_TableFlag)
    sw.add_argument(
        "--workers",
        type=count_type,
        default=None,
        metavar="N",
        help="worker processes (default: all cores; 1 = in this process)",
    )
    sw.add_argument("--out", default="out", metavar="DIR", help="output directory (default ./out)")

    from ..flows.incline import INCLINE_BASES, INCLINE_H_OVER_D
    from ..model.rheology import FORMS

    inc = _subcommand(sub, "incline")
    _flag(
        inc, "--theta", _angle_deg, 25.0, "DEG", "inclination in degrees, in (0, 90) (default 25)"
    )
    _length_flag(inc, "--H", 12.0, "layer thickness")
    _length_flag(inc, "--d", 1.2, "grain diameter")
    inc.add_argument(
        "--form",
        choices=list(FORMS),
        default="pnas2013",
        help="fluidity equation (default pnas2013, the paper's)",
    )
    inc.add_argument(
        "--base",
        choices=list(INCLINE_BASES),
        default="dirichlet",
        help="the fluidity's condition at the rough base: g = 0 (dirichlet, default) or zero "
        "flux (zero_flux)",
    )
    _flag(
        inc,
        "--h-over-d",
        number_type(""),
        None,
        "X",
        f"element size in grain diameters (default: min({INCLINE_H_OVER_D:g}, H/(50 d)))",
    )
    _gravity_flag(inc)
    _material_flags(inc)
    inc.add_argument("--out", default="out", metavar="DIR", help="output directory (default ./out)")

    from .transient_command import add_transient_flags

    tr = _subcommand(sub, "transient")
    _length_flag(tr, "--H", 20.0, "fill height")
    _split_cell_flags(tr)
    _length_flag(tr, "--d", 1.2, "grain diameter")
    add_transient_flags(tr)
    _material_flags(tr)

    rn = _subcommand(sub, "run")
    rn.add_argument("case", metavar="CASE.toml", help="the case file")
    rn.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="output directory (default: [output] directory of the case file, relative to it)",
    )
    rn.add_argument("--quiet", action="store_true", help="do not print Newton iterations")

    from ..calibration.calibrate import CALIBRATION_PARAMETERS

    ca = _subcommand(
        sub,
        "calibrate",
        epilog=calibrate_epilog(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ca.add_argument(
        "data", metavar="DATA.csv", help="the measured surface flows and torques (columns below)"
    )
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
        type=count_type,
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
    ca.add_argument(
        "--allow-unidentifiable",
        action="store_true",
        help=f"exit 0, not {EXIT_UNIDENTIFIABLE}, when the fitted parameters are not identifiable "
        "from the data (the results are written either way, flagged)",
    )
    ca.add_argument(
        "--out",
        default="out",
        metavar="DIR",
        help="output directory (default ./out), made after the fit",
    )
    return ap
