"""The globalization of the nonlinear solve (issue 10): the ratio-cap continuation and the
counts of linear solves.

* The cap is pointwise (:func:`granular_fluidity.rheology.source_over_g` with ``ratio_cap``):
  its derivatives against central differences, its limits (exact for ``ratio_cap=None``,
  O(rho/K) close for rho << K, bounded by K), and no effect on dynamic2014.
* The continuation changes the path, not the answer: a deep cell (pnas2013, R_i = 0, the
  regime where the plain damped Newton crawls) solved with and without it gives the same
  omega_p, R_c-free fields and torque to the Newton tolerance, in fewer steps.
* The counts of factorizations and Krylov solves agree with what the history says happened.
"""

from __future__ import annotations

import numpy as np
import pytest

from conftest import FULL
from granular_fluidity import SolverOptions, solve_split_bottom
from granular_fluidity import rheology
from granular_fluidity.materials import GLASS_BEADS as MAT

warnings_ok = pytest.mark.filterwarnings("ignore::granular_fluidity.api.ShallowLayerWarning")


def _points(seed, n=400):
    rng = np.random.default_rng(seed)
    mu = MAT.mu_s + rng.uniform(-0.2, 0.3, n)
    # g from far below to above g_loc, so that the cap is active at some points and not others
    g = np.exp(rng.uniform(np.log(1e-12), np.log(1e2), n))
    P = rng.uniform(5.0, 2000.0, n)
    return g, mu, P, 1.2e-3


@pytest.mark.parametrize("cap", [1.0, 100.0, 1e6])
def test_capped_source_derivatives_match_central_differences(cap):
    g, mu, P, d = _points(3)
    s = np.log(g)
    f, df_ds, df_dmu = rheology.source_over_g("pnas2013", g, mu, P, MAT, d, ratio_cap=cap)

    def fs(sv):
        return rheology.source_over_g("pnas2013", np.exp(sv), mu, P, MAT, d, ratio_cap=cap)[0]

    def fm(m):
        return rheology.source_over_g("pnas2013", g, m, P, MAT, d, ratio_cap=cap)[0]

    # the capped ratio is smooth in s; away from the kink at mu_s (the central difference
    # straddles it within 1e-6) the source is smooth in mu as well
    es, em = 1e-6, 1e-7
    away = np.abs(mu - MAT.mu_s) > 10 * em
    fd_s = (fs(s + es) - fs(s - es)) / (2 * es)
    fd_mu = (fm(mu + em) - fm(mu - em)) / (2 * em)
    np.testing.assert_allclose(df_ds, fd_s, rtol=1e-6, atol=1e-9 * np.max(np.abs(fd_s)))
    np.testing.assert_allclose(df_dmu[away], fd_mu[away], rtol=1e-5,
                               atol=1e-8 * np.max(np.abs(fd_mu[away])))


def test_cap_limits():
    g, mu, P, d = _points(4)
    exact = rheology.source_over_g("pnas2013", g, mu, P, MAT, d)
    none = rheology.source_over_g("pnas2013", g, mu, P, MAT, d, ratio_cap=None)
    for a, b in zip(exact, none):
        np.testing.assert_array_equal(a, b)
    x = np.abs(mu - MAT.mu_s)
    rho = rheology.g_loc(mu, P, MAT, d) / g
    for K in (10.0, 1e3):
        f = rheology.source_over_g("pnas2013", g, mu, P, MAT, d, ratio_cap=K)[0]
        # bounded: f = |x| (1 - rho_K) with 0 <= rho_K < K
        assert np.all(f <= x * (1 + 1e-15)) and np.all(f > x * (1.0 - K))
        # close to the exact source where rho << K: |f - f_exact| = |x| rho^2 / (K + rho),
        # i.e. relative to the ratio term |x| rho, a fraction rho / (K + rho)
        err = np.abs(f - exact[0])
        np.testing.assert_allclose(err, x * rho * rho / (K + rho), rtol=1e-9,
                                   atol=1e-14 * np.max(x * rho))
    # the residual scale follows the capped ratio
    mag = rheology.source_over_g_magnitude("pnas2013", g, mu, P, MAT, d, ratio_cap=10.0)
    assert np.all(mag <= x * 11.0 * (1 + 1e-15))


def test_cap_has_no_effect_on_dynamic2014():
    g, mu, P, d = _points(5)
    a = rheology.source_over_g("dynamic2014", g, mu, P, MAT, d)
    b = rheology.source_over_g("dynamic2014", g, mu, P, MAT, d, ratio_cap=3.0)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)


def test_ratio_caps_are_checked():
    with pytest.raises(ValueError, match=r"ratio_caps\[1\]"):
        SolverOptions(ratio_caps=(100.0, -1.0))
    with pytest.raises(TypeError, match="ratio_caps"):
        SolverOptions(ratio_caps=5.0)
    with pytest.raises(ValueError, match="stage_tol"):
        SolverOptions(stage_tol=0.0)
    assert SolverOptions(ratio_caps=[10, 1e3]).ratio_caps == (10.0, 1000.0)


# ------------------------------------------------------------------ whole solves
#: The deep cell of Fig. 3 (R_s = 95 mm, H = 48 mm, R_i = 0, d = 1.2 mm): a closed dome, the
#: regime in which the plain damped Newton crawls (136 steps at h = d from Picard).
DEEP = dict(H=48e-3, d=1.2e-3, Ri=0.0, Rs=95e-3)
H_DEEP = 0.5 * 1.2e-3 if FULL else 1.2e-3


@pytest.fixture(scope="module")
def deep_pair():
    """The deep cell solved with the default continuation and without it (today's path)."""
    new = solve_split_bottom(**DEEP, h=H_DEEP, options=SolverOptions(coarse_levels=0))
    old = solve_split_bottom(**DEEP, h=H_DEEP,
                             options=SolverOptions(coarse_levels=0, ratio_caps=(), max_iter=400))
    return new, old


@pytest.mark.slow
def test_continuation_gives_the_same_answer_in_fewer_steps(deep_pair):
    new, old = deep_pair
    assert new.converged and old.converged
    # the same discrete solution: the Newton test stops at corrections below 1e-7 in omega
    # and ln g, so two converged solves agree to about that (here the last step was a full
    # Newton step, which leaves an error of the order of its square)
    assert abs(new.omega_p - old.omega_p) <= 1e-7
    assert np.max(np.abs(new.omega - old.omega)) <= 1e-7
    assert np.max(np.abs(new.s - old.s)) <= 1e-6 * max(1.0, np.max(np.abs(old.s)))
    assert new.torque("rotating") == pytest.approx(old.torque("rotating"), rel=1e-6)
    # fewer steps. Measured at h = d: 34 (20 capped + 14 exact) against 136, at h = d/2 32
    # against 136 on the coarse level and 17 against 159 on the fine one. Issue 10's target
    # of at most 30 steps on a level is not met yet on this cell; the bound here is the
    # measured count with a margin of about 15%, and a factor 3 on the plain path
    assert new.iterations <= 40
    assert 3 * new.iterations < old.iterations
    stages = new.result.continuation
    assert [st["ratio_cap"] for st in stages] == [100.0]
    assert stages[0]["iterations"] < new.iterations
    assert old.result.continuation == []


def _picard_factorizations(res) -> int:
    """LUs of the Picard start: per sweep one momentum solve and one per fluidity Newton step
    that built a Jacobian, then the last momentum solve."""
    ph = res.picard_history
    for p in ph:
        assert p["factorizations"] <= p["fluidity_iterations"]
    return sum(p["factorizations"] for p in ph) + len(ph) + (1 if ph else 0)


@pytest.mark.parametrize("form", ["pnas2013", "dynamic2014"])
def test_factorization_counts_follow_the_history(form):
    sol = solve_split_bottom(H=10e-3, d=1.2e-3, h=1.2e-3, form=form,
                             options=SolverOptions(coarse_levels=0, linear_solver="direct"))
    res = sol.result
    newton = sum(1 for r in res.history if not r.get("simplified_correction"))
    assert res.linear_counts.factorizations == newton + _picard_factorizations(res)
    assert res.linear_counts.krylov_solves == 0 and res.linear_counts.amg_setups == 0
    assert res.factorizations == res.linear_counts.factorizations
    d = sol.to_dict()
    assert d["linear_counts"]["factorizations"] == res.factorizations
    assert d["damped_steps"] == sum(1 for r in res.history if r["lambda"] < 1.0)
    assert d["continuation"] == res.continuation


def test_krylov_counts_follow_the_history():
    sol = solve_split_bottom(H=10e-3, d=1.2e-3, h=1.2e-3,
                             options=SolverOptions(coarse_levels=0, linear_solver="amg"))
    res = sol.result
    c = res.linear_counts
    newton_krylov = sum(len(r.get("krylov_iterations", [])) for r in res.history)
    # the coupled steps' Krylov solves are in the history; the Picard start adds its own
    assert c.krylov_solves >= newton_krylov > 0
    assert c.krylov_iterations >= res.krylov_iterations > 0
    assert c.amg_setups >= sum(1 for r in res.history if not r.get("simplified_correction"))
    # an LU only where a Krylov solve or an AMG setup failed: the Newton steps' fallbacks,
    # plus any in the Picard start (not in the history), at most one per AMG-solved matrix
    assert res.linear_fallbacks <= c.factorizations <= c.amg_setups


def test_nested_counts_add_up():
    sol = solve_split_bottom(H=10e-3, d=1.2e-3, h=0.6e-3,
                             options=SolverOptions(linear_solver="direct"))
    res = sol.result
    assert len(res.levels) == 1
    lv = res.levels[0]
    fine = sum(1 for r in res.history if not r.get("simplified_correction"))
    # the fine level starts from the coarse solution: no Picard sweeps there
    assert res.picard_history == []
    assert res.factorizations == lv["factorizations"] + fine
    assert lv["factorizations"] > lv["iterations"]  # the coarse level's Picard start
