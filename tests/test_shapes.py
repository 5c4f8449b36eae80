"""The gmsh shapes (granular_fluidity.cells.shapes): tags and conditions, areas and volumes against
the geometry's formulas, the rectangle against the structured solver, the disk split-bottom against
the omega -> 1 - omega image of the structured deep cell, torque convergence of the disk and
conical-floor cells, the planar channel as the large-radius limit of an axisymmetric cell, and the
input checks."""

import math
import os
import signal
import sys

import numpy as np
import pytest
import skfem

from granular_fluidity import InputError, MeshCell, solve_mesh_cell, solve_split_bottom
from granular_fluidity.results.solution import fit_erf

gmsh = pytest.importorskip("gmsh")
from granular_fluidity.cells import shapes

D = 2.2e-3


def _measure(cell):
    """(area m^2, volume of revolution 2 pi int r dA m^3, boundary length per tag m)."""
    m = cell.mesh
    b = skfem.Basis(m, m.elem(), intorder=2)
    x = np.asarray(b.global_coordinates())[0]
    area = float(np.sum(b.dx))
    vol = float(2 * math.pi * np.sum(b.dx * x))
    lengths = {}
    for tag, f in cell.tags.items():
        a, c = m.p[:, m.facets[0, f]], m.p[:, m.facets[1, f]]
        lengths[tag] = float(np.sum(np.hypot(*(c - a))))
    return area, vol, lengths


# ============================================================ tags, conditions, geometry
def test_split_bottom_shape():
    H, Ri, Rs, Ro = 20e-3, 65e-3, 85e-3, 105e-3
    cell = shapes.split_bottom(H, d=D)
    assert cell.kind == "axisymmetric" and cell.rate == 0.16
    assert isinstance(cell.mesh, skfem.MeshTri1)
    assert cell.conditions == {
        "floor_in": ("rough", 0.0),
        "floor_out": ("rough", 1.0),
        "outer": ("rough", 1.0),
        "top": ("free_surface", None),
        "inner": ("rough", 0.0),
    }
    area, vol, L = _measure(cell)
    assert area == pytest.approx((Ro - Ri) * H, rel=1e-12)
    assert vol == pytest.approx(math.pi * (Ro**2 - Ri**2) * H, rel=1e-12)
    assert L == pytest.approx(
        {"floor_in": Rs - Ri, "floor_out": Ro - Rs, "outer": H, "top": Ro - Ri, "inner": H},
        rel=1e-12,
    )
    # the default h = d: mean longest edge within 30% of it
    assert 0.7 * D < cell.h < 1.3 * D
    # no inner wall: the axis, smooth
    deep = shapes.split_bottom(30e-3, Ri=0.0, Rs=40e-3, Ro=60e-3, h=3e-3)
    assert deep.conditions["axis"] == ("smooth", None) and "inner" not in deep.conditions
    assert _measure(deep)[1] == pytest.approx(math.pi * 60e-3**2 * 30e-3, rel=1e-12)


def test_conical_floor_shape():
    H, Ri, Rs, Ro, ang = 20e-3, 65e-3, 85e-3, 105e-3, 0.3
    cell = shapes.conical_floor(H, angle=ang, h=1e-3)
    area, vol, L = _measure(cell)
    s = math.tan(ang)

    def zf(r):
        return (r - Rs) * s

    # int (H - zf) dr and 2 pi int r (H - zf) dr
    exact_area = (Ro - Ri) * H - s * ((Ro - Rs) ** 2 - (Ri - Rs) ** 2) / 2
    exact_vol = (
        2
        * math.pi
        * (H * (Ro**2 - Ri**2) / 2 - s * ((Ro**3 - Ri**3) / 3 - Rs * (Ro**2 - Ri**2) / 2))
    )
    assert area == pytest.approx(exact_area, rel=1e-12)
    assert vol == pytest.approx(exact_vol, rel=1e-12)
    assert L["floor_out"] == pytest.approx((Ro - Rs) / math.cos(ang), rel=1e-12)
    assert L["outer"] == pytest.approx(H - zf(Ro), rel=1e-12)
    assert L["inner"] == pytest.approx(H - zf(Ri), rel=1e-12)
    assert cell.conditions["floor_out"] == ("rough", 1.0)
    # the floor lies on the cone
    f = cell.tags["floor_in"]
    pts = cell.mesh.p[:, cell.mesh.facets[:, f].ravel()]
    np.testing.assert_allclose(pts[1], zf(pts[0]), atol=1e-15)
    # apex on the axis: a falling floor
    apex = shapes.conical_floor(30e-3, angle=-0.2, Ri=0.0, Rs=30e-3, Ro=60e-3, h=3e-3)
    assert apex.conditions["axis"] == ("smooth", None)


def test_disk_rod_sphere_and_channel_shapes():
    H = 20e-3
    disk = shapes.disk_split_bottom(H, Rs=40e-3, Ro=60e-3, h=2e-3)
    assert disk.conditions == {
        "disk": ("rough", 1.0),
        "floor": ("rough", 0.0),
        "outer": ("rough", 0.0),
        "top": ("free_surface", None),
        "axis": ("smooth", None),
    }
    area, vol, L = _measure(disk)
    assert vol == pytest.approx(math.pi * 60e-3**2 * H, rel=1e-12)
    assert L["disk"] == pytest.approx(40e-3, rel=1e-12)

    rod = shapes.rod_cell(H, a=5e-3, Ro=50e-3, h=2e-3, floor="smooth")
    assert rod.conditions["rod"] == ("rough", 1.0) and rod.conditions["floor"] == ("smooth", None)
    assert _measure(rod)[1] == pytest.approx(math.pi * (50e-3**2 - 5e-3**2) * H, rel=1e-12)

    a, zc, h = 8e-3, 15e-3, 1e-3
    sph = shapes.sphere_cell(30e-3, a=a, z_c=zc, Ro=40e-3, h=h)
    assert sph.conditions["sphere"] == ("rough", 1.0) and sph.conditions["axis"] == ("smooth", None)
    area, vol, L = _measure(sph)
    # the sphere's section is a polygon of chords of about h inscribed in the circle: its
    # area deficit is ~ pi h^2 / 12, the volume's ~ h^2 / a^2 of the sphere's
    hole, ball = 0.5 * math.pi * a * a, 4 / 3 * math.pi * a**3
    assert 0 < area - (40e-3 * 30e-3 - hole) < 0.5 * h * h
    assert 0 < vol - (math.pi * 40e-3**2 * 30e-3 - ball) < 0.02 * ball
    assert L["axis"] == pytest.approx(30e-3 - 2 * a, rel=1e-12)
    assert L["sphere"] == pytest.approx(math.pi * a, rel=2e-3)
    f = sph.tags["sphere"]
    pts = sph.mesh.p[:, sph.mesh.facets[:, f].ravel()]
    np.testing.assert_allclose(np.hypot(pts[0], pts[1] - zc), a, rtol=1e-9)

    ch = shapes.channel(H, width=40e-3, x_s=15e-3, V=2e-3, h=2e-3, walls="smooth")
    assert ch.kind == "planar" and ch.rate == 2e-3
    assert ch.conditions == {
        "floor_fixed": ("rough", 0.0),
        "floor_moving": ("rough", 1.0),
        "top": ("free_surface", None),
        "wall_moving": ("smooth", None),
        "wall_fixed": ("smooth", None),
    }
    area, _, L = _measure(ch)
    assert area == pytest.approx(40e-3 * H, rel=1e-12)
    assert L["floor_fixed"] == pytest.approx(15e-3, rel=1e-12)


def test_quadrilaterals():
    cell = shapes.channel(20e-3, h=2e-3, quads=True)
    assert isinstance(cell.mesh, skfem.MeshQuad1)
    assert _measure(cell)[0] == pytest.approx(40e-3 * 20e-3, rel=1e-12)
    sph = shapes.sphere_cell(30e-3, a=8e-3, Ro=40e-3, h=2e-3, quads=True)
    assert isinstance(sph.mesh, skfem.MeshQuad1)


def test_the_mesh_is_deterministic():
    a = shapes.conical_floor(20e-3, angle=0.2, h=2e-3)
    b = shapes.conical_floor(20e-3, angle=0.2, h=2e-3)
    np.testing.assert_array_equal(a.mesh.p, b.mesh.p)
    np.testing.assert_array_equal(a.mesh.t, b.mesh.t)


def _sigpipe_ignored() -> bool:
    """Whether the kernel's view of this process ignores SIGPIPE (Linux /proc)."""
    with open("/proc/self/status") as f:
        mask = next(int(line.split()[1], 16) for line in f if line.startswith("SigIgn:"))
    return bool(mask & (1 << (signal.SIGPIPE - 1)))


@pytest.mark.skipif(not os.path.exists("/proc/self/status"), reason="needs Linux /proc")
def test_meshing_keeps_sigpipe_ignored():
    """gmsh's initialization resets SIGPIPE to its default (terminate); the shapes restore
    Python's SIG_IGN, so that a write to a closed pipe stays a BrokenPipeError (the test
    suite died with status 141 in a sweep-interruption test run after a gmsh mesh)."""
    assert _sigpipe_ignored()  # Python's own disposition
    shapes.channel(20e-3, h=4e-3)
    assert not gmsh.isInitialized() and _sigpipe_ignored()


def test_gmsh_already_initialized_is_left_running():
    shapes.initialize_gmsh(gmsh)
    try:
        shapes.channel(20e-3, h=4e-3)
        assert gmsh.isInitialized()
    finally:
        gmsh.finalize()


def test_missing_gmsh_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "gmsh", None)  # import gmsh -> ImportError
    with pytest.raises(ImportError, match=r"granular-fluidity\[gmsh\]"):
        shapes.channel(20e-3, h=4e-3)


# ============================================================ input checks
BAD = [
    (shapes.split_bottom, dict(H=0.0, d=D), "H must be in"),
    (shapes.split_bottom, dict(H=20e-3, Rs=60e-3, d=D), r"Rs must be in \(0.065, 0.105\)"),
    (shapes.split_bottom, dict(H=20e-3, Ri=-1e-3, d=D), "Ri must be in"),
    (shapes.split_bottom, dict(H=20e-3, Ro=60e-3, d=D), "Ro must be in"),
    (shapes.split_bottom, dict(H=20e-3, Omega=0.0, d=D), "Omega must be in"),
    (shapes.split_bottom, dict(H=20e-3), "give the element size h"),
    (shapes.split_bottom, dict(H=20e-3, h=-1.0), "h must be in"),
    (shapes.split_bottom, dict(H=20e-3, h=15e-3), r"h must be in \(0, 0.01\]"),
    (shapes.split_bottom, dict(H=20e-3, h=1e-6), "would give about"),
    (shapes.conical_floor, dict(H=20e-3, angle=1.2, d=D), "angle must be in"),
    (
        shapes.conical_floor,
        dict(H=5e-3, angle=0.3, d=D),
        r"H must be in \(0.006186\d*, inf\) m, above the floor",
    ),
    (shapes.disk_split_bottom, dict(H=20e-3, Rs=0.2, d=D), "Rs must be in"),
    (shapes.rod_cell, dict(H=20e-3, a=60e-3, d=D), "a must be in"),
    (shapes.rod_cell, dict(H=20e-3, floor="sticky", d=D), "floor must be one of"),
    (shapes.sphere_cell, dict(H=20e-3, a=12e-3, d=D), r"a must be in \(0, 0.01\)"),
    (shapes.sphere_cell, dict(H=30e-3, a=8e-3, z_c=25e-3, d=D), "z_c must be in"),
    (
        shapes.sphere_cell,
        dict(H=30e-3, a=8e-3, z_c=8.5e-3, d=D),
        "half the smallest of a, the gaps",
    ),
    (shapes.channel, dict(H=20e-3, x_s=40e-3, d=D), "x_s must be in"),
    (shapes.channel, dict(H=20e-3, width=0.0, d=D), "width must be in"),
    (shapes.channel, dict(H=20e-3, walls="wavy", d=D), "walls must be one of"),
    (shapes.channel, dict(H=20e-3, V=-1.0, d=D), "V must be in"),
]


@pytest.mark.parametrize("fn, kw, match", BAD, ids=[f"{f.__name__}-{m[:12]}" for f, _, m in BAD])
def test_bad_numbers(fn, kw, match):
    H = kw.pop("H")
    with pytest.raises(InputError, match=match):
        fn(H, **kw)


def test_quads_must_be_a_bool():
    with pytest.raises(TypeError, match="quads must be True or False"):
        shapes.channel(20e-3, h=4e-3, quads="yes")


# ============================================================ solves
def test_rectangle_reproduces_the_structured_solver():
    """The paper's shallow cell (d = 1.2 mm, H = 20 mm) meshed by gmsh with P1 triangles at the
    paper's h = 0.25 d against solve_split_bottom at the same h: R_c within 0.05 mm, W within
    0.5% (measured: +0.011 mm, -0.08%; at h = 0.5 d the triangles give +0.030 mm, -0.57%
    against the Q1 solution, whose own W falls by 0.85% from 0.5 d to 0.25 d)."""
    d, H = 1.2e-3, 20e-3
    ref = solve_split_bottom(H, d, h=0.25 * d).fit_erf()
    sol = solve_mesh_cell(shapes.split_bottom(H, d=d, h=0.25 * d), d, element="P1")
    assert sol.converged
    fit = sol.fit_erf()
    assert abs(fit.R_c - ref.R_c) < 0.05e-3
    assert abs(fit.W / ref.W - 1) < 5e-3
    assert fit.max_misfit < 0.01


def test_disk_is_one_minus_the_deep_split_bottom_cell():
    """omega -> 1 - omega maps the disk cell (disk rotating, floor and wall fixed) onto the
    structured deep cell with Ri = 0 (floor r < Rs fixed, the rest rotating); both at h = 0.5 d:
    omega_p within 1e-3 (measured 7e-5), the outer wall's torque opposite within 1.5%
    (measured 0.7%), the erf fit of 1 - omega(r, H) within 0.2 mm and 1%."""
    H, Rs, Ro = 20e-3, 40e-3, 60e-3
    ref = solve_split_bottom(H, D, Ri=0.0, Rs=Rs, Ro=Ro, h=0.5 * D)
    sol = solve_mesh_cell(shapes.disk_split_bottom(H, Rs=Rs, Ro=Ro, h=0.5 * D), D)
    assert sol.converged
    r, om = sol.surface_profile()
    assert r[0] == 0.0
    assert abs((1 - om[0]) - ref.omega_p) < 1e-3
    T, T_ref = sol.boundary_torques(), ref.boundary_torques()
    assert abs(-T["outer"] / T_ref["outer"] - 1) < 0.015
    a, b = fit_erf(r, 1 - om), ref.fit_erf()
    assert abs(a.R_c - b.R_c) < 0.2e-3 and abs(a.W / b.W - 1) < 0.01


@pytest.mark.parametrize("shape", ["disk", "cone"])
def test_torque_convergence(shape):
    """The disk split-bottom and conical-floor cells converge at h = 0.5 d and 0.25 d (the
    gmsh mesh at h = d refined once and twice), their torques balance, and the torque on each
    wall that meets no jump of omega changes by under 1% from h to h/2 (measured: disk outer
    wall 0.22%, cone outer 0.02%, inner 0.03%). The floors that carry the split do not
    converge: omega jumps there, the nonlocal model's stress grows like 1/distance (g stays
    bounded, mu = gamma_dot/g does not), and their torques grow by about 2% per halving of h
    (log h), as in the structured solver (+1.6%, +1.7% from 0.5 d to 0.125 d)."""
    if shape == "disk":
        cell = shapes.disk_split_bottom(20e-3, Rs=40e-3, Ro=60e-3, h=D)
        walls = ["outer"]
    else:
        cell = shapes.conical_floor(20e-3, angle=0.3, h=D)
        walls = ["outer", "inner"]
    coarse, fine = (solve_mesh_cell(cell, D, refine=k) for k in (1, 2))
    assert coarse.converged and fine.converged
    for sol in (coarse, fine):
        assert abs(sol.torque("total")) < 1e-8 * sol.torque("rotating")
    for w in walls:
        a, b = coarse.boundary_torques()[w], fine.boundary_torques()[w]
        assert abs(b / a - 1) < 0.01, (w, a, b)


def test_rod_and_sphere_cells_converge():
    for cell in (shapes.rod_cell(20e-3, h=D), shapes.sphere_cell(30e-3, a=8e-3, h=D)):
        sol = solve_mesh_cell(cell, D)
        assert sol.converged
        assert abs(sol.torque("total")) < 1e-8 * sol.torque("rotating")
        assert sol.torque("rotating") > 0


def test_channel_triangles_and_quads():
    """The planar channel split in the middle: the surface band is centred on the split
    (antisymmetry, within 0.05 mm) and triangles and quadrilaterals agree on W within 1%
    (measured 0.3%)."""
    tri, quad = (
        solve_mesh_cell(shapes.channel(20e-3, h=0.5 * D, quads=q), D) for q in (False, True)
    )
    assert tri.converged and quad.converged
    a, b = tri.fit_erf(), quad.fit_erf()
    assert abs(a.R_c - 20e-3) < 0.05e-3 and abs(b.R_c - 20e-3) < 0.05e-3
    assert abs(a.W / b.W - 1) < 0.01


def test_channel_is_the_large_radius_limit_of_the_annular_cell():
    """The planar channel (40 mm wide, 20 mm deep, the floor split in the middle, rough walls
    moving with their halves, V = 1 mm/s) against the same mesh moved out to radius R as an
    axisymmetric split-bottom cell rotating at Omega = V / R_s: the largest nodal difference
    in omega falls as 1/R (measured 0.063, 0.0167, 0.0043 at R = 0.25, 1, 4 m; the ratio over
    a factor 4 in R is 3.9), and at R = 4 m the forces per unit length on the moving parts,
    T / (2 pi R_s^2), agree within 1% (measured 0.1%)."""
    V = 1e-3
    ch = shapes.channel(20e-3, width=40e-3, V=V, h=0.5 * D)
    planar = solve_mesh_cell(ch, D)
    assert planar.converged
    F = planar.boundary_torques()
    m = ch.mesh
    diffs = {}
    for R in (1.0, 4.0):
        p = np.ascontiguousarray(m.p + np.array([[R], [0.0]]))
        cell = MeshCell(
            skfem.MeshTri1(p, m.t).with_boundaries(m.boundaries),
            ch.conditions,
            rate=V / (R + 20e-3),
        )
        sol = solve_mesh_cell(cell, D)
        assert sol.converged
        diffs[R] = float(np.max(np.abs(sol.u - planar.u)))
    assert 3.5 < diffs[1.0] / diffs[4.0] < 4.5, diffs
    assert diffs[4.0] < 6e-3
    T = sol.boundary_torques()
    moving = sum(T[k] for k in ("floor_moving", "wall_moving")) / (2 * math.pi * 4.02**2)
    assert abs(moving / (F["floor_moving"] + F["wall_moving"]) - 1) < 0.01
