"""The coupled problem of one :class:`~granular_fluidity.solve.stages.Stage` as the callbacks
of the damped Newton iteration (:func:`~granular_fluidity.numerics.newton.nmt_newton`), and
the pieces of the solve built on it: the momentum solve at fixed fluidity
(:func:`solve_momentum`), the fluidity iteration at fixed velocity (:func:`solve_fluidity`)
and the Newton run of a stage (:func:`run_newton`).

:class:`CoupledProblem` holds what a stage's iteration evaluates: the residual and its
quadrature state, the Jacobian (with the approximate Schur block an AMG preconditioner takes),
the linear solver of it, the residual test and its round-off floor, and, with nonlinear
elimination of the velocity, the projection that recomputes u at every trial. A solver mode
with more terms (a time step's mass term) is a subclass that adds them to ``evaluate`` and
``jacobian``, and runs through the same :func:`run_newton`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import cast

import numpy as np
import scipy.sparse as sp

from ..fem import forms
from ..fem.forms import Discretization
from ..numerics.linear import AMGReuse, LinearCounts, LinearSolver, uses_amg
from ..numerics.newton import Handover, SolverError, checked_solve, nmt_newton
from .options import SolverOptions
from .stages import Stage
from .system import System

__all__ = ["CoupledProblem", "run_newton", "solve_fluidity", "solve_momentum"]

#: A coupled Jacobian with the Schur block its AMG preconditioner takes (None for LU).
WithSchur = tuple[sp.csr_matrix, sp.csr_matrix | None]


def solve_momentum(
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
    ``||R_u|| / ||A_u||`` (free rows, see :mod:`granular_fluidity.solve.coupled`) is
    already at most that."""
    disc = sysm.disc
    q = forms.quad_state(disc, u, s)
    Ru = forms.residual(disc, u, s, q)[0]
    f = sysm.ufree
    if skip_below > 0.0:
        Au = forms.residual_scale(disc, u, s, q)[0]
        if np.linalg.norm(Ru[f]) <= skip_below * np.linalg.norm(Au[f]):
            return u
    Juu = forms.diagonal_block(disc, u, s, q, block="uu")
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


def solve_fluidity(
    disc: Discretization,
    u: np.ndarray,
    s: np.ndarray,
    opt: SolverOptions,
    counts: LinearCounts,
    cache: AMGReuse,
    cap: float | None,
    label: str,
) -> tuple[np.ndarray, bool, str, list]:
    """The fluidity equation at the fixed velocity u, from s: a damped Newton iteration on
    that block alone, to a step of 1e-3 in ln g (a start for the coupled iteration, not an
    answer), with g_loc/g saturated at ``cap`` (None: exact). Returns
    ``(s, converged, message, history)``; a failed iteration returns its last finite
    iterate."""

    def evaluate(sv: np.ndarray) -> tuple[np.ndarray, forms.QuadState]:
        q = forms.quad_state(disc, u, sv, ratio_cap=cap)
        return forms.residual(disc, u, sv, q)[1], q

    def jacobian(sv: np.ndarray, q: forms.QuadState) -> sp.csr_matrix:
        return forms.diagonal_block(disc, u, sv, q, block="ss")

    try:
        return nmt_newton(
            evaluate,
            jacobian,
            s,
            step_tol=1e-3,
            rtol=np.inf,
            max_iter=30,
            lambda_min=opt.strategy.lambda_min,
            check_residual=lambda x, R, q: (0.0,),
            verbose=False,
            label=label,
            max_step=opt.strategy.max_step,
            prepare=lambda J: opt.linear(J, counts=counts, cache=cache),
            eta_max=opt.strategy.krylov_tol,
            quasi_newton=opt.strategy.quasi_newton,
        )
    except SolverError as err:  # keep the last finite iterate
        return cast(np.ndarray, err.x), False, str(err), err.history


class CoupledProblem:
    """The coupled (u, s = ln g) problem of one stage on the free unknowns ``x = [u_free, s]``.

    Parameters
    ----------
    sysm : System
        The free unknowns of the discretization.
    u_base : ndarray
        A nodal velocity whose Dirichlet values the free unknowns complete.
    opt : SolverOptions
        The solve's options and strategy.
    stage : Stage
        The problem (its cap) and its tolerance.
    counts, cache
        The solve's linear-solver counts and AMG hierarchies, shared by all its stages.
    eliminate : bool
        Nonlinear elimination of the velocity: :meth:`project` recomputes u at every trial.
    """

    def __init__(
        self,
        sysm: System,
        u_base: np.ndarray,
        opt: SolverOptions,
        stage: Stage,
        counts: LinearCounts,
        cache: AMGReuse,
        eliminate: bool = False,
    ) -> None:
        self.sysm, self.disc, self.u_base = sysm, sysm.disc, u_base
        self.opt, self.stage = opt, stage
        self.counts, self.cache, self.eliminate = counts, cache, eliminate
        #: the residual test's relative tolerance and the step test's absolute one
        self.rtol = max(opt.rtol, stage.tol)
        self.step_tol = max(opt.step_tol, stage.tol)
        #: whether every Newton record holds its relative residuals (``nmt_newton``'s
        #: ``all_residuals``; a solve's residual history reads them)
        self.all_residuals = True

    def evaluate(self, x: np.ndarray) -> tuple[np.ndarray, forms.QuadState]:
        """The residual at x and the quadrature state the other callbacks reuse."""
        u, s = self.sysm.split(self.u_base, x)
        q = forms.quad_state(self.disc, u, s, ratio_cap=self.stage.cap)
        return self.sysm.residual(u, s, q), q

    def jacobian(self, x: np.ndarray, q: forms.QuadState) -> WithSchur:
        """The Jacobian at x, and the approximate Schur complement if AMG will take it."""
        J = self.sysm.jacobian(*self.sysm.split(self.u_base, x), q)
        opt = self.opt
        amg = uses_amg(opt.linear_solver, J.shape[0], opt.strategy.amg_threshold)
        return J, forms.schur_fluidity_block(self.disc, q) if amg else None

    def prepare(self, JS: WithSchur) -> LinearSolver:
        """The linear solver of a Jacobian from :meth:`jacobian`."""
        return self.opt.linear(
            JS[0], self.sysm.nu, counts=self.counts, cache=self.cache, schur=JS[1]
        )

    def check(self, x: np.ndarray, R: np.ndarray, q: forms.QuadState) -> tuple[float, ...]:
        """The relative residuals of the momentum and fluidity blocks."""
        return self.sysm.rel_residuals(*self.sysm.split(self.u_base, x), R, q)

    def floored(self, x: np.ndarray, R: np.ndarray, q: forms.QuadState) -> tuple[float, ...]:
        """The relative residuals measured against the round-off floor."""
        return self.sysm.rel_residuals(
            *self.sysm.split(self.u_base, x), R, q, self.rtol, self.opt.strategy.roundoff_ulps
        )

    def project(self, x: np.ndarray) -> np.ndarray:
        """x with the velocity solved at its fluidity (the nonlinear elimination). A trial
        whose velocity already passes the exact test's momentum residual keeps it (near the
        solution the full steps' trials do): a new solve there would only add its round-off
        to the converging iteration. Returns x itself where nothing was recomputed."""
        u, s = self.sysm.split(self.u_base, x)
        opt = self.opt
        u_t = solve_momentum(self.sysm, u, s, opt, self.counts, self.cache, skip_below=opt.rtol)
        return x if u_t is u else self.sysm.join(u_t, s)


def run_newton(
    problem: CoupledProblem,
    x: np.ndarray,
    handover: Handover | None = None,
    label: str | None = None,
) -> tuple[np.ndarray, bool, str, list]:
    """The damped Newton iteration (:func:`~granular_fluidity.numerics.newton.nmt_newton`) on
    ``problem`` from the free unknowns x, with the solve's options; ``handover`` passes a
    factorization between consecutive runs on the same unknowns. Every record says which
    problem it belongs to (``ratio_cap``), failed runs' too. Returns
    ``(x, converged, message, history)``; raises SolverError as ``nmt_newton`` does."""
    opt, stage = problem.opt, problem.stage
    project: Callable[[np.ndarray], np.ndarray] | None = None
    monitor = None
    if problem.eliminate:
        project, monitor = problem.project, slice(problem.sysm.nu, None)
    hist: list = []
    try:
        x, ok, msg, hist = nmt_newton(
            problem.evaluate,
            problem.jacobian,
            x,
            step_tol=problem.step_tol,
            rtol=problem.rtol,
            max_iter=opt.max_iter,
            lambda_min=opt.strategy.lambda_min,
            check_residual=problem.check,
            verbose=opt.verbose,
            label=stage.label if label is None else label,
            max_step=opt.strategy.max_step,
            prepare=problem.prepare,
            eta_max=opt.strategy.krylov_tol,
            floor_residual=problem.floored if opt.strategy.roundoff_ulps > 0 else None,
            project=project,
            monitor=monitor,
            quasi_newton=opt.strategy.quasi_newton,
            handover=handover,
            describe=problem.sysm.describe,
            all_residuals=problem.all_residuals,
        )
    except SolverError as err:
        hist = err.history
        raise
    finally:
        for rec in hist:
            rec["ratio_cap"] = stage.cap
    return x, ok, msg, hist
