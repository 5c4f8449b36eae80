"""The cost of one time step's Newton iteration against one steady Newton iteration, as the
mesh of the paper's shallow split-bottom cell (d = 1.2 mm, H = 20 mm, dynamic2014) grows.

On each mesh the state is the steady solution of a coarse mesh (h = d / 2) interpolated to
the mesh's nodes. One iteration of each kind is timed from it, with the AMG-preconditioned
GMRES (``linear_solver="amg"``) to a relative tolerance of 1e-6 on the preconditioned
residual: the residual with its quadrature state, the Jacobian (with the approximate Schur
block the preconditioner takes), the AMG setup and the Krylov solve. The time step is a
backward-Euler step of size ``--dt`` (its Jacobian is the steady one plus ``M / dt``), from
the same state. The growth exponents are fitted to the times against the unknowns
``2 N`` (log-log least squares over the meshes from 1e4 unknowns on).

Writes ``step_scaling.json`` (with the run's date, commit, machine and command) and
``step_scaling.png`` to ``--out`` (default ``benchmarks/results``)::

    python benchmarks/bench_step_scaling.py            # about 1e4 to 1e6 unknowns
    python benchmarks/bench_step_scaling.py --quick    # up to about 7e4 (half a minute)
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

import numpy as np

from granular_fluidity import GLASS_BEADS, SolverOptions, solve_split_bottom
from granular_fluidity.cells.annular import split_bottom_cell
from granular_fluidity.fem.discretize import discretize_annular
from granular_fluidity.fem.mesh import transfer
from granular_fluidity.numerics.linear import AMGReuse, LinearCounts
from granular_fluidity.solve.problem import CoupledProblem
from granular_fluidity.solve.stages import EXACT
from granular_fluidity.solve.system import System
from granular_fluidity.solve.time_step import TimeStepProblem, bdf_coefficients, mass_matrices
from granular_fluidity.workflows.record_file import provenance

H, D = 20e-3, 1.2e-3
FORM = "dynamic2014"
#: Relative tolerance of every Krylov solve (preconditioned residual).
KRYLOV_TOL = 1e-6
#: Element sizes in grain diameters: 2 N from about 1e4 to 1e6 unknowns.
SIZES = (0.35, 0.25, 0.125, 0.0625, 0.035)
QUICK = (0.35, 0.25, 0.125)


def _iteration(problem: CoupledProblem, x: np.ndarray) -> dict:
    """Time the pieces of one Newton iteration of ``problem`` at ``x``."""
    t0 = time.perf_counter()
    R, q = problem.evaluate(x)
    t1 = time.perf_counter()
    JS = problem.jacobian(x, q)
    t2 = time.perf_counter()
    lin = problem.prepare(JS)
    t3 = time.perf_counter()
    dx = lin.solve(-R, tol=KRYLOV_TOL)
    t4 = time.perf_counter()
    rec = lin.record()
    return {
        "residual_s": t1 - t0,
        "jacobian_s": t2 - t1,
        "setup_s": t3 - t2,
        "krylov_s": t4 - t3,
        "total_s": t4 - t0,
        "krylov_iterations": rec["krylov_iterations"],
        "fallbacks": rec["fallbacks"],
        "finite": bool(np.all(np.isfinite(dx))),
    }


def one_mesh(h_over_d: float, coarse, dt: float, repeat: int) -> dict:
    """One steady and one time-step iteration on the mesh of size h_over_d d, each timed
    ``repeat`` times (the fastest kept), alternately."""
    cell = split_bottom_cell(H)
    disc = discretize_annular(cell, GLASS_BEADS, D, h=h_over_d * D, form=FORM)
    pts = disc.basis.doflocs
    cd = coarse.disc
    u = transfer(cd.basis.mesh, coarse.result.u, pts)
    s = transfer(cd.basis.mesh, coarse.result.s, pts)
    u[disc.dirichlet] = disc.u_D
    sysm = System(disc)
    x = sysm.join(u, s)
    opt = SolverOptions(linear_solver="amg")
    mass = mass_matrices(disc, sysm.ufree)
    best: dict[str, dict] = {}
    for _ in range(repeat):
        for kind in ("steady", "step"):
            counts, cache = LinearCounts(), AMGReuse()
            if kind == "steady":
                problem = CoupledProblem(sysm, u, opt, EXACT, counts, cache)
            else:
                problem = TimeStepProblem(
                    sysm, u, opt, counts, cache, mass, dt, bdf_coefficients(dt, None), [(u, s)]
                )
            rec = _iteration(problem, x)
            if kind not in best or rec["total_s"] < best[kind]["total_s"]:
                best[kind] = rec
    row = {"h_over_d": h_over_d, "nodes": int(disc.N), "unknowns": int(2 * disc.N), **best}
    row["step_over_steady"] = best["step"]["total_s"] / best["steady"]["total_s"]
    return row


def exponent(rows: list[dict], kind: str, smallest: int = 10_000) -> float | None:
    """Least-squares slope of log(time) against log(unknowns) from ``smallest`` on."""
    pts = [(r["unknowns"], r[kind]["total_s"]) for r in rows if r["unknowns"] >= smallest]
    if len(pts) < 2:
        return None
    n, t = np.log(np.array(pts)).T
    return float(np.polyfit(n, t, 1)[0])


def plot(rows: list[dict], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = [r["unknowns"] for r in rows]
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for kind, label in (("steady", "steady Newton iteration"), ("step", "time-step iteration")):
        ax.loglog(n, [r[kind]["total_s"] for r in rows], "o-", label=label)
    ref = rows[0]["steady"]["total_s"] * (np.array(n) / n[0]) ** 1.15
    ax.loglog(n, ref, "k--", lw=0.8, label="N^1.15")
    ax.set_xlabel("unknowns 2N")
    ax.set_ylabel("wall time of one iteration, s")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="up to about 7e4 unknowns")
    ap.add_argument("--dt", type=float, default=1e-3, help="the time step, s (default 1e-3)")
    ap.add_argument("--repeat", type=int, default=2, help="timings per iteration kind")
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results"))
    args = ap.parse_args(argv)
    sizes = QUICK if args.quick else SIZES
    coarse = solve_split_bottom(H, D, form=FORM, h=0.5 * D)
    rows = []
    for hd in sizes:
        row = one_mesh(hd, coarse, args.dt, args.repeat)
        rows.append(row)
        print(
            f"h = {hd:g} d, {row['unknowns']:>8d} unknowns: "
            f"steady {row['steady']['total_s']:.3f} s "
            f"({row['steady']['krylov_iterations']} its), step {row['step']['total_s']:.3f} s "
            f"({row['step']['krylov_iterations']} its), ratio {row['step_over_steady']:.2f}",
            flush=True,
        )
    doc = {
        "benchmark": "bench_step_scaling.py",
        "command": " ".join(["python", "benchmarks/bench_step_scaling.py", *sys.argv[1:]]),
        "machine": f"{os.cpu_count()}-core {platform.machine()}",
        **provenance(),
        "dt_s": args.dt,
        "krylov_tol": KRYLOV_TOL,
        "rows": rows,
        "exponent_steady": exponent(rows, "steady"),
        "exponent_step": exponent(rows, "step"),
    }
    print(f"growth exponents: steady {doc['exponent_steady']}, step {doc['exponent_step']}")
    os.makedirs(args.out, exist_ok=True)
    stem = "step_scaling_quick" if args.quick else "step_scaling"
    with open(os.path.join(args.out, f"{stem}.json"), "w") as fh:
        json.dump(doc, fh, indent=1)
    plot(rows, os.path.join(args.out, f"{stem}.png"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
