"""From a cell description to a :class:`forms.Discretization` (mesh, basis, pressure, BCs)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from skfem import Basis, ElementLineP1, ElementQuad1

from .._validate import InputError, check_range
from ..cells.annular import AnnularCell
from ..model.materials import GRAVITY, Material
from .forms import Discretization
from .mesh import column_mesh, rz_mesh

__all__ = ["Guards", "discretize_annular", "discretize_column"]


@dataclass(frozen=True)
class Guards:
    """The regularizations of the model, each a named parameter with its effect.

    Parameters
    ----------
    surcharge : float
        Top pressure in units of ``phi rho_s G d``: ``p_top = surcharge * phi * rho_s * G * d``
        (Pa), > 0. Keeps P, g_loc, the viscosity and the inertial number finite at the free
        surface. It is equivalent
        to adding ``surcharge`` grain diameters of material on top. Default 0.01: halving or
        doubling it moves R_c and W by less than 0.1% (tested). The authors' code uses 0.1,
        which widens W by about 0.3% (d = 1.2 mm, H = 20 mm). Planar problems with their own
        plate load do not use it.
    fluidity_floor : float
        The viscosity and stress ratio use ``g + g_floor`` with
        ``g_floor = fluidity_floor * sqrt(P_max / (rho_s d^2))`` (1/s), P_max the largest
        pressure in the cell. Rigid zones then creep at a rate of order g_floor instead of one
        buried in round-off, so their stress ratio (and the fluidity decay it drives) is
        resolved. Default 1e-9.
    grad_eps : float
        ``|grad u|`` is evaluated as ``sqrt(|grad u|^2 + (grad_eps/d)^2)``: rounds the cone
        point of the shear rate at zero gradient. Default 0 (off); the floor above already keeps
        the gradient resolved in rigid zones.
    split_width : float
        Width ``w = split_width * d`` (m) over which the jump of omega at a junction of two rough
        boundaries with different rates (the split of a split-bottom floor, a corner between a
        moving wall and a fixed floor) is spread, >= 0. Within ``w/2`` of the junction node
        (Euclidean distance to it) a node of a boundary with rate ``v_c`` gets the Dirichlet
        value ``v_mid + (v_c - v_mid) * s / (w/2)``, ``v_mid`` the average of the rates meeting
        there; further away it keeps ``v_c``. A real cell has a gap of about a grain at the
        split, and the paper's FE simulations spread the jump over one element. With the sharp
        jump the shear stress grows like 1/distance near the split and a floor torque grows
        like ln(1/h) under refinement; with the ramp it converges. Measured with
        ``split_width = 1`` (structured cell, d = 2.2 mm, H = 12 mm): the floor torques change
        by +1.8% from h = d/2 to d/4 (the ramp spans two elements there) and +0.6% from d/4 to
        d/8, against +4.5% per halving with the sharp jump; paper's cell (d = 1.2 mm,
        H = 20 mm, h = d/4): R_c -0.006 mm, W +0.15%, rotating torque -0.26% against the sharp
        jump; disk split-bottom mesh cell: disk and floor torques +0.15% and +0.22% per
        halving, against +1.6% and +2.9%. Only meshes with nodes well inside the ramp resolve
        it (h <= w/4). Applied by :func:`discretize_annular` and
        :func:`~granular_fluidity.cells.mesh_cell.discretize_mesh_cell` alike. Default 0: the
        paper's sharp jump, bit-for-bit.
    """

    surcharge: float = 0.01
    fluidity_floor: float = 1e-9
    grad_eps: float = 0.0
    split_width: float = 0.0

    def __post_init__(self) -> None:
        check_range("surcharge", self.surcharge, 0.0, None, lo_open=True)
        check_range("fluidity_floor", self.fluidity_floor, 0.0, 1e-2)
        check_range("grad_eps", self.grad_eps, 0.0, 1e-2)
        check_range("split_width", self.split_width, 0.0, None)


def _dirichlet(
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
    """The sum over conditions of each node's ramped value (see :func:`_dirichlet`)."""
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
    nodes, vals, boundaries = _dirichlet(X, conds, guards.split_width * d)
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
        g_floor=float(g_floor),
        grad_eps=guards.grad_eps / d,
    )
