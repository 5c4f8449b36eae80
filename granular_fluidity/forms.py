"""The scikit-fem weak forms of the coupled (u, s) problem.

Unknowns (nodal, same scalar basis):

* ``u`` -- the normalized velocity: ``omega = v_theta / (Omega r)`` in an annular cell, or
  ``v_x / V`` in a planar column. The equivalent shear rate is ``gamma_dot = c |grad u|`` with
  the *speed* ``c = Omega r`` (annular) or ``V`` (planar), in m/s.
* ``s = ln(g / (1 s^-1))`` -- the log of the granular fluidity g (1/s).

Momentum (theta- or x-momentum, inertia neglected), with viscosity ``eta = P / g_e``::

    R_u[phi] = int  eta * w_m * grad u . grad phi                         = 0

where ``w_m = Omega r^3`` (annular, per radian, in the r-z plane) or ``V`` (planar).

Fluidity, the paper's ``A^2 d^2 lap g = F(g, mu, P)`` tested with ``psi / g`` so that its rows
stay well scaled however small g gets (``lap g / g = lap s + |grad s|^2``)::

    R_s[psi] = int  w_f * [ A^2 d^2 (grad s . grad psi - |grad s|^2 psi) + (F/g) psi ]  = 0

with ``w_f = r`` (annular) or ``1`` (planar). The zero-flux condition ``n . grad g = 0`` is the
natural one: it needs no term.

Guards (named parameters of :class:`Guards`, documented there):

* ``g_e = g + g_floor``: the viscosity and the stress ratio ``mu = gamma_dot / g_e`` see a
  fluidity no smaller than the floor, so rigid zones creep at a rate ~ g_floor and their stress
  ratio stays resolvable above round-off;
* ``|grad u|`` is evaluated as ``sqrt(|grad u|^2 + grad_eps^2)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.sparse as sp
from skfem import Basis, BilinearForm, LinearForm, asm
from skfem.helpers import dot, grad

from .materials import Material
from .rheology import source_over_g, source_over_g_magnitude

__all__ = ["Discretization", "QuadState", "quad_state", "residual", "jacobian", "residual_scale"]


@dataclass
class Discretization:
    """Everything the nonlinear solver needs to know about one flow problem.

    Attributes hold quadrature-point arrays of shape ``(nelems, nqp)``:
    ``P`` (pressure, Pa; ``P_nodal`` the same at the nodes), ``speed`` (c in gamma_dot = c |grad u|, m/s), ``w_m`` (momentum
    weight) and ``w_f`` (fluidity weight). ``dirichlet`` are the indices of the ``u`` degrees
    of freedom with prescribed values ``u_D``; ``s`` has none (zero flux everywhere).
    ``boundaries`` names the rough boundaries: ``name -> (nodes, weights, value)``, a node
    shared by two boundaries having weight 1/2 in each.
    """

    basis: Basis
    P: np.ndarray
    speed: np.ndarray
    w_m: np.ndarray
    w_f: np.ndarray
    dirichlet: np.ndarray
    u_D: np.ndarray
    material: Material
    d: float
    form: str
    P_nodal: np.ndarray
    g_floor: float
    grad_eps: float
    boundaries: dict = None  # name -> (nodes, weights, prescribed u) of each moving boundary

    @property
    def N(self) -> int:
        """Number of nodes (each carries one u and one s unknown)."""
        return self.basis.N

    @cached_property
    def interpolation(self) -> tuple:
        """Sparse operators (values, then one per gradient component) mapping nodal values to
        quadrature points, shape ``(nelems * nqp, N)``; built once per discretization."""
        b = self.basis
        nel, nq = b.nelems, b.X.shape[-1]
        rows = np.arange(nel * nq)
        nloc = b.element_dofs.shape[0]

        def op(get):
            data = np.concatenate([get(b.basis[i][0]).ravel() for i in range(nloc)])
            cols = np.concatenate([np.repeat(b.element_dofs[i], nq) for i in range(nloc)])
            return sp.csr_matrix((data, (np.tile(rows, nloc), cols)), shape=(nel * nq, b.N))

        dim = b.mesh.p.shape[0]
        return (op(lambda f: np.asarray(f)),) + tuple(
            op(lambda f, k=k: np.asarray(f.grad)[k]) for k in range(dim))

    def to_quadrature(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(value, grad)`` of the nodal field ``x`` at the quadrature points."""
        ops = self.interpolation
        shape = self.P.shape
        val = (ops[0] @ x).reshape(shape)
        grad_ = np.stack([(B @ x).reshape(shape) for B in ops[1:]])
        return val, grad_


@dataclass
class QuadState:
    """Quadrature-point quantities of one iterate."""

    gu: np.ndarray
    s: np.ndarray
    gs: np.ndarray
    gnorm: np.ndarray
    g: np.ndarray
    ge: np.ndarray
    eta: np.ndarray
    gamma_dot: np.ndarray
    mu: np.ndarray
    f: np.ndarray
    df_ds: np.ndarray
    df_dmu: np.ndarray


def quad_state(disc: Discretization, u: np.ndarray, s: np.ndarray) -> QuadState:
    """Interpolate the iterate to quadrature points and evaluate the rheology there."""
    gu = disc.to_quadrature(u)[1]
    sv, gs = disc.to_quadrature(s)
    gnorm = np.sqrt(np.sum(gu * gu, axis=0) + disc.grad_eps ** 2)
    with np.errstate(over="ignore", under="ignore"):
        g = np.exp(sv)
    ge = g + disc.g_floor
    eta = disc.P / ge
    gamma_dot = disc.speed * gnorm
    mu = gamma_dot / ge
    f, df_ds, df_dmu = source_over_g(disc.form, g, mu, disc.P, disc.material, disc.d)
    return QuadState(gu, sv, gs, gnorm, g, ge, eta, gamma_dot, mu, f, df_ds, df_dmu)


@LinearForm
def _momentum_residual(v, w):
    return w["c"] * dot(w["gu"], grad(v))


@LinearForm
def _momentum_abs(v, w):
    return np.abs(w["c"] * dot(w["gu"], grad(v)))


@LinearForm
def _fluidity_residual(v, w):
    gs = w["gs"]
    return w["wf"] * (w["a2"] * (dot(gs, grad(v)) - dot(gs, gs) * v) + w["f"] * v)


@LinearForm
def _fluidity_abs(v, w):
    gs = w["gs"]
    return w["wf"] * (w["a2"] * (np.abs(dot(gs, grad(v))) + dot(gs, gs) * np.abs(v))
                      + w["fmag"] * np.abs(v))


@BilinearForm
def _diffusion(u, v, w):
    return w["c"] * dot(grad(u), grad(v))


@BilinearForm
def _grad_test_times_value(u, v, w):
    # trial value times (vector . grad test)
    return u * dot(w["vec"], grad(v))


@BilinearForm
def _value_test_times_grad(u, v, w):
    # (vector . grad trial) times test value
    return dot(w["vec"], grad(u)) * v


@BilinearForm
def _fluidity_ss(u, v, w):
    gs = w["gs"]
    return w["wf"] * (w["a2"] * (dot(grad(u), grad(v)) - 2.0 * dot(gs, grad(u)) * v)
                      + w["c"] * u * v)


def _a2(disc: Discretization) -> float:
    return float(np.square(disc.material.A * disc.d))


def residual(disc: Discretization, u: np.ndarray, s: np.ndarray, q: QuadState | None = None):
    """Assemble the residual vectors ``(R_u, R_s)`` (all nodes, Dirichlet rows included)."""
    q = quad_state(disc, u, s) if q is None else q
    b = disc.basis
    Ru = asm(_momentum_residual, b, gu=q.gu, c=q.eta * disc.w_m)
    Rs = asm(_fluidity_residual, b, gs=q.gs, wf=disc.w_f, a2=_a2(disc), f=q.f)
    return Ru, Rs


def residual_scale(disc: Discretization, u: np.ndarray, s: np.ndarray, q: QuadState | None = None):
    """Magnitude of the terms each residual row balances: ``(|R_u|, |R_s|)`` assembled from
    the absolute values of the integrands. Used for the relative-residual test."""
    q = quad_state(disc, u, s) if q is None else q
    b = disc.basis
    Au = asm(_momentum_abs, b, gu=q.gu, c=q.eta * disc.w_m)
    fmag = source_over_g_magnitude(disc.form, q.g, q.mu, disc.P, disc.material, disc.d)
    As = asm(_fluidity_abs, b, gs=q.gs, wf=disc.w_f, a2=_a2(disc), fmag=fmag)
    return Au, As


def jacobian(disc: Discretization, u: np.ndarray, s: np.ndarray, q: QuadState | None = None,
             blocks: str = "all"):
    """Assemble the exact Jacobian blocks of (R_u, R_s) with respect to (u, s).

    Returns ``(J_uu, J_us, J_su, J_ss)`` as CSR matrices; with ``blocks="uu"`` or ``"ss"`` only
    that diagonal block is assembled (the others are None).
    """
    q = quad_state(disc, u, s) if q is None else q
    b = disc.basis
    Juu = Jus = Jsu = Jss = None
    if blocks in ("all", "uu"):
        Juu = asm(_diffusion, b, c=q.eta * disc.w_m)
    if blocks in ("all", "ss"):
        dmu_ds = -q.mu * q.g / q.ge
        Jss = asm(_fluidity_ss, b, gs=q.gs, wf=disc.w_f, a2=_a2(disc),
                  c=q.df_ds + q.df_dmu * dmu_ds)
    if blocks == "all":
        gu = q.gu
        deta_ds = -disc.P * q.g / (q.ge * q.ge)
        Jus = asm(_grad_test_times_value, b, vec=(deta_ds * disc.w_m) * gu)
        # d mu / d grad u = speed * grad u / (|grad u| g_e)
        # (a subgradient, 0, where the gradient vanishes exactly and grad_eps = 0)
        den = q.gnorm * q.ge
        fac = np.divide(disc.speed, den, out=np.zeros_like(den), where=den > 0)
        dmu_dgu = fac * gu
        Jsu = asm(_value_test_times_grad, b, vec=(disc.w_f * q.df_dmu) * dmu_dgu)
    return Juu, Jus, Jsu, Jss
