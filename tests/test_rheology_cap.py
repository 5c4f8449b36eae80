"""The ratio cap of the pnas2013 source (the solver's continuation, see
:mod:`granular_fluidity.model.rheology`), pointwise: its derivatives against central differences,
its limits (exact for ``ratio_cap=None``, |f - f_exact| = |x| rho^2 / (K + rho) exactly,
bounded by K, finite where g underflows to 0), its residual scale, and no effect on
dynamic2014."""

from __future__ import annotations

import numpy as np
import pytest

from granular_fluidity import SolverOptions
from granular_fluidity.model import rheology
from granular_fluidity.model.materials import GLASS_BEADS as MAT
from granular_fluidity.solve.strategy import Strategy


def _points(seed, n=400):
    rng = np.random.default_rng(seed)
    mu = MAT.mu_s + rng.uniform(-0.2, 0.3, n)
    # g from far below to above g_loc, so that the cap is active at some points and not others
    g = np.exp(rng.uniform(np.log(1e-12), np.log(1e2), n))
    P = rng.uniform(5.0, 2000.0, n)
    return g, mu, P, 1.2e-3


@pytest.mark.parametrize("cap", [2.0, 100.0, 1e6])
def test_capped_source_derivatives_match_central_differences(cap):
    g, mu, P, d = _points(3)
    s = np.log(g)
    _f, df_ds, df_dmu = rheology.source_over_g("pnas2013", g, mu, P, MAT, d, ratio_cap=cap)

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
    np.testing.assert_allclose(
        df_dmu[away], fd_mu[away], rtol=1e-5, atol=1e-8 * np.max(np.abs(fd_mu[away]))
    )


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
        np.testing.assert_allclose(
            err, x * rho * rho / (K + rho), rtol=1e-9, atol=1e-14 * np.max(x * rho)
        )
    # the residual scale follows the capped ratio
    mag = rheology.source_over_g_magnitude("pnas2013", g, mu, P, MAT, d, ratio_cap=10.0)
    assert np.all(mag <= x * 11.0 * (1 + 1e-15))


def test_ratio_cap_change_is_the_relative_change_of_the_ratio():
    """``ratio_cap_change = 1 - rho_K / rho = rho / (K + rho)``: against the capped ratio of
    the source (its ratio term is |x| rho_K), with hand values, 0 at or below mu_s and 1
    where g underflows."""
    g, mu, P, d = _points(6)
    K = 100.0
    change = rheology.ratio_cap_change(g, mu, P, MAT, d, K)
    rho = rheology.g_loc(mu, P, MAT, d) / g
    above = mu > MAT.mu_s
    # from the source: f = |x| (1 - rho_K), so rho_K = 1 - f / |x|
    f = rheology.source_over_g("pnas2013", g, mu, P, MAT, d, ratio_cap=K)[0]
    rho_K = 1.0 - f[above] / np.abs(mu[above] - MAT.mu_s)
    np.testing.assert_allclose(change[above], 1.0 - rho_K / rho[above], rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(change[~above], 0.0)
    assert np.all((change >= 0.0) & (change < 1.0))
    # hand values: g = g_loc / rho at a point above mu_s
    mu1, P1 = np.full(3, MAT.mu_s + 0.1), np.full(3, 100.0)
    gl = rheology.g_loc(mu1, P1, MAT, d)
    hand = rheology.ratio_cap_change(gl / np.array([1.0, 100.0, 900.0]), mu1, P1, MAT, d, K)
    np.testing.assert_allclose(hand, [1.0 / 101.0, 0.5, 0.9], rtol=1e-12)
    assert rheology.ratio_cap_change(0.0, MAT.mu_s + 0.1, 100.0, MAT, d, K) == 1.0


def test_cap_has_no_effect_on_dynamic2014():
    g, mu, P, d = _points(5)
    a = rheology.source_over_g("dynamic2014", g, mu, P, MAT, d)
    b = rheology.source_over_g("dynamic2014", g, mu, P, MAT, d, ratio_cap=3.0)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)


def test_ratio_caps_are_checked():
    with pytest.raises(ValueError, match=r"ratio_caps\[1\]"):
        SolverOptions(strategy=Strategy(ratio_caps=(100.0, -1.0)))
    with pytest.raises(TypeError, match="ratio_caps"):
        SolverOptions(strategy=Strategy(ratio_caps=5.0))
    with pytest.raises(ValueError, match="stage_tol"):
        SolverOptions(strategy=Strategy(stage_tol=0.0))
    # a cap at or below 1 leaves the capped source without a root above mu_s (rho_K < 1);
    # the caps grow towards the exact problem
    with pytest.raises(ValueError, match=r"ratio_caps\[0\]"):
        SolverOptions(strategy=Strategy(ratio_caps=(1.0,)))
    with pytest.raises(ValueError, match=r"ratio_caps\[1\]"):
        SolverOptions(strategy=Strategy(ratio_caps=(100.0, 10.0)))
    assert Strategy(ratio_caps=[10, 1e3]).ratio_caps == (10.0, 1000.0)


def _small_state():
    """A split-bottom cell on a coarse mesh at a state far from the solution: u linear in r,
    g = 1e-6 1/s everywhere, so that g_loc / g reaches 1e6 and more where mu > mu_s."""
    from granular_fluidity.cells.annular import split_bottom_cell
    from granular_fluidity.fem.discretize import discretize_annular

    disc = discretize_annular(split_bottom_cell(10e-3), MAT, 1.2e-3, h=2.4e-3)
    r = disc.basis.doflocs[0]
    u = (r - r.min()) / (r.max() - r.min())
    u[disc.dirichlet] = disc.u_D
    s = np.full(disc.N, np.log(1e-6))
    return disc, u, s


def test_quad_state_and_residual_scale_follow_the_cap():
    from granular_fluidity.fem import forms

    disc, u, s = _small_state()
    K = 100.0
    q = forms.quad_state(disc, u, s, ratio_cap=K)
    q0 = forms.quad_state(disc, u, s)
    assert q.ratio_cap == K and q0.ratio_cap is None
    rho = rheology.g_loc(q0.mu, disc.P, MAT, disc.d) / q0.g
    assert rho.max() > 1e4 * K  # the cap is active at this state
    # the state's source is the capped pointwise source at its own (g, mu, P)
    f, df_ds, _df_dmu = rheology.source_over_g(
        "pnas2013", q.g, q.mu, disc.P, MAT, disc.d, ratio_cap=K
    )
    np.testing.assert_array_equal(q.f, f)
    np.testing.assert_array_equal(q.df_ds, df_ds)
    assert np.max(np.abs(q.f - q0.f)) > 1e3 * np.max(np.abs(q.f))
    # the residual scale bounds the capped residual row by row and is the capped one: far
    # smaller than the exact problem's where the ratio is capped
    _Ru, Rs = forms.residual(disc, u, s, q)
    Au, As = forms.residual_scale(disc, u, s, q)
    Au0, As0 = forms.residual_scale(disc, u, s, q0)
    assert np.all(np.abs(Rs) <= As * (1 + 1e-12))
    np.testing.assert_array_equal(Au, Au0)  # the momentum rows do not see the cap
    assert np.max(As0 / As) > 1e3


def test_capped_source_is_finite_where_g_underflows():
    mu = np.array([MAT.mu_s + 0.1, MAT.mu_s + 0.1, MAT.mu_s - 0.1])
    g = np.array([0.0, 1e-300, 0.0])
    f, df_ds, df_dmu = rheology.source_over_g("pnas2013", g, mu, 100.0, MAT, 1e-3, ratio_cap=50.0)
    assert np.all(np.isfinite(f)) and np.all(np.isfinite(df_ds)) and np.all(np.isfinite(df_dmu))
    # above mu_s the ratio saturates at K: f = |x| (1 - K); below, g_loc = 0 and f = |x|
    np.testing.assert_allclose(f, [0.1 * (1 - 50.0), 0.1 * (1 - 50.0), 0.1], rtol=1e-12)
    mag = rheology.source_over_g_magnitude("pnas2013", g, mu, 100.0, MAT, 1e-3, ratio_cap=50.0)
    np.testing.assert_allclose(mag, [0.1 * 51.0, 0.1 * 51.0, 0.1], rtol=1e-12)
