"""What a flow in time gives its users: the torques with the inertia of the material next to
the walls (a closed form: a ring spun up rigidly), the energy balance of a start-up (the work
put in at the walls equals the dissipated energy plus the change of kinetic energy, and the
defect is second order in the step), the observables at every saved time against the
snapshots, the files (a VTU series with its .pvd collection, an NPZ archive, the JSON record)
and the figures."""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET

import meshio
import numpy as np
import pytest

from granular_fluidity import InputError
from granular_fluidity.cells.annular import AnnularCell
from granular_fluidity.fem.discretize import discretize_annular
from granular_fluidity.flows.transient import transient_linear_shear, transient_split_bottom
from granular_fluidity.model.materials import GLASS_BEADS
from granular_fluidity.plotting.transient import plot_profiles_in_time, plot_torque_history
from granular_fluidity.results.transient import TransientSolution
from granular_fluidity.results.transient_observables import saved_rates
from granular_fluidity.solve.options import SolverOptions
from granular_fluidity.solve.time_step import mass_matrices
from granular_fluidity.solve.transient import TimeOptions, integrate

MAT = GLASS_BEADS
H_SB, D_SB = 20e-3, 2.2e-3  # a coarse split-bottom cell (h = d)


@pytest.fixture(scope="module")
def column():
    """The start-up of linear shear with gravity at a plate speed of 1 cm/s (10 ms, every
    step saved): the velocity localizes at the plate and the kinetic energy falls by about
    2% of the work put in, so the balance sees the inertia."""
    return transient_linear_shear(10e-3, h=10e-3 / 40, V=1e-2)


@pytest.fixture(scope="module")
def split():
    """The start-up of a coarse split-bottom cell, 5 ms, every step saved, at the default
    tolerances."""
    return transient_split_bottom(H_SB, D_SB, 5e-3, h=D_SB)


@pytest.fixture(scope="module")
def deep():
    """A cell without inner wall (Ri = 0), a few saved times."""
    return transient_split_bottom(
        30e-3, 2.2e-3, 4e-3, Ri=0.0, Rs=45e-3, Ro=60e-3, h=3e-3, save_times=[1e-3, 2e-3, 4e-3]
    )


def _relative_defect(tr):
    bal = tr.energy_balance()
    return bal["defect"][-1] / bal["work_in"][-1], bal


# ------------------------------------------------------------------ inertia at the walls


def test_the_torque_spinning_up_a_rigid_ring_is_its_angular_momentum_rate():
    """Every wall of a ring turning at ``drive(t) = t / tau`` (from rest, slowly enough that
    the stress ratio stays far below mu_s and the material turns rigidly, its fluidity
    decaying): the walls' total torque is the rate of change of the angular momentum,
    ``I Omega / tau`` with ``I = pi phi rho_s H (Ro^4 - Ri^4) / 2``. The stress alone (the
    snapshots' torque) leaves out the inertia of the material at the wall nodes and misses it
    by tens of percent. Tolerance 1e-6: the BDF derivative is exact for a u linear in t;
    what remains is the Newton tolerance and the rate
    of the interior's lag behind the walls, which is set up in the first microsecond and then
    relaxes (compared from 1 ms on). The first saved state, which no step solved, is left
    out."""
    Ri, Ro, H, tau = 65e-3, 105e-3, 12e-3, 1.0
    cell = AnnularCell(Ri=Ri, Ro=Ro, H=H, inner=1.0, outer=1.0, floor=((Ri, Ro, 1.0),))
    disc = discretize_annular(cell, MAT, 2.2e-3, h=2.2e-3, form="dynamic2014")
    start = (np.zeros(disc.N), np.full(disc.N, math.log(1e-6)))
    run = integrate(disc, 5e-3, start=start, drive=lambda t: t / tau)
    tr = TransientSolution(disc, run, cell=cell)
    assert tr.saves_steps
    late = tr.t >= 1e-3
    assert np.count_nonzero(late) >= 3
    inertia = math.pi * MAT.phi * MAT.rho_s * H * (Ro**4 - Ri**4) / 2
    exact = inertia * cell.Omega / tau
    np.testing.assert_allclose(tr.torque("total")[late], exact, rtol=1e-6)
    np.testing.assert_allclose(tr.torque("rotating")[late], exact, rtol=1e-6)
    stress = tr.torque("total", inertia=False)[late]
    assert np.all(np.abs(stress - exact) > 0.1 * exact)
    # the power the walls put in is the rate of the kinetic energy (nothing is dissipated)
    np.testing.assert_allclose(
        tr.input_power()[late], inertia * cell.Omega**2 * tr.t[late] / tau**2, rtol=1e-6
    )


def test_the_rates_of_saved_states():
    """The rates at the saved times: the integrator's BDF2 derivative is exact for a
    quadratic in t after the two backward-Euler half steps; the derivative of the quadratic
    through neighbouring saved states (runs with ``save_times``) at every saved time."""
    t = np.array([0.0, 0.5, 1.0, 1.7, 2.1, 3.4, 5.0])
    u = np.column_stack([t**2 - 3 * t, 2 * t + 1])
    exact = np.column_stack([2 * t - 3, np.full(t.size, 2.0)])
    np.testing.assert_allclose(saved_rates(t, u, bdf=False), exact, rtol=1e-12, atol=1e-12)
    bdf = saved_rates(t, u, bdf=True)
    np.testing.assert_allclose(bdf[3:], exact[3:], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(bdf[1], (u[1] - u[0]) / 0.5)  # backward Euler
    np.testing.assert_array_equal(bdf[0], bdf[1])


def test_the_stress_torque_is_the_snapshots(split):
    """Without inertia, the torques at every saved time are those of the snapshots' steady
    stress (the same reactions, to round-off); the torque of the rotating parts with inertia
    approaches them as the flow settles."""
    T = split.boundary_torques(inertia=False)
    for k in (1, len(split.t) // 2, -1):
        snap = split.snapshot(k).boundary_torques()
        for name, val in snap.items():
            assert T[name][k] == pytest.approx(val, rel=1e-12, abs=1e-18)
    full = split.torque("rotating")
    assert full[-1] == pytest.approx(split.snapshot(-1).torque("rotating"), rel=1e-3)


# ------------------------------------------------------------------ the energy balance


def test_the_discrete_power_balance_holds_at_every_step():
    """At every saved step the input power (the reaction of the full residual at the walls
    times their velocity) is the dissipated power ``int (P/g) gamma_dot^2`` plus the rate
    of the kinetic energy the integrator's derivative gives, ``c u . M_u du/dt``, where the
    free rows of the residual vanish: here to 1e-10 (``SolverOptions(rtol=1e-10)``, the
    momentum residual test of every step). Tolerance 1e-7 of the largest input (measured
    1.6e-10; at the default rtol, 1e-6, the free rows leave 2e-6)."""
    tr = transient_linear_shear(10e-3, h=10e-3 / 40, V=1e-2, options=SolverOptions(rtol=1e-10))
    assert tr.saves_steps
    mass = mass_matrices(tr.disc, np.arange(0)).uu
    c = tr.scales.power
    du = tr.rates()
    kin_rate = np.array([c * u @ (mass @ v) for u, v in zip(tr.u, du)])
    p_in = tr.input_power()
    np.testing.assert_allclose(
        p_in[1:], tr.dissipated_power()[1:] + kin_rate[1:], rtol=1e-7, atol=1e-7 * p_in.max()
    )


@pytest.mark.parametrize("which", ["column", "split"])
def test_energy_balance_of_a_start_up(which, column, split):
    """From rest, the work put in at the walls equals the dissipated energy plus the change
    of kinetic energy, to 1e-3 of the input at every saved time (measured at the end: 8.7e-5
    in the column after 10 ms, 3.7e-4 in the split-bottom cell after 5 ms). The kinetic
    energy changes by about 2% (column) and 6% (split-bottom) of the input, so leaving it
    out, or 2% more dissipation, breaks the balance by 20 times the tolerance; leaving the
    inertia of the material at the wall nodes out of the input power (the stress alone)
    raises the split-bottom cell's defect to 1.2e-3. The defect is the trapezoidal rule's and
    the BDF derivative's error over the saved steps (second order: see the next test)."""
    tr = column if which == "column" else split
    rel, bal = _relative_defect(tr)
    assert abs(rel) < 1e-3
    assert abs(bal["kinetic_change"][-1]) > 1e-2 * bal["work_in"][-1]
    assert np.all(np.abs(bal["defect"]) <= 1e-3 * bal["work_in"][-1])


def test_the_balance_defect_is_second_order_in_the_step(split):
    """Ten times smaller tolerances take about twice as many steps (BDF2: the step goes as
    tol^(1/3)) and divide the balance defect by about 4 (measured 3.7e-4 -> 9.1e-5 of the
    input over 5 ms of the split-bottom start-up): second order in the step. A first-order
    rule (the right-end rectangle on the steps) only halves it, so the bound 3 tells them
    apart; so does the input power of the stress alone (1.19e-3 -> 0.91e-3)."""
    topt = TimeOptions(u_tol=1e-5, s_tol=1e-4)
    fine = transient_split_bottom(H_SB, D_SB, 5e-3, h=D_SB, time_options=topt)
    assert fine.nit > 1.5 * split.nit
    coarse_defect, fine_defect = (abs(_relative_defect(tr)[0]) for tr in (split, fine))
    assert coarse_defect / fine_defect > 3.0


# ------------------------------------------------------------------ the observables in time


def test_observables_at_every_saved_time(deep):
    """omega_p, the surface profiles and the kinetic energy at each saved time are those of
    the snapshots; the observables' series have one value per saved time and unit keys."""
    r, om = deep.surface_profiles()
    assert om.shape == (len(deep.t), r.size)
    for k in range(len(deep.t)):
        snap = deep.snapshot(k)
        r_k, om_k = snap.surface_profile()
        np.testing.assert_array_equal(r, r_k)
        np.testing.assert_array_equal(om[k], om_k)
        assert deep.omega_p[k] == snap.omega_p
    obs = deep.observables()
    assert {"t_s", "omega_p", "kinetic_energy_J", "input_power_W", "work_in_J"} <= obs.keys()
    assert all(len(v) == len(deep.t) for v in obs.values())
    assert "torque_floor[1]_Nm" in obs
    text = deep.summary()
    assert "torque on the moving boundaries" in text and "N m" in text and "omega_p" in text


def test_the_column_reports_stresses(column):
    obs = column.observables()
    assert {"stress_top_Pa", "stress_bottom_Pa", "input_power_W_per_m2"} <= obs.keys()
    assert "Pa" in column.summary()
    with pytest.raises(AttributeError):
        column.omega_p  # noqa: B018
    with pytest.raises(ValueError, match="which"):
        column.torque("side")


# ------------------------------------------------------------------ files


def test_vtu_series_and_its_collection(deep, column, tmp_path):
    pvd = deep.save_vtu_series(tmp_path / "out" / "run")
    assert pvd == tmp_path / "out" / "run.pvd"
    root = ET.parse(pvd).getroot()
    assert root.tag == "VTKFile" and root.get("type") == "Collection"
    sets = root.find("Collection").findall("DataSet")
    assert [float(d.get("timestep")) for d in sets] == deep.t.tolist()
    nv = deep.disc.basis.mesh.p.shape[1]
    for k, ds in enumerate(sets):
        name = ds.get("file")
        assert "/" not in name and (pvd.parent / name).is_file()
        m = meshio.read(pvd.parent / name)
        snap = deep.snapshot(k)
        np.testing.assert_allclose(m.point_data["omega"], deep.u[k][:nv], rtol=0, atol=1e-14)
        np.testing.assert_allclose(m.point_data["s"], deep.s[k][:nv], rtol=1e-14)
        np.testing.assert_allclose(m.point_data["g"], deep.g[k][:nv], rtol=1e-14)
        for field in ("mu", "gamma_dot", "P", "v_theta"):
            np.testing.assert_allclose(m.point_data[field], getattr(snap, field)[:nv], rtol=1e-14)
    # a planar cell writes its velocity along the flow, m/s; a directory as the target
    col = column.save_vtu_series(tmp_path / "col.pvd")
    m = meshio.read(col.parent / ET.parse(col).getroot()[0][-1].get("file"))
    np.testing.assert_allclose(m.point_data["v"], 1e-2 * column.u[-1], rtol=1e-14)
    (tmp_path / "dir").mkdir()
    assert deep.save_vtu_series(tmp_path / "dir") == tmp_path / "dir" / "flow.pvd"


def test_npz_archive(deep, tmp_path):
    path = deep.save_npz(tmp_path / "run.npz")
    with np.load(path) as data:
        for key in ("t", "u", "s", "g"):
            np.testing.assert_array_equal(data[key], getattr(deep, key))
        np.testing.assert_array_equal(data["nodes"], deep.disc.basis.doflocs.T)
        np.testing.assert_array_equal(data["omega_p"], deep.omega_p)
        np.testing.assert_array_equal(data["torque_outer_Nm"], deep.boundary_torques()["outer"])
        assert data["surface_omega"].shape == (len(deep.t), data["surface_r_m"].size)


def test_the_json_record_has_the_time_series(deep, tmp_path):
    data = json.loads(deep.save_json(tmp_path / "run.json").read_text())
    obs = data["observables"]
    assert obs["t_s"] == deep.t.tolist()
    np.testing.assert_allclose(obs["omega_p"], deep.omega_p)
    np.testing.assert_allclose(obs["dissipated_power_W"], deep.dissipated_power())


# ------------------------------------------------------------------ figures


def test_torque_history_figure(split, column):
    fig = plot_torque_history(split)
    ax = fig.axes[0]
    labels = [ln.get_label() for ln in ax.get_lines()]
    assert labels == ["outer", "floor[1]"]  # the moving boundaries
    assert "N m" in ax.get_ylabel() and ax.get_xscale() == "log"
    assert ax.get_yscale() == "log"  # the start at the seed fluidity: decades above the flow's
    fig = plot_torque_history(split, log_torque=False)
    assert fig.axes[0].get_yscale() == "linear"
    fig = plot_torque_history(column, boundaries=["top", "bottom"], log_time=False)
    assert "Pa" in fig.axes[0].get_ylabel() and len(fig.axes[0].get_lines()) == 2
    with pytest.raises(InputError, match="boundaries"):
        plot_torque_history(column, boundaries=["side"])


def test_profiles_in_time_figure(split, column):
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig = plot_profiles_in_time(split, count=4)
    ax = fig.axes[0]
    assert len(ax.get_lines()) == 4 and ax.get_xlabel() == "r (mm)"
    assert ax.child_axes and ax.child_axes[0].get_ylabel() == "t (s)"  # the colour bar
    FigureCanvasAgg(fig).draw()
    fig = plot_profiles_in_time(column, times=[1e-3, 1e-2])
    ax = fig.axes[0]
    assert len(ax.get_lines()) == 2 and "height" in ax.get_ylabel()
    with pytest.raises(InputError, match="count"):
        plot_profiles_in_time(column, count=0)


@pytest.mark.parametrize("kind", ["axisymmetric", "planar"])
def test_energy_balance_in_mesh_cells(kind):
    """The same balance on the one code path of mesh cells (quadratic triangles, a narrow
    split-bottom cell, 5 ms from rest), axisymmetric (J, W, N m) and planar (per unit length
    along the flow: J/m, W/m, N/m), to 1e-3 of the input (measured: -2.2e-4 and -1.5e-4;
    the kinetic energy changes by 2.9% and 1.7% of the input)."""
    from test_mesh_cell_outputs import D, _cell

    from granular_fluidity.flows.transient import transient_mesh_cell

    tr = transient_mesh_cell(_cell(True, kind=kind), D, 5e-3, element="P2")
    rel, bal = _relative_defect(tr)
    assert abs(rel) < 1e-3 and abs(bal["kinetic_change"][-1]) > 1e-2 * bal["work_in"][-1]
    obs = tr.observables()
    if kind == "planar":
        assert {"force_outer_N_per_m", "work_in_J_per_m", "input_power_W_per_m"} <= obs.keys()
        assert "N/m" in tr.summary()
    else:
        assert {"torque_outer_Nm", "work_in_J", "input_power_W"} <= obs.keys()
    assert tr.surface_profiles()[1].shape[0] == len(tr.t)
