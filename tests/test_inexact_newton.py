"""The Krylov tolerances the Newton loop asks for (``newton._forcing`` and the simplified
corrections), on a toy problem with no mesh: R(x) = arctan(x) from a start where full Newton
steps diverge, so that the run has damped steps, full steps and a last step near the step
tolerance. A recording solver, exact (an LU) but named like an iterative one, logs the
tolerance and the start of every solve."""

from __future__ import annotations

import numpy as np
import pytest
from _toy_newton import direct, run

from granular_fluidity.numerics.newton import TERMINATION_FRACTION, _forcing

STEP_TOL = 1e-6
ETA_MAX = 1e-2


class _Recording:
    """An exact solver that reports itself as iterative, so the loop passes tolerances."""

    name = "amg"

    def __init__(self, J, log):
        self.lu = direct(J)
        self.log = log
        self.krylov_iterations: list[int] = []
        self.fallbacks = 0

    def solve(self, b, tol=1e-8, x0=None):
        y = self.lu.solve(b)
        self.log.append({"tol": tol, "x0": x0, "y": y})
        return y

    def record(self):
        return {"krylov_iterations": [], "fallbacks": 0}


@pytest.fixture(scope="module", params=[ETA_MAX, 0.5])
def arctan_run(request):
    """The run and its solves' log, with the forcing cap 1e-2 (the default) and 0.5."""
    log: list = []
    x, ok, _, history = run(
        lambda x: (np.arctan(x), None),
        lambda x, a: np.diag(1.0 / (1.0 + x**2)),
        [3.0, -2.0, 1.5],
        prepare=lambda J: _Recording(J, log),
        step_tol=STEP_TOL,
        eta_max=request.param,
    )
    assert ok
    return x, history, log, request.param


def test_forcing_term_termination_floor():
    # Eisenstat-Walker alone would ask 0.9 * 1e-3**2 = 9e-7; a predicted correction of 1e-5
    # needs only 0.1 * 1e-6 / 1e-5 = 1e-2 ... capped by eta_max
    assert _forcing(3, 1e-3, 1e-3, 1e-1, 1e-5, 1e-6) == pytest.approx(1e-2)
    assert _forcing(3, 1e-3, 1e-3, 1e-3, 1e-5, 1e-6) == 1e-3
    # a large predicted correction leaves the Eisenstat-Walker term
    assert _forcing(3, 1e-3, 1e-3, 1e-2, 1.0, 1e-6) == pytest.approx(9e-7)
    # without a prediction (after a damped step) there is no floor
    assert _forcing(3, 1e-3, 1e-3, 1e-2, None, 1e-6) == pytest.approx(9e-7)
    assert TERMINATION_FRACTION == 0.1


def test_the_run_has_damped_and_full_steps(arctan_run):
    x, history, log, _ = arctan_run
    assert np.max(np.abs(x)) < 1e-12  # the root
    lams = [r["lambda"] for r in history if "theta" in r]
    assert min(lams) < 0.5 and lams[-1] == 1.0
    assert any(c["x0"] is not None and np.any(c["x0"] != 0) for c in log)


def test_simplified_corrections_of_full_steps_use_the_cap(arctan_run):
    """A full step's simplified correction (start x0 = -(1 - 1) dx = 0) is solved to the
    forcing cap, at most TERMINATION_FRACTION (it may close the iteration as x + dx_bar); a
    damped trial's (x0 = -(1 - lam) dx != 0) to its correction's tolerance."""
    _, _, log, eta_max = arctan_run
    correction = None
    full = damped = 0
    for c in log:
        if c["x0"] is None:
            correction = c["tol"]
        elif np.all(c["x0"] == 0):
            assert c["tol"] == min(eta_max, TERMINATION_FRACTION)
            full += 1
        else:
            assert c["tol"] == correction
            damped += 1
    assert full >= 3 and damped >= 2


def test_corrections_after_a_full_step_meet_the_termination_floor(arctan_run):
    """Each correction's tolerance is Eisenstat-Walker's 0.9 theta^2 of the step before (its
    safeguard does not act with these caps), raised after a full step to the floor
    TERMINATION_FRACTION * step_tol / max|dx_bar| of that step's simplified correction, and
    clipped to [1e-10, eta_max]; the first is eta_max. On this run the floor decides at least
    one of them."""
    _, history, log, eta_max = arctan_run
    steps = [r for r in history if "theta" in r]  # the Newton records with a trial
    corrections = [i for i, c in enumerate(log) if c["x0"] is None]
    assert len(corrections) == len(steps)
    assert log[corrections[0]]["tol"] == eta_max
    decided = 0
    for k in range(1, len(corrections)):
        ew = 0.9 * steps[k - 1]["theta"] ** 2
        want = ew
        if steps[k - 1]["lambda"] == 1.0:
            predicted = np.max(np.abs(log[corrections[k] - 1]["y"]))  # its accepted trial
            want = max(ew, TERMINATION_FRACTION * STEP_TOL / predicted)
            decided += want > ew and min(want, eta_max) > max(ew, 1e-10)
        assert log[corrections[k]]["tol"] == pytest.approx(min(max(want, 1e-10), eta_max))
    assert decided >= 1
