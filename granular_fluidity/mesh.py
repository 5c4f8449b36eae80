"""Structured r-z (and 1-D z) meshes, and meshio export."""

from __future__ import annotations

import math

import numpy as np
from skfem import MeshLine, MeshQuad

__all__ = ["axis_nodes", "axis_count", "rz_mesh", "column_mesh"]


def _segments(a: float, b: float, h: float) -> int:
    """Number of elements of size at most ``h`` on ``[a, b]`` (at least one)."""
    return max(1, math.ceil((b - a) / h - 1e-9))


def axis_count(breakpoints: list[float], h: float) -> int:
    """Number of :func:`axis_nodes` (without building them)."""
    return 1 + sum(_segments(a, b, h) for a, b in zip(breakpoints[:-1], breakpoints[1:]))


def axis_nodes(breakpoints: list[float], h: float) -> np.ndarray:
    """Nodes along one axis with spacing at most ``h`` (m) and a node at every breakpoint."""
    pieces = []
    for a, b in zip(breakpoints[:-1], breakpoints[1:]):
        n = _segments(a, b, h)
        pieces.append(np.linspace(a, b, n + 1)[:-1])
    pieces.append(np.array([breakpoints[-1]]))
    return np.concatenate(pieces)


def rz_mesh(r_breaks: list[float], H: float, h: float) -> MeshQuad:
    """Tensor-product quadrilateral mesh of ``[r_breaks[0], r_breaks[-1]] x [0, H]`` with
    element size at most ``h`` (m); x is r, y is z."""
    r = axis_nodes(r_breaks, h)
    z = axis_nodes([0.0, H], h)
    return MeshQuad.init_tensor(r, z)


def column_mesh(depth: float, h: float) -> MeshLine:
    """1-D mesh of ``[0, depth]`` (z measured up from the fixed bottom) with spacing <= h."""
    return MeshLine(axis_nodes([0.0, depth], h))


def transfer(mesh_from, values: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Interpolate nodal values of a piecewise-(bi)linear field on a tensor-product mesh
    ``mesh_from`` (a :func:`rz_mesh` or :func:`column_mesh`) to ``points`` (shape (dim, n)).
    Exact for the Q1/P1 interpolant; used to start a fine solve from a coarse one."""
    from scipy.interpolate import RegularGridInterpolator

    p = mesh_from.p
    if p.shape[0] == 1:
        k = np.argsort(p[0])
        return np.interp(points[0], p[0][k], values[k])
    xs, ix = np.unique(p[0], return_inverse=True)
    ys, iy = np.unique(p[1], return_inverse=True)
    if xs.size * ys.size != p.shape[1]:
        raise ValueError("transfer needs a tensor-product mesh")
    grid = np.empty((xs.size, ys.size))
    grid[ix, iy] = values
    f = RegularGridInterpolator((xs, ys), grid, method="linear", bounds_error=False, fill_value=None)
    return f(np.column_stack([np.clip(points[0], xs[0], xs[-1]), np.clip(points[1], ys[0], ys[-1])]))
