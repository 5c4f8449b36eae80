"""Steady flow in a :class:`~granular_fluidity.cells.mesh_cell.MeshCell`
(:func:`solve_mesh_cell`): nested iteration on uniformly refined meshes."""

from __future__ import annotations

import math
from collections.abc import Mapping

from .._validate import check_instance, check_int
from ..cells.mesh_cell import MeshCell
from ..fem.discretize_mesh import check_element, discretize_mesh_cell
from ..fem.forms import Discretization
from ..model.guards import Guards
from ..model.materials import GLASS_BEADS, GRAVITY, Material
from ..results.solution import Solution
from ..solve.options import SolverOptions
from ..solve.sequenced import solve_sequenced
from .arguments import check_solve_args

__all__ = ["mesh_cell_params", "solve_mesh_cell"]


def solve_mesh_cell(
    cell: MeshCell,
    d: float,
    *,
    material: Material = GLASS_BEADS,
    form: str = "pnas2013",
    element: str | None = None,
    refine: int = 0,
    guards: Guards | None = None,
    options: SolverOptions | None = None,
    G: float = GRAVITY,
    theta: float | None = None,
    fluidity_robin: Mapping[str, float] | None = None,
) -> Solution:
    """Steady flow in a :class:`MeshCell`.

    The finest mesh is ``cell.mesh`` refined ``refine`` times. Nested iteration
    (:func:`~granular_fluidity.solve.sequenced.solve_sequenced`): ``options.coarse_levels`` coarser
    levels are solved first, each the cell's mesh refined fewer times (the cell's own mesh is
    the coarsest available, so at most ``refine`` coarse levels run), and each finer solve
    starts from the coarser solution interpolated by :func:`~granular_fluidity.fem.mesh.transfer`.

    Parameters
    ----------
    cell : MeshCell
    d : float
        Grain diameter in m, > 0.
    material, form, element, guards, G, theta, fluidity_robin
        As :func:`~granular_fluidity.fem.discretize_mesh.discretize_mesh_cell` (``theta``: a
        planar cross-section on a slope, gravity along the flow; ``fluidity_robin``: the
        tags with the Robin guard of g = 0).
    refine : int
        Uniform refinements of the cell's mesh for the final solve, in [0, 8].
    options : SolverOptions, optional

    Returns
    -------
    Solution
        With ``mesh_cell`` set: fields, ``boundary_torques()`` per rough tag (N m for
        axisymmetric cells, N/m for planar ones), ``surface_profile()`` along the free surface,
        ``fit_erf()``.
    """
    check_instance("cell", cell, MeshCell)
    d, guards, options, G = check_solve_args(d, material, form, guards, options, G)
    name = check_element(cell, element)
    refine = check_int("refine", refine, 0, 8)
    h0 = cell.h
    h = h0 / 2**refine

    def build(hk: float) -> Discretization:
        level = refine - round(math.log2(hk / h))
        return discretize_mesh_cell(
            cell, material, d, element=name, form=form, guards=guards, G=G, refine=level,
            theta=theta, fluidity_robin=fluidity_robin,
        )  # fmt: skip

    # solve_sequenced skips a coarse level k when min_extent / (h 2^k) < 4: this extent admits
    # exactly the levels k <= refine (the cell's own mesh and finer)
    min_extent = 4.0 * h0 * (1.0 + 1e-9)
    disc, result = solve_sequenced(build, h, min_extent, options)
    params = mesh_cell_params(cell, d, h, form, name, refine, guards)
    if theta is not None:
        params["theta_rad"] = float(theta)
    return Solution(disc, result, mesh_cell=cell, params=params)


def mesh_cell_params(
    cell: MeshCell, d: float, h: float, form: str, element: str, refine: int, guards: Guards
) -> dict:
    """The inputs of a flow in the mesh ``cell`` as its records hold them (SI units, the units
    in the key names; ``h`` the element size of the finest level, ``element`` its name)."""
    return {
        "d_m": d,
        "h_m": h,
        "form": form,
        "element": element,
        "kind": cell.kind,
        "rate": cell.rate,
        "refine": refine,
        "surcharge": guards.surcharge,
        "fluidity_floor": guards.fluidity_floor,
        "grad_eps": guards.grad_eps,
    }
