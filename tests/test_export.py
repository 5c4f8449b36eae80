"""Export of a solution: the .vtu file read back with meshio, and the JSON-ready summary.

Coarse meshes (h = d / 2 of a 2.2 mm grain, no coarse pre-solve): about a second in all.
"""

import json
import math
import re

import meshio
import numpy as np
import pytest

from conftest import solve_small_deep
from granular_fluidity import SolverOptions, solve_split_bottom
from granular_fluidity.flows.linear_shear import solve_linear_shear

FIELDS = ("omega", "v_theta", "g", "mu", "I", "P")
OPT = SolverOptions(coarse_levels=0)


@pytest.fixture(scope="module")
def sol():
    return solve_split_bottom(H=15e-3, d=2.2e-3, h=1.1e-3, options=OPT)


@pytest.fixture(scope="module")
def deep():
    return solve_small_deep(20e-3)


def test_vtu_roundtrip_fields_and_points(sol, tmp_path):
    path = sol.save(tmp_path / "cell.vtu")
    assert path.exists() and path.stat().st_size > 0
    m = meshio.read(path)
    assert m.points.shape == (sol.r.size, 3)
    np.testing.assert_allclose(m.points[:, 0], sol.r, rtol=0, atol=1e-15)
    np.testing.assert_allclose(m.points[:, 1], sol.z, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(m.points[:, 2], 0.0)
    for name in FIELDS:
        assert name in m.point_data, name
        np.testing.assert_allclose(
            np.asarray(m.point_data[name]).ravel(),
            np.asarray(getattr(sol, name)),
            rtol=1e-15,
            atol=0,
            err_msg=name,
        )
    # the mesh connectivity survives too: quadrilaterals, one per element
    quads = [c for c in m.cells if c.type == "quad"]
    assert len(quads) == 1 and quads[0].data.shape == (sol.mesh.t.shape[1], 4)
    np.testing.assert_array_equal(quads[0].data, sol.mesh.t.T)


def test_vtu_fields_are_physical(sol, tmp_path):
    m = meshio.read(sol.save(tmp_path / "cell.vtu"))
    om = np.asarray(m.point_data["omega"])
    assert om.min() >= -1e-9 and om.max() <= 1 + 1e-9
    np.testing.assert_allclose(m.point_data["v_theta"], sol.cell.Omega * sol.r * om, rtol=1e-12)
    assert np.all(np.asarray(m.point_data["g"]) > 0)
    assert np.all(np.asarray(m.point_data["P"]) > 0)


def test_vtu_roundtrip_column(tmp_path):
    res = solve_linear_shear(depth=10e-3, d=1e-3)
    col = res.solution
    m = meshio.read(col.save(tmp_path / "column.vtu"))
    np.testing.assert_allclose(m.points[:, 1], col.z, rtol=0, atol=1e-15)
    for name in ("omega", "g", "mu", "I", "P"):
        np.testing.assert_allclose(
            np.asarray(m.point_data[name]).ravel(),
            getattr(col, name),
            rtol=1e-15,
            atol=0,
            err_msg=name,
        )
    assert "v_theta" not in m.point_data  # a planar column has no azimuthal velocity


# keys of physical quantities must carry their unit; these are dimensionless or not numbers
DIMENSIONLESS = {
    "converged",
    "message",
    "iterations",
    "damped_steps",
    "quasi_newton_steps",
    "linear_counts",
    "continuation",
    "nodes",
    "residual_history",
    "form",
    "surcharge",
    "fluidity_floor",
    "grad_eps",
    "erf_max_misfit",
    "omega_p",
    "case",
    "levels",
    "picard_history",
    "coarse_levels",
    "krylov_iterations",
    "linear_solvers",
    "linear_fallbacks",
}
UNIT = re.compile(r"_(m|s|Nm|rad_s|Pa|m_s|m_s2|per_s)$")


@pytest.mark.parametrize("which", ["shallow", "deep"])
def test_to_dict_is_json_with_units(which, sol, deep):
    s = sol if which == "shallow" else deep
    dct = s.to_dict()
    text = json.dumps(dct, allow_nan=False)  # strict JSON: no NaN, numpy types or arrays
    back = json.loads(text)
    assert back.keys() == dct.keys()
    for key in (
        "R_c_m",
        "W_m",
        "d_m",
        "h_m",
        "H_m",
        "Ri_m",
        "Ro_m",
        "Rs_m",
        "Omega_rad_s",
        "wall_time_s",
        "torque_rotating_Nm",
        "torque_fixed_Nm",
        "erf_max_misfit",
    ):
        assert key in dct, key
    for key, val in dct.items():
        if isinstance(val, (int, float)) and not isinstance(val, bool) and key not in DIMENSIONLESS:
            assert UNIT.search(key), f"key {key!r} has no unit suffix"
    assert math.isclose(back["d_m"], 2.2e-3) and back["converged"] is True
    if which == "deep":
        assert 0.0 <= back["omega_p"] <= 1.0
    else:
        assert back["Ri_m"] < back["R_c_m"] < back["Rs_m"] and 0 < back["W_m"] < 0.02
