"""Flow down a rough incline: the infinite inclined layer, 1-D through its depth, and the
stopping height of the rest state.

A layer of thickness ``H`` lies on a plane inclined at ``theta`` (radians) to the horizontal;
``z`` is the height above the base, measured normal to it, and the velocity ``v(z)`` points
down the slope. The layer's own weight sets the stresses: the normal stress is the pressure
``P = phi rho_s G cos(theta) (H - z) + p_top`` and the shear stress
``tau = phi rho_s G sin(theta) (H - z)``, so the stress ratio is ``mu = tan(theta)`` at every
depth (``p_top``, the surcharge guard, makes it ``tau / P`` slightly smaller within a few
hundredths of a grain of the surface; the model's equations are evaluated with
``mu = tan(theta)`` everywhere, as the layer's stress ratio). Since mu is known, the fluidity
equation ``A^2 d^2 g'' = F(g, mu, P)`` is decoupled from the velocity: it is solved alone,
and the velocity follows from ``dv/dz = gamma_dot = mu g`` with no slip at the base. With a
uniform stress ratio a local rheology has no length scale; only the nonlocal term makes the
thickness matter.

Boundary conditions of the fluidity: zero flux ``g' = 0`` at the free surface, and at the base
either ``g = 0`` (``base="dirichlet"``, the default) or ``g' = 0`` (``base="zero_flux"``).

Both fluidity forms are solved. The linear stability of the rest state ``g = 0`` of the
dynamic2014 form gives the stopping height :func:`h_stop`; :func:`rest_state_growth_rate` is
the growth rate of its least stable mode. All inputs and outputs are SI (m, s, Pa, radians).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
from skfem import Basis, BilinearForm, ElementLineP1, LinearForm, asm
from skfem.models.poisson import laplace, mass

from .._validate import (
    MAX_NODES,
    InputError,
    check_choice,
    check_column_h,
    check_instance,
    check_int,
    check_positive,
    check_range,
)
from ..fem.mesh import column_mesh
from ..model.guards import Guards
from ..model.materials import GLASS_BEADS, GRAVITY, Material
from ..model.rheology import FORMS, g_loc, inertial_number, source
from ..numerics.linear import DirectSolver
from ..numerics.newton import SolverError, nmt_newton
from ..results.solution import to_jsonable
from ..solve.result import OptimizeVocabulary
from .arguments import resolve_guards

__all__ = [
    "INCLINE_BASES",
    "INCLINE_H_OVER_D",
    "HSTOP_ELEMENTS",
    "InclineResult",
    "check_theta",
    "layer_h",
    "layer_params",
    "solve_incline",
    "rest_state_growth_rate",
    "h_stop",
]

#: The fluidity conditions at the rough base: ``"dirichlet"`` (g = 0) and ``"zero_flux"``
#: (g' = 0). The free surface always has zero flux.
INCLINE_BASES: tuple[str, ...] = ("dirichlet", "zero_flux")

#: Default element size of :func:`solve_incline` in grain diameters. The cooperativity length
#: ``xi = A d / sqrt(tan(theta) - mu_s)`` is at least 0.8 d for glass beads below 45 degrees;
#: at d/40 the linear elements resolve it to about 1e-5 in the surface velocity
#: (tests/test_incline.py compares with an independent solve).
INCLINE_H_OVER_D: float = 1.0 / 40.0

#: Elements through the layer in the eigenvalue problem of :func:`h_stop` and
#: :func:`rest_state_growth_rate`: the linear elements' error in the least eigenvalue is
#: about ``(pi h / (2 H))^2 / 12``, 5e-6 at 400 elements.
HSTOP_ELEMENTS: int = 400


def check_theta(theta: object) -> float:
    """``theta`` as a float after checking it is an inclination in radians, in (0, pi/2);
    raises :class:`~granular_fluidity.InputError` otherwise (the message says the unit)."""
    try:
        return check_range("theta", theta, 0.0, math.pi / 2, lo_open=True, hi_open=True, unit="rad")
    except InputError as err:
        raise InputError(
            f"{err} (the inclination is in radians: use math.radians(degrees))"
        ) from None


def layer_h(h: object, H: float, d: float) -> float:
    """The element size (m) of a column through an inclined layer ``H`` thick (m) of grains
    ``d`` across (m): ``h`` checked to be in (0, H] with at most ``MAX_NODES`` nodes, or
    ``min(d / 40, H / 50)`` (:data:`INCLINE_H_OVER_D`) when None."""
    h = min(INCLINE_H_OVER_D * d, H / 50.0) if h is None else h
    return check_column_h(h, H, "the thickness H")


def layer_params(case: str, theta: float, H: float, d: float, h: float) -> dict[str, Any]:
    """The first entries of an inclined layer's record params: the ``case``, the inclination
    in radians and degrees, the thickness, the grain diameter and the element size (m)."""
    return {
        "case": case,
        "theta_rad": theta,
        "theta_deg": math.degrees(theta),
        "H_m": H,
        "d_m": d,
        "h_m": h,
    }


@dataclass
class InclineResult(OptimizeVocabulary):
    """The steady flow of an inclined layer (:func:`solve_incline`).

    Attributes
    ----------
    theta, H, d, G, p_top : float
        Inclination (rad), thickness (m), grain diameter (m), gravity (m/s^2) and the surcharge
        pressure at the free surface (Pa).
    form, base : str
        Fluidity form and the fluidity condition at the base.
    material : Material
        The material.
    z : ndarray
        Nodes through the layer, the height above the base in m (0 at the base, H at the
        free surface), increasing.
    g : ndarray
        Fluidity at ``z``, 1/s.
    v : ndarray
        Velocity down the slope at ``z``, m/s (0 at the base).
    P : ndarray
        Pressure at ``z``, Pa.
    mu : float
        The stress ratio, ``tan(theta)``.
    gamma_dot : ndarray
        Shear rate ``mu g`` at ``z``, 1/s.
    I : ndarray
        Inertial number at ``z``.
    u_surface, u_mean : float
        Surface velocity ``v(H)`` and depth-averaged velocity ``(1/H) int v dz``, m/s (exact
        integrals of the piecewise-linear fluidity).
    froude : float
        ``u_mean / sqrt(G H cos(theta))``.
    flowing : bool
        False when the solution is the rest state ``g = 0`` (a slope at or below the angle of
        repose, or a dynamic2014 layer thinner than its stopping height).
    growth_rate : float or None
        For dynamic2014: :func:`rest_state_growth_rate` of the layer (> 0: the rest state is
        unstable and the layer flows). None for pnas2013.
    converged, message, iterations, history
        Outcome of the Newton iteration (``history`` one record per step); ``success`` and
        ``nit`` are aliases.
    params : dict
        The inputs, for records.
    """

    theta: float
    H: float
    d: float
    G: float
    p_top: float
    form: str
    base: str
    material: Material
    z: np.ndarray
    g: np.ndarray
    v: np.ndarray
    P: np.ndarray
    mu: float
    gamma_dot: np.ndarray
    I: np.ndarray
    u_surface: float
    u_mean: float
    froude: float
    flowing: bool
    growth_rate: float | None
    converged: bool
    message: str
    iterations: int
    history: list = field(default_factory=list)
    params: dict = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """The scalars and profiles as a JSON-ready dict (SI units)."""
        return to_jsonable(
            {
                "params": self.params,
                "u_surface_m_s": self.u_surface,
                "u_mean_m_s": self.u_mean,
                "froude": self.froude,
                "flowing": self.flowing,
                "growth_rate": self.growth_rate,
                "converged": self.converged,
                "iterations": self.iterations,
                "z_m": self.z,
                "g_1_s": self.g,
                "v_m_s": self.v,
            }
        )


def _check_layer(
    theta: object, H: object, d: object, material: object, base: object
) -> tuple[float, float, float]:
    theta = check_theta(theta)
    H = check_positive("H", H, unit="m")
    d = check_positive("d", d, unit="m")
    check_instance("material", material, Material)
    check_choice("base", base, INCLINE_BASES)
    return theta, H, d


def _matrices(basis: Basis) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    """Stiffness ``int g' psi'`` and consistent mass ``int g psi`` of ``basis``."""
    return asm(laplace, basis).tocsr(), asm(mass, basis).tocsr()


def _free_dofs(N: int, z: np.ndarray, base: str) -> np.ndarray:
    """The fluidity unknowns: every node, less the base node when g = 0 is prescribed there."""
    keep = np.ones(N, dtype=bool)
    if base == "dirichlet":
        keep[int(np.argmin(z))] = False
    return np.flatnonzero(keep)


def _unit_kappa(base: str, n: int) -> float:
    """The least ``kappa`` of ``K v = kappa M v`` of ``n`` linear elements on the unit layer
    ``[0, 1]``, the base node removed for ``base="dirichlet"``; a round-off value below 0
    (the constant mode of zero flux at both ends) is returned as 0. On a layer of thickness
    H meshed with the same ``n`` elements the least eigenvalue is ``kappa / H^2`` exactly
    (K scales as 1/H, M as H)."""
    basis = Basis(column_mesh(1.0, 1.0 / n), ElementLineP1())
    K, M = _matrices(basis)
    free = _free_dofs(basis.N, basis.doflocs[0], base)
    Kf = K[free][:, free].toarray()
    Mf = M[free][:, free].toarray()
    kappa = sla.eigh(Kf, Mf, eigvals_only=True, subset_by_index=[0, 0])[0]
    return max(float(kappa), 0.0)


def rest_state_growth_rate(
    theta: float,
    H: float,
    d: float,
    *,
    material: Material = GLASS_BEADS,
    base: str = "dirichlet",
    n_elements: int = HSTOP_ELEMENTS,
) -> float:
    """Growth rate of the least stable mode of the rest state ``g = 0`` of the dynamic2014
    form on an inclined layer, in units of ``1/t_0`` (the time scale of the dynamic form,
    ``t_0 dg/dt = A^2 d^2 g'' + (mu - mu_s) g - b sqrt(rho_s d^2 / P) mu g^2``).

    Linearized about ``g = 0`` the quadratic term drops (and with it the pressure), leaving
    ``t_0 dg/dt = A^2 d^2 g'' + (tan(theta) - mu_s) g``. Its modes ``g ~ e^(lambda t / t_0)``
    solve the generalized eigenvalue problem ``K v = kappa M v`` of the linear elements on
    ``[0, H]`` (K the stiffness, M the mass matrix, the base node removed for
    ``base="dirichlet"``; solved on the unit layer and scaled by ``1/H^2``), and the least
    stable one grows at
    ``lambda = tan(theta) - mu_s - A^2 d^2 kappa_min``: > 0 means that the rest state is
    unstable and the layer flows.

    Parameters
    ----------
    theta : float
        Inclination in radians, in (0, pi/2).
    H, d : float
        Layer thickness and grain diameter in m, > 0.
    material : Material
        Default :data:`~granular_fluidity.model.materials.GLASS_BEADS`.
    base : {"dirichlet", "zero_flux"}
        The fluidity condition at the base (see :func:`solve_incline`).
    n_elements : int
        Linear elements through the layer, in [4, MAX_NODES - 1] (default
        :data:`HSTOP_ELEMENTS`).

    Returns
    -------
    float
        ``lambda`` (dimensionless rate per ``t_0``). For ``base="dirichlet"`` it is close to
        ``tan(theta) - mu_s - (pi A d / (2 H))^2``; for ``base="zero_flux"`` the least mode
        is the constant and ``lambda = tan(theta) - mu_s`` whatever ``H``.
    """
    theta, H, d = _check_layer(theta, H, d, material, base)
    n = check_int("n_elements", n_elements, 4, MAX_NODES - 1)
    return math.tan(theta) - material.mu_s - (material.A * d / H) ** 2 * _unit_kappa(base, n)


def h_stop(
    theta: float,
    d: float,
    *,
    material: Material = GLASS_BEADS,
    base: str = "dirichlet",
    n_elements: int = HSTOP_ELEMENTS,
) -> float:
    """Stopping height of a layer on a rough incline from the dynamic2014 form: the thickness
    below which the rest state ``g = 0`` is linearly stable (m).

    The growth rate of :func:`rest_state_growth_rate` is
    ``tan(theta) - mu_s - A^2 d^2 kappa_min(H)``, and on a layer meshed with a fixed number
    of elements ``kappa_min(H) = kappa_1 / H^2``, ``kappa_1`` that of the unit layer. The
    rate vanishes at ``H_stop = A d sqrt(kappa_1 / (tan(theta) - mu_s))``, which this function
    returns from one eigenvalue problem on the unit layer. With g = 0 at the base and zero
    flux at the surface, ``kappa_1 = (pi/2)^2`` exactly and
    ``H_stop = (pi/2) A d / sqrt(tan(theta) - mu_s)`` (Kamrin & Henann, Soft Matter 2015,
    "Nonlocal modeling of granular flows down inclines"); the linear elements give it to
    about 3e-6 at the default resolution (tested).

    Parameters
    ----------
    theta : float
        Inclination in radians, in (0, pi/2).
    d : float
        Grain diameter in m, > 0.
    material : Material
        Default :data:`~granular_fluidity.model.materials.GLASS_BEADS`.
    base : {"dirichlet", "zero_flux"}
        The fluidity condition at the base (see :func:`solve_incline`). With
        ``"zero_flux"`` the least mode is the constant, which grows on any slope steeper
        than the angle of repose: there is no stopping height, and the function returns 0.
    n_elements : int
        Linear elements through the layer, in [4, MAX_NODES - 1].

    Returns
    -------
    float
        H_stop in m: ``math.inf`` when ``tan(theta) <= mu_s`` (at or below the angle of
        repose the rest state is stable at every thickness: ``-(mu - mu_s) g`` damps every
        mode); 0.0 for ``base="zero_flux"`` above it.

    Notes
    -----
    The pnas2013 form has no rest state on a slope steeper than the angle of repose: there
    ``g_loc > 0`` at every depth, so ``g = 0`` does not solve ``A^2 d^2 g'' =
    |mu - mu_s| (g - g_loc)``, and the unique solution is positive: every layer flows,
    however thin. What thickness dependence remains is quantitative: within about
    ``xi = A d / sqrt(tan(theta) - mu_s)`` of the base (g = 0 there) and of the free surface
    the fluidity falls below ``g_loc``, so thin layers flow more slowly than the local
    (Bagnold) profile, and the Froude number of a layer a few xi thick is well below the
    local ``(2/5) sqrt(phi) (tan(theta) - mu_s) H / (b d)``.
    """
    theta = check_theta(theta)
    d = check_positive("d", d, unit="m")
    check_instance("material", material, Material)
    check_choice("base", base, INCLINE_BASES)
    n = check_int("n_elements", n_elements, 4, MAX_NODES - 1)
    excess = math.tan(theta) - material.mu_s
    if excess <= 0.0:
        return math.inf
    return material.A * d * math.sqrt(_unit_kappa(base, n) / excess)


def _velocity(z: np.ndarray, g: np.ndarray, mu: float) -> tuple[np.ndarray, float]:
    """``v(z) = int_0^z mu g`` at the nodes and the depth average ``(1/H) int v dz``, both
    exact for a piecewise-linear ``g`` on the increasing nodes ``z``."""
    h = np.diff(z)
    v = np.concatenate([[0.0], np.cumsum(mu * h * 0.5 * (g[:-1] + g[1:]))])
    # on an element, v(z_i + t h) = v_i + mu h (g_i t + (g_i+1 - g_i) t^2 / 2)
    integral = np.sum(h * (v[:-1] + mu * h * (g[:-1] / 3.0 + g[1:] / 6.0)))
    return v, float(integral / (z[-1] - z[0]))


def solve_incline(
    theta: float,
    H: float,
    d: float,
    *,
    material: Material = GLASS_BEADS,
    form: str = "pnas2013",
    base: str = "dirichlet",
    G: float = GRAVITY,
    h: float | None = None,
    guards: Guards | None = None,
    max_iter: int = 50,
) -> InclineResult:
    """Steady flow of an infinite layer on a rough incline, 1-D through its depth.

    The layer ``0 <= z <= H`` (z normal to the base) on a plane inclined at ``theta`` has
    ``P = phi rho_s G cos(theta) (H - z) + p_top`` and ``mu = tan(theta)`` (see the module
    docstring). The fluidity equation ``A^2 d^2 g'' = F(g, tan(theta), P)`` of the chosen
    form is solved with linear elements (the package's column mesh and the rheology's
    source with its exact derivative, by the damped Newton iteration of
    :func:`~granular_fluidity.numerics.newton.nmt_newton` on the nodal g); then
    ``v(z) = int_0^z tan(theta) g dz'`` (no slip at the rough base, no traction at the free
    surface).

    Parameters
    ----------
    theta : float
        Inclination in radians, in (0, pi/2) (``math.radians(25)`` for 25 degrees).
    H : float
        Layer thickness in m, > 0.
    d : float
        Grain diameter in m, > 0.
    material : Material
        Default :data:`~granular_fluidity.model.materials.GLASS_BEADS`.
    form : {"pnas2013", "dynamic2014"}
        Fluidity equation.
    base : {"dirichlet", "zero_flux"}
        The fluidity condition at the rough base. ``"dirichlet"`` (the default) is g = 0:
        the choice of Kamrin & Henann (Soft Matter 2015, "Nonlocal modeling of granular flows
        down inclines") for a rough base, whose stopping height
        ``H_stop = (pi/2) A d / sqrt(tan(theta) - mu_s)`` they compared with glass-bead
        experiments. The grains glued to a rough base do not rearrange, so the base cannot
        pass on cooperative motion, and the fluidity is taken to vanish there.
        ``"zero_flux"`` (g' = 0, the package's condition at the walls of its other cells)
        makes the dynamic2014 rest state unstable on any slope steeper than the angle of
        repose: no stopping height (:func:`h_stop`).
    G : float
        Gravitational acceleration in m/s^2, > 0.
    h : float, optional
        Element size in m, > 0. Default ``min(d / 40, H / 50)``
        (:data:`INCLINE_H_OVER_D`).
    guards : Guards, optional
        Only ``Guards.surcharge`` applies: the free surface carries
        ``p_top = surcharge * phi rho_s G cos(theta) d``, the weight of ``surcharge`` grain
        diameters of the layer (default 0.01), which keeps P, g_loc and the dynamic2014
        coefficient ``b sqrt(rho_s d^2 / P)`` finite at the surface. The other guards concern
        the velocity equation, which is solved in closed form here.
    max_iter : int
        Newton steps at most, >= 1.

    Returns
    -------
    InclineResult
        Profiles, surface and mean velocities and the Froude number. On a slope at or below
        the angle of repose (``tan(theta) <= mu_s``) both forms give the rest state g = 0,
        and so does dynamic2014 on a layer whose :func:`rest_state_growth_rate` is <= 0 (then
        ``g = 0`` is its only non-negative solution); ``flowing`` is False.

    Raises
    ------
    InputError
        A parameter out of its range (the message names it and the range).
    SolverError
        The Newton iteration did not converge, or converged to a negative fluidity or (for
        dynamic2014 on a flowing layer) to the unstable rest state.
    """
    theta, H, d = _check_layer(theta, H, d, material, base)
    check_choice("form", form, FORMS)
    G = check_positive("G", G, unit="m/s^2")
    guards = resolve_guards(guards)
    max_iter = check_int("max_iter", max_iter, 1)
    h = layer_h(h, H, d)
    weight = material.bulk_weight(G) * math.cos(theta)  # normal stress per unit depth, Pa/m
    p_top = guards.surcharge * weight * d
    mu = math.tan(theta)
    basis = Basis(column_mesh(H, h), ElementLineP1(), intorder=4)
    z_nodes = basis.doflocs[0]
    order = np.argsort(z_nodes)
    z = z_nodes[order]
    P_nodes = weight * (H - z_nodes) + p_top
    P_q = weight * (H - np.asarray(basis.global_coordinates())[0]) + p_top
    params = {
        **layer_params("incline", theta, H, d, h),
        "G_m_s2": G,
        "form": form,
        "base": base,
        "surcharge": guards.surcharge,
    }
    growth = None
    if form == "dynamic2014":
        growth = rest_state_growth_rate(theta, H, d, material=material, base=base)
    common = {
        "theta": theta, "H": H, "d": d, "G": G, "p_top": p_top, "form": form, "base": base,
        "material": material, "z": z, "P": P_nodes[order], "mu": mu, "growth_rate": growth,
        "params": params,
    }  # fmt: skip
    rest = None
    if mu <= material.mu_s:
        rest = "rest state: tan(theta) <= mu_s, g = 0 is the solution"
    elif growth is not None and growth <= 0.0:
        rest = (
            "rest state: the layer is not thicker than its stopping height (growth rate "
            f"{growth:.3g} <= 0), g = 0 is the only non-negative solution"
        )
    if rest is not None:
        zero = np.zeros_like(z)
        return InclineResult(
            **common, g=zero, v=zero.copy(), gamma_dot=zero.copy(), I=zero.copy(),
            u_surface=0.0, u_mean=0.0, froude=0.0, flowing=False, converged=True,
            message=rest, iterations=0,
        )  # fmt: skip
    K, M = _matrices(basis)
    a2 = (material.A * d) ** 2
    free = _free_dofs(basis.N, z_nodes, base)
    mu_q = np.full_like(P_q, mu)
    g_scale = float(g_loc(mu, weight * H + p_top, material, d))  # g_loc at the base

    def full(x: np.ndarray) -> np.ndarray:
        g = np.zeros(basis.N)
        g[free] = x
        return g

    def evaluate(x: np.ndarray) -> tuple[np.ndarray, Any]:
        g = full(x)
        F, dF, _ = source(form, np.asarray(basis.interpolate(g)), mu_q, P_q, material, d)
        diffusion = a2 * (K @ g)
        R = diffusion + asm(_load, basis, F=F)
        scale = np.abs(diffusion) + M @ (abs(mu - material.mu_s) * np.abs(g)) + 1e-300
        return R[free], (dF, float(np.max(scale[free])))

    def jacobian(x: np.ndarray, aux: Any) -> sp.csr_matrix:
        J = (a2 * K + asm(_reaction, basis, dF=aux[0])).tocsr()
        return J[free][:, free]

    def check_residual(x: np.ndarray, R: np.ndarray, aux: Any) -> tuple[float, ...]:
        return (float(np.max(np.abs(R))) / aux[1],)

    x0 = np.asarray(g_loc(mu, P_nodes, material, d), dtype=float)[free]
    x, converged, message, history = nmt_newton(
        evaluate,
        jacobian,
        x0,
        step_tol=1e-10 * g_scale,
        rtol=1e-10,
        max_iter=max_iter,
        lambda_min=1e-8,
        check_residual=check_residual,
        verbose=False,
        label="incline fluidity",
        max_step=math.inf,
        prepare=DirectSolver,
        eta_max=1e-8,
    )
    if not converged:
        raise SolverError(f"incline fluidity: {message}", history, x)
    g = full(x)[order]
    if float(np.min(g)) < -1e-8 * g_scale:
        raise SolverError(
            f"incline fluidity: the solution has a negative fluidity ({np.min(g):.3g} 1/s)",
            history,
            x,
        )
    if float(np.max(g)) <= 1e-8 * g_scale:
        raise SolverError(
            "incline fluidity: converged to the rest state g = 0 of a layer whose rest state "
            f"is unstable (growth rate {growth!r})",
            history,
            x,
        )
    v, u_mean = _velocity(z, g, mu)
    gamma_dot = mu * g
    return InclineResult(
        **common,
        g=g,
        v=v,
        gamma_dot=gamma_dot,
        I=np.asarray(inertial_number(gamma_dot, common["P"], material, d)),
        u_surface=float(v[-1]),
        u_mean=u_mean,
        froude=u_mean / math.sqrt(G * H * math.cos(theta)),
        flowing=True,
        converged=True,
        message=message,
        iterations=len(history) - 1,
        history=history,
    )


@LinearForm
def _load(v: Any, w: Any) -> Any:
    return w["F"] * v


@BilinearForm
def _reaction(u: Any, v: Any, w: Any) -> Any:
    return w["dF"] * u * v
