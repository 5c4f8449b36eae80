"""The direct-solver backends and AMG-GMRES on the Jacobians of the paper's cells.

Cells (pnas2013, the paper's mesh h = 0.25 d unless ``--quick``):

* ``default``: the split-bottom cell, d = 1.2 mm, H = 20 mm;
* ``fine``: the table's finest-grained cell, d = 0.35 mm, H = 35 mm;
* ``deep``: the deep cell of Fig. 3, R_i = 0, R_s = 95 mm, H = 48 mm, d = 1.2 mm.

Each cell is solved once with the package defaults while the coupled Jacobians of its Newton
steps are kept: for every level of the nested iteration (every matrix size), the last two,
which share their pattern. On those, each installed direct backend (SuperLU; PARDISO with
one thread and with two) and AMG-GMRES are timed, alternately and ``--repeat`` times (the
machine may be shared: the table gives the minimum and the median):

* *factorization*: from scratch (for PARDISO the analysis, the numerical factorization and
  the package's test-vector check; for SuperLU its factorization and check); for AMG the
  full setup of the two block hierarchies;
* *refactorization*: the second matrix after the first. PARDISO keeps the first one's
  analysis; SuperLU's interface has no reuse and factorizes from scratch again; AMG builds
  on the first one's coarsening (``AMGReuse``);
* *solve*: one solve with a random right-hand side (AMG: GMRES to 1e-6, the iterations in
  the JSON);
* *memory*: the peak resident memory that one factorization and solve add, in a fresh
  process (Linux ``VmHWM`` after resetting it);
* *whole solves*: ``solve_split_bottom`` of the cell with each ``linear_solver`` choice, each
  in a fresh process, alternately and ``--repeat`` times: wall time, Newton iterations,
  factorizations, Krylov iterations, peak memory, R_c, W and the torque. A solve of the cell
  at h = 2 d comes first in each process and is not timed (``warmup_s``): it loads the
  libraries (pyamg, MKL), which costs about 1 s once per process.

The matrix timings run with one BLAS thread, as inside a solve; PARDISO's thread count is
set by ``MKL_NUM_THREADS`` (``granular_fluidity.numerics.direct.pardiso_threads``). Writes
``results/backends.json`` and ``results/backends.png`` (``--quick``: ``backends_quick.*``,
the default cell at 0.5 d, once, without the memory probes, in well under a minute).

Usage::

    python benchmarks/bench_backends.py                    # all cells, 3 repeats
    python benchmarks/bench_backends.py --cells default deep --repeat 5
    python benchmarks/bench_backends.py --quick            # CI
    python benchmarks/bench_backends.py --table results/backends.json   # README tables
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from bench_robustness import provenance  # noqa: E402

#: label: (keyword arguments of solve_split_bottom, in SI units)
CELLS: dict[str, dict] = {
    "default": {"H": 20e-3, "d": 1.2e-3},
    "fine": {"H": 35e-3, "d": 0.35e-3},
    "deep": {"H": 48e-3, "d": 1.2e-3, "Ri": 0.0, "Rs": 95e-3},
}
#: the linear_solver choices of the whole solves (each installed one); a suffix "-<n>t" runs
#: the solve with MKL_NUM_THREADS=n (PARDISO on n threads)
WHOLE = ("superlu", "pardiso", "pardiso-2t", "amg", "auto")
#: the whole solves of --quick
QUICK_WHOLE = ("superlu", "pardiso", "amg", "auto")
#: Krylov tolerance of the AMG solves timed on the matrices
AMG_TOL = 1e-6


def installed_backends() -> list[str]:
    from granular_fluidity.numerics.direct import DIRECT_BACKENDS, installed

    return [b for b in DIRECT_BACKENDS[::-1] if installed(b)]


def _choice(spec: str) -> tuple[str, str | None]:
    """A whole-solve spec ``"pardiso-2t"`` as (linear_solver, MKL_NUM_THREADS or None)."""
    m = re.fullmatch(r"(.+)-(\d+)t", spec)
    return (m.group(1), m.group(2)) if m else (spec, None)


def cell_kwargs(label: str, h_over_d: float) -> dict:
    kw = dict(CELLS[label])
    kw["h"] = h_over_d * kw["d"]
    return kw


# ---------------------------------------------------------------- the matrices of a solve
def collect(label: str, h_over_d: float) -> list[dict]:
    """Solve the cell with the defaults, keeping the last two coupled Jacobians (with their
    approximate Schur block) of every matrix size; one entry per size, smallest first."""
    from granular_fluidity import solve_split_bottom
    from granular_fluidity.fem import forms
    from granular_fluidity.solve.problem import CoupledProblem

    kept: dict[int, list] = {}
    original = CoupledProblem.jacobian

    def keeping(self, x, q):
        J, schur = original(self, x, q)
        S = forms.schur_fluidity_block(self.disc, q) if schur is None else schur
        kept.setdefault(J.shape[0], []).append((J.tocsr(), S.tocsr(), self.sysm.nu))
        kept[J.shape[0]] = kept[J.shape[0]][-2:]
        return J, schur

    CoupledProblem.jacobian = keeping
    try:
        solve_split_bottom(**cell_kwargs(label, h_over_d))
    finally:
        CoupledProblem.jacobian = original
    return [
        {"cell": label, "unknowns": n, "nnz": int(m[-1][0].nnz), "mats": m}
        for n, m in sorted(kept.items())
        if len(m) == 2
    ]


def _timed(fn):
    t = time.perf_counter()
    out = fn()
    return time.perf_counter() - t, out


def time_direct(level: dict, backend: str, threads: int | None) -> dict:
    """Factorization, refactorization and solve of one backend on a level's two matrices."""
    from granular_fluidity.numerics.direct import Analyses, factorize

    if threads is not None:
        os.environ["MKL_NUM_THREADS"] = str(threads)
    (J1, _, _), (J2, _, _) = level["mats"]
    an = Analyses()
    t_fac, _ = _timed(lambda: factorize(J1, backend, an))
    t_ref, f = _timed(lambda: factorize(J2, backend, an))
    b = np.random.default_rng(0).standard_normal(J2.shape[0])
    t_sol = min(_timed(lambda: f.solve(b))[0] for _ in range(3))
    x = f.solve(b)
    res = float(np.linalg.norm(J2 @ x - b) / np.linalg.norm(b))
    return {"factor_s": t_fac, "refactor_s": t_ref, "solve_s": t_sol, "residual": res}


def time_amg(level: dict) -> dict:
    """AMG full setup, setup on the kept coarsening, and one GMRES solve to AMG_TOL."""
    from granular_fluidity.numerics.amg import AMGReuse, AMGSolver

    (J1, S1, nu), (J2, S2, _) = level["mats"]
    cache = AMGReuse()
    t_fac, first = _timed(lambda: AMGSolver(J1, nu, cache=cache, schur=S1))
    b = np.random.default_rng(0).standard_normal(J2.shape[0])
    first.solve(b, tol=AMG_TOL)  # sets the reference rate of the kept coarsening
    t_ref, lin = _timed(lambda: AMGSolver(J2, nu, cache=cache, schur=S2))
    t_sol, x = _timed(lambda: lin.solve(b, tol=AMG_TOL))
    return {
        "factor_s": t_fac,
        "refactor_s": t_ref,
        "solve_s": t_sol,
        "krylov_iterations": lin.krylov_iterations[-1],
        "fallbacks": lin.fallbacks,
        "residual": float(np.linalg.norm(J2 @ x - b) / np.linalg.norm(b)),
    }


def methods() -> list[tuple[str, str, int | None]]:
    """(label, backend, PARDISO threads) of every timed method but AMG."""
    out: list[tuple[str, str, int | None]] = []
    for b in installed_backends():
        if b == "pardiso":
            out += [("pardiso-1t", b, 1), ("pardiso-2t", b, 2)]
        else:
            out.append((b, b, None))
    return out


def time_level(level: dict, repeat: int) -> dict:
    """Every method on a level, ``repeat`` rounds, the order rotated between rounds."""
    from threadpoolctl import threadpool_limits

    labels = [m[0] for m in methods()] + ["amg"]
    runs: dict[str, list[dict]] = {k: [] for k in labels}
    saved = os.environ.get("MKL_NUM_THREADS")
    try:
        with threadpool_limits(limits=1, user_api="blas"):
            for r in range(repeat):
                order = [*methods(), ("amg", "amg", None)]
                k = r % len(order)
                for label, backend, threads in order[k:] + order[:k]:
                    if backend == "amg":
                        runs[label].append(time_amg(level))
                    else:
                        runs[label].append(time_direct(level, backend, threads))
    finally:
        if saved is None:
            os.environ.pop("MKL_NUM_THREADS", None)
        else:
            os.environ["MKL_NUM_THREADS"] = saved
    return runs


# ---------------------------------------------------------------- fresh processes
def child(argv: list[str]) -> list[str]:
    return [sys.executable, str(Path(__file__).resolve()), *argv]


def run_child(argv: list[str], env: dict | None = None) -> dict:
    out = subprocess.run(
        child(argv), capture_output=True, text=True, env={**os.environ, **(env or {})}
    )
    if out.returncode != 0:
        return {"error": out.stderr.strip().splitlines()[-1] if out.stderr else "failed"}
    return json.loads(out.stdout.strip().splitlines()[-1])


def _peak_mib() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def _rss_mib() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def probe_memory(path: str, method: str) -> dict:
    """In this (fresh) process: the peak memory one factorization and solve add."""
    import scipy.sparse as sp

    from granular_fluidity.numerics.amg import AMGSolver
    from granular_fluidity.numerics.direct import factorize, installed

    z = np.load(path)
    J = sp.csr_matrix((z["data"], z["indices"], z["indptr"]), shape=tuple(z["shape"]))
    S = sp.csr_matrix((z["s_data"], z["s_indices"], z["s_indptr"]), shape=tuple(z["s_shape"]))
    b = np.ones(J.shape[0])
    installed("pardiso")  # MKL loaded before the baseline
    with open("/proc/self/clear_refs", "w") as fh:
        fh.write("5")
    base = _rss_mib()
    if method == "amg":
        AMGSolver(J, int(z["nu"]), schur=S).solve(b, tol=AMG_TOL)
    else:
        factorize(J, method).solve(b)
    return {"added_peak_MiB": _peak_mib() - base}


def whole_solve(label: str, solver: str, h_over_d: float) -> dict:
    """In this (fresh) process: one solve of the cell with ``linear_solver = solver``."""
    from granular_fluidity import SolverOptions, solve_split_bottom

    kw = cell_kwargs(label, h_over_d)
    options = SolverOptions(linear_solver=solver)
    # a solve on a coarse mesh first, so that loading libraries (pyamg, MKL) is not timed
    warm, _ = _timed(lambda: solve_split_bottom(**{**kw, "h": 2 * kw["d"]}, options=options))
    t, sol = _timed(lambda: solve_split_bottom(**kw, options=options))
    fit = sol.fit_erf()
    c = sol.result.linear_counts
    row = {
        "wall_s": t,
        "warmup_s": warm,
        "iterations": sol.iterations,
        "factorizations": c.factorizations,
        "direct_solves": c.direct_solves,
        "krylov_iterations": c.krylov_iterations,
        "fallbacks": sol.result.linear_fallbacks,
        "peak_MiB": _peak_mib(),
        "R_c_m": fit.R_c,
        "W_m": fit.W,
        "torque_Nm": sol.torque("rotating"),
    }
    if kw.get("Ri", 1.0) == 0.0:
        row["omega_p"] = sol.omega_p
    return row


def save_level(level: dict, path: Path) -> None:
    (J, S, nu) = level["mats"][-1]
    np.savez(
        path,
        data=J.data,
        indices=J.indices,
        indptr=J.indptr,
        shape=np.array(J.shape),
        s_data=S.data,
        s_indices=S.indices,
        s_indptr=S.indptr,
        s_shape=np.array(S.shape),
        nu=nu,
    )


# ---------------------------------------------------------------- report
def _stat(rows: list[dict], key: str) -> dict:
    vals = [r[key] for r in rows if key in r]
    return {"min": min(vals), "median": statistics.median(vals)} if vals else {}


def summarize_level(runs: dict) -> dict:
    return {
        m: {
            **{k: _stat(rows, k) for k in ("factor_s", "refactor_s", "solve_s")},
            "residual_max": max(r["residual"] for r in rows),
            **({"krylov_iterations": [r["krylov_iterations"] for r in rows]} if m == "amg" else {}),
        }
        for m, rows in runs.items()
    }


def markdown_tables(doc: dict) -> str:
    """The matrix table and the whole-solve table of a results file (min / median of the
    repeats), then its provenance."""

    def mm(s: dict, digits: int = 3) -> str:
        return f"{s['min']:.{digits}g} / {s['median']:.{digits}g}" if s else "–"

    def get(lv: dict, method: str, key: str) -> str:
        s = lv["summary"].get(method)
        return mm(s[key]) if s else "–"

    def mem(lv: dict, method: str) -> str:
        v = lv.get("memory", {}).get(method)
        return f"{v:.0f}" if isinstance(v, (int, float)) else "–"

    lines = [
        "| cell | unknowns | SuperLU factorization | PARDISO analysis + factorization, 1 / 2 "
        "threads | PARDISO refactorization, 1 / 2 threads | AMG setup, full / reused | solve: "
        "SuperLU, PARDISO (1 thread), AMG-GMRES to 1e-6 (its) | memory added (MiB): SuperLU, "
        "PARDISO, AMG |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for lv in doc["levels"]:
        amg = lv["summary"]["amg"]
        its = "/".join(str(i) for i in amg.get("krylov_iterations", []))
        lines.append(
            f"| {lv['cell']} | {lv['unknowns']:,} | {get(lv, 'superlu', 'factor_s')} | "
            f"{get(lv, 'pardiso-1t', 'factor_s')}; {get(lv, 'pardiso-2t', 'factor_s')} | "
            f"{get(lv, 'pardiso-1t', 'refactor_s')}; {get(lv, 'pardiso-2t', 'refactor_s')} | "
            f"{mm(amg['factor_s'])}; {mm(amg['refactor_s'])} | "
            f"{get(lv, 'superlu', 'solve_s')}; {get(lv, 'pardiso-1t', 'solve_s')}; "
            f"{mm(amg['solve_s'])} ({its}) | "
            f"{mem(lv, 'superlu')}, {mem(lv, 'pardiso')}, {mem(lv, 'amg')} |"
        )
    solvers = list(dict.fromkeys(w["solver"] for w in doc["whole"]))
    lines += [
        "",
        "| cell | " + " | ".join(solvers) + " |",
        "|---|" + "---|" * len(solvers),
    ]
    for cell in dict.fromkeys(w["cell"] for w in doc["whole"]):
        cells = []
        for s in solvers:
            w = next((w for w in doc["whole"] if w["cell"] == cell and w["solver"] == s), None)
            ok = [] if w is None else [r for r in w["runs"] if "error" not in r]
            if w is None:
                cells.append("–")
            elif not ok:
                cells.append("failed")
            else:
                t = [r["wall_s"] for r in ok]
                cells.append(
                    f"{min(t):.2f} / {statistics.median(t):.2f} s, "
                    f"{max(r['peak_MiB'] for r in ok):.0f} MiB, {ok[0]['factorizations']} LU"
                )
        lines.append(f"| {cell} | " + " | ".join(cells) + " |")
    lines += [
        "",
        f"Run on {doc['date']} at commit {doc['commit']} ({doc['machine']}), "
        f"{doc['repeat']} alternating repeats, min / median: `{doc['command']}`.",
    ]
    return "\n".join(lines)


def plot(doc: dict, path: Path) -> None:
    """Refactorization + one solve against unknowns per method; whole solves per cell."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 4), layout="constrained")
    ax, bx = fig.subplots(1, 2)
    methods_seen = sorted({m for lv in doc["levels"] for m in lv["summary"]})
    for m in methods_seen:
        pts = sorted(
            (
                lv["unknowns"],
                lv["summary"][m]["refactor_s"]["min"] + lv["summary"][m]["solve_s"]["min"],
            )
            for lv in doc["levels"]
            if m in lv["summary"]
        )
        if pts:
            ax.loglog(*zip(*pts), "o-", label=m)
    ax.set_xlabel("unknowns")
    ax.set_ylabel("refactorization + one solve, min (s)")
    ax.legend(fontsize="small")
    cells = list(dict.fromkeys(w["cell"] for w in doc["whole"]))
    solvers = list(dict.fromkeys(w["solver"] for w in doc["whole"]))
    width = 0.8 / max(len(solvers), 1)
    for j, s in enumerate(solvers):
        xs, ys = [], []
        for i, c in enumerate(cells):
            for w in doc["whole"]:
                ok = [r["wall_s"] for r in w["runs"] if "error" not in r]
                if w["cell"] == c and w["solver"] == s and ok:
                    xs.append(i + j * width)
                    ys.append(min(ok))
        bx.bar(xs, ys, width=width, label=s)
    bx.set_xticks([i + 0.4 - width / 2 for i in range(len(cells))], cells)
    bx.set_yscale("log")
    bx.set_ylabel("whole solve, min wall time (s)")
    bx.legend(fontsize="small")
    fig.suptitle(f"{doc['date']}, {doc['commit']}, {doc['machine']}", fontsize=8)
    fig.savefig(path, dpi=120)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--cells", nargs="+", choices=list(CELLS), default=list(CELLS))
    p.add_argument("--h-over-d", type=float, default=0.25)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--whole", nargs="*", default=list(WHOLE), help="linear_solver choices")
    p.add_argument(
        "--whole-skip",
        nargs="*",
        default=[],
        metavar="CELL:SOLVER",
        help="whole solves not to run (say fine:superlu)",
    )
    p.add_argument("--no-memory", action="store_true")
    p.add_argument("--quick", action="store_true")
    p.add_argument("--out", default=None)
    p.add_argument("--table", metavar="JSON", help="print the tables of a results file")
    p.add_argument("--probe", nargs=2, help=argparse.SUPPRESS)
    p.add_argument("--whole-one", nargs=3, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.table:
        print(markdown_tables(json.loads(Path(args.table).read_text())))
        return 0
    if args.probe:
        print(json.dumps(probe_memory(*args.probe)))
        return 0
    if args.whole_one:
        label, solver, hd = args.whole_one
        print(json.dumps(whole_solve(label, solver, float(hd))))
        return 0
    if args.quick:
        args.cells, args.h_over_d, args.repeat = ["default"], 0.5, 1
        args.whole, args.no_memory = list(QUICK_WHOLE), True
    prov = provenance(argv, "bench_backends.py")  # the code as the run starts
    out = Path(args.out) if args.out else HERE / "results"
    out.mkdir(parents=True, exist_ok=True)
    backends = installed_backends()
    levels = []
    with tempfile.TemporaryDirectory() as tmp:
        for label in args.cells:
            for lv in collect(label, args.h_over_d):
                print(f"{label}: {lv['unknowns']:,} unknowns, {lv['nnz']:,} entries", flush=True)
                runs = time_level(lv, args.repeat)
                entry = {k: v for k, v in lv.items() if k != "mats"}
                entry["runs"], entry["summary"] = runs, summarize_level(runs)
                if not args.no_memory:
                    npz = Path(tmp) / "J.npz"
                    save_level(lv, npz)
                    entry["memory"] = {
                        m: run_child(["--probe", str(npz), m]).get("added_peak_MiB")
                        for m in [*backends, "amg"]
                    }
                for m, s in entry["summary"].items():
                    print(
                        f"  {m:11s} factor {s['factor_s']['min']:.4f} refactor "
                        f"{s['refactor_s']['min']:.4f} solve {s['solve_s']['min']:.5f} s "
                        f"memory {entry.get('memory', {}).get(m.split('-')[0], '–')}",
                        flush=True,
                    )
                levels.append(entry)
    solvers = [s for s in args.whole if _choice(s)[0] in ("amg", "auto", "direct", *backends)]
    whole = []
    for label in args.cells:
        todo = [s for s in solvers if f"{label}:{s}" not in args.whole_skip]
        rows: dict[str, list] = {s: [] for s in todo}
        for r in range(args.repeat):
            k = r % max(len(todo), 1)
            for s in todo[k:] + todo[:k]:
                choice, threads = _choice(s)
                env = {} if threads is None else {"MKL_NUM_THREADS": threads}
                row = run_child(["--whole-one", label, choice, str(args.h_over_d)], env)
                rows[s].append(row)
                print(f"{label} {s}: {row}", flush=True)
        whole += [{"cell": label, "solver": s, "runs": rows[s]} for s in todo]
    import granular_fluidity

    doc = {
        "benchmark": "backends",
        "version": granular_fluidity.__version__,
        **prov,
        "h_over_d": args.h_over_d,
        "repeat": args.repeat,
        "backends": backends,
        "mkl_num_threads_env": os.environ.get("MKL_NUM_THREADS"),
        "levels": levels,
        "whole": whole,
    }
    name = "backends_quick" if args.quick else "backends"
    path = out / f"{name}.json"
    path.write_text(json.dumps(doc, indent=1))
    plot(doc, out / f"{name}.png")
    print(markdown_tables(doc))
    print(f"wrote {path} and {path.with_suffix('.png')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
