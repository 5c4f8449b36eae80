"""General annular cells: a cell the paper never ran, and torques per boundary."""

import math

import numpy as np
import pytest

from granular_fluidity import AnnularCell, solve_cell

D = 2.2e-3
H = 15e-3


def test_rotating_inner_wall_over_split_floor():
    # inner wall and inner floor (r < 85 mm) rotate, outer floor and outer wall are fixed: the
    # mirror image of the split-bottom cell, which the paper never ran
    cell = AnnularCell(Ri=65e-3, Ro=105e-3, H=H, Omega=0.16, inner=1.0, outer=0.0,
                       floor=((65e-3, 85e-3, 1.0), (85e-3, 105e-3, 0.0)))
    sol = solve_cell(cell, D, h=0.5 * D)
    assert sol.converged
    assert np.all(sol.omega > -1e-6) and np.all(sol.omega < 1 + 1e-6)
    r, om = sol.surface_profile()
    # the surface flow now decreases outwards, from 1 at the inner wall to 0 at the outer one
    assert om[0] == pytest.approx(1.0) and om[-1] == pytest.approx(0.0)
    assert np.all(np.diff(om) <= 1e-9)
    T = sol.boundary_torques()
    assert set(T) == {"inner", "outer", "floor[0]", "floor[1]"}
    assert sol.torque("rotating") == pytest.approx(T["inner"] + T["floor[0]"])
    assert sol.torque("rotating") > 0
    assert abs(sol.torque("total")) < 1e-6 * sol.torque("rotating")


def test_torque_does_not_scale_with_the_prescribed_rate_value():
    # omega = 2 at Omega and omega = 1 at 2 Omega are the same physical wall motion: the same
    # v_theta field and the same torque (the torque is not weighted by the rate value)
    def cell(rate, Omega):
        return AnnularCell(Ri=51e-3, Ro=63e-3, H=10e-3, Omega=Omega, inner=rate, outer=0.0,
                           floor=((51e-3, 63e-3, None),))

    a = solve_cell(cell(2.0, 1e-4), 0.75e-3, h=0.375e-3)
    b = solve_cell(cell(1.0, 2e-4), 0.75e-3, h=0.375e-3)
    assert a.converged and b.converged
    vmax = 2e-4 * 51e-3
    np.testing.assert_allclose(a.v_theta, b.v_theta, atol=1e-6 * vmax)
    assert a.torque("rotating") == pytest.approx(b.torque("rotating"), rel=1e-6)
    assert a.torque("inner") == pytest.approx(a.torque("rotating"))
    assert a.torque("fixed") == pytest.approx(-a.torque("rotating"), rel=1e-6)
    with pytest.raises(ValueError, match="which"):
        a.torque("floor[0]")  # the smooth floor is not a rough boundary


def test_torque_is_2pi_times_the_reactions():
    cell = AnnularCell(Ri=65e-3, Ro=105e-3, H=H, inner=0.0, outer=1.0,
                       floor=((65e-3, 85e-3, 0.0), (85e-3, 105e-3, 1.0)))
    sol = solve_cell(cell, D, h=0.5 * D)
    R = sol.reactions()
    nodes = sol.disc.dirichlet
    # every prescribed node's reaction is counted once in the total
    assert sol.torque("total") == pytest.approx(2 * math.pi * R[nodes].sum(), abs=1e-12)


@pytest.mark.parametrize("bp, h", [([0.065, 0.085, 0.105], 3e-4), ([0.0, 0.02], 7e-4),
                                   ([0.0, 1e-4, 0.02], 1e-3)])
def test_axis_count_is_the_number_of_axis_nodes(bp, h):
    # the mesh-size cap of the solve functions counts nodes without building the mesh
    from granular_fluidity.mesh import axis_count, axis_nodes

    assert axis_count(bp, h) == axis_nodes(bp, h).size
