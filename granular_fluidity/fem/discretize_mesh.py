"""The discretization of a :class:`~granular_fluidity.cells.mesh_cell.MeshCell`
(:func:`discretize_mesh_cell`): P1, P2 (triangles), Q1 or Q2 (quadrilaterals) elements for
both unknowns, the pressure from the free surface down, the rough and plate tags Dirichlet;
for a planar cross-section on a slope, gravity along the flow, and on chosen tags the Robin
guard of g = 0."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from skfem import (
    Basis,
    ElementQuad1,
    ElementQuad2,
    ElementTriP1,
    ElementTriP2,
    FacetBasis,
    LinearForm,
    MeshTri1,
)

from .._validate import (
    MAX_NODES,
    InputError,
    check_choice,
    check_instance,
    check_int,
    check_positive,
    check_range,
)
from ..cells.mesh_cell import ELEMENTS, MeshCell
from ..model.guards import Guards
from ..model.materials import GRAVITY, Material
from ..model.rheology import FORMS
from .discretize import dirichlet_values
from .forms import Discretization

__all__ = ["check_element", "discretize_mesh_cell", "dof_count"]

_ELEMENT_CLASSES = {"P1": ElementTriP1, "P2": ElementTriP2, "Q1": ElementQuad1, "Q2": ElementQuad2}


def check_element(cell: MeshCell, element: str | None) -> str:
    """The name of ``element`` on the cell's mesh (None: the quadratic one), or an
    :class:`~granular_fluidity.InputError` if the mesh type does not take it."""
    allowed = ELEMENTS[type(cell.mesh)]
    if element is None:
        return allowed[1]
    if element not in allowed:
        raise InputError(
            f"element must be one of {', '.join(map(repr, allowed))} on a "
            f"{type(cell.mesh).__name__} mesh, got {element!r}"
        )
    return element


def dof_count(cell: MeshCell, element: str, refine: int = 0) -> int:
    """Degrees of freedom per unknown of ``element`` on the cell's mesh refined ``refine`` times
    (counted, nothing built)."""
    m = cell.mesh
    nv, nf, ne = m.nvertices, m.nfacets, m.nelements
    tri = isinstance(m, MeshTri1)
    for _ in range(refine):  # each facet split in two; new facets inside each element
        nv, nf, ne = nv + nf + (0 if tri else ne), 2 * nf + (3 if tri else 4) * ne, 4 * ne
    return {"P1": nv, "Q1": nv, "P2": nv + nf, "Q2": nv + nf + ne}[element]


def discretize_mesh_cell(
    cell: MeshCell,
    material: Material,
    d: float,
    *,
    element: str | None = None,
    form: str = "pnas2013",
    guards: Guards = Guards(),
    G: float = GRAVITY,
    refine: int = 0,
    intorder: int | None = None,
    theta: float | None = None,
    fluidity_robin: Mapping[str, float] | None = None,
) -> Discretization:
    """Discretize ``cell`` (its mesh uniformly refined ``refine`` times).

    Parameters
    ----------
    cell : MeshCell
    material : Material
    d : float
        Grain diameter in m, > 0.
    element : {"P1", "P2"} on triangles, {"Q1", "Q2"} on quadrilaterals, optional
        The same Lagrange element for u and s = ln g (default the quadratic one, P2 or Q2:
        for a given accuracy in W it is the fastest; in the paper's shallow cell, d = 1.2 mm,
        H = 20 mm, pnas2013, P2 at h = 2 d is within 0.1% of the converged W in 0.2 s, P1
        needs h = 0.25 d and 4 s, benchmarks/bench_elements.py).
    form : {"pnas2013", "dynamic2014"}
    guards : Guards
        ``surcharge`` sets the pressure at the free surface, ``p_top = surcharge phi rho_s G
        d``; the fluidity floor and gradient rounding as in
        :func:`~granular_fluidity.fem.discretize.discretize_annular`.
    G : float
        Gravity in m/s^2, > 0.
    refine : int
        Uniform refinements of the mesh, >= 0.
    intorder : int, optional
        Quadrature order (default 3 for linear, 5 for quadratic elements; 3 is what
        ``discretize_annular`` uses).
    theta : float, optional
        A planar cross-section on a slope inclined at ``theta`` rad, in (0, pi/2), the flow
        down the slope and z normal to the base: gravity along the flow, the body force
        ``phi rho_s G sin(theta)`` (N/m^3), the pressure
        ``P = phi rho_s G cos(theta) (z_top(x) - z) + p_top`` with
        ``p_top = surcharge phi rho_s G cos(theta) d``, and on the free-surface tags the
        traction ``p_top tan(theta)`` of that surcharge layer (so that ``tau / P =
        tan(theta)`` under a flat surface). None (default): no slope, gravity along -z.
    fluidity_robin : mapping of str to float, optional
        Tags that carry the Robin guard of g = 0, ``n . grad g = -g / l``, with ``l`` in m
        (> 0) per tag (docs/model.md, "Gravity along the flow"); the other boundaries have
        zero flux.

    Returns
    -------
    Discretization
        Rough and plate tags are Dirichlet on the element's degrees of freedom on their facets
        (``basis.get_dofs``), averaged where two tags share a node (as
        :func:`~granular_fluidity.fem.discretize.discretize_annular`); ``boundaries`` is keyed by
        tag.
    """
    check_instance("cell", cell, MeshCell)
    check_instance("material", material, Material)
    d = check_positive("d", d, unit="m")
    check_choice("form", form, FORMS)
    check_instance("guards", guards, Guards)
    G = check_positive("G", G, unit="m/s^2")
    if theta is not None:
        theta = check_range(
            "theta", theta, 0.0, math.pi / 2, lo_open=True, hi_open=True, unit="rad"
        )
        if cell.kind != "planar":
            raise InputError(
                f"theta needs a planar cell (flow along a slope), got a {cell.kind} cell"
            )
    robin = dict(fluidity_robin or {})
    for tag, length in robin.items():
        if tag not in cell.conditions:
            raise InputError(
                f"fluidity_robin names the tag {tag!r}, which the cell does not have "
                f"({', '.join(map(repr, cell.conditions))})"
            )
        check_positive(f"fluidity_robin[{tag!r}]", length, unit="m")
    name = check_element(cell, element)
    refine = check_int("refine", refine, 0, 8)
    quadratic = name.endswith("2")
    intorder = (5 if quadratic else 3) if intorder is None else check_int("intorder", intorder, 1)
    n = dof_count(cell, name, refine)
    if n > MAX_NODES:
        raise InputError(
            f"the mesh would have {n:.3g} degrees of freedom per unknown, more "
            f"than {MAX_NODES}: refine = {refine} is too many refinements of this "
            f"{cell.mesh.nelements}-element mesh with {name} elements"
        )
    fine = cell.refined(refine)
    mesh = fine.mesh
    basis = Basis(mesh, _ELEMENT_CLASSES[name](), intorder=intorder)
    x, z = np.asarray(basis.global_coordinates())
    X = basis.doflocs
    gamma = material.bulk_weight(G)
    along = 0.0
    if theta is not None:  # the weight's components normal to and along the base
        gamma, along = gamma * math.cos(theta), gamma * math.sin(theta)
    p_top = guards.surcharge * gamma * d
    P = gamma * (cell.surface.z_top(x, "quadrature point") - z) + p_top
    P_nodal = gamma * (cell.surface.z_top(X[0], "degree of freedom") - X[1]) + p_top
    conds = []
    for tag, (kind, value) in cell.conditions.items():
        if kind in ("rough", "plate"):
            mask = np.zeros(basis.N, dtype=bool)
            mask[basis.get_dofs(fine.tags[tag]).all()] = True
            conds.append((tag, mask, value))
    nodes, vals, boundaries = dirichlet_values(X, conds, guards.split_width * d)
    g_floor = guards.fluidity_floor * np.sqrt(float(np.max(P_nodal)) / (material.rho_s * d * d))
    rate = cell.rate
    if cell.kind == "axisymmetric":
        speed, w_m, w_f = rate * x, rate * x**3, x
    else:
        ones = np.ones_like(x)
        speed, w_m, w_f = rate * ones, rate * ones, ones
    body_force = traction = fluidity_load = None
    if theta is not None:
        body_force = along * np.ones_like(x)
        traction = np.zeros(basis.N)
        for tag, (kind, _) in cell.conditions.items():
            if kind == "free_surface":
                traction += _facet_load(
                    basis, fine.tags[tag], p_top * math.tan(theta), False, intorder
                )
    if robin:
        fluidity_load = np.zeros(basis.N)
        a2 = (material.A * d) ** 2
        axi = cell.kind == "axisymmetric"
        for tag, length in robin.items():
            fluidity_load += _facet_load(basis, fine.tags[tag], a2 / float(length), axi, intorder)
    return Discretization(
        basis=basis,
        P=P,
        speed=speed,
        w_m=w_m,
        w_f=w_f,
        dirichlet=nodes,
        u_D=vals,
        material=material,
        d=d,
        form=form,
        P_nodal=P_nodal,
        boundaries=boundaries,
        split_width=guards.split_width * d,
        g_floor=float(g_floor),
        grad_eps=guards.grad_eps / d,
        body_force=body_force,
        traction_load=traction,
        fluidity_load=fluidity_load,
    )


@LinearForm
def _boundary_value(v: Any, w: Any) -> Any:
    return w["c"] * v


def _facet_load(
    basis: Basis, facets: np.ndarray, value: float, axisymmetric: bool, intorder: int
) -> np.ndarray:
    """``int value psi_i ds`` over ``facets`` (times r in an axisymmetric cell), all nodes."""
    fb = FacetBasis(basis.mesh, basis.elem, facets=facets, intorder=intorder)
    x = np.asarray(fb.global_coordinates())[0]
    c = value * (x if axisymmetric else np.ones_like(x))
    return np.asarray(_boundary_value.assemble(fb, c=c))
