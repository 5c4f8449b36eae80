"""A Newton iteration that cannot converge stops early and says why.

* The stall test of :func:`granular_fluidity.numerics.newton.nmt_newton` on toy problems (no mesh):
  an
  iterate pushed against the edge of the residual's domain, with the root behind it, crawls
  with damping factors shrinking towards zero; the test stops it after ``STALL_WINDOW`` steps,
  long before ``lambda_min`` or ``max_iter`` would, and a converging iteration is unchanged.
* A whole solve that stalls raises :class:`SolverError` with a diagnosis: the stage, where
  the largest correction lies, and what to try.
* A numerical error below the solver (a NaN reaching a factorization) is a ``SolverError``.
"""

from __future__ import annotations

import numpy as np
import pytest
from _toy_newton import run

from granular_fluidity import SolverOptions
from granular_fluidity.cells.annular import split_bottom_cell
from granular_fluidity.fem.discretize import discretize_annular
from granular_fluidity.model.materials import GLASS_BEADS
from granular_fluidity.numerics.newton import STALL_REDUCTION, STALL_WINDOW
from granular_fluidity.solve import coupled as solver
from granular_fluidity.solve.strategy import Strategy


def walled(x):
    """``R(x) = x + 2``, defined only for ``x > -1``: the root lies behind the wall, so each
    damped step may only go part of the way to it and the damping factor shrinks with the
    distance to the wall."""
    return (np.array([x[0] + 2.0]) if x[0] > -1.0 else np.array([np.nan])), None


def unit(x, aux):
    return np.array([[1.0]])


def test_a_crawl_against_the_domain_edge_stops_after_the_window():
    x, ok, msg, hist = run(walled, unit, [3.0], max_iter=500, lambda_min=1e-300)
    assert not ok
    assert "stalled" in msg and f"last {STALL_WINDOW} Newton steps" in msg
    assert hist[-1]["stalled"] is True
    thetas = [r["theta"] for r in hist[-STALL_WINDOW:]]
    assert np.prod(thetas) >= STALL_REDUCTION
    assert np.prod([r["theta"] for r in hist[-STALL_WINDOW - 1 : -1]]) < STALL_REDUCTION
    assert len(hist) < 60  # against max_iter = 500
    assert -1.0 < x[0] < -0.99  # against the wall, far from the root


def test_without_the_stall_test_the_crawl_runs_on():
    # the same iteration with the test off crawls on until the iterate reaches the wall in
    # floating point and the monotonicity test fails: the stall test stopped it earlier
    stalled = run(walled, unit, [3.0], max_iter=500, lambda_min=1e-300)[3]
    _, ok, msg, hist = run(walled, unit, [3.0], max_iter=500, lambda_min=1e-300, stall_window=0)
    assert not ok and "stalled" not in msg
    assert not any(r.get("stalled") for r in hist)
    assert len(hist) > len(stalled)
    assert [r["lambda"] for r in hist[: len(stalled)]] == [r["lambda"] for r in stalled]


def test_a_converging_iteration_is_unchanged_by_the_stall_test():
    def ev(x):  # arctan: damped far out, then quadratic; no stall
        return np.arctan(x), None

    def jac(x, aux):
        return np.diag(1.0 / (1.0 + x * x))

    on = run(ev, jac, [8.0, -3.0], max_iter=500)
    off = run(ev, jac, [8.0, -3.0], max_iter=500, stall_window=0)
    assert on[1] and off[1]
    assert np.array_equal(on[0], off[0])
    assert [r["lambda"] for r in on[3]] == [r["lambda"] for r in off[3]]


def test_the_stalled_record_names_the_largest_correction():
    hist = run(walled, unit, [3.0], max_iter=500, lambda_min=1e-300)[3]
    assert all(r["step_argmax"] == 0 for r in hist)


def test_a_numerical_error_below_the_solver_is_a_solver_error(monkeypatch):
    disc = discretize_annular(split_bottom_cell(10e-3), GLASS_BEADS, 1.2e-3, h=2.4e-3)

    def poisoned(*args, **kwargs):
        raise ValueError("array must not contain infs or NaNs")

    monkeypatch.setattr(solver, "initial_guess", poisoned)
    with pytest.raises(solver.SolverError, match=r"numerical failure.*infs or NaNs"):
        solver.solve_coupled(disc, SolverOptions())


def test_a_whole_solve_that_stalls_raises_with_a_diagnosis():
    """The deep cell of Fig. 3 (R_i = 0, R_s = 95 mm, H = 48 mm) on a coarse mesh, exact
    problem (no ratio-cap continuation), from a start far from any solution: ln g tilted
    radially by 200 per metre (16 units lower at the axis than at r = 80 mm). Its damped
    Newton crawls at lambda ~ 1e-3 with theta ~ 0.999; with max_iter = 2000 it must stop
    after the stall window with a message that says where and what to try."""
    cell = split_bottom_cell(48e-3, Ri=0.0, Rs=95e-3)
    disc = discretize_annular(cell, GLASS_BEADS, 1.2e-3, h=2.4e-3)
    u0, s0 = solver.initial_guess(disc)
    r = disc.basis.doflocs[0]
    with pytest.raises(solver.SolverError) as err:
        solver.solve_coupled(
            disc,
            SolverOptions(max_iter=2000, strategy=Strategy(ratio_caps=())),
            x0=(u0, s0 + 200.0 * (r - 0.08)),
        )
    msg = str(err.value)
    hist = err.value.history
    assert "newton: stalled" in msg and hist[-1]["stalled"] is True
    assert len(hist) <= 2 * STALL_WINDOW  # against max_iter = 2000
    assert "largest correction" in msg and "in ln g" in msg and " mm" in msg
    assert "What to try" in msg and 'form="dynamic2014"' in msg
    # the reported place is that of the last correction's largest component
    k = hist[-1]["step_argmax"] - solver.System(disc).nu
    assert k >= 0  # an ln g component
    x, z = disc.basis.doflocs[:, k] * 1e3
    assert f"({x:.4g}, {z:.4g}) mm" in msg


def test_the_diagnosis_names_the_place_in_a_column_too():
    """A one-dimensional discretization (the linear-shear column) has one coordinate: the
    diagnosis gives it alone. In a two-dimensional cell it gives (r, z) and a box."""
    from granular_fluidity.solve.system import System

    cell = split_bottom_cell(10e-3)
    sysm = System(discretize_annular(cell, GLASS_BEADS, 1.2e-3, h=2.4e-3))
    dx = np.zeros(sysm.nu + sysm.N)
    dx[sysm.nu + 7] = 3.0  # ln g of node 7
    x, z = sysm.disc.basis.doflocs[:, 7] * 1e3
    text = sysm.describe(dx)
    assert f"3 in ln g, is at ({x:.4g}, {z:.4g}) mm" in text
    assert f"lie in [{x:.4g}, {x:.4g}] x [{z:.4g}, {z:.4g}] mm" in text
    dx[:] = 0.0
    dx[0] = -2.0  # the first free omega
    node = sysm.ufree[0]
    x, z = sysm.disc.basis.doflocs[:, node] * 1e3
    assert f"2 in omega, is at ({x:.4g}, {z:.4g}) mm" in sysm.describe(dx)
    from granular_fluidity.fem.discretize import discretize_column

    col = System(discretize_column(20e-3, GLASS_BEADS, 1.2e-3, h=0.4e-3, V=0.01, p_top=50.0))
    dx = np.zeros(col.nu + col.N)
    dx[col.nu + 5] = 1.5
    (z,) = col.disc.basis.doflocs[:, 5] * 1e3
    assert f"1.5 in ln g, is at ({z:.4g}) mm, and the corrections above 10% of it lie in " in (
        col.describe(dx)
    )
