"""Elements of the general (mesh-cell) path: accuracy against cost, and scaling with AMG.

The paper's shallow cell, d = 1.2 mm, H = 20 mm (R_i, R_s, R_o = 65, 85, 105 mm), on these
discretizations, at element size h = 2 d, d, 0.5 d, 0.25 d, 0.125 d (``--sizes``):

* ``Q1-structured``: :func:`~granular_fluidity.solve_split_bottom` (Q1 on the tensor mesh, the
  fast affine assembly; nested iteration from 2 h);
* ``Q1-rect``, ``Q2-rect``: the same rectangle as a
  :class:`~granular_fluidity.cells.mesh_cell.MeshCell`
  (tensor quadrilaterals of size 2 h with tagged facets, refined once: the coarse level is the
  cell's own mesh, as in the structured solver);
* ``P1-gmsh``, ``P2-gmsh``: :func:`granular_fluidity.cells.shapes.split_bottom` triangles (gmsh,
  frontal-Delaunay) of size 2 h, refined once;
* ``Q2-gmshquad``: gmsh's recombined (unstructured) quadrilaterals of size 2 h, refined once.

Every run is a fresh subprocess (its peak resident memory is its own). Per run: unknowns
(2 x degrees of freedom), Newton steps on the fine and each coarse level, the solve's wall
and CPU time, the time of the meshing, peak memory, R_c, W, the torque on every rough
boundary, the W error against the structured Q1 solution at h = 0.0625 d (run here, one per
form: ``reference`` in the JSON) and against the Richardson-extrapolated W of
tests/test_independent_2d.py (pnas2013 6.156736 mm, dynamic2014 6.348865 mm), and the error of
the outer-wall torque against the reference run's (the outer-wall torque converges with h;
the floor torques do not, they diverge logarithmically at the split). A run whose
predicted time (the previous h's times 6) exceeds ``--max-seconds`` (default 180) is skipped.
Each run is repeated ``--repeat`` times (default 2; the machine is shared) in alternation.
Writes ``elements.json`` (with ``summary``: per accuracy target in W, 0.5%, 0.1%, 0.01%, the
fastest run of each discretization) and ``elements.png`` (W error against wall time).

``--scaling`` instead times the general path on refinements 1-4 of one mesh per element
(``--scaling-elements``, default P1: gmsh triangles of 0.6 d; P2: triangles of 1.2 d; Q2: the
tensor rectangle of 1.2 d), with ``SolverOptions(linear_solver=...)`` (``--linear-solver``,
default "amg" on every level), from about 1e4 to 1e6 unknowns;
fits time per fine Newton step ~ N^p (N >= 1e4) as bench_scaling.py does, and the whole solve;
writes ``elements_scaling.json`` and ``elements_scaling.png`` (``growth_exponents``: fits over
N >= 1e4; ``growth_exponents_from_5e4``: over N >= 5e4, without the runs small enough to sit in
the processor's caches). ``--refines`` picks the refinements to run. ``--amg-stats`` adds per
run (``amg_stats``) the fine level's AMG hierarchies per block (levels, operator and grid
complexity, stored entries per row of the first two levels), the Krylov iterations per solve and
per Newton step, the stored entries touched per Krylov iteration (a count that does not depend on
the machine's load), and the split of the fine steps' time into AMG setup (full / on a kept
coarsening), Krylov solves and the rest (assembly, residuals); it only observes (it wraps
private functions of granular_fluidity.numerics.amg). ``--profile`` adds one cProfile
of the largest run of the first element (its top functions by cumulative and by own time in
``elements_profile_<element>_<unknowns>.json``).

Usage::

    python benchmarks/bench_elements.py                           # both forms, repeat 2
    python benchmarks/bench_elements.py --forms pnas2013 --repeat 1
    python benchmarks/bench_elements.py --scaling --profile
    python benchmarks/bench_elements.py --scaling --scaling-elements Q2 P1 --refines 1 2 3 \
        --amg-stats
    python benchmarks/bench_elements.py --replot
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from bench_scaling import _peak_rss_mib  # the sibling script (benchmarks/ is on sys.path)

D, H = 1.2e-3, 20e-3
RI, RS, RO, OMEGA = 65e-3, 85e-3, 105e-3, 0.16
#: Richardson-extrapolated W (m) of the structured Q1 solver, tests/test_independent_2d.py.
W_EXTRAPOLATED = {"pnas2013": 6.156736e-3, "dynamic2014": 6.348865e-3}
#: The Q1 reference mesh, h / d.
REFERENCE_HD = 0.0625
CONFIGS = ("Q1-structured", "Q1-rect", "Q2-rect", "P1-gmsh", "P2-gmsh", "Q2-gmshquad")
ALL_CONFIGS = CONFIGS
#: The base mesh of the scaling study per element, h0 / d (gmsh triangles for P1 and P2, the
#: tensor rectangle for Q2), and its refinements.
SCALING_BASE = {"P1": ("gmsh", 0.6), "P2": ("gmsh", 1.2), "Q2": ("rect", 1.2)}
SCALING_REFINE = (1, 2, 3, 4)
EPS = 1e-9


class _AMGProbe:
    """Counts and times of the AMG work of one run (``--amg-stats``), without changing it.

    Wraps, for the duration of a ``with`` block, the hierarchy builders and the Krylov loop of
    :mod:`granular_fluidity.numerics.amg` (its private ``_amg``, ``_galerkin_hierarchy``,
    ``AMGSolver._setup``, ``AMGSolver.__init__`` and ``AMGSolver._counted_krylov``; the probe
    names them so that a change there fails loudly here). Every event is recorded with the
    size of its matrix; :meth:`summary` keeps those of the finest level's coupled matrices.
    """

    _NAMES = ("_amg", "_galerkin_hierarchy")
    _METHODS = ("__init__", "_setup", "_counted_krylov")

    def __init__(self) -> None:
        self.prepares: list = []  # one per AMGSolver: n, nu, nnz, time, its setups
        self.solves: list = []  # one per Krylov solve: n, nu, iterations, time
        self._setups: list | None = None
        self._saved: list = []

    def __enter__(self):
        import granular_fluidity.numerics.amg as lin

        missing = [n for n in self._NAMES if not hasattr(lin, n)] + [
            n for n in self._METHODS if not hasattr(lin.AMGSolver, n)
        ]
        if missing:
            raise RuntimeError(f"--amg-stats: granular_fluidity.numerics.amg has no {missing}")
        probe = self

        def hierarchy(orig, kind):
            def built(A, *args):
                t, c = time.perf_counter(), time.process_time()
                ml = orig(A, *args)
                t, c = time.perf_counter() - t, time.process_time() - c
                if probe._setups is not None:
                    probe._setups.append(
                        {"kind": kind, "time": t, "cpu": c, **_hierarchy_counts(ml)}
                    )
                return ml

            return built

        def init(orig):
            def wrapped(self, A, *args, **kw):
                nu = args[0] if args else kw.get("nu")
                rec = {"n": A.shape[0], "nu": nu, "nnz": int(A.nnz), "setups": []}
                probe.prepares.append(rec)
                self._probe_record = rec  # for a setup repeated by a later solve (a retry)
                t = time.perf_counter()
                orig(self, A, *args, **kw)
                rec["time"] = time.perf_counter() - t
                rec["smoother"] = getattr(self, "smoother", "symmetric")

            return wrapped

        def setup(orig):
            def wrapped(self, *args, **kw):
                probe._setups = self._probe_record["setups"]
                try:
                    return orig(self, *args, **kw)
                finally:
                    probe._setups = None

            return wrapped

        def krylov(orig):
            def wrapped(self, b, tol, x0):
                t, c = time.perf_counter(), time.process_time()
                out = orig(self, b, tol, x0)
                probe.solves.append(
                    {
                        "n": self.A.shape[0],
                        "nu": self.nu,
                        "its": int(out[2]),
                        "time": time.perf_counter() - t,
                        "cpu": time.process_time() - c,
                    }
                )
                return out

            return wrapped

        for name, kind in zip(self._NAMES, ("full", "reuse")):
            self._saved.append((lin, name, getattr(lin, name)))
            setattr(lin, name, hierarchy(getattr(lin, name), kind))
        for name, wrap in zip(self._METHODS, (init, setup, krylov)):
            self._saved.append((lin.AMGSolver, name, getattr(lin.AMGSolver, name)))
            setattr(lin.AMGSolver, name, wrap(getattr(lin.AMGSolver, name)))
        return self

    def __exit__(self, *exc) -> None:
        for owner, name, orig in reversed(self._saved):
            setattr(owner, name, orig)
        self._saved = []

    def summary(self, fine_records: list) -> dict:
        """The finest level's coupled matrices: hierarchies (levels, operator and grid
        complexity, entries per row of the first two levels, per block, of the first full
        setup), Krylov iterations per solve and per Newton step, stored entries touched per
        Krylov iteration (relative to the coupled matrix's), and the split of the fine Newton
        steps' time into AMG setup (full / on a kept coarsening), Krylov solves and the rest
        (residuals, Jacobians, assembly, damping logic)."""
        import granular_fluidity.numerics.amg as lin

        coupled = [p for p in self.prepares if p["nu"] is not None]
        if not coupled:
            return {}
        n = max(p["n"] for p in coupled)
        fine = [p for p in coupled if p["n"] == n]
        solves = [s for s in self.solves if s["n"] == n and s["nu"] is not None]
        setups = [s for p in fine for s in p.get("setups", [])]
        full = [s for s in setups if s["kind"] == "full"]
        first = full[:2] if len(full) >= 2 else setups[:2]
        its = [s["its"] for s in solves]
        # sweeps over a level's matrix per V-cycle: pre- and post-smoother, each 2 if
        # symmetric (the default; a solver with smoother "forward_backward" makes one each)
        sweep = lin._SMOOTHER[1].get("sweep")
        per = 1 if fine[0].get("smoother") == "forward_backward" or sweep != "symmetric" else 2
        passes = 2 * per
        nnz = fine[0]["nnz"]
        # per Krylov iteration: the coupled matvec, J_su once (counted as half the entries of
        # the two coupling blocks), and per block hierarchy and level but the coarsest the
        # smoothing sweeps, one residual, P and R once
        nnz_coupling = nnz - sum(b["nnz"][0] for b in first)
        work = (
            nnz
            + nnz_coupling / 2
            + sum((passes + 1) * sum(b["nnz"][:-1]) + b["transfer_nnz"] for b in first)
        )
        t_steps = float(sum(r["time"] for r in fine_records))
        t_setup_full = float(sum(s["time"] for s in full))
        t_setup_reuse = float(sum(s["time"] for s in setups if s["kind"] == "reuse"))
        t_prepare = float(sum(p.get("time", 0.0) for p in fine))
        t_krylov = float(sum(s["time"] for s in solves))
        c_krylov = float(sum(s["cpu"] for s in solves))
        return {
            "fine_matrix_size": int(n),
            "fine_matrix_nnz": int(nnz),
            "fine_matrices": len(fine),
            "fine_full_setups": len(full) // 2,
            "blocks": [
                {
                    "rows": b["rows"][0],
                    "levels": len(b["rows"]),
                    "operator_complexity": b["operator_complexity"],
                    "grid_complexity": b["grid_complexity"],
                    "entries_per_row": [
                        round(z / r, 2) for r, z in zip(b["rows"][:2], b["nnz"][:2])
                    ],
                }
                for b in first
            ],
            "krylov_solves": len(solves),
            "krylov_iterations_per_solve": float(np.mean(its)) if its else None,
            "krylov_iterations_per_step": len(its) and float(sum(its) / max(len(fine_records), 1)),
            "entries_per_krylov_iteration_over_nnz": float(work / nnz),
            "time_fine_steps_s": t_steps,
            "time_setup_full_s": t_setup_full,
            "time_setup_reuse_s": t_setup_reuse,
            "time_prepare_s": t_prepare,
            "time_krylov_s": t_krylov,
            "time_other_s": t_steps - t_prepare - t_krylov,
            "time_per_krylov_iteration_s": t_krylov / sum(its) if its and sum(its) else None,
            # CPU time: less sensitive than wall time to other processes on the machine
            "cpu_setup_full_s": float(sum(s["cpu"] for s in full)),
            "cpu_krylov_s": c_krylov,
            "cpu_per_krylov_iteration_s": c_krylov / sum(its) if its and sum(its) else None,
            "smoother": fine[0].get("smoother"),
        }


def _hierarchy_counts(ml) -> dict:
    """Rows and stored entries per level of a pyamg hierarchy, its complexities, and the
    stored entries of its prolongations and restrictions."""
    rows = [int(lv.A.shape[0]) for lv in ml.levels]
    nnz = [int(lv.A.nnz) for lv in ml.levels]
    transfer = sum(int(lv.P.nnz) + int(lv.R.nnz) for lv in ml.levels[:-1])

    return {
        "rows": rows,
        "nnz": nnz,
        "operator_complexity": round(sum(nnz) / nnz[0], 4),
        "grid_complexity": round(sum(rows) / rows[0], 4),
        "transfer_nnz": transfer,
    }


def _rect_cell(h: float):
    """The split-bottom rectangle as a MeshCell on tensor quadrilaterals of size h."""
    from granular_fluidity.cells.mesh_cell import MeshCell
    from granular_fluidity.fem.mesh import rz_mesh

    m = rz_mesh([RI, RS, RO], H, h).with_boundaries(
        {
            "inner": lambda x: np.abs(x[0] - RI) < EPS,
            "outer": lambda x: np.abs(x[0] - RO) < EPS,
            "floor_in": lambda x: (np.abs(x[1]) < EPS) & (x[0] < RS),
            "floor_out": lambda x: (np.abs(x[1]) < EPS) & (x[0] > RS),
            "top": lambda x: np.abs(x[1] - H) < EPS,
        }
    )
    cond = {
        "inner": ("rough", 0.0),
        "outer": ("rough", 1.0),
        "floor_in": ("rough", 0.0),
        "floor_out": ("rough", 1.0),
        "top": "free_surface",
    }
    return MeshCell(m, cond, rate=OMEGA)


def run_one(spec: dict) -> dict:
    """One solve in this process; its row. ``spec``: config, h_over_d (the fine element
    size; mesh cells are built at 2 h and refined once, unless ``base_h_over_d`` and
    ``refine`` are given), form, linear_solver, profile (a path for cProfile stats or None)."""
    from granular_fluidity import SolverOptions, solve_split_bottom
    from granular_fluidity.cells import shapes
    from granular_fluidity.flows.mesh_cells import solve_mesh_cell
    from granular_fluidity.numerics.newton import builds_jacobian

    config, form = spec["config"], spec["form"]
    options = SolverOptions(linear_solver=spec.get("linear_solver", "auto"))
    element = config.split("-")[0]
    refine = spec.get("refine", 1)
    base_h = spec.get("base_h_over_d", 2 * spec.get("h_over_d", 0.0)) * D
    t_mesh = time.perf_counter()
    cell = None
    if config == "Q1-structured":
        pass
    elif config.endswith("-rect"):
        cell = _rect_cell(base_h)
    elif config.endswith("-gmsh"):
        cell = shapes.split_bottom(H, Ri=RI, Rs=RS, Ro=RO, Omega=OMEGA, h=base_h)
    elif config.endswith("-gmshquad"):
        cell = shapes.split_bottom(H, Ri=RI, Rs=RS, Ro=RO, Omega=OMEGA, h=base_h, quads=True)
    else:
        raise ValueError(f"config must be one of {ALL_CONFIGS}, got {config!r}")
    t_mesh = time.perf_counter() - t_mesh

    def solve():
        if cell is None:
            return solve_split_bottom(
                H,
                D,
                Ri=RI,
                Rs=RS,
                Ro=RO,
                Omega=OMEGA,
                form=form,
                h=spec["h_over_d"] * D,
                options=options,
            )
        return solve_mesh_cell(cell, D, form=form, element=element, refine=refine, options=options)

    prof = None
    if spec.get("profile"):
        import cProfile

        prof = cProfile.Profile()
    probe = _AMGProbe() if spec.get("amg_stats") else None
    t0, c0 = time.perf_counter(), time.process_time()
    if prof is not None:
        prof.enable()
    if probe is not None:
        with probe:
            sol = solve()
    else:
        sol = solve()
    if prof is not None:
        prof.disable()
    t_call, c_call = time.perf_counter() - t0, time.process_time() - c0
    fine = [r for r in sol.history if "time" in r and builds_jacobian(r)]
    fit = sol.fit_erf()
    counts = sol.result.linear_counts
    T = sol.boundary_torques()
    row = {
        **{k: v for k, v in spec.items() if k != "profile"},
        "element": element,
        "h_m": float(sol.params.get("h_m", spec.get("h_over_d", 0) * D)),
        "dofs": int(sol.disc.N),
        "unknowns": int(2 * sol.disc.N),
        "elements": int(sol.disc.basis.mesh.nelements),
        "converged": bool(sol.converged),
        "newton_iterations": int(sol.iterations),
        "coarse_iterations": [int(lv["iterations"]) for lv in sol.result.levels],
        "coarse_nodes": [int(lv["nodes"]) for lv in sol.result.levels],
        "damped_steps": sol.result.damped_steps,
        "linear_solvers": sol.result.linear_solvers,
        "time_per_newton_step_s": float(np.mean([r["time"] for r in fine])) if fine else None,
        "krylov_iterations_per_step": float(
            np.mean([sum(r.get("krylov_iterations", [])) for r in fine])
        )
        if fine
        else None,
        "fine_newton_steps_timed": len(fine),
        "linear_fallbacks": sol.result.linear_fallbacks,
        "linear_counts": counts.as_dict(),
        "mesh_time_s": t_mesh,
        "wall_time_s": float(sol.wall_time),
        "call_time_s": t_call,
        "call_cpu_time_s": c_call,
        "R_c_m": float(fit.R_c),
        "W_m": float(fit.W),
        "erf_max_misfit": float(fit.max_misfit),
        "torques_Nm": T,
        "torque_outer_Nm": T["outer"],
        "torque_rotating_Nm": float(sol.torque("rotating")),
        "torque_balance_Nm": float(sol.torque("total")),
    }
    row["peak_rss_MiB"] = _peak_rss_mib()
    if probe is not None:
        row["amg_stats"] = probe.summary(fine)
    if prof is not None:
        import pstats

        prof.dump_stats(spec["profile"])
        stats = pstats.Stats(prof)
        row["profile_total_s"] = float(stats.total_tt)
    return row


def _child(spec: dict, timeout: float) -> dict:
    """One run in a fresh subprocess; its row (or a row with ``error``)."""
    try:
        proc = subprocess.run(
            [sys.executable, __file__, "--one", json.dumps(spec)],
            check=False,
            capture_output=True,
            text=True,
            timeout=timeout,
        )
    except subprocess.TimeoutExpired:
        return {**spec, "error": f"timeout after {timeout:g} s"}
    if proc.returncode != 0:
        return {
            **spec,
            "error": proc.stderr.strip().splitlines()[-1]
            if proc.stderr
            else f"exit {proc.returncode}",
        }
    return json.loads(proc.stdout.strip().splitlines()[-1])


# ------------------------------------------------------------------ accuracy against cost
def _errors(row: dict, ref: dict) -> None:
    form = row["form"]
    row["W_err_ref"] = row["W_m"] / ref["W_m"] - 1.0
    row["W_err_extrapolated"] = row["W_m"] / W_EXTRAPOLATED[form] - 1.0
    row["R_c_err_ref_m"] = row["R_c_m"] - ref["R_c_m"]
    row["torque_outer_err_ref"] = row["torque_outer_Nm"] / ref["torque_outer_Nm"] - 1.0


def _line(row: dict) -> str:
    if "error" in row:
        return (
            f"{row['form']:11s} {row['config']:14s} h/d {row.get('h_over_d', 0):6g}  "
            f"FAILED: {row['error']}"
        )
    return (
        f"{row['form']:11s} {row['config']:14s} h/d {row.get('h_over_d', 0):6g} "
        f"{row['unknowns']:8d} unk  steps {row['coarse_iterations']}+"
        f"{row['newton_iterations']:2d}  solve {row['call_time_s']:7.2f} s  "
        f"{row['peak_rss_MiB']:6.0f} MiB  R_c {row['R_c_m'] * 1e3:.5f}  "
        f"W {row['W_m'] * 1e3:.5f} mm"
        + (
            f"  dW/W {row['W_err_ref'] * 100:+.3f}% "
            f"(ext {row['W_err_extrapolated'] * 100:+.3f}%)  "
            f"dT_outer {row['torque_outer_err_ref'] * 100:+.3f}%"
            if "W_err_ref" in row
            else ""
        )
    )


def accuracy_study(
    forms: list, sizes: list, configs: list, repeat: int, max_seconds: float, out: Path
) -> int:
    path = out / "elements.json"
    res = {
        "benchmark": "elements",
        "d_m": D,
        "H_m": H,
        "radii_m": [RI, RS, RO],
        "Omega": OMEGA,
        "W_extrapolated_m": W_EXTRAPOLATED,
        "reference_h_over_d": REFERENCE_HD,
        "repeat": {},
        "max_seconds": max_seconds,
        "references": {},
        "rows": [],
        "skipped": [],
    }
    if path.exists():  # keep the other forms' results
        old = json.loads(path.read_text())
        res["references"] = {k: v for k, v in old.get("references", {}).items() if k not in forms}
        res["rows"] = [r for r in old.get("rows", []) if r["form"] not in forms]
        res["skipped"] = [r for r in old.get("skipped", []) if r["form"] not in forms]
        old_repeat = old.get("repeat", {})
        res["repeat"] = {
            k: v
            for k, v in (old_repeat.items() if isinstance(old_repeat, dict) else ())
            if k not in forms
        }
    res["repeat"].update({form: repeat for form in forms})
    for form in forms:
        ref = _child(
            {
                "config": "Q1-structured",
                "h_over_d": REFERENCE_HD,
                "form": form,
                "linear_solver": "amg",
            },
            900,
        )
        if "error" in ref:
            print(_line(ref), flush=True)
            return 1
        res["references"][form] = ref
        print("reference", _line(ref), flush=True)
        predicted: dict[str, float] = {}
        for hd in sorted(sizes, reverse=True):
            for k in range(repeat):
                for config in configs:
                    if predicted.get(config, 0.0) > max_seconds:
                        if k == 0:
                            res["skipped"].append(
                                {
                                    "form": form,
                                    "config": config,
                                    "h_over_d": hd,
                                    "predicted_s": predicted[config],
                                }
                            )
                            print(
                                f"{form:11s} {config:14s} h/d {hd:6g}  skipped (predicted "
                                f"{predicted[config]:.0f} s)",
                                flush=True,
                            )
                        continue
                    row = _child({"config": config, "h_over_d": hd, "form": form}, 4 * max_seconds)
                    row["repeat"] = k
                    if "error" not in row:
                        _errors(row, ref)
                    res["rows"].append(row)
                    print(_line(row), flush=True)
                    path.write_text(json.dumps(res, indent=1))
            # the next (halved) h costs about 4-6 times more: predict from the fastest repeat
            for config in configs:
                t = [
                    r["call_time_s"]
                    for r in res["rows"]
                    if r["form"] == form
                    and r["config"] == config
                    and r.get("h_over_d") == hd
                    and "error" not in r
                ]
                if t:
                    predicted[config] = 6.0 * min(t)
                elif config in [
                    r["config"]
                    for r in res["rows"]
                    if r["form"] == form and r.get("h_over_d") == hd
                ]:
                    predicted[config] = np.inf  # failed: do not try finer
    res["summary"] = summarize(res)
    path.write_text(json.dumps(res, indent=1))
    plot_accuracy(res, out)
    return 0


def summarize(res: dict) -> dict:
    """Per form, error measure (``W_err_ref``: against the Q1 0.0625 d run; ``W_err_extrapolated``)
    and accuracy target, the fastest run of each config (minimum over repeats of the solve's
    wall time) whose |W error| is within the target, fastest first."""
    out = {}
    for form in sorted({r["form"] for r in res["rows"]}):
        out[form] = {}
        for measure in ("W_err_ref", "W_err_extrapolated"):
            best = {}
            for tol in (5e-3, 1e-3, 1e-4):
                cands = {}
                for r in res["rows"]:
                    if r["form"] != form or "error" in r or abs(r[measure]) > tol:
                        continue
                    key = (r["config"], r["h_over_d"])
                    cands[key] = min(cands.get(key, np.inf), r["call_time_s"])
                per_config = {}
                for (config, hd), t in cands.items():
                    if t < per_config.get(config, (np.inf,))[0]:
                        per_config[config] = (t, hd)
                best[f"{tol:g}"] = {
                    c: {"time_s": t, "h_over_d": hd}
                    for c, (t, hd) in sorted(per_config.items(), key=lambda kv: kv[1])
                }
            out[form][measure] = best
    return out


def plot_accuracy(res: dict, out: Path) -> None:
    """elements.png: |W error| against the solve's wall time (fastest repeat), per form
    (columns), against the Q1 0.0625 d run (top) and the extrapolated W (bottom)."""
    from granular_fluidity.plotting.axes import figure_grid

    forms = sorted({r["form"] for r in res["rows"]})
    fig, axes = figure_grid(2, len(forms), figsize=(6.0 * len(forms), 9.0))
    marks = {
        "Q1-structured": "o-",
        "Q1-rect": "s--",
        "Q2-rect": "D-",
        "P1-gmsh": "^-",
        "P2-gmsh": "v-",
        "Q2-gmshquad": "P-",
    }
    measures = (
        ("W_err_ref", "|W / W_ref - 1| (W_ref: Q1 at 0.0625 d)"),
        ("W_err_extrapolated", "|W / W_ext - 1| (W_ext: Richardson, Q1 to 0.016 d)"),
    )
    for row_axes, (measure, ylabel) in zip(axes, measures):
        for ax, form in zip(row_axes, forms):
            for config, mk in marks.items():
                rows = [
                    r
                    for r in res["rows"]
                    if r["form"] == form and r["config"] == config and "error" not in r
                ]
                if not rows:
                    continue
                hds = sorted({r["h_over_d"] for r in rows}, reverse=True)
                t = [min(r["call_time_s"] for r in rows if r["h_over_d"] == hd) for hd in hds]
                e = [abs(next(r[measure] for r in rows if r["h_over_d"] == hd)) for hd in hds]
                ax.loglog(t, e, mk, mfc="none" if "rect" in config else None, label=config)
                for ti, ei, hd in zip(t, e, hds):
                    ax.annotate(
                        f"{hd:g}d", (ti, ei), fontsize=6, xytext=(3, 3), textcoords="offset points"
                    )
            for tol in (5e-3, 1e-3, 1e-4):
                ax.axhline(tol, color="k", lw=0.6, ls=":")
            ax.set_xlabel("wall time of the solve (s, fastest of the repeats)")
            ax.set_ylabel(ylabel)
            ax.set_title(f"d = 1.2 mm, H = 20 mm, {form}")
            ax.legend(fontsize="small")
    fig.savefig(out / "elements.png", dpi=120, bbox_inches="tight")


# ------------------------------------------------------------------ scaling of the general path
def _scaling_base(element: str):
    """The unrefined mesh cell of the scaling study for ``element``, and its config name."""
    from granular_fluidity.cells import shapes

    kind, hd = SCALING_BASE[element]
    if kind == "rect":
        return _rect_cell(hd * D), f"{element}-rect"
    return shapes.split_bottom(H, Ri=RI, Rs=RS, Ro=RO, Omega=OMEGA, h=hd * D), f"{element}-gmsh"


def _scaling_spec(element: str, refine: int, solver: str, amg_stats: bool = False) -> dict:
    hd = SCALING_BASE[element][1]
    spec = {
        "config": _scaling_base(element)[1],
        "base_h_over_d": hd,
        "h_over_d": hd / 2**refine,
        "refine": refine,
        "form": "pnas2013",
        "linear_solver": solver,
    }
    if amg_stats:
        spec["amg_stats"] = True
    return spec


def _stats_line(st: dict) -> str:
    """One line of a run's ``amg_stats``."""
    if not st:
        return ""
    blocks = ", ".join(
        f"{b['levels']} lev cx {b['operator_complexity']:.2f} ({b['entries_per_row'][0]:.0f}"
        f"/{b['entries_per_row'][-1]:.0f} per row)"
        for b in st["blocks"]
    )
    return (
        f"\n    AMG: {blocks}; {st['krylov_iterations_per_solve']:.1f} its/solve, "
        f"{st['krylov_iterations_per_step']:.1f}/step, "
        f"{st['entries_per_krylov_iteration_over_nnz']:.2f} nnz(J) per it; fine steps "
        f"{st['time_fine_steps_s']:.2f} s = setup {st['time_prepare_s']:.2f} (full "
        f"{st['time_setup_full_s']:.2f}, reuse {st['time_setup_reuse_s']:.2f}) + Krylov "
        f"{st['time_krylov_s']:.2f} ({1e3 * st['time_per_krylov_iteration_s']:.2f} ms/it, CPU "
        f"{1e3 * st['cpu_per_krylov_iteration_s']:.2f}) + "
        f"other {st['time_other_s']:.2f}"
    )


def _growth(rows: list, n_min: float) -> dict:
    """Growth exponents per element over the runs with at least ``n_min`` unknowns."""
    from granular_fluidity.workflows.fits import fit_power_law

    fits = {}
    for element in sorted({r.get("element") for r in rows if "error" not in r}):
        sel = [
            r
            for r in rows
            if r.get("element") == element and "error" not in r and r["unknowns"] >= n_min
        ]
        if len({r["unknowns"] for r in sel}) < 2:
            continue
        N = [r["unknowns"] for r in sel]
        fits[element] = {
            "time_per_newton_step": fit_power_law(N, [r["time_per_newton_step_s"] for r in sel])[0],
            "whole_solve": fit_power_law(N, [r["call_time_s"] for r in sel])[0],
            "whole_solve_cpu": fit_power_law(N, [r["call_cpu_time_s"] for r in sel])[0],
            "peak_rss": fit_power_law(N, [r["peak_rss_MiB"] for r in sel])[0],
        }
        st = [r["amg_stats"] for r in sel if r.get("amg_stats")]
        if len(st) == len(sel):
            fits[element]["time_per_krylov_iteration"] = fit_power_law(
                N, [x["time_per_krylov_iteration_s"] for x in st]
            )[0]
            fits[element]["cpu_per_krylov_iteration"] = fit_power_law(
                N, [x["cpu_per_krylov_iteration_s"] for x in st]
            )[0]
            fits[element]["entries_per_krylov_iteration"] = fit_power_law(
                N, [x["entries_per_krylov_iteration_over_nnz"] * x["fine_matrix_nnz"] for x in st]
            )[0]
    return fits


def scaling_study(
    elements: list,
    solver: str,
    repeat: int,
    profile: bool,
    out: Path,
    max_unknowns: float,
    amg_stats: bool = False,
    refines: tuple = SCALING_REFINE,
) -> int:
    from granular_fluidity.fem.discretize_mesh import dof_count

    path = out / "elements_scaling.json"
    old = json.loads(path.read_text()) if path.exists() else {}
    # keep the other elements' rows (a study can be run element by element)
    rows = [
        r
        for r in old.get("rows", [])
        if r.get("element") not in elements and old.get("linear_solver") == solver
    ]
    res = {
        "benchmark": "elements_scaling",
        "d_m": D,
        "H_m": H,
        "form": "pnas2013",
        "linear_solver": solver,
        "base_h_over_d": {e: SCALING_BASE[e] for e in SCALING_BASE},
        "rows": rows,
    }
    for element in elements:
        base = _scaling_base(element)[0]
        for refine in refines:
            if 2 * dof_count(base, element, refine) > max_unknowns:
                continue
            for k in range(repeat):
                row = _child(_scaling_spec(element, refine, solver, amg_stats), 1800)
                row["repeat"] = k
                rows.append(row)
                print(
                    _line(row)
                    + (
                        f"  per step {row['time_per_newton_step_s']:.3f} s  "
                        f"krylov/step {row['krylov_iterations_per_step']:.0f}"
                        if "error" not in row
                        else ""
                    )
                    + _stats_line(row.get("amg_stats", {})),
                    flush=True,
                )
                path.write_text(json.dumps(res, indent=1))
    fits = _growth(rows, 1e4)
    res["growth_exponents"] = fits
    res["growth_exponent_fit_range"] = "unknowns >= 1e4, every repeat"
    # the smallest runs sit in the processor's caches: the fit without them
    res["growth_exponents_from_5e4"] = _growth(rows, 5e4)
    if profile:
        element = elements[0]
        base = _scaling_base(element)[0]
        refine = max(r for r in refines if 2 * dof_count(base, element, r) <= max_unknowns)
        res["profile"] = profile_run(_scaling_spec(element, refine, solver), out)
    path.write_text(json.dumps(res, indent=1))
    plot_scaling(res, out)
    print(f"growth exponents (unknowns >= 1e4): {json.dumps(fits, indent=1)}")
    print(f"growth exponents (unknowns >= 5e4): {json.dumps(res['growth_exponents_from_5e4'])}")
    return 0


def profile_run(spec: dict, out: Path) -> dict:
    """cProfile of one scaling run in a subprocess; its top functions in
    elements_profile.json."""
    stats_path = out / "elements_profile.prof"
    row = _child({**spec, "profile": str(stats_path)}, 3600)
    if "error" in row:
        return row
    prof = profile_summary(stats_path, row, out)
    stats_path.unlink()
    return {"file": prof["file"], "total_s": prof["total_s"], **prof["run"]}


def profile_summary(stats_path: Path, row: dict, out: Path) -> dict:
    """The top functions (by cumulative and by own time) of a cProfile stats file, with the
    run's row; written to elements_profile_<element>_<unknowns>.json."""
    import pstats

    st = pstats.Stats(str(stats_path))
    total = st.total_tt

    def top(key: int, n: int = 40) -> list:
        items = sorted(st.stats.items(), key=lambda kv: kv[1][key], reverse=True)[:n]
        return [
            {
                "function": f"{Path(f[0]).name}:{f[1]}({f[2]})",
                "calls": int(v[1]),
                "own_s": float(v[2]),
                "cumulative_s": float(v[3]),
                "cumulative_fraction": float(v[3] / total),
            }
            for f, v in items
        ]

    keys = (
        "config",
        "refine",
        "unknowns",
        "newton_iterations",
        "coarse_iterations",
        "call_time_s",
        "call_cpu_time_s",
        "time_per_newton_step_s",
        "linear_counts",
        "peak_rss_MiB",
        "element",
    )
    name = f"elements_profile_{row['element']}_{row['unknowns']}.json"
    prof = {
        "file": name,
        "run": {k: row[k] for k in keys if k in row},
        "total_s": float(total),
        "by_cumulative": top(3),
        "by_own_time": top(2),
    }
    (out / name).write_text(json.dumps(prof, indent=1))
    return prof


def plot_scaling(res: dict, out: Path) -> None:
    from granular_fluidity.plotting.axes import figure_grid

    fig, axes = figure_grid(1, 2, figsize=(10, 4))
    for element, mk in (("P1", "^"), ("Q2", "D"), ("P2", "v")):
        sel = [r for r in res["rows"] if r.get("element") == element and "error" not in r]
        if not sel:
            continue
        N = [r["unknowns"] for r in sel]
        p = res.get("growth_exponents", {}).get(element, {})
        lab = f" (p = {p['time_per_newton_step']:.2f})" if p else ""
        axes[0, 0].loglog(
            N,
            [r["time_per_newton_step_s"] for r in sel],
            mk,
            label=f"{element}, per fine Newton step{lab}",
        )
        lab = f" (p = {p['whole_solve']:.2f})" if p else ""
        axes[0, 0].loglog(
            N, [r["call_time_s"] for r in sel], mk, mfc="none", label=f"{element}, whole solve{lab}"
        )
        axes[0, 1].loglog(N, [r["peak_rss_MiB"] for r in sel], mk, label=element)
    N = np.array([1e4, 1e6])
    axes[0, 0].loglog(N, 0.05 * (N / 1e4) ** 1.15, "k:", lw=0.8, label="N^1.15")
    axes[0, 0].set_xlabel("unknowns")
    axes[0, 0].set_ylabel("time (s)")
    axes[0, 0].set_title(f"mesh cells refined, linear solver {res['linear_solver']}")
    axes[0, 0].legend(fontsize="small")
    axes[0, 1].set_xlabel("unknowns")
    axes[0, 1].set_ylabel("peak resident memory (MiB)")
    axes[0, 1].legend(fontsize="small")
    fig.savefig(out / "elements_scaling.png", dpi=120, bbox_inches="tight")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "--forms",
        nargs="+",
        default=["pnas2013", "dynamic2014"],
        choices=["pnas2013", "dynamic2014"],
    )
    ap.add_argument(
        "--sizes",
        type=float,
        nargs="+",
        default=[2.0, 1.0, 0.5, 0.25, 0.125],
        help="element sizes h / d (default 2 1 0.5 0.25 0.125)",
    )
    ap.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=ALL_CONFIGS)
    ap.add_argument("--repeat", type=int, default=2, help="runs per case (default 2)")
    ap.add_argument(
        "--max-seconds",
        type=float,
        default=180.0,
        help="skip a run predicted to take longer (default 180)",
    )
    ap.add_argument("--out", default=None, help="output directory (default benchmarks/results)")
    ap.add_argument("--scaling", action="store_true", help="the scaling study instead")
    ap.add_argument("--scaling-elements", nargs="+", default=["P1"], choices=["P1", "P2", "Q2"])
    ap.add_argument(
        "--linear-solver",
        default="amg",
        choices=["auto", "amg", "direct"],
        help="SolverOptions.linear_solver of the scaling study (default amg)",
    )
    ap.add_argument(
        "--max-unknowns",
        type=float,
        default=1.2e6,
        help="largest scaling run, in unknowns (default 1.2e6)",
    )
    ap.add_argument(
        "--refines",
        type=int,
        nargs="+",
        default=list(SCALING_REFINE),
        help="with --scaling: refinements of the base mesh to run (default 1 2 3 4)",
    )
    ap.add_argument(
        "--amg-stats",
        action="store_true",
        help="with --scaling: per run, the fine level's AMG hierarchies (levels, operator "
        "complexity), Krylov iterations per solve and the time split (setup / Krylov / rest)",
    )
    ap.add_argument(
        "--profile",
        action="store_true",
        help="with --scaling: cProfile of the largest run of the first element",
    )
    ap.add_argument("--replot", action="store_true", help="redraw the PNGs from the JSON")
    ap.add_argument("--one", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.one:  # child process: one run, its row as JSON on the last line
        print(json.dumps(run_one(json.loads(args.one))))
        return 0
    out = Path(args.out) if args.out else Path(__file__).resolve().parent / "results"
    out.mkdir(parents=True, exist_ok=True)
    if args.replot:
        if (out / "elements.json").exists():
            res = json.loads((out / "elements.json").read_text())
            res["summary"] = summarize(res)
            (out / "elements.json").write_text(json.dumps(res, indent=1))
            plot_accuracy(res, out)
        if (out / "elements_scaling.json").exists():
            plot_scaling(json.loads((out / "elements_scaling.json").read_text()), out)
        return 0
    if args.scaling:
        scaling = [e.upper() for e in args.scaling_elements]
        return scaling_study(
            scaling,
            args.linear_solver,
            args.repeat,
            args.profile,
            out,
            args.max_unknowns,
            amg_stats=args.amg_stats,
            refines=tuple(args.refines),
        )
    return accuracy_study(args.forms, args.sizes, args.configs, args.repeat, args.max_seconds, out)


if __name__ == "__main__":
    sys.exit(main())
