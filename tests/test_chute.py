"""A chute between side walls (cells/chute.py, flows/chute.py): the mesh-cell solve with
gravity along the flow against the 1-D inclined layer of flows/incline.py."""

import math

import numpy as np
import pytest

from granular_fluidity import InputError
from granular_fluidity.cells.chute import chute, graded_nodes
from granular_fluidity.fem.discretize_mesh import discretize_mesh_cell
from granular_fluidity.flows.chute import solve_chute
from granular_fluidity.flows.incline import solve_incline
from granular_fluidity.flows.incline_column import solve_incline_column
from granular_fluidity.model.materials import GLASS_BEADS, GRAVITY

D = 1e-3
THETA = math.radians(24.0)
V = math.sqrt(GRAVITY * D)


@pytest.mark.parametrize("base", ["zero_flux", "dirichlet"])
def test_smooth_walls_give_the_infinite_layer_everywhere(base: str) -> None:
    # smooth walls carry no traction: the flow is uniform across (round-off) and is the
    # 1-D layer's. Measured with Q2 at h = d/2, H = 10 d: 1.1e-4 (zero flux) and 4.5e-5 (g = 0)
    # in the surface velocity; 3e-4 is the stated tolerance of this element size
    H, width = 10 * D, 1 * D
    sol = solve_chute(THETA, width, H, D, walls="smooth", base=base, h=D / 2)
    ref = solve_incline(THETA, H, D, base=base)
    X = sol.disc.basis.doflocs
    v = V * sol.omega
    for zk in np.unique(np.round(X[1], 12)):
        row = np.abs(X[1] - zk) < 1e-12
        assert np.ptp(v[row]) < 1e-9 * ref.u_surface
    top = np.abs(X[1] - H) < 1e-12
    assert abs(v[top].mean() / ref.u_surface - 1.0) < 3e-4
    inner = (X[1] > 0.5 * D) & (X[1] < H - 0.5 * D)
    v_ref = np.interp(X[1][inner], ref.z, ref.v)
    assert np.max(np.abs(v[inner] - v_ref)) < 5e-4 * ref.u_surface


def test_wide_rough_chute_has_the_layer_profile_at_its_centre() -> None:
    # width 80 d, depth 5 d: the drag of the rough walls decays over about the depth across
    # the chute (the centre's surface deficit is 7.5% at width 40 d, 0.18% at 80 d, measured
    # with Q2 at h = d); at 80 d the centre's profile is the 1-D layer's within 0.5%
    H, width = 5 * D, 80 * D
    sol = solve_chute(THETA, width, H, D, walls="rough")
    ref = solve_incline(THETA, H, D, base="zero_flux")
    X = sol.disc.basis.doflocs
    v = V * sol.omega
    centre = np.abs(X[0] - width / 2) < 1e-12
    v_ref = np.interp(X[1][centre], ref.z, ref.v)
    assert np.max(np.abs(v[centre] - v_ref)) < 5e-3 * ref.u_surface
    walls = (np.abs(X[0]) < 1e-12) | (np.abs(X[0] - width) < 1e-12)
    assert np.all(v[walls] == 0.0)


def test_chute_cell_tags_and_grading() -> None:
    cell = chute(4 * D, 2 * D, d=D, base_first=1e-3 * D)
    assert set(cell.conditions) == {"base", "top", "wall_left", "wall_right"}
    assert cell.conditions["wall_left"] == ("rough", 0.0)
    z = graded_nodes(2 * D, D / 2, 1e-3 * D)
    assert z[0] == 0.0 and z[-1] == 2 * D and np.all(np.diff(z) > 0)
    assert abs(z[1] - 1e-3 * D) < 1e-15 and np.max(np.diff(z)) <= D / 2 * (1 + 1e-12)
    steps = np.diff(z)
    assert np.allclose(steps[1:40] / steps[:39], 1.03, rtol=1e-12)


def test_robin_base_on_the_mesh_is_the_columns() -> None:
    # a large Robin guard (l = 0.1 d) moves the flow by several percent; the facet load of the
    # mesh path (Q2 on the chute, smooth walls) and the nodal load of the 1-D column must give
    # the same layer. Measured: 7.6e-5 apart with Q2 graded from 0.1 d and the column at
    # h = d/160 (the column moves by 1.9e-4 from d/80 to d/160, second order); 2e-4 allows for
    # the two meshes' errors
    H = 5 * D
    sol = solve_chute(THETA, 1 * D, H, D, walls="smooth", base="dirichlet", h=D / 2,
                      base_length=0.1)  # fmt: skip
    col = solve_incline_column(THETA, H, D, base_length=0.1, h=D / 160)
    ref = solve_incline(THETA, H, D, base="dirichlet")
    top = np.abs(sol.disc.basis.doflocs[1] - H) < 1e-12
    u_top = V * sol.omega[top].mean()
    assert abs(col.u_surface / ref.u_surface - 1.0) > 1e-2  # the guard is not negligible here
    assert abs(u_top / col.u_surface - 1.0) < 2e-4


def test_bad_input_names_the_parameter() -> None:
    with pytest.raises(InputError, match="walls"):
        chute(4 * D, 2 * D, d=D, walls="sticky")
    with pytest.raises(InputError, match="h must be"):
        chute(4 * D, 2 * D, h=1.5 * D)
    cell = chute(4 * D, 2 * D, d=D)
    with pytest.raises(InputError, match="fluidity_robin"):
        discretize_mesh_cell(cell, GLASS_BEADS, D, fluidity_robin={"floor": 1e-7})
    with pytest.raises(InputError, match="theta"):
        discretize_mesh_cell(cell, GLASS_BEADS, D, theta=2.0)
    with pytest.raises(InputError, match="base"):
        solve_chute(THETA, 4 * D, 2 * D, D, base="sticky")
    with pytest.raises(InputError, match="theta"):
        solve_chute(24.0, 4 * D, 2 * D, D)
