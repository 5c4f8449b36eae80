"""What the subcommands share: the output directory, the solver options and the material
from the flags, and the writing of JSON files and figures."""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..model.materials import Material
from .parser import MATERIAL_FLAGS, UserError

if TYPE_CHECKING:
    from matplotlib.figure import Figure, SubFigure

    from ..solve.options import SolverOptions

__all__ = [
    "check_out",
    "material_json",
    "material_of",
    "outdir",
    "save_fig",
    "solver_options",
    "write_json",
    "wrote",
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


def write_json(path: Path, obj: Any) -> None:
    """Strict JSON (numpy values converted, non-finite values as null)."""
    from ..results.solution import to_jsonable

    path.write_text(json.dumps(to_jsonable(obj), indent=2, allow_nan=False))


def save_fig(fig: Figure | SubFigure, path: Path) -> None:
    """Save the whole figure ``fig`` as a PNG at ``path`` (130 dpi)."""
    from matplotlib.figure import Figure

    # every figure saved here is drawn without ``ax=``, so it is a whole Figure (the plotting
    # functions return a SubFigure only when they draw into one)
    assert isinstance(fig, Figure), type(fig)
    fig.savefig(path, dpi=130, bbox_inches="tight")


def wrote(out: Path, names: list[str]) -> None:
    """Print the files written into ``out``."""
    print("wrote " + ", ".join(str(out / n) for n in names))
