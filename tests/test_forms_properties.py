"""Pointwise identities of the quadrature-point state and the bound the residual scale gives.

The state of :func:`forms.quad_state` is checked against the model's definitions computed
here from skfem's own interpolation: ``g = exp(s)``, ``g_e = g + g_floor``, the regularized
shear rate ``gamma_dot = c sqrt(|grad u|^2 + (grad_eps/d)^2)`` with ``c = Omega r``
(annular) or ``V`` (planar), the viscosity ``eta = P / g_e`` and the stress ratio
``mu = gamma_dot / g_e``, so that ``tau = eta gamma_dot = mu P``.

The residual scale (the assembled absolute values of the integrands) bounds every residual
row by the triangle inequality, ``|R_i| = |int sum_k t_k phi_i| <= int sum_k |t_k| |phi_i|``.
"""

import numpy as np
import pytest

from granular_fluidity import GLASS_BEADS, Guards
from granular_fluidity.cells import annular as geometry
from granular_fluidity.fem import discretize, forms

MAT = GLASS_BEADS
D = 2.2e-3
OMEGA = 0.16  # rad/s, the split-bottom cell's default rate


def _annular(guards, form="pnas2013"):
    cell = geometry.split_bottom_cell(10e-3, Ri=65e-3, Rs=75e-3, Ro=85e-3)
    assert cell.Omega == OMEGA
    return discretize.discretize_annular(cell, MAT, D, h=2.5e-3, form=form, guards=guards)


def _column(guards, form="pnas2013"):
    return discretize.discretize_column(
        20e-3, MAT, D, h=1e-3, V=0.01, p_top=50.0, form=form, guards=guards
    )


def _random_state(disc, seed):
    rng = np.random.default_rng(seed)
    x = disc.basis.doflocs[0]
    u = (x - x.min()) / np.ptp(x) + 0.1 * rng.standard_normal(disc.N)
    s = np.log(2.0) + 0.5 * rng.standard_normal(disc.N)
    return u, s


CASES = {"annular": _annular, "column": _column}
GUARDS = {"default": Guards(), "large": Guards(fluidity_floor=1e-2, grad_eps=1e-2)}


@pytest.mark.parametrize("guards", list(GUARDS))
@pytest.mark.parametrize("case", list(CASES))
def test_quad_state_is_the_models_definitions(case, guards):
    disc = CASES[case](GUARDS[guards])
    u, s = _random_state(disc, seed=1)
    q = forms.quad_state(disc, u, s)
    b = disc.basis
    uq, sq = b.interpolate(u), b.interpolate(s)
    grad_u = np.asarray(uq.grad)
    np.testing.assert_allclose(q.s, np.asarray(sq), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(q.gs, np.asarray(sq.grad), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(q.gu, grad_u, rtol=1e-12, atol=1e-12)
    g = np.exp(np.asarray(sq))
    np.testing.assert_allclose(q.g, g, rtol=1e-12)
    np.testing.assert_allclose(q.ge, g + disc.g_floor, rtol=1e-12)
    # the regularized |grad u|, with (grad_eps / d) from the guard
    eps = GUARDS[guards].grad_eps / D
    gnorm = np.sqrt(np.sum(grad_u**2, axis=0) + eps**2)
    np.testing.assert_allclose(q.gnorm, gnorm, rtol=1e-12)
    # the speed c: Omega r in the annulus, the plate speed V in the column
    x = np.asarray(b.global_coordinates())[0]
    c = OMEGA * x if case == "annular" else 0.01
    np.testing.assert_allclose(q.gamma_dot, c * gnorm, rtol=1e-12)
    np.testing.assert_allclose(q.eta * q.ge, disc.P, rtol=1e-12)
    np.testing.assert_allclose(q.mu * q.ge, q.gamma_dot, rtol=1e-12)
    # the shear stress two ways: tau = eta gamma_dot = mu P
    np.testing.assert_allclose(q.eta * q.gamma_dot, q.mu * disc.P, rtol=1e-12)


@pytest.mark.parametrize("case", list(CASES))
def test_rigid_state_shears_only_at_the_regularization(case):
    """u = 0 everywhere (no motion at all): |grad u| = 0, so the regularized shear rate is
    c grad_eps / d exactly, and 0 (mu = 0) with the default grad_eps = 0."""
    eps = 1e-2
    for grad_eps in (eps, 0.0):
        disc = CASES[case](Guards(grad_eps=grad_eps))
        q = forms.quad_state(disc, np.zeros(disc.N), np.full(disc.N, np.log(0.3)))
        x = np.asarray(disc.basis.global_coordinates())[0]
        c = OMEGA * x if case == "annular" else 0.01
        np.testing.assert_allclose(q.gnorm, grad_eps / D, rtol=1e-14)
        np.testing.assert_allclose(q.gamma_dot, c * grad_eps / D, rtol=1e-14)
        if grad_eps == 0.0:
            assert np.all(q.mu == 0.0)


@pytest.mark.parametrize("form", ["pnas2013", "dynamic2014"])
@pytest.mark.parametrize("guards", list(GUARDS))
@pytest.mark.parametrize("case", list(CASES))
def test_residual_scale_bounds_every_residual_row(case, guards, form):
    disc = CASES[case](GUARDS[guards], form)
    for seed in (0, 1):
        u, s = _random_state(disc, seed)
        Ru, Rs = forms.residual(disc, u, s)
        Au, As = forms.residual_scale(disc, u, s)  # the state computed inside
        assert np.all(Au > 0) and np.all(As > 0)
        assert np.all(np.abs(Ru) <= Au * (1 + 1e-12))
        assert np.all(np.abs(Rs) <= As * (1 + 1e-12))
        # the terms do not cancel in the scale: it is not the residual itself
        assert np.max(np.abs(Rs) / As) < 1.0
        q = forms.quad_state(disc, u, s)
        for with_q, without in zip(forms.residual_scale(disc, u, s, q), (Au, As)):
            np.testing.assert_array_equal(with_q, without)
