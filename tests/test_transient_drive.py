"""Boundary rates per boundary in a flow in time: the prescribed values at a time, the flow of
a boundary whose drive is a factor against a cell whose rate is that factor, and bad drives;
the progress line."""

from __future__ import annotations

import math

import numpy as np
import pytest

from granular_fluidity import InputError
from granular_fluidity.cells.annular import AnnularCell
from granular_fluidity.fem.discretize import discretize_annular
from granular_fluidity.flows.transient import transient_cell
from granular_fluidity.model.guards import Guards
from granular_fluidity.model.materials import GLASS_BEADS
from granular_fluidity.solve.drive import BoundaryDrive
from granular_fluidity.solve.transient import integrate

RI, RS, RO, H, D = 65e-3, 85e-3, 105e-3, 12e-3, 2.2e-3
# a split width of four grains (two nodes each side of a junction at h = d): the junctions'
# ramps are recomputed from the driven rates
GUARDS = Guards(split_width=4.0)
RAMP = 2e-3  # s, the time over which the drive of the outer floor rises to 1


def cell(outer=1.0):
    """The coarse split-bottom geometry with the outer wall at ``outer``."""
    return AnnularCell(
        Ri=RI, Ro=RO, H=H, inner=0.0, outer=outer, floor=((RI, RS, 0.0), (RS, RO, 1.0))
    )


def disc_of(c):
    return discretize_annular(c, GLASS_BEADS, D, h=D, form="dynamic2014", guards=GUARDS)


def ramp(t):
    return min(1.0, t / RAMP)


def test_prescribed_values_per_boundary():
    """At t = RAMP / 2 with the outer wall held at 0 and the outer floor ramped: 0 on the
    wall and 1/2 on the floor away from its ends, the average of the two, 1/4, at the corner,
    which is now a junction (it was none at the cell's own rates, both 1), and the linear ramp
    of half width 2 d towards it at the nodes next to it (one element, h = d, away: 3/8 on
    the floor, 1/8 on the wall); the discretization's own values with every factor 1."""
    disc = disc_of(cell())
    bd = BoundaryDrive(disc, {"outer": lambda t: 0.0, "floor[1]": ramp})
    vals = dict(zip(disc.dirichlet.tolist(), bd.values(0.5 * RAMP)))
    r, z = disc.basis.doflocs
    wall = [i for i in disc.boundaries["outer"][0] if z[i] > 2.5 * D]
    floor = [i for i in disc.boundaries["floor[1]"][0] if RS + 2.5 * D < r[i] < RO - 2.5 * D]
    corner = [i for i in disc.boundaries["outer"][0] if z[i] < 1e-9]
    assert wall and floor and len(corner) == 1
    assert all(vals[i] == 0.0 for i in wall)
    assert all(vals[i] == 0.5 for i in floor)
    assert vals[corner[0]] == pytest.approx(0.25, abs=1e-15)
    on_floor = [i for i in disc.boundaries["floor[1]"][0] if r[i] < RO - 1e-9]
    next_floor = max(on_floor, key=lambda i: r[i])
    next_wall = min(wall + [i for i in disc.boundaries["outer"][0] if z[i] > 1e-9], key=z.item)
    s_floor, s_wall = RO - r[next_floor], z[next_wall]  # 2 mm each (h <= d)
    assert 0 < s_floor < 2 * D and 0 < s_wall < 2 * D
    assert vals[next_floor] == pytest.approx(0.25 + 0.25 * s_floor / (2 * D), abs=1e-15)
    assert vals[next_wall] == pytest.approx(0.25 - 0.25 * s_wall / (2 * D), abs=1e-15)
    ones = BoundaryDrive(disc, {"outer": lambda t: 1.0, "floor[1]": lambda t: 1.0})
    assert np.array_equal(ones.values(0.3), disc.u_D)
    # the fixed boundaries keep 0 whatever their factor
    fixed = BoundaryDrive(disc, {"inner": lambda t: 7.0, "floor[0]": lambda t: -3.0})
    assert np.array_equal(fixed.values(0.1), disc.u_D)


@pytest.mark.parametrize("factor", [0.0, 0.5])
def test_a_boundary_driven_at_a_factor_is_a_cell_with_that_rate(factor):
    """The start-up with the outer wall driven at ``factor`` and the outer floor ramped is the
    start-up, under the single ramp, of the cell whose outer wall turns at ``factor``: the
    prescribed values agree to rounding at every time, so the two runs take the same steps
    and their states agree to 1e-10 (rounding, amplified by the Newton solves; a wrong
    factor on one boundary changes u by the size of the flow)."""
    t_end, saves = 5e-3, [1e-3, 2.5e-3, 5e-3]
    per = transient_cell(
        cell(),
        D,
        t_end,
        h=D,
        guards=GUARDS,
        drive={"outer": lambda t: factor * ramp(t), "floor[1]": ramp},
        save_times=saves,
    )
    ref = transient_cell(cell(factor), D, t_end, h=D, guards=GUARDS, drive=ramp, save_times=saves)
    assert per.success and ref.success
    np.testing.assert_array_equal(per.t, ref.t)
    assert np.max(np.abs(per.u - ref.u)) < 1e-10
    assert np.max(np.abs(per.s - ref.s)) < 1e-10
    # the flow itself differs from that of the cell's own rates, by the size of u
    own = transient_cell(cell(), D, t_end, h=D, guards=GUARDS, drive=ramp, save_times=saves)
    assert np.max(np.abs(own.u - per.u)) > 0.1


def test_bad_drives():
    disc = disc_of(cell())
    with pytest.raises(InputError, match=r"'top'.*'inner', 'outer', 'floor\[0\]', 'floor\[1\]'"):
        BoundaryDrive(disc, {"top": ramp})
    with pytest.raises(InputError, match=r"drive\['outer'\] must be a function"):
        BoundaryDrive(disc, {"outer": 2.0})
    with pytest.raises(InputError, match="drive must be a function"):
        BoundaryDrive(disc, 2.0)
    bd = BoundaryDrive(disc, {"outer": lambda t: math.nan})
    with pytest.raises(InputError, match=r"drive\['outer'\] must return a finite number"):
        bd.values(0.0)
    with pytest.raises(InputError, match=r"drive\['floor\[1\]'\].*raised ZeroDivisionError"):
        integrate(disc, 1e-3, drive={"floor[1]": lambda t: 1.0 / (t - t)})


def test_progress_line(capsys):
    """With ``progress=0`` a line per accepted step and a final one, on stderr, in simulated
    time with the step; none by default."""
    disc = disc_of(cell())
    run = integrate(disc, 2e-3, progress=0.0)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == run.accepted_steps + 1
    assert err[-1].startswith("flow in time: t = 0.002 s of 0.002 s (100.0%), step ")
    assert f"{run.accepted_steps} steps accepted" in err[-1]
    integrate(disc, 2e-3)
    assert capsys.readouterr().err == ""
    # throttled: an interval longer than the run gives the final line only
    integrate(disc, 2e-3, progress=3600.0)
    assert len(capsys.readouterr().err.strip().splitlines()) == 2  # the first step, the end
    with pytest.raises(InputError, match="progress"):
        integrate(disc, 2e-3, progress=-1.0)
