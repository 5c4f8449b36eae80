"""From a cell description to a :class:`forms.Discretization` (mesh, basis, pressure, BCs)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from skfem import Basis, ElementLineP1, ElementQuad1, MeshLine

from .._validate import InputError
from ..cells.annular import AnnularCell
from ..cells.chute import graded_nodes
from ..model.guards import Guards
from ..model.materials import GRAVITY, Material
from .forms import Discretization
from .mesh import column_mesh, rz_mesh

__all__ = [
    "INCLINE_BASE_LENGTH",
    "dirichlet_values",
    "discretize_annular",
    "discretize_column",
    "discretize_incline_column",
]

#: The guard of the condition g = 0 at a rough base, in grain diameters: the base carries the
#: Robin condition ``n . grad g = -g / l`` with ``l = INCLINE_BASE_LENGTH * d`` (the fluidity,
#: extrapolated linearly, vanishes ``l`` below the base), since ``s = ln g`` cannot take
#: g = 0. The layer then behaves as one ``l`` thicker with g = 0 at its base: its stopping
#: height is that of g = 0 less about ``l``, and a surface velocity moves by a relative
#: ``O(l / H)`` (measured against the g = 0 solves in tests/test_incline_column.py and
#: tests/test_incline_transient.py).
INCLINE_BASE_LENGTH: float = 1e-4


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
    basis = Basis(column_mesh(depth, h), ElementLineP1(), intorder=intorder)
    X = basis.doflocs[0]
    return _planar_column(
        basis,
        {"bottom": (int(np.argmin(X)), 0.0), "top": (int(np.argmax(X)), 1.0)},
        material,
        d,
        depth=depth,
        weight=material.bulk_weight(G),
        p_top=p_top,
        V=V,
        form=form,
        guards=guards,
        split_width=guards.split_width * d,
    )


def discretize_incline_column(
    theta: float,
    H: float,
    material: Material,
    d: float,
    *,
    h: float,
    V: float,
    G: float = GRAVITY,
    form: str = "pnas2013",
    guards: Guards = Guards(),
    base: str = "dirichlet",
    base_length: float = INCLINE_BASE_LENGTH,
    intorder: int = 3,
) -> Discretization:
    """An inclined layer ``0 <= z <= H`` (m, z normal to the base) on a plane inclined at
    ``theta`` (rad): gravity along the flow, ``f = phi rho_s G sin(theta)`` (N/m^3), and the
    pressure ``P = phi rho_s G cos(theta) (H - z) + p_top`` with
    ``p_top = guards.surcharge * phi rho_s G cos(theta) d``, the weight of a layer
    ``surcharge d`` thick on the free surface; that layer's pull along the slope,
    ``p_top tan(theta)``, is the surface's only traction, so that the stress ratio is
    ``tan(theta)`` at every depth, as in the 1-D solver of flows/incline.py.

    ``u = v / V`` (``V`` in m/s, the velocity scale); the rough base has u = 0, the free
    surface zero fluidity flux. The base's fluidity condition: ``base="dirichlet"`` is g = 0
    through the Robin guard ``n . grad g = -g / (base_length d)``
    (:data:`INCLINE_BASE_LENGTH`), on nodes graded from ``base_length d`` at the base up to
    ``h`` (:func:`~granular_fluidity.cells.chute.graded_nodes`); ``base="zero_flux"`` is the
    natural condition, on uniform nodes. The arguments are checked by the caller
    (:mod:`granular_fluidity.flows.incline_column`)."""
    gamma = material.bulk_weight(G)
    weight = gamma * math.cos(theta)  # normal stress per unit depth, Pa/m
    p_top = guards.surcharge * weight * d
    length = base_length * d
    first = length if base == "dirichlet" else None
    basis = Basis(MeshLine(graded_nodes(H, h, first)), ElementLineP1(), intorder=intorder)
    X = basis.doflocs[0]
    bottom, top = int(np.argmin(X)), int(np.argmax(X))
    traction = np.zeros(basis.N)
    traction[top] = p_top * math.tan(theta)
    fluidity_load = None
    if base == "dirichlet":
        fluidity_load = np.zeros(basis.N)
        fluidity_load[bottom] = (material.A * d) ** 2 / length
    return _planar_column(
        basis,
        {"base": (bottom, 0.0)},
        material,
        d,
        depth=H,
        weight=weight,
        p_top=p_top,
        V=V,
        form=form,
        guards=guards,
        along=gamma * math.sin(theta),
        traction_load=traction,
        fluidity_load=fluidity_load,
    )


def _planar_column(
    basis: Basis,
    fixed: dict[str, tuple[int, float]],
    material: Material,
    d: float,
    *,
    depth: float,
    weight: float,
    p_top: float,
    V: float,
    form: str,
    guards: Guards,
    along: float | None = None,
    **loads: Any,
) -> Discretization:
    """The :class:`~granular_fluidity.fem.forms.Discretization` of a planar column
    ``0 <= z <= depth`` (m) on the 1-D ``basis``: the pressure
    ``P = p_top + weight (depth - z)`` (``weight`` the normal stress per unit depth, Pa/m;
    ``p_top`` in Pa), the velocity scale ``V`` (m/s) uniform, u prescribed at the nodes of
    ``fixed`` (boundary name -> (node, value of u)), the fluidity floor from the pressure at
    the bottom. ``along`` is the body force along the flow (N/m^3, None: none); ``loads``
    are the further fields of the discretization (``split_width``, ``traction_load``,
    ``fluidity_load``)."""
    z = np.asarray(basis.global_coordinates())[0]
    X = basis.doflocs[0]
    nodes = np.array([node for node, _ in fixed.values()])
    P_max = p_top + weight * depth
    g_floor = guards.fluidity_floor * np.sqrt(P_max / (material.rho_s * d * d))
    ones = np.ones_like(z)
    return Discretization(
        basis=basis,
        P=p_top + weight * (depth - z),
        speed=V * ones,
        w_m=V * ones,
        w_f=ones,
        dirichlet=nodes,
        u_D=np.array([value for _, value in fixed.values()]),
        material=material,
        d=d,
        form=form,
        P_nodal=p_top + weight * (depth - X),
        boundaries={
            name: (np.array([node]), np.ones(1), value) for name, (node, value) in fixed.items()
        },
        g_floor=float(g_floor),
        grad_eps=guards.grad_eps / d,
        body_force=None if along is None else along * ones,
        **loads,
    )
