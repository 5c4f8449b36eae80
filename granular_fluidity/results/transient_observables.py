"""What a flow in time gives at each saved time, from its nodal states: the rates of change,
the reactions of the full momentum residual at the walls (stress and inertia), the torques or
forces on the moving boundaries, the power put in at the walls, the dissipated power and the
energies they integrate to.

The discrete balance. The integrator solves, at each step's end ``t_k`` and on the free
velocity nodes, ``r = R_u(u_k, s_k) + M_u du/dt = 0``, with ``R_u`` the steady momentum
residual (:func:`~granular_fluidity.fem.forms.residual`, linear in u: ``R_u = K(s) u``), ``M_u``
the mass matrix (:func:`~granular_fluidity.solve.time_step.mass_matrices`) and ``du/dt`` the
BDF derivative of the step. At the Dirichlet (wall) nodes ``r`` is the reaction: the force the
wall exerts on the material next to it, which carries both the stress and the inertia of that
material. Multiplying by ``u_k`` and summing over all nodes::

    c u_D . r_D   =   c u . K u   +   c u . M_u du/dt
    (input power)     (dissipated)    (rate of kinetic energy)

with ``c`` the power factor (:class:`CellScales`). It holds at every saved state of a run that
saves each step (the default), to the Newton tolerance of the free rows. Only the stress does
work: the dissipated power is ``int sigma : D dV = int (P / g_e) gamma_dot^2 dV`` (``g_e`` the
fluidity the momentum equation sees, ``g`` plus the fluidity floor of the guards), and the
fluidity equation has no power. The torques of a
:class:`~granular_fluidity.results.solution.Solution` snapshot are those of the stress alone
(``K u`` at the wall nodes); they differ from the reaction while the flow accelerates.

The rates ``du/dt`` at the saved times (:func:`saved_rates`): where the saved times are the
integrator's own steps (every accepted step saved, detected from the step records) they are
the integrator's formulas, backward Euler on the first two saved steps (the first step's two
half steps) and the variable-step BDF2 formula after; otherwise (``save_times`` given) the
derivative of the quadratic through three neighbouring saved states, whose error grows with
the spacing of the saved times.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.integrate import cumulative_trapezoid

from ..cells.annular import AnnularCell
from ..fem import forms
from ..fem.forms import Discretization
from ..solve.time_step import bdf_coefficients, mass_matrices

__all__ = [
    "CellScales",
    "cell_scales",
    "cumulative_energy",
    "dissipated_power",
    "momentum_reactions",
    "saved_rates",
    "steps_are_saved",
]


@dataclass(frozen=True)
class CellScales:
    """How the nodal reactions of one cell become forces and powers, and their units.

    Attributes
    ----------
    kind : str
        ``"annular"`` (an annular cell), ``"axisymmetric"`` (an axisymmetric mesh cell),
        ``"planar"`` (a planar mesh cell) or ``"column"`` (the linear-shear column).
    force : float
        Reaction to torque or force: ``2 pi`` (axisymmetric, the reaction is per radian) or 1.
    rate : float
        The cell's rate: Omega (rad/s) or V (m/s), the speed the normalized u is a fraction of.
    force_unit, power_unit, energy_unit : str
        ``"N m"``, ``"W"``, ``"J"`` (axisymmetric: the whole ring); ``"N/m"``, ``"W/m"``,
        ``"J/m"`` (planar mesh cell, per unit length along the flow); ``"Pa"``, ``"W/m^2"``,
        ``"J/m^2"`` (column, per unit area of the plate).
    key : str
        The unit suffix of the force in record keys: ``"Nm"``, ``"N_per_m"`` or ``"Pa"``.
    """

    kind: str
    force: float
    rate: float
    force_unit: str
    power_unit: str
    energy_unit: str
    key: str

    @property
    def power(self) -> float:
        """The power factor ``c``: ``force * rate`` (``u_D . r_D`` times it is the power)."""
        return self.force * self.rate

    @property
    def axisymmetric(self) -> bool:
        """Whether the cell turns about an axis (its forces are torques)."""
        return self.kind in ("annular", "axisymmetric")


def cell_scales(disc: Discretization, cell: AnnularCell | None, mesh_cell: Any) -> CellScales:
    """The :class:`CellScales` of ``disc``: an annular ``cell``, a ``mesh_cell`` (a
    :class:`~granular_fluidity.cells.mesh_cell.MeshCell`, its ``kind`` and ``rate``), or
    neither (the column, whose rate is its momentum weight V)."""
    if cell is not None:
        return CellScales("annular", 2.0 * math.pi, cell.Omega, "N m", "W", "J", "Nm")
    if mesh_cell is not None and mesh_cell.kind == "axisymmetric":
        return CellScales("axisymmetric", 2.0 * math.pi, mesh_cell.rate, "N m", "W", "J", "Nm")
    if mesh_cell is not None:
        return CellScales("planar", 1.0, mesh_cell.rate, "N/m", "W/m", "J/m", "N_per_m")
    rate = float(np.max(np.abs(disc.w_m)))
    return CellScales("column", 1.0, rate, "Pa", "W/m^2", "J/m^2", "Pa")


def steps_are_saved(t: np.ndarray, steps: list) -> bool:
    """Whether the saved times ``t`` are the ends of the integrator's accepted steps (the
    first step's two half steps, then each BDF2 step), from the step records (``t``, ``h``,
    ``order``, ``accepted``) of :class:`~granular_fluidity.solve.transient.TransientRun`."""
    ends: list[float] = []
    for rec in steps:
        if not rec.get("accepted"):
            continue
        if rec.get("order") == 1:
            ends += [rec["t"] + 0.5 * rec["h"], rec["t"] + rec["h"]]
        else:
            ends.append(rec["t"] + rec["h"])
    return len(ends) == len(t) - 1 and bool(np.allclose(ends, t[1:], rtol=1e-12, atol=0.0))


def _quadratic_slope(ts: np.ndarray, tau: float) -> np.ndarray:
    """The weights of the derivative at ``tau`` of the polynomial through the times ``ts``."""
    n = ts.size
    out = np.zeros(n)
    for i in range(n):
        for m in range(n):
            if m == i:
                continue
            w = 1.0 / (ts[i] - ts[m])
            for j in range(n):
                if j not in (i, m):
                    w *= (tau - ts[j]) / (ts[i] - ts[j])
            out[i] += w
    return out


def saved_rates(t: np.ndarray, u: np.ndarray, bdf: bool) -> np.ndarray:
    """``du/dt`` (1/s) at the saved times, shape of ``u`` ``(len(t), N)``.

    ``bdf``: the saved states are the integrator's steps (:func:`steps_are_saved`), and the
    rates are its formulas: at ``t_1`` and ``t_2`` backward Euler, after them the
    variable-step BDF2 derivative (:func:`~granular_fluidity.solve.time_step.bdf_coefficients`);
    at ``t_0`` the first step's backward-Euler rate. Otherwise, the derivative of the quadratic
    through the saved state and its two neighbours (one-sided at both ends; linear with two
    saved states)."""
    n = len(t)
    du = np.zeros_like(u)
    if n < 2:
        return du
    if bdf:
        for k in range(1, n):
            h = t[k] - t[k - 1]
            if k <= 2:
                du[k] = (u[k] - u[k - 1]) / h
            else:
                a0, a1, a2 = bdf_coefficients(h, t[k - 1] - t[k - 2])
                du[k] = (a0 * u[k] + a1 * u[k - 1] + a2 * u[k - 2]) / h
        du[0] = du[1]
        return du
    for k in range(n):
        lo = min(max(k - 1, 0), max(n - 3, 0))
        idx = np.arange(lo, min(lo + 3, n))
        w = _quadratic_slope(t[idx], float(t[k]))
        du[k] = w @ u[idx]
    return du


def momentum_reactions(
    disc: Discretization, u: np.ndarray, s: np.ndarray, du: np.ndarray | None
) -> np.ndarray:
    """The full momentum residual ``R_u(u, s) + M_u du/dt`` at every node and saved time
    (shape of ``u``): the stress part alone with ``du`` None. At the wall nodes it is the
    reaction, per radian in an axisymmetric cell (N m per radian; N/m in a planar mesh cell;
    Pa in the column), zero to the Newton tolerance elsewhere when ``du`` is the integrator's
    own derivative."""
    out = np.array([forms.residual(disc, uk, sk)[0] for uk, sk in zip(u, s)])
    if du is not None:
        mass = mass_matrices(disc, np.arange(0)).uu
        out += np.asarray((mass @ du.T).T)
    return out


def dissipated_power(
    disc: Discretization, u: np.ndarray, s: np.ndarray, scales: CellScales
) -> np.ndarray:
    """``int sigma : D dV = int (P / g_e) gamma_dot^2 dV`` at each saved state (W in an
    axisymmetric cell, W/m in a planar mesh cell, W/m^2 in the column), by the quadrature of
    the weak forms: ``c int eta w_m |grad u|^2`` with ``eta = P / g_e`` the viscosity of the
    momentum equation (``g_e = g + g_floor``) and ``c`` the power factor. The shear rate here
    is the true ``c |grad u|`` (not rounded by ``grad_eps``: that guard shapes the fluidity
    equation only)."""
    dx = disc.basis.dx
    out = np.empty(len(u))
    for k, (uk, sk) in enumerate(zip(u, s)):
        q = forms.quad_state(disc, uk, sk)
        out[k] = scales.power * float(np.sum(q.eta * disc.w_m * np.sum(q.gu * q.gu, axis=0) * dx))
    return out


def cumulative_energy(t: np.ndarray, power: np.ndarray) -> np.ndarray:
    """The running integral of ``power`` over the saved times ``t`` by the trapezoidal rule
    (0 at ``t[0]``). On a run that saves every step, its error is second order in the step:
    halving the steps quarters it (tests/test_transient_results.py)."""
    if len(t) < 2:
        return np.zeros(len(t))
    return np.asarray(cumulative_trapezoid(power, t, initial=0.0))
