"""The stopping height of a chute of finite width: the linear stability of the rest state of
the dynamic2014 form on the chute's cross-section.

The flow of a chute is along its axis, down the slope at ``theta``; its cross-section is the
plane of the width ``x`` (``0 <= x <= width``) and the height ``z`` above the base, normal to
it (``0 <= z <= H``). The stress ratio of the layer at rest is taken as ``tan(theta)``
throughout the section, as on the infinite incline of :mod:`~granular_fluidity.flows.incline`:
the walls enter only through the fluidity's boundary conditions (the part of the weight that
their friction carries in a real chute, which lowers the stress ratio near them, is left
out). The dynamic2014 fluidity equation linearized about ``g = 0``,

    t_0 dg/dt = A^2 d^2 lap(g) + (tan(theta) - mu_s) g,

holds on the cross-section (the rest state has no dependence along the flow, and a
perturbation uniform along it is the least stable one: a wave number k along the flow adds
``A^2 d^2 k^2`` to the damping). Its modes ``g ~ e^(lambda t / t_0)``
solve the generalized eigenvalue problem

    A^2 d^2 K g - (tan(theta) - mu_s) M g = -lambda M g,

with K the stiffness and M the mass matrix of Lagrange elements on the cross-section, g = 0 on
the rough boundaries (the base, rough side walls: grains glued to a wall do not rearrange)
and zero flux on the free surface and on smooth walls. The least stable mode grows at
``lambda = tan(theta) - mu_s - A^2 d^2 kappa_min``, with ``kappa_min`` the least eigenvalue of
``K g = kappa M g``; the rest state is unstable (the layer flows) when ``lambda > 0``.

:func:`section_growth_rate` computes ``lambda`` on any tagged cross-section,
:func:`chute_growth_rate` on the rectangle ``width x H``, :func:`h_stop_chute` the depth of
the rectangle at which ``lambda`` crosses zero and :func:`h_stop_section` the same for a
cross-section of any shape stretched in depth. All inputs and outputs are SI (m, radians);
rates are in units of ``1/t_0``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import scipy.linalg as sla
import scipy.optimize as so
import scipy.sparse.linalg as spla
from skfem import (
    Basis,
    ElementQuad1,
    ElementQuad2,
    ElementTriP1,
    ElementTriP2,
    MeshQuad1,
    MeshTri1,
    asm,
    condense,
)
from skfem.models.poisson import laplace, mass

from .._validate import (
    MAX_NODES,
    InputError,
    check_choice,
    check_instance,
    check_int,
    check_positive,
)
from ..cells.chute import CHUTE_WALLS
from ..cells.mesh_cell import ELEMENTS, MeshCell
from ..model.materials import GLASS_BEADS, Material
from ..numerics.newton import SolverError
from .incline import INCLINE_BASES, check_theta

__all__ = [
    "SECTION_CONDITIONS",
    "SECTION_ELEMENTS",
    "DEPTH_FACTOR_RANGE",
    "chute_section",
    "section_growth_rate",
    "chute_growth_rate",
    "h_stop_section",
    "h_stop_chute",
]

#: The fluidity conditions a boundary tag of a cross-section can carry.
SECTION_CONDITIONS: tuple[str, ...] = ("dirichlet", "zero_flux")

#: Elements across the width and through the depth of the rectangle of :func:`chute_section`
#: (each, structured triangles or quadrilaterals). With the default quadratic triangles the
#: stopping height is within 1e-6 of the closed form at three or more critical widths, 3.3e-6
#: at 1.08 (tests/test_incline_section.py, benchmarks/results/incline_section.json).
SECTION_ELEMENTS: int = 24

#: The range of the depth factor that :func:`h_stop_section` searches, relative to the depth
#: of the mesh it is given: below the lower end the rest state counts as unstable at every
#: depth (returned as 0.0), above the upper one as stable at every depth (``math.inf``). The
#: growth rate is monotone in the depth, so the search only widens its bracket by factors of 2
#: within this range (at most 10 eigenvalue problems on each side). For :func:`h_stop_chute`
#: the reference is the infinite layer's stopping height: a chute whose stopping height is 1024
#: times that is within 5e-7 of the critical width, closer than the elements resolve it, and
#: a thousandth of that height is far below a grain.
DEPTH_FACTOR_RANGE: tuple[float, float] = (2.0**-10, 2.0**10)

#: Unknowns up to which the eigenvalue problem is solved densely (``scipy.linalg.eigh``);
#: above, by ``scipy.sparse.linalg.eigsh`` in shift-invert mode (ARPACK needs a few more
#: unknowns than the eigenvalues it computes).
DENSE_LIMIT: int = 200

_ELEMENT_CLASSES = {"P1": ElementTriP1, "P2": ElementTriP2, "Q1": ElementQuad1, "Q2": ElementQuad2}


def chute_section(
    width: float,
    H: float,
    *,
    walls: str = "rough",
    base: str = "dirichlet",
    n_elements: int = SECTION_ELEMENTS,
    quads: bool = False,
) -> tuple[MeshTri1 | MeshQuad1, dict[str, str]]:
    """The rectangular cross-section ``[0, width] x [0, H]`` of a chute as a structured mesh
    with its boundary tags and their fluidity conditions.

    Parameters
    ----------
    width, H : float
        Width and depth of the layer in m, > 0.
    walls : {"rough", "smooth"}
        The side walls ``x = 0`` and ``x = width``: g = 0 or zero flux.
    base : {"dirichlet", "zero_flux"}
        The base ``z = 0`` (see :func:`~granular_fluidity.flows.incline.solve_incline`).
    n_elements : int
        Elements across the width and through the depth, each, in [2, 999].
    quads : bool
        Quadrilaterals instead of triangles (each square of the tensor grid cut in two).

    Returns
    -------
    mesh : skfem.MeshTri1 or skfem.MeshQuad1
        The mesh in m, tagged ``"base"``, ``"left"``, ``"right"`` and ``"surface"``.
    conditions : dict
        Tag -> ``"dirichlet"`` or ``"zero_flux"``; the free surface has zero flux.
    """
    width = check_positive("width", width, unit="m")
    H = check_positive("H", H, unit="m")
    check_choice("walls", walls, CHUTE_WALLS)
    check_choice("base", base, INCLINE_BASES)
    n = check_int("n_elements", n_elements, 2, 999)
    x, z = np.linspace(0.0, width, n + 1), np.linspace(0.0, H, n + 1)
    grid = MeshQuad1.init_tensor(x, z) if quads else MeshTri1.init_tensor(x, z)
    tx, tz = 1e-9 * width, 1e-9 * H
    mesh = grid.with_boundaries(
        {
            "base": lambda p: p[1] < tz,
            "surface": lambda p: p[1] > H - tz,
            "left": lambda p: p[0] < tx,
            "right": lambda p: p[0] > width - tx,
        }
    )
    wall = "dirichlet" if walls == "rough" else "zero_flux"
    conditions = {"base": base, "surface": "zero_flux", "left": wall, "right": wall}
    return mesh, conditions


def _rectangle(
    width: float, H: float, walls: str, base: str, n_elements: int, element: str
) -> tuple[MeshTri1 | MeshQuad1, dict[str, str]]:
    """The rectangle of :func:`chute_section` on the mesh type of ``element`` (checked: one of
    P1, P2 on triangles, Q1, Q2 on quadrilaterals)."""
    check_choice("element", element, tuple(_ELEMENT_CLASSES))
    return chute_section(
        width, H, walls=walls, base=base, n_elements=n_elements, quads=element[0] == "Q"
    )


def _section(
    mesh: object, conditions: Mapping[str, str] | None, element: str | None
) -> tuple[MeshTri1 | MeshQuad1, dict[str, str], str]:
    """The mesh, the checked conditions and the element name of a cross-section given as a
    skfem mesh with a map of its tags, or as a planar :class:`MeshCell`."""
    if isinstance(mesh, MeshCell):
        if mesh.kind != "planar":
            raise InputError(
                f"a chute cross-section is planar: the MeshCell has kind {mesh.kind!r}"
            )
        if conditions is None:  # rough (and plate) -> g = 0, smooth and free surface -> flux 0
            conditions = {
                tag: "dirichlet" if kind in ("rough", "plate") else "zero_flux"
                for tag, (kind, _) in mesh.conditions.items()
            }
        mesh = mesh.mesh
    if type(mesh) not in ELEMENTS:
        raise InputError(
            "mesh must be a planar MeshCell or a straight-sided 2-D skfem mesh (MeshTri1 or "
            f"MeshQuad1), got {type(mesh).__name__}"
        )
    assert isinstance(mesh, (MeshTri1, MeshQuad1))
    if not isinstance(conditions, Mapping):
        raise InputError(
            "conditions must be a mapping tag -> 'dirichlet' or 'zero_flux', got "
            f"{type(conditions).__name__}"
        )
    tags = {str(k) for k in (mesh.boundaries or {})}
    checked = {}
    for tag, cond in conditions.items():
        if str(tag) not in tags:
            raise InputError(
                f"conditions names tag {tag!r}, which the mesh does not have "
                f"(its tags: {', '.join(sorted(tags)) or 'none'})"
            )
        checked[str(tag)] = check_choice(f"conditions[{tag!r}]", cond, SECTION_CONDITIONS)
    missing = sorted(tags - set(checked))
    if missing:
        raise InputError(f"conditions has no condition for the tags {missing}")
    allowed = ELEMENTS[type(mesh)]
    name = allowed[1] if element is None else check_choice("element", element, allowed)
    return mesh, checked, name


def _least_kappa(mesh: MeshTri1 | MeshQuad1, conditions: dict[str, str], element: str) -> float:
    """The least eigenvalue of ``K g = kappa M g`` on ``mesh`` (1/m^2), the nodes of the
    ``"dirichlet"`` tags removed; a round-off value below 0 (the constant mode when no
    boundary has g = 0) is returned as 0."""
    basis = Basis(mesh, _ELEMENT_CLASSES[element]())
    if basis.N > MAX_NODES:
        raise InputError(f"the mesh has {basis.N} unknowns, more than {MAX_NODES}")
    K = asm(laplace, basis)
    M = asm(mass, basis)
    fixed = [t for t, c in conditions.items() if c == "dirichlet"]
    if fixed:
        K, M = condense(K, M, D=basis.get_dofs(fixed).all(), expand=False)
    n = K.shape[0]
    if n == 0:
        raise InputError(
            "the cross-section has no unknowns: every node lies on a g = 0 boundary "
            "(refine the mesh)"
        )
    if n <= DENSE_LIMIT:
        kappa = float(
            sla.eigh(K.toarray(), M.toarray(), eigvals_only=True, subset_by_index=[0, 0])[0]
        )
    else:
        extent = float(np.max(mesh.p.max(axis=1) - mesh.p.min(axis=1)))
        # the shift lies below the spectrum (K is positive semi-definite), so K - shift M is
        # positive definite and the eigenvalue nearest to it is the least one
        shift = -1.0 / extent**2
        try:
            vals = spla.eigsh(K.tocsc(), k=1, M=M.tocsc(), sigma=shift, which="LM", v0=np.ones(n))[
                0
            ]
        except spla.ArpackError as err:
            raise SolverError(f"the eigenvalue solve failed: {err}", []) from err
        kappa = float(vals[0])
    if not math.isfinite(kappa):
        raise SolverError(f"the eigenvalue solve returned {kappa!r}", [])
    return max(kappa, 0.0)


def section_growth_rate(
    theta: float,
    d: float,
    mesh: MeshCell | MeshTri1 | MeshQuad1,
    conditions: Mapping[str, str] | None = None,
    *,
    material: Material = GLASS_BEADS,
    element: str | None = None,
) -> float:
    """Growth rate of the least stable mode of the rest state ``g = 0`` of the dynamic2014
    form on a chute's cross-section of any shape, per ``t_0``.

    ``lambda = tan(theta) - mu_s - A^2 d^2 kappa_min``, with ``kappa_min`` the least
    eigenvalue of ``K g = kappa M g`` (stiffness and mass of Lagrange elements on ``mesh``,
    the nodes of the ``"dirichlet"`` tags removed; scipy's ``eigsh`` in shift-invert mode).
    See the module docstring.

    Parameters
    ----------
    theta, d, material
        As in :func:`~granular_fluidity.flows.incline.rest_state_growth_rate` (the
        inclination in radians, the grain diameter in m, the material).
    mesh : MeshCell, skfem.MeshTri1 or skfem.MeshQuad1
        The cross-section in m (x across, y the height), its boundary facets tagged
        (``mesh.boundaries``); facets in no tag have zero flux. A planar
        :class:`~granular_fluidity.cells.mesh_cell.MeshCell` brings its mesh and, when
        ``conditions`` is None, its conditions: g = 0 on rough walls and plates, zero flux on
        smooth walls and free surfaces.
    conditions : Mapping[str, str], optional
        Tag -> ``"dirichlet"`` (g = 0) or ``"zero_flux"``, one for every tag of the mesh
        (required for a skfem mesh).
    element : {"P1", "P2"} or {"Q1", "Q2"}, optional
        Lagrange element of the mesh type; default the quadratic one.

    Returns
    -------
    float
        ``lambda`` (per ``t_0``): > 0, the rest state is unstable and the layer flows.

    Raises
    ------
    InputError
        A parameter out of range, a tag without a condition or a condition without a tag.
    """
    theta = check_theta(theta)
    d = check_positive("d", d, unit="m")
    check_instance("material", material, Material)
    m, conds, name = _section(mesh, conditions, element)
    kappa = _least_kappa(m, conds, name)
    return math.tan(theta) - material.mu_s - (material.A * d) ** 2 * kappa


def chute_growth_rate(
    theta: float,
    H: float,
    d: float,
    width: float,
    *,
    walls: str = "rough",
    base: str = "dirichlet",
    material: Material = GLASS_BEADS,
    element: str = "P2",
    n_elements: int = SECTION_ELEMENTS,
) -> float:
    """Growth rate of the least stable mode of the rest state of a layer of depth ``H`` in a
    chute of width ``width`` (per ``t_0``): :func:`section_growth_rate` on the rectangle of
    :func:`chute_section`.

    For rough walls and ``g = 0`` at the base the modes are
    ``sin(j pi x / width) sin((2k + 1) pi z / (2 H))`` and the least stable one grows at
    ``tan(theta) - mu_s - (pi A d / width)^2 - (pi A d / (2 H))^2``; smooth walls drop the
    width's term, ``base="zero_flux"`` the depth's.

    Parameters
    ----------
    theta : float
        Inclination in radians, in (0, pi/2).
    H, d, width : float
        Depth of the layer, grain diameter and width of the chute in m, > 0.
    walls : {"rough", "smooth"}
        The side walls: g = 0 or zero flux.
    base : {"dirichlet", "zero_flux"}
        The base: g = 0 or zero flux.
    material : Material
        Default :data:`~granular_fluidity.model.materials.GLASS_BEADS`.
    element : {"P1", "P2", "Q1", "Q2"}
        Lagrange element: triangles (P) or quadrilaterals (Q), linear or quadratic.
    n_elements : int
        Elements across the width and through the depth, each, in [2, 999].

    Returns
    -------
    float
        ``lambda`` (per ``t_0``): > 0, the rest state is unstable and the layer flows.
    """
    mesh, conditions = _rectangle(width, H, walls, base, n_elements, element)
    return section_growth_rate(theta, d, mesh, conditions, material=material, element=element)


def _check_steeper(theta: object, material: Material) -> float:
    """``theta`` checked as an inclination steeper than the angle of repose."""
    theta = check_theta(theta)
    check_instance("material", material, Material)
    repose = math.atan(material.mu_s)
    if theta <= repose:
        raise InputError(
            f"theta must be in ({repose!r}, {math.pi / 2!r}) rad, steeper than the angle of "
            f"repose arctan(mu_s) = {math.degrees(repose):.4g} deg, got {theta!r}: at or below "
            "it the rest state is stable at every depth"
        )
    return theta


def h_stop_section(
    theta: float,
    d: float,
    mesh: MeshCell | MeshTri1 | MeshQuad1,
    conditions: Mapping[str, str] | None = None,
    *,
    material: Material = GLASS_BEADS,
    element: str | None = None,
) -> float:
    """Stopping height of a chute whose cross-section has the shape of ``mesh`` stretched in
    depth: the depth (m) at which the growth rate of :func:`section_growth_rate` crosses 0.

    The cross-section of depth ``s D`` (``D`` the height of ``mesh``) is ``mesh`` with its
    heights above its lowest point multiplied by ``s``; the function finds the ``s`` where the
    rate vanishes (scipy's ``brentq``, after widening a bracket from ``s = 1`` by factors of 2
    within :data:`DEPTH_FACTOR_RANGE`) and returns ``s D``.

    The rate is non-decreasing in ``s``: a function ``g`` admissible on the section (zero on
    its g = 0 boundaries) becomes ``g_s(x, y) = g(x, y / s)`` on the stretched one, whose
    Rayleigh quotient is ``(int |g_x|^2 + s^-2 int |g_y|^2) / int g^2``, no larger than that
    of ``g`` for ``s >= 1``; so ``kappa_min`` does not increase with the depth. The same holds
    for the finite elements, whose space on the stretched mesh is the image of that on the
    mesh. So there is one crossing at most.

    Parameters
    ----------
    theta : float
        Inclination in radians, steeper than the angle of repose ``arctan(mu_s)`` and below
        pi/2.
    d : float
        Grain diameter in m, > 0.
    mesh, conditions, element
        The cross-section, as for :func:`section_growth_rate`.
    material : Material
        Default :data:`~granular_fluidity.model.materials.GLASS_BEADS`.

    Returns
    -------
    float
        The stopping height in m; ``math.inf`` when the rest state is stable at every depth
        of the range (the section too narrow for the slope), ``0.0`` when it is unstable at
        every depth of the range (no g = 0 boundary below the layer, and wide enough).

    Raises
    ------
    InputError
        ``theta`` at or below the angle of repose, or another parameter out of range.
    """
    theta = _check_steeper(theta, material)
    d = check_positive("d", d, unit="m")
    m, conds, name = _section(mesh, conditions, element)
    bottom = float(np.min(m.p[1]))
    depth = float(np.max(m.p[1])) - bottom
    base = m.translated((0.0, -bottom))
    excess = math.tan(theta) - material.mu_s
    a2 = (material.A * d) ** 2

    def rate(s: float) -> float:
        return excess - a2 * _least_kappa(base.scaled((1.0, s)), conds, name)

    lo_limit, hi_limit = DEPTH_FACTOR_RANGE
    lo = hi = 1.0
    if rate(1.0) > 0.0:  # unstable at this depth: shallower until stable
        while True:
            lo /= 2.0
            if lo < lo_limit:
                return 0.0
            if rate(lo) <= 0.0:
                break
            hi = lo
    else:  # stable at this depth: deeper until unstable
        while True:
            hi *= 2.0
            if hi > hi_limit:
                return math.inf
            if rate(hi) > 0.0:
                break
            lo = hi
    s = so.brentq(rate, lo, hi, xtol=1e-14, rtol=1e-12)
    return float(s) * depth


def h_stop_chute(
    theta: float,
    d: float,
    width: float,
    *,
    walls: str = "rough",
    base: str = "dirichlet",
    material: Material = GLASS_BEADS,
    element: str = "P2",
    n_elements: int = SECTION_ELEMENTS,
) -> float:
    """Stopping height of a layer in a chute of rectangular cross-section (m): the depth below
    which the rest state of the dynamic2014 form is linearly stable.

    The section ``width x H`` is meshed with ``n_elements`` elements across and through
    (:func:`chute_section`), and :func:`h_stop_section` finds the depth where the growth rate
    of :func:`chute_growth_rate` vanishes (it is monotone in the depth; see there).

    **Closed form.** With g = 0 on the walls and the base and zero flux at the surface, the
    eigenproblem ``-lap(g) = kappa g`` separates: ``g = X(x) Z(z)`` with ``X(0) = X(W) = 0``
    and ``Z(0) = Z'(H) = 0``, so ``X = sin(j pi x / W)``, ``Z = sin((2k + 1) pi z / (2 H))``
    and ``kappa = (j pi / W)^2 + ((2k + 1) pi / (2 H))^2``. The least, ``j = 1, k = 0``, gives
    the growth rate ``Delta_mu - A^2 d^2 ((pi / W)^2 + (pi / (2 H))^2)``,
    ``Delta_mu = tan(theta) - mu_s``, which vanishes at

        H_stop = (pi / 2) A d / sqrt(Delta_mu - (pi A d / W)^2).

    It exceeds the stopping height of the infinite layer
    (:func:`~granular_fluidity.flows.incline.h_stop`) and diverges as ``W`` falls to
    ``pi A d / sqrt(Delta_mu)``: the walls damp the fluidity. With smooth walls ``X = 1``
    and ``H_stop`` is that of the infinite layer. With zero flux at the base ``Z = 1``: the
    rate does not depend on the depth.

    Parameters
    ----------
    theta : float
        Inclination in radians, steeper than the angle of repose ``arctan(mu_s)`` and below
        pi/2.
    d, width : float
        Grain diameter and width of the chute in m, > 0.
    walls : {"rough", "smooth"}
        The side walls: g = 0 or zero flux.
    base : {"dirichlet", "zero_flux"}
        The base: g = 0 or zero flux.
    material : Material
        Default :data:`~granular_fluidity.model.materials.GLASS_BEADS`.
    element : {"P1", "P2", "Q1", "Q2"}
        Lagrange element (default quadratic triangles).
    n_elements : int
        Elements across the width and through the depth, each, in [2, 999] (default
        :data:`SECTION_ELEMENTS`).

    Returns
    -------
    float
        H_stop in m. ``math.inf`` when the chute is too narrow to flow at any depth (rough
        walls and ``width <= pi A d / sqrt(Delta_mu)``, up to the discretization, which
        moves that width by the eigenvalue error). ``0.0`` with ``base="zero_flux"`` on a
        chute wide enough: the rest state is then unstable at every depth, as on the
        infinite layer (:func:`~granular_fluidity.flows.incline.h_stop`).

    Raises
    ------
    InputError
        ``theta`` outside (0, pi/2) or at or below the angle of repose (the rest state is
        then stable at every depth and width), ``d`` or ``width`` not > 0, an unknown
        ``walls``, ``base`` or ``element``.
    """
    theta = _check_steeper(theta, material)
    d = check_positive("d", d, unit="m")
    width = check_positive("width", width, unit="m")
    # the reference depth: the stopping height of the infinite layer
    H0 = 0.5 * math.pi * material.A * d / math.sqrt(math.tan(theta) - material.mu_s)
    mesh, conditions = _rectangle(width, H0, walls, base, n_elements, element)
    return h_stop_section(theta, d, mesh, conditions, material=material, element=element)
