"""The scikit-fem weak forms of the coupled (u, s) problem.

Unknowns (nodal, same scalar basis):

* ``u`` -- the normalized velocity: ``omega = v_theta / (Omega r)`` in an annular cell, or
  ``v_x / V`` in a planar column. The equivalent shear rate is ``gamma_dot = c |grad u|`` with
  the *speed* ``c = Omega r`` (annular) or ``V`` (planar), in m/s.
* ``s = ln(g / (1 s^-1))`` -- the log of the granular fluidity g (1/s).

Momentum (theta- or x-momentum, inertia neglected), with viscosity ``eta = P / g_e``::

    R_u[phi] = int  eta * w_m * grad u . grad phi                         = 0

where ``w_m = Omega r^3`` (annular, per radian, in the r-z plane) or ``V`` (planar). A body
force ``f`` along the flow (N/m^3; gravity along an incline, ``phi rho_s G sin(theta)``)
adds a constant load, weighted as the stress (``w_m / c``: ``r^2`` annular, 1 planar), and so
does a traction ``t`` along the flow on a boundary (Pa; the drag of the surcharge guard on a
free surface)::

    R_u[phi] = int  eta * w_m * grad u . grad phi  -  int  (w_m / c) * f * phi
               - int_boundary  (w_m / c) * t * phi ds                                 = 0

They are zero unless a discretization sets ``body_force`` (at the quadrature points) and
``traction_load`` (the nodal boundary integral); they do not depend on the unknowns, so the
Jacobian has no term for them. The boundaries where u is not prescribed and no traction is
given are traction-free (natural).

Fluidity, the paper's ``A^2 d^2 lap g = F(g, mu, P)`` tested with ``psi / g`` so that its rows
stay well scaled however small g gets (``lap g / g = lap s + |grad s|^2``)::

    R_s[psi] = int  w_f * [ A^2 d^2 (grad s . grad psi - |grad s|^2 psi) + (F/g) psi ]  = 0

with ``w_f = r`` (annular) or ``1`` (planar). The zero-flux condition ``n . grad g = 0`` is the
natural one: it needs no term. A Robin condition ``n . grad g = -g / l`` on a boundary (the
fluidity, extrapolated linearly, vanishes a distance ``l`` beyond it; ``l -> 0`` is g = 0
there, which ln g cannot hold) adds the boundary term
``- int A^2 d^2 (n . grad g / g) psi w_f ds = + int w_f A^2 d^2 psi / l ds``: constant in s, a
nodal load (``fluidity_load``) with no Jacobian term.

Guards (named parameters of :class:`Guards`, documented there):

* ``g_e = g + g_floor``: the viscosity and the stress ratio ``mu = gamma_dot / g_e`` see a
  fluidity no smaller than the floor, so rigid zones creep at a rate ~ g_floor and their stress
  ratio stays resolvable above round-off;
* ``|grad u|`` is evaluated as ``sqrt(|grad u|^2 + grad_eps^2)``.

Assembly: the Newton loop assembles these integrands, written as lists of terms
(``_jacobian_terms``) and loads, with the engine of
:mod:`granular_fluidity.fem.assembly` on patterns cached per :class:`Discretization`
(``Discretization.assembly``), and the reduced coupled Jacobian by :func:`coupled_jacobian`;
:func:`schur_fluidity_block`, from the same terms, is the AMG preconditioner's fluidity block.
They agree to round-off with ``skfem.asm`` of the same integrands written as scikit-fem forms
(the reference forms of ``tests/_reference_forms.py``, checked in tests/test_assembly.py).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from functools import cached_property
from typing import Literal

import numpy as np
import scipy.sparse as sp
from skfem import Basis

from .._validate import check_choice
from ..model.materials import Material
from ..model.rheology import source_over_g, source_over_g_magnitude
from .assembly import Assembly, csr_on_pattern

__all__ = [
    "Discretization",
    "QuadState",
    "quad_state",
    "residual",
    "body_load",
    "jacobian",
    "DIAGONAL_BLOCKS",
    "diagonal_block",
    "residual_scale",
    "coupled_jacobian",
    "SCHUR_MU_WEIGHT",
    "schur_fluidity_block",
    "shear_rate",
    "rigid_limit_system",
]


@dataclass
class Discretization:
    """Everything the nonlinear solver needs to know about one flow problem.

    Attributes hold quadrature-point arrays of shape ``(nelems, nqp)``:
    ``P`` (pressure, Pa; ``P_nodal`` the same at the nodes), ``speed`` (c in ``gamma_dot =
    c |grad u|``, m/s), ``w_m`` (momentum weight) and ``w_f`` (fluidity weight). ``dirichlet``
    are the indices of the ``u`` degrees of freedom with prescribed values ``u_D``; ``s`` has
    none (zero flux everywhere). ``split_width`` (m) is the width over which the rate jumps
    at the junctions of rough boundaries are spread (``Guards.split_width * d``;
    :func:`~granular_fluidity.fem.discretize.dirichlet_values`), so that the prescribed
    values can be recomputed from other boundary rates.
    ``boundaries`` names the rough boundaries: ``name -> (nodes, weights, value)``, a node
    shared by two boundaries having weight 1/2 in each.
    ``body_force`` (quadrature points, N/m^3, or None) is a force per unit volume along the
    flow, ``traction_load`` (nodal, or None) the boundary integral of a traction along the
    flow, and ``fluidity_load`` (nodal, or None) the constant load of a Robin condition on
    the fluidity (see the module docstring); all are None but for flows down slopes.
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
    split_width: float = 0.0
    # name -> (nodes, weights, prescribed u) of each moving boundary
    boundaries: dict = field(default_factory=dict)
    body_force: np.ndarray | None = None
    traction_load: np.ndarray | None = None
    fluidity_load: np.ndarray | None = None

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

        def op(get: Callable[..., np.ndarray]) -> sp.csr_matrix:
            data = np.concatenate([get(b.basis[i][0]).ravel() for i in range(nloc)])
            cols = np.concatenate([np.repeat(b.element_dofs[i], nq) for i in range(nloc)])
            return sp.csr_matrix((data, (np.tile(rows, nloc), cols)), shape=(nel * nq, b.N))

        dim = b.mesh.p.shape[0]
        return (
            op(lambda f: np.asarray(f)),
            *(op(lambda f, k=k: np.asarray(f.grad)[k]) for k in range(dim)),
        )

    @cached_property
    def assembly(self) -> Assembly:
        """Element tables and the sparsity pattern used to assemble the residual scale and the
        Jacobian without ``skfem.asm``; built once per discretization."""
        return Assembly(self.basis)

    def to_quadrature(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(value, grad)`` of the nodal field ``x`` at the quadrature points: from the
        reference tables on affine meshes (all meshes of this package), else with the sparse
        :attr:`interpolation` operators."""
        if self.assembly.affine:
            return self.assembly.interpolate(x)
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
    ratio_cap: float | None = None


def _grad_norm(disc: Discretization, gu: np.ndarray) -> np.ndarray:
    """``|grad u|`` at the quadrature points, rounded by ``grad_eps``."""
    return np.sqrt(np.sum(gu * gu, axis=0) + disc.grad_eps**2)


def shear_rate(disc: Discretization, u: np.ndarray) -> np.ndarray:
    """``gamma_dot = c |grad u|`` (1/s) of the nodal velocity ``u`` at the quadrature
    points."""
    return disc.speed * _grad_norm(disc, disc.to_quadrature(u)[1])


def quad_state(
    disc: Discretization, u: np.ndarray, s: np.ndarray, ratio_cap: float | None = None
) -> QuadState:
    """Interpolate the iterate to quadrature points and evaluate the rheology there.

    ``ratio_cap`` evaluates the pnas2013 source with the saturated ratio g_loc/g of
    :func:`granular_fluidity.model.rheology.source_over_g` (the solver's continuation; None, the
    default, is the exact source). The residual, its scale and the Jacobian assembled from
    the state all follow it."""
    gu = disc.to_quadrature(u)[1]
    sv, gs = disc.to_quadrature(s)
    gnorm = _grad_norm(disc, gu)
    with np.errstate(over="ignore", under="ignore"):
        g = np.exp(sv)
    ge = g + disc.g_floor
    eta = disc.P / ge
    gamma_dot = disc.speed * gnorm
    mu = gamma_dot / ge
    f, df_ds, df_dmu = source_over_g(
        disc.form, g, mu, disc.P, disc.material, disc.d, ratio_cap=ratio_cap
    )
    return QuadState(gu, sv, gs, gnorm, g, ge, eta, gamma_dot, mu, f, df_ds, df_dmu, ratio_cap)


def diffusion_coefficient(disc: Discretization) -> float:
    """``A^2 d^2`` (m^2), the coefficient of the fluidity equation's diffusion term."""
    return float(np.square(disc.material.A * disc.d))


def residual(
    disc: Discretization, u: np.ndarray, s: np.ndarray, q: QuadState | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Assemble the residual vectors ``(R_u, R_s)`` (all nodes, Dirichlet rows included)."""
    q = quad_state(disc, u, s) if q is None else q
    dx = disc.basis.dx
    a2 = diffusion_coefficient(disc)
    cdx = q.eta * disc.w_m * dx
    wdx = disc.w_f * dx
    cv_s = wdx * (q.f - a2 * np.sum(q.gs * q.gs, axis=0))
    if disc.assembly.affine:
        asmb = disc.assembly
        Ru, Rs = asmb.load(None, cdx * q.gu), asmb.load(cv_s, (a2 * wdx) * q.gs)
    else:
        ops = disc.interpolation  # transposes: quadrature-point loads -> nodal residuals
        Ru = np.add.reduce([B.T @ (cdx * gk).ravel() for B, gk in zip(ops[1:], q.gu)])
        Rs = ops[0].T @ cv_s.ravel()
        Rs += sum(B.T @ (a2 * wdx * gk).ravel() for B, gk in zip(ops[1:], q.gs))
    if disc.body_force is not None or disc.traction_load is not None:
        Ru = Ru - body_load(disc)
    if disc.fluidity_load is not None:
        Rs = Rs + disc.fluidity_load
    return Ru, Rs


def body_load(disc: Discretization) -> np.ndarray:
    """The nodal load of the body force and the traction on the momentum residual,
    ``int (w_m / c) f phi_i + int_boundary (w_m / c) t phi_i ds`` (zeros without them)."""
    load = np.zeros(disc.N)
    if disc.body_force is not None:
        load += disc.assembly.value_load(disc.body_force * disc.w_m / disc.speed)
    if disc.traction_load is not None:
        load += disc.traction_load
    return load


def residual_scale(
    disc: Discretization, u: np.ndarray, s: np.ndarray, q: QuadState | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Magnitude of the terms each residual row balances: ``(|R_u|, |R_s|)`` assembled from
    the absolute values of the integrands. Used for the relative-residual test."""
    q = quad_state(disc, u, s) if q is None else q
    asmb = disc.assembly
    a2 = diffusion_coefficient(disc)
    Au = asmb.abs_grad_load((q.eta * disc.w_m) * q.gu)
    fmag = source_over_g_magnitude(
        disc.form, q.g, q.mu, disc.P, disc.material, disc.d, ratio_cap=q.ratio_cap
    )
    As = asmb.abs_grad_load(q.gs, outer=disc.w_f * a2)
    As += asmb.value_load(disc.w_f * (a2 * np.sum(q.gs * q.gs, axis=0) + fmag), absolute=True)
    if disc.body_force is not None:
        Au = Au + asmb.value_load(np.abs(disc.body_force * disc.w_m / disc.speed), absolute=True)
    if disc.traction_load is not None:
        Au = Au + np.abs(disc.traction_load)
    if disc.fluidity_load is not None:
        As = As + np.abs(disc.fluidity_load)
    return Au, As


def _jacobian_terms(
    disc: Discretization, q: QuadState, blocks: str, mu_weight: float = 1.0
) -> Iterator[tuple[str, list[tuple[np.ndarray, int, int]]]]:
    """The Jacobian blocks as lists of terms ``(coef, a, b)`` (see :meth:`Assembly.
    element_matrices`), yielded one block at a time so that only its coefficients are alive.
    ``mu_weight`` multiplies the ``ss`` block's term through mu (1: the Jacobian; see
    :func:`schur_fluidity_block`)."""
    dim = q.gu.shape[0]
    grads = range(1, dim + 1)
    a2 = diffusion_coefficient(disc)
    if blocks in ("all", "uu"):
        c = q.eta * disc.w_m
        yield "uu", [(c, k, k) for k in grads]
    if blocks == "all":
        # d R_u / d s: (d eta / d s) w_m grad u . grad phi_i, times the trial value
        deta_ds = -disc.P * q.g / (q.ge * q.ge)
        vec = (deta_ds * disc.w_m) * q.gu
        yield "us", [(vec[k - 1], 0, k) for k in grads]
        # d mu / d grad u = speed * grad u / (|grad u| g_e)
        # (a subgradient, 0, where the gradient vanishes exactly and grad_eps = 0)
        den = q.gnorm * q.ge
        fac = np.divide(disc.speed, den, out=np.zeros_like(den), where=den > 0)
        vec = (disc.w_f * q.df_dmu * fac) * q.gu
        yield "su", [(vec[k - 1], k, 0) for k in grads]
    if blocks in ("all", "ss"):
        dmu_ds = -q.mu * q.g / q.ge
        wa = disc.w_f * a2
        yield (
            "ss",
            (
                [(wa, k, k) for k in grads]
                + [(-2.0 * wa * q.gs[k - 1], k, 0) for k in grads]
                + [(disc.w_f * (q.df_ds + mu_weight * q.df_dmu * dmu_ds), 0, 0)]
            ),
        )


def rigid_limit_system(disc: Discretization, g_l: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray]:
    """Matrix and load of the fluidity equation in its rigid limit, for g itself (linear)::

        int  w_f * [ A^2 d^2 grad g . grad psi + mu_s g psi ]  =  int  w_f * mu_s g_l psi

    that is ``A^2 d^2 lap g = mu_s (g - g_l)`` with zero flux: the paper's equation with
    ``|mu - mu_s|`` frozen at ``mu_s`` (its value where mu -> 0, so ``xi = A d / sqrt(mu_s)``)
    and ``g_l`` (1/s, at the quadrature points) in place of ``g_loc``. The mass term is
    lumped (row sums ``int w_f psi_i``) where every row sum is positive (linear and bilinear
    elements: the matrix is then an M-matrix on the package's meshes, and g > 0 wherever
    g_l >= 0 is not zero everywhere), else consistent (quadratic elements, whose vertex
    functions integrate to zero). A uniform ``g_l`` gives ``g = g_l`` exactly either way."""
    asmb = disc.assembly
    dim = disc.basis.mesh.p.shape[0]
    mu_s = disc.material.mu_s
    K = asmb.matrix([(disc.w_f * diffusion_coefficient(disc), k, k) for k in range(1, dim + 1)])
    rows = asmb.value_load(disc.w_f)
    if np.all(rows > 0):
        A = (K + sp.diags(mu_s * rows)).tocsr()
    else:
        A = (K + asmb.matrix([(disc.w_f * mu_s, 0, 0)])).tocsr()
    return A, asmb.value_load(disc.w_f * mu_s * g_l)


def jacobian(
    disc: Discretization, u: np.ndarray, s: np.ndarray, q: QuadState | None = None
) -> tuple[sp.csr_matrix, sp.csr_matrix, sp.csr_matrix, sp.csr_matrix]:
    """Assemble the exact Jacobian blocks of (R_u, R_s) with respect to (u, s).

    Returns ``(J_uu, J_us, J_su, J_ss)`` as CSR matrices; :func:`diagonal_block` assembles
    one diagonal block alone. All blocks share one cached, read-only pattern (every pair of
    nodes of an element, sorted, explicit zeros kept).
    """
    q = quad_state(disc, u, s) if q is None else q
    asmb = disc.assembly
    out = {name: asmb.matrix(terms) for name, terms in _jacobian_terms(disc, q, "all")}
    return out["uu"], out["us"], out["su"], out["ss"]


#: The diagonal blocks that :func:`diagonal_block` assembles.
DIAGONAL_BLOCKS = ("uu", "ss")


def diagonal_block(
    disc: Discretization,
    u: np.ndarray,
    s: np.ndarray,
    q: QuadState | None = None,
    *,
    block: Literal["uu", "ss"],
) -> sp.csr_matrix:
    """The diagonal Jacobian block ``J_uu`` (momentum at fixed g) or ``J_ss`` (fluidity at
    fixed u) alone, as :func:`jacobian` assembles it. Any other ``block`` is a ValueError
    (:class:`~granular_fluidity.InputError`) naming it."""
    check_choice("block", block, DIAGONAL_BLOCKS)
    q = quad_state(disc, u, s) if q is None else q
    ((_, terms),) = _jacobian_terms(disc, q, block)
    return disc.assembly.matrix(terms)


def coupled_jacobian(disc: Discretization, q: QuadState, free: np.ndarray) -> sp.csr_matrix:
    """The Jacobian of ``[R_u[free], R_s]`` with respect to ``[u[free], s]``: the matrix
    ``[[J_uu, J_us], [J_su, J_ss]]`` with the u rows and columns of the nodes not in ``free``
    (Dirichlet nodes) dropped, as CSR with sorted indices.

    ``free`` are strictly increasing node indices. Each block is assembled on the block pattern
    and its data scattered into the coupled pattern (cached per ``free``): O(nnz), no ``bmat``
    or fancy indexing. The pattern arrays are shared and read-only.
    """
    asmb = disc.assembly
    pat = asmb.coupled_pattern(free)
    buf = np.empty(pat.nnz + 1)  # the last slot receives the dropped entries
    for name, terms in _jacobian_terms(disc, q, "all"):
        buf[pat.maps[name]] = asmb.matrix_data(terms)
    return csr_on_pattern(buf[: pat.nnz], pat.indices, pat.indptr, pat.n)


#: The fraction of J_ss's term through mu that :func:`schur_fluidity_block` keeps.
SCHUR_MU_WEIGHT = 0.5


def schur_fluidity_block(disc: Discretization, q: QuadState) -> sp.csr_matrix:
    """An approximation of the coupled Jacobian's Schur complement
    ``S = J_ss - J_su J_uu^-1 J_us``, for the fluidity block of the AMG preconditioner: ``J_ss``
    with its term through the stress ratio, ``w_f (d(F/g)/d mu) (d mu/d s) psi phi``, weighted
    by :data:`SCHUR_MU_WEIGHT` (1/2); a sparse matrix on the pattern of ``J_ss``.

    Why 1/2. ``J_ss`` holds the velocity fixed, so a change ``delta s`` changes
    ``mu = gamma_dot / g_e`` by ``-mu (g/g_e) delta s``. In ``S`` the velocity moves too,
    keeping the stress divergence-free: the stress change is the divergence-free part of
    ``-delta s * tau`` (``g/g_e`` aside). For a Fourier mode ``delta s ~ exp(i k . x)``
    (coefficients frozen) that part removes the component of ``tau`` along ``k``, so the term
    through mu keeps the factor ``sin^2`` of the angle between ``k`` and ``grad u``: 1 for a
    mode constant along ``grad u`` (``J_ss`` is exact for it), 0 for a mode varying along
    ``grad u`` only (the fixed-stress limit: a shear layer's profile across the band). That
    factor is nonlocal; 1/2 is its mean over directions. It shapes only the preconditioner
    (the Krylov stopping test is unchanged). Measured on the Jacobians of the d = 0.35 mm,
    H = 35 mm cell with their Newton right-hand sides, it needs 0-18% fewer GMRES iterations
    than ``J_ss`` (about 12% in all); on the coarse exact-stage ones, weights 0.25-0.75 need
    about the same as 1/2 and the fixed-stress limit (weight 0) up to 3 times as many. Over
    the 25-case table: 2 220 Krylov iterations against 2 463 (benchmarks/README.md)."""
    _, terms = next(_jacobian_terms(disc, q, "ss", mu_weight=SCHUR_MU_WEIGHT))
    return disc.assembly.matrix(terms)
