"""The ``granular-fluidity`` command line.

Lengths on the command line are in millimetres (the help says so); everything inside the
package is SI.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

__all__ = ["main"]


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit status 2, no traceback
        self.exit(2, f"{self.prog}: error: {message}\n")


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--d", type=float, default=1.2, help="grain diameter in mm (default 1.2)")
    p.add_argument("--form", choices=["pnas2013", "dynamic2014"], default="pnas2013",
                   help="fluidity equation (default pnas2013, the paper's)")
    p.add_argument("--h-over-d", type=float, default=0.25,
                   help="element size in grain diameters (default 0.25, the paper's)")
    p.add_argument("--out", default="out", help="output directory (default ./out)")
    p.add_argument("--quiet", action="store_true", help="do not print Newton iterations")


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="granular-fluidity",
                 description="Nonlocal granular fluidity model (Henann & Kamrin, PNAS 2013).")
    sub = ap.add_subparsers(dest="command", required=True, parser_class=_Parser)
    sb = sub.add_parser("split-bottom", help="shallow or deep split-bottom cell (Figs. 1-3)")
    sb.add_argument("--H", type=float, default=20.0, help="fill height in mm (default 20)")
    sb.add_argument("--Ri", type=float, default=65.0, help="inner wall radius in mm, 0 = none (default 65)")
    sb.add_argument("--Rs", type=float, default=85.0, help="split radius in mm (default 85)")
    sb.add_argument("--Ro", type=float, default=105.0, help="outer wall radius in mm (default 105)")
    sb.add_argument("--Omega", type=float, default=0.16, help="rotation rate in rad/s (default 0.16)")
    _common(sb)
    return ap


def _split_bottom(args) -> int:
    from . import SolverOptions, solve_split_bottom
    from .plotting import plot_omega_rz

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    d = args.d * 1e-3
    sol = solve_split_bottom(H=args.H * 1e-3, d=d, Ri=args.Ri * 1e-3, Rs=args.Rs * 1e-3,
                             Ro=args.Ro * 1e-3, Omega=args.Omega, form=args.form,
                             h=args.h_over_d * d, options=SolverOptions(verbose=not args.quiet))
    print(sol.summary())
    stem = f"split_bottom_d{args.d:g}_H{args.H:g}_{args.form}"
    (out / f"{stem}.json").write_text(json.dumps(sol.to_dict(), indent=2))
    fig = plot_omega_rz(sol)
    fig.savefig(out / f"{stem}.png", dpi=130, bbox_inches="tight")
    sol.save(out / f"{stem}.vtu")
    print(f"wrote {out / stem}.json, .png, .vtu")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``granular-fluidity`` console script."""
    args = build_parser().parse_args(argv)
    from .solver import SolverError

    try:
        if args.command == "split-bottom":
            return _split_bottom(args)
    except (ValueError, TypeError) as err:
        print(f"granular-fluidity: error: {err}", file=sys.stderr)
        return 2
    except SolverError as err:
        print(f"granular-fluidity: the solve did not converge: {err}", file=sys.stderr)
        return 1
    return 2


if __name__ == "__main__":
    sys.exit(main())
