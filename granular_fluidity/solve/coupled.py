"""Nonlinear solution of the coupled (u, s = ln g) problem on one mesh (:func:`solve_coupled`).

The algorithm:

1. **Picard start** (``picard_sweeps`` sweeps), where the start is not given and the velocity
   is not eliminated (item 4): solve the momentum equation for u at fixed g (linear,
   symmetric positive definite), then the fluidity equation for s at fixed u (a damped Newton
   iteration on that block alone). A start that gives the velocity only (the band start)
   and the finest level of :func:`solve_sequenced` (``Strategy.fine_fluidity_sweep``)
   run the fluidity half alone, at the given velocity.
2. **Newton** on the coupled system with the exact Jacobian (:func:`forms.jacobian`), damped by
   Deuflhard's *natural monotonicity test*: a step ``x + lam dx`` is accepted when the
   simplified Newton correction ``dx_bar = -J(x)^-1 R(x + lam dx)``, computed with the same
   factorization, is shorter than ``dx`` (``|dx_bar| < (1 - lam/4) |dx|``). The test is affine
   invariant, so the ~1e10 difference in scale between the momentum and fluidity residuals does
   not matter. The damping factor is predicted from the previous step and corrected from the
   trial (Deuflhard, *Newton Methods for Nonlinear Problems*, 2004, NLEQ-ERR).

3. **Quasi-Newton steps** (``Strategy.quasi_newton``): once a full step contracts below
   1/4, with a direct solver, the next steps reuse its factorization through Broyden's rank-one
   updates (Deuflhard's QNERR), as long as each contracts below 1/2 (a step that does not is
   rejected and Newton resumes from the point before it).
4. **Nonlinear elimination** (``Strategy.eliminate_u``): on a level solved from the cold
   start, the iteration is Newton's method on the fluidity alone. The momentum equation is
   linear in u at fixed g; its solution ``u(s)`` is computed at the start and at every damping
   trial ``s + lam ds`` (one symmetric positive definite solve each; a trial whose linearized
   velocity already passes the momentum part of the residual test keeps it), so every iterate
   passes that part of the test and the monotonicity test compares the ln g components of the
   corrections. The correction itself is the coupled Newton correction (its ln g part is the
   reduced problem's Newton correction, the Schur complement step). This replaces the Picard
   sweeps there. Where a rigid region's stress ratio strays across mu_s, the trial velocity
   is the one its fluidity actually carries, not the linearized one. (No quasi-Newton steps
   there: every trial's velocity is recomputed.)

Convergence test (both must hold):

* **step**: ``max |dx| <= step_tol`` over all free unknowns. u is dimensionless and s is
  ``ln g``, so this is an absolute tolerance on omega and a relative one on g. After a full
  step (``lam = 1``, contraction ``theta < 1/2``) the simplified correction ``dx_bar`` that the
  monotonicity test has just computed stands in for ``dx`` (it differs from the next Newton
  correction by ``O(theta |dx_bar|)``), which saves the last Jacobian and factorization; the
  result is then ``x + dx_bar`` (such a record has ``simplified_correction: True``);
* **residual**: for each block b in (u, s), ``||R_b||_2 <= max(rtol * ||A_b||_2, F_b)`` where
  ``A_b`` is the same residual assembled from the absolute values of its integrands (the size
  of the terms the residual balances) and ``F_b = roundoff_ulps * eps * ||(|J| |x|)_b||_2``
  is the round-off floor: what the residual changes by, to first order, when every unknown
  (free and Dirichlet) is perturbed by ``roundoff_ulps`` units in its last place (``eps`` the
  machine epsilon, ``|J|`` the entrywise absolute Jacobian). Dirichlet rows excluded. The
  floor matters where a region rotating rigidly with a wall has a large viscosity ``P/g``:
  there the momentum residual of ``omega ~ 1`` cannot be evaluated more accurately than
  ``eps |K| |u|``, which can exceed ``rtol ||A_u||`` (two cells of the random family
  stagnated at 1.5e-6 and 1.6e-6 with steps of 1e-13, their residual 0.08 times that floor).
  On the cells of the paper the floor is far below ``rtol ||A_b||`` and has no effect. The
  floor costs a Jacobian assembly, so it is evaluated only where the step test passes and a
  plain relative residual ``||R_b|| / ||A_b||`` (the records' ``rel_residual``) exceeds
  ``rtol``; the record then also holds ``rel_residual_floored``,
  ``||R_b|| / max(||A_b||, F_b / rtol)``, at most ``rtol`` exactly when the test holds.

Continuation (pnas2013, ``Strategy.ratio_caps``): before the exact problem, each solve
runs the same damped Newton iteration, to ``stage_tol``, on the problem whose ratio g_loc/g is
saturated at each cap in turn (:mod:`granular_fluidity.model.rheology`); the exact problem then has
the test above, so the continuation changes the path, not the answer. With the direct solver,
each problem after a converged stage starts with quasi-Newton steps through that stage's last
factorization (``Strategy.stage_handover``; item 3), its first step a chord step.

Positivity of g is built in (g = exp(s)). Every iterate's residual is checked for NaN/inf.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from typing import cast

import numpy as np
import scipy.sparse as sp

from ..fem import forms
from ..fem.forms import Discretization
from ..model.rheology import ratio_cap_change
from ..numerics.linear import AMGReuse, LinearCounts, LinearSolver, uses_amg
from ..numerics.newton import Handover, SolverError, builds_jacobian, checked_solve
from ..numerics.newton import nmt_newton as _nmt_newton
from .options import MAX_COARSE_LEVELS, NonConvergenceWarning, SolverOptions
from .result import NewtonResult
from .starts import rigid_limit_start
from .system import System

__all__ = ["HANDOVER_CAP_CHANGE", "initial_guess", "solve_coupled"]


#: A coupled Jacobian with the Schur block its AMG preconditioner takes (None for LU).
_WithSchur = tuple[sp.csr_matrix, sp.csr_matrix | None]


def _solve_u(
    sysm: System,
    u: np.ndarray,
    s: np.ndarray,
    opt: SolverOptions,
    counts: LinearCounts | None = None,
    cache: AMGReuse | None = None,
    skip_below: float = 0.0,
) -> np.ndarray:
    """Momentum at fixed g: one linear solve (the equation is linear in u). With
    ``skip_below > 0``, u is returned as it is if its relative momentum residual
    ``||R_u|| / ||A_u||`` (free rows, see the module docstring) is already at most that."""
    disc = sysm.disc
    q = forms.quad_state(disc, u, s)
    Ru = forms.residual(disc, u, s, q)[0]
    f = sysm.ufree
    if skip_below > 0.0:
        Au = forms.residual_scale(disc, u, s, q)[0]
        if np.linalg.norm(Ru[f]) <= skip_below * np.linalg.norm(Au[f]):
            return u
    Juu = forms.jacobian(disc, u, s, q, blocks="uu")[0]
    K = Juu[f][:, f]
    du = checked_solve(
        opt.linear(K, spd=True, counts=counts, cache=cache),
        -Ru[f],
        1e-10,
        None,
        "momentum solve at fixed g",
        [],
        None,
    )
    out = u.copy()
    out[f] += du
    return out


def initial_guess(disc: Discretization) -> tuple[np.ndarray, np.ndarray]:
    """Start: u solved with a uniform fluidity, then ln g from a constant typical value
    ``g0 = max(speed) / (2 mu_s L)``, L the domain extent: a fluidity whose stress ratio is
    well above mu_s (mu = mu_s exactly is a spurious root of the pnas2013 form in uniform
    shear)."""
    N = disc.N
    u = np.zeros(N)
    u[disc.dirichlet] = disc.u_D
    X = disc.basis.doflocs
    L = float(np.max(X.max(axis=1) - X.min(axis=1)))
    g0 = float(np.max(disc.speed)) / (2.0 * disc.material.mu_s * L)
    s = np.full(N, np.log(g0))
    return u, s


def solve_coupled(
    disc: Discretization,
    options: SolverOptions | None = None,
    x0: tuple[np.ndarray, np.ndarray | None] | None = None,
    *,
    keep_u: bool = False,
) -> NewtonResult:
    """Solve the coupled problem; see the module docstring for the algorithm and the test.

    ``x0 = (u, s)`` is a start (nodal arrays); ``s`` may be None, for the fluidity of
    :func:`~granular_fluidity.solve.starts.rigid_limit_start` at u (the cold start's uniform
    fluidity where u has no shear).
    With ``keep_u`` the Picard sweeps keep ``x0``'s velocity: they solve only the fluidity
    equation at that u (no momentum solves), so that a start that prescribes the flow (a
    band profile, :func:`~granular_fluidity.solve.starts.band_start`) gets its fluidity from it.

    Runs with one BLAS thread: the solve makes many BLAS calls on vectors and thin matrices
    (norms, Krylov updates, SuperLU's level-2 kernels), for which a multithreaded BLAS spends
    more time waking its threads than computing (the AMG path was 2x slower on 2 cores). The
    limit is process-wide while the solve runs (threadpoolctl): other threads of the program
    get one BLAS thread meanwhile.
    """
    from threadpoolctl import threadpool_limits

    counts = LinearCounts()
    with threadpool_limits(limits=1, user_api="blas"):
        try:
            try:
                return _solve_coupled(disc, options, x0, counts, keep_u)
            except (ArithmeticError, ValueError, np.linalg.LinAlgError) as err:
                # a numerical failure below the solver (say a non-finite value reaching a
                # factorization or an AMG setup): a failed solve like any other. The inputs
                # were validated when the discretization was built.
                raise SolverError(
                    f"numerical failure in the solve: {type(err).__name__}: {err}", []
                ) from err
        except SolverError as err:  # what the failed solve cost, for the caller's totals
            err.linear_counts = counts
            raise


def _solve_coupled(
    disc: Discretization,
    options: SolverOptions | None,
    x0: tuple[np.ndarray, np.ndarray | None] | None,
    counts: LinearCounts,
    keep_u: bool = False,
) -> NewtonResult:
    opt = options or SolverOptions()
    t_start = time.perf_counter()
    sysm = System(disc)
    amg_cache = AMGReuse()  # the AMG coarsenings of this solve's matrices (amg_reuse)
    start_factorizations = 0
    if x0 is None:
        u, s = initial_guess(disc)
    else:
        u = x0[0].copy()
        u[disc.dirichlet] = disc.u_D
        s0 = rigid_limit_start(disc, u, counts) if x0[1] is None else x0[1]
        start_factorizations = counts.factorizations
        s = initial_guess(disc)[1] if s0 is None else s0.copy()
    picard_hist: list = []
    # continuation in the ratio cap (pnas2013), from any start: an interpolated coarser
    # solution has the same strays above mu_s in rigid regions as a Picard start
    caps = tuple(opt.strategy.ratio_caps) if disc.form == "pnas2013" else ()
    q0 = forms.quad_state(disc, u, s) if caps and x0 is not None else None
    if (
        q0 is not None
        and _meets(sysm, u, s, opt.strategy.stage_tol, q0)
        and _cap_inactive(disc, u, s, caps[0], q0)
    ):
        # a start that already meets the capped stages' tolerance on the exact problem (a
        # restart, a warm start from a neighbouring cell) goes straight to the exact problem,
        # unless the cap would still change g_loc/g somewhere: meeting the tolerance does not
        # make a start safe (measured on the d = 0.35 mm, H = 35 mm cell, whose cap acts at
        # the finest level's start: a start made to meet it took the exact problem 36 steps)
        caps = ()
    q0 = None  # large (a quadrature state): not kept through the solve
    cap0 = caps[0] if caps else None
    # nonlinear elimination of the velocity: from a cold start it replaces the Picard sweeps
    eliminate = opt.strategy.eliminate_u == "always" or (
        opt.strategy.eliminate_u == "cold" and x0 is None and not keep_u
    )
    sweeps = 0 if eliminate and x0 is None else opt.strategy.picard_sweeps

    def eval_s(uf: np.ndarray) -> Callable[[np.ndarray], tuple[np.ndarray, forms.QuadState]]:
        def evaluate(sv: np.ndarray) -> tuple[np.ndarray, forms.QuadState]:
            q = forms.quad_state(disc, uf, sv, ratio_cap=cap0)
            return forms.residual(disc, uf, sv, q)[1], q

        return evaluate

    def jac_s(uf: np.ndarray) -> Callable[[np.ndarray, forms.QuadState], sp.csr_matrix]:
        return lambda sv, q: forms.jacobian(disc, uf, sv, q, blocks="ss")[3]

    for sweep in range(sweeps):
        if not keep_u:
            u = _solve_u(sysm, u, s, opt, counts)
        try:
            s_new, ok, msg, h = _nmt_newton(
                eval_s(u),
                jac_s(u),
                s,
                step_tol=1e-3,
                rtol=np.inf,
                max_iter=30,
                lambda_min=opt.strategy.lambda_min,
                check_residual=lambda x, R, q: (0.0,),
                verbose=False,
                label=f"picard {sweep}",
                max_step=opt.strategy.max_step,
                prepare=lambda J: opt.linear(J, counts=counts, cache=amg_cache),
                eta_max=opt.strategy.krylov_tol,
                quasi_newton=opt.strategy.quasi_newton,
            )
        except SolverError as err:  # keep the last finite iterate of the sweep
            s_new, ok, msg, h = err.x, False, str(err), err.history
        picard_hist.append(
            {
                "sweep": sweep,
                "fluidity_iterations": len(h),
                "message": msg,
                "factorizations": sum(1 for r in h if builds_jacobian(r)),
                # the sweep's momentum solve, and the closing one after the last sweep
                "momentum_solves": (0 if keep_u else 1)
                + (1 if sweep == sweeps - 1 and not keep_u else 0),
            }
        )
        s = s_new
        if keep_u and not ok:
            # a prescribed flow whose fluidity cannot be found is a start not worth a Newton
            # iteration (seen: a band start that then crawled at lambda ~ 1e-3 for 200
            # steps): give it up, so that the caller solves the level from Picard instead
            raise SolverError(
                f"the fluidity of the given velocity did not converge ({msg})", picard_hist, None
            )
    if sweeps and not keep_u:
        u = _solve_u(sysm, u, s, opt, counts)
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(s))):
        # there is no finite iterate to return, whatever raise_on_failure says
        raise SolverError("the Picard start produced non-finite values", picard_hist, None)

    u_base = u.copy()

    # the last factorization of a converged capped stage starts the next problem's iteration
    handover = Handover() if opt.strategy.stage_handover else None

    def newton(x: np.ndarray, cap: float | None, label: str) -> tuple[np.ndarray, bool, str, list]:
        def evaluate(x: np.ndarray) -> tuple[np.ndarray, forms.QuadState]:
            uu, ss = sysm.split(u_base, x)
            q = forms.quad_state(disc, uu, ss, ratio_cap=cap)
            return sysm.residual(uu, ss, q), q

        def jacobian(x: np.ndarray, q: forms.QuadState) -> _WithSchur:
            # the matrix, and the approximate Schur complement if an AMG solver will take it
            J = sysm.jacobian(*sysm.split(u_base, x), q)
            amg = uses_amg(opt.linear_solver, J.shape[0], opt.strategy.amg_threshold)
            return J, forms.schur_fluidity_block(disc, q) if amg else None

        def prepare(JS: _WithSchur) -> LinearSolver:
            return opt.linear(JS[0], sysm.nu, counts=counts, cache=amg_cache, schur=JS[1])

        tol = opt.strategy.stage_tol if cap is not None else 0.0
        rtol = max(opt.rtol, tol)

        def check(x: np.ndarray, R: np.ndarray, q: forms.QuadState) -> tuple[float, float]:
            return sysm.rel_residuals(*sysm.split(u_base, x), R, q)

        def floored(x: np.ndarray, R: np.ndarray, q: forms.QuadState) -> tuple[float, float]:
            return sysm.rel_residuals(
                *sysm.split(u_base, x), R, q, rtol, opt.strategy.roundoff_ulps
            )

        project = monitor = None
        if eliminate:

            def project(x: np.ndarray) -> np.ndarray:
                uu, ss = sysm.split(u_base, x)
                # a trial whose velocity already passes the exact test's momentum residual
                # keeps it (near the solution the full steps' trials do): a new solve there
                # would only add its round-off to the converging iteration
                u_t = _solve_u(sysm, uu, ss, opt, counts, amg_cache, skip_below=opt.rtol)
                return x if u_t is uu else sysm.join(u_t, ss)

            monitor = slice(sysm.nu, None)

        hist: list = []
        try:
            x, ok, msg, hist = _nmt_newton(
                evaluate,
                jacobian,
                x,
                step_tol=max(opt.step_tol, tol),
                rtol=rtol,
                max_iter=opt.max_iter,
                lambda_min=opt.strategy.lambda_min,
                check_residual=check,
                verbose=opt.verbose,
                label=label,
                max_step=opt.strategy.max_step,
                prepare=prepare,
                eta_max=opt.strategy.krylov_tol,
                floor_residual=floored if opt.strategy.roundoff_ulps > 0 else None,
                project=project,
                monitor=monitor,
                quasi_newton=opt.strategy.quasi_newton,
                handover=handover,
                describe=sysm.describe,
            )
        except SolverError as err:
            hist = err.history
            raise
        finally:  # every record says which problem it belongs to, failed stages' too
            for rec in hist:
                rec["ratio_cap"] = cap
        return x, ok, msg, hist

    x = sysm.join(u, s)
    done: list = []  # the records of the capped stages
    stages: list = []
    for cap in caps:
        x_k: np.ndarray | None
        try:
            x_k, ok_k, msg_k, hist_k = newton(x, cap, f"newton cap {cap:g}")
        except SolverError as err:  # a failed stage is only a worse start (flat x here)
            x_k = err.x if isinstance(err.x, np.ndarray) else None
            ok_k, msg_k, hist_k = False, str(err), err.history
        if x_k is not None and np.all(np.isfinite(x_k)):
            x = x_k
        # a stage whose cap still hides stray points (g_loc/g far above 1, where the capped
        # Jacobian is insensitive) hands nothing on: measured, a chord step through it
        # contracted and led the exact problem into a crawl (lambda = 0.1, 30 steps)
        if (
            handover is not None
            and handover.solver is not None
            and not _cap_inactive(disc, *sysm.split(u_base, x), cap)
        ):
            handover.solver = None
        done += hist_k
        # its records (a converged stage's closing check applies its last correction too)
        stages.append(
            {"ratio_cap": cap, "converged": ok_k, "iterations": len(hist_k), "message": msg_k}
        )
    try:
        x, ok, msg, hist = newton(x, None, "newton")
    except SolverError as err:
        if err.x is None:
            raise
        if opt.raise_on_failure:  # the documented (u, s), not the flat [u_free, s]
            raise SolverError(
                str(err), done + err.history, sysm.split(u_base, cast(np.ndarray, err.x))
            ) from err
        x, ok, msg, hist = cast(np.ndarray, err.x), False, str(err), err.history
    hist = done + hist
    steps = _steps(hist, ok)
    if ok and stages:
        capped = sum(st["iterations"] for st in stages)
        msg = (
            f"converged in {steps} iterations: {capped} with g_loc/g capped, {steps - capped} exact"
        )
    u, s = sysm.split(u_base, x)
    wall = time.perf_counter() - t_start
    if not ok and hist and hist[-1].get("stalled"):
        msg = f"{msg}. {_stall_advice(opt, hist[-1], disc)}"
    if not ok:
        if opt.raise_on_failure:
            raise SolverError(msg, hist, (u, s))
        warnings.warn(msg, NonConvergenceWarning, stacklevel=3)
    return NewtonResult(
        u=u,
        s=s,
        converged=ok,
        message=msg,
        iterations=steps,
        history=hist,
        picard_history=picard_hist,
        wall_time=wall,
        continuation=stages,
        linear_counts=counts,
        start_factorizations=start_factorizations,
    )


def _stall_advice(opt: SolverOptions, rec: dict, disc: Discretization) -> str:
    """What a user can try after a stalled Newton iteration whose last record is ``rec``."""
    tips = []
    if rec.get("linear_solver") != "direct":
        tips.append('linear_solver="direct" (LU instead of AMG-preconditioned GMRES)')
    if opt.coarse_levels < MAX_COARSE_LEVELS:
        tips.append(f"coarse_levels={opt.coarse_levels + 1} (a coarser first level)")
    tips.append("a start from a converged neighbouring cell (start=...)")
    if disc.form == "pnas2013":
        tips.append('form="dynamic2014", whose iteration is easier far from the solution')
    return "What to try: " + "; ".join(tips) + "."


#: The largest change the cap may make to g_loc/g at any quadrature point of a capped stage's
#: solution for that stage to hand its factorization to the next problem
#: (``Strategy.stage_handover``), and of a start that meets ``stage_tol`` for it to skip
#: the capped stages (``Strategy.ratio_caps``).
HANDOVER_CAP_CHANGE = 0.1


def _cap_inactive(
    disc: Discretization,
    u: np.ndarray,
    s: np.ndarray,
    cap: float,
    q: forms.QuadState | None = None,
) -> bool:
    """Whether the cap changes g_loc/g by at most ``HANDOVER_CAP_CHANGE`` (relative) at every
    quadrature point of (u, s) (:func:`~granular_fluidity.model.rheology.ratio_cap_change`): then
    the capped Jacobian is the exact problem's there, to about that accuracy. ``q`` is the
    uncapped quadrature state at (u, s), if already evaluated."""
    q = forms.quad_state(disc, u, s) if q is None else q
    change = ratio_cap_change(q.g, q.mu, disc.P, disc.material, disc.d, cap)
    return bool(np.max(change, initial=0.0) <= HANDOVER_CAP_CHANGE)


def _meets(
    sysm: System, u: np.ndarray, s: np.ndarray, tol: float, q: forms.QuadState | None = None
) -> bool:
    """Whether the exact problem's relative residuals at (u, s) are finite and at most
    ``tol`` (``q``: the uncapped quadrature state at (u, s), if already evaluated)."""
    q = forms.quad_state(sysm.disc, u, s) if q is None else q
    R = sysm.residual(u, s, q)
    return bool(np.all(np.isfinite(R)) and max(sysm.rel_residuals(u, s, R, q)) <= tol)


def _steps(hist: list, ok: bool) -> int:
    """Newton steps of one :func:`_nmt_newton` run: its records less the final convergence
    check of a converged run (which closes the solve without a damped step)."""
    return len(hist) - 1 if ok else len(hist)
