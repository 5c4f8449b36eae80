"""Run the shallow split-bottom table of cases and write R_c, W, erf misfit, iterations and time.

The table: d in {0.35, 0.8, 1.2, 2.2} mm x H in {5, 10, ..., 35} mm with H/d >= 5 (25 cases).
Cases whose band reaches the inner wall (R_c - 2W < R_i) or whose surface flow is not an error
function within 0.01 are flagged, not dropped.

Usage::

    python benchmarks/run_table.py --form pnas2013 --h-over-d 0.5 \\
        --out benchmarks/results/table_pnas2013.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import traceback

from granular_fluidity import SolverError, SolverOptions, solve_split_bottom

D_MM = (0.35, 0.8, 1.2, 2.2)
H_MM = (5, 10, 15, 20, 25, 30, 35)


def table_cases(d_list=D_MM, H_list=H_MM):
    """The (d, H) pairs in mm with H/d >= 5."""
    return [(d, H) for d in d_list for H in H_list if H / d >= 5]


def run_case(d_mm: float, H_mm: float, form: str, h_over_d: float) -> dict:
    t0 = time.perf_counter()
    rec = {"d_mm": d_mm, "H_mm": H_mm, "form": form, "h_over_d": h_over_d}
    try:
        sol = solve_split_bottom(
            H=H_mm * 1e-3,
            d=d_mm * 1e-3,
            form=form,
            h=h_over_d * d_mm * 1e-3,
            options=SolverOptions(raise_on_failure=True),
        )
    except SolverError as err:
        rec.update(
            {
                "converged": False,
                "message": str(err),
                "iterations": len(err.history),
                "wall_time_s": time.perf_counter() - t0,
            }
        )
        return rec
    fit = sol.fit_erf()
    Ri = 65e-3
    rec.update(
        {
            "converged": sol.converged,
            "message": sol.message,
            "iterations": sol.iterations,
            "wall_time_s": sol.wall_time,
            "nodes": int(sol.disc.N),
            "R_c_mm": fit.R_c * 1e3,
            "W_mm": fit.W * 1e3,
            "erf_max_misfit": fit.max_misfit,
            "torque_Nm": sol.torque("rotating"),
            "band_reaches_inner_wall": bool(fit.R_c - 2 * fit.W < Ri),
            "erf_misfit_above_0.01": bool(fit.max_misfit > 0.01),
        }
    )
    return rec


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--form", default="pnas2013", choices=["pnas2013", "dynamic2014"])
    ap.add_argument("--h-over-d", type=float, default=0.5, help="element size in grain diameters")
    ap.add_argument("--d", type=float, nargs="*", default=list(D_MM), help="grain sizes in mm")
    ap.add_argument("--H", type=float, nargs="*", default=list(H_MM), help="fill heights in mm")
    ap.add_argument("--out", default=None, help="JSON output path")
    args = ap.parse_args(argv)
    out = args.out or os.path.join(
        os.path.dirname(__file__), "results", f"table_{args.form}_h{args.h_over_d:g}d.json"
    )
    records = []
    for d_mm, H_mm in table_cases(args.d, args.H):
        try:
            rec = run_case(d_mm, H_mm, args.form, args.h_over_d)
        except Exception:  # keep the table going; the record says what happened
            rec = {
                "d_mm": d_mm,
                "H_mm": H_mm,
                "form": args.form,
                "converged": False,
                "message": traceback.format_exc(limit=2),
            }
        records.append(rec)
        print(
            json.dumps(
                {
                    k: rec.get(k)
                    for k in (
                        "d_mm",
                        "H_mm",
                        "converged",
                        "iterations",
                        "R_c_mm",
                        "W_mm",
                        "erf_max_misfit",
                        "wall_time_s",
                    )
                }
            ),
            flush=True,
        )
        with open(out + ".tmp", "w") as fh:
            json.dump(records, fh, indent=1)
        os.replace(out + ".tmp", out)
    bad = [r for r in records if not r.get("converged")]
    print(f"{len(records) - len(bad)}/{len(records)} converged; written {out}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
