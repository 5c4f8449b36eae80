"""Pointwise rheology (Henann & Kamrin 2013, Eqs. 1 and 4) and the two fluidity sources.

Expected values are computed by hand from the paper's formulas (the arithmetic is written out
in the comments), and derivatives are checked against central finite differences.
"""

import math
import warnings

import numpy as np
import pytest

from granular_fluidity import GLASS_BEADS
from granular_fluidity.model import rheology

MAT = GLASS_BEADS
FORMS = ("pnas2013", "dynamic2014")


def test_glass_beads_parameters_are_the_papers():
    assert MAT.mu_s == 0.3819
    assert MAT.b == 0.9377
    assert MAT.rho_s == 2450.0
    assert MAT.A == 0.48
    assert MAT.phi == 0.62


# g_loc = sqrt(P / (rho_s d^2)) (mu - mu_s) / (b mu)
#   P = 100 Pa, d = 1 mm, mu = 0.5:
#     sqrt(100 / (2450 * 1e-6)) = sqrt(40816.3265...) = 202.030508910...
#     (0.5 - 0.3819) / (0.9377 * 0.5) = 0.1181 / 0.46885 = 0.251893...
#     g_loc = 50.8900567395 1/s
#   P = 250 Pa, d = 2 mm, mu = 0.7:
#     sqrt(250 / (2450 * 4e-6)) = sqrt(25510.204...) = 159.719141250...
#     (0.7 - 0.3819) / (0.9377 * 0.7) = 0.3181 / 0.65639 = 0.484620...
#     g_loc = 77.4031579269 1/s
@pytest.mark.parametrize(
    "mu, P, d, expected",
    [
        (0.5, 100.0, 1e-3, 50.8900567395),
        (0.7, 250.0, 2e-3, 77.4031579269),
    ],
)
def test_g_loc_hand_values(mu, P, d, expected):
    assert rheology.g_loc(mu, P, MAT, d) == pytest.approx(expected, rel=1e-10)
    # and the same from the formula written here
    direct = math.sqrt(P / (2450.0 * d * d)) * (mu - 0.3819) / (0.9377 * mu)
    assert rheology.g_loc(mu, P, MAT, d) == pytest.approx(direct, rel=1e-13)


def test_g_loc_vectorized_and_zero_below_yield():
    mu = np.array([0.0, 0.1, 0.3, 0.3819, 0.38, 0.5, 0.7])
    P = np.array([100.0, 100.0, 100.0, 100.0, 100.0, 100.0, 250.0])
    d = 1e-3
    out = rheology.g_loc(mu, P, MAT, d)
    assert out.shape == mu.shape
    assert np.all(out[:5] == 0.0)
    assert out[5] == pytest.approx(50.8900567395, rel=1e-10)
    assert np.all(out[5:] > 0)


def test_g_loc_scaling_with_pressure_and_diameter():
    # g_loc is proportional to sqrt(P) / d at fixed mu
    base = rheology.g_loc(0.5, 100.0, MAT, 1e-3)
    assert rheology.g_loc(0.5, 400.0, MAT, 1e-3) == pytest.approx(2.0 * base, rel=1e-13)
    assert rheology.g_loc(0.5, 100.0, MAT, 2e-3) == pytest.approx(0.5 * base, rel=1e-13)


# xi = A d / sqrt|mu - mu_s|
#   mu = 0.5, d = 1 mm: 0.48e-3 / sqrt(0.1181) = 0.48e-3 / 0.343656805 = 1.39674230875e-3 m
#   mu = 0.7, d = 2 mm: 0.96e-3 / sqrt(0.3181) = 0.96e-3 / 0.564003546 = 1.70211695770e-3 m
#   mu = 0.3, d = 2 mm: 0.96e-3 / sqrt(0.0819) = 0.96e-3 / 0.286181760 = 3.35451147751e-3 m
@pytest.mark.parametrize(
    "mu, d, expected",
    [
        (0.5, 1e-3, 1.39674230875e-3),
        (0.7, 2e-3, 1.70211695770e-3),
        (0.3, 2e-3, 3.35451147751e-3),
    ],
)
def test_xi_hand_values(mu, d, expected):
    assert rheology.xi(mu, MAT, d) == pytest.approx(expected, rel=1e-10)


def test_xi_diverges_at_yield():
    assert np.isinf(rheology.xi(MAT.mu_s, MAT, 1e-3))


def test_inertial_number_hand_value():
    # I = gamma_dot d sqrt(rho_s / P): 3 1/s * 1e-3 m * sqrt(2450 / 100) = 3e-3 * 4.9497474683
    assert rheology.inertial_number(3.0, 100.0, MAT, 1e-3) == pytest.approx(
        0.0148492424049, rel=1e-10
    )


def test_local_law_is_mu_of_I():
    # On the local branch gamma_dot = mu g_loc, and Eq. 1 says mu = mu_s + b I.
    mu = np.array([0.4, 0.5, 0.6, 0.8])
    P, d = 137.0, 1.3e-3
    gd = mu * rheology.g_loc(mu, P, MAT, d)
    I = rheology.inertial_number(gd, P, MAT, d)
    np.testing.assert_allclose(MAT.mu_s + MAT.b * I, mu, rtol=1e-13)


def _random_points(rng, n=200):
    """Random (g, mu, P, d) with mu at least 0.02 away from mu_s."""
    mu = rng.uniform(0.05, 0.9, 4 * n)
    mu = mu[np.abs(mu - MAT.mu_s) > 0.02][:n]
    g = np.exp(rng.uniform(np.log(1e-3), np.log(1e3), n))
    P = rng.uniform(5.0, 2000.0, n)
    d = float(rng.uniform(0.3e-3, 3e-3))
    return g, mu, P, d


@pytest.mark.parametrize("form", FORMS)
def test_source_derivatives_match_central_differences(form):
    rng = np.random.default_rng(1234)
    g, mu, P, d = _random_points(rng)
    _F, dF_dg, dF_dmu = rheology.source(form, g, mu, P, MAT, d)
    # F is a polynomial of degree <= 2 in g, so the central difference has no truncation
    # error; the step is scaled with g + g_loc to keep round-off small where g << g_loc
    eg = 1e-5 * (g + rheology.g_loc(mu, P, MAT, d))
    Fp = rheology.source(form, g + eg, mu, P, MAT, d)[0]
    Fm = rheology.source(form, g - eg, mu, P, MAT, d)[0]
    fd_g = (Fp - Fm) / (2 * eg)
    em = 1e-6
    Fp = rheology.source(form, g, mu + em, P, MAT, d)[0]
    Fm = rheology.source(form, g, mu - em, P, MAT, d)[0]
    fd_mu = (Fp - Fm) / (2 * em)
    # scale: the magnitude of the terms the derivative is made of
    np.testing.assert_allclose(dF_dg, fd_g, rtol=1e-6, atol=1e-8 * np.max(np.abs(fd_g)))
    np.testing.assert_allclose(dF_dmu, fd_mu, rtol=1e-6, atol=1e-8 * np.max(np.abs(fd_mu)))
    # the derivatives are not trivially zero
    assert np.all(np.abs(dF_dg) > 0)


@pytest.mark.parametrize("form", FORMS)
def test_source_over_g_is_source_divided_by_g(form):
    rng = np.random.default_rng(99)
    g, mu, P, d = _random_points(rng)
    F = rheology.source(form, g, mu, P, MAT, d)[0]
    f = rheology.source_over_g(form, g, mu, P, MAT, d)[0]
    np.testing.assert_allclose(f, F / g, rtol=1e-12, atol=1e-14 * np.max(np.abs(F / g)))


@pytest.mark.parametrize("form", FORMS)
def test_source_over_g_derivatives_match_central_differences(form):
    rng = np.random.default_rng(7)
    g, mu, P, d = _random_points(rng)
    s = np.log(g)
    _f, df_ds, df_dmu = rheology.source_over_g(form, g, mu, P, MAT, d)
    es = 1e-6

    def fs(sv):
        return rheology.source_over_g(form, np.exp(sv), mu, P, MAT, d)[0]

    fd_s = (fs(s + es) - fs(s - es)) / (2 * es)
    em = 1e-6
    fd_mu = (
        rheology.source_over_g(form, g, mu + em, P, MAT, d)[0]
        - rheology.source_over_g(form, g, mu - em, P, MAT, d)[0]
    ) / (2 * em)
    np.testing.assert_allclose(df_ds, fd_s, rtol=1e-6, atol=1e-8 * np.max(np.abs(fd_s)))
    np.testing.assert_allclose(df_dmu, fd_mu, rtol=1e-6, atol=1e-8 * np.max(np.abs(fd_mu)))
    # df/ds = g d(F/g)/dg, independently from the dF/dg of `source`
    F, dF_dg, _ = rheology.source(form, g, mu, P, MAT, d)
    np.testing.assert_allclose(df_ds, dF_dg - F / g, rtol=1e-9, atol=1e-12 * np.max(np.abs(df_ds)))


def test_source_unknown_form_raises():
    with pytest.raises(ValueError, match="form"):
        rheology.source("nope", 1.0, 0.5, 100.0, MAT, 1e-3)
    with pytest.raises(ValueError, match="form"):
        rheology.source_over_g("nope", 1.0, 0.5, 100.0, MAT, 1e-3)


@pytest.mark.parametrize("form", FORMS)
def test_homogeneous_solution_is_local_fluidity(form):
    mu = np.linspace(0.39, 1.2, 50)
    P = np.linspace(3.0, 3000.0, 50)
    d = 1.2e-3
    gl = rheology.g_loc(mu, P, MAT, d)
    assert np.all(gl > 0)
    F = rheology.source(form, gl, mu, P, MAT, d)[0]
    # compare with the size of either term of F, |mu - mu_s| g_loc
    scale = np.abs(mu - MAT.mu_s) * gl
    assert np.all(np.abs(F) <= 1e-13 * scale)
    f = rheology.source_over_g(form, gl, mu, P, MAT, d)[0]
    assert np.all(np.abs(f) <= 1e-13 * np.abs(mu - MAT.mu_s))


@pytest.mark.parametrize("form", FORMS)
def test_source_sign_drives_g_towards_local(form):
    # A^2 d^2 lap g = F: with no gradients, F > 0 where g > g_loc (g must decrease in a
    # relaxation picture) and F < 0 where 0 < g < g_loc, for mu > mu_s.
    mu, P, d = 0.55, 200.0, 1e-3
    gl = float(rheology.g_loc(mu, P, MAT, d))
    assert rheology.source(form, 1.5 * gl, mu, P, MAT, d)[0] > 0
    assert rheology.source(form, 0.5 * gl, mu, P, MAT, d)[0] < 0
    # below yield the only homogeneous solution is g = 0: F > 0 for every g > 0
    assert rheology.source(form, 3.0, 0.2, P, MAT, d)[0] > 0


def test_g_loc_vanishes_as_sqrt_P_at_the_free_surface():
    # g_loc = sqrt(P / (rho_s d^2)) (mu - mu_s) / (b mu) is proportional to sqrt(P) all the way
    # down to P = 0. The free surface is where P is smallest: the default surcharge puts
    # p_top = 0.01 phi rho_s G d = 0.01 * 0.62 * 2450 * 9.81 * 0.35e-3 = 0.052 Pa on top of
    # the finest grains, so pressures well below 1 Pa are evaluated.
    mu, d = 0.5, 0.35e-3
    P = np.array([1e-6, 1e-3, 0.052, 0.5, 1.0, 30.0, 1e4])
    by_hand = np.sqrt(P / (2450.0 * d * d)) * (mu - 0.3819) / (0.9377 * mu)
    np.testing.assert_allclose(rheology.g_loc(mu, P, MAT, d), by_hand, rtol=1e-13)
    # and so is its mu-derivative, sqrt(P / (rho_s d^2)) mu_s / (b mu^2)
    np.testing.assert_allclose(
        rheology.dg_loc_dmu(mu, P, MAT, d),
        np.sqrt(P / (2450.0 * d * d)) * 0.3819 / (0.9377 * mu * mu),
        rtol=1e-13,
    )
    # the limit P -> 0 itself: no rate, no local flow
    assert rheology.g_loc(mu, 0.0, MAT, d) == 0.0
    assert rheology.dg_loc_dmu(mu, 0.0, MAT, d) == 0.0


def test_limits_are_exact_and_quiet():
    """The limiting values at the edges of the physical range, computed without a
    floating-point warning (made errors here):

    * no shear at all (mu = 0, a rigid zone with grad_eps = 0): g_loc = 0 and dg_loc/dmu = 0,
      also at the free surface with P = 0 (the ratios inside are 0/0 and mu_s/0 there);
    * at yield (mu = mu_s) the cooperativity length xi = A d / sqrt|mu - mu_s| is infinite;
    * at P = 0 the inertial number I = gamma_dot d sqrt(rho_s / P) is infinite for any flow;
    * the divided source at mu = 0, where g_loc = 0: f = |0 - mu_s| (1 - 0) = mu_s for
      pnas2013, and f = -(0 - mu_s) + k * 0 * g = mu_s for dynamic2014; df/ds = g df/dg = 0
      for pnas2013 (f does not depend on g when g_loc = 0) and k mu g = 0 for dynamic2014;
      df/dmu = sign(-mu_s) (1 - 0) - mu_s * 0 = -1 for pnas2013 and -1 + k g for
      dynamic2014, with k = b sqrt(rho_s d^2 / P).
    """
    d = 1e-3
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for P in (0.0, 100.0):
            assert rheology.g_loc(0.0, P, MAT, d) == 0.0
            assert rheology.g_loc(np.zeros(3), P, MAT, d).tolist() == [0.0, 0.0, 0.0]
            assert rheology.dg_loc_dmu(0.0, P, MAT, d) == 0.0
        assert np.isinf(rheology.xi(MAT.mu_s, MAT, d))
        assert np.isinf(rheology.xi(np.array([MAT.mu_s]), MAT, d)[0])
        assert np.isinf(rheology.inertial_number(2.0, 0.0, MAT, d))
        P, g = 100.0, 3.0
        k = 0.9377 * math.sqrt(2450.0 * d * d / P)
        f, df_ds, df_dmu = rheology.source_over_g("pnas2013", g, 0.0, P, MAT, d)
        assert (f, df_ds, df_dmu) == pytest.approx((0.3819, 0.0, -1.0), rel=1e-15, abs=1e-300)
        f, df_ds, df_dmu = rheology.source_over_g("dynamic2014", g, 0.0, P, MAT, d)
        assert (f, df_ds, df_dmu) == pytest.approx(
            (0.3819, 0.0, -1.0 + k * g), rel=1e-13, abs=1e-300
        )


def _term_sizes_by_hand(form, g, mu, P, d):
    """|terms| of f = F/g from the model's formulas (not from the package):
    pnas2013 f = |mu - mu_s| - |mu - mu_s| g_loc / g with
    g_loc = sqrt(P/(rho_s d^2)) (mu - mu_s)/(b mu) above yield (0 below);
    dynamic2014 f = -(mu - mu_s) + b sqrt(rho_s d^2 / P) mu g."""
    x = mu - 0.3819
    if form == "pnas2013":
        gl = np.where(x > 0, np.sqrt(P / (2450.0 * d * d)) * x / (0.9377 * mu), 0.0)
        return np.abs(x) + np.abs(x) * gl / g
    return np.abs(x) + 0.9377 * np.sqrt(2450.0 * d * d / P) * mu * g


@pytest.mark.parametrize("form", FORMS)
def test_source_magnitude_is_the_size_of_the_terms(form):
    # the scale of the relative residual test: the sum of the absolute values of the terms
    # f is made of, so it bounds |f| (triangle inequality) and is attained when the terms
    # have one sign
    rng = np.random.default_rng(5)
    g, mu, P, d = _random_points(rng)
    mag = rheology.source_over_g_magnitude(form, g, mu, P, MAT, d)
    np.testing.assert_allclose(mag, _term_sizes_by_hand(form, g, mu, P, d), rtol=1e-13)
    f = rheology.source_over_g(form, g, mu, P, MAT, d)[0]
    assert np.all(np.abs(f) <= mag * (1 + 1e-14))
    # at the homogeneous solution g = g_loc the two terms cancel (f = 0) but each has size
    # |mu - mu_s| (pnas2013: |x| and |x| g_loc/g_loc; dynamic2014: |x| and
    # b sqrt(rho_s d^2/P) mu g_loc = x): the scale is 2 |mu - mu_s|, not 0
    above = mu > MAT.mu_s
    gl = rheology.g_loc(mu[above], P[above], MAT, d)
    np.testing.assert_allclose(
        rheology.source_over_g_magnitude(form, gl, mu[above], P[above], MAT, d),
        2.0 * (mu[above] - MAT.mu_s),
        rtol=1e-12,
    )
    # below yield pnas2013 has g_loc = 0: only |mu - mu_s| remains, whatever g
    if form == "pnas2013":
        below = ~above
        np.testing.assert_allclose(mag[below], np.abs(mu[below] - MAT.mu_s), rtol=1e-15)


def test_source_magnitude_unknown_form_raises():
    with pytest.raises(ValueError, match="form"):
        rheology.source_over_g_magnitude("nope", 1.0, 0.5, 100.0, MAT, 1e-3)
