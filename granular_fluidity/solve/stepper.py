"""The time steps of one run of :func:`~granular_fluidity.solve.transient.integrate`
(:class:`Stepper`): each a damped Newton iteration on a
:class:`~granular_fluidity.solve.time_step.TimeStepProblem` that starts through the step
matrix kept from an earlier step (:mod:`~granular_fluidity.solve.step_jacobian`), and the
error test's ratios, raw and filtered; and the rates at the start, which choose the first
step."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..fem.forms import Discretization
from ..numerics.linear import AMGReuse, LinearCounts
from ..numerics.newton import Handover, SolverError
from .drive import BoundaryDrive
from .options import SolverOptions
from .problem import CoupledProblem, run_newton
from .stages import EXACT
from .step_jacobian import KeptJacobian, factorize_at
from .system import System
from .time_step import (
    STEP_NEWTON_FRACTION,
    MassMatrices,
    TimeStepProblem,
    bdf_coefficients,
    mass_matrices,
)

__all__ = ["Stepper"]

State = tuple[np.ndarray, np.ndarray]


class Stepper:
    """The steps of one run: Newton on a TimeStepProblem, and the error ratios.

    Parameters
    ----------
    disc : Discretization
        The cell.
    drive : BoundaryDrive
        The prescribed boundary rates in time.
    opt : SolverOptions
        The Newton iteration's test and strategy (its ``max_iter`` is replaced by
        ``newton_max_iter``).
    u_tol, s_tol : float
        The error test's tolerances of u (absolute) and of s = ln g (absolute); a step's
        Newton iteration stops at a correction of at most
        :data:`~granular_fluidity.solve.time_step.STEP_NEWTON_FRACTION` times the smaller.
    newton_max_iter : int
        Newton steps a time step may take.

    Attributes
    ----------
    kept : KeptJacobian or None
        The step matrix the next step starts through (None: the next step starts with a new
        Jacobian). With ``Strategy.quasi_newton`` off, always None.
    last : (LinearSolver or None, float)
        The last solved step's factorization and its ``c`` (1/s), for the filtered estimate.
    """

    def __init__(
        self,
        disc: Discretization,
        drive: BoundaryDrive,
        opt: SolverOptions,
        u_tol: float,
        s_tol: float,
        newton_max_iter: int,
    ) -> None:
        self.disc, self.drive = disc, drive
        self.u_tol, self.s_tol = u_tol, s_tol
        self.step_tol = STEP_NEWTON_FRACTION * min(u_tol, s_tol)
        self.sysm = System(disc)
        self.mass: MassMatrices = mass_matrices(disc, self.sysm.ufree)
        self.opt = replace(opt, max_iter=newton_max_iter)
        self.counts = LinearCounts()
        self.cache = AMGReuse()
        self.records: list = []
        self.rejected = 0  # rejected steps so far (the progress line's count)
        self.last: tuple = (None, 0.0)
        self.kept: KeptJacobian | None = None

    def resume_kept(self, point: tuple[np.ndarray, np.ndarray, float] | None) -> None:
        """Factorize the kept step matrix again at a checkpoint's ``point`` (u, s, c)."""
        if point is not None:
            self.kept = factorize_at(self.sysm, self.opt, self.counts, self.cache, self.mass, point)

    def solve(
        self, t: float, h: float, past: list[State], h_prev: float | None, guess: State
    ) -> tuple[State | None, str, int]:
        """The step from t to t + h (BDF2 from ``past = [x_n, x_n-1]`` with
        ``h_prev = t_n - t_n-1``, backward Euler from ``[x_n]``); returns ``(state or None,
        message, Newton iterations)``."""
        t1 = t + h
        u_base = past[0][0].copy()
        u_base[self.disc.dirichlet] = self.drive.values(t1)
        coef = bdf_coefficients(h, h_prev)
        sysm = self.sysm
        prob = TimeStepProblem(
            sysm, u_base, self.opt, self.counts, self.cache, self.mass, h, coef, past, self.step_tol
        )
        kept, self.kept = self.kept, None  # a failed step drops it
        x0, label = sysm.join(*guess), f"step to t={t1:.6g} s"
        handover = Handover(None if kept is None else kept.solver)
        x, ok, msg, spent = self._newton(prob, x0, handover, label)
        if not ok and kept is not None:  # as fresh Newton would: from the predictor
            handover = Handover(None)
            x, ok, msg, more = self._newton(prob, x0, handover, label)
            spent += more
        if not ok:
            return None, msg, spent
        if handover.solver is not None:
            if kept is not None and handover.solver is kept.solver:
                self.kept = kept
            elif handover.solver is prob.solver and prob.factored is not None:
                self.kept = KeptJacobian(prob.solver, *prob.factored, prob.c)
        if self.kept is not None:
            self.last = (self.kept.solver, self.kept.c)
        else:
            self.last = (prob.solver, prob.c)
        return sysm.split(u_base, x), msg, spent - 1

    @staticmethod
    def _newton(
        prob: TimeStepProblem, x0: np.ndarray, handover: Handover, label: str
    ) -> tuple[np.ndarray, bool, str, int]:
        """``run_newton`` on ``prob`` from x0; a SolverError is an unconverged run. Returns
        ``(x, converged, message, Newton records)``."""
        try:
            x, ok, msg, hist = run_newton(prob, x0, handover, label=label)
        except SolverError as err:
            return x0, False, str(err), len(err.history)
        return x, ok, msg, len(hist)

    def ratios(self, e: State) -> tuple[float, float]:
        """The error test's ratios ``(max|e_u| / u_tol, max|e_s| / s_tol)`` on the free
        unknowns."""
        eu = float(np.max(np.abs(e[0][self.sysm.ufree]), initial=0.0)) / self.u_tol
        es = float(np.max(np.abs(e[1]), initial=0.0)) / self.s_tol
        return eu, es

    def judged(self, e: State, step: tuple) -> tuple[float, float, bool]:
        """The error ratios of the estimate ``e`` of the step whose ``(solver, c)`` is
        ``step``: the raw ones if they pass, else those of the filtered estimate
        ``(c M + J)^-1 c M e`` through that factorization; and whether the filtered ones
        were used."""
        eu, es = self.ratios(e)
        solver, c = step
        if max(eu, es) <= 1.0 or solver is None:
            return eu, es, False
        f = self.sysm.ufree
        me = np.concatenate([(self.mass.uu @ e[0])[f], self.mass.ss @ e[1]])
        filtered = self.sysm.split(np.zeros_like(e[0]), solver.solve(c * me, tol=1e-6))
        return (*self.ratios(filtered), True)

    def start_rates(self, x0: State, t: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """The rates ``(du/dt, ds/dt)`` (1/s) of the free unknowns at the nodal state ``x0``
        with the walls at their rates at time ``t`` (s): ``M dx/dt = -R(x0)``, the steady
        residual R, solved block by block with the consistent mass matrices (conjugate
        gradients, Jacobi-preconditioned, to 1e-6 relative: mass matrices are well
        conditioned at every mesh size; NaN where that fails)."""
        sysm, f = self.sysm, self.sysm.ufree
        u_base = x0[0].copy()
        u_base[self.disc.dirichlet] = self.drive.values(t)
        prob = CoupledProblem(sysm, u_base, self.opt, EXACT, self.counts, self.cache)
        R, _ = prob.evaluate(sysm.join(u_base, x0[1]))
        rates = []
        for M, r in ((self.mass.uu[f][:, f], R[: sysm.nu]), (self.mass.ss, R[sysm.nu :])):
            jacobi = spla.aslinearoperator(sp.diags(1.0 / M.diagonal()))
            rate, info = spla.cg(M, -r, rtol=1e-6, atol=0.0, M=jacobi, maxiter=200)
            rates.append(rate if info == 0 else np.full_like(r, np.nan))
        return rates[0], rates[1]

    def record(self, t: float, h: float, order: int, accepted: bool, **kw: object) -> None:
        """Append a step record."""
        self.records.append({"t": t, "h": h, "order": order, "accepted": accepted, **kw})
        self.rejected += not accepted
