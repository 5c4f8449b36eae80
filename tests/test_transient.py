"""Flows in time: exact solutions, the integrator's order, the protocols (start-up and its
seed, stopping, a step in the rate, a rate given as a function of time, until steady), the
steady limit of a split-bottom cell, the result and its JSON, failures, and bad input."""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import warnings

import numpy as np
import pytest
import scipy.linalg

from granular_fluidity import InputError, NonConvergenceWarning, SolverError
from granular_fluidity.cells.annular import AnnularCell, split_bottom_cell
from granular_fluidity.fem.discretize import discretize_annular, discretize_column
from granular_fluidity.flows.split_bottom import solve_split_bottom
from granular_fluidity.flows.transient import (
    transient_cell,
    transient_linear_shear,
    transient_split_bottom,
)
from granular_fluidity.model.guards import Guards
from granular_fluidity.model.materials import GLASS_BEADS, Material
from granular_fluidity.results.transient import TransientSolution
from granular_fluidity.solve.drive import BoundaryDrive
from granular_fluidity.solve.options import SolverOptions
from granular_fluidity.solve.stepper import Stepper
from granular_fluidity.solve.transient import TimeOptions, initial_step, integrate

MAT = GLASS_BEADS
DEPTH, D = 10e-3, 1e-3
COARSE = DEPTH / 40  # the column's element size in these tests
D_CELL = 1.2e-3  # the grain size of the split-bottom cells here (h = d: coarse)


def column(**kw):
    """A linear-shear column of the dynamic form (SI)."""
    args = {"h": COARSE, "V": 1e-3 * math.sqrt(9.81 * D), "p_top": 100.0, "form": "dynamic2014"}
    args.update(kw)
    return discretize_column(DEPTH, args.pop("material", MAT), D, **args)


def fixed_steps(h):
    """Time options whose error test always passes: steps of h (after the first, two half
    steps of h)."""
    return TimeOptions(u_tol=1e9, s_tol=1e9, first_step=h, max_step=h)


# ------------------------------------------------------------------ exact solutions


@pytest.mark.parametrize("cell", ["column", "annular"])
def test_fluidity_decays_exactly_at_rest(cell):
    """At rest (u = 0, so mu = 0) with uniform g the fluidity equation is
    t0 dg/dt = -mu_s g: g = g0 exp(-mu_s t / t0) at every node, in the column and in the
    annular cell (whose mass term carries the weight r, as the fluidity residual)."""
    if cell == "column":
        disc = column(G=9.81)
    else:
        disc = discretize_annular(
            split_bottom_cell(12e-3), MAT, 2.2e-3, h=2.2e-3, form="dynamic2014"
        )
    s0 = math.log(0.5)
    t_end = 5 * MAT.t0 / MAT.mu_s
    run = integrate(disc, t_end, start=(np.zeros(disc.N), np.full(disc.N, s0)), drive=lambda t: 0.0)
    assert run.success and run.t[-1] == pytest.approx(t_end) and len(run.t) > 5
    exact = s0 - MAT.mu_s * run.t[:, None] / MAT.t0
    assert np.max(np.abs(run.s - exact)) < 1e-6
    assert np.max(np.abs(run.u)) == 0.0


def _couette(g0, t0=MAT.t0):
    """Plane Couette flow (G = 0, no floor) with the linear velocity and a uniform fluidity:
    the velocity stays linear and g obeys t0 dg/dt = gamma_dot - (mu_s + c gamma_dot) g,
    c = b sqrt(rho_s d^2 / P). Returns (disc, start, exact g(t))."""
    mat = dataclasses.replace(MAT, t0=t0)
    disc = column(G=0.0, material=mat, guards=Guards(fluidity_floor=0.0))
    V, P = 1e-3 * math.sqrt(9.81 * D), 100.0
    gd = V / DEPTH
    k = mat.mu_s + mat.b * math.sqrt(mat.rho_s * D * D / P) * gd
    g_inf = gd / k
    z = disc.basis.doflocs[0]

    def exact(t):
        return g_inf + (g0 - g_inf) * np.exp(-k * np.asarray(t) / t0)

    return disc, (z / DEPTH, np.full(disc.N, math.log(g0))), exact


def test_couette_fluidity_relaxes_to_the_local_rheology():
    """The adaptive run follows the exact relaxation of g to within the error tolerance,
    and its velocity stays linear: at a uniform fluidity the linear profile solves the
    momentum balance, so that no Newton correction moves it but by round-off (measured
    5e-12, the round-off of the step matrix's solves)."""
    disc, start, exact = _couette(g0=1e-4)
    run = integrate(disc, 4e-3, start=start)
    assert run.success
    err = np.max(np.abs(run.s - np.log(exact(run.t))[:, None]))
    assert err < 10 * TimeOptions().s_tol
    assert np.max(np.abs(run.u - start[0])) < 1e-10


def test_the_first_step_is_the_rule_of_dassl_and_ida():
    """The first step from a state of known rates is ``0.5 / r``, r the root mean square of
    the rates in units of the tolerances over the free unknowns, or the cap where that is
    smaller: Couette flow at a uniform fluidity, whose velocity stays linear (du/dt = 0) and
    whose ln g changes at ``g'(0) / g0`` everywhere."""
    g0 = 1e-4
    disc, start, exact = _couette(g0=g0)
    u_tol, s_tol = 1e-4, 1e-5
    st = Stepper(disc, BoundaryDrive(disc, None), SolverOptions(), u_tol, s_tol, 12)
    du, ds = st.start_rates(start)
    eps = 1e-9 * MAT.t0
    rate = math.log(exact(eps) / g0) / eps  # d ln g / dt at 0, to 1e-9 of it
    assert np.max(np.abs(du)) < 1e-6 * abs(rate) * u_tol / s_tol
    np.testing.assert_allclose(ds, rate, rtol=1e-6)
    r = abs(rate) / s_tol * math.sqrt(ds.size / (du.size + ds.size))
    assert initial_step(st, start, 1.0) == pytest.approx(0.5 / r, rel=1e-6)
    assert initial_step(st, start, 0.1 / r) == 0.1 / r


def _order(errors):
    return [math.log2(a / b) for a, b in itertools.pairwise(errors)]


def test_order_two_on_the_fluidity():
    """Fixed steps h, h/2, h/4 on the exact Couette relaxation: ln g at the end converges
    at order 2."""
    disc, start, exact = _couette(g0=0.0132)  # about half its limit, 0.026 1/s
    t_end = 5e-4
    errors = []
    for n in (20, 40, 80):
        run = integrate(disc, t_end, start=start, time_options=fixed_steps(t_end / n))
        assert run.t[-1] == pytest.approx(t_end) and run.rejected_steps == 0
        errors.append(abs(run.s[-1, 0] - math.log(exact(t_end))))
    order = _order(errors)
    assert abs(order[-1] - 2.0) < 0.1, (errors, order)


def test_order_two_on_the_velocity():
    """Fixed steps on the first diffusion mode of a layer at (nearly) fixed fluidity
    (t0 = 1e12 s): the velocity at the end converges at order 2 to the exact solution of the
    semi-discrete equations, written here with the linear elements' mass and stiffness
    matrices (the mode is their common eigenvector, so it decays at the rate the mesh gives
    it)."""
    g0, P = 1.0, 100.0
    disc, _, _ = _couette(g0=g0, t0=1e12)
    z = disc.basis.doflocs[0]
    order_z = np.argsort(z)
    n = disc.N - 1
    dz = DEPTH / n
    V = 1e-3 * math.sqrt(9.81 * D)
    e = np.ones(n - 1)
    M = MAT.phi * MAT.rho_s * V * dz / 6 * (4 * np.diag(e) + np.diag(e[1:], 1) + np.diag(e[1:], -1))
    K = P / g0 * V / dz * (2 * np.diag(e) - np.diag(e[1:], 1) - np.diag(e[1:], -1))
    u0 = np.sin(math.pi * z / DEPTH)
    t_end = 2.0 / (np.min(np.linalg.eigvals(np.linalg.solve(M, K)).real))
    exact = scipy.linalg.expm(-np.linalg.solve(M, K) * t_end) @ u0[order_z][1:-1]
    errors = []
    for steps in (16, 32, 64):
        run = integrate(
            disc,
            t_end,
            start=(u0, np.full(disc.N, math.log(g0))),
            drive=lambda t: 0.0,
            time_options=fixed_steps(t_end / steps),
        )
        errors.append(np.max(np.abs(run.u[-1][order_z][1:-1] - exact)))
    order = _order(errors)
    assert abs(order[-1] - 2.0) < 0.1, (errors, order)


# ------------------------------------------------------------------ protocols


def test_start_up_does_not_depend_on_the_seed():
    """Seeds ten times larger and smaller than the default give the same flow once the
    start-up is over (10 and 20 ms; it is steady at about 35 ms); at 2 ms, in the start-up,
    the rigid part still remembers the seed."""
    times = [2e-3, 1e-2, 2e-2]
    runs = {
        seed: transient_linear_shear(
            0.02, h=COARSE, save_times=times, time_options=TimeOptions(seed_fluidity=seed)
        )
        for seed in (1e-5, TimeOptions.seed_fluidity, 1e-7)
    }
    ref = runs[TimeOptions.seed_fluidity]
    assert ref.success and np.allclose(ref.t, [0.0, *times])
    for seed in (1e-5, 1e-7):
        run = runs[seed]
        assert np.max(np.abs(run.s[1] - ref.s[1])) > 0.1  # in the start-up: it matters
        for k in (2, 3):
            assert np.max(np.abs(run.u[k] - ref.u[k])) < 1e-5, (seed, k)
            assert np.max(np.abs(run.s[k] - ref.s[k])) < 1e-3, (seed, k)


def test_until_steady_gives_the_steady_solution_of_the_column():
    tr = transient_linear_shear(1.0, h=COARSE, until_steady=True)
    assert tr.success and tr.run.steady and tr.t[-1] < 1.0
    assert tr.steady is not None and tr.steady.converged and tr.steady.iterations <= 3
    assert np.max(np.abs(tr.u[-1] - tr.steady.u)) < 1e-5
    ke = tr.kinetic_energy()
    assert ke[0] > 0.0  # the velocity the plate imposes on the seed
    assert ke[-1] == pytest.approx(
        0.5 * MAT.phi * MAT.rho_s * tr.params["V_m_s"] ** 2 * _integral_u2(tr), rel=1e-12
    )


def _integral_u2(tr):
    """int u^2 dz of the last state with the linear elements' exact mass."""
    z = tr.disc.basis.doflocs[0]
    k = np.argsort(z)
    zu, uu = z[k], tr.u[-1][k]
    a, b = uu[:-1], uu[1:]
    return float(np.sum(np.diff(zu) * (a * a + a * b + b * b) / 3.0))


def test_stopping():
    """From the steady flow, the plate stops: the kinetic energy falls to nothing, and once
    the flow has stopped (mu -> 0) g decays at the rate mu_s / t0. At 40 ms the stress ratio
    left is about 3e-6 (the rate within 1e-5 of mu_s / t0, measured 8e-6); at 20 ms it is
    still 4e-4 (the rate 1.0e-3 off): the stress ratio relaxes as the last strain rate, divided by
    a fluidity that falls, dies out."""
    steady = transient_linear_shear(1.0, h=COARSE, until_steady=True).steady
    tr = transient_linear_shear(0.04, h=COARSE, start=steady, drive=lambda t: 0.0)
    assert tr.success
    ke = tr.kinetic_energy()
    # monotone to within what the velocity's error tolerance allows (BDF2 may overshoot)
    assert np.all(np.diff(ke) <= TimeOptions().u_tol ** 2 * ke[0]) and ke[-1] < 1e-8 * ke[0]
    rate = (tr.s[-1] - tr.s[-2]) / (tr.t[-1] - tr.t[-2])
    np.testing.assert_allclose(rate, -MAT.mu_s / MAT.t0, rtol=1e-3)


def test_an_impulsive_stop_of_the_split_bottom_cell():
    """Every rate set to 0 at t = 0+ from the steady flow of a split-bottom cell: the raw
    error estimate of the first steps fails at every step size (the rigid zones' time scales
    span every size), the filtered one (Shampine's) passes, and the run matches a stop
    ramped over 1e-5 s: the kinetic energy at 2 ms agrees to 1e-3 (the ramp's own effect is
    O(1e-5 s / 2 ms); measured 4e-4). Without the filter the run fails below min_step."""
    sol = solve_split_bottom(20e-3, D_CELL, h=D_CELL, form="dynamic2014")
    kw = dict(h=D_CELL, start=sol, save_times=[0.002])
    tr = transient_split_bottom(20e-3, D_CELL, 0.002, drive=lambda t: 0.0, **kw)
    ramp = transient_split_bottom(
        20e-3, D_CELL, 0.002, drive=lambda t: max(0.0, 1 - t / 1e-5), **kw
    )
    assert tr.success and any(r.get("filtered") for r in tr.steps)
    ke, ke_ramp = tr.kinetic_energy(), ramp.kinetic_energy()
    assert ke[-1] < 0.1 * ke[0]
    np.testing.assert_allclose(ke[-1], ke_ramp[-1], rtol=1e-3)


def test_step_in_the_plate_speed_reaches_the_new_steady_state():
    """From the steady flow at V, the plate speed steps to 2 V: the run ends at the steady
    flow of the steady solver at 2 V (velocity normalized by V, so twice the profile of the
    steady solve normalized by 2 V), before its own final steady solve."""
    V = 1e-3 * math.sqrt(9.81 * D)
    steady = transient_linear_shear(1.0, h=COARSE, until_steady=True, V=V).steady
    tr = transient_linear_shear(
        1.0, h=COARSE, V=V, start=steady, drive=lambda t: 2.0, until_steady=True
    )
    assert tr.success and tr.steady is not None
    at_2V = transient_linear_shear(1.0, h=COARSE, until_steady=True, V=2 * V).steady
    np.testing.assert_allclose(tr.u[-1], 2.0 * at_2V.u, atol=1e-4)
    np.testing.assert_allclose(tr.steady.u, 2.0 * at_2V.u, atol=1e-7)
    assert tr.steady.disc.u_D.max() == 2.0


def test_drive_as_a_function_of_time():
    """A plate that speeds up linearly over 5 ms: the saved states carry the plate speed
    drive(t) at their times."""
    ramp = 5e-3
    times = [1e-3, 2.5e-3, 7e-3]
    tr = transient_linear_shear(
        7e-3, h=COARSE, drive=lambda t: min(1.0, t / ramp), save_times=times
    )
    assert tr.success and np.allclose(tr.t, [0.0, *times])
    top = int(np.argmax(tr.disc.basis.doflocs[0]))
    np.testing.assert_allclose(tr.u[:, top], [min(1.0, t / ramp) for t in tr.t])
    assert np.all(np.diff(tr.u[:, top - 1]) > 0)  # the layer under the plate speeds up


def test_steady_limit_of_the_split_bottom_cell():
    """The start-up of a coarse split-bottom cell (d = 1.2 mm, H = 20 mm, h = d) integrated
    until steady gives the steady solve's R_c and W within 1e-3 before the final steady
    solve, and within 1e-6 after it."""
    H, d = 20e-3, 1.2e-3
    ref = solve_split_bottom(H, d, form="dynamic2014", h=d).fit_erf()
    tr = transient_split_bottom(H, d, 1.0, h=d, until_steady=True)
    assert tr.success and tr.steady is not None
    last = tr.snapshot(-1).fit_erf()
    assert last.R_c == pytest.approx(ref.R_c, rel=1e-3)
    assert last.W == pytest.approx(ref.W, rel=1e-3)
    fit = tr.steady.fit_erf()
    assert fit.R_c == pytest.approx(ref.R_c, rel=1e-6)
    assert fit.W == pytest.approx(ref.W, rel=1e-6)
    assert "state at t" in tr.snapshot(-1).message


def test_t0_sets_the_time_of_the_start_up_not_the_steady_state():
    """Twice t0: the same steady state, reached later (the start-up's time scales with
    t0 where momentum is fast)."""
    runs = {}
    for t0 in (MAT.t0, 2 * MAT.t0):
        mat = dataclasses.replace(MAT, t0=t0)
        runs[t0] = transient_linear_shear(1.0, h=COARSE, material=mat, until_steady=True)
    a, b = runs[MAT.t0], runs[2 * MAT.t0]
    np.testing.assert_allclose(a.steady.u, b.steady.u, atol=1e-8)
    assert b.t[-1] > 1.5 * a.t[-1]


# ------------------------------------------------------------------ result, failure, input


def test_result_to_json(tmp_path):
    tr = transient_linear_shear(5e-3, h=COARSE, save_times=[1e-3, 5e-3])
    path = tr.save_json(tmp_path / "run.json")
    data = json.loads(path.read_text())
    assert data["success"] is True and data["t_s"] == [0.0, 1e-3, 5e-3]
    assert data["steps"] == tr.nit and data["rejected_steps"] == tr.rejected_steps
    assert len(data["u"]) == 3 and len(data["u"][0]) == tr.disc.N
    assert data["t0_s"] == MAT.t0 and data["form"] == "dynamic2014"
    assert len(data["step_records"]) == tr.nit + tr.rejected_steps
    assert "steps (" in tr.summary() and tr.newton_iterations >= tr.nit


def test_a_failed_run_says_so():
    """A run that cannot meet its tolerance: SolverError by default; with
    raise_on_failure=False, success=False with a warning, and the steps it tried. Without a
    first step, the first step the start's rates choose is below min_step at once."""
    with pytest.raises(SolverError, match="first step fell below min_step"):
        transient_linear_shear(1e-3, h=COARSE, time_options=TimeOptions(u_tol=1e-30))
    topt = TimeOptions(u_tol=1e-30, s_tol=1e-30, max_rejections=2, first_step=1e-6)
    with pytest.raises(SolverError, match="consecutive rejections"):
        transient_linear_shear(1e-3, h=COARSE, time_options=topt)
    opt = SolverOptions(raise_on_failure=False)
    with pytest.warns(NonConvergenceWarning, match="flow in time"):
        tr = transient_linear_shear(1e-3, h=COARSE, time_options=topt, options=opt)
    assert not tr.success and "rejections" in tr.message
    assert tr.rejected_steps == 2 and tr.nit == 0 and len(tr.t) == 1


@pytest.mark.parametrize(
    "kwargs,name",
    [
        ({"t_end": 0.0}, "t_end"),
        ({"t_end": -1.0}, "t_end"),
        ({"drive": 1.0}, "drive"),
        ({"drive": lambda t: float("nan")}, "drive"),
        ({"drive": lambda: 1.0}, "drive"),
        ({"form": "pnas2013"}, "form"),
        ({"save_times": [2.0]}, "save_times"),
        ({"save_times": [0.5, 0.2]}, "save_times"),
    ],
)
def test_bad_input(kwargs, name):
    args = {"t_end": 1e-3, "h": COARSE, **kwargs}
    with pytest.raises(InputError, match=name):
        transient_linear_shear(args.pop("t_end"), **args)


@pytest.mark.parametrize(
    "field", ["u_tol", "s_tol", "first_step", "max_step", "min_step", "seed_fluidity"]
)
@pytest.mark.parametrize("value", [0.0, -1e-3])
def test_bad_time_options(field, value):
    with pytest.raises(InputError, match=field):
        TimeOptions(**{field: value})


@pytest.mark.parametrize("value", [0.0, -1e-4, float("inf")])
def test_bad_t0(value):
    with pytest.raises(InputError, match="t0"):
        dataclasses.replace(MAT, t0=value)


def test_start_from_another_mesh_or_of_another_shape():
    other = transient_linear_shear(1e-3, h=2 * COARSE)
    with pytest.raises(InputError, match="start"):
        transient_linear_shear(1e-3, h=COARSE, start=other)
    with pytest.raises(InputError, match="start"):
        transient_linear_shear(1e-3, h=COARSE, start=(np.zeros(3), np.zeros(3)))
    disc = column()
    with pytest.raises(InputError, match="start"):
        integrate(disc, 1e-3, start=(np.zeros(disc.N + 1), np.zeros(disc.N + 1)))
    with pytest.raises(InputError, match="start"):
        integrate(disc, 1e-3, start=(np.zeros(disc.N), np.full(disc.N, np.nan)))


def test_pnas2013_cell_is_refused():
    with pytest.raises(InputError, match="dynamic2014"):
        transient_cell(split_bottom_cell(12e-3), 2.2e-3, 1e-3, form="pnas2013", h=2.2e-3)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        disc = discretize_annular(split_bottom_cell(12e-3), MAT, 2.2e-3, h=2.2e-3)
    with pytest.raises(InputError, match="form"):
        integrate(disc, 1e-3)


def test_material_default_t0_is_glass_beads():
    assert Material(mu_s=0.3819, b=0.9377, A=0.48, rho_s=2450.0, phi=0.62).t0 == MAT.t0 == 1e-4


def test_kinetic_energy_of_a_rigid_rotation():
    """A ring turning rigidly (every wall at the cell's rate, omega = 1) keeps turning, and
    its kinetic energy is the closed form pi phi rho_s Omega^2 H (Ro^4 - Ri^4) / 4: the mass
    matrix of the momentum equation carries the weight Omega r^3 of its residual."""
    cell = AnnularCell(
        Ri=65e-3, Ro=105e-3, H=12e-3, inner=1.0, outer=1.0, floor=((65e-3, 105e-3, 1.0),)
    )
    disc = discretize_annular(cell, MAT, 2.2e-3, h=2.2e-3, form="dynamic2014")
    start = (np.ones(disc.N), np.full(disc.N, math.log(0.1)))
    tr = TransientSolution(disc, integrate(disc, 1e-3, start=start), cell=cell)
    assert tr.success and np.max(np.abs(tr.u - 1.0)) < 1e-12
    exact = math.pi * MAT.phi * MAT.rho_s * cell.Omega**2 * cell.H * (cell.Ro**4 - cell.Ri**4) / 4
    np.testing.assert_allclose(tr.kinetic_energy(), exact, rtol=1e-12)


def test_mesh_cell_takes_the_same_path():
    """The split-bottom cell as a tagged quadrilateral mesh at h = d (with the mesh cells'
    default quadratic elements): started from rest until steady, the same R_c and W as the
    steady solve of the mesh cell (1e-3 before the final steady solve, 1e-6 after it)."""
    from test_mesh_cell import SPLIT, _split_bottom_tags

    from granular_fluidity.cells.mesh_cell import MeshCell
    from granular_fluidity.fem.mesh import rz_mesh
    from granular_fluidity.flows.mesh_cells import solve_mesh_cell
    from granular_fluidity.flows.transient import transient_mesh_cell

    Ri, Rs, Ro, H, d = 65e-3, 85e-3, 105e-3, 12e-3, 2.2e-3
    mesh = _split_bottom_tags(rz_mesh([Ri, Rs, Ro], H, d), Ri=Ri, Rs=Rs, Ro=Ro, H=H)
    conditions = SPLIT
    cell = MeshCell(mesh, conditions, rate=0.16)
    ref = solve_mesh_cell(cell, d, form="dynamic2014").fit_erf()
    tr = transient_mesh_cell(cell, d, 1.0, until_steady=True)
    assert tr.success and tr.steady is not None
    last, fit = tr.snapshot(-1).fit_erf(), tr.steady.fit_erf()
    assert last.W == pytest.approx(ref.W, rel=1e-3) and last.R_c == pytest.approx(ref.R_c, rel=1e-3)
    assert fit.W == pytest.approx(ref.W, rel=1e-6) and fit.R_c == pytest.approx(ref.R_c, rel=1e-6)
