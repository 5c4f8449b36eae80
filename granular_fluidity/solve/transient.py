"""Flows in time on one discretization (:func:`integrate`): the momentum balance with inertia
and the dynamic fluidity equation (the weak forms are in
:mod:`granular_fluidity.solve.time_step`), integrated by the variable-step BDF2 method with
local error control.

The integrator:

* **Method.** Backward Euler for the first step, then the variable-step BDF2 formula
  (:func:`~granular_fluidity.solve.time_step.bdf_coefficients`). Both are L-stable: the
  rigid zones, where the viscosity ``P/g`` is decades above the band's, relax the velocity on
  time scales far below any step, and an L-stable method damps those components instead of
  carrying them. Each step is a :class:`~granular_fluidity.solve.time_step.TimeStepProblem`
  solved by the damped Newton iteration of the steady solve
  (:func:`~granular_fluidity.solve.problem.run_newton`) from a predictor that extrapolates
  the last three states, and accepted only if Newton converged: a correction of at most 0.1
  of the smaller error tolerance in every unknown and the momentum block's residual test
  (the step's equations to the accuracy its error test asks; the torques, reactions of the
  momentum residual, to the steady solve's).
* **Reuse of the step matrix.** A step's Newton iteration starts through the factorization
  of ``c M + J`` that ended an earlier step's (:mod:`~granular_fluidity.solve.step_jacobian`,
  :class:`~granular_fluidity.solve.stepper.Stepper`): a chord step, then Broyden's updates
  while they contract below 1/2, else a new Jacobian, which later steps then keep. A run
  through a kept matrix that fails is repeated from the predictor with a new one before the
  step counts as rejected. Every step passes the same convergence test, so the reuse
  changes the work, not what a step accepts; ``Strategy(quasi_newton=False)`` turns it off
  (full Newton at every iteration).
* **Error estimate.** Per block in its own scale: u absolute (it is a normalized velocity),
  s = ln g absolute, i.e. g relative. The first step's error is that of one backward Euler
  step against two half steps (the two half steps are kept: they also give the three points
  BDF2 starts from). After it, Milne's device: with the quadratic predictor ``x_p`` through
  the last three states, ``e = C / (C + Pi) (x - x_p)``, where ``C h^3 x''' / 6`` is BDF2's
  local error, ``C = (1 + w)^2 / (w (1 + 2w)) h^3`` (``w`` the step ratio), and
  ``Pi x''' / 6`` the extrapolation's, ``Pi = h (h + h_1) (h + h_1 + h_2)``. The step passes
  when ``max(max|e_u| / u_tol, max|e_s| / s_tol) <= 1`` (free unknowns). A step whose
  estimate fails is judged again by the filtered estimate ``(c M + J)^-1 c M e`` (Shampine's
  filter; ``c M + J`` the step's Newton matrix, ``c = a0 / h``, solved with the step's last
  factorization, and that factorization's ``c``): it leaves the non-stiff components of
  ``e`` as they are and damps the stiff ones, those of the rigid zones, which the L-stable
  step has relaxed whatever the size of their raw estimate. Without it a jump in the
  walls' rates (an impulsive stop) fails the raw test at every step size, as the rigid
  zones' time scales, decades below any step, span every size.
* **First step.** Unless given, ``min(1e-3 t0, 0.5 / r)``, ``r`` the root mean square of
  the start's rates in units of the error tolerances (DASSL's and IDA's rule;
  :func:`initial_step`): a start from rest changes fastest at its first instant.
* **Step control.** The next step is ``h * min(max_growth, max(0.2, 0.9 err^(-1/3)))`` (no
  growth right after a rejection; ``max_growth`` at most 2, inside BDF2's zero-stability
  bound of 1 + sqrt(2) for the step ratio). A step whose error test fails is retried with
  ``h * max(0.2, 0.9 err^(-1/3))``; one whose Newton iteration fails with ``h / 4``. A run
  stops, unsuccessful, after ``max_rejections`` consecutive rejections or below
  ``min_step``; it never accepts an unconverged step.
* **Boundary rates.** ``drive(t)`` multiplies every prescribed boundary rate at time t, or
  ``{name: drive_b}`` each named boundary's (:mod:`~granular_fluidity.solve.drive`): the
  Dirichlet values at ``t_n+1`` are the rates at ``t_n+1``, and the mass matrix's columns at
  the Dirichlet nodes carry their time derivative. A start from rest (u = 0) with
  ``drive = 1`` is an impulsive start at t = 0.
* **Checkpoints, progress.** The full state after an accepted step can be written to a file
  and a run resumed from it (:mod:`~granular_fluidity.solve.checkpoint`); a progress line
  reports the simulated time (:mod:`~granular_fluidity.solve.progress`).
* **Rest.** At rest g = 0, which ``s = ln g`` cannot hold: a start from rest has the uniform
  fluidity ``TimeOptions.seed_fluidity`` (a guard; :func:`rest_state`), and the velocity
  that the walls, at ``drive(0)``, impose on it (the momentum equation at fixed g, one linear
  solve): at the seed's viscosity ``P / g`` momentum diffuses across the cell in about
  ``phi rho_s L^2 g / P`` (below 1e-10 s on the paper's cells), far below every other time of
  the flow, and resolving it would only cost steps.
* **Until steady.** With ``until_steady`` the run stops at the first accepted BDF2 step whose
  rates ``max|du/dt|`` and ``max|ds/dt|`` (free unknowns, 1/s) are at most ``steady_tol``.

The fluidity of the ``"pnas2013"`` form has no dynamics of its own (the paper gives none); a
flow in time needs the ``"dynamic2014"`` form, whose steady state is the steady solver's
``"dynamic2014"`` problem, so that the integrator's end state and the steady solve agree.
"""

from __future__ import annotations

import math
import os
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .._validate import InputError, check_int, check_positive, check_range
from ..fem.forms import Discretization
from ..numerics.linear import LinearCounts
from ..numerics.newton import SolverError
from .checkpoint import CheckpointWriter, IntegratorState, read_checkpoint
from .drive import BoundaryDrive, Drive
from .options import NonConvergenceWarning, SolverOptions
from .problem import solve_momentum
from .progress import Progress
from .stepper import Stepper
from .time_step import bdf_coefficients
from .trajectory import check_save_times, combine_states, lagrange_weights, save_step

__all__ = [
    "TIME_FORM",
    "TimeOptions",
    "TransientRun",
    "check_time_form",
    "initial_step",
    "integrate",
    "rest_state",
]

#: The fluidity form a flow in time integrates.
TIME_FORM = "dynamic2014"

State = tuple[np.ndarray, np.ndarray]


@dataclass(frozen=True)
class TimeOptions:
    """Options of the time integration (see the module docstring for the method).

    Parameters
    ----------
    u_tol : float
        Local error tolerance of the velocity u (absolute; u is normalized by the cell's rate),
        > 0 (default 1e-4).
    s_tol : float
        Local error tolerance of s = ln g (absolute, so relative in g), > 0 (default 1e-3).
    first_step : float or None
        The first step, s, > 0; None (default): ``min(1e-3 t0, 0.5 / |dx/dt|)`` with ``t0``
        the material's fluidity time and ``|dx/dt|`` the root mean square of the start's
        rates over the free unknowns, each in units of its error tolerance (IDA's and
        DASSL's rule; :func:`initial_step`).
    max_step : float or None
        The largest step, s, > 0; None (default): no limit but the end time.
    min_step : float
        A step below this (s, > 0; default 1e-14) fails the run.
    max_growth : float
        The largest ratio of two consecutive steps, in (1, 2] (default 2).
    max_rejections : int
        Consecutive rejected steps that fail the run (default 12).
    max_steps : int
        Accepted steps that end the run, unsuccessful if it has not reached its end
        (default 100 000).
    newton_max_iter : int
        Newton steps a time step may take before it is rejected (default 12).
    seed_fluidity : float
        The guard of a start from rest: the uniform fluidity it starts from, in units of
        ``sqrt(P_max / (rho_s d^2))`` (the inertial rate at the largest pressure, as the
        fluidity floor), > 0 (default 1e-6). At rest g = 0, which ln g cannot represent. While
        g is far below the flow's fluidity the stress ratio is large and g grows at
        ``dg/dt ~ gamma_dot / t0`` whatever its start, so the seed delays the start-up by
        about ``seed * t0 / gamma_dot``; ten times larger or smaller gives the same flow after
        the start-up (tests/test_transient.py).
    steady_tol : float
        The rate of change (1/s) below which a run ``until_steady`` stops (default 1e-3):
        ``max|du/dt|`` and ``max|d ln g/dt|`` over the free unknowns.
    """

    u_tol: float = 1e-4
    s_tol: float = 1e-3
    first_step: float | None = None
    max_step: float | None = None
    min_step: float = 1e-14
    max_growth: float = 2.0
    max_rejections: int = 12
    max_steps: int = 100_000
    newton_max_iter: int = 12
    seed_fluidity: float = 1e-6
    steady_tol: float = 1e-3

    def __post_init__(self) -> None:
        check_positive("u_tol", self.u_tol)
        check_positive("s_tol", self.s_tol)
        if self.first_step is not None:
            check_positive("first_step", self.first_step, unit="s")
        if self.max_step is not None:
            check_positive("max_step", self.max_step, unit="s")
        check_positive("min_step", self.min_step, unit="s")
        check_range("max_growth", self.max_growth, 1.0, 2.0, lo_open=True)
        check_int("max_rejections", self.max_rejections, 1)
        check_int("max_steps", self.max_steps, 1)
        check_int("newton_max_iter", self.newton_max_iter, 1)
        check_positive("seed_fluidity", self.seed_fluidity)
        check_positive("steady_tol", self.steady_tol, unit="1/s")


@dataclass
class TransientRun:
    """The outcome of :func:`integrate`.

    Attributes
    ----------
    t : ndarray
        The saved times, s (the start, 0, first).
    u, s : ndarray
        The nodal states at those times, shape ``(len(t), N)``.
    success : bool
        Whether the run reached its end (``t_end``, or a steady state with ``until_steady``).
    message : str
        What ended it.
    steps : list of dict
        One record per attempted step: ``t`` (its start, s), ``h`` (s), ``order``,
        ``accepted``, ``error`` (the error test's ``(u, s)`` ratios, None where Newton
        failed), ``newton_iterations``, ``reason`` (for a rejected step).
    steady : bool
        Whether the run stopped at a steady state (``until_steady``).
    linear_counts : LinearCounts
        The linear solves of the whole run.
    wall_time : float
        s.
    """

    t: np.ndarray
    u: np.ndarray
    s: np.ndarray
    success: bool
    message: str
    steps: list = field(default_factory=list)
    steady: bool = False
    linear_counts: LinearCounts = field(default_factory=LinearCounts)
    wall_time: float = 0.0

    @property
    def accepted_steps(self) -> int:
        """Accepted steps (the first step's two half steps count as one)."""
        return sum(1 for r in self.steps if r["accepted"])

    @property
    def rejected_steps(self) -> int:
        """Rejected steps: failed error tests and failed Newton iterations."""
        return sum(1 for r in self.steps if not r["accepted"])

    @property
    def newton_iterations(self) -> int:
        """Newton steps of all attempted steps."""
        return int(sum(r["newton_iterations"] for r in self.steps))


def check_time_form(form: str) -> str:
    """``form`` if it is :data:`TIME_FORM`, else an InputError naming it: the pnas2013
    fluidity equation has no time derivative."""
    if form != TIME_FORM:
        raise InputError(
            f"form must be {TIME_FORM!r} for a flow in time, got {form!r}: the pnas2013 "
            "fluidity equation has no time derivative (its authors give none), and the "
            f"{TIME_FORM!r} form is the steady state of the dynamic equation"
        )
    return form


def rest_state(disc: Discretization, seed_fluidity: float) -> State:
    """The rest state of ``disc``: u = 0 at every node (walls included) and the uniform
    fluidity ``seed_fluidity * sqrt(P_max / (rho_s d^2))`` (1/s), as ``(u, s)``."""
    mat = disc.material
    g0 = seed_fluidity * math.sqrt(float(np.max(disc.P_nodal)) / (mat.rho_s * disc.d**2))
    return np.zeros(disc.N), np.full(disc.N, math.log(g0))


def _check_start(disc: Discretization, start: State | None, seed: float) -> State:
    if start is None:
        return rest_state(disc, seed)
    if not (isinstance(start, tuple) and len(start) == 2):
        raise InputError("start must be a pair (u, s) of nodal arrays, or None for rest")
    u, s = (np.asarray(a, dtype=float) for a in start)
    if u.shape != (disc.N,) or s.shape != (disc.N,):
        raise InputError(
            f"start must hold nodal arrays of shape ({disc.N},) (the mesh's nodes), got "
            f"{u.shape} and {s.shape}"
        )
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(s))):
        raise InputError("start must hold finite values")
    return u.copy(), s.copy()


def initial_step(st: Stepper, x0: State, cap: float) -> float:
    """The first step (s) from the state ``x0``: ``min(cap, 0.5 / r)``, with ``r`` the root
    mean square over the free unknowns of ``(du/dt / u_tol, ds/dt / s_tol)`` at the start
    (:meth:`~granular_fluidity.solve.stepper.Stepper.start_rates`), the rule of DASSL and
    IDA (Brenan, Campbell & Petzold, *Numerical Solution of Initial-Value Problems in
    Differential-Algebraic Equations*, 1996, sect. 5.4; Hindmarsh et al., ACM TOMS 31, 2005):
    a step over which the start's rates move the state by half its error tolerance, in the
    mean. A start from rest changes fastest at its first instant (its fluidity grows from the
    seed at the rate of the wall's shear), so that a step sized by the fluidity time alone
    fails the error test several times before it is small enough."""
    du, ds = st.start_rates(x0)
    z = np.concatenate([du / st.u_tol, ds / st.s_tol])
    r = math.sqrt(float(np.mean(z * z))) if z.size else 0.0
    if not math.isfinite(r) or r * cap <= 0.5:
        return cap
    return 0.5 / r


def _first_step(
    st: Stepper, topt: TimeOptions, x0: State, h: float
) -> tuple[list[tuple[float, State]], float]:
    """The first step, backward Euler, its error from two half steps; returns the history
    ``[(0, x0), (h/2, x_half), (h, x_h)]`` and the accepted step h. Raises _RunFailed."""
    rejections = 0
    while True:
        if h < topt.min_step:
            raise _RunFailed(f"the first step fell below min_step = {topt.min_step:g} s")
        # the two half steps first: their end starts the full step's Newton iteration, which
        # then starts within the error estimate of its solution
        half, msg, n_half = st.solve(0.0, 0.5 * h, [x0], None, x0)
        second = full = None
        n_full = 0
        if half is not None:
            second, msg, n2 = st.solve(0.5 * h, 0.5 * h, [half], None, half)
            n_half += n2
        if second is not None:
            full, msg, n_full = st.solve(0.0, h, [x0], None, second)
        full_step = st.last
        if full is None or half is None or second is None:
            st.record(0.0, h, 1, False, error=None, newton_iterations=n_full + n_half, reason=msg)
            h *= 0.25
        else:
            eu, es, filtered = st.judged((second[0] - full[0], second[1] - full[1]), full_step)
            err = max(eu, es)
            ok = err <= 1.0
            st.record(
                0.0,
                h,
                1,
                ok,
                error=[eu, es],
                filtered=filtered,
                newton_iterations=n_full + n_half,
                **({} if ok else {"reason": "error test"}),
            )
            if ok:
                return [(0.0, x0), (0.5 * h, half), (h, second)], h
            h *= max(0.2, 0.9 / math.sqrt(err))
        rejections += 1
        if rejections >= topt.max_rejections:
            raise _RunFailed(f"{rejections} consecutive rejections of the first step ({msg})")


class _RunFailed(Exception):
    """A run that cannot go on (its message says why)."""


def integrate(
    disc: Discretization,
    t_end: float,
    *,
    start: State | None = None,
    drive: Drive | None = None,
    options: SolverOptions | None = None,
    time_options: TimeOptions | None = None,
    until_steady: bool = False,
    save_times: Sequence[float] | None = None,
    progress: bool | float = False,
    checkpoint: str | os.PathLike | None = None,
    checkpoint_every: int = 10,
    checkpoint_seconds: float | None = None,
    resume: str | os.PathLike | None = None,
) -> TransientRun:
    """Integrate the flow in time on ``disc`` from ``start`` to ``t_end`` (see the module
    docstring for the method).

    Parameters
    ----------
    disc : Discretization
        The cell, of the ``"dynamic2014"`` form (:data:`TIME_FORM`).
    t_end : float
        The end time, s, > 0 (with ``until_steady``: the latest end).
    start : (ndarray, ndarray) or None
        The nodal ``(u, s)`` at t = 0; None: rest (:func:`rest_state`).
    drive : callable, mapping or None
        ``drive(t)``, the factor (dimensionless) on every prescribed boundary rate at time t
        (s); or a mapping ``{boundary name: drive_b}`` with one such function per boundary of
        ``disc.boundaries`` (those not named keep factor 1;
        :class:`~granular_fluidity.solve.drive.BoundaryDrive`); None: 1 (the cell's own rates
        from t = 0 on).
    options : SolverOptions, optional
        The Newton iteration's test and strategy (its ``max_iter`` is replaced by
        ``TimeOptions.newton_max_iter``); ``raise_on_failure`` decides what a failed run does.
    time_options : TimeOptions, optional
        Tolerances, step limits and guards of the integration.
    until_steady : bool
        Stop at the first steady state (``TimeOptions.steady_tol``).
    save_times : sequence of float, optional
        The times (s, increasing in (0, t_end]) at which states are saved, interpolated by
        the quadratic through the three states around them (BDF2's own interpolant); None:
        every accepted step. The start and the last state are always saved.
    progress : bool or float
        A progress line on stderr (simulated time, step, step counts): False (default) none,
        True at most once a second, a number at most every that many wall seconds
        (:class:`~granular_fluidity.solve.progress.Progress`).
    checkpoint : path, optional
        An NPZ file that receives the integrator's state
        (:mod:`~granular_fluidity.solve.checkpoint`) every ``checkpoint_every`` accepted steps,
        or ``checkpoint_seconds`` wall seconds, and when the run ends (reached, steady or
        failed), written atomically.
    checkpoint_every : int
        Accepted steps between two checkpoints, >= 1 (default 10).
    checkpoint_seconds : float, optional
        Wall seconds (> 0) after which a checkpoint is written at the next accepted step even
        if ``checkpoint_every`` steps have not passed; None (default): steps only.
    resume : path, optional
        A checkpoint of a run of the same problem (``disc``) to continue from; ``start`` must
        then be None. The resumed run takes the steps the uninterrupted one would have taken
        (tests/test_transient_checkpoint.py) if it is given the same ``t_end`` and ``drive``;
        ``t_end``, ``drive``, ``save_times`` (future saves) and the options are this call's,
        and ``max_steps`` counts the steps of the whole run.

    Returns
    -------
    TransientRun

    Raises
    ------
    InputError
        Bad input, naming the parameter; a checkpoint of another problem.
    SolverError
        The run failed and ``options.raise_on_failure`` is True (the default); with it
        False, the run returns ``success=False`` with a
        :class:`~granular_fluidity.solve.options.NonConvergenceWarning`.
    """
    t_end = check_positive("t_end", t_end, unit="s")
    check_time_form(disc.form)
    bd = BoundaryDrive(disc, drive)
    opt = options or SolverOptions()
    topt = time_options or TimeOptions()
    saves = check_save_times(save_times, t_end)
    shown = Progress(progress, t_end)
    if resume is not None and start is not None:
        raise InputError("start must be None with resume: the checkpoint holds the state")
    u_wall = bd.values(0.0)  # checks the drive before any work
    t_wall = time.perf_counter()
    st = Stepper(disc, bd, opt, topt.u_tol, topt.s_tol, topt.newton_max_iter)
    h_max = min(t_end, topt.max_step if topt.max_step is not None else math.inf)
    steady = False
    message = f"reached t_end = {t_end:g} s"
    success = True
    if resume is not None:
        state = read_checkpoint(resume, disc)
        st.records, st.counts = state.records, state.counts
        st.rejected = sum(1 for r in state.records if not r["accepted"])
        wall0 = state.wall_time
        st.resume_kept(state.kept)
    else:
        x0 = _check_start(disc, start, topt.seed_fluidity)
        if start is None:  # from rest: the velocity the walls impose on the seed fluidity
            u_rest = x0[0].copy()
            u_rest[disc.dirichlet] = u_wall
            x0 = (solve_momentum(st.sysm, u_rest, x0[1], opt, st.counts, st.cache), x0[1])
        state = IntegratorState([(0.0, x0)], 0.0, 0, 0, True, [0.0], [x0], st.records, st.counts)
        wall0 = 0.0
    writer = CheckpointWriter(checkpoint, disc, checkpoint_every, checkpoint_seconds, wall0)

    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):  # as the steady solve (solve_coupled)
        try:
            if resume is None:
                h = topt.first_step or initial_step(st, state.hist[0][1], 1e-3 * disc.material.t0)
                h = min(h, h_max)
                state.hist, h = _first_step(st, topt, state.hist[0][1], h)
                state.kept = None if st.kept is None else st.kept.point
                # the first BDF2 step's ratio is to the half step
                state.h_next = min(0.5 * h * topt.max_growth, h_max)
                save_step(saves, state.saved_t, state.saved, state.hist, 0.0, bd, disc)
                state.accepted = 1
                shown.update(state.hist, 1, st.rejected)
                writer.write(state)
            while state.hist[-1][0] < t_end * (1.0 - 1e-12):
                if _bdf2_step(st, topt, state, saves, t_end, h_max):
                    shown.update(state.hist, state.accepted, st.rejected)
                    writer.write(state)
                    (_, _), (t1, _), (t, _) = state.hist
                    h1 = t1 - state.hist[0][0]
                    if until_steady and _is_steady(st, state.hist, t - t1, h1, topt.steady_tol):
                        steady = True
                        message = f"steady at t = {t:.6g} s"
                        break
                    if state.accepted >= topt.max_steps:
                        raise _RunFailed(f"max_steps = {topt.max_steps} steps before t_end")
            if until_steady and not steady:
                success = False
                message = f"not steady by t_end = {t_end:g} s (steady_tol {topt.steady_tol:g} 1/s)"
        except _RunFailed as err:
            success, message = False, str(err)
    writer.write(state, force=True)
    hist = state.hist
    shown.update(hist, state.accepted, st.rejected, final=True)
    saved_t, saved = list(state.saved_t), list(state.saved)
    if saved_t[-1] != hist[-1][0]:
        saved_t.append(hist[-1][0])
        saved.append(hist[-1][1])
    run = TransientRun(
        t=np.asarray(saved_t),
        u=np.array([x[0] for x in saved]),
        s=np.array([x[1] for x in saved]),
        success=success,
        message=message,
        steps=st.records,
        steady=steady,
        linear_counts=st.counts,
        wall_time=wall0 + time.perf_counter() - t_wall,
    )
    if not success:
        if opt.raise_on_failure:
            err_ = SolverError(f"flow in time: {message}", st.records, hist[-1][1])
            err_.linear_counts = st.counts
            raise err_
        warnings.warn(f"flow in time: {message}", NonConvergenceWarning, stacklevel=2)
    return run


def _bdf2_step(
    st: Stepper,
    topt: TimeOptions,
    state: IntegratorState,
    saves: np.ndarray | None,
    t_end: float,
    h_max: float,
) -> bool:
    """One attempted BDF2 step from ``state``; updates it and returns whether the step was
    accepted. Raises _RunFailed after too many rejections or below ``min_step``."""
    t = state.hist[-1][0]
    h = min(state.h_next, h_max, t_end - t)
    if t_end - (t + h) < 0.1 * h:  # no sliver of a last step
        h = t_end - t
    (t2, x2), (t1, x1), (_, x_n) = state.hist
    h1, h2 = t - t1, t1 - t2
    pred = combine_states(lagrange_weights([t2, t1, t], t + h), [x2, x1, x_n])
    new, msg, nit = st.solve(t, h, [x_n, x1], h1, pred)
    if new is None:
        st.record(t, h, 2, False, error=None, newton_iterations=nit, reason=msg)
        factor, state.grow = 0.25, False
    else:
        w = h / h1
        c = (1.0 + w) ** 2 / (w * (1.0 + 2.0 * w)) * h**3
        pi = h * (h + h1) * (h + h1 + h2)
        k = c / (c + pi)
        eu, es, filtered = st.judged((k * (new[0] - pred[0]), k * (new[1] - pred[1])), st.last)
        err = max(eu, es)
        ok = err <= 1.0
        st.record(
            t,
            h,
            2,
            ok,
            error=[eu, es],
            filtered=filtered,
            newton_iterations=nit,
            **({} if ok else {"reason": "error test"}),
        )
        factor = max(0.2, 0.9 * err ** (-1.0 / 3.0)) if err > 0 else topt.max_growth
        if ok:
            state.hist = [*state.hist[-2:], (t + h, new)]
            state.accepted += 1
            state.kept = None if st.kept is None else st.kept.point
            save_step(saves, state.saved_t, state.saved, state.hist, t, st.drive, st.disc)
            state.h_next = h * (min(topt.max_growth, factor) if state.grow else min(1.0, factor))
            state.rejections, state.grow = 0, True
            return True
        state.grow = False
    state.rejections += 1
    state.h_next = h * factor
    if state.rejections >= topt.max_rejections:
        raise _RunFailed(
            f"{state.rejections} consecutive rejections at t = {t:.6g} s (last: {msg})"
        )
    if state.h_next < topt.min_step:
        raise _RunFailed(f"the step fell below min_step = {topt.min_step:g} s at t = {t:.6g} s")
    return False


def _is_steady(
    st: Stepper, hist: list[tuple[float, State]], h: float, h1: float, tol: float
) -> bool:
    """Whether the BDF2 rates at the last state are at most ``tol`` (1/s) on the free
    unknowns."""
    a0, a1, a2 = bdf_coefficients(h, h1)
    (_, x2), (_, x1), (_, x0) = hist
    du = (a0 * x0[0] + a1 * x1[0] + a2 * x2[0])[st.sysm.ufree] / h
    ds = (a0 * x0[1] + a1 * x1[1] + a2 * x2[1]) / h
    return bool(max(np.max(np.abs(du), initial=0.0), np.max(np.abs(ds))) <= tol)
