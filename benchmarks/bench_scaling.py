"""Cost of one cell against mesh size: d = 1.2 mm, H = 20 mm, shallow split-bottom, pnas2013.

For each mesh (h = 0.5 d / 2^k) it records the unknowns (2 per node), Newton iterations, the
mean time per fine Newton step (assembly + factorization + damping trials), the total wall time
(coarse start included), and the process's peak memory, then fits time per step ~ N^p.
Writes JSON and a PNG to benchmarks/results/. Only the direct solver exists so far.

Usage::

    python benchmarks/bench_scaling.py --max-unknowns 3e5
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
from pathlib import Path

import numpy as np


def main(argv=None) -> int:
    from granular_fluidity import solve_split_bottom
    from granular_fluidity.plotting import figure_grid

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--max-unknowns", type=float, default=1.2e6,
                    help="largest mesh to run, in unknowns (default 1.2e6)")
    ap.add_argument("--out", default=None, help="output directory (default benchmarks/results)")
    args = ap.parse_args(argv)
    d, H = 1.2e-3, 20e-3
    out = Path(args.out) if args.out else Path(__file__).resolve().parent / "results"
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    k = 0
    while True:
        h = 0.5 * d / 2 ** k
        n_nodes = (round(40e-3 / h) + 1) * (round(H / h) + 1)
        if 2 * n_nodes > args.max_unknowns:
            break
        sol = solve_split_bottom(H, d, h=h)
        steps = [r["time"] for r in sol.history if "time" in r]
        fit = sol.fit_erf()
        row = {"h_over_d": h / d, "nodes": int(sol.disc.N), "unknowns": int(2 * sol.disc.N),
               "newton_iterations": sol.iterations,
               "coarse_iterations": [lv["iterations"] for lv in sol.result.levels],
               "time_per_newton_step_s": float(np.mean(steps)) if steps else None,
               "wall_time_s": sol.wall_time, "R_c_m": fit.R_c, "W_m": fit.W,
               "peak_rss_MiB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}
        rows.append(row)
        print(json.dumps(row), flush=True)
        k += 1
    N = np.array([r["unknowns"] for r in rows], dtype=float)
    t = np.array([r["time_per_newton_step_s"] for r in rows], dtype=float)
    big = N >= 1e4
    p = float(np.polyfit(np.log(N[big]), np.log(t[big]), 1)[0]) if big.sum() >= 2 else None
    res = {"benchmark": "scaling", "linear_solver": "direct (SuperLU)", "d_m": d, "H_m": H,
           "growth_exponent_time_per_step": p, "rows": rows}
    (out / "scaling_direct.json").write_text(json.dumps(res, indent=1))
    fig, ax = figure_grid(1, 1, figsize=(5, 4))
    ax = ax[0, 0]
    ax.loglog(N, t, "o-", label=f"direct, per Newton step (p = {p:.2f})" if p else "direct")
    ax.loglog(N, [r["wall_time_s"] for r in rows], "s--", label="whole solve")
    ax.set_xlabel("unknowns")
    ax.set_ylabel("time (s)")
    ax.legend(fontsize="small")
    fig.savefig(out / "scaling_direct.png", dpi=120, bbox_inches="tight")
    print(f"growth exponent of time per Newton step (N >= 1e4): {p}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
