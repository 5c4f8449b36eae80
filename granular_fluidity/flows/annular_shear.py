"""Annular shear (Fig. 4A): a layer between a rotating inner wall and a fixed outer wall, the
velocity profile against distance from the inner wall in grain diameters and its exponential
decay length (:mod:`granular_fluidity.results.decay_length`). All inputs and outputs are SI
(m, s, Pa, N m), except the profiles and decay lengths, given in grain diameters as the paper
plots them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._validate import (
    check_positive,
    check_range,
)
from ..cells.annular import AnnularCell
from ..model.guards import Guards
from ..model.materials import GLASS_BEADS, GRAVITY, Material
from ..results.decay_length import check_window, fit_decay_length
from ..results.solution import Solution
from ..solve.options import SolverOptions
from .arguments import resolve_h
from .split_bottom import solve_cell

__all__ = ["ANNULAR_SHEAR_OMEGA", "AnnularShearResult", "solve_annular_shear"]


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

    def to_dict(self) -> dict:
        """The record of the flow: the solution's
        :meth:`~granular_fluidity.results.solution.Solution.to_dict`, the torque on the inner
        wall (N m), the decay lengths (d) and their fit window, and the two profiles (distance
        from the inner wall in d, ``v_theta / (Omega Ri)``)."""
        return {
            **self.solution.to_dict(),
            "torque_inner_wall_Nm": self.solution.torque("rotating"),
            "decay_length_mid_d": self.decay_length,
            "decay_length_surface_d": self.decay_length_surface,
            "fit_window_v_over_wall_speed": list(self.fit_window),
            "distance_from_inner_wall_mid_d": self.x_mid,
            "v_over_wall_speed_mid": self.v_mid,
            "distance_from_inner_wall_surface_d": self.x_surface,
            "v_over_wall_speed_surface": self.v_surface,
        }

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
    guards: Guards | None = None,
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
    guards : Guards, optional
        The regularizations (default ``Guards()``), see
        :class:`~granular_fluidity.model.guards.Guards`; ``split_width`` changes nothing here
        (no two rough boundaries of different rates meet in this cell).
    G : float
        Gravitational acceleration in m/s^2, > 0 (default 9.81).
    options : SolverOptions, optional
        Solver options (default: :class:`SolverOptions` defaults).
    fit_window : (float, float)
        Normalized-velocity window of the decay-length fits (default (1e-3, 0.5)).

    Returns
    -------
    AnnularShearResult
    """
    check_window(fit_window)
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
    sol = solve_cell(
        cell, d, material=material, form=form, h=h_eff, guards=guards, options=options, G=G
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
