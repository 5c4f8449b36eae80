"""Steady flow down a chute between side walls (:func:`solve_chute`): the cross-section of
:func:`~granular_fluidity.cells.chute.chute` with gravity along the flow, solved by the
mesh-cell solve (:func:`~granular_fluidity.flows.mesh_cells.solve_mesh_cell`, ``theta``).

The base is rough (u = 0) with the fluidity condition ``base`` of the inclined layer:
``"zero_flux"`` (the default here: the package's condition at every wall, natural) or
``"dirichlet"`` (g = 0 through the Robin guard ``base_length``, on nodes graded at the
base). The side walls have zero fluidity flux. With smooth walls the flow is the infinite
layer's (:func:`~granular_fluidity.flows.incline.solve_incline`) at every ``x``; between rough
walls the wall drag slows the flow within a few cooperativity lengths of each wall. All
inputs and outputs are SI (m, s, radians).
"""

from __future__ import annotations

import math

from .._validate import check_positive
from ..cells.chute import chute
from ..fem.discretize import INCLINE_BASE_LENGTH
from ..model.guards import Guards
from ..model.materials import GLASS_BEADS, GRAVITY, Material
from ..results.solution import Solution
from ..solve.options import SolverOptions
from .incline import check_theta
from .incline_column import check_base
from .mesh_cells import solve_mesh_cell

__all__ = ["solve_chute"]


def solve_chute(
    theta: float,
    width: float,
    depth: float,
    d: float,
    *,
    walls: str = "rough",
    base: str = "zero_flux",
    material: Material = GLASS_BEADS,
    form: str = "pnas2013",
    element: str | None = None,
    h: float | None = None,
    refine: int = 0,
    V: float | None = None,
    guards: Guards | None = None,
    options: SolverOptions | None = None,
    G: float = GRAVITY,
    base_length: float = INCLINE_BASE_LENGTH,
) -> Solution:
    """Steady flow down a chute of ``width`` between side walls, a layer ``depth`` deep on a
    rough base inclined at ``theta``.

    Parameters
    ----------
    theta : float
        Inclination in radians, in (0, pi/2).
    width, depth, d : float
        Chute width, layer depth (normal to the base) and grain diameter, m, > 0.
    walls : {"rough", "smooth"}
        The side walls (:func:`~granular_fluidity.cells.chute.chute`).
    base : {"zero_flux", "dirichlet"}
        The fluidity condition at the base (default ``"zero_flux"``); ``"dirichlet"`` grades
        the nodes through the layer from ``base_length d`` at the base.
    material, form, element, refine, guards, options, G
        As :func:`~granular_fluidity.flows.mesh_cells.solve_mesh_cell`.
    h : float, optional
        Element size of the cell's mesh in m (default ``d``, for the quadratic elements).
    V : float, optional
        The velocity scale in m/s (default ``sqrt(G d)``): ``solution.omega`` is ``v / V``.
    base_length : float
        The Robin guard of g = 0 in grain diameters, in (0, 0.1] (default 1e-4), with
        ``base="dirichlet"``.

    Returns
    -------
    Solution
        On the chute's mesh cell (``solution.mesh_cell``); ``value_at`` samples it.
    """
    theta = check_theta(theta)
    base_length = check_base(base, base_length)
    d = check_positive("d", d, unit="m")
    G = check_positive("G", G, unit="m/s^2")
    first = base_length * d if base == "dirichlet" else None
    V = math.sqrt(G * d) if V is None else V
    cell = chute(width, depth, walls=walls, d=d, h=h, V=V, base_first=first)
    robin = {"base": base_length * d} if base == "dirichlet" else None
    return solve_mesh_cell(
        cell, d, material=material, form=form, element=element, refine=refine, guards=guards,
        options=options, G=G, theta=theta, fluidity_robin=robin,
    )  # fmt: skip
