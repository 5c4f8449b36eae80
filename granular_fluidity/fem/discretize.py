"""From a cell description to a :class:`forms.Discretization` (mesh, basis, pressure, BCs)."""

from __future__ import annotations

import numpy as np
from skfem import Basis, ElementLineP1, ElementQuad1

from .._validate import InputError
from ..cells.annular import AnnularCell
from ..model.guards import Guards
from ..model.materials import GRAVITY, Material
from .forms import Discretization
from .mesh import column_mesh, rz_mesh

__all__ = ["dirichlet_values", "discretize_annular", "discretize_column"]


def dirichlet_values(
    points: np.ndarray, conds: list, width: float = 0.0
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Collect the prescribed nodes from ``conds`` = [(name, mask, value)].

    Where conditions overlap (a corner, the split node) the value is their average. With
    ``width`` = w > 0 (m) the jump at every junction (a node shared by conditions with
    different values) is spread: a node of a condition with value ``v_c`` at Euclidean
    distance ``s`` from the nearest junction on that condition takes
    ``v_mid + (v_c - v_mid) * min(1, s / (w/2))``, ``v_mid`` the junction's average (nodes
    shared by several conditions average their ramped values). ``points`` are the nodes'
    coordinates, shape ``(dim, N)``. Returns ``(nodes, values, boundaries)`` with
    ``boundaries[name] = (nodes, weights, value)``: each overlapping node is shared equally
    between its boundaries, so boundary reactions add up to the total.
    """
    N = points.shape[1]
    acc = np.zeros(N)
    cnt = np.zeros(N)
    for _, mask, val in conds:
        acc[mask] += val
        cnt[mask] += 1
    nodes = np.flatnonzero(cnt > 0)
    boundaries = {}
    for name, mask, val in conds:
        idx = np.flatnonzero(mask)
        boundaries[name] = (idx, 1.0 / cnt[idx], float(val))
    if width > 0:
        acc = _ramped_sum(points, conds, acc, cnt, width)
    return nodes, acc[nodes] / cnt[nodes], boundaries


def _ramped_sum(
    points: np.ndarray, conds: list, acc: np.ndarray, cnt: np.ndarray, width: float
) -> np.ndarray:
    """The sum over conditions of each node's ramped value (see :func:`dirichlet_values`)."""
    N = points.shape[1]
    vmin = np.full(N, np.inf)
    vmax = np.full(N, -np.inf)
    for _, mask, val in conds:
        vmin[mask] = np.minimum(vmin[mask], float(val))
        vmax[mask] = np.maximum(vmax[mask], float(val))
    junctions = np.flatnonzero((cnt > 1) & (vmax > vmin))
    if junctions.size == 0:
        return acc
    v_mid = np.zeros(N)
    v_mid[junctions] = acc[junctions] / cnt[junctions]
    half = 0.5 * width
    out = np.zeros(N)
    for _, mask, val in conds:
        idx = np.flatnonzero(mask)
        mine = junctions[mask[junctions]]
        v = np.full(idx.size, float(val))
        if mine.size:
            diff = points[:, idx, None] - points[:, None, mine]
            dist = np.sqrt(np.sum(diff * diff, axis=0))
            k = np.argmin(dist, axis=1)
            s = dist[np.arange(idx.size), k]
            vm = v_mid[mine][k]
            v = vm + (float(val) - vm) * np.minimum(1.0, s / half)
        out[idx] += v
    return out


def discretize_annular(
    cell: AnnularCell,
    material: Material,
    d: float,
    *,
    h: float,
    form: str = "pnas2013",
    guards: Guards = Guards(),
    G: float = GRAVITY,
    intorder: int = 3,
) -> Discretization:
    """Discretize ``cell`` with bilinear quadrilaterals of size <= ``h`` (m)."""
    mesh = rz_mesh(cell.breakpoints, cell.H, h)
    basis = Basis(mesh, ElementQuad1(), intorder=intorder)
    r, z = np.asarray(basis.global_coordinates())
    gamma = material.bulk_weight(G)
    p_top = guards.surcharge * gamma * d
    P = gamma * (cell.H - z) + p_top
    Om = cell.Omega
    X = basis.doflocs
    tol = 1e-9 * cell.Ro
    conds = []
    if cell.Ri > 0 and cell.inner is not None:
        conds.append(("inner", np.abs(X[0] - cell.Ri) < tol, float(cell.inner)))
    if cell.outer is not None:
        conds.append(("outer", np.abs(X[0] - cell.Ro) < tol, float(cell.outer)))
    on_floor = np.abs(X[1]) < 1e-9 * max(cell.H, cell.Ro)
    for k, (r0, r1, om) in enumerate(cell.floor):
        if om is not None:
            conds.append(
                (f"floor[{k}]", on_floor & (X[0] >= r0 - tol) & (X[0] <= r1 + tol), float(om))
            )
    nodes, vals, boundaries = dirichlet_values(X, conds, guards.split_width * d)
    if nodes.size == 0:
        raise InputError(
            "the cell has no rough boundary: at least one wall or floor segment "
            "must prescribe omega"
        )
    P_max = gamma * cell.H + p_top
    g_floor = guards.fluidity_floor * np.sqrt(P_max / (material.rho_s * d * d))
    return Discretization(
        basis=basis,
        P=P,
        speed=Om * r,
        w_m=Om * r**3,
        w_f=r,
        dirichlet=nodes,
        u_D=vals,
        material=material,
        d=d,
        form=form,
        P_nodal=gamma * (cell.H - X[1]) + p_top,
        boundaries=boundaries,
        split_width=guards.split_width * d,
        g_floor=float(g_floor),
        grad_eps=guards.grad_eps / d,
    )


def discretize_column(
    depth: float,
    material: Material,
    d: float,
    *,
    h: float,
    V: float,
    p_top: float,
    G: float = GRAVITY,
    form: str = "pnas2013",
    guards: Guards = Guards(),
    intorder: int = 3,
) -> Discretization:
    """A planar column ``0 <= z <= depth`` (m): bottom fixed (u = 0), top plate (u = 1) moving at
    ``V`` (m/s) and pressing with ``p_top`` (Pa); ``P = p_top + phi rho_s G (depth - z)``."""
    mesh = column_mesh(depth, h)
    basis = Basis(mesh, ElementLineP1(), intorder=intorder)
    z = np.asarray(basis.global_coordinates())[0]
    gamma = material.bulk_weight(G)
    P = p_top + gamma * (depth - z)
    X = basis.doflocs[0]
    nodes = np.array([int(np.argmin(X)), int(np.argmax(X))])
    vals = np.array([0.0, 1.0])
    boundaries = {"bottom": (nodes[:1], np.ones(1), 0.0), "top": (nodes[1:], np.ones(1), 1.0)}
    P_max = p_top + gamma * depth
    g_floor = guards.fluidity_floor * np.sqrt(P_max / (material.rho_s * d * d))
    ones = np.ones_like(z)
    return Discretization(
        basis=basis,
        P=P,
        speed=V * ones,
        w_m=V * ones,
        w_f=ones,
        dirichlet=nodes,
        u_D=vals,
        material=material,
        d=d,
        form=form,
        P_nodal=p_top + gamma * (depth - X),
        boundaries=boundaries,
        split_width=guards.split_width * d,
        g_floor=float(g_floor),
        grad_eps=guards.grad_eps / d,
    )
