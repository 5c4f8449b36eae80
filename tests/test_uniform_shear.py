"""Uniform planar simple shear without gravity: the homogeneous solution of both forms.

With G = 0 the pressure is uniform, momentum makes tau (hence mu) uniform, the velocity is
linear and the fluidity equation reduces to F(g, mu, P) = 0, i.e. g = g_loc(mu). mu then
follows from the imposed shear rate gamma_dot = V / depth alone:
    gamma_dot = mu * (g_loc(mu, P) + g_floor),
solved here with brentq (g_floor = fluidity_floor * sqrt(P / (rho_s d^2)), the documented
guard; it shifts mu by ~1e-9 relative).

The default start, g0 = max(speed) / (2 mu_s L), has mu = 2 mu_s in a uniform column: it must
stay off mu = mu_s exactly, where the xi^2-multiplied pnas2013 equation
|mu - mu_s| (g - g_loc) = 0 holds for every g (a spurious root). The field tests also start
from an explicit off-yield fluidity, so they do not depend on that choice.
"""

import warnings

import numpy as np
import pytest
from scipy.optimize import brentq

from granular_fluidity import GLASS_BEADS, Guards, NonConvergenceWarning, SolverOptions
from granular_fluidity.fem import discretize, forms
from granular_fluidity.model import rheology
from granular_fluidity.numerics import linear
from granular_fluidity.solve import coupled as solver

MAT = GLASS_BEADS
D = 1e-3  # grain diameter, m
DEPTH = 20 * D  # column depth, m
P_TOP = 120.0  # plate pressure, Pa (uniform without gravity)


def _case(mu_target):
    gamma_dot = mu_target * rheology.g_loc(mu_target, P_TOP, MAT, D)
    return float(gamma_dot), float(gamma_dot) * DEPTH


FORM_LIST = ["pnas2013", "dynamic2014"]


def _disc(form, V):
    return discretize.discretize_column(
        DEPTH, MAT, D, h=0.5 * D, V=V, p_top=P_TOP, G=0.0, form=form
    )


def _solve_from_off_yield_start(disc, gamma_dot):
    u0, s0 = solver.initial_guess(disc)
    s0 = np.full_like(s0, np.log(gamma_dot / (2.0 * MAT.mu_s)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NonConvergenceWarning)
        return solver.solve_coupled(disc, SolverOptions(raise_on_failure=False), x0=(u0, s0))


def _mu_exact(gamma_dot):
    g_floor = Guards().fluidity_floor * np.sqrt(P_TOP / (MAT.rho_s * D * D))

    def eq(m):
        return m * (float(rheology.g_loc(m, P_TOP, MAT, D)) + g_floor) - gamma_dot

    return brentq(eq, MAT.mu_s + 1e-12, 5.0, xtol=1e-15, rtol=1e-15)


def _check_homogeneous(disc, u, s, gamma_dot, mu_target):
    z = disc.basis.doflocs[0]
    # linear velocity profile
    np.testing.assert_allclose(u, z / DEPTH, rtol=0, atol=1e-8)

    q = forms.quad_state(disc, u, s)
    mu = np.asarray(q.mu)
    # uniform stress ratio, clearly above yield
    assert np.ptp(mu) <= 1e-8 * np.mean(mu)
    assert np.all(mu > MAT.mu_s + 0.02)

    # g = g_loc(mu) at every quadrature point ...
    g_q = np.exp(np.asarray(disc.basis.interpolate(s)))
    np.testing.assert_allclose(g_q, rheology.g_loc(mu, disc.P, MAT, D), rtol=1e-8)
    # ... and at every node
    np.testing.assert_allclose(
        np.exp(s), rheology.g_loc(float(np.mean(mu)), P_TOP, MAT, D), rtol=1e-8
    )

    # mu from the imposed shear rate, independently of the solver
    mu_exact = _mu_exact(gamma_dot)
    np.testing.assert_allclose(mu, mu_exact, rtol=1e-8)
    # closed form without the floor: mu g_loc = sqrt(P/(rho_s d^2)) (mu - mu_s) / b
    mu_closed = MAT.mu_s + MAT.b * gamma_dot / np.sqrt(P_TOP / (MAT.rho_s * D * D))
    assert mu_exact == pytest.approx(mu_closed, rel=1e-8)
    assert mu_exact == pytest.approx(mu_target, rel=1e-8)


@pytest.mark.parametrize("form", FORM_LIST)
@pytest.mark.parametrize("mu_target", [0.42, 0.6])
def test_uniform_shear_is_homogeneous_local_flow(form, mu_target):
    gamma_dot, V = _case(mu_target)
    disc = _disc(form, V)
    res = _solve_from_off_yield_start(disc, gamma_dot)
    assert res.converged, res.message
    # converged well below the tolerances the checks use: a Newton step from the returned
    # state (which already includes the last correction, so its error is of the order of that
    # correction squared) is below 1e-10
    sysm = solver.System(disc)
    R = sysm.residual(res.u, res.s)
    dx = linear.DirectSolver(sysm.jacobian(res.u, res.s)).solve(-R)
    assert np.max(np.abs(dx)) < 1e-10
    _check_homogeneous(disc, res.u, res.s, gamma_dot, mu_target)


def test_uniform_shear_stress_is_eta_times_rate():
    # the shear stress tau = eta gamma_dot = mu P: check the momentum flux from the reactions
    gamma_dot, V = _case(0.5)
    disc = _disc("pnas2013", V)
    res = _solve_from_off_yield_start(disc, gamma_dot)
    Ru, _ = forms.residual(disc, res.u, res.s)
    # R_u[phi] = int eta V du/dz dphi/dz: at the top node the reaction is tau (force per
    # area, Pa) and at the bottom node -tau
    z = disc.basis.doflocs[0]
    top, bot = int(np.argmax(z)), int(np.argmin(z))
    assert Ru[top] == pytest.approx(0.5 * P_TOP, rel=1e-7)
    assert Ru[bot] == pytest.approx(-0.5 * P_TOP, rel=1e-7)


@pytest.mark.parametrize("form", FORM_LIST)
def test_uniform_shear_default_solve_converges(form):
    gamma_dot, V = _case(0.5)
    disc = _disc(form, V)
    res = solver.solve_coupled(disc)
    assert res.converged
    _check_homogeneous(disc, res.u, res.s, gamma_dot, 0.5)


def test_uniform_shear_default_start_finds_the_local_branch_pnas2013():
    gamma_dot, V = _case(0.5)
    disc = _disc("pnas2013", V)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NonConvergenceWarning)
        res = solver.solve_coupled(disc, SolverOptions(raise_on_failure=False))
    assert res.converged, res.message
    mu = np.asarray(forms.quad_state(disc, res.u, res.s).mu)
    np.testing.assert_allclose(mu, _mu_exact(gamma_dot), rtol=1e-6)


@pytest.mark.parametrize("form", FORM_LIST)
def test_residual_and_scale_at_the_homogeneous_solution_by_hand(form):
    """The homogeneous solution written down directly (no solve): u = z / depth and
    g = g_loc(mu) everywhere, with the plate speed chosen so that the stress ratio is mu:
    gamma_dot = V / depth = mu (g_loc(mu) + g_floor). Then, with P1 elements of lengths h_e:

    * momentum: the shear stress tau = eta gamma_dot = mu P is uniform, so R_u = 0 at interior
      nodes and -tau, +tau at the bottom and top; its scale int |tau phi_i'| dz is tau per
      element touching node i (|phi_i'| = 1/h_e on an element of length h_e): 2 tau inside,
      tau at the ends;
    * fluidity: grad s = 0 and f = F/g = 0, so R_s = 0; the scale is int |terms of f| phi_i
      dz, each of the two terms of f having size |mu - mu_s| at g = g_loc (pnas2013:
      |x| and |x| g_loc/g; dynamic2014: |x| and b sqrt(rho_s d^2/P) mu g_loc = x), so
      2 |mu - mu_s| (h_left + h_right) / 2 at node i.
    """
    mu = 0.5
    disc0 = _disc(form, 1.0)
    gamma_dot = mu * (float(rheology.g_loc(mu, P_TOP, MAT, D)) + disc0.g_floor)
    disc = _disc(form, gamma_dot * DEPTH)
    z = disc.basis.doflocs[0]
    u = z / DEPTH
    s = np.full(disc.N, np.log(float(rheology.g_loc(mu, P_TOP, MAT, D))))
    q = forms.quad_state(disc, u, s)
    np.testing.assert_allclose(q.mu, mu, rtol=1e-12)
    Ru, Rs = forms.residual(disc, u, s)
    Au, As = forms.residual_scale(disc, u, s)
    tau = mu * P_TOP
    order = np.argsort(z)
    zs = z[order]
    h = np.diff(zs)
    touching = np.zeros(disc.N)
    touching[1:] += 1
    touching[:-1] += 1
    half_lengths = np.zeros(disc.N)
    half_lengths[1:] += h / 2
    half_lengths[:-1] += h / 2
    ru_expected = np.zeros(disc.N)
    ru_expected[0], ru_expected[-1] = -tau, tau
    np.testing.assert_allclose(Ru[order], ru_expected, rtol=1e-10, atol=1e-10 * tau)
    np.testing.assert_allclose(Au[order], tau * touching, rtol=1e-10)
    x = abs(mu - MAT.mu_s)
    np.testing.assert_allclose(As[order], 2.0 * x * half_lengths, rtol=1e-10)
    assert np.max(np.abs(Rs)) <= 1e-12 * np.max(As)
