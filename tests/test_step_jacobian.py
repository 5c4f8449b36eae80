"""The step matrix kept across time steps (granular_fluidity.solve.step_jacobian): a step
solved through a stale factorization has the answer of full Newton to the Newton tolerance,
a whole start-up has full Newton's states to the error tolerances with far fewer
factorizations, and a checkpoint carries the kept matrix so that a resumed run is the
uninterrupted one bit for bit."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from granular_fluidity import NonConvergenceWarning
from granular_fluidity.cells.annular import split_bottom_cell
from granular_fluidity.fem.discretize import discretize_annular
from granular_fluidity.fem.forms import Discretization
from granular_fluidity.model.materials import GLASS_BEADS
from granular_fluidity.solve.checkpoint import read_checkpoint
from granular_fluidity.solve.drive import BoundaryDrive
from granular_fluidity.solve.options import SolverOptions
from granular_fluidity.solve.stepper import Stepper
from granular_fluidity.solve.strategy import Strategy
from granular_fluidity.solve.time_step import TimeStepProblem, bdf_coefficients
from granular_fluidity.solve.transient import TimeOptions, integrate

H, D = 20e-3, 1.2e-3
#: Full Newton at every iteration: no quasi-Newton steps, so no factorization is reused.
FULL_NEWTON = SolverOptions(strategy=Strategy(quasi_newton=False))
#: The Newton tolerance of a step (SolverOptions.step_tol) and the bound stated here for two
#: converged answers of one step: each is within about step_tol of the solution (the stale
#: one within step_tol * Theta / (1 - Theta), Theta < 1/2).
NEWTON_TOL = 1e-6


def cell() -> Discretization:
    return discretize_annular(split_bottom_cell(H), GLASS_BEADS, D, h=D, form="dynamic2014")


def stepper(disc: Discretization, opt: SolverOptions | None = None) -> Stepper:
    topt = TimeOptions()
    drive = BoundaryDrive(disc, None)
    return Stepper(disc, drive, opt or SolverOptions(), topt.u_tol, topt.s_tol, 12)


def test_a_step_through_a_stale_factorization_has_the_full_newton_answer() -> None:
    """Two backward Euler steps from the start-up's state at 1 ms: the second, 1.5 times
    longer (its c = a0/h another), through the first one's factorization without a new one,
    against full Newton from scratch: within NEWTON_TOL (measured 7e-10 in u and 2.5e-8 in
    ln g). One chord step through the stale matrix accepted without the convergence test
    is more than ten times that far away: the test tells them apart."""
    disc = cell()
    run = integrate(disc, 1e-3)
    x0 = (run.u[-1], run.s[-1])
    st = stepper(disc)
    t0, h1 = float(run.t[-1]), 1e-5
    x1, _, _ = st.solve(t0, h1, [x0], None, x0)
    assert x1 is not None and st.kept is not None
    kept = st.kept
    before = st.counts.factorizations
    h2 = 1.5 * h1
    reused, _, _ = st.solve(t0 + h1, h2, [x1], None, x1)
    assert reused is not None
    assert st.counts.factorizations == before  # converged through the kept factorization
    assert st.kept is kept and st.last == (kept.solver, kept.c)
    assert kept.c != 1.0 / h2  # the kept matrix is another step's

    fresh, _, _ = stepper(disc, FULL_NEWTON).solve(t0 + h1, h2, [x1], None, x1)
    assert fresh is not None
    du = np.max(np.abs(reused[0] - fresh[0]))
    ds = np.max(np.abs(reused[1] - fresh[1]))
    assert max(du, ds) <= NEWTON_TOL, (du, ds)

    # broken on purpose: one chord step through the stale matrix, no convergence test
    u_base = x1[0].copy()
    u_base[disc.dirichlet] = st.drive.values(t0 + h1 + h2)
    prob = TimeStepProblem(
        st.sysm, u_base, st.opt, st.counts, st.cache, st.mass, h2, bdf_coefficients(h2, None), [x1]
    )
    x = st.sysm.join(*x1)
    chord = x - kept.solver.solve(prob.evaluate(x)[0])
    bad = st.sysm.split(u_base, chord)
    off = max(np.max(np.abs(bad[0] - fresh[0])), np.max(np.abs(bad[1] - fresh[1])))
    assert off > 10 * NEWTON_TOL, off


def test_a_start_up_has_full_newtons_states_with_fewer_factorizations() -> None:
    """The start-up of the coarse split-bottom cell to 5 ms: with the kept factorizations
    and with full Newton the states at 1, 2 and 5 ms agree to 0.1 of the error
    tolerances (u_tol in u, s_tol in ln g; measured 6.8e-9 and 1.6e-7: the runs take the
    same 145 steps, each solved to the step's Newton test, the differences carried by the
    flow), and the kept ones take less than a fifth of full Newton's factorizations
    (measured 25 against 148)."""
    disc = cell()
    saves = [1e-3, 2e-3, 5e-3]
    kept = integrate(disc, 5e-3, save_times=saves)
    full = integrate(disc, 5e-3, save_times=saves, options=FULL_NEWTON)
    topt = TimeOptions()
    assert kept.success and full.success
    np.testing.assert_allclose(kept.t, full.t)
    assert np.max(np.abs(kept.u[1:] - full.u[1:])) <= 0.1 * topt.u_tol
    assert np.max(np.abs(kept.s[1:] - full.s[1:])) <= 0.1 * topt.s_tol
    assert kept.linear_counts.factorizations < full.linear_counts.factorizations / 5


def test_a_checkpoint_carries_the_kept_matrix(tmp_path: Path) -> None:
    """A checkpoint holds where the kept matrix was evaluated, and the run resumed from it
    (which factorizes it again there) takes the uninterrupted run's steps bit for bit."""
    disc = cell()
    ref = integrate(disc, 2e-3)
    path = tmp_path / "run.npz"
    with pytest.warns(NonConvergenceWarning, match="max_steps"):
        part = integrate(
            disc,
            2e-3,
            time_options=TimeOptions(max_steps=40),
            options=SolverOptions(raise_on_failure=False),
            checkpoint=path,
        )
    assert not part.success
    state = read_checkpoint(path, disc)
    assert state.kept is not None and state.kept[0].shape == (disc.N,)
    resumed = integrate(disc, 2e-3, resume=path)
    np.testing.assert_array_equal(resumed.t, ref.t)
    np.testing.assert_array_equal(resumed.u, ref.u)
    np.testing.assert_array_equal(resumed.s, ref.s)
    assert resumed.steps == ref.steps
