"""Linear shear with gravity (Fig. 4B, Methods): a planar column under a moving rough plate,
the velocity profile against depth in grain diameters and its exponential decay length
(:mod:`granular_fluidity.results.decay_length`). All inputs and outputs are SI (m, s, Pa),
except the profiles and decay lengths, given in grain diameters as the paper plots them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._validate import (
    InputError,
    check_choice,
    check_column_h,
    check_instance,
    check_positive,
    check_range,
)
from ..fem.discretize import discretize_column
from ..model.guards import Guards
from ..model.materials import GLASS_BEADS, GRAVITY, Material
from ..model.rheology import FORMS
from ..results.decay_length import check_window, fit_decay_length
from ..results.solution import Solution
from ..solve.coupled import solve_coupled
from ..solve.options import SolverOptions
from .arguments import resolve_guards, resolve_options

__all__ = [
    "LINEAR_SHEAR_P_TOP",
    "LINEAR_SHEAR_V",
    "LinearShearResult",
    "column_params",
    "linear_shear_args",
    "solve_linear_shear",
]

#: Default plate pressure of linear shear, in units of ``phi rho_s G d`` (the authors' public
#: input file for this case).
LINEAR_SHEAR_P_TOP: float = 6.67

#: Default plate speed of linear shear, in units of ``sqrt(G d)`` (slow, quasi-static flow).
LINEAR_SHEAR_V: float = 1e-3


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

    def to_dict(self) -> dict:
        """The record of the flow: the solution's
        :meth:`~granular_fluidity.results.solution.Solution.to_dict`, the shear stress (Pa),
        the stress ratio at the plate, the decay length (d) and its fit window, and the
        profiles through the depth (depth below the plate in d, v/V, g in 1/s, mu, P in Pa)."""
        return {
            **self.solution.to_dict(),
            "tau_Pa": self.tau,
            "mu_plate": self.mu_plate,
            "decay_length_d": self.decay_length,
            "fit_window_v_over_V": list(self.fit_window),
            "depth_below_plate_d": self.y,
            "v_over_V": self.v,
            "g_per_s": self.g,
            "mu": self.mu,
            "P_Pa": self.P,
        }


def column_params(
    depth: float, d: float, h: float, V: float, p_top: float, G: float, form: str, guards: Guards
) -> dict:
    """The inputs of a flow in the linear-shear column as its records hold them (SI units,
    the units in the key names)."""
    return {
        "case": "linear_shear",
        "depth_m": depth,
        "d_m": d,
        "h_m": h,
        "V_m_s": V,
        "p_top_Pa": p_top,
        "G_m_s2": G,
        "form": form,
        "fluidity_floor": guards.fluidity_floor,
        "grad_eps": guards.grad_eps,
    }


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
    guards: Guards | None = None,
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
    guards : Guards, optional
        The regularizations (default ``Guards()``), see
        :class:`~granular_fluidity.model.guards.Guards`: the fluidity floor and the gradient
        rounding act; the surcharge and the split width do not (the plate carries its own
        load, and the column has no junction of rough boundaries).
    options : SolverOptions, optional
        Solver options.
    fit_window : (float, float)
        Velocity window of the decay-length fit.
    """
    check_window(fit_window)
    depth, d, p_top, V, G, h = linear_shear_args(depth, d, p_top, V, G, material, form, h)
    opt = resolve_options(options)
    guards = resolve_guards(guards)
    disc = discretize_column(
        depth, material, d, h=h, V=V, p_top=p_top, G=G, form=form, guards=guards
    )
    result = solve_coupled(disc, opt)
    params = column_params(depth, d, h, V, p_top, G, form, guards)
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


def linear_shear_args(
    depth: float,
    d: float,
    p_top: float | None,
    V: float | None,
    G: float,
    material: Material,
    form: str,
    h: float | None,
) -> tuple[float, float, float, float, float, float]:
    """The single validation of the column's arguments (:func:`solve_linear_shear`, and the
    flow in time of :mod:`granular_fluidity.flows.transient`), with the defaults resolved:
    returns ``(depth, d, p_top, V, G, h)`` (SI)."""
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
    h = check_column_h(min(depth / 100.0, 0.25 * d) if h is None else h, depth, "the depth")
    return depth, d, p_top, V, G, h
