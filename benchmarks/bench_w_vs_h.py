"""W-H benchmark: the shallow split-bottom table, its W/d ~ (H/d)^alpha fit, JSON and a PNG.

Runs every (d, H) with H/d >= 5 for d in {0.35, 0.8, 1.2, 2.2} mm and H in {5, ..., 35} mm
(25 cases) at h = 0.25 d (the paper's mesh), or with ``--quick`` a subset on a coarse mesh for
CI. Records per case R_c, W, the erf misfit, Newton iterations (fine and coarse levels), the
linear solvers used and their Krylov iterations, wall time and the solving process's peak
memory; fits alpha per d and over all cases.
Cases are solved with :func:`granular_fluidity.workflows.sweep.sweep`, one JSON file per case in
``<tag>_cases/``. A run starts from an empty folder, so that it measures the code as it is;
``--resume`` keeps the records already there (e.g. after an interruption).

``--check`` makes the exit status nonzero when a case did not converge or when the pooled
alpha falls outside [0.5, 0.8] (a sanity check of the benchmark, not a timing test).

Usage::

    python benchmarks/bench_w_vs_h.py                 # the paper's 0.25 d, all 25 cases
    python benchmarks/bench_w_vs_h.py --quick --check # CI
    python benchmarks/bench_w_vs_h.py --warm-start    # each d's cases chained by H
"""

from __future__ import annotations

import argparse
import json
import resource
import shutil
import sys
import time
from pathlib import Path

WIDTH = 40e-3  # radial extent of the shallow cell (Ro - Ri), m: for the cost estimate only
QUICK_D_MM = (0.8, 1.2, 2.2)
QUICK_H_MM = (15, 25, 35)


def main(argv=None) -> int:
    from granular_fluidity.plotting.axes import figure_grid
    from granular_fluidity.plotting.surface import plot_W_over_d_loglog, plot_W_vs_H
    from granular_fluidity.workflows.fits import scaling_fit
    from granular_fluidity.workflows.sweep import sweep
    from granular_fluidity.workflows.table import table_cases

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "--quick",
        action="store_true",
        help=f"d in {QUICK_D_MM} mm, H in {QUICK_H_MM} mm at h = 1 d",
    )
    ap.add_argument(
        "--h-over-d",
        type=float,
        default=None,
        help="element size in grain diameters (default 0.25, or 1.0 with --quick)",
    )
    ap.add_argument("--form", default="pnas2013", choices=["pnas2013", "dynamic2014"])
    ap.add_argument("--workers", type=int, default=None, help="parallel processes (default: cores)")
    ap.add_argument("--out", default=None, help="output directory (default benchmarks/results)")
    ap.add_argument(
        "--resume",
        action="store_true",
        help="reuse the per-case records of an earlier (interrupted) run",
    )
    ap.add_argument(
        "--check",
        action="store_true",
        help="exit 1 if a case fails to converge or alpha is outside [0.5, 0.8]",
    )
    ap.add_argument(
        "--warm-start",
        action="store_true",
        help="sweep(warm_start=True): each d's cases in one chain of increasing H, "
        "each from the previous one's solution (tag suffix _warm)",
    )
    args = ap.parse_args(argv)

    hd = args.h_over_d if args.h_over_d is not None else (1.0 if args.quick else 0.25)
    if args.quick:
        cases = table_cases(QUICK_D_MM, QUICK_H_MM, h_over_d=hd, form=args.form)
    else:
        cases = table_cases(h_over_d=hd, form=args.form)
    tag = (
        f"w_vs_h_{args.form}_h{hd:g}d"
        + ("_quick" if args.quick else "")
        + ("_warm" if args.warm_start else "")
    )
    out = Path(args.out) if args.out else Path(__file__).resolve().parent / "results"
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()

    def progress(done, total, rec):
        st = "ok " if rec.get("converged") else "FAIL"
        W = rec.get("W_m")
        print(
            f"[{done:2d}/{total}] {st} d = {rec['d_m'] * 1e3:g} mm, H = {rec['H_m'] * 1e3:g} mm"
            + (f": W = {W * 1e3:.3f} mm" if W else "")
            + f"  ({rec.get('wall_time_s', 0):.1f} s, {rec.get('peak_rss_MiB', 0):.0f} MiB)",
            flush=True,
        )

    # largest meshes first, so that the last case to finish is a small one (2 workers: the
    # d = 0.35 mm cases take minutes, the others seconds)
    cases.sort(key=lambda c: -(c["H"] / c["h"]) * (WIDTH / c["h"]))
    case_dir = out / (tag + "_cases")
    if case_dir.exists() and not args.resume:
        shutil.rmtree(case_dir)
    records = sweep(
        cases, case_dir, workers=args.workers, progress=progress, warm_start=args.warm_start
    )
    records.sort(key=lambda r: (r["case"]["d"], r["case"]["H"]))  # back to table order
    wall = time.perf_counter() - t0
    fit = scaling_fit(records)
    rows = []
    for rec in records:
        rows.append(
            {
                k: rec.get(k)
                for k in (
                    "d_m",
                    "H_m",
                    "h_m",
                    "form",
                    "nodes",
                    "converged",
                    "iterations",
                    "linear_solvers",
                    "krylov_iterations",
                    "linear_fallbacks",
                    "R_c_m",
                    "W_m",
                    "erf_max_misfit",
                    "wall_time_s",
                    "peak_rss_MiB",
                    "peak_rss_is_per_case",
                    "coarse_levels",
                    "start_from",
                    "message",
                )
            }
        )
    summary = {
        "benchmark": "w_vs_h",
        "form": args.form,
        "h_over_d": hd,
        "quick": args.quick,
        "warm_start": args.warm_start,
        "cases": len(records),
        "converged": sum(bool(r.get("converged")) for r in records),
        "sweep_wall_time_s": wall,
        "sum_of_solve_times_s": sum(r.get("wall_time_s") or 0.0 for r in records),
        "alpha_all": fit["all"]["alpha"],
        "alpha_per_d_mm": {f"{d * 1e3:g}": v["alpha"] for d, v in fit["per_d"].items()},
        # peak resident memory, MiB: of this driver process, and the largest of the
        # per-case peaks (each measured in the process that solved the case)
        "driver_peak_rss_MiB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "max_case_peak_rss_MiB": max((r.get("peak_rss_MiB") or 0.0 for r in records), default=None),
        "records": rows,
    }
    (out / f"{tag}.json").write_text(json.dumps(summary, indent=1))
    ok_recs = [r for r in records if r.get("converged")]
    fig, axes = figure_grid(1, 2, figsize=(11, 4.2))
    plot_W_vs_H(ok_recs, ax=axes[0, 0])
    plot_W_over_d_loglog(ok_recs, ax=axes[0, 1])
    axes[0, 1].set_title(f"alpha (all) = {fit['all']['alpha']:.3f}" if fit["all"]["alpha"] else "")
    fig.savefig(out / f"{tag}.png", dpi=120, bbox_inches="tight")
    print(
        f"{summary['converged']}/{summary['cases']} converged in {wall:.1f} s; alpha (all) = "
        f"{fit['all']['alpha']}; per d: {summary['alpha_per_d_mm']}"
    )
    print(f"wrote {out / tag}.json and .png")
    if args.check:
        a = fit["all"]["alpha"]
        if summary["converged"] != summary["cases"]:
            print("CHECK FAILED: some cases did not converge", file=sys.stderr)
            return 1
        if a is None or not (0.5 <= a <= 0.8):
            print(f"CHECK FAILED: alpha = {a} outside [0.5, 0.8]", file=sys.stderr)
            return 1
        print("check passed: every case converged and 0.5 <= alpha <= 0.8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
