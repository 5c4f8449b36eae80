"""The round-off floor of the residual test (``Strategy.roundoff_ulps``).

Two cells of the seeded random family of benchmarks/bench_robustness.py stagnated at a
momentum residual of 1.5e-6 and 1.6e-6 relative (rtol = 1e-6) with Newton corrections of
1e-13: a region rotating rigidly with the outer wall (omega = 1) has a viscosity P/g of
decades above the flowing region's, and there the residual of omega ~ 1 cannot be evaluated
more accurately than eps |K| |u|. The floor ``F_b = ulps eps ||(|J| |x|)_b||`` lets such a solve
converge. The tests:

* the floor is what round-off does: perturbing every unknown by one ulp changes the residual
  by up to, and of the order of, F (a factor of the floor's definition, checked both ways);
* the random cell converges with the floor in a few steps, and without it stagnates at the
  same answer (the floor changes whether the test passes, not the iterate);
* on a cell of the paper the floor never binds: the solve is the same to the last bit.
"""

from __future__ import annotations

import numpy as np
import pytest

from granular_fluidity import SolverOptions, solve_split_bottom
from granular_fluidity.fem import forms
from granular_fluidity.solve.strategy import Strategy
from granular_fluidity.solve.system import System

#: The dynamic2014 cell of the random family (seed 20261216) that stagnated at 0.5 d.
D = 2.553711310494691e-3
STAGNATING = dict(
    H=80e-3,
    d=D,
    Ri=0.0,
    Rs=15.959662975483155e-3,
    Omega=0.44349443286617035,
    h=0.5 * D,
    form="dynamic2014",
)


@pytest.fixture(scope="module")
def floored():
    return solve_split_bottom(**STAGNATING)


@pytest.fixture(scope="module")
def unfloored():
    # max_iter 30: enough for the Picard-start retry of the fine level (eliminated, from the
    # cold start) to reach its stagnation (measured: steps of 5e-9 after 14)
    with pytest.warns(RuntimeWarning):
        return solve_split_bottom(
            **STAGNATING,
            options=SolverOptions(
                max_iter=30, raise_on_failure=False, strategy=Strategy(roundoff_ulps=0.0)
            ),
        )


def test_the_floor_is_the_effect_of_one_ulp(floored):
    sol = floored
    disc = sol.disc
    sysm = System(disc)
    u, s = sol.result.u, sol.result.s
    q = forms.quad_state(disc, u, s)
    R = sysm.residual(u, s, q)
    eps = np.finfo(float).eps
    # the solver's floor of the momentum block: with a tiny rtol the scale is F / rtol
    tiny_rtol = 1e-30
    rel = sysm.rel_residuals(u, s, R, q, tiny_rtol, 1.0)
    Fu = tiny_rtol * np.linalg.norm(R[: sysm.nu]) / rel[0]
    # the residual's change when every unknown (Dirichlet values included) moves by +-1 ulp
    rng = np.random.default_rng(0)
    changes = []
    for _ in range(4):
        up = u * (1.0 + eps * rng.choice([-1.0, 1.0], u.size))
        sp_ = s * (1.0 + eps * rng.choice([-1.0, 1.0], s.size))
        Rp = sysm.residual(up, sp_, forms.quad_state(disc, up, sp_))
        changes.append(np.linalg.norm((Rp - R)[: sysm.nu]))
    # a bound to first order (up to the rounding of the evaluation itself) and of its order
    assert max(changes) <= 2.0 * Fu
    assert min(changes) >= 1e-2 * Fu
    # and on this cell it exceeds rtol times the integrands' size: the plain test cannot pass
    Au, _ = forms.residual_scale(disc, u, s, q)
    assert Fu > 1e-6 * np.linalg.norm(Au[sysm.ufree])


def test_the_stagnating_cell_converges_with_the_floor(floored, unfloored):
    assert floored.converged
    # measured: 1 Newton step and 9 quasi-Newton steps through its factorization (4 Newton
    # steps without them), the coarse level 12
    res = floored.result
    assert res.iterations - res.quasi_newton_steps <= 4
    assert res.iterations <= 12
    # it was the floor that passed the residual test, at the last step only
    last = floored.result.history[-1]
    assert last["rel_residual"][0] > 1e-6 and max(last["rel_residual_floored"]) <= 1e-6
    assert all("rel_residual_floored" not in r for r in floored.result.history[:-1])
    assert not unfloored.converged
    last = unfloored.result.history[-1]
    # stagnation, not a far iterate: the steps are far below step_tol, the momentum
    # residual sits above rtol
    assert last["step_max"] < 1e-8  # step_tol is 1e-7
    assert last["rel_residual"][0] > 1e-6
    # the same answer: the floor decides the test, it does not move the iterate. Each
    # iterate is within its last correction of the discrete solution (the corrections
    # contract below 1/2): the floored one's a quasi-Newton step (measured 1.6e-8), the
    # stagnating one's 5e-9
    bound = floored.result.history[-1]["step_max"] + unfloored.result.history[-1]["step_max"]
    assert bound < 1e-7
    assert np.max(np.abs(floored.omega - unfloored.omega)) < bound
    assert floored.omega_p == pytest.approx(unfloored.omega_p, abs=1e-10)


def test_the_floor_does_not_bind_on_a_paper_cell():
    kw = dict(H=20e-3, d=2.2e-3, h=1.1e-3)
    a = solve_split_bottom(**kw)
    b = solve_split_bottom(**kw, options=SolverOptions(strategy=Strategy(roundoff_ulps=0.0)))
    assert a.iterations == b.iterations
    assert np.array_equal(a.omega, b.omega) and np.array_equal(a.s, b.s)
    assert [r["rel_residual"] for r in a.result.history] == [
        r["rel_residual"] for r in b.result.history
    ]
    assert all("rel_residual_floored" not in r for r in a.result.history)


@pytest.mark.parametrize("bad", [-1.0, float("nan")])
def test_roundoff_ulps_is_validated(bad):
    with pytest.raises(ValueError, match="roundoff_ulps"):
        SolverOptions(strategy=Strategy(roundoff_ulps=bad))
