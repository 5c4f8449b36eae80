"""Library time integrators against the package's own (variable-step BDF2 with the package's
damped Newton and sparse LU) on two start-ups from rest: (a) linear shear with gravity in the
default 10 mm column on 80 elements, to 30 ms; (b) the paper's shallow split-bottom cell
(d = 1.2 mm, H = 20 mm) on the coarse mesh h = d, to 80 ms (it is steady near 75 ms), and
on h = d/2 (one round, default tolerances, differences from the package's answer only).

Candidates, each from the same start (:func:`start`: the rest state with the seed fluidity and
the velocity the walls impose on it, the vector ``integrate`` builds) on the same
discretization:

* ``package``: :func:`granular_fluidity.solve.transient.integrate`, consistent mass;
* ``scipy-BDF``, ``scipy-Radau``: ``scipy.integrate.BDF`` and ``Radau`` (the solvers of
  ``solve_ivp``, stepped one step at a time so that their steps can be counted) on the
  explicit system ``x' = -M_L^-1 R(x)``, with the analytic sparse Jacobian
  ``-M_L^-1 dR/dx``. ``M_L`` is the lumped (row-sum) mass matrix: a slightly different
  spatial discretization, whose distance from the consistent one is measured too;
* ``IDA-band``, ``IDA-dense``: SUNDIALS' IDA through ``scikits.odes`` (optional:
  ``apt-get install libsundials-dev`` for SUNDIALS 6, then ``pip install
  "scikits.odes==2.7.0"``; skipped with a message when missing) on
  ``F(t, x, x') = M x' + R(x) = 0`` with the consistent mass matrix: its band LU on the
  unknowns renumbered by reverse Cuthill-McKee, with IDA's difference-quotient Jacobian (the
  only one scikits.odes 2.7 allows there), or its dense LU with the analytic Jacobian
  ``dR/dx + c_j M`` (the column only); see :func:`run_ida`.

Tolerances are matched in the unknowns' own scales: every candidate gets the package's
absolute tolerances, ``u_tol`` on u and ``s_tol`` on s = ln g (``TimeOptions``); the
libraries' relative tolerance is 1e-10, which leaves the absolute ones in charge. The
package tests ``max|e| <= tol``, the libraries a weighted root-mean-square norm (weaker for
the same tolerance), so each candidate also runs at ten times tighter tolerances and the
comparison is read off the accuracy reached against a reference per cost.

It records the wall time (the candidates timed alternately, A, B, C, ..., A, B, C, ..., and
reported as the ratio to the package's time of the same round), accepted and rejected steps,
residual and Jacobian evaluations, LU factorizations, and the differences of the states
(max |du|, max |ds| over all nodes) at common times from the package's answer and from tight
references: the package at tolerances 1e-3 times the default (consistent mass) and
``scipy-BDF`` at 1e-3 times the default (lumped mass). Writes ``integrators.json`` (with the
run's date, commit, machine and command) and ``integrators.png`` to ``--out`` (default
``benchmarks/results``)::

    python benchmarks/bench_integrators.py            # about 4 minutes on 2 cores
    python benchmarks/bench_integrators.py --quick    # about 30 s: one round, tolerances x 1
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import time
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import reverse_cuthill_mckee
from scipy.sparse.linalg import splu

from granular_fluidity.cells.annular import PAPER_OMEGA, PAPER_RI, PAPER_RO, PAPER_RS
from granular_fluidity.fem.discretize import discretize_annular, discretize_column
from granular_fluidity.fem.forms import Discretization
from granular_fluidity.flows.arguments import resolve_guards
from granular_fluidity.flows.linear_shear import linear_shear_args
from granular_fluidity.flows.split_bottom import split_bottom_args
from granular_fluidity.model.materials import GLASS_BEADS, GRAVITY
from granular_fluidity.solve.options import SolverOptions
from granular_fluidity.solve.problem import solve_momentum
from granular_fluidity.solve.system import System
from granular_fluidity.solve.time_step import TimeStepProblem, mass_matrices
from granular_fluidity.solve.transient import TIME_FORM, TimeOptions, integrate, rest_state
from granular_fluidity.workflows.record_file import write_record

U_TOL, S_TOL = TimeOptions.u_tol, TimeOptions.s_tol
#: The libraries' relative tolerance: small enough that the absolute ones decide.
RTOL = 1e-10
#: The tolerance factor of the references.
REF_FACTOR = 1e-3
CANDIDATES = ("package", "scipy-BDF", "scipy-Radau", "IDA-band", "IDA-dense")
LUMPED = {"scipy-BDF", "scipy-Radau"}


@dataclass
class Case:
    name: str
    label: str
    disc: Discretization
    t_end: float
    times: list[float]


def column_case() -> Case:
    """The default linear-shear column (d = 1 mm, 10 mm, the default top pressure and plate
    speed) on 80 elements, to 30 ms (steady near 33 ms)."""
    depth, d, p_top, V, G, h = linear_shear_args(
        10e-3, 1e-3, None, None, GRAVITY, GLASS_BEADS, TIME_FORM, 10e-3 / 80
    )
    disc = discretize_column(
        depth,
        GLASS_BEADS,
        d,
        h=h,
        V=V,
        p_top=p_top,
        G=G,
        form=TIME_FORM,
        guards=resolve_guards(None),
    )
    return Case("linear_shear", "linear shear, 80 elements", disc, 30e-3, [2e-3, 1e-2, 3e-2])


def split_bottom_case() -> Case:
    """The shallow split-bottom cell d = 1.2 mm, H = 20 mm, h = d (630 nodes), to 80 ms."""
    H, d = 20e-3, 1.2e-3
    cell = split_bottom_args(H, d, PAPER_RI, PAPER_RS, PAPER_RO, PAPER_OMEGA)
    disc = discretize_annular(
        cell, GLASS_BEADS, d, h=d, form=TIME_FORM, guards=resolve_guards(None)
    )
    return Case("split_bottom", "split-bottom, h = d", disc, 80e-3, [2e-3, 1e-2, 3e-2, 8e-2])


def split_bottom_fine_case() -> Case:
    """The same cell on h = d / 2 (2 415 nodes): how the costs grow with the mesh."""
    H, d = 20e-3, 1.2e-3
    cell = split_bottom_args(H, d, PAPER_RI, PAPER_RS, PAPER_RO, PAPER_OMEGA)
    disc = discretize_annular(
        cell, GLASS_BEADS, d, h=0.5 * d, form=TIME_FORM, guards=resolve_guards(None)
    )
    return Case("split_bottom_fine", "split-bottom, h = d/2", disc, 80e-3, [2e-3, 1e-2, 3e-2, 8e-2])


class SemiDiscrete:
    """The semi-discrete system on the free unknowns ``x = [u_free, s]`` of ``disc``:
    ``M x' + R(x) = 0`` with the package's steady residual R, its exact Jacobian and the
    package's mass matrices (consistent ``M``, lumped ``M_L``), counting evaluations."""

    def __init__(self, disc: Discretization, seed: float = TimeOptions.seed_fluidity):
        self.disc = disc
        self.sysm = System(disc)
        f = self.sysm.ufree
        mass = mass_matrices(disc, f)
        self.M = sp.block_diag([mass.uu[f][:, f], mass.ss]).tocsc()
        self.minv = 1.0 / np.asarray(self.M.sum(axis=1)).ravel()
        self.u_base, s0 = rest_state(disc, seed)
        self.u_base[disc.dirichlet] = disc.u_D  # drive = 1 from t = 0 on
        u0 = solve_momentum(self.sysm, self.u_base, s0, SolverOptions())
        self.x0 = self.sysm.join(u0, s0)
        nu, N = self.sysm.nu, disc.N
        self.atol = np.concatenate([np.full(nu, U_TOL), np.full(N, S_TOL)])
        self.nfev = self.njev = 0
        self.calls: list[float] = []

    def nodal(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.sysm.split(self.u_base, x)

    def residual(self, x: np.ndarray) -> np.ndarray:
        self.nfev += 1
        return self.sysm.residual(*self.nodal(x))

    def jacobian(self, x: np.ndarray) -> sp.csr_matrix:
        self.njev += 1
        return self.sysm.jacobian(*self.nodal(x))

    # the explicit system of the lumped mass
    def rhs(self, t: float, x: np.ndarray) -> np.ndarray:
        self.calls.append(t)
        return -self.minv * self.residual(x)

    def rhs_jacobian(self, t: float, x: np.ndarray) -> sp.csc_matrix:
        return (sp.diags(-self.minv) @ self.jacobian(x)).tocsc()


def start(disc: Discretization) -> tuple[np.ndarray, np.ndarray]:
    """The start from rest of ``integrate``, built here: ``(u, s)`` nodal."""
    sd = SemiDiscrete(disc)
    return sd.nodal(sd.x0)


@dataclass
class Outcome:
    success: bool
    message: str
    wall_s: float
    steps: int
    rejected: int | None
    nfev: int
    njev: int
    nlu: int
    states: dict[float, tuple[np.ndarray, np.ndarray]]
    step_t: list[float] = field(default_factory=list)
    step_h: list[float] = field(default_factory=list)
    extra: dict = field(default_factory=dict)


@contextmanager
def counting_time_steps():
    """Count the residual and Jacobian evaluations of the package's time steps (the
    methods of TimeStepProblem, wrapped for the run and restored after)."""
    counts = {"nfev": 0, "njev": 0}
    ev, jac = TimeStepProblem.evaluate, TimeStepProblem.jacobian

    def evaluate(self, x):  # type: ignore[no-untyped-def]
        counts["nfev"] += 1
        return ev(self, x)

    def jacobian(self, x, q):  # type: ignore[no-untyped-def]
        counts["njev"] += 1
        return jac(self, x, q)

    TimeStepProblem.evaluate, TimeStepProblem.jacobian = evaluate, jacobian
    try:
        yield counts
    finally:
        TimeStepProblem.evaluate, TimeStepProblem.jacobian = ev, jac


def run_package(case: Case, factor: float, seed: float = TimeOptions.seed_fluidity) -> Outcome:
    topt = TimeOptions(u_tol=U_TOL * factor, s_tol=S_TOL * factor, seed_fluidity=seed)
    opt = SolverOptions(raise_on_failure=False)
    with counting_time_steps() as counts:
        t0 = time.perf_counter()
        run = integrate(
            case.disc, case.t_end, save_times=case.times, time_options=topt, options=opt
        )
        wall = time.perf_counter() - t0
    states = {float(t): (u, s) for t, u, s in zip(run.t, run.u, run.s)}
    acc = [r for r in run.steps if r["accepted"]]
    return Outcome(
        run.success,
        run.message,
        wall,
        run.accepted_steps,
        run.rejected_steps,
        counts["nfev"],
        counts["njev"],
        run.linear_counts.factorizations,
        states,
        [float(r["t"] + r["h"]) for r in acc],
        [float(r["h"]) for r in acc],
        {"newton_iterations": run.newton_iterations},
    )


def run_scipy(
    case: Case, method: str, factor: float, seed: float = TimeOptions.seed_fluidity
) -> Outcome:
    """scipy's BDF or Radau, one step at a time; a rejected step is counted as a new step
    size tried within one step (a Newton failure retried with the same step after a
    Jacobian update is not counted as one; the Newton failures are counted apart, by
    wrapping the solvers' Newton functions for the run)."""
    from scipy.integrate import BDF, Radau
    from scipy.integrate._ivp import bdf, radau

    module, name = (
        (bdf, "solve_bdf_system") if method == "BDF" else (radau, "solve_collocation_system")
    )
    newton = getattr(module, name)
    failures = [0]

    def counted(*args, **kwargs):  # type: ignore[no-untyped-def]
        out = newton(*args, **kwargs)
        failures[0] += int(not out[0])
        return out

    setattr(module, name, counted)
    try:
        out = _run_scipy(case, BDF if method == "BDF" else Radau, factor, seed)
    finally:
        setattr(module, name, newton)
    out.extra["newton_failures"] = failures[0]
    return out


def _run_scipy(case: Case, cls: type, factor: float, seed: float) -> Outcome:
    from scipy.integrate import Radau

    t0 = time.perf_counter()
    sd = SemiDiscrete(case.disc, seed)
    stages = 3 if cls is Radau else 1
    solver = cls(
        sd.rhs, 0.0, sd.x0, case.t_end, rtol=RTOL, atol=sd.atol * factor, jac=sd.rhs_jacobian
    )
    states = {0.0: sd.nodal(sd.x0)}
    pending = list(case.times)
    step_t, step_h = [], []
    rejected = 0
    message = "reached t_end"
    while solver.status == "running":
        t_old, mark = solver.t, len(sd.calls)
        msg = solver.step()
        if solver.status == "failed":
            message = f"failed at t = {solver.t:.6g} s: {msg}"
            break
        tried = {t for t in sd.calls[mark:] if t != t_old}
        rejected += max(0, math.ceil(len(tried) / stages) - 1)
        step_t.append(solver.t)
        step_h.append(solver.t - t_old)
        if pending and pending[0] <= solver.t * (1 + 1e-12):
            dense = solver.dense_output()
            while pending and pending[0] <= solver.t * (1 + 1e-12):
                tau = pending.pop(0)
                states[tau] = sd.nodal(dense(tau))
    wall = time.perf_counter() - t0
    return Outcome(
        solver.status == "finished",
        message,
        wall,
        len(step_t),
        rejected,
        sd.nfev,
        sd.njev,
        solver.nlu,
        states,
        step_t,
        step_h,
    )


def ida_available() -> str | None:
    """None if scikits.odes' IDA imports, else why not."""
    try:
        from scikits.odes.sundials import ida  # noqa: F401
    except Exception as err:  # ImportError, or a SUNDIALS library that does not load
        return f"{type(err).__name__}: {err}"
    return None


def run_ida(
    case: Case, factor: float, seed: float = TimeOptions.seed_fluidity, linear: str = "band"
) -> Outcome:
    """SUNDIALS IDA (scikits.odes 2.7) on ``M x' + R(x) = 0``, with one of two linear
    solvers:

    * ``"band"``: IDA's band LU on the unknowns renumbered by reverse Cuthill-McKee.
      scikits.odes 2.7 passes a user Jacobian to IDA only with its dense solvers, so IDA
      builds the band Jacobian ``dF/dx + c_j dF/dx'`` by its own difference quotients
      (``2 bw + 1`` residual calls, bw the half bandwidth);
    * ``"dense"``: IDA's dense LU with the analytic Jacobian ``dR/dx + c_j M`` (the one
      solver of scikits.odes 2.7 that takes a user Jacobian; used on the column only, as
      scikits.odes copies the dense matrix element by element).

    A sparse direct solver has no way into IDA through scikits.odes 2.7: its preconditioner
    callback (IDA's GMRES preconditioned by a sparse LU would be one) fails on a misspelt
    attribute (``IDA_data.r_vec``) before it calls the user's function.

    scikits.odes 2.7 gives IDA's counters no Python interface, so they are counted here from
    the calls: in ``"band"``, a residual call whose state differs from the last unperturbed
    one only in unknowns of one column group (indices equal modulo ``2 bw + 1``) is a
    difference quotient, and the group holding index 0 starts a Jacobian (followed by one
    band LU); in ``"dense"`` the Jacobian calls (each followed by one LU); the steps from
    the times of the residual calls (:func:`steps_from_calls`)."""
    from scikits.odes.sundials import ida

    t0 = time.perf_counter()
    sd = SemiDiscrete(case.disc, seed)
    n = sd.x0.size
    perm = np.arange(n)
    bw = None
    if linear == "band":
        J0 = sd.jacobian(sd.x0)
        sd.njev = 0
        pattern = (abs(J0) + abs(J0).T + abs(sd.M)).tocsr()
        perm = reverse_cuthill_mckee(pattern, symmetric_mode=True).astype(np.int64)
        pp = pattern[perm][:, perm].tocoo()
        bw = int(np.max(np.abs(pp.row - pp.col)))
    iperm = np.empty_like(perm)
    iperm[perm] = np.arange(n)
    Mp = sd.M[perm][:, perm].tocsr()
    groups = 2 * bw + 1 if bw is not None else 0
    tally = {"dq_calls": 0, "jacobians": 0}
    base = [np.full(n, np.nan)]

    def resfn(t, y, yp, result):  # type: ignore[no-untyped-def]
        if groups:
            changed = np.flatnonzero(y != base[0])
            if changed.size and np.all(changed % groups == changed[0] % groups):
                tally["dq_calls"] += 1
                tally["jacobians"] += int(changed[0] % groups == 0)
            else:
                base[0] = y.copy()
                sd.calls.append(t)
        else:
            sd.calls.append(t)
        result[:] = Mp @ yp + sd.residual(y[iperm])[perm]
        return 0

    def jacfn(t, y, yp, residual, cj, J):  # type: ignore[no-untyped-def]
        tally["jacobians"] += 1
        J[:, :] = (sd.jacobian(y[iperm])[perm][:, perm] + cj * Mp).toarray()
        return 0

    y0 = sd.x0[perm]
    yp0 = -splu(sd.M).solve(sd.residual(sd.x0))[perm]
    sd.nfev = 0
    opts = {"linsolver": "band", "lband": bw, "uband": bw}
    if linear == "dense":
        opts = {"linsolver": "dense", "jacfn": jacfn}
    solver = ida.IDA(
        resfn,
        rtol=RTOL,
        atol=(sd.atol * factor)[perm],
        old_api=False,
        max_steps=200_000,
        tstop=case.t_end,
        **opts,
    )
    sol = solver.solve([0.0, *case.times], y0, yp0)
    wall = time.perf_counter() - t0
    states = {0.0: sd.nodal(sd.x0)}
    out = list(zip(sol.values.t, sol.values.y))
    if sol.tstop.t is not None:
        out += list(zip(np.atleast_1d(sol.tstop.t), np.atleast_2d(sol.tstop.y)))
    for t, y in out:
        # the stop time comes back rounded to single precision (within 1e-7 relative)
        near = [tau for tau in case.times if abs(t - tau) <= 1e-6 * tau]
        if near:
            states[near[0]] = sd.nodal(np.asarray(y)[iperm])
    ok = sol.flag >= 0 and all(t in states for t in case.times)
    step_t, rejected = steps_from_calls(sd.calls, 0.0)
    extra = {"unknowns": n}
    if linear == "band":
        extra |= {
            "bandwidth": bw,
            "jacobian": "IDA's difference quotients (band)",
            "nfev_difference_quotients": tally["dq_calls"],
        }
    else:
        extra |= {"jacobian": "analytic (dense)"}
    return Outcome(
        ok,
        str(sol.message),
        wall,
        len(step_t),
        rejected,
        sd.nfev,
        tally["jacobians"],
        tally["jacobians"],
        states,
        step_t,
        list(np.diff([0.0, *step_t])),
        extra,
    )


def steps_from_calls(calls: list[float], t0: float) -> tuple[list[float], int]:
    """The accepted step ends and the number of rejected attempts of a one-step (BDF-type)
    method from the times of its residual calls: every attempt evaluates the residual at its
    new time only; an attempt is accepted when the next one lies further on (a rejection
    retries with a smaller step from the same point); repeated calls at one time (Newton
    iterations, a retry after a Jacobian update) are one attempt."""
    tried: list[float] = []
    for t in calls:
        if t != t0 and (not tried or t != tried[-1]):
            tried.append(t)
    accepted = [t for t, nxt in zip(tried, [*tried[1:], math.inf]) if nxt > t]
    return accepted, len(tried) - len(accepted)


def _plain(v):  # type: ignore[no-untyped-def]
    if isinstance(v, (np.integer, int)):
        return int(v)
    if isinstance(v, (np.floating, float)):
        return float(v)
    return str(v)


RUNNERS: dict[str, Callable[..., Outcome]] = {
    "package": run_package,
    "scipy-BDF": lambda case, factor, **kw: run_scipy(case, "BDF", factor, **kw),
    "scipy-Radau": lambda case, factor, **kw: run_scipy(case, "Radau", factor, **kw),
    "IDA-band": run_ida,
    "IDA-dense": lambda case, factor, **kw: run_ida(case, factor, linear="dense", **kw),
}


def differences(a: Outcome, b: Outcome, times: list[float]) -> list[dict]:
    """max |du|, max |ds| (all nodes) between two runs at the common times."""
    out = []
    for t in times:
        if t in a.states and t in b.states:
            (ua, sa), (ub, sb) = a.states[t], b.states[t]
            du, ds = float(np.max(np.abs(ua - ub))), float(np.max(np.abs(sa - sb)))
        else:
            du = ds = None
        out.append({"t_s": t, "max_du": du, "max_ds": ds})
    return out


def summary(o: Outcome) -> dict:
    return {
        "success": o.success,
        "message": o.message,
        "steps": o.steps,
        "rejected": o.rejected,
        "nfev": o.nfev,
        "njev": o.njev,
        "nlu": o.nlu,
        **o.extra,
        "step_t": o.step_t,
        "step_h": o.step_h,
    }


#: The largest system (unknowns) on which IDA's dense solver runs.
DENSE_MAX = 400


def bench_case(
    case: Case, candidates: list[str], factors: list[float], rounds: int, references: bool = True
) -> dict:
    """Every candidate at every tolerance factor, timed alternately over ``rounds``; the
    counts and states of the first round; the references (unless ``references`` is False:
    then the differences from the package's answer only); the differences."""
    n = System(case.disc).nu + case.disc.N
    candidates = [c for c in candidates if c != "IDA-dense" or n <= DENSE_MAX]
    # the identical start: integrate's own t = 0 state against the one built here
    u0, s0 = start(case.disc)
    pk0 = run_package(Case(case.name, case.label, case.disc, 1e-7, [1e-7]), 1.0)
    start_diff = max(
        float(np.max(np.abs(pk0.states[0.0][0] - u0))),
        float(np.max(np.abs(pk0.states[0.0][1] - s0))),
    )
    print(
        f"{case.label}: {case.disc.N} nodes; start from rest identical to integrate's "
        f"within {start_diff:.1e}",
        flush=True,
    )
    refs = {}
    if references:
        refs["consistent"] = RUNNERS["package"](case, REF_FACTOR)
        refs["lumped"] = RUNNERS["scipy-BDF"](case, REF_FACTOR)
    check = next((c for c in ("IDA-dense", "IDA-band") if c in candidates), None)
    if (
        check is not None and references
    ):  # an independent integrator of the same (consistent) system
        refs["consistent_check"] = RUNNERS[check](case, REF_FACTOR)
        refs["consistent_check"].extra["candidate"] = check
    for k, r in refs.items():
        print(f"  reference ({k}): {r.steps} steps, {r.wall_s:.2f} s, {r.message}", flush=True)
    keys = [(c, f) for f in factors for c in candidates]
    first: dict = {}
    walls: dict = {k: [] for k in keys}
    ratios: dict = {k: [] for k in keys}
    for rnd in range(rounds):
        this = {}
        for c, f in keys:
            o = RUNNERS[c](case, f)
            this[(c, f)] = o.wall_s
            walls[(c, f)].append(o.wall_s)
            if rnd == 0:
                first[(c, f)] = o
                print(
                    f"  {c:12s} tol x{f:g}: {o.wall_s:6.2f} s, {o.steps} steps "
                    f"({o.rejected} rejected, {o.extra.get('newton_failures', '-')} Newton "
                    f"failures), {o.nfev} f, {o.njev} J, {o.nlu} LU; "
                    f"{o.message}",
                    flush=True,
                )
        for c, f in keys:
            ratios[(c, f)].append(this[(c, f)] / this[("package", f)])
    rows = []
    pkg = first[("package", 1.0)]
    for c, f in keys:
        o = first[(c, f)]
        own_ref = refs.get("lumped" if c in LUMPED else "consistent")
        consistent = refs.get("consistent")
        rows.append(
            {
                "candidate": c,
                "tol_factor": f,
                "u_tol": U_TOL * f,
                "s_tol": S_TOL * f,
                "mass": "lumped" if c in LUMPED else "consistent",
                "wall_s": walls[(c, f)],
                "wall_s_median": float(np.median(walls[(c, f)])),
                "ratio_to_package": ratios[(c, f)],
                "ratio_median": float(np.median(ratios[(c, f)])),
                **summary(o),
                "vs_package": differences(o, pkg, case.times),
                "vs_reference_consistent": (
                    differences(o, consistent, case.times) if consistent else None
                ),
                "vs_reference_own_mass": differences(o, own_ref, case.times) if own_ref else None,
            }
        )
    return {
        "case": case.name,
        "label": case.label,
        "nodes": int(case.disc.N),
        "unknowns": int(System(case.disc).nu + case.disc.N),
        "t_end_s": case.t_end,
        "times_s": case.times,
        "start_difference": start_diff,
        "references": {
            k: {
                **summary(r),
                "wall_s": r.wall_s,
                "tol_factor": REF_FACTOR,
                "mass": "lumped" if k == "lumped" else "consistent",
            }
            for k, r in refs.items()
        },
        "lumping_difference": (
            differences(refs["lumped"], refs["consistent"], case.times) if refs else None
        ),
        "reference_check": (
            differences(refs["consistent_check"], refs["consistent"], case.times)
            if "consistent_check" in refs
            else None
        ),
        "rows": rows,
    }


def seed_probe(case: Case, candidates: list[str]) -> list[dict]:
    """Robustness of the early transient: seeds 10 times larger and smaller (default
    tolerances): success, steps, rejections."""
    out = []
    for seed in (1e-5, 1e-7):
        for c in candidates:
            o = RUNNERS[c](case, 1.0, seed=seed)
            out.append(
                {
                    "seed_fluidity": seed,
                    "candidate": c,
                    "wall_s": o.wall_s,
                    **{
                        k: v for k, v in summary(o).items() if k not in ("step_t", "step_h", "info")
                    },
                }
            )
            print(
                f"  seed {seed:g} {c:12s}: {o.wall_s:.2f} s, {o.steps} steps "
                f"({o.rejected} rejected), {o.message}",
                flush=True,
            )
    return out


def _worst(diffs: list[dict], key: str) -> float | None:
    vals = [d[key] for d in diffs if d[key] is not None]
    return max(vals) if len(vals) == len(diffs) else None


def table(results: list[dict]) -> str:
    """The results as a markdown table: per case and candidate, the median time ratio to the
    package's, the counts, and the largest differences over the common times from the tight
    reference of the consistent mass (and of the candidate's own mass)."""
    head = (
        "| case | candidate | tol | time (s) | / package | steps | rejected | f | J | LU | "
        "max du, ds vs reference | vs own-mass reference |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|---|\n"
    )
    lines = []
    for res in results:
        for r in res["rows"]:
            ref = r["vs_reference_consistent"]
            own = r["vs_reference_own_mass"]

            def pair(d: list[dict] | None) -> str:
                if d is None:
                    return "-"
                du, ds = _worst(d, "max_du"), _worst(d, "max_ds")
                return "failed" if du is None else f"{du:.1e}, {ds:.1e}"

            rej = r["rejected"]
            if r.get("newton_failures"):
                rej = f"{rej} (+{r['newton_failures']} Newton)"
            lines.append(
                f"| {res['case']} | {r['candidate']} | x{r['tol_factor']:g} | "
                f"{r['wall_s_median']:.2f} | {r['ratio_median']:.2f} | {r['steps']} | {rej} | "
                f"{r['nfev']} | {r['njev']} | {r['nlu']} | "
                f"{pair(ref) if ref else pair(r['vs_package']) + ' (vs package)'} | "
                f"{pair(own) if r['mass'] == 'lumped' else '='} |"
            )
    return head + "\n".join(lines)


def plot(results: list[dict], path: str) -> None:
    """Top: each case's wall time per candidate over the package's (median of the rounds).
    Bottom: the largest difference in ln g from the tight reference of the candidate's own
    mass matrix (its integration error), default tolerances, with the distance between the
    lumped and the consistent references; and the accepted steps of the split-bottom cell."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullFormatter

    ncol = max(3, len(results))
    fig, axes = plt.subplots(2, ncol, figsize=(5.2 * ncol, 8.5), constrained_layout=True)
    colors = {
        "package": "k",
        "scipy-BDF": "tab:blue",
        "scipy-Radau": "tab:orange",
        "IDA-band": "tab:green",
        "IDA-dense": "tab:red",
    }
    for j, res in enumerate(results):
        a = axes[0, j]
        rows = res["rows"]
        factors = sorted({r["tol_factor"] for r in rows}, reverse=True)
        names = [c for c in CANDIDATES if any(r["candidate"] == c for r in rows)]
        width = 0.8 / len(factors)
        for i, f in enumerate(factors):
            vals = [
                next(
                    (
                        r["ratio_median"]
                        for r in rows
                        if r["candidate"] == c and r["tol_factor"] == f
                    ),
                    np.nan,
                )
                for c in names
            ]
            x = np.arange(len(names)) + (i - (len(factors) - 1) / 2) * width
            a.bar(x, vals, width, label=f"tolerances x {f:g}", alpha=1.0 - 0.4 * i)
        a.axhline(1.0, color="k", lw=0.8)
        a.set_xticks(range(len(names)), names, fontsize=8)
        a.set_ylabel("wall time / package's")
        a.set_title(f"{res['label']} ({res['nodes']} nodes)")
        a.legend(fontsize=8)
    with_refs = [res for res in results if res["lumping_difference"] is not None]
    for j, res in enumerate(with_refs):
        b = axes[1, j]
        for r in res["rows"]:
            d = r["vs_reference_own_mass"]
            if r["tol_factor"] != 1.0 or d is None:
                continue
            pts = [(x["t_s"] * 1e3, x["max_ds"]) for x in d if x["max_ds"] is not None]
            if pts:
                b.loglog(*zip(*pts), "o-", color=colors[r["candidate"]], label=r["candidate"])
        lump = res["lumping_difference"]
        b.loglog(
            [x["t_s"] * 1e3 for x in lump],
            [x["max_ds"] for x in lump],
            ":",
            color="gray",
            lw=2,
            label="lumped vs consistent mass",
        )
        b.axhline(S_TOL, color="k", lw=0.6, ls="--")
        b.xaxis.set_minor_formatter(NullFormatter())
        ticks = [t * 1e3 for t in res["times_s"]]
        b.set_xticks(ticks, [f"{t:g}" for t in ticks])
        b.set_xlabel("t (ms)")
        b.set_ylabel("max |ln g - reference| (own mass), tolerances x 1")
        b.set_title(res["label"])
        b.legend(fontsize=8)
    c = axes[1, len(with_refs)]
    res = next((r for r in results if r["case"] == "split_bottom"), results[0])
    for r in res["rows"]:
        if r["tol_factor"] == 1.0 and r["step_t"]:
            c.loglog(
                np.asarray(r["step_t"]) * 1e3,
                r["step_h"],
                ".",
                ms=3,
                color=colors[r["candidate"]],
                label=r["candidate"],
            )
    c.set_xlabel("t (ms)")
    c.set_ylabel("accepted step (s)")
    c.set_title(f"steps, {res['label']}, tolerances x 1")
    c.legend(fontsize=8)
    for k in range(len(with_refs) + 1, ncol):
        axes[1, k].axis("off")
    fig.suptitle("start-up from rest: library integrators against the package's BDF2")
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--quick",
        action="store_true",
        help="one round, default tolerances only, no seed probe, no finer mesh",
    )
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results"))
    args = ap.parse_args(argv)
    candidates = list(CANDIDATES)
    why = ida_available()
    if why is not None:
        print(
            f"IDA skipped (scikits.odes not importable: {why}); install SUNDIALS 6 "
            "(apt-get install libsundials-dev) and pip install 'scikits.odes==2.7.0'"
        )
        candidates = [c for c in candidates if not c.startswith("IDA")]
    factors = [1.0] if args.quick else [1.0, 0.1]
    rounds = 1 if args.quick else 3
    t_all = time.perf_counter()
    results = []
    probe = []
    for make in (column_case, split_bottom_case):
        case = make()
        results.append(bench_case(case, candidates, factors, rounds))
        if not args.quick and case.name == "linear_shear":
            probe = seed_probe(case, candidates)
    if not args.quick:  # the finer mesh: one round, default tolerances, no references
        results.append(bench_case(split_bottom_fine_case(), candidates, [1.0], 1, False))
    os.makedirs(args.out, exist_ok=True)
    name = "integrators_quick" if args.quick else "integrators"
    record = {
        "cases": results,
        "seed_probe": probe,
        "ida": "used" if why is None else f"skipped: {why}",
        "rtol_libraries": RTOL,
        "reference_factor": REF_FACTOR,
        "rounds": rounds,
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "python": platform.python_version(),
        "versions": _versions(),
        "command": "python benchmarks/bench_integrators.py " + " ".join(sys.argv[1:]),
        "total_wall_s": time.perf_counter() - t_all,
    }
    write_record(os.path.join(args.out, name + ".json"), record)
    print(table(results))
    plot(results, os.path.join(args.out, name + ".png"))
    print(
        f"wrote {os.path.join(args.out, name)}.json, .png ({record['total_wall_s']:.0f} s in all)"
    )
    return 0


def _versions() -> dict:
    import scipy

    out = {"numpy": np.__version__, "scipy": scipy.__version__}
    try:
        from importlib.metadata import version

        out["scikits.odes"] = version("scikits.odes")
    except Exception:  # not installed
        out["scikits.odes"] = None
    return out


if __name__ == "__main__":
    sys.exit(main())
