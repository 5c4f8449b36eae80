"""Checkpoints of a flow in time: a run interrupted and resumed from its checkpoint takes the
steps of the uninterrupted run; a checkpoint of another problem is refused."""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pytest

from granular_fluidity import InputError, NonConvergenceWarning
from granular_fluidity.fem.discretize import discretize_column
from granular_fluidity.model.materials import GLASS_BEADS
from granular_fluidity.solve.checkpoint import read_checkpoint
from granular_fluidity.solve.options import SolverOptions
from granular_fluidity.solve.transient import TimeOptions, integrate

DEPTH, D = 10e-3, 1e-3
T_END = 10e-3  # s: the start-up of the column, about 30 accepted steps


def column(h=DEPTH / 20, p_top=100.0, material=GLASS_BEADS):
    return discretize_column(
        DEPTH,
        material,
        D,
        h=h,
        V=1e-3 * math.sqrt(9.81 * D),
        p_top=p_top,
        form="dynamic2014",
    )


def assert_same_run(a, b):
    """Bit-identical: the resumed run starts from the checkpoint's float64 arrays as they were
    and repeats the same operations (direct sparse solves, no state outside the checkpoint
    that changes a number), so there is nothing for a tolerance to allow."""
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_array_equal(a.u, b.u)
    np.testing.assert_array_equal(a.s, b.s)
    assert a.steps == b.steps
    assert a.success and b.success


@pytest.mark.parametrize("save_times", [None, np.linspace(1e-3, T_END, 7)])
def test_resume_after_max_steps(tmp_path, save_times):
    disc = column()
    ref = integrate(disc, T_END, save_times=save_times)
    path = tmp_path / "run.npz"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NonConvergenceWarning)
        part = integrate(
            disc,
            T_END,
            save_times=save_times,
            time_options=TimeOptions(max_steps=12),
            options=SolverOptions(raise_on_failure=False),
            checkpoint=path,
            checkpoint_every=5,
        )
    assert not part.success and "max_steps" in part.message
    assert read_checkpoint(path, disc).accepted == 12  # the end of a run is always written
    assert [p.name for p in tmp_path.iterdir()] == ["run.npz"]  # no temporary file left
    resumed = integrate(disc, T_END, save_times=save_times, resume=path)
    assert ref.accepted_steps > 20
    assert_same_run(resumed, ref)


def test_resume_after_an_error_in_the_drive(tmp_path):
    """A drive that raises at t > 4 ms stops the run with an InputError; the checkpoint of
    its last accepted step (one every step) resumes it with a drive that does not fail."""
    disc = column()
    ref = integrate(disc, T_END, drive=lambda t: 1.0)

    def failing(t):
        if t > 4e-3:
            raise RuntimeError("the motor stopped")
        return 1.0

    path = tmp_path / "run.npz"
    with pytest.raises(InputError, match="the motor stopped"):
        integrate(disc, T_END, drive=failing, checkpoint=path, checkpoint_every=1)
    state = read_checkpoint(path, disc)
    assert 2e-3 < state.hist[-1][0] <= 4e-3
    resumed = integrate(disc, T_END, drive=lambda t: 1.0, resume=path)
    assert_same_run(resumed, ref)


def test_checkpoint_every_wall_seconds(tmp_path):
    """``checkpoint_seconds`` writes at the first accepted step after that wall time, even
    with a step interval longer than the run."""
    disc = column()
    path = tmp_path / "run.npz"
    integrate(disc, 2e-3, checkpoint=path, checkpoint_every=10**6, checkpoint_seconds=1e-9)
    assert read_checkpoint(path, disc).hist[-1][0] == pytest.approx(2e-3)


def test_a_checkpoint_of_another_problem_is_refused(tmp_path):
    disc = column()
    path = tmp_path / "run.npz"
    integrate(disc, 1e-3, checkpoint=path)
    others = [
        column(h=DEPTH / 40),  # another mesh
        column(p_top=120.0),  # another load
        column(material=dataclasses.replace(GLASS_BEADS, mu_s=0.4)),  # another material
    ]
    for other in others:
        with pytest.raises(InputError, match="another problem"):
            integrate(other, 1e-3, resume=path)
    with pytest.raises(InputError, match="start must be None with resume"):
        integrate(disc, 1e-3, resume=path, start=(np.zeros(disc.N), np.zeros(disc.N)))
    (tmp_path / "junk.npz").write_bytes(b"not a checkpoint")
    with pytest.raises(InputError, match="resume must be a checkpoint"):
        integrate(disc, 1e-3, resume=tmp_path / "junk.npz")
    with pytest.raises(InputError, match="resume must be a checkpoint"):
        integrate(disc, 1e-3, resume=tmp_path / "missing.npz")
    with pytest.raises(InputError, match="checkpoint_every"):
        integrate(disc, 1e-3, checkpoint=path, checkpoint_every=0)
