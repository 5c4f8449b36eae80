"""The paper's other flows: annular shear (Fig. 4), linear shear with gravity (Methods),
deep split-bottom sweeps (Fig. 3D) and the torque of the shallow split-bottom cell.

All inputs and outputs are SI (m, s, Pa, N m), except the velocity profiles and decay lengths,
which are given against distance in grain diameters, as the paper plots them. Each function
builds its problem from the package's public pieces
(:class:`~granular_fluidity.cells.annular.AnnularCell` with :func:`~granular_fluidity.flows.split_bottom.solve_cell`,
:func:`~granular_fluidity.flows.split_bottom.solve_split_bottom`, or
:func:`~granular_fluidity.fem.discretize.discretize_column` with
:func:`~granular_fluidity.solve.coupled.solve_coupled`) and returns a small dataclass holding the
:class:`~granular_fluidity.results.solution.Solution` together with the derived quantities.

Exponential decay lengths
-------------------------
Away from a moving wall the nonlocal model gives a velocity that decays exponentially with a
length of a few grain diameters. :func:`fit_decay_length` fits ``ln v = a - x / lambda`` by
least squares over the nodes where the normalized velocity lies in a window, by default
``1e-3 <= v <= 0.5``: above 0.5 the profile is still bending (the band next to the wall, where
mu is near or above mu_s, is not exponential), below 1e-3 the fixed opposite boundary (which
forces v = 0) and the fluidity floor of :class:`~granular_fluidity.model.guards.Guards` start to
show. The result is in grain diameters.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._validate import (
    MAX_NODES,
    InputError,
    check_bool,
    check_choice,
    check_instance,
    check_positive,
    check_range,
)
from ..cells.annular import AnnularCell
from ..fem.discretize import discretize_column
from ..model.guards import Guards
from ..model.materials import GLASS_BEADS, GRAVITY, Material
from ..model.rheology import FORMS
from ..numerics.newton import SolverError
from ..results.solution import Solution
from ..solve.coupled import solve_coupled
from ..solve.options import SolverOptions
from .split_bottom import resolve_h, resolve_options, solve_cell, solve_split_bottom

__all__ = [
    "ANNULAR_SHEAR_OMEGA",
    "LINEAR_SHEAR_P_TOP",
    "LINEAR_SHEAR_V",
    "fit_decay_length",
    "AnnularShearResult",
    "solve_annular_shear",
    "LinearShearResult",
    "solve_linear_shear",
    "DeepSplitBottomPoint",
    "deep_split_bottom_sweep",
    "paper_deep_sweeps",
    "PAPER_DEEP_SWEEPS",
    "TorquePoint",
    "torque_vs_H",
]

#: Default rotation rate of the inner wall in annular shear, rad/s. The paper does not give
#: one; its Fig. 4 is the slow, rate-independent regime of Losert et al. At 1e-4 rad/s the wall
#: speed is 5 um/s, deep in that regime. Measured at h = 0.5 d (d = 0.75 mm), the largest
#: change of v/(Omega Ri) against 1e-4 rad/s is 10% at 0.16 rad/s (the split-bottom rate), 3%
#: at 1.6e-2, 0.7% at 1e-3 and 0.1% at 1e-5 rad/s. The approach to the rate-independent limit
#: is slow (a power of Omega) because mu - mu_s next to the wall vanishes only as a power of the
#: rate. Lower rates meet the fluidity floor (``Guards.fluidity_floor``, a fixed rate
#: ~1e-9 sqrt(P/(rho_s d^2)) ~ 3e-7 1/s here): at 1e-5 rad/s the smallest fluidity is already
#: below it and the fitted decay length grows by 5%; at 1e-4 rad/s lowering the floor to 1e-12
#: moves the decay length by 0.2%.
ANNULAR_SHEAR_OMEGA: float = 1e-4

#: Default plate pressure of linear shear, in units of ``phi rho_s G d`` (the authors' public
#: input file for this case).
LINEAR_SHEAR_P_TOP: float = 6.67

#: Default plate speed of linear shear, in units of ``sqrt(G d)`` (slow, quasi-static flow).
LINEAR_SHEAR_V: float = 1e-3


# ---------------------------------------------------------------------------------------------
def _check_window(window: Any, name: str = "fit_window") -> tuple[float, float]:
    """A velocity window ``(lo, hi)`` with ``0 < lo < hi``, checked under ``name``."""
    try:
        if isinstance(window, (str, bytes)):  # a pair of characters or bytes is no window
            raise TypeError
        lo, hi = window
    except (TypeError, ValueError):
        raise TypeError(
            f"{name} must be a pair (lo, hi) of normalized velocities, got {window!r}"
        ) from None
    lo = check_range(f"{name}[0]", lo, 0.0, None, lo_open=True)
    hi = check_range(f"{name}[1]", hi, lo, None, lo_open=True)
    return lo, hi


def fit_decay_length(
    x: np.ndarray, v: np.ndarray, window: tuple[float, float] = (1e-3, 0.5)
) -> float:
    """Least-squares fit of ``ln v = a - x / lambda`` over the points with ``window[0] <= v <=
    window[1]``; returns ``lambda`` in the units of ``x`` (here grain diameters).

    Returns ``nan`` when fewer than 3 points fall in the window.
    """
    lo, hi = _check_window(window, "window")
    x = np.asarray(x, dtype=float)
    v = np.asarray(v, dtype=float)
    m = (v >= lo) & (v <= hi)
    if np.count_nonzero(m) < 3:
        return float("nan")
    slope = np.polyfit(x[m], np.log(v[m]), 1)[0]
    return float(-1.0 / slope) if slope < 0 else float("inf")


# ---------------------------------------------------------------------------------------------
@dataclass
class AnnularShearResult:
    """Annular shear (paper Fig. 4): the solution and its normalized velocity profiles.

    Attributes
    ----------
    solution : Solution
        The full r-z solution.
    Omega : float
        Rotation rate of the inner wall, rad/s.
    d : float
        Grain diameter, m.
    x_surface, v_surface : ndarray
        Distance from the inner wall ``(r - Ri) / d`` and normalized velocity
        ``v_theta / (Omega Ri)`` at the free surface ``z = H`` (nodal values).
    x_mid, v_mid : ndarray
        The same at mid-height ``z = H / 2`` (a mesh line, see :func:`solve_annular_shear`).
    decay_length : float
        Exponential decay length of ``v_mid`` in grain diameters (:func:`fit_decay_length`).
    decay_length_surface : float
        The same for ``v_surface``.
    fit_window : tuple
        Velocity window of the fits.
    """

    solution: Solution
    Omega: float
    d: float
    x_surface: np.ndarray
    v_surface: np.ndarray
    x_mid: np.ndarray
    v_mid: np.ndarray
    decay_length: float
    decay_length_surface: float
    fit_window: tuple = (1e-3, 0.5)

    def profile_at(self, z: float) -> tuple[np.ndarray, np.ndarray]:
        """``((r - Ri)/d, v_theta/(Omega Ri))`` along the mesh line nearest to height ``z`` (m)."""
        return _annular_profile(self.solution, z, self.d)


def _annular_profile(sol: Solution, z: float, d: float) -> tuple[np.ndarray, np.ndarray]:
    cell = sol.cell
    assert cell is not None  # the solution of an annular shear cell
    z = check_range("z", z, 0.0, cell.H, unit="m")
    zs = np.unique(sol.z)
    z0 = zs[np.argmin(np.abs(zs - z))]
    m = np.abs(sol.z - z0) <= 1e-9 * cell.H
    k = np.argsort(sol.r[m])
    r = sol.r[m][k]
    v = sol.v_theta[m][k] / (cell.Omega * cell.Ri)
    return (r - cell.Ri) / d, v


def solve_annular_shear(
    Ri: float = 51e-3,
    Ro: float = 63e-3,
    H: float = 10e-3,
    d: float = 0.75e-3,
    Omega: float = ANNULAR_SHEAR_OMEGA,
    *,
    material: Material = GLASS_BEADS,
    form: str = "pnas2013",
    h: float | None = None,
    surcharge: float = Guards.surcharge,
    fluidity_floor: float = Guards.fluidity_floor,
    grad_eps: float = Guards.grad_eps,
    G: float = GRAVITY,
    options: SolverOptions | None = None,
    fit_window: tuple[float, float] = (1e-3, 0.5),
) -> AnnularShearResult:
    """Annular shear flow (paper Fig. 4; Losert et al.'s cell).

    The inner wall (``r = Ri``) is rough and rotates at ``Omega`` (omega = 1), the outer wall
    (``r = Ro``) is rough and fixed (omega = 0), the floor is perfectly smooth (traction-free
    in theta) and the top ``z = H`` is free.

    Parameters
    ----------
    Ri, Ro : float
        Inner and outer wall radii in m, ``0 < Ri < Ro`` (default 51 and 63 mm, the paper's).
    H : float
        Fill height in m, > 0 (default 10 mm; the paper notes H has no effect).
    d : float
        Grain diameter in m, > 0 (default 0.75 mm).
    Omega : float
        Inner-wall rotation rate in rad/s, > 0. Default :data:`ANNULAR_SHEAR_OMEGA` = 1e-4
        rad/s, slow enough that the normalized profile is rate independent (see there).
    material : Material
        Default :data:`~granular_fluidity.model.materials.GLASS_BEADS`.
    form : {"pnas2013", "dynamic2014"}
        Fluidity equation (the paper's is "pnas2013").
    h : float, optional
        Largest element size in m (default ``0.25 d``, the paper's). The size actually used is
        ``H / n_z`` with ``n_z`` the smallest *even* number of layers with ``H / n_z <= h``, so
        that mid-height ``z = H/2`` is a mesh line; radial spacing is ``<= H / n_z`` as well.
    surcharge, fluidity_floor, grad_eps : float
        The guards, see :class:`~granular_fluidity.model.guards.Guards`.
    G : float
        Gravitational acceleration in m/s^2, >= 0 (default 9.81).
    options : SolverOptions, optional
        Solver options (default: :class:`SolverOptions` defaults).
    fit_window : (float, float)
        Normalized-velocity window of the decay-length fits (default (1e-3, 0.5)).

    Returns
    -------
    AnnularShearResult
    """
    _check_window(fit_window)
    check_positive("Ri", Ri, unit="m")  # the rotating inner wall needs Ri > 0
    # the cell checks Ro, H and Omega; solve_cell checks d, material, form and h
    cell = AnnularCell(
        Ri=Ri, Ro=Ro, H=H, Omega=Omega, inner=1.0, outer=0.0, floor=((Ri, Ro, None),)
    )
    d = check_positive("d", d, unit="m")
    h = resolve_h(h, d)
    # an even number of layers: z = H/2 is a mesh line
    nz = 2 * math.ceil(cell.H / (2.0 * h) - 1e-9)
    h_eff = cell.H / nz
    guards = Guards(surcharge=surcharge, fluidity_floor=fluidity_floor, grad_eps=grad_eps)
    sol = solve_cell(
        cell,
        d,
        material=material,
        form=form,
        h=h_eff,
        guards=guards,
        options=resolve_options(options),
        G=G,
    )
    sol.params["case"] = "annular_shear"
    xs, vs = _annular_profile(sol, H, d)
    xm, vm = _annular_profile(sol, 0.5 * H, d)
    return AnnularShearResult(
        solution=sol,
        Omega=cell.Omega,
        d=d,
        x_surface=xs,
        v_surface=vs,
        x_mid=xm,
        v_mid=vm,
        decay_length=fit_decay_length(xm, vm, fit_window),
        decay_length_surface=fit_decay_length(xs, vs, fit_window),
        fit_window=tuple(fit_window),
    )


# ---------------------------------------------------------------------------------------------
@dataclass
class LinearShearResult:
    """Linear shear with gravity (paper, Methods): a planar column under a moving plate.

    Attributes
    ----------
    solution : Solution
        The 1-D solution (``solution.z`` is the height above the fixed bottom, m;
        ``solution.omega`` is v/V).
    depth, d, V, p_top, G : float
        Column depth (m), grain diameter (m), plate speed (m/s), plate pressure (Pa), gravity
        (m/s^2).
    y : ndarray
        Depth below the plate in grain diameters, ``(depth - z) / d``, increasing (0 at the plate).
    v : ndarray
        Normalized velocity ``v / V`` at ``y`` (1 at the plate, 0 at the bottom).
    g : ndarray
        Fluidity at ``y``, 1/s.
    mu : ndarray
        Stress ratio at ``y`` (element values projected to nodes).
    P : ndarray
        Pressure at ``y``, Pa.
    tau : float
        The shear stress, Pa: constant through the column (x-momentum); computed as the
        quadrature-weighted mean of ``eta gamma_dot`` over the column.
    mu_plate : float
        ``tau / p_top``, the stress ratio at the plate.
    decay_length : float
        Exponential decay length of ``v`` in grain diameters (:func:`fit_decay_length`).
    fit_window : tuple
        Velocity window of the fit.
    """

    solution: Solution
    depth: float
    d: float
    V: float
    p_top: float
    G: float
    y: np.ndarray
    v: np.ndarray
    g: np.ndarray
    mu: np.ndarray
    P: np.ndarray
    tau: float
    mu_plate: float
    decay_length: float
    fit_window: tuple = (1e-3, 0.5)


def solve_linear_shear(
    depth: float = 10e-3,
    d: float = 1e-3,
    *,
    p_top: float | None = None,
    V: float | None = None,
    G: float = GRAVITY,
    material: Material = GLASS_BEADS,
    form: str = "pnas2013",
    h: float | None = None,
    fluidity_floor: float = Guards.fluidity_floor,
    grad_eps: float = Guards.grad_eps,
    options: SolverOptions | None = None,
    fit_window: tuple[float, float] = (1e-3, 0.5),
) -> LinearShearResult:
    """Linear shear with gravity: a planar layer ``0 <= z <= depth`` on a fixed rough bottom,
    sheared by a rough plate at ``z = depth`` moving at ``V`` and pressing with ``p_top``, so
    that ``P = p_top + phi rho_s G (depth - z)``. With ``G = 0`` it is plane Couette flow.

    Parameters
    ----------
    depth : float
        Layer depth in m, > 0 (default 10 mm, the paper's; "larger depths produce identical
        results").
    d : float
        Grain diameter in m, > 0 (default 1 mm, the authors' input file).
    p_top : float, optional
        Plate pressure in Pa, > 0. Default ``6.67 phi rho_s G d`` (:data:`LINEAR_SHEAR_P_TOP`,
        the authors' public input for this case); required when ``G = 0``.
    V : float, optional
        Plate speed in m/s, > 0. Default ``1e-3 sqrt(G d)`` (:data:`LINEAR_SHEAR_V`, slow flow)
        when ``G > 0``; required when ``G = 0``.
    G : float
        Gravitational acceleration in m/s^2, >= 0 (default 9.81).
    material : Material
        Default :data:`~granular_fluidity.model.materials.GLASS_BEADS`.
    form : {"pnas2013", "dynamic2014"}
        Fluidity equation.
    h : float, optional
        Element size in m. Default ``min(depth / 100, 0.25 d)``: the paper's 100 elements, or
        the paper's 0.25 d resolution for columns deeper than 25 d. At most
        :data:`~granular_fluidity._validate.MAX_NODES` nodes (as the r-z solves).
    fluidity_floor, grad_eps : float
        Guards, see :class:`~granular_fluidity.model.guards.Guards` (the surcharge does not apply:
        the plate carries its own load).
    options : SolverOptions, optional
        Solver options.
    fit_window : (float, float)
        Velocity window of the decay-length fit.
    """
    _check_window(fit_window)
    depth = check_positive("depth", depth, unit="m")
    d = check_positive("d", d, unit="m")
    G = check_range("G", G, 0.0, None, unit="m/s^2")
    check_instance("material", material, Material)
    check_choice("form", form, FORMS)
    if p_top is None:
        if G == 0.0:
            raise InputError(
                "p_top must be given (in (0, inf) Pa) when G = 0: the default "
                "6.67 phi rho_s G d would vanish"
            )
        p_top = LINEAR_SHEAR_P_TOP * material.bulk_weight(G) * d
    p_top = check_positive("p_top", p_top, unit="Pa")
    if V is None:
        if G == 0.0:
            raise InputError(
                "V must be given (in (0, inf) m/s) when G = 0: the default "
                "1e-3 sqrt(G d) would vanish"
            )
        V = LINEAR_SHEAR_V * math.sqrt(G * d)
    V = check_positive("V", V, unit="m/s")
    h = min(depth / 100.0, 0.25 * d) if h is None else check_positive("h", h, unit="m")
    if h > depth:
        raise InputError(f"h must be in (0, {depth!r}] m (at most the depth), got {h!r}")
    if depth / h + 1 > MAX_NODES:
        raise InputError(
            f"the column would have {depth / h + 1:.3g} nodes, more than "
            f"{MAX_NODES}: h = {h!r} m is too small for depth = {depth!r} m; use "
            f"h in [{depth / (MAX_NODES - 1):.3g}, {depth!r}] m"
        )
    opt = resolve_options(options)
    guards = Guards(fluidity_floor=fluidity_floor, grad_eps=grad_eps)
    disc = discretize_column(
        depth, material, d, h=h, V=V, p_top=p_top, G=G, form=form, guards=guards
    )
    result = solve_coupled(disc, opt)
    params = {
        "case": "linear_shear",
        "depth_m": depth,
        "d_m": d,
        "h_m": h,
        "V_m_s": V,
        "p_top_Pa": p_top,
        "G_m_s2": G,
        "form": form,
        "fluidity_floor": fluidity_floor,
        "grad_eps": grad_eps,
    }
    sol = Solution(disc, result, cell=None, params=params)
    k = np.argsort(-sol.z)  # from the plate down
    y = (depth - sol.z[k]) / d
    v = sol.omega[k]
    q = sol._quad
    # tau = eta * gamma_dot is constant in exact arithmetic; its quadrature mean is the
    # best single value (the FE solution satisfies x-momentum in the weak sense).
    tau_q = np.asarray(q.eta * q.gamma_dot)
    wts = np.asarray(disc.basis.dx)
    tau = float(np.sum(tau_q * wts) / np.sum(wts))
    res = LinearShearResult(
        solution=sol,
        depth=depth,
        d=d,
        V=V,
        p_top=p_top,
        G=G,
        y=y,
        v=v,
        g=sol.g[k],
        mu=sol.mu[k],
        P=sol.P[k],
        tau=tau,
        mu_plate=tau / p_top,
        decay_length=fit_decay_length(y, v, fit_window),
        fit_window=tuple(fit_window),
    )
    return res


# ---------------------------------------------------------------------------------------------
@dataclass
class DeepSplitBottomPoint:
    """One deep split-bottom solve (paper Fig. 3D).

    ``H`` and ``Rs`` in m; ``omega_p = omega(r = 0, z = H)``; ``torque_rotating`` in N m;
    ``wall_time`` in s. ``converged`` is False (and ``omega_p`` nan) when the solve failed and
    the sweep was asked to record failures; ``message`` and ``history`` then tell how.
    ``solution`` is kept only if the sweep was asked to.
    """

    Rs: float
    H: float
    H_over_Rs: float
    omega_p: float
    converged: bool
    iterations: int
    wall_time: float
    torque_rotating: float
    message: str
    h: float
    history: list = field(default_factory=list, repr=False)
    solution: Solution | None = field(default=None, repr=False)


def deep_split_bottom_sweep(
    Rs: float,
    H_values: Sequence[float] | np.ndarray,
    d: float = 1.2e-3,
    *,
    Ro: float = 105e-3,
    Omega: float = 0.16,
    h: float | None = None,
    form: str = "pnas2013",
    material: Material = GLASS_BEADS,
    surcharge: float = Guards.surcharge,
    fluidity_floor: float = Guards.fluidity_floor,
    grad_eps: float = Guards.grad_eps,
    split_width: float = Guards.split_width,
    options: SolverOptions | None = None,
    on_failure: str = "raise",
    keep_solutions: bool = False,
    warm_start: bool = False,
) -> list[DeepSplitBottomPoint]:
    """Deep split-bottom cells without inner wall (``Ri = 0``): omega_p against ``H / Rs``.

    Parameters
    ----------
    Rs : float
        Split radius in m, ``0 < Rs < Ro``.
    H_values : sequence of float
        Fill heights in m, each > 0.
    d : float
        Grain diameter in m (default 1.2 mm, the paper's).
    Ro : float
        Outer wall radius in m (default 105 mm).
    Omega : float
        Rotation rate in rad/s (default 0.16).
    h : float, optional
        Element size in m (default 0.25 d, the paper's; the sweeps are expensive at that size).
    form, material, surcharge, fluidity_floor, grad_eps, split_width
        As in :func:`~granular_fluidity.flows.split_bottom.solve_split_bottom`.
    options : SolverOptions, optional
        Solver options. The defaults converge at the default mesh (0.25 d; H = 48 and 78 mm
        checked, ~5 min each). On coarse meshes the pnas2013 form at the shallow end of the
        Rs = 95 mm sweep needs more than the default 100 Newton steps (H = 48 mm: ~140 at
        h = d, ~320 at h = 2 d); pass e.g. ``SolverOptions(max_iter=400)``, and at h = d also
        ``coarse_levels=0`` (the interpolated 2 d start makes that solve fail).
    on_failure : {"raise", "record"}
        What to do when a solve raises :class:`SolverError`: re-raise it, or record a point
        with ``converged=False``, ``omega_p=nan``, the message and the iteration history.
    keep_solutions : bool
        Keep each :class:`Solution` on its point (memory heavy at fine meshes).
    warm_start : bool
        Start each height from the previous height's converged solution, in the order of
        ``H_values`` (default False: each cold); see ``start`` of
        :func:`~granular_fluidity.flows.split_bottom.solve_split_bottom`. Same answers to the Newton
        tolerance. A height after a failed one starts cold.

    Returns
    -------
    list of DeepSplitBottomPoint, in the order of ``H_values``.
    """
    Rs = check_positive("Rs", Rs, unit="m")
    Ro = check_positive("Ro", Ro, unit="m")
    if not Rs < Ro:
        raise InputError(f"Rs must be in (0, {Ro!r}) m (below Ro), got {Rs!r}")
    d = check_positive("d", d, unit="m")
    check_choice("on_failure", on_failure, ("raise", "record"))
    Hs = [check_positive(f"H_values[{k}]", H, unit="m") for k, H in enumerate(_as_list(H_values))]
    if not Hs:
        raise InputError("H_values must hold at least one height (m), got an empty sequence")
    h = resolve_h(h, d)
    opt = resolve_options(options)
    warm_start = check_bool("warm_start", warm_start)
    out = []
    prev = None
    for H in Hs:
        t0 = time.perf_counter()
        try:
            sol = solve_split_bottom(
                H,
                d,
                Ri=0.0,
                Rs=Rs,
                Ro=Ro,
                Omega=Omega,
                material=material,
                form=form,
                h=h,
                surcharge=surcharge,
                fluidity_floor=fluidity_floor,
                grad_eps=grad_eps,
                split_width=split_width,
                options=opt,
                start=prev,
            )
        except SolverError as err:
            prev = None
            if on_failure == "raise":
                raise
            out.append(
                DeepSplitBottomPoint(
                    Rs=Rs,
                    H=H,
                    H_over_Rs=H / Rs,
                    omega_p=float("nan"),
                    converged=False,
                    iterations=len(err.history),
                    wall_time=time.perf_counter() - t0,
                    torque_rotating=float("nan"),
                    message=str(err),
                    h=h,
                    history=err.history,
                )
            )
            continue
        out.append(
            DeepSplitBottomPoint(
                Rs=Rs,
                H=H,
                H_over_Rs=H / Rs,
                omega_p=sol.omega_p,
                converged=sol.converged,
                iterations=sol.iterations,
                wall_time=sol.wall_time,
                torque_rotating=sol.torque("rotating"),
                message=sol.message,
                h=h,
                history=sol.history,
                solution=sol if keep_solutions else None,
            )
        )
        prev = sol if warm_start and sol.converged else None
    return out


#: The paper's two deep sweeps (Fig. 3D): split radius (m) -> (H_min, H_max) in m.
PAPER_DEEP_SWEEPS: dict[float, tuple[float, float]] = {95e-3: (48e-3, 78e-3), 65e-3: (40e-3, 52e-3)}


def paper_deep_sweeps(
    d: float = 1.2e-3,
    *,
    n_H: int | dict = 7,
    h: float | None = None,
    form: str = "pnas2013",
    options: SolverOptions | None = None,
    on_failure: str = "raise",
    **kwargs: Any,
) -> dict[float, list[DeepSplitBottomPoint]]:
    """Run the paper's two deep sweeps (Fig. 3D): ``Rs = 95 mm`` with H from 48 to 78 mm and
    ``Rs = 65 mm`` with H from 40 to 52 mm (``Ri = 0``, ``Ro = 105 mm``, ``d = 1.2 mm``).

    Parameters
    ----------
    d : float
        Grain diameter in m (default 1.2 mm).
    n_H : int or dict
        Number of equally spaced heights per sweep, endpoints included, >= 2 (default 7:
        steps of 5 mm and 2 mm); or a dict ``{Rs: n}``.
    h : float, optional
        Element size in m (default 0.25 d; a coarser one makes the sweeps affordable).
    form, options, on_failure, **kwargs
        Passed to :func:`deep_split_bottom_sweep`.

    Returns
    -------
    dict mapping Rs (m) to the list of points.
    """
    out = {}
    for Rs, (H0, H1) in PAPER_DEEP_SWEEPS.items():
        n = n_H.get(Rs, 7) if isinstance(n_H, dict) else n_H
        if isinstance(n, bool) or not isinstance(n, int) or n < 2:
            raise InputError(f"n_H must be an integer in [2, inf), got {n!r}")
        Hs = np.linspace(H0, H1, n)
        out[Rs] = deep_split_bottom_sweep(
            Rs,
            [float(H) for H in Hs],
            d,
            h=h,
            form=form,
            options=options,
            on_failure=on_failure,
            **kwargs,
        )
    return out


# ---------------------------------------------------------------------------------------------
@dataclass
class TorquePoint:
    """Torque of one shallow split-bottom solve: ``H`` (m), torques (N m) that the rotating and
    the fixed parts exert on the material (equal and opposite in steady flow), and the solve
    time (s)."""

    H: float
    torque_rotating: float
    torque_fixed: float
    iterations: int
    wall_time: float
    solution: Solution | None = field(default=None, repr=False)


def torque_vs_H(
    H_values: Sequence[float] | np.ndarray,
    d: float = 1.2e-3,
    *,
    Ri: float = 65e-3,
    Rs: float = 85e-3,
    Ro: float = 105e-3,
    Omega: float = 0.16,
    form: str = "pnas2013",
    material: Material = GLASS_BEADS,
    h: float | None = None,
    surcharge: float = Guards.surcharge,
    fluidity_floor: float = Guards.fluidity_floor,
    grad_eps: float = Guards.grad_eps,
    split_width: float = Guards.split_width,
    options: SolverOptions | None = None,
    keep_solutions: bool = False,
) -> list[TorquePoint]:
    """Torque (N m) on the rotating part (outer wall and outer floor) of the shallow
    split-bottom cell against the fill height, from ``Solution.torque("rotating")`` (the
    reaction of the momentum equation, MODEL.md §2).

    Parameters are those of :func:`~granular_fluidity.flows.split_bottom.solve_split_bottom` (SI units);
    ``H_values`` is a sequence of fill heights in m. Returns one :class:`TorquePoint` per H.
    The floor torques depend on the mesh with the sharp jump of omega at the split
    (``split_width = 0``, the default) and converge with ``split_width = 1``.
    """
    Hs = [check_positive(f"H_values[{k}]", H, unit="m") for k, H in enumerate(_as_list(H_values))]
    if not Hs:
        raise InputError("H_values must hold at least one height (m), got an empty sequence")
    opt = resolve_options(options)
    out = []
    for H in Hs:
        sol = solve_split_bottom(
            H,
            d,
            Ri=Ri,
            Rs=Rs,
            Ro=Ro,
            Omega=Omega,
            material=material,
            form=form,
            h=h,
            surcharge=surcharge,
            fluidity_floor=fluidity_floor,
            grad_eps=grad_eps,
            split_width=split_width,
            options=opt,
        )
        out.append(
            TorquePoint(
                H=H,
                torque_rotating=sol.torque("rotating"),
                torque_fixed=sol.torque("fixed"),
                iterations=sol.iterations,
                wall_time=sol.wall_time,
                solution=sol if keep_solutions else None,
            )
        )
    return out


def _as_list(values: Sequence[float] | np.ndarray) -> list:
    """A sequence of heights as a flat list (each element is validated by the caller)."""
    if isinstance(values, (str, bytes)):
        raise TypeError(f"H_values must be a sequence of numbers in m, got {values!r}")
    return list(np.atleast_1d(np.asarray(values, dtype=object)).ravel())
