"""Steady surface flow on a heap between two rough side walls (:func:`solve_heap`), the
experiment of Jop, Forterre & Pouliquen (J. Fluid Mech. 541, 167-192, 2005): a flowing layer
on top of a static (creeping) bed, its free surface inclined at the angle the flow sets.

The heap is the chute's cross-section (:func:`~granular_fluidity.flows.chute.solve_chute`) made
deep: ``x`` across (0 to ``width``), ``z`` normal to the free surface, the material ``depth``
deep on a rough base. Rough side walls carry part of the weight along the slope, so the stress
ratio, ``tan(theta)`` at the surface, falls with the depth below it: once the walls carry the
whole weight of a slice, the shear stress at a wall is about ``phi rho_s G sin(theta) W / 2``
against the pressure ``phi rho_s G cos(theta) y`` at the depth ``y``, a ratio
``tan(theta) W / (2 y)``, below ``mu_s`` deeper than about ``tan(theta) W / (2 mu_s)`` (half the
width near the angle of repose). Below the flowing layer the material creeps, the velocity
falling exponentially over the cooperativity length.

Given the flow rate per unit width ``Q`` (m^2/s, ``(1/W) int v dA`` over the cross-section),
the angle is found by ``scipy.optimize.brentq`` on ``theta`` above the angle of repose
``arctan(mu_s)``, where the flux vanishes (the stress ratio is at most ``mu_s`` everywhere, so
``g = 0`` solves both forms), and below ``theta_max``. The flux grows with ``theta``
(measured, not proven: tests/test_heap.py; a steeper slope raises the driving stress
``sin(theta)`` and lowers the pressure ``cos(theta)``, so the stress ratio rises at every
point of a given flow). The bracket is found by doubling or halving ``tan(theta) - mu_s``
from 0.04, so that the solves run near the answer.

Smooth side walls are refused: they carry no traction, the stress ratio is ``tan(theta)`` at
every depth (the infinite layer's, :mod:`~granular_fluidity.flows.incline`), and above the
angle of repose the whole depth flows; there is no static bed, and the flux is set by the
depth of the box, not by the flow. All inputs and outputs are SI (m, s, radians).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.optimize as so
from skfem import Functional

from .._validate import InputError, check_positive, check_range
from ..model.guards import Guards
from ..model.materials import GLASS_BEADS, GRAVITY, Material
from ..results.solution import Solution
from ..solve.options import SolverOptions
from ..solve.result import OptimizeVocabulary
from ..solve.strategy import Strategy
from .chute import solve_chute
from .incline_column import velocity_scale

__all__ = [
    "HEAP_DEPTH_OVER_WIDTH",
    "HEAP_RATIO_CAPS",
    "HEAP_THICKNESS_FRACTION",
    "HeapResult",
    "flowing_thickness",
    "heap_flux",
    "solve_heap",
]

#: Default depth of the heap's box in widths: the static bed starts no deeper than about
#: ``tan(theta) W / (2 mu_s)`` (half a width near the angle of repose; the module docstring),
#: and below it the creep decays exponentially. Measured (tests/test_heap.py, W = 10 d): from
#: 2 W to 4 W deep the angle moves by 1e-8 rad and the thickness by less than 1e-5 d (from
#: W to 2 W: 3.5e-5 rad and 0.15%).
HEAP_DEPTH_OVER_WIDTH: float = 2.0

#: The flowing layer's thickness is the depth below the surface, at the centre ``x = W/2``,
#: where the velocity has fallen to this fraction of the centre's surface velocity.
HEAP_THICKNESS_FRACTION: float = 0.1

#: The continuation of the pnas2013 form a heap's solves run by default
#: (:class:`~granular_fluidity.solve.strategy.Strategy`, ``ratio_caps``; the package's default is
#: ``(100.0,)``). It changes the path, not the answer: measured, with either W = 10 d gives the
#: same angle to 1e-8 rad and thickness to 1e-5 d, and W = 20 d (Q = d sqrt(G d)) to 1e-6 rad
#: and 1e-4 d; W = 40 d at h = d, whose solves fail with the default, converges with these.
HEAP_RATIO_CAPS: tuple[float, ...] = (10.0, 100.0, 1000.0)

#: The largest slope of the bracket by default: ``tan(theta_max) = mu_s + THETA_MAX_EXCESS``.
THETA_MAX_EXCESS: float = 0.2


@dataclass
class HeapResult(OptimizeVocabulary):
    """A steady heap flow between rough side walls (:func:`solve_heap`).

    Attributes
    ----------
    theta : float
        The free surface's inclination found, rad.
    Q, flux : float
        The flow rate per unit width asked for and the one reached at ``theta``, m^2/s.
    width, depth, d, V : float
        Width between the walls, depth of the box, grain diameter (m) and the velocity scale
        of ``solution.omega`` (m/s).
    thickness : float
        The flowing layer's thickness, m: the depth below the surface at the centre where the
        velocity falls to ``fraction`` of the centre's surface velocity (linear in ln v
        between samples).
    fraction : float
        That fraction.
    x, v_surface : ndarray
        The free surface across the width (m, increasing) and the velocity there, m/s.
    y, v_centre : ndarray
        Depths below the surface at the centre ``x = W/2`` (m, increasing from 0) and the
        velocity there, m/s.
    solution : Solution
        The cross-section's flow at ``theta`` (``omega = v / V``).
    converged, message, iterations
        The root search: ``iterations`` counts the flow solves; ``success`` and ``nit`` are
        aliases.
    params : dict
        The inputs, for records.
    """

    theta: float
    Q: float
    flux: float
    width: float
    depth: float
    d: float
    V: float
    thickness: float
    fraction: float
    x: np.ndarray
    v_surface: np.ndarray
    y: np.ndarray
    v_centre: np.ndarray
    solution: Solution
    converged: bool
    message: str
    iterations: int
    params: dict = field(default_factory=dict)

    @property
    def u_surface(self) -> float:
        """The velocity at the centre of the free surface, m/s."""
        return float(self.v_centre[0])


def heap_flux(solution: Solution, V: float, width: float) -> float:
    """The flow rate per unit width ``(1/W) int v dA`` (m^2/s) of a chute's cross-section,
    ``v = V omega`` integrated exactly on the solve's elements; ``V`` in m/s, ``width`` in m."""
    basis = solution.disc.basis

    @Functional
    def area_integral(w: Any) -> Any:
        return w["u"]

    total = area_integral.assemble(basis, u=basis.interpolate(solution.omega))
    return float(V * total / width)


def _centre_profile(
    solution: Solution, V: float, width: float, depth: float, h: float
) -> tuple[np.ndarray, np.ndarray]:
    """Depths below the surface at ``x = W/2`` (m, steps of h/8) and the velocity there."""
    n = max(8, math.ceil(8 * depth / h))
    y = np.linspace(0.0, depth, n + 1)
    v = V * np.asarray(solution.value_at("omega", np.full_like(y, width / 2), depth - y))
    return y, v


def flowing_thickness(y: np.ndarray, v: np.ndarray, fraction: float) -> float:
    """The depth (m) where the profile ``v(y)`` (y increasing from the surface) first falls to
    ``fraction`` of ``v[0]``, linear in ln v between samples; ``y[-1]`` if it never does."""
    target = fraction * v[0]
    below = np.flatnonzero(v <= target)
    if below.size == 0 or below[0] == 0:
        return float(y[-1]) if below.size == 0 else 0.0
    k = int(below[0])
    a, b = math.log(v[k - 1]), math.log(max(v[k], 1e-300))
    t = (a - math.log(target)) / (a - b) if a != b else 1.0
    return float(y[k - 1] + t * (y[k] - y[k - 1]))


class _Reached(Exception):
    """Raised inside the root search when the flux is within the tolerance."""

    def __init__(self, theta: float) -> None:
        super().__init__(theta)
        self.theta = theta


#: The first slope of the bracket's search: ``tan(theta) = mu_s + BRACKET_FIRST_EXCESS``; the
#: excess doubles while the flux is below ``Q`` (up to ``theta_max``) and halves while it is
#: above, so that the solves run near the answer's slope: the flow solve of a wide heap fails
#: close to the angle of repose (measured: W = 40 d, h = 2 d, at tan(theta) - mu_s = 0.02).
BRACKET_FIRST_EXCESS: float = 0.04


def _bracket(
    excess: Callable[[float], float], theta_max: float, mu_s: float
) -> tuple[float, float]:
    """Slopes ``(lo, hi)`` with ``excess(lo) < 0 <= excess(hi)``, from ``tan(theta) = mu_s +
    0.04`` doubled or halved; ``hi = theta_max`` if the flux there is still below Q."""
    step = BRACKET_FIRST_EXCESS
    theta = min(math.atan(mu_s + step), theta_max)
    if excess(theta) >= 0.0:
        while True:
            step /= 2.0
            lower = math.atan(mu_s + step)
            if excess(lower) < 0.0:
                return lower, theta
            theta = lower
    while theta < theta_max:
        step *= 2.0
        upper = min(math.atan(mu_s + step), theta_max)
        if excess(upper) >= 0.0:
            return theta, upper
        theta = upper
    return theta, theta_max


def solve_heap(
    Q: float,
    width: float,
    d: float,
    *,
    depth: float | None = None,
    walls: str = "rough",
    material: Material = GLASS_BEADS,
    form: str = "pnas2013",
    element: str | None = None,
    h: float | None = None,
    refine: int = 0,
    V: float | None = None,
    guards: Guards | None = None,
    options: SolverOptions | None = None,
    G: float = GRAVITY,
    theta_max: float | None = None,
    flux_rtol: float = 1e-4,
    fraction: float = HEAP_THICKNESS_FRACTION,
) -> HeapResult:
    """Steady heap flow of flow rate ``Q`` per unit width between rough side walls a
    ``width`` apart: the angle of the free surface and the flowing layer.

    Parameters
    ----------
    Q : float
        Flow rate per unit width, m^2/s, > 0: ``(1/W) int v dA`` over the cross-section.
    width, d : float
        Width between the side walls and grain diameter, m, > 0.
    depth : float, optional
        Depth of the box in m (default :data:`HEAP_DEPTH_OVER_WIDTH` widths), deep enough that
        the bed below the flowing layer is static.
    walls : {"rough"}
        The side walls. ``"smooth"`` is refused: smooth walls carry no weight, the whole depth
        flows and there is no heap (the module docstring).
    material, form, element, refine, guards, G
        As :func:`~granular_fluidity.flows.chute.solve_chute` (the base is rough with zero
        fluidity flux).
    options : SolverOptions, optional
        Default: the package's, with the continuation :data:`HEAP_RATIO_CAPS`.
    h : float, optional
        Element size in m (default ``d``).
    V : float, optional
        The velocity scale in m/s (default ``sqrt(G d)``).
    theta_max : float, optional
        Upper end of the bracket of the angle, rad, in (arctan(mu_s), pi/2) (default
        ``arctan(mu_s + 0.2)``). A flux larger than the one at ``theta_max`` is an
        :class:`~granular_fluidity.InputError`.
    flux_rtol : float
        The root search stops when ``|flux / Q - 1| < flux_rtol``, in (0, 0.1] (default 1e-4).
    fraction : float
        The velocity fraction defining the flowing thickness, in (0, 1) (default 0.1).

    Returns
    -------
    HeapResult
        ``converged`` False (with a warning, and the reason in ``message``) if the search did
        not reach the tolerance; a flow solve that fails raises
        :class:`~granular_fluidity.numerics.newton.SolverError`.
    """
    Q = check_positive("Q", Q, unit="m^2/s")
    width = check_positive("width", width, unit="m")
    d = check_positive("d", d, unit="m")
    G = check_positive("G", G, unit="m/s^2")
    if walls != "rough":
        raise InputError(
            f"walls must be 'rough' for a heap, got {walls!r}: smooth side walls carry no "
            "weight, so the stress ratio is tan(theta) at every depth and the whole depth flows "
            "(no static bed; use solve_chute for that flow)"
        )
    depth = HEAP_DEPTH_OVER_WIDTH * width if depth is None else depth
    depth = check_positive("depth", depth, unit="m")
    flux_rtol = check_range("flux_rtol", flux_rtol, 0.0, 0.1, lo_open=True)
    fraction = check_range("fraction", fraction, 0.0, 1.0, lo_open=True, hi_open=True)
    repose = math.atan(material.mu_s)
    if theta_max is None:
        theta_max = math.atan(material.mu_s + THETA_MAX_EXCESS)
    theta_max = check_range(
        "theta_max", theta_max, repose, math.pi / 2, lo_open=True, hi_open=True, unit="rad"
    )
    V = velocity_scale(V, G, d)
    h = d if h is None else check_positive("h", h, unit="m")
    if options is None:
        options = SolverOptions(strategy=Strategy(ratio_caps=HEAP_RATIO_CAPS))
    solved: dict[float, tuple[Solution, float]] = {}

    def flow(theta: float) -> tuple[Solution, float]:
        if theta not in solved:
            sol = solve_chute(
                theta, width, depth, d, walls="rough", base="zero_flux", material=material,
                form=form, element=element, h=h, refine=refine, V=V, guards=guards,
                options=options, G=G,
            )  # fmt: skip
            solved[theta] = (sol, heap_flux(sol, V, width))
        return solved[theta]

    def excess(theta: float) -> float:
        if theta <= repose:
            return -1.0  # at the angle of repose g = 0: no flux
        f = flow(theta)[1] / Q - 1.0
        if abs(f) < flux_rtol:
            raise _Reached(theta)
        return f

    converged, message = True, "flux reached"
    try:
        lo, hi = _bracket(excess, theta_max, material.mu_s)
        if excess(hi) < 0.0:
            raise InputError(
                f"Q = {Q:.6g} m^2/s is more than the flux at theta_max = {theta_max:.6g} rad "
                f"({flow(theta_max)[1]:.6g} m^2/s): give a larger theta_max"
            )
        theta = float(so.brentq(excess, lo, hi, xtol=1e-12, rtol=4 * np.finfo(float).eps))
        sol, flux = flow(theta)
        if abs(flux / Q - 1.0) >= flux_rtol:
            converged = False
            message = (
                f"the root search stopped at theta = {theta:.12g} rad with flux/Q - 1 = "
                f"{flux / Q - 1.0:.3g}, outside flux_rtol = {flux_rtol:g}"
            )
    except _Reached as found:
        theta = found.theta
    if not converged:
        import warnings

        warnings.warn(f"solve_heap: {message}", RuntimeWarning, stacklevel=2)
    sol, flux = flow(theta)
    xs, us = sol.surface_profile()
    y, v_centre = _centre_profile(sol, V, width, depth, h / 2**refine)
    params = dict(sol.params)
    params.update({"Q_m2_s": Q, "width_m": width, "depth_m": depth, "V_m_s": V,
                   "fraction": fraction, "flux_rtol": flux_rtol})  # fmt: skip
    return HeapResult(
        theta=theta, Q=Q, flux=flux, width=width, depth=depth, d=d, V=V,
        thickness=flowing_thickness(y, v_centre, fraction), fraction=fraction,
        x=np.asarray(xs, dtype=float), v_surface=V * np.asarray(us, dtype=float), y=y,
        v_centre=v_centre, solution=sol, converged=converged, message=message,
        iterations=len(solved), params=params,
    )  # fmt: skip
