"""One implicit time step of the flow in time (:class:`TimeStepProblem`): the coupled problem of
:class:`~granular_fluidity.solve.problem.CoupledProblem` with the mass terms of the backward
differentiation formulas (BDF) added to its residual and Jacobian, run by the same
:func:`~granular_fluidity.solve.problem.run_newton`.

The equations in time (docs/model.md, "Flows in time"), in the package's unknowns ``u`` (the
normalized velocity) and ``s = ln g``::

    R_u[phi] + int  phi_p rho_s w_m (du/dt) phi        = 0
    R_s[psi] + int  t0 w_f (ds/dt) psi                 = 0

with ``R_u``, ``R_s``, ``w_m`` and ``w_f`` the steady residuals and weights of
:mod:`granular_fluidity.fem.forms` and ``phi_p`` the packing fraction. The steady momentum
residual is ``-int r^2 (div sigma)_theta phi dr dz`` in an annular cell (``w_m = Omega r^3``,
``v_theta = Omega r u``), so the inertia ``phi_p rho_s dv_theta/dt`` of the theta-momentum
balance enters with ``r^2 * Omega r = w_m``; in a planar cell ``R_u = -int (div sigma) phi``,
``v = V u`` and ``w_m = V``: the same weight. The fluidity residual is the fluidity equation
tested with ``psi / g`` and weighted by ``w_f``, and ``t0 (dg/dt) / g = t0 ds/dt``.

The mass matrices are constant (they depend on the mesh, the material and ``t0`` only):
``M_u = int phi_p rho_s w_m phi_j phi_i`` on all nodes (its columns at the Dirichlet nodes carry
the time derivative of a prescribed boundary rate) and ``M_s = int t0 w_f psi_j psi_i``. A step
of size ``h`` from ``t_n`` approximates the derivatives by the variable-step BDF2 formula
(:func:`bdf_coefficients`): ``dx/dt(t_n+1) ~ (a0 x_n+1 + a1 x_n + a2 x_n-1) / h``, so that the
step's Jacobian is the steady Jacobian plus ``(a0 / h) M`` on the free unknowns.

A step's fluidity equation is solved to the accuracy its error test asks, as implicit
integrators solve theirs (Hairer & Wanner, *Solving Ordinary Differential Equations II*,
sect. IV.8; DASSL and IDA alike): the Newton iteration of a step has converged when its
correction is at most :data:`STEP_NEWTON_FRACTION` times the smaller of the error test's
tolerances in every unknown (max norm) and the momentum block passes the steady solve's
residual test. The fluidity block's residual test does not apply to a step: it only adds
iterations that move ln g by far less than the step's own error. The momentum block keeps
it, because the torques are the reactions of the momentum residual: in a rigid zone, where
the viscosity ``P / g`` is decades above the band's, a velocity correction far below
``u_tol`` still moves the stress, and a torque, by percents.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..fem import forms
from ..fem.assembly import csr_on_pattern
from ..fem.forms import Discretization
from ..numerics.linear import AMGReuse, LinearCounts, LinearSolver
from .options import SolverOptions
from .problem import CoupledProblem, WithSchur
from .stages import EXACT
from .system import System

__all__ = [
    "STEP_NEWTON_FRACTION",
    "MassMatrices",
    "TimeStepProblem",
    "bdf_coefficients",
    "mass_matrices",
]

#: The Newton iteration of a time step has converged when its correction is at most this
#: fraction of ``min(u_tol, s_tol)`` in every unknown (the error test's tolerances).
STEP_NEWTON_FRACTION = 0.1


@dataclass(frozen=True)
class MassMatrices:
    """The constant mass matrices of the flow in time on one discretization.

    Attributes
    ----------
    uu : scipy.sparse.csr_matrix
        ``int phi rho_s w_m phi_j phi_i`` on all nodes (N x N; kg m per radian in an annular
        cell, kg/m^2 s^-1 m^3 in a planar one: the momentum residual's units times s).
    ss : scipy.sparse.csr_matrix
        ``int t0 w_f psi_j psi_i`` (N x N).
    coupled : ndarray
        The data of ``[[uu[free, free], 0], [0, ss]]`` on the pattern of the coupled Jacobian
        of the free unknowns (:func:`~granular_fluidity.fem.forms.coupled_jacobian`), so that a
        step's Jacobian adds it to its data.
    uu_abs, ss_abs : scipy.sparse.csr_matrix
        ``|uu|`` and ``|ss|`` entrywise (the residual test's scale of the mass terms).
    """

    uu: sp.csr_matrix
    ss: sp.csr_matrix
    coupled: np.ndarray
    uu_abs: sp.csr_matrix
    ss_abs: sp.csr_matrix


def mass_matrices(disc: Discretization, free: np.ndarray) -> MassMatrices:
    """The mass matrices of ``disc`` (material, weights and ``t0`` from it), with the coupled
    part on the free velocity nodes ``free`` (strictly increasing)."""
    mat = disc.material
    asmb = disc.assembly
    uu_terms = [(mat.phi * mat.rho_s * disc.w_m, 0, 0)]
    ss_terms = [(mat.t0 * disc.w_f, 0, 0)]
    pat = asmb.coupled_pattern(free)
    buf = np.zeros(pat.nnz + 1)  # the last slot receives the dropped entries
    buf[pat.maps["uu"]] = asmb.matrix_data(uu_terms)
    buf[pat.maps["ss"]] = asmb.matrix_data(ss_terms)
    uu, ss = asmb.matrix(uu_terms), asmb.matrix(ss_terms)
    return MassMatrices(uu, ss, buf[: pat.nnz], abs(uu), abs(ss))


def bdf_coefficients(h: float, h_prev: float | None) -> tuple[float, float, float]:
    """``(a0, a1, a2)`` of the BDF derivative ``(a0 x_n+1 + a1 x_n + a2 x_n-1) / h`` at
    ``t_n+1 = t_n + h``: backward Euler ``(1, -1, 0)`` when ``h_prev`` is None, else the
    variable-step BDF2 formula with ``w = h / h_prev`` (``h_prev = t_n - t_n-1``):
    ``a0 = (1 + 2w) / (1 + w)``, ``a1 = -(1 + w)``, ``a2 = w^2 / (1 + w)``. Both are exact
    for linear functions of time, BDF2 for quadratics too."""
    if h_prev is None:
        return 1.0, -1.0, 0.0
    w = h / h_prev
    return (1.0 + 2.0 * w) / (1.0 + w), -(1.0 + w), w * w / (1.0 + w)


class TimeStepProblem(CoupledProblem):
    """The implicit step from ``t_n`` to ``t_n + h`` as a problem of the damped Newton
    iteration on the free unknowns ``x = [u_free, s]`` at ``t_n + h``.

    Parameters
    ----------
    sysm : System
        The free unknowns of the discretization.
    u_base : ndarray
        The nodal velocity whose Dirichlet values are those at ``t_n + h``.
    opt : SolverOptions
        The Newton iteration's options (its test and limits) and strategy.
    counts, cache
        The run's linear-solver counts and AMG hierarchies.
    mass : MassMatrices
        From :func:`mass_matrices` on ``sysm``'s free nodes.
    h : float
        The step, s, > 0.
    coefficients : (float, float, float)
        ``(a0, a1, a2)`` from :func:`bdf_coefficients`.
    past : list of (ndarray, ndarray)
        The nodal ``(u, s)`` at ``t_n`` and, for BDF2, at ``t_n-1``.
    step_tol : float or None
        The Newton iteration's convergence test: a correction of at most this in every
        unknown (max norm) and the momentum block's residual test (see the module
        docstring); None: the steady solve's test (the correction test of ``opt`` and the
        residual test of both blocks).
    """

    def __init__(
        self,
        sysm: System,
        u_base: np.ndarray,
        opt: SolverOptions,
        counts: LinearCounts,
        cache: AMGReuse,
        mass: MassMatrices,
        h: float,
        coefficients: tuple[float, float, float],
        past: list[tuple[np.ndarray, np.ndarray]],
        step_tol: float | None = None,
    ) -> None:
        super().__init__(sysm, u_base, opt, EXACT, counts, cache, eliminate=False)
        # the residual test's scales and round-off floors, once a step (see :meth:`check`)
        self._norms: tuple[float, float] | None = None
        self._floors: tuple[float, float] | None = None
        #: whether the fluidity block's residual test applies (see ``step_tol``)
        self.fluidity_residual = step_tol is None
        if step_tol is not None:
            self.step_tol = step_tol
        self.all_residuals = False  # a step's records are not kept: only its test reads them
        self.solver: LinearSolver | None = None
        #: the nodal (u, s) at which the Jacobian of :attr:`solver` was evaluated
        self.factored: tuple[np.ndarray, np.ndarray] | None = None
        self._jacobian_at: np.ndarray | None = None
        self.mass = mass
        a0, *rest = coefficients
        self.c = a0 / h
        # the part of the BDF derivatives that the past states give
        self.known_u = sum(a * p[0] for a, p in zip(rest, past)) / h
        self.known_s = sum(a * p[1] for a, p in zip(rest, past)) / h

    def rates(self, u: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The BDF derivatives ``(du/dt, ds/dt)`` (1/s, all nodes) at the nodal (u, s)."""
        return self.c * u + self.known_u, self.c * s + self.known_s

    def _mass_terms(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        u, s = self.sysm.split(self.u_base, x)
        du, ds = self.rates(u, s)
        return u, s, np.concatenate([(self.mass.uu @ du)[self.sysm.ufree], self.mass.ss @ ds])

    def evaluate(self, x: np.ndarray) -> tuple[np.ndarray, forms.QuadState]:
        """The steady residual plus the mass terms, and the quadrature state."""
        R, q = super().evaluate(x)
        return R + self._mass_terms(x)[2], q

    def jacobian(self, x: np.ndarray, q: forms.QuadState) -> WithSchur:
        """The steady Jacobian plus ``(a0 / h) M``; the approximate Schur block, for AMG,
        plus ``(a0 / h) M_s``."""
        J, S = super().jacobian(x, q)
        self._jacobian_at = x
        data = J.data + self.c * self.mass.coupled
        J = csr_on_pattern(data, J.indices, J.indptr, J.shape[0])
        if S is not None:
            S = (S + self.c * self.mass.ss).tocsr()
        return J, S

    def prepare(self, JS: WithSchur) -> LinearSolver:
        """The linear solver of a Jacobian from :meth:`jacobian`, kept as :attr:`solver` (the
        latest one: the integrator's filtered error estimate and later steps reuse it), with
        the point of that Jacobian as :attr:`factored`."""
        solver = super().prepare(JS)
        self.solver = solver
        if self._jacobian_at is not None:
            self.factored = self.sysm.split(self.u_base, self._jacobian_at)
        return solver

    def _scale(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The size of the mass terms, ``|M| |dx/dt|`` per node, for the residual test."""
        u, s = self.sysm.split(self.u_base, x)
        du, ds = self.rates(u, s)
        return self.mass.uu_abs @ np.abs(du), self.mass.ss_abs @ np.abs(ds)

    def check(self, x: np.ndarray, R: np.ndarray, q: forms.QuadState) -> tuple[float, ...]:
        """The relative residuals, measured against the steady terms and the mass terms: of
        both blocks, or of the momentum block alone (see ``step_tol``). With ``step_tol``
        the terms' magnitudes (and, in :meth:`floored`, the round-off floor) are evaluated
        once a step, at the first iterate the test sees: they are scales, which the step's
        corrections, within its error tolerance, move by far less than themselves, and
        evaluating them costs an assembly (the floor: the Jacobian's, which a step through a
        kept matrix does not build)."""
        return self._relative(x, R, q, 0.0)

    def floored(self, x: np.ndarray, R: np.ndarray, q: forms.QuadState) -> tuple[float, ...]:
        """As :meth:`check`, against the round-off floor of the steady terms as well."""
        return self._relative(x, R, q, self.opt.strategy.roundoff_ulps)

    def _relative(
        self, x: np.ndarray, R: np.ndarray, q: forms.QuadState, ulps: float
    ) -> tuple[float, ...]:
        u, s = self.sysm.split(self.u_base, x)
        sysm = self.sysm
        if self.fluidity_residual:  # the steady solve's test, evaluated where it is asked
            return sysm.rel_residuals(u, s, R, q, self.rtol, ulps, extra=self._scale(x))
        if self._norms is None:
            self._norms = sysm.term_norms(u, s, q, self._scale(x))
        if ulps > 0.0 and self._floors is None:
            self._floors = sysm.roundoff_floors(u, s, q, ulps)
        rel = sysm.rel_residuals(
            u, s, R, q, self.rtol, ulps, floors=self._floors, norms=self._norms
        )
        return rel[:1]
