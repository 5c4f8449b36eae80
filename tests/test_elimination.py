"""Nonlinear elimination of the velocity (``Strategy.eliminate_u``) and the growth
trial that is never repeated.

* On a toy problem with one equation linear in its unknown, the projected iteration keeps that
  equation satisfied at every point it evaluates and reaches the same root.
* On a deep cell (pnas2013, R_i = 0, from the cold start) elimination gives the same answer as
  the Picard start and the coupled iteration, with the momentum residual at round-off at every
  step, and the counts of factorizations still follow the history.
* Which levels eliminate: ``"cold"`` only a solve without a start.
* A growth trial at a damping factor already rejected in the step is not evaluated again.
"""

from __future__ import annotations

import numpy as np
import pytest
from _toy_newton import run

from granular_fluidity import GLASS_BEADS, SolverOptions, solve_split_bottom
from granular_fluidity.cells.annular import split_bottom_cell
from granular_fluidity.fem.discretize import discretize_annular
from granular_fluidity.numerics.newton import builds_jacobian
from granular_fluidity.solve.coupled import solve_coupled
from granular_fluidity.solve.strategy import Strategy


def _run(evaluate, jacobian, x0, project=None, monitor=None):
    return run(evaluate, jacobian, x0, project=project, monitor=monitor)


# ------------------------------------------------------------------ the projected iteration
#: x = (u, s): R_u = u - exp(s) (linear in u), R_s = u + s^3 - 2 (the root: s with
#: exp(s) + s^3 = 2, u = exp(s)).
def _toy(x):
    u, s = x
    return np.array([u - np.exp(s), u + s**3 - 2.0]), None


def _toy_jac(x, aux):
    s = x[1]
    return np.array([[1.0, -np.exp(s)], [1.0, 3.0 * s * s]])


def test_projection_holds_at_every_evaluated_point_and_finds_the_same_root():
    seen = []

    def evaluate(x):
        seen.append(x.copy())
        return _toy(x)

    def project(x):
        return np.array([np.exp(x[1]), x[1]])

    x_p, ok_p, _, hist = _run(evaluate, _toy_jac, [5.0, 2.5], project, slice(1, None))
    x_c, ok_c, _, _ = _run(lambda x: _toy(x), _toy_jac, [5.0, 2.5])
    assert ok_p and ok_c
    np.testing.assert_allclose(x_p, x_c, rtol=1e-10)
    assert abs(np.exp(x_p[1]) + x_p[1] ** 3 - 2.0) < 1e-12
    # every evaluated point satisfies the eliminated equation exactly
    assert max(abs(p[0] - np.exp(p[1])) for p in seen) == 0.0
    # projections: the start, then one per damping trial (the closing check evaluates none)
    trials = len(seen) - 1
    assert sum(r.get("projections", 0) for r in hist) == 1 + trials
    assert hist[0]["projections"] >= 2


# ------------------------------------------------------------------ the growth trial
def test_a_growth_trial_at_a_rejected_factor_is_not_repeated():
    """R(x) = x above 0.5 and x + 20 (0.5 - x) below, with the Jacobian 1 everywhere: from
    x = 1 the full step (to 0) is rejected, lambda = 0.1 passes with a predicted factor of 1,
    and the growth trial would be the rejected full step again."""
    seen = []

    def evaluate(x):
        seen.append(float(x[0]))
        v = x[0] if x[0] >= 0.5 else x[0] + 20.0 * (0.5 - x[0])
        return np.array([v]), None

    _, _, _, hist = _run(evaluate, lambda x, a: np.eye(1), [1.0])
    # the start, the rejected full step, the accepted lambda = 0.1, then the second step's
    # full step (to 0) and its lambda = 0.1 (to 0.81); a repeated growth trial would have
    # evaluated 0.0 and 0.9 again before the second step
    assert seen[:5] == pytest.approx([1.0, 0.0, 0.9, 0.0, 0.81])
    assert hist[0]["lambda"] == pytest.approx(0.1) and hist[0]["reductions"] == 1


# ------------------------------------------------------------------ whole solves
DEEP = dict(H=52e-3, d=1.2e-3, Ri=0.0, Rs=65e-3, h=1.2e-3)


@pytest.fixture(scope="module")
def deep_pair():
    """The deep cell R_s = 65 mm, H = 52 mm at h = d, one level from the cold start, with
    elimination (the default) and with the Picard start and the coupled iteration."""
    base = dict(coarse_levels=0, linear_solver="direct")
    new = solve_split_bottom(**DEEP, options=SolverOptions(**base))
    old = solve_split_bottom(
        **DEEP, options=SolverOptions(**base, strategy=Strategy(eliminate_u="never"))
    )
    return new, old


def test_elimination_gives_the_same_answer(deep_pair):
    new, old = deep_pair
    assert new.converged and old.converged
    assert abs(new.omega_p - old.omega_p) <= 1e-7
    assert np.max(np.abs(new.omega - old.omega)) <= 1e-7
    assert new.torque("rotating") == pytest.approx(old.torque("rotating"), rel=1e-6)
    # measured: 23 steps against 61 (the Picard start's path crawls at lambda = 0.1); issue
    # 10's target is at most 30 on a level
    assert new.result.iterations <= 30 < old.result.iterations


def test_elimination_keeps_the_momentum_residual_at_round_off(deep_pair):
    new, old = deep_pair
    res = new.result
    assert res.picard_history == []  # elimination replaces the Picard sweeps
    # every iterate (start and accepted trials) is the momentum solution at its fluidity, or
    # a trial whose velocity already passed the momentum part of the residual test (rtol):
    # the coupled iteration's iterates are 1e-3 and more from it
    assert max(r["rel_residual"][0] for r in res.history) <= SolverOptions().rtol
    # the coupled iteration's iterates are not
    assert max(r["rel_residual"][0] for r in old.result.history) > 1e-3


def test_factorizations_count_the_projections(deep_pair):
    res = deep_pair[0].result
    newton = sum(1 for r in res.history if builds_jacobian(r))
    projections = sum(r.get("projections", 0) for r in res.history)
    assert projections > newton  # the start of each stage, and every trial
    assert res.linear_counts.factorizations == newton + projections


@pytest.fixture(scope="module")
def small_disc():
    """The shallow cell H = 15 mm at d = 2.2 mm, h = d (168 nodes)."""
    return discretize_annular(split_bottom_cell(15e-3), GLASS_BEADS, 2.2e-3, h=2.2e-3)


@pytest.mark.parametrize(
    "mode, start, projected",
    [("cold", False, True), ("cold", True, False), ("always", True, True), ("never", False, False)],
)
def test_which_solves_eliminate(small_disc, mode, start, projected):
    opt = SolverOptions(strategy=Strategy(eliminate_u=mode))
    x0 = None
    if start:  # a start near the answer, but not one that meets the capped stage's test
        ref = solve_coupled(small_disc, opt)
        x0 = (ref.u, ref.s + 0.1)
    res = solve_coupled(small_disc, opt, x0=x0)
    assert res.converged
    assert ("projections" in res.history[0]) is projected


def test_eliminate_u_is_checked():
    with pytest.raises(ValueError, match="eliminate_u"):
        SolverOptions(strategy=Strategy(eliminate_u="sometimes"))
