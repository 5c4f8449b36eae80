"""The cross-section of a chute (:func:`chute`): a planar rectangle of material on a rough
base between two side walls, free on top, meshed as a tensor product of nodes across and
through it, with the nodes through the layer graded at the base (:func:`graded_nodes`) for
the steep fall of ln g where g = 0 is approached there.

The flow is along the chute, down a slope: ``x`` across (0 to ``width``), ``z`` normal to
the base (0 to ``depth``). The slope's angle enters the discretization, not the cell
(:func:`~granular_fluidity.fem.discretize_mesh.discretize_mesh_cell`, ``theta``). No
gmsh is needed: the mesh is scikit-fem's ``init_tensor``. All lengths in m, the velocity
scale in m/s.
"""

from __future__ import annotations

import math

import numpy as np
from skfem import MeshQuad1, MeshTri1

from .._validate import MAX_NODES, InputError, check_bool, check_choice, check_positive
from ..model.materials import GRAVITY
from .mesh_cell import MeshCell

__all__ = ["BASE_GRADING", "CHUTE_WALLS", "chute", "graded_nodes"]

#: The side walls of a chute: rough (no slip, u = 0) or smooth (no traction).
CHUTE_WALLS: tuple[str, ...] = ("rough", "smooth")

#: Ratio of consecutive element sizes of :func:`graded_nodes`, from the first size at the base
#: up to the uniform one. Where g = 0 is approached at the base (the Robin guard of length l,
#: docs/model.md) ln g falls by ``ln(1 + z / l)``; over the k-th element it changes by about
#: ``ln(ratio)``, which linear elements in s resolve. Measured on the inclined column
#: (tests/test_incline_column.py, 24 degrees, H = 20 d, h = d/40): the surface velocity's
#: error 1.8e-4 with 1.1 and 7e-5 with 1.03 (pnas2013), 7.8e-5 and 1.9e-5 (dynamic2014).
BASE_GRADING: float = 1.03


def graded_nodes(length: float, h: float, first: float | None = None) -> np.ndarray:
    """Nodes of ``[0, length]`` (m), increasing, spacing at most ``h``: uniform, or with
    ``first`` (m, below h) elements growing from ``first`` at 0 by :data:`BASE_GRADING`
    until they reach the uniform spacing."""
    if first is None or first >= h:
        n = max(1, math.ceil(length / h - 1e-9))
        return np.linspace(0.0, length, n + 1)
    z = [0.0]
    step = first
    while step < h and z[-1] + step < length:
        z.append(z[-1] + step)
        step *= BASE_GRADING
    n = max(1, math.ceil((length - z[-1]) / h - 1e-9))
    return np.concatenate([np.array(z[:-1]), np.linspace(z[-1], length, n + 1)])


def chute(
    width: float,
    depth: float,
    *,
    walls: str = "rough",
    d: float | None = None,
    h: float | None = None,
    V: float | None = None,
    base_first: float | None = None,
    quads: bool = True,
) -> MeshCell:
    """The cross-section ``[0, width] x [0, depth]`` of a chute: rough base, side walls rough
    or smooth, free top.

    Parameters
    ----------
    width, depth : float
        Width across the chute and depth of the layer (normal to the base) in m, > 0.
    walls : {"rough", "smooth"}
        The side walls: rough (no slip) or smooth (no traction; with them the flow is the
        infinite layer's, uniform across).
    d : float, optional
        Grain diameter in m, > 0: the default element size ``h = d`` and velocity scale
        ``V = sqrt(G d)``.
    h : float, optional
        Element size in m, > 0, at most half of ``width`` and ``depth`` (default ``d``).
    V : float, optional
        The velocity scale in m/s, > 0, of ``u = v / V`` (default ``sqrt(G d)``, as the
        inclined column's).
    base_first : float, optional
        The first element's size through the layer at the base, m, in (0, h): the nodes
        through the layer are graded from it (:func:`graded_nodes`). Default None: uniform.
    quads : bool
        Quadrilaterals (default) or triangles (each quadrilateral cut in two).

    Returns
    -------
    MeshCell
        Planar, rate ``V``; tags ``"base"`` (z = 0, rough, u = 0), ``"wall_left"`` (x = 0) and
        ``"wall_right"`` (x = width), rough at u = 0 or smooth, ``"top"`` (free surface).
    """
    width = check_positive("width", width, unit="m")
    depth = check_positive("depth", depth, unit="m")
    check_choice("walls", walls, CHUTE_WALLS)
    quads = check_bool("quads", quads)
    if h is None:
        if d is None:
            raise InputError("give the element size h (m) or the grain diameter d (m)")
        h = check_positive("d", d, unit="m")
    h = check_positive("h", h, unit="m")
    if h > min(width, depth) / 2:
        raise InputError(
            f"h must be in (0, {min(width, depth) / 2:.6g}] m, half the smaller of width and "
            f"depth, got {h!r}"
        )
    if V is None:
        if d is None:
            raise InputError("give the velocity scale V (m/s) or the grain diameter d (m)")
        V = math.sqrt(GRAVITY * check_positive("d", d, unit="m"))
    V = check_positive("V", V, unit="m/s")
    if base_first is not None:
        base_first = check_positive("base_first", base_first, unit="m")
    x = graded_nodes(width, h)
    z = graded_nodes(depth, h, base_first)
    if x.size * z.size > MAX_NODES:
        raise InputError(
            f"the chute would have {x.size * z.size} mesh nodes, more than {MAX_NODES}: use "
            "a larger h"
        )
    mesh = (MeshQuad1 if quads else MeshTri1).init_tensor(x, z)
    tol = 1e-9 * max(width, depth)
    mesh = mesh.with_boundaries(
        {
            "base": lambda p: np.abs(p[1]) < tol,
            "top": lambda p: np.abs(p[1] - depth) < tol,
            "wall_left": lambda p: np.abs(p[0]) < tol,
            "wall_right": lambda p: np.abs(p[0] - width) < tol,
        }
    )
    wall = ("rough", 0.0) if walls == "rough" else "smooth"
    conditions = {"base": ("rough", 0.0), "top": "free_surface", "wall_left": wall,
                  "wall_right": wall}  # fmt: skip
    return MeshCell(mesh, conditions, kind="planar", rate=V)
