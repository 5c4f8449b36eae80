"""The stopping height of a chute cross-section (flows/incline_section.py): the closed form of
the rectangle with rough walls, the infinite layer with smooth walls, the elements' rate of
convergence, the chutes that have no stopping height, a tagged cross-section of another
shape with a known eigenvalue, and the refused inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from skfem import MeshLine, MeshTri

from granular_fluidity import GLASS_BEADS, InputError, MeshCell, h_stop
from granular_fluidity.flows.incline_section import (
    chute_growth_rate,
    chute_section,
    h_stop_chute,
    h_stop_section,
    section_growth_rate,
)

D = 0.5e-3  # grain diameter, m
A, MU_S = GLASS_BEADS.A, GLASS_BEADS.mu_s


def excess(deg: float) -> float:
    return math.tan(math.radians(deg)) - MU_S


def critical_width(deg: float) -> float:
    """The narrowest chute with rough walls that flows at some depth, pi A d / sqrt(dmu)."""
    return math.pi * A * D / math.sqrt(excess(deg))


def closed_form(deg: float, width: float) -> float:
    """H_stop of rough walls and a g = 0 base from the separable mode
    sin(pi x / W) sin(pi z / (2 H)), written here independently of the package."""
    return 0.5 * math.pi * A * D / math.sqrt(excess(deg) - (math.pi * A * D / width) ** 2)


# The default P2 elements (24 across and through) give the closed form to 6e-7 (measured
# 2026-12-25 at every angle and width below); 1e-5 leaves a margin over that, and is 100 times
# tighter than a 2% error in the stiffness (which moves H_stop by 1% or more).
@pytest.mark.parametrize("deg", [22.0, 25.0, 30.0])
@pytest.mark.parametrize("width_over_critical", [3.0, 10.0])
def test_rough_walls_match_the_closed_form(deg, width_over_critical):
    width = width_over_critical * critical_width(deg)
    got = h_stop_chute(math.radians(deg), D, width)
    assert got == pytest.approx(closed_form(deg, width), rel=1e-5)
    # the walls damp the fluidity: deeper than on the infinite layer
    assert got > h_stop(math.radians(deg), D)


@pytest.mark.parametrize("deg", [22.0, 30.0])
def test_smooth_walls_give_the_infinite_layer(deg):
    theta = math.radians(deg)
    got = h_stop_chute(theta, D, 5.0 * D, walls="smooth")
    # the 1-D eigenproblem (400 linear elements) is itself within 3e-6 of the closed form
    assert got == pytest.approx(h_stop(theta, D), rel=1e-5)
    assert got == pytest.approx(0.5 * math.pi * A * D / math.sqrt(excess(deg)), rel=1e-5)


def test_growth_rate_is_the_separable_mode():
    theta, H, W = math.radians(25.0), 4.0 * D, 12.0 * D
    expected = excess(25.0) - (math.pi * A * D / W) ** 2 - (math.pi * A * D / (2 * H)) ** 2
    assert chute_growth_rate(theta, H, D, W) == pytest.approx(expected, abs=1e-7)
    # below the angle of repose every mode decays
    assert chute_growth_rate(math.radians(15.0), H, D, W) < 0.0
    # monotone in the depth (h_stop_section relies on it)
    rates = [chute_growth_rate(theta, h * D, D, W, n_elements=8) for h in (1.0, 2.0, 4.0, 8.0)]
    assert np.all(np.diff(rates) > 0.0)


@pytest.mark.parametrize(("element", "rate"), [("P1", 2.0), ("Q1", 2.0), ("P2", 4.0)])
def test_converges_at_the_elements_rate(element, rate):
    """The eigenvalue of Lagrange elements of degree p converges as h^(2p); so does H_stop.
    Measured 2026-12-25 from 8 to 16 to 32 elements: P1 2.017, 2.004; Q1 2.008, 2.002;
    P2 (4, 8, 16) 3.81, 3.93."""
    deg, width = 25.0, 20.0 * D
    exact = closed_form(deg, width)
    ns = (4, 8, 16) if element == "P2" else (8, 16, 32)
    err = [
        h_stop_chute(math.radians(deg), D, width, element=element, n_elements=n) / exact - 1.0
        for n in ns
    ]
    assert all(e > 0.0 for e in err)  # conforming elements overestimate the eigenvalue
    orders = [math.log2(err[i] / err[i + 1]) for i in range(len(err) - 1)]
    assert orders[-1] == pytest.approx(rate, abs=0.1), orders


def test_a_chute_too_narrow_has_no_stopping_height():
    theta = math.radians(25.0)
    wc = critical_width(25.0)
    assert h_stop_chute(theta, D, 0.98 * wc) == math.inf
    # just wider than critical the stopping height is large, and the eigenvalue error is
    # amplified by kappa_x / kappa_z = 10: measured 4.9e-6 (2026-12-25), a margin of 4
    assert h_stop_chute(theta, D, 1.05 * wc) == pytest.approx(
        closed_form(25.0, 1.05 * wc), rel=2e-5
    )
    assert closed_form(25.0, 1.05 * wc) > 3 * h_stop(theta, D)
    # smooth walls: any width flows
    assert h_stop_chute(theta, D, 0.5 * wc, walls="smooth") == pytest.approx(
        h_stop(theta, D), rel=1e-5
    )


def test_zero_flux_base():
    theta = math.radians(25.0)
    wc = critical_width(25.0)
    # the least mode is uniform in depth: every depth flows in a chute wide enough ...
    assert h_stop_chute(theta, D, 2.0 * wc, base="zero_flux") == 0.0
    assert h_stop_chute(theta, D, 2.0 * wc, walls="smooth", base="zero_flux") == 0.0
    # ... and none in a narrower one
    assert h_stop_chute(theta, D, 0.9 * wc, base="zero_flux") == math.inf
    rates = [chute_growth_rate(theta, h * D, D, 2 * wc, base="zero_flux") for h in (1, 10)]
    expected = excess(25.0) - (math.pi * A * D / (2 * wc)) ** 2
    assert rates == pytest.approx([expected, expected], abs=1e-8)


def _v_trough(depth: float) -> MeshCell:
    """A V-shaped trough of depth ``depth``, walls at 45 degrees: the lower half of a square
    of side ``depth sqrt(2)`` standing on a corner, with its horizontal diagonal as the free
    surface."""
    p = np.array([[-depth, depth, 0.0], [depth, depth, 0.0]])
    mesh = MeshTri(p, np.array([[0], [1], [2]])).refined(5)
    top = depth * (1 - 1e-9)
    mesh = mesh.with_boundaries(
        {
            "surface": lambda x: x[1] > top,
            "left": lambda x: (x[0] < 0) & (x[1] < top),
            "right": lambda x: (x[0] > 0) & (x[1] < top),
        }
    )
    conditions = {"surface": "free_surface", "left": ("rough", 0.0), "right": ("rough", 0.0)}
    return MeshCell(mesh, conditions, kind="planar")


def test_a_v_trough_of_known_eigenvalue():
    """The least Dirichlet mode of the square of side a, sin(pi x / a) sin(pi y / a), is
    symmetric about the diagonals: on the half square it satisfies zero flux on the diagonal,
    with kappa = 2 pi^2 / a^2 = pi^2 / depth^2. A trough of depth pi A d / sqrt(dmu) is then
    exactly at its stopping height. P2 on 1024 triangles: measured 2e-6 in H_stop, 5e-6 in
    the rate per dmu (2026-12-25); the tolerances leave a margin of 5."""
    deg = 25.0
    depth = math.pi * A * D / math.sqrt(excess(deg))
    cell = _v_trough(depth)
    theta = math.radians(deg)
    assert abs(section_growth_rate(theta, D, cell)) < 3e-5 * excess(deg)
    assert h_stop_section(theta, D, cell) == pytest.approx(depth, rel=1e-5)
    # the same mesh with the conditions given per tag: g = 0 on the walls
    conditions = {"surface": "zero_flux", "left": "dirichlet", "right": "dirichlet"}
    assert h_stop_section(theta, D, cell.mesh, conditions) == pytest.approx(depth, rel=1e-5)
    # zero flux everywhere: the constant mode grows whatever the depth
    free = dict.fromkeys(conditions, "zero_flux")
    assert section_growth_rate(theta, D, cell.mesh, free) == pytest.approx(excess(deg), abs=1e-9)
    assert h_stop_section(theta, D, cell.mesh, free) == 0.0


@pytest.mark.parametrize("depth_over_h_stop", [0.1, 6.0])
def test_the_depth_search_from_a_shallow_or_a_deep_mesh(depth_over_h_stop):
    """h_stop_section widens its bracket from the mesh's depth either way to the same depth
    (the rectangle, 16 quadratic elements: 3e-6 from the closed form)."""
    deg, width = 25.0, 12.0 * D
    exact = closed_form(deg, width)
    mesh, conditions = chute_section(width, depth_over_h_stop * exact, n_elements=16)
    got = h_stop_section(math.radians(deg), D, mesh, conditions)
    assert got == pytest.approx(exact, rel=1e-5)


def test_chute_section_tags():
    mesh, conditions = chute_section(3 * D, 2 * D, walls="smooth", n_elements=4)
    assert conditions == {
        "base": "dirichlet",
        "surface": "zero_flux",
        "left": "zero_flux",
        "right": "zero_flux",
    }
    for tag, facets in mesh.boundaries.items():
        assert facets.size == 4, tag
    assert sum(f.size for f in mesh.boundaries.values()) == mesh.boundary_facets().size


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"theta": 0.0}, "theta"),
        ({"theta": math.pi / 2}, "theta"),
        ({"theta": 25.0}, "theta"),  # degrees typed for radians
        ({"theta": math.radians(20.0)}, "theta"),  # below the angle of repose, 20.9 deg
        ({"theta": math.atan(MU_S)}, "theta"),  # at it
        ({"width": 0.0}, "width"),
        ({"width": -1e-3}, "width"),
        ({"d": 0.0}, "d"),
        ({"walls": "sticky"}, "walls"),
        ({"base": "rough"}, "base"),
        ({"element": "P3"}, "element"),
        ({"n_elements": 1}, "n_elements"),
    ],
)
def test_bad_input_names_the_parameter(kwargs, name):
    args = {"theta": math.radians(25.0), "d": D, "width": 10 * D, **kwargs}
    with pytest.raises(InputError, match=name):
        h_stop_chute(**args)


def test_bad_sections_are_refused():
    theta = math.radians(25.0)
    mesh, conditions = chute_section(3 * D, 2 * D, n_elements=2)
    with pytest.raises(InputError, match="surface"):
        section_growth_rate(theta, D, mesh, {k: v for k, v in conditions.items() if k != "surface"})
    with pytest.raises(InputError, match="lid"):
        section_growth_rate(theta, D, mesh, {**conditions, "lid": "zero_flux"})
    with pytest.raises(InputError, match=r"conditions\['base'\]"):
        section_growth_rate(theta, D, mesh, {**conditions, "base": "rough"})
    with pytest.raises(InputError, match="conditions"):
        section_growth_rate(theta, D, mesh)
    with pytest.raises(InputError, match="element"):
        section_growth_rate(theta, D, mesh, conditions, element="Q2")
    with pytest.raises(InputError, match="MeshTri1"):
        section_growth_rate(theta, D, MeshLine(), {})
    with pytest.raises(InputError, match="planar"):
        axi = MeshCell(
            _v_trough(D).mesh.translated((2 * D, 0.0)),
            {"surface": "free_surface", "left": ("rough", 0.0), "right": ("rough", 1.0)},
        )
        section_growth_rate(theta, D, axi)


def test_small_and_large_problems_agree():
    """The dense solve (up to DENSE_LIMIT unknowns) and ARPACK's give the same eigenvalue on
    the same mesh; a mesh with every node on a g = 0 boundary has no unknowns."""
    import granular_fluidity.flows.incline_section as section

    theta = math.radians(25.0)
    mesh, conditions = chute_section(4 * D, 3 * D, n_elements=10)
    sparse = section_growth_rate(theta, D, mesh, conditions)  # 380 unknowns with P2
    free = dict.fromkeys(conditions, "zero_flux")  # the constant mode, kappa = 0
    sparse_free = section_growth_rate(theta, D, mesh, free)
    old = section.DENSE_LIMIT
    try:
        section.DENSE_LIMIT = 1000
        dense = section_growth_rate(theta, D, mesh, conditions)
        dense_free = section_growth_rate(theta, D, mesh, free)
    finally:
        section.DENSE_LIMIT = old
    assert sparse == pytest.approx(dense, abs=1e-12)
    assert [sparse_free, dense_free] == pytest.approx([excess(25.0)] * 2, abs=1e-12)
    square = MeshTri().scaled(D).with_boundaries({"all": lambda x: x[0] > -1.0})
    with pytest.raises(InputError, match="no unknowns"):
        section_growth_rate(theta, D, square, {"all": "dirichlet"}, element="P1")


def test_a_failed_eigenvalue_solve_says_so(monkeypatch):
    """ARPACK's failure, or a non-finite eigenvalue, raises SolverError (never a NaN rate)."""
    import scipy.sparse.linalg as spla

    import granular_fluidity.flows.incline_section as section
    from granular_fluidity import SolverError

    theta = math.radians(25.0)
    mesh, conditions = chute_section(4 * D, 3 * D, n_elements=10)

    def no_convergence(*args, **kwargs):
        raise spla.ArpackNoConvergence("no convergence", np.array([]), np.array([]))

    monkeypatch.setattr(section.spla, "eigsh", no_convergence)
    with pytest.raises(SolverError, match="eigenvalue solve failed"):
        section_growth_rate(theta, D, mesh, conditions)
    monkeypatch.setattr(section.spla, "eigsh", lambda *a, **k: (np.array([np.nan]), None))
    with pytest.raises(SolverError, match="nan"):
        section_growth_rate(theta, D, mesh, conditions)
