"""The entry point of the ``granular-fluidity`` console script (:func:`main`): the
subcommand chosen, its errors turned into messages and exit statuses."""

from __future__ import annotations

import sys
import traceback
import warnings
from typing import Any, TextIO

from .._validate import InputError
from .._version import __version__
from .case_commands import calibrate_command, run_command
from .common import error_text
from .flow_commands import (
    annular_shear_command,
    deep_command,
    linear_shear_command,
    split_bottom_command,
)
from .incline_command import incline_command
from .parser import PROG, UserError, build_parser
from .sweep_command import sweep_command
from .transient_command import transient_command

__all__ = ["EXIT_BUG", "ISSUES_URL", "main"]


#: Exit status of an unexpected exception, a bug in the package (sysexits.h EX_SOFTWARE).
EXIT_BUG = 70

#: Where to report a bug: the project's issue tracker, empty while pyproject.toml names no
#: project URL (the message then names none).
ISSUES_URL = ""


_COMMANDS = {
    "split-bottom": split_bottom_command,
    "deep": deep_command,
    "annular-shear": annular_shear_command,
    "linear-shear": linear_shear_command,
    "sweep": sweep_command,
    "run": run_command,
    "calibrate": calibrate_command,
    "incline": incline_command,
    "transient": transient_command,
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
        f"{PROG}: warning: {_one_line(message) if isinstance(message, Warning) else message}",
        file=sys.stderr if file is None else file,
    )


def _what_to_try(args: Any) -> str:
    """The solver flags to try after a solve that did not converge, from those ``args`` has."""
    tips = []
    if getattr(args, "max_iter", None) is not None:
        tips.append(f"a larger --max-iter (it was {args.max_iter})")
    if getattr(args, "linear_solver", None) not in (None, "direct"):
        tips.append("--linear-solver direct")
    if getattr(args, "form", None) == "pnas2013":
        tips.append("--form dynamic2014")
    return ("What to try: " + ", ".join(tips) + ".") if tips else ""


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``granular-fluidity`` console script; returns the exit status."""
    args = build_parser().parse_args(argv)
    from ..numerics.newton import SolverError

    with warnings.catch_warnings():
        warnings.showwarning = _show_warning
        try:
            return _COMMANDS[args.command](args)
        except UserError as err:
            print(f"{PROG}: error: {_one_line(err)}", file=sys.stderr)
            return 2
        except InputError as err:  # the package's validation, whose values are SI
            print(f"{PROG}: error: {error_text(_one_line(err), args)}", file=sys.stderr)
            return 2
        except SolverError as err:
            said = _one_line(err)
            tips = "" if "What to try" in said else _what_to_try(args)
            if tips:
                said += " " + tips
            print(f"{PROG}: the solve did not converge: {said}", file=sys.stderr)
            return 1
        except KeyboardInterrupt:
            print(f"{PROG}: interrupted", file=sys.stderr)
            return 130
        except Exception:  # anything else is the package's fault, not the user's
            traceback.print_exc()
            print(
                f"{PROG}: internal error: this is a bug in granular-fluidity {__version__}, "
                f"not a mistake in the input; please report it, with the command line and "
                "the traceback above" + (f", at {ISSUES_URL}" if ISSUES_URL else ""),
                file=sys.stderr,
            )
            return EXIT_BUG


if __name__ == "__main__":
    sys.exit(main())
