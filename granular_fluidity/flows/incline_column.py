"""The inclined layer on the finite-element column: the steady flow of the coupled (u, ln g)
problem with gravity along the flow (:func:`solve_incline_column`), the same equations as
:func:`~granular_fluidity.flows.incline.solve_incline` solved the way every cell of the package
is (:func:`~granular_fluidity.solve.coupled.solve_coupled` on a
:class:`~granular_fluidity.fem.forms.Discretization`), and the checks and discretization that
the layer in time (:mod:`granular_fluidity.flows.incline_transient`) shares with it.

The column ``0 <= z <= H`` (z normal to the base, m) carries the body force
``phi rho_s G sin(theta)`` along the slope and the pressure
``P = phi rho_s G cos(theta) (H - z) + p_top``
(:func:`~granular_fluidity.fem.discretize.discretize_incline_column`). The momentum balance
is solved with the fluidity, so the stress ratio ``mu = gamma_dot / g`` is an outcome of the
solve (``tan(theta)`` at every depth, which tests the momentum weak form), not an input as in
the 1-D solver.

**Velocity scale.** No wall moves, so the normalized velocity ``u = v / V`` needs a scale:
``V = sqrt(G d)`` (:data:`INCLINE_V`, the speed a grain gains falling through its own size),
the same at every angle, so that a state at one angle is a start at another. ``V`` sets
the meaning of u's absolute tolerances (the time step's ``u_tol``, the steady test's
``max|du/dt|``) and of the gradient rounding ``Guards.grad_eps`` (a shear rate of
``V grad_eps / d``); the Newton iteration's relative residual test does not depend on it.
All inputs and outputs are SI (m, s, Pa, radians).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._validate import check_choice, check_positive, check_range
from ..fem.discretize import INCLINE_BASE_LENGTH, discretize_incline_column
from ..fem.forms import Discretization
from ..model.guards import Guards
from ..model.materials import GLASS_BEADS, GRAVITY, Material
from ..results.solution import Solution
from ..solve.coupled import solve_coupled
from ..solve.options import SolverOptions
from .arguments import check_solve_args, resolve_options
from .incline import INCLINE_BASES, check_theta, layer_h, layer_params

__all__ = [
    "INCLINE_V",
    "InclineColumnResult",
    "check_base",
    "incline_column_disc",
    "incline_params",
    "solve_incline_column",
    "velocity_scale",
]

#: The velocity scale of the inclined column in units of ``sqrt(G d)``: ``u = v / V``.
INCLINE_V: float = 1.0


@dataclass
class InclineColumnResult:
    """The steady flow of an inclined layer on the finite-element column.

    Attributes
    ----------
    solution : Solution
        The coupled solution (``solution.z`` the height above the base, m; ``solution.omega``
        the normalized velocity ``v / V``).
    theta, H, d, V : float
        Inclination (rad), thickness (m), grain diameter (m), velocity scale (m/s).
    z : ndarray
        Heights of the nodes above the base, m, increasing.
    v : ndarray
        Velocity down the slope at ``z``, m/s.
    g : ndarray
        Fluidity at ``z``, 1/s.
    u_surface : float
        ``v(H)``, m/s.
    """

    solution: Solution
    theta: float
    H: float
    d: float
    V: float
    z: np.ndarray
    v: np.ndarray
    g: np.ndarray
    u_surface: float


def check_base(base: object, base_length: object) -> float:
    """``base_length`` as a float after checking the fluidity condition at the base of a
    layer on a slope: ``base`` one of :data:`~granular_fluidity.flows.incline.INCLINE_BASES`,
    and ``base_length``, the Robin guard of g = 0 in grain diameters, in (0, 0.1]."""
    check_choice("base", base, INCLINE_BASES)
    return check_range("base_length", base_length, 0.0, 0.1, lo_open=True)


def velocity_scale(V: float | None, G: float, d: float) -> float:
    """The velocity scale (m/s) of a flow on a slope with no wall moving: ``V`` checked > 0,
    or ``INCLINE_V sqrt(G d)`` when None (``G`` in m/s^2 and ``d`` in m, checked by the
    caller)."""
    return INCLINE_V * math.sqrt(G * d) if V is None else check_positive("V", V, unit="m/s")


def incline_params(
    theta: float, H: float, d: float, h: float, V: float, G: float, form: str, base: str,
    guards: Guards, base_length: float,
) -> dict:  # fmt: skip
    """The inputs of an inclined column as its records hold them (SI, units in the keys)."""
    return {
        **layer_params("incline_column", theta, H, d, h),
        "V_m_s": V,
        "G_m_s2": G,
        "form": form,
        "base": base,
        "base_length": base_length,
        "surcharge": guards.surcharge,
        "fluidity_floor": guards.fluidity_floor,
        "grad_eps": guards.grad_eps,
    }


def incline_column_disc(
    theta: float,
    H: float,
    d: float,
    *,
    material: Material = GLASS_BEADS,
    form: str = "pnas2013",
    base: str = "dirichlet",
    G: float = GRAVITY,
    h: float | None = None,
    V: float | None = None,
    guards: Guards | None = None,
    base_length: float = INCLINE_BASE_LENGTH,
) -> tuple[Discretization, dict]:
    """The checked arguments of an inclined column as its discretization and its record's
    params (the arguments are those of :func:`solve_incline_column`)."""
    theta = check_theta(theta)
    H = check_positive("H", H, unit="m")
    d, guards, _, G = check_solve_args(d, material, form, guards, None, G)
    base_length = check_base(base, base_length)
    V = velocity_scale(V, G, d)
    h = layer_h(h, H, d)
    disc = discretize_incline_column(
        theta, H, material, d, h=h, V=V, G=G, form=form, guards=guards, base=base,
        base_length=base_length,
    )  # fmt: skip
    return disc, incline_params(theta, H, d, h, V, G, form, base, guards, base_length)


def solve_incline_column(
    theta: float,
    H: float,
    d: float,
    *,
    material: Material = GLASS_BEADS,
    form: str = "pnas2013",
    base: str = "dirichlet",
    G: float = GRAVITY,
    h: float | None = None,
    V: float | None = None,
    guards: Guards | None = None,
    options: SolverOptions | None = None,
    base_length: float = INCLINE_BASE_LENGTH,
) -> InclineColumnResult:
    """Steady flow of an infinite layer on a rough incline, solved for (u, ln g) together on
    the finite-element column with gravity along the flow.

    Parameters
    ----------
    theta : float
        Inclination in radians, in (0, pi/2).
    H, d : float
        Layer thickness and grain diameter in m, > 0.
    material : Material
        Default :data:`~granular_fluidity.model.materials.GLASS_BEADS`.
    form : {"pnas2013", "dynamic2014"}
        Fluidity equation.
    base : {"dirichlet", "zero_flux"}
        The fluidity condition at the rough base, as in
        :func:`~granular_fluidity.flows.incline.solve_incline`; ``"dirichlet"`` (g = 0) is
        imposed through the Robin guard ``base_length``.
    G : float
        Gravitational acceleration in m/s^2, > 0.
    h : float, optional
        Element size in m, > 0 (default ``min(d / 40, H / 50)``); with ``base="dirichlet"``
        the elements are graded from ``base_length * d`` at the base up to ``h``.
    V : float, optional
        Velocity scale in m/s, > 0 (default ``sqrt(G d)``, :data:`INCLINE_V`).
    guards : Guards, optional
        ``surcharge`` is the weight on the free surface (``p_top = surcharge phi rho_s G
        cos(theta) d``) and its drag along the slope; the fluidity floor and the gradient
        rounding act as in every cell.
    options : SolverOptions, optional
        The coupled solve's options.
    base_length : float
        The guard of g = 0 at the base in grain diameters, in (0, 0.1] (default
        :data:`~granular_fluidity.fem.discretize.INCLINE_BASE_LENGTH`, 1e-4): the Robin
        condition ``dg/dz = g / (base_length d)``. Unused with ``base="zero_flux"``.

    Returns
    -------
    InclineColumnResult

    Raises
    ------
    InputError
        A parameter out of its range.
    SolverError
        The coupled solve failed (with ``options.raise_on_failure``, the default).
    """
    opt = resolve_options(options)
    disc, params = incline_column_disc(
        theta, H, d, material=material, form=form, base=base, G=G, h=h, V=V, guards=guards,
        base_length=base_length,
    )  # fmt: skip
    sol = Solution(disc, solve_coupled(disc, opt), cell=None, params=params)
    k = np.argsort(sol.z)
    V = float(disc.speed.flat[0])
    v = V * sol.omega[k]
    return InclineColumnResult(
        solution=sol,
        theta=float(params["theta_rad"]),
        H=float(params["H_m"]),
        d=float(params["d_m"]),
        V=V,
        z=sol.z[k],
        v=v,
        g=sol.g[k],
        u_surface=float(v[-1]),
    )
