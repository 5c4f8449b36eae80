"""Structured r-z (and 1-D z) meshes, and the transfer of fields between meshes."""

from __future__ import annotations

import math
from itertools import pairwise
from typing import Any

import numpy as np
import scipy.sparse as sp
from skfem import Basis, MeshLine, MeshQuad, MeshQuad1, MeshTri1

__all__ = [
    "axis_nodes",
    "axis_count",
    "rz_mesh",
    "column_mesh",
    "transfer",
    "locate",
    "probe_matrix",
]


def _segments(a: float, b: float, h: float) -> int:
    """Number of elements of size at most ``h`` on ``[a, b]`` (at least one)."""
    return max(1, math.ceil((b - a) / h - 1e-9))


def axis_count(breakpoints: list[float], h: float) -> int:
    """Number of :func:`axis_nodes` (without building them)."""
    return 1 + sum(_segments(a, b, h) for a, b in pairwise(breakpoints))


def axis_nodes(breakpoints: list[float], h: float) -> np.ndarray:
    """Nodes along one axis with spacing at most ``h`` (m) and a node at every breakpoint."""
    pieces = []
    for a, b in pairwise(breakpoints):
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


def _lagrange_element(mesh_from: Any, n: int) -> Any:
    """The scalar Lagrange element of ``mesh_from`` with ``n`` degrees of freedom (linear or
    quadratic), or a ValueError."""
    from skfem import (
        ElementLineP1,
        ElementLineP2,
        ElementQuad1,
        ElementQuad2,
        ElementTriP1,
        ElementTriP2,
        MeshLine1,
        MeshQuad1,
        MeshTri1,
    )

    nv, nf, ne = mesh_from.nvertices, mesh_from.nfacets, mesh_from.nelements
    table = {
        MeshTri1: ((ElementTriP1, nv), (ElementTriP2, nv + nf)),
        MeshQuad1: ((ElementQuad1, nv), (ElementQuad2, nv + nf + ne)),
        MeshLine1: ((ElementLineP1, nv), (ElementLineP2, nv + ne)),
    }
    for elem, size in table.get(type(mesh_from), ()):
        if size == n:
            return elem()
    raise ValueError(
        f"transfer: {n} values match no linear or quadratic Lagrange element on "
        f"this {type(mesh_from).__name__} ({nv} vertices)"
    )


def transfer(
    mesh_from: Any,
    values: np.ndarray,
    points: np.ndarray,
    element: Any = None,
) -> np.ndarray:
    """Interpolate a finite-element field on ``mesh_from`` to ``points`` (shape (dim, n), m).

    ``values`` are the degrees of freedom of ``element`` on ``mesh_from`` (a skfem element;
    by default the linear or quadratic Lagrange element whose number of degrees of freedom
    matches ``values``: P1/P2 on triangles and segments, Q1/Q2 on quadrilaterals). Exact for
    that interpolant, so the transfer of a coarse solution to the nodes of a uniformly refined
    mesh is the coarse field itself; used to start a fine solve from a coarse one.

    Linear fields on a tensor-product mesh (a :func:`rz_mesh` or :func:`column_mesh`) take a
    fast path (grid interpolation; points outside the box are clamped to it). Otherwise each
    point is located in an element (skfem's element finder) and the basis evaluated there;
    a point outside the mesh (by more than round-off, see :func:`locate`) is a ValueError.
    """
    from skfem import Basis, MeshLine1, MeshQuad1

    values = np.asarray(values, dtype=float)
    points = np.asarray(points, dtype=float)
    p = mesh_from.p
    linear = element is None and values.shape[0] == mesh_from.nvertices
    if linear and p.shape[0] == 1 and isinstance(mesh_from, MeshLine1):
        k = np.argsort(p[0])
        return np.interp(points[0], p[0][k], values[k])
    if linear and type(mesh_from) is MeshQuad1:
        from scipy.interpolate import RegularGridInterpolator

        xs, ix = np.unique(p[0], return_inverse=True)
        ys, iy = np.unique(p[1], return_inverse=True)
        if xs.size * ys.size == p.shape[1] and mesh_from.nelements == (xs.size - 1) * (ys.size - 1):
            grid = np.empty((xs.size, ys.size))
            grid[ix, iy] = values
            f = RegularGridInterpolator(
                (xs, ys), grid, method="linear", bounds_error=False, fill_value=None
            )
            return f(
                np.column_stack(
                    [np.clip(points[0], xs[0], xs[-1]), np.clip(points[1], ys[0], ys[-1])]
                )
            )
    elem = _lagrange_element(mesh_from, values.shape[0]) if element is None else element
    basis = Basis(mesh_from, elem)
    if basis.N != values.shape[0]:
        raise ValueError(
            f"transfer: {values.shape[0]} values for an element with {basis.N} degrees of freedom"
        )
    return probe_matrix(basis, points, what="transfer") @ values


def locate(
    mesh: MeshTri1 | MeshQuad1, points: np.ndarray, *, tol: float = 1e-8, what: str = "locate"
) -> tuple[np.ndarray, np.ndarray]:
    """The element containing each of ``points`` (shape (2, n), m) in a triangle or
    quadrilateral mesh, and the reference coordinates there.

    Each point is tested against the triangles (a quadrilateral: its two halves) with the
    nearest centroids (up to 16); it is inside one when its barycentric coordinates are
    >= ``-tol``, so a point on a slanted boundary that round-off put just outside is still
    found. Of several candidates the one it is deepest inside wins. Returns ``(cells, X)``,
    ``X`` of shape (2, n, 1) as skfem's ``mapping.invF`` gives; a point outside the mesh by
    more than ``tol`` is a ValueError naming it.
    """
    from scipy.spatial import cKDTree
    from skfem import MeshTri1

    points = np.asarray(points, dtype=float)
    n = points.shape[1]
    tri = isinstance(mesh, MeshTri1)
    tmesh = mesh if tri else mesh.to_meshtri()  # quad k -> triangles k and k + nelements
    p, t = tmesh.p, tmesh.t
    k = min(16, tmesh.nelements)
    _, cand = cKDTree(np.mean(p[:, t], axis=1).T).query(points.T, k)
    cand = np.asarray(cand).reshape(n, k)
    a, b, c = (p[:, t[i]] for i in range(3))
    best = np.full(n, -np.inf)
    cells = np.zeros(n, dtype=np.int64)
    for j in range(k):
        e = cand[:, j]
        v1, v2, w = b[:, e] - a[:, e], c[:, e] - a[:, e], points - a[:, e]
        det = v1[0] * v2[1] - v1[1] * v2[0]
        l1 = (w[0] * v2[1] - w[1] * v2[0]) / det
        l2 = (v1[0] * w[1] - v1[1] * w[0]) / det
        depth = np.minimum(np.minimum(l1, l2), 1.0 - l1 - l2)
        better = depth > best
        best[better] = depth[better]
        cells[better] = e[better]
    out = np.flatnonzero(best < -tol)
    if out.size:
        j = int(out[0])
        raise ValueError(
            f"{what}: a point is outside the mesh: ({points[0, j]:.6g}, "
            f"{points[1, j]:.6g}) m ({out.size} such points)"
        )
    if not tri:
        cells = cells % mesh.nelements
    X = mesh._mapping().invF(points[:, :, None], tind=cells)
    return cells, X


def probe_matrix(basis: Basis, points: np.ndarray, *, what: str = "probe") -> sp.csr_matrix:
    """The sparse matrix mapping the degrees of freedom of ``basis`` (a scalar skfem Basis on
    a triangle or quadrilateral mesh) to the field's values at ``points`` (shape (2, n), m),
    the points located by :func:`locate` (skfem's ``Basis.probes`` with a tolerant element
    search)."""
    from scipy.sparse import coo_matrix

    points = np.asarray(points, dtype=float)
    if points.shape[0] == 1:  # segments: skfem's own search is exact there
        return basis.probes(points)
    cells, X = locate(basis.mesh, points, what=what)
    phis = np.array(
        [basis.elem.gbasis(basis.mapping, X, i, tind=cells)[0] for i in range(basis.Nbfun)]
    ).reshape(basis.Nbfun, -1)
    n = points.shape[1]
    rows = np.tile(np.arange(n), basis.Nbfun)
    cols = basis.element_dofs[:, cells].ravel()
    return coo_matrix((phis.ravel(), (rows, cols)), shape=(n, basis.N)).tocsr()
