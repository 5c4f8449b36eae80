"""Branches of the nonlinear and linear solvers that ordinary solves never take.

* :func:`sequenced.solve_sequenced`: a coarse level that fails (the next level starts from
  Picard), a fine solve that fails from the coarse start and is repeated from Picard (its
  ``levels`` record), more than one coarse level;
* :func:`~granular_fluidity.numerics.newton.nmt_newton`: the natural monotonicity test failing
  below ``lambda_min``, and
  every non-finite check (start residual, Newton correction, simplified correction, trial
  residual, the Picard start);
* the ``"auto"`` linear solver above ``amg_threshold`` (lowered, and once at its natural
  40 000 unknowns), the AMG setup failure that falls back to LU, and the LU's own fallback
  from diagonal to partial pivoting.

Forced failures use monkeypatching where no natural trigger is cheap; each test says which.
The synthetic problems for ``nmt_newton`` are scalar equations whose Newton steps are
written out by hand in the docstrings, so the expected damping factors are not taken from the
code. Meshes are coarse (h = 0.5 d ... 1 d).
"""

from __future__ import annotations

import math
import sys
from dataclasses import replace
from functools import partial

import numpy as np
import pytest
import scipy.sparse as sp

from granular_fluidity import SolverOptions, solve_split_bottom
from granular_fluidity.cells.annular import split_bottom_cell
from granular_fluidity.fem.discretize import discretize_annular
from granular_fluidity.model.materials import GLASS_BEADS
from granular_fluidity.numerics import amg as amg_mod
from granular_fluidity.numerics.linear import AMGSolver, DirectSolver, factor
from granular_fluidity.numerics.newton import SolverError, nmt_newton
from granular_fluidity.solve import coupled as solver
from granular_fluidity.solve import problem, sequenced
from granular_fluidity.solve.options import NonConvergenceWarning
from granular_fluidity.solve.strategy import Strategy

D = 1.2e-3
H = 15e-3
CELL = split_bottom_cell(H)  # Ri 65, Rs 85, Ro 105 mm
MIN_EXTENT = min(H, CELL.Ro - CELL.Ri)


def build(hk: float):
    """The discretization of the shallow cell at element size ``hk`` (the ``build`` of
    :func:`sequenced.solve_sequenced`)."""
    return discretize_annular(CELL, GLASS_BEADS, D, h=hk)


def nodes_of(hk: float) -> int:
    """Node count of the cell's tensor mesh at element size ``hk``, counted by hand: each of
    the two 20 mm floor segments gets ceil(20 mm / hk) elements, the height ceil(15 mm / hk)."""
    n_r = 2 * math.ceil(20e-3 / hk - 1e-9) + 1
    n_z = math.ceil(15e-3 / hk - 1e-9) + 1
    return n_r * n_z


@pytest.fixture
def record_calls(monkeypatch):
    """Wrap ``sequenced.solve_coupled`` (which solve_sequenced looks up at call time): record
    ``(nodes, started from a given x0?, picard_sweeps)`` of each call, and let a test replace
    the behaviour of chosen calls through ``hook(disc, opt, x0, orig)`` (None: normal)."""
    calls = []
    state = {"hook": None}
    orig = sequenced.solve_coupled

    def wrapper(disc, options=None, x0=None, **kw):
        opt = options or SolverOptions()
        calls.append((int(disc.N), x0 is not None, opt.strategy.picard_sweeps))
        if state["hook"] is not None:  # orig keeps the call's keywords (keep_u)
            out = state["hook"](disc, opt, x0, partial(orig, **kw))
            if out is not None:
                return out
        return orig(disc, options, x0, **kw)

    monkeypatch.setattr(sequenced, "solve_coupled", wrapper)
    return calls, state, orig


def _reference(opt: SolverOptions):
    """The same fine solve without coarse levels (straight from Picard)."""
    return sequenced.solve_sequenced(build, 0.5 * D, MIN_EXTENT, replace(opt, coarse_levels=0))


# ============================================================== solve_sequenced fallbacks
def test_failed_coarse_level_is_only_a_worse_start(record_calls):
    """coarse_levels = 2 at h = 0.5 d: levels at 4 h = 2.4 mm and 2 h = 1.2 mm. The coarsest is
    forced to raise a SolverError (monkeypatch; a natural failure of a 152-node level is not
    cheap to arrange). Documented behaviour: the failure is recorded in ``levels`` with
    converged False, the next level starts from Picard (no x0, the full Picard sweeps), the
    fine level starts from that level's solution with one fluidity sweep at its velocity
    (the fine fluidity solve; no momentum solves), and the answer is the
    one without coarse levels to the Newton tolerance. Both solves stop on corrections below
    step_tol = 1e-7 with quadratic contraction, so each is within ~1e-7 of the same discrete
    solution; their omega fields may differ by 1e-6 at most."""
    calls, state, _ = record_calls
    n4, n2, n1 = nodes_of(4 * 0.5 * D), nodes_of(2 * 0.5 * D), nodes_of(0.5 * D)

    def hook(disc, opt, x0, orig):
        if disc.N == n4:
            raise SolverError("forced failure of the coarsest level", [{"iteration": 0}] * 3, None)

    state["hook"] = hook
    opt = SolverOptions(coarse_levels=2, linear_solver="direct")
    disc, res = sequenced.solve_sequenced(build, 0.5 * D, MIN_EXTENT, opt)
    assert calls == [(n4, False, 3), (n2, False, 3), (n1, True, 1)]
    assert res.converged and disc.N == n1
    assert len(res.levels) == 2
    first, second = res.levels
    assert first["converged"] is False and first["iterations"] == 3
    assert first["h"] == pytest.approx(2.4e-3) and first["nodes"] == n4
    assert second["converged"] is True and second["h"] == pytest.approx(1.2e-3)
    assert second["nodes"] == n2 and second["iterations"] > 0
    assert "start" not in second  # a coarse level has no start record
    state["hook"] = None
    _, ref = _reference(opt)
    assert np.max(np.abs(res.u - ref.u)) <= 1e-6


def test_fine_failure_from_the_coarse_start_is_repeated_from_picard(record_calls):
    """The fine solve from the interpolated coarse solution is made to fail by running it with
    max_iter = 1 (monkeypatch of that one call; the natural case, the deep cell at h = d,
    takes minutes). Documented behaviour: ``levels`` gets a record of the failed attempt
    (``"start": "coarse solution"``, converged False, its message and 2 records: the step and
    the check at max_iter), then the fine solve is repeated from Picard with the caller's
    options. That repeat is the very computation of a solve without coarse levels, so the
    result is the same to round-off (1e-12)."""
    calls, state, _orig = record_calls
    n2, n1 = nodes_of(2 * 0.5 * D), nodes_of(0.5 * D)

    def hook(disc, opt, x0, orig):
        if disc.N == n1 and x0 is not None:
            return orig(disc, replace(opt, max_iter=1), x0)

    state["hook"] = hook
    opt = SolverOptions(linear_solver="direct")
    _disc, res = sequenced.solve_sequenced(build, 0.5 * D, MIN_EXTENT, opt)
    assert calls == [(n2, False, 3), (n1, True, 1), (n1, False, 3)]
    assert res.converged
    assert [lv["h"] for lv in res.levels] == pytest.approx([2 * 0.5 * D, 0.5 * D])
    failed = res.levels[-1]
    assert failed["start"] == "coarse solution"
    assert failed["converged"] is False and failed["nodes"] == n1
    assert failed["message"] == "newton: no convergence in 1 iterations"
    # two records (the step and the check at max_iter) in the capped stage of the
    # continuation (Strategy.ratio_caps), two in the exact one
    assert failed["iterations"] == 4 and failed["continuation"][0]["iterations"] == 2
    assert failed["linear_solvers"] == ["direct"] and failed["linear_fallbacks"] == 0
    assert res.wall_time >= sum(lv["wall_time"] for lv in res.levels)
    state["hook"] = None
    _, ref = _reference(opt)
    assert res.iterations == ref.iterations
    np.testing.assert_allclose(res.u, ref.u, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.s, ref.s, rtol=0, atol=1e-10)


def test_fine_failure_is_raised_from_the_picard_retry(record_calls):
    """If the repeat from Picard fails too, that failure is the caller's (raised under the
    default raise_on_failure): both fine attempts are forced to stop after one step."""
    calls, state, _orig = record_calls
    n1 = nodes_of(0.5 * D)

    def hook(disc, opt, x0, orig):
        if disc.N == n1:
            return orig(disc, replace(opt, max_iter=1), x0)

    state["hook"] = hook
    with pytest.raises(SolverError, match="no convergence in 1 iterations"):
        sequenced.solve_sequenced(build, 0.5 * D, MIN_EXTENT, SolverOptions(linear_solver="direct"))
    assert [c[:2] for c in calls] == [(nodes_of(D), False), (n1, True), (n1, False)]


def test_three_coarse_levels_record_each_solve(record_calls):
    """coarse_levels = 3 at h = 0.6 mm asks for 4.8, 2.4 and 1.2 mm; 4.8 mm leaves
    15 / 4.8 = 3.1 < 4 elements across the height and is skipped (documented rule), so
    ``levels`` has the 2.4 and 1.2 mm solves, coarsest first, each with its node count
    (counted by hand), converged, and the second started from the first. The first level
    starts from Picard like a plain solve of that mesh, so its iteration count is that of
    ``solve_coupled`` on it (the same computation). The fine answer is the one without coarse
    levels to the Newton tolerance (1e-6, see the first test)."""
    calls, _, orig = record_calls
    opt = SolverOptions(coarse_levels=3, linear_solver="direct")
    _disc, res = sequenced.solve_sequenced(build, 0.6e-3, MIN_EXTENT, opt)
    n4, n2, n1 = nodes_of(2.4e-3), nodes_of(1.2e-3), nodes_of(0.6e-3)
    assert [c[:2] for c in calls] == [(n4, False), (n2, True), (n1, True)]
    assert [lv["h"] for lv in res.levels] == pytest.approx([2.4e-3, 1.2e-3])
    assert [lv["nodes"] for lv in res.levels] == [n4, n2]
    assert all(lv["converged"] is True for lv in res.levels)
    assert all(lv["linear_solvers"] == ["direct"] for lv in res.levels)
    alone = orig(build(2.4e-3), opt)
    assert res.levels[0]["iterations"] == alone.iterations
    assert res.wall_time >= sum(lv["wall_time"] for lv in res.levels)
    _, ref = _reference(opt)
    assert np.max(np.abs(res.u - ref.u)) <= 1e-6


# ============================================================== nmt_newton, synthetic
class _Lin:
    """A prepared 'linear solver' for the synthetic problems: the exact inverse of a dense
    matrix, optionally returning NaN for the correction (``x0 is None``) or for the damping
    trials (``x0`` given), as a broken linear solve would."""

    name = "direct"

    def __init__(self, J, nan_correction=False, nan_trial=False):
        self.J = np.asarray(J.todense() if sp.issparse(J) else J, dtype=float)
        self.nan_correction, self.nan_trial = nan_correction, nan_trial

    def solve(self, b, tol=1e-8, x0=None):
        x = np.linalg.solve(self.J, b)
        if (x0 is None and self.nan_correction) or (x0 is not None and self.nan_trial):
            return np.full_like(x, np.nan)
        return x

    def record(self):
        return {"krylov_iterations": [], "fallbacks": 0}


def _newton(residual, jac, x0, *, lambda_min=1e-6, max_step=1e9, prepare=None, max_iter=50):
    calls = []

    def evaluate(x):
        calls.append(np.array(x))
        return np.atleast_1d(np.asarray(residual(x), dtype=float)), None

    out = nmt_newton(
        evaluate,
        lambda x, aux: np.atleast_2d(jac(x)),
        np.atleast_1d(np.asarray(x0, float)),
        step_tol=1e-12,
        rtol=1e-12,
        max_iter=max_iter,
        lambda_min=lambda_min,
        check_residual=lambda x, R, aux: (float(np.max(np.abs(R))),),
        verbose=False,
        label="t",
        max_step=max_step,
        prepare=prepare or _Lin,
        eta_max=1e-2,
    )
    return out, calls


def test_monotonicity_failure_below_lambda_min():
    """R(x) = x - 1 with the Jacobian's sign flipped (J = -1): the 'Newton' step from 0 is
    dx = -1, away from the root, and at every damping lam the simplified correction is
    -J^-1 R(-lam) = -(1 + lam), longer than (1 - lam/4)|dx| = 1 - lam/4. No lam passes, the
    factor is cut until below lambda_min = 1e-3 and the solve reports failure: converged
    False, the documented message, one history record carrying the final lam (< lambda_min)
    and the last contraction theta = 1 + lam_trial >= 1; no step was taken."""
    (x, ok, msg, hist), _ = _newton(lambda x: x - 1.0, lambda x: -1.0, 0.0, lambda_min=1e-3)
    assert ok is False
    assert msg == "t: natural monotonicity test failed with lambda < 0.001 at iteration 0"
    assert len(hist) == 1
    assert hist[0]["lambda"] < 1e-3
    assert hist[0]["theta"] >= 1.0
    assert x[0] == 0.0


def test_nonfinite_start_residual_is_an_error():
    """A residual that is NaN at the start: SolverError at iteration 0 carrying the start and
    an empty history."""
    with pytest.raises(SolverError, match=r"^t: residual is not finite at iteration 0$") as info:
        _newton(lambda x: np.nan * x, lambda x: 1.0, 2.0)
    assert info.value.history == []
    assert info.value.x[0] == 2.0


def test_nonfinite_newton_correction_is_an_error():
    """A linear solve that returns NaN for the Newton correction (as a singular system
    could): SolverError naming it, at iteration 0, with the start as iterate."""
    with pytest.raises(
        SolverError,
        match=r"Newton correction is not finite at iteration 0"
        r" \(singular Jacobian\?\)",
    ) as info:
        _newton(
            lambda x: x - 1.0, lambda x: 1.0, 3.0, prepare=lambda J: _Lin(J, nan_correction=True)
        )
    assert info.value.x[0] == 3.0


def test_nonfinite_simplified_correction_is_an_error():
    """The correction is finite but the damping trial's simplified correction is NaN:
    SolverError naming the simplified correction, with the iterate before the step."""
    with pytest.raises(
        SolverError,
        match=r"^t: simplified correction is not finite at "
        r"iteration 0$",
    ) as info:
        _newton(
            lambda x: x * x - 4.0, lambda x: 2.0 * x, 3.0, prepare=lambda J: _Lin(J, nan_trial=True)
        )
    assert info.value.x[0] == 3.0


def test_nonfinite_trial_residual_reduces_lambda():
    """R(x) = ln x from x0 = 3 (max_step off): dx = -x ln x = -3.296, so the full step lands at
    x = -0.296 where ln is NaN. The trial is cut by the documented factor 4: lam = 0.25,
    x = 2.176, a finite trial whose simplified correction -3 ln 2.176 = -2.333 is shorter
    than (1 - 0.25/4) 3.296 = 3.09, so it is accepted with one reduction. The predicted
    lam_new = 0.5 |dx| lam^2 / |dxbar - (1 - lam) dx| = 0.74 is below 4 lam, so lam stays
    0.25. The solve then converges to the root x = 1."""
    with np.errstate(invalid="ignore", divide="ignore"):
        (x, ok, msg, hist), _ = _newton(lambda x: np.log(x), lambda x: 1.0 / x, 3.0)
    assert ok, msg
    assert hist[0]["reductions"] == 1
    assert hist[0]["lambda"] == 0.25
    assert x[0] == pytest.approx(1.0, abs=1e-10)


def test_nonfinite_trials_below_lambda_min_raise():
    """A residual that is finite only at the start point: every trial is cut by 4, lam = 1,
    1/4, 1/16, 1/64, 1/256 are tried (5 evaluations after the start) and 1/1024 < 1e-3 ends
    the solve with a SolverError saying why, carrying the start and an empty history."""
    x0 = 0.7
    with pytest.raises(
        SolverError,
        match=r"^t: damping factor below lambda_min=0.001 at "
        r"iteration 0 \(non-finite trial residual\)$",
    ) as info:
        _newton(
            lambda x: x - 1.0 if np.all(x == x0) else np.nan * x, lambda x: 1.0, x0, lambda_min=1e-3
        )
    assert info.value.x[0] == x0 and info.value.history == []


def test_nonfinite_trials_count():
    """The evaluation count of the previous test, 1 + 5 (see there)."""
    x0 = 0.7
    seen = []

    def residual(x):
        seen.append(float(x[0]))
        return x - 1.0 if np.all(x == x0) else np.nan * x

    with pytest.raises(SolverError):
        _newton(residual, lambda x: 1.0, x0, lambda_min=1e-3)
    lams = [(v - x0) / 0.3 for v in seen[1:]]  # dx = 0.3
    assert seen[0] == x0
    np.testing.assert_allclose(lams, [1, 1 / 4, 1 / 16, 1 / 64, 1 / 256], rtol=1e-12)


# ============================================================== nmt_newton in a whole solve
@pytest.fixture(scope="module")
def small_disc():
    """The shallow cell at d = 2.2 mm, h = d (168 nodes)."""
    return discretize_annular(split_bottom_cell(H), GLASS_BEADS, 2.2e-3, h=2.2e-3)


def test_monotonicity_failure_in_a_whole_solve(small_disc, monkeypatch):
    """The coupled Jacobian negated (monkeypatch of System.jacobian; the Picard start, which
    uses the block Jacobians, is unaffected): every Newton direction points uphill to first
    order, R(x + lam dx) ~ (1 + lam) R(x), so the test fails for every lam and the solve ends
    below the default lambda_min = 1e-6 at iteration 0. raise_on_failure False: converged
    False with the message, a NonConvergenceWarning and one record per stage (the capped
    stage of the continuation fails the same way, which only hands its start on); True:
    SolverError with the same message and the nodal (u, s)."""
    orig = solver.System.jacobian
    monkeypatch.setattr(solver.System, "jacobian", lambda self, u, s, q=None: -orig(self, u, s, q))
    msg = "newton: natural monotonicity test failed with lambda < 1e-06 at iteration 0"
    opt = SolverOptions(linear_solver="direct", raise_on_failure=False)
    with pytest.warns(NonConvergenceWarning, match="natural monotonicity"):
        res = solver.solve_coupled(small_disc, opt)
    assert res.converged is False and res.message == msg
    assert len(res.history) == 2 and res.iterations == 2
    assert [r["ratio_cap"] for r in res.history] == [100.0, None]
    assert all(r["lambda"] < 1e-6 for r in res.history)
    assert res.continuation[0]["converged"] is False
    np.testing.assert_array_equal(res.u[small_disc.dirichlet], small_disc.u_D)
    with pytest.raises(SolverError, match=msg) as info:
        solver.solve_coupled(small_disc, replace(opt, raise_on_failure=True))
    u, s = info.value.x
    assert u.shape == s.shape == (small_disc.N,)
    assert len(info.value.history) == 2


def test_start_with_vanishing_fluidity_has_nonfinite_residual(small_disc):
    """A natural non-finite residual: the start s = ln g = -800 underflows g = exp(s) to 0, and
    the fluidity rows (tested with psi/g) and the viscosity P/g become inf/NaN. The Newton
    loop stops at iteration 0; with raise_on_failure False the result says so and keeps the
    start, with True a SolverError carries it at the nodes. (Without the continuation: the
    capped source of Strategy.ratio_caps stays finite at g = 0 by design.)"""
    u0, _ = solver.initial_guess(small_disc)
    s0 = np.full(small_disc.N, -800.0)
    opt = SolverOptions(raise_on_failure=False, strategy=Strategy(picard_sweeps=0, ratio_caps=()))
    with np.errstate(all="ignore"), pytest.warns(NonConvergenceWarning):
        res = solver.solve_coupled(small_disc, opt, x0=(u0, s0))
    assert res.converged is False
    assert res.message == "newton: residual is not finite at iteration 0"
    np.testing.assert_array_equal(res.s, s0)
    with np.errstate(all="ignore"), pytest.raises(SolverError, match="not finite") as info:
        solver.solve_coupled(small_disc, replace(opt, raise_on_failure=True), x0=(u0, s0))
    np.testing.assert_array_equal(info.value.x[1], s0)


def test_nonfinite_start_is_refused_whatever_raise_on_failure(small_disc):
    """A start with NaN in s and no Picard sweeps: there is no finite iterate to return, so
    SolverError even with raise_on_failure=False (documented), without an iterate."""
    u0, s0 = solver.initial_guess(small_disc)
    s0[3] = np.nan
    with pytest.raises(SolverError, match=r"^the Picard start produced non-finite values$") as info:
        solver.solve_coupled(
            small_disc,
            SolverOptions(raise_on_failure=False, strategy=Strategy(picard_sweeps=0)),
            x0=(u0, s0),
        )
    assert info.value.x is None and info.value.history == []


def test_picard_sweeps_that_produce_nan_are_refused(small_disc, monkeypatch):
    """The momentum solve at fixed g forced to return NaN (monkeypatch of solve_momentum): each
    Picard sweep's fluidity iteration then stops on a non-finite residual, which the sweep
    records (keeping its last finite iterate) instead of raising, and the start check refuses
    the result: SolverError whose history is the two sweeps' records."""
    monkeypatch.setattr(
        solver, "solve_momentum", lambda sysm, u, s, opt, *a: np.full_like(u, np.nan)
    )
    opts = SolverOptions(
        raise_on_failure=False, strategy=Strategy(picard_sweeps=2, eliminate_u="never")
    )
    with pytest.raises(SolverError, match="Picard start produced non-finite") as info:
        solver.solve_coupled(small_disc, opts)
    assert info.value.x is None
    assert [h["sweep"] for h in info.value.history] == [0, 1]
    assert [h["message"] for h in info.value.history] == [
        f"picard {k}: residual is not finite at iteration 0" for k in (0, 1)
    ]


def test_newton_failure_without_an_iterate_is_reraised(small_disc, monkeypatch):
    """A SolverError without an iterate from the Newton loop (forced) cannot become a returned
    result, whatever raise_on_failure says."""
    orig = problem.nmt_newton

    def fake(*args, label, **kw):
        if label == "newton":
            raise SolverError("no iterate", [], None)
        return orig(*args, label=label, **kw)

    monkeypatch.setattr(problem, "nmt_newton", fake)
    with pytest.raises(SolverError, match=r"^no iterate$"):
        solver.solve_coupled(small_disc, SolverOptions(raise_on_failure=False))


def test_restart_from_a_converged_solution_stops_at_once(small_disc, capsys):
    """Started from its own converged solution (no Picard sweeps), a solve takes the
    convergence test at iteration 0 on a full Newton step (not the simplified correction):
    0 iterations, one record with lambda 1, the solution moved by at most step_tol, and the
    verbose line of iteration 0 says converged."""
    opt = SolverOptions(linear_solver="direct")
    first = solver.solve_coupled(small_disc, opt)
    again = solver.solve_coupled(
        small_disc, replace(opt.with_strategy(picard_sweeps=0), verbose=True), x0=(first.u, first.s)
    )
    out = capsys.readouterr().out.strip().splitlines()
    assert again.converged and again.iterations == 0
    assert len(again.history) == 1 and again.history[0]["lambda"] == 1.0
    assert "simplified_correction" not in again.history[0]
    assert np.max(np.abs(again.u - first.u)) <= opt.step_tol
    assert len(out) == 1 and out[0].split()[:2] == ["newton", "0"]
    assert out[0].endswith("converged")


# ============================================================== AMG at the switch
def _unknowns(disc) -> int:
    """Size of the coupled Newton system: free omega nodes plus one ln g per node."""
    return int(disc.N - np.unique(disc.dirichlet).size + disc.N)


@pytest.fixture(scope="module")
def direct_15():
    return solve_split_bottom(H, D, h=0.5 * D, options=SolverOptions(linear_solver="direct"))


def test_auto_switches_to_amg_above_a_lowered_threshold(direct_15):
    """``"auto"`` with amg_threshold = n - 1 (n the fine Newton system's size, 3.5e3): the fine
    steps use AMG, the 490-node coarse level (< n - 1 unknowns) LU; with amg_threshold = n
    (the switch is '> threshold') the fine steps use LU. R_c and W equal the direct solve's:
    both stop after a last Newton correction below step_tol = 1e-7 in omega, computed by AMG
    to a relative accuracy eta <= krylov_tol = 1e-2 (LU: exact), so each returned omega is
    within ~1e-9 of the discrete solution (the quadratic term is ~1e-14). Shifting the surface
    omega by 1e-9 moves the erf fit's R_c and W by ~1e-9 W ~ 1e-11 m, i.e. ~1e-9 of W: 1e-8
    relative leaves a margin of ten. (Measured: 1e-14 for R_c, 1e-11 for W. Stopping the AMG
    path at 1e5 times the tolerances moves W by 5e-7, which this bound catches.)"""
    n = _unknowns(direct_15.disc)
    fd = direct_15.fit_erf()
    amg = solve_split_bottom(
        H, D, h=0.5 * D, options=SolverOptions(strategy=Strategy(amg_threshold=n - 1))
    )
    assert amg.converged
    assert amg.result.linear_solvers == ["amg"]
    assert amg.result.levels[0]["linear_solvers"] == ["direct"]
    assert amg.result.krylov_iterations > 0 and amg.result.linear_fallbacks == 0
    fa = amg.fit_erf()
    assert fa.R_c == pytest.approx(fd.R_c, rel=1e-8)
    assert fa.W == pytest.approx(fd.W, rel=1e-8)
    at = solve_split_bottom(
        H, D, h=0.5 * D, options=SolverOptions(strategy=Strategy(amg_threshold=n))
    )
    assert at.result.linear_solvers == ["direct"]


@pytest.mark.slow
def test_auto_uses_amg_above_40000_unknowns_naturally(monkeypatch):
    """The default switch with SuperLU (pypardiso absent), reached by a real mesh:
    H = 10 mm, d = 1.2 mm, h = 0.14 mm gives 287 x 73 = 20 951 nodes and about 41 500
    unknowns (> 40 000), so "auto" runs the fine Newton steps with AMG and the coarse level
    (0.28 mm, ~1.1e4 unknowns) with LU. R_c and W equal the direct solve's to 1e-8 relative
    (argument in the previous test). This test has no reduced resolution: its point is the
    natural size. About 6 s on an idle 2-core machine."""
    from granular_fluidity.numerics.direct import AMG_THRESHOLD

    monkeypatch.setitem(sys.modules, "pypardiso", None)
    h = 0.14e-3
    a = solve_split_bottom(10e-3, D, h=h)
    n = _unknowns(a.disc)
    assert 40_000 < n < 45_000
    assert SolverOptions().strategy.amg_threshold is None
    assert AMG_THRESHOLD["superlu"] == 40_000
    assert a.converged and a.result.linear_solvers == ["amg"]
    assert a.result.levels[0]["linear_solvers"] == ["direct"]
    b = solve_split_bottom(10e-3, D, h=h, options=SolverOptions(linear_solver="direct"))
    fa, fb = a.fit_erf(), b.fit_erf()
    assert fa.R_c == pytest.approx(fb.R_c, rel=1e-8)
    assert fa.W == pytest.approx(fb.W, rel=1e-8)


# ============================================================== AMG setup failure
@pytest.fixture(scope="module")
def newton_matrix(small_disc):
    """The coupled Jacobian and residual of the small cell after two Newton steps."""
    with pytest.warns(NonConvergenceWarning):
        res = solver.solve_coupled(
            small_disc, SolverOptions(max_iter=2, raise_on_failure=False, linear_solver="direct")
        )
    sysm = solver.System(small_disc)
    return sysm.jacobian(res.u, res.s).tocsr(), sysm.residual(res.u, res.s), sysm.nu


@pytest.mark.parametrize(
    "exc", [RuntimeError, ValueError, ZeroDivisionError, np.linalg.LinAlgError]
)
def test_amg_setup_failure_starts_in_the_lu_fallback(newton_matrix, monkeypatch, exc):
    """pyamg's setup forced to raise (monkeypatch of amg._amg): the solver starts in its LU
    fallback, counted once, makes no Krylov iteration and returns the LU solution (the
    same LU: equal to round-off), also for a later right-hand side."""
    J, R, nu = newton_matrix

    def broken(A):
        raise exc("forced AMG setup failure")

    monkeypatch.setattr(amg_mod, "_amg", broken)
    amg = AMGSolver(J, nu)
    exact = DirectSolver(J)
    np.testing.assert_allclose(amg.solve(-R, tol=1e-10), exact.solve(-R), rtol=1e-12, atol=0)
    np.testing.assert_allclose(amg.solve(R, tol=1e-2, x0=R), exact.solve(R), rtol=1e-12, atol=0)
    assert amg.record() == {"krylov_iterations": [], "fallbacks": 1}


def test_amg_setup_failure_inside_a_whole_solve(monkeypatch):
    """A whole solve with linear_solver="amg" whose AMG setup always fails: every matrix (the
    Picard blocks and each Newton step) falls back to LU, each Newton record counts its one
    fallback, and the answer is the direct solve's (same LU, same arithmetic: 1e-12; without
    the quasi-Newton steps, which only a direct solver's factorization takes)."""

    def broken(A):
        raise RuntimeError("forced AMG setup failure")

    opt = SolverOptions(
        linear_solver="direct", coarse_levels=0, strategy=Strategy(quasi_newton=False)
    )
    kw = {"h": 0.5 * D, "options": opt}
    a = solve_split_bottom(H, D, **kw)
    monkeypatch.setattr(amg_mod, "_amg", broken)
    kw["options"] = replace(kw["options"], linear_solver="amg")
    b = solve_split_bottom(H, D, **kw)
    assert b.converged and b.result.linear_solvers == ["amg"]
    steps = [r for r in b.history if not r.get("simplified_correction")]
    assert all(r["fallbacks"] == 1 and r["krylov_iterations"] == [] for r in steps)
    assert b.result.linear_fallbacks == len(steps)
    assert np.max(np.abs(a.omega - b.omega)) <= 1e-12


def test_lu_falls_back_to_partial_pivoting():
    """``factor`` first tries diagonal pivoting (pivot threshold 0). On
    [[1e-30, 1, 0], [1, 0, 1], [0, 1, 1]] (nonsingular, det = -1 - 1e-30) the diagonal pivots
    are 1e-30 and then -1e30: the first factorization is useless (shown below) and ``factor``
    must switch to partial pivoting, whose solution is exact to round-off."""
    import scipy.sparse.linalg as spla

    A = sp.csc_matrix(np.array([[1e-30, 1, 0], [1, 0, 1], [0, 1, 1]], dtype=float))
    b = A @ np.array([1.0, 2.0, 3.0])
    first = spla.splu(
        A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True}
    )
    assert not np.linalg.norm(A @ first.solve(b) - b) <= 1e-8 * np.linalg.norm(b)
    x = factor(A).solve(b)
    np.testing.assert_allclose(x, [1.0, 2.0, 3.0], rtol=1e-12)
