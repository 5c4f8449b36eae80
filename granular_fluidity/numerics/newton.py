"""Damped Newton iteration with Deuflhard's natural monotonicity test, independent of the
model: it sees a residual, a Jacobian and a linear solver (see :func:`nmt_newton`).

:mod:`granular_fluidity.solve.coupled` builds the coupled (u, s) problem and its continuation on top
of it; the algorithm and the convergence test are described in that module's docstring.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .linear import LinearCounts, LinearSolver, LinearSolverError
from .quasi_newton import QN_ENTER, QN_LEAVE, QuasiNewton

__all__ = [
    "QN_ENTER",
    "QN_LEAVE",
    "STALL_REDUCTION",
    "STALL_WINDOW",
    "Handover",
    "SolverError",
    "builds_jacobian",
    "checked_solve",
    "nmt_newton",
]


class SolverError(RuntimeError):
    """A nonlinear solve failed. ``history`` holds the iteration records, ``x`` the last
    iterate ``(u, s)`` and ``linear_counts`` (a
    :class:`~granular_fluidity.numerics.linear.LinearCounts`) the linear solves it made."""

    def __init__(
        self,
        message: str,
        history: list,
        x: np.ndarray | tuple[np.ndarray, np.ndarray] | None = None,
    ):
        super().__init__(message)
        self.history = history
        self.x = x
        self.linear_counts = LinearCounts()


def builds_jacobian(record: dict) -> bool:
    """Whether a record of :func:`nmt_newton`'s history built a Jacobian and its linear solver
    (a factorization, or an AMG setup): every Newton step, but not the closing check on a
    simplified correction nor a quasi-Newton step, which use the previous step's."""
    return not (record.get("simplified_correction") or record.get("quasi_newton"))


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x * x))) if x.size else 0.0


def checked_solve(
    lin: LinearSolver,
    b: np.ndarray,
    tol: float,
    x0: np.ndarray | None,
    where: str,
    history: list,
    x: np.ndarray | None,
) -> np.ndarray:
    """``lin.solve(b, tol=tol, x0=x0)`` with a failed linear solve (a singular LU) reported as
    a :class:`SolverError` whose message starts with ``where`` and which carries ``history``
    and the last iterate ``x`` (None at the start)."""
    try:
        return lin.solve(b, tol=tol, x0=x0)
    except LinearSolverError as err:
        raise SolverError(f"{where}: {err}", history, x) from err


def _project(
    project: Callable[[np.ndarray], np.ndarray],
    xt: np.ndarray,
    where: str,
    history: list,
    x: np.ndarray | None = None,
) -> np.ndarray:
    """``project(xt)`` with a failure reported as :class:`SolverError` carrying the last
    iterate ``x`` (None at the start: there is no iterate yet)."""
    try:
        return project(xt)
    except SolverError as err:
        raise SolverError(f"{where}: {err}", history, x) from err


#: The stall test of :func:`nmt_newton`: the iteration has stalled when the product of the
#: contractions ``theta`` of its last ``STALL_WINDOW`` damped Newton steps is at least
#: ``STALL_REDUCTION``, i.e. when those steps together reduced the natural level function
#: ``|J^-1 R|`` by less than 10% (with damping factors lam, theta is about 1 - lam: a mean
#: lam below about 0.005 over 20 steps). The iteration then stops with ``stalled: True`` in
#: its last record instead of running on to ``max_iter``.
STALL_WINDOW = 20
STALL_REDUCTION = 0.9

#: Smallest Krylov tolerance the forcing term asks for.
_ETA_MIN = 1e-10


@dataclass
class Handover:
    """A factorization that one :func:`nmt_newton` run passes to the next one on the same
    unknowns (a continuation stage to the problem after it). A run given a Handover takes the
    direct solver it holds, if any, and starts with quasi-Newton steps through it (its first
    step ``-J0^-1 R(x0)``, with J0 the previous run's last Jacobian, is a chord step, kept
    like any quasi-Newton step when its contraction is below ``QN_LEAVE``, else Newton takes
    over at x0); a run that converges leaves its last direct solver in it (None otherwise:
    an iterative solver, no quasi-Newton, or a failure). The test is unchanged, so the
    handover changes the path, not the answer."""

    solver: LinearSolver | None = None


#: The last correction's error the forcing term's termination floor allows, as a fraction of
#: ``step_tol`` (``_forcing``).
TERMINATION_FRACTION = 0.1


def _forcing(
    k: int,
    theta_prev: float | None,
    eta_prev: float,
    eta_max: float,
    predicted: float | None = None,
    step_tol: float = 0.0,
) -> float:
    """Relative tolerance of the linear solve of Newton step ``k``: Eisenstat and Walker's
    choice 2 (gamma = 0.9, exponent 2, with their safeguard), with the contraction
    ``theta = |dx_bar|/|dx|`` of the previous step in place of the residual-norm ratio
    (the error-oriented analogue: the simplified correction predicts the next correction).

    ``predicted``, the max norm of the previous full step's simplified correction, predicts
    this step's correction; the tolerance is then at least
    ``TERMINATION_FRACTION * step_tol / predicted`` (Eisenstat and Walker's safeguard against
    oversolving, in the error-oriented form), ``step_tol`` that of the problem being solved:
    a correction of that size then needs no more relative accuracy for its error to stay
    below about that fraction of the step tolerance. (About: the Krylov test bounds the
    2-norm of the preconditioned residual, not the max norm of the error; measured on the
    split-bottom cells, the answers agree with tighter solves to the Newton tolerance.)"""
    if k == 0 or theta_prev is None:
        return eta_max
    eta = 0.9 * theta_prev**2
    if 0.9 * eta_prev**2 > 0.1:
        eta = max(eta, 0.9 * eta_prev**2)
    if predicted is not None and predicted > 0:
        eta = max(eta, TERMINATION_FRACTION * step_tol / predicted)
    return float(min(max(eta, _ETA_MIN), eta_max))


def _residual_passes(
    rel: tuple[float, ...],
    rtol: float,
    floor_residual: Callable[[np.ndarray, np.ndarray, Any], tuple[float, ...]] | None,
    x: np.ndarray,
    R: np.ndarray,
    aux: Any,
    rec: dict[str, Any],
) -> bool:
    """The residual test: every relative residual at most ``rtol``, or, failing that, every
    one measured against the round-off floor (recorded in ``rec``)."""
    if max(rel) <= rtol:
        return True
    if floor_residual is None:
        return False
    floored = floor_residual(x, R, aux)
    rec["rel_residual_floored"] = list(floored)
    return max(floored) <= rtol


def nmt_newton(
    evaluate: Callable[[np.ndarray], tuple[np.ndarray, Any]],
    jacobian: Callable[[np.ndarray, Any], Any],
    x0: np.ndarray,
    *,
    step_tol: float,
    rtol: float,
    max_iter: int,
    lambda_min: float,
    check_residual: Callable[[np.ndarray, np.ndarray, Any], tuple[float, ...]],
    verbose: bool,
    label: str,
    max_step: float,
    prepare: Callable[[Any], LinearSolver],
    eta_max: float,
    floor_residual: Callable[[np.ndarray, np.ndarray, Any], tuple[float, ...]] | None = None,
    project: Callable[[np.ndarray], np.ndarray] | None = None,
    monitor: slice | None = None,
    quasi_newton: bool = False,
    handover: Handover | None = None,
    stall_window: int | None = None,
    describe: Callable[[np.ndarray], str] | None = None,
    all_residuals: bool = True,
) -> tuple[Any, bool, str, list]:
    """Damped Newton with Deuflhard's natural monotonicity test.

    ``evaluate(x)`` returns ``(R, aux)``, the residual and whatever the state at x (e.g. the
    quadrature-point quantities) ``jacobian(x, aux)`` and ``check_residual(x, R, aux)`` reuse;
    the accepted damping trial's evaluation serves the next step, so no point is evaluated
    twice. ``check_residual`` returns a tuple of relative residuals (all must be <= rtol);
    ``prepare(J)`` returns a linear solver of the Jacobian, ``J`` being whatever ``jacobian``
    returns, passed on unchanged (a matrix, or a matrix with what its solver needs besides;
    see :mod:`granular_fluidity.numerics.linear`) used for the correction and the damping trials,
    with
    the relative tolerance from ``_forcing`` capped by ``eta_max``.
    ``floor_residual(x, R, aux)``, if given, returns the relative residuals measured against
    the round-off floor (same shape as ``check_residual``'s); it is evaluated only where the
    step test passes and a plain relative residual exceeds ``rtol``, is recorded as
    ``rel_residual_floored``, and then decides the residual test.

    ``project(x)``, if given, is a nonlinear elimination: it returns x with some components
    (e.g. the unknowns of an equation that is linear in them) recomputed from the others so
    that their equations hold. It is applied to the start and to every damping trial
    ``x + lam dx``, so that the iteration is Newton's method on the reduced problem (the
    correction is still the coupled Newton correction, whose remaining components are the
    reduced one's). ``monitor`` (a slice) then names the components the monotonicity test
    and the damping prediction measure (the reduced unknowns); the step test still sees all.
    ``project`` returns its argument itself where nothing needed recomputing; each record
    counts the ``projections`` that did recompute.
    A growth trial at a damping factor the test has already rejected in the same step is not
    made: it would repeat that trial and its reductions exactly.

    ``quasi_newton``: after a full step (``lam = 1``) with contraction ``theta < QN_ENTER``
    whose linear solver is direct, and without ``project``, the iteration goes on with
    quasi-Newton steps (``QuasiNewton``) through that step's factorization: each is a
    full step, kept when its contraction ``Theta`` (from the back-substitution at the new
    point) is below ``QN_LEAVE``; otherwise it is rejected and Newton resumes from the old
    point, whose evaluation is reused. The convergence test is the same, applied to the
    quasi-Newton correction. Such records have ``quasi_newton: True``; a Newton record
    after a rejected one has ``quasi_newton_rejected`` (that step's ``Theta``).
    ``max_iter`` bounds the Newton steps (records that built a Jacobian, besides the closing
    one); the quasi-Newton steps come on top, at most ``max_iter`` of them.
    ``handover`` (:class:`Handover`): with ``quasi_newton`` and without ``project``, a direct
    solver it holds starts the iteration in quasi-Newton mode (the first record has
    ``handed_over: True``; if that step is rejected, the Newton record after it has
    ``handover_rejected: True``); on convergence it receives this run's last direct solver.
    ``stall_window`` (default None: ``STALL_WINDOW``; 0 turns it off): the stall test (see
    ``STALL_WINDOW`` and ``STALL_REDUCTION``);
    a stalled run returns unconverged with a message that says so, its last record has
    ``stalled: True``, and ``describe(dx)``, if given, adds where the last Newton correction
    ``dx`` is largest (a text for a user). Every damped record has ``step_argmax``, the index
    of that correction's largest component.
    ``all_residuals=False``: ``rel_residual`` only where the step test passes (else None).
    Returns (x, converged, message, history).
    """
    x = x0.copy()
    history: list = []
    sel = slice(None) if monitor is None else monitor
    start_projections = 0
    if project is not None:  # the start, too, satisfies the eliminated equations
        xp = _project(project, x, f"{label} at the start", history)
        start_projections = int(xp is not x)
        x = xp

    def nrm(v: np.ndarray) -> float:
        return _rms(v[sel])

    lam = 1.0
    prev = None  # (norm dx, dxbar, lam) of the previous accepted step
    theta_prev, eta = None, eta_max
    predicted: float | None = None  # max |dx_bar| of the previous full step
    state = None  # (R, aux) at x when the accepted trial already evaluated it
    qn: QuasiNewton | None = None  # the quasi-Newton iteration, while it runs
    dq = np.zeros(0)  # its correction at x
    newton_k = qn_k = 0  # the Newton steps and quasi-Newton steps so far
    window_len = STALL_WINDOW if stall_window is None else stall_window
    damped: list[tuple[float, float]] = []  # (theta, lam) of the Newton steps since the
    # last kept quasi-Newton step (which contracted: progress)

    def quasi_newton_through(lin: LinearSolver) -> bool:
        """Whether quasi-Newton steps may go through ``lin``'s factorization here."""
        return quasi_newton and project is None and lin.name == "direct"

    lin0 = None if handover is None else handover.solver
    if handover is not None:
        handover.solver = None  # taken: handed on again only by a converged run
    if lin0 is not None and quasi_newton_through(lin0):
        # a handed-over factorization: quasi-Newton from x, its first step the chord step
        R0, aux0 = evaluate(x)
        if not np.all(np.isfinite(R0)):
            raise SolverError(f"{label}: residual is not finite at the start", history, x)
        dq = -checked_solve(lin0, R0, _ETA_MIN, None, f"{label} at the start", history, x)
        state = (R0, aux0)  # reused by the quasi-Newton step, or by Newton from x
        if np.all(np.isfinite(dq)):
            qn = QuasiNewton(lin0)
        else:
            dq = np.zeros(0)
    lin0 = None  # the quasi-Newton iteration holds it now, if it runs

    def handing(lin: LinearSolver) -> None:  # a converged run's last direct solver
        if handover is not None and quasi_newton_through(lin):
            handover.solver = lin

    for k in range(2 * max_iter + 2):  # at most max_iter + 1 Newton and max_iter QN records
        t0 = time.perf_counter()
        rejected_qn, rejected_handover = None, False
        if qn is not None and qn_k == max_iter:  # as many as Newton may make: Newton's turn
            qn, prev, lam, predicted = None, None, 1.0, None
        if qn is not None:
            assert state is not None  # a quasi-Newton step starts from an evaluated point
            R, aux = state
            state = None
            step = float(np.max(np.abs(dq))) if dq.size else 0.0
            rel = check_residual(x, R, aux) if all_residuals or verbose or step <= step_tol else ()
            rec: dict[str, Any] = {
                "iteration": k,
                "step_max": step,
                "step_rms": _rms(dq),
                "rel_residual": list(rel) if rel else None,
                "lambda": 1.0,
                "linear_solver": qn.lin.name,
                "krylov_tol": None,
                "quasi_newton": True,
                "krylov_iterations": [],
                "fallbacks": 0,
            }
            if not qn.steps:
                rec["handed_over"] = True
            if step <= step_tol and _residual_passes(rel, rtol, floor_residual, x, R, aux, rec):
                rec["time"] = time.perf_counter() - t0
                history.append(rec)
                handing(qn.lin)
                if verbose:
                    print(f"  {label} {k:3d}  step {step:9.2e}  res {max(rel):9.2e}  converged")
                return x + dq, True, f"converged in {k} iterations", history
            qn_k += 1
            xt = x + dq
            Rt, aux_t = evaluate(xt)
            theta, dq_next = np.inf, dq
            if np.all(np.isfinite(Rt)):
                qn.push(dq)
                v = -checked_solve(
                    qn.lin, Rt, _ETA_MIN, None, f"{label} at iteration {k}", history, x
                )
                dq_next, theta = qn.correction(v)
                if not np.all(np.isfinite(dq_next)):
                    theta = np.inf
            if theta < QN_LEAVE:  # kept: the quasi-Newton iteration contracts
                x, state, dq = xt, (Rt, aux_t), dq_next
                damped.clear()
                rec.update({"theta": theta, "time": time.perf_counter() - t0})
                history.append(rec)
                if verbose:
                    print(
                        f"  {label} {k:3d}  step {step:9.2e}  res {max(rel):9.2e}  quasi-Newton"
                        f"  theta {theta:6.3f}"
                    )
                continue
            # rejected: a Newton step from x, whose evaluation is reused
            rejected_qn = theta
            rejected_handover = bool(rec.get("handed_over"))
            qn, prev, lam, predicted = None, None, 1.0, None
            aux_t = None  # the rejected point's state is not needed
            state = (R, aux)
        lin = J = None  # free the previous step's matrix and solver before building the next
        R, aux = evaluate(x) if state is None else state
        state = None
        if not np.all(np.isfinite(R)):
            raise SolverError(f"{label}: residual is not finite at iteration {k}", history, x)
        J = jacobian(x, aux)
        try:
            lin = prepare(J)
        except SolverError as err:
            raise SolverError(f"{label}: {err} at iteration {k}", history, x) from err
        eta = _forcing(k, theta_prev, eta, eta_max, predicted, step_tol)
        dx = -checked_solve(lin, R, eta, None, f"{label} at iteration {k}", history, x)
        if not np.all(np.isfinite(dx)):
            raise SolverError(
                f"{label}: Newton correction is not finite at iteration {k} (singular Jacobian?)",
                history,
                x,
            )
        ndx = nrm(dx)
        step = float(np.max(np.abs(dx))) if dx.size else 0.0
        rel = check_residual(x, R, aux) if all_residuals or verbose or step <= step_tol else ()
        rec = {
            "iteration": k,
            "step_max": step,
            "step_argmax": int(np.argmax(np.abs(dx))) if dx.size else 0,
            "step_rms": ndx,
            "rel_residual": list(rel) if rel else None,
            "lambda": None,
            "linear_solver": lin.name,
            "krylov_tol": eta if lin.name != "direct" else None,
        }
        if project is not None:
            rec["projections"] = start_projections if k == 0 else 0
        if rejected_qn is not None:
            rec["quasi_newton_rejected"] = rejected_qn
            if rejected_handover:
                rec["handover_rejected"] = True
        small = step <= step_tol and _residual_passes(rel, rtol, floor_residual, x, R, aux, rec)
        aux = None  # large (a quadrature state): not kept through the damping trials
        if small:
            x = x + dx
            rec["lambda"] = 1.0
            rec["time"] = time.perf_counter() - t0
            rec.update(lin.record())
            history.append(rec)
            handing(lin)
            if verbose:
                print(f"  {label} {k:3d}  step {step:9.2e}  res {max(rel):9.2e}  converged")
            return x, True, f"converged in {k} iterations", history
        newton_k += 1
        if newton_k > max_iter:
            rec.update(lin.record())
            history.append(rec)
            break
        if prev is not None:
            ndx_p, dxbar_p, lam_p = prev
            denom = nrm(dxbar_p - dx) * ndx
            mu = (ndx_p * nrm(dxbar_p)) / denom * lam_p if denom > 0 else 1.0
            lam = min(1.0, mu)
        lam = max(min(lam, max_step / step) if step > 0 else lam, lambda_min)
        reductions = 0
        grew = False
        rejected: set[float] = set()  # the damping factors this step's test has rejected
        aux_t = None
        while True:
            aux_t = None  # free the previous trial's state before evaluating the next one
            xt = x + lam * dx
            if project is not None:
                xp = _project(project, xt, f"{label} at iteration {k}", history, x)
                rec["projections"] += xp is not xt
                xt = xp
            Rt, aux_t = evaluate(xt)
            if not np.all(np.isfinite(Rt)):
                lam *= 0.25
                reductions += 1
                if lam < lambda_min:
                    raise SolverError(
                        f"{label}: damping factor below lambda_min={lambda_min:g} at "
                        f"iteration {k} (non-finite trial residual)",
                        history,
                        x,
                    )
                continue
            # at a full step the simplified correction is measured against itself, so the
            # forcing cap is accurate enough for theta (and, at most TERMINATION_FRACTION,
            # for the closing step x + dx_bar); a damped trial's is measured by its small
            # difference from (1 - lam) dx and keeps the correction's tolerance
            dxbar = -checked_solve(
                lin,
                Rt,
                min(eta_max, TERMINATION_FRACTION) if lam == 1.0 else eta,
                -(1.0 - lam) * dx,
                f"{label} at iteration {k}",
                history,
                x,
            )
            if not np.all(np.isfinite(dxbar)):
                raise SolverError(
                    f"{label}: simplified correction is not finite at iteration {k}", history, x
                )
            theta = nrm(dxbar) / ndx if ndx > 0 else 0.0
            w = nrm(dxbar - (1.0 - lam) * dx)
            mu_t = 0.5 * ndx * lam * lam / w if w > 0 else 1.0
            if theta >= 1.0 - lam / 4.0:
                rejected.add(lam)
                lam = max(min(mu_t, 0.5 * lam), 0.1 * lam)
                reductions += 1
                if lam < lambda_min:
                    rec.update({"lambda": lam, "theta": theta, **lin.record()})
                    history.append(rec)
                    return (
                        x,
                        False,
                        (
                            f"{label}: natural monotonicity test failed with "
                            f"lambda < {lambda_min:g} at iteration {k}"
                        ),
                        history,
                    )
                continue
            lam_new = min(1.0, mu_t)
            if not grew and lam < 1.0 and lam_new >= 4.0 * lam and lam_new not in rejected:
                # a growth trial, once; one at a factor already rejected in this step would
                # repeat that trial and its reductions down to the present one exactly
                grew = True
                lam = lam_new
                continue
            break
        x = xt
        state = (Rt, aux_t)
        rec.update(
            {
                "lambda": lam,
                "theta": theta,
                "reductions": reductions,
                "time": time.perf_counter() - t0,
                **lin.record(),
            }
        )
        history.append(rec)
        if verbose:
            kry = f"  krylov {sum(rec['krylov_iterations'])}" if lin.name != "direct" else ""
            print(
                f"  {label} {k:3d}  step {step:9.2e}  res {max(rel):9.2e}  lambda {lam:6.3f}"
                f"  theta {theta:6.3f}{kry}"
            )
        prev = (ndx, dxbar, lam)
        theta_prev = theta
        damped.append((theta, lam))
        if window_len > 0 and len(damped) >= window_len:
            window = damped[-window_len:]
            reduction = float(np.prod([t for t, _ in window]))
            if reduction >= STALL_REDUCTION:
                rec["stalled"] = True
                lams = [la for _, la in window]
                where = f"; {describe(dx)}" if describe is not None else ""
                msg = (
                    f"{label}: stalled at iteration {k}: its last {window_len} Newton steps "
                    f"(lambda {min(lams):.2g} to {max(lams):.2g}) left the Newton correction "
                    f"at {reduction:.3f} of its size{where}"
                )
                return x, False, msg, history
        predicted = float(np.max(np.abs(dxbar))) if lam == 1.0 and dxbar.size else None
        if lam == 1.0 and theta < 0.5:
            # after a full step the trial's simplified correction dx_bar = -J(x_old)^-1 R(x) is
            # the next Newton correction up to O(theta |dx_bar|): if it already passes the
            # test, stop without a new Jacobian and factorization (as NLEQ-ERR does)
            t1 = time.perf_counter()
            sbar = float(np.max(np.abs(dxbar))) if dxbar.size else 0.0
            if sbar <= step_tol:
                rel_t = check_residual(x, Rt, aux_t)
                rec_t: dict[str, Any] = {
                    "iteration": k + 1,
                    "step_max": sbar,
                    "step_rms": _rms(dxbar),
                    "rel_residual": list(rel_t),
                    "lambda": 1.0,
                    "linear_solver": lin.name,
                    "krylov_tol": None,
                    "simplified_correction": True,
                }
                if _residual_passes(rel_t, rtol, floor_residual, x, Rt, aux_t, rec_t):
                    rec_t.update(
                        {"time": time.perf_counter() - t1, "krylov_iterations": [], "fallbacks": 0}
                    )
                    history.append(rec_t)
                    handing(lin)
                    if verbose:
                        print(
                            f"  {label} {k + 1:3d}  step {sbar:9.2e}  res {max(rel_t):9.2e}"
                            "  converged (simplified correction)"
                        )
                    return x + dxbar, True, f"converged in {k + 1} iterations", history
        if quasi_newton_through(lin) and lam == 1.0 and theta < QN_ENTER:
            qn = QuasiNewton(lin, dx)
            dq, _ = qn.correction(dxbar)  # dxbar = -J^-1 R(x): the first update's v
            if not np.all(np.isfinite(dq)):
                qn = None
    return x, False, f"{label}: no convergence in {max_iter} iterations", history
