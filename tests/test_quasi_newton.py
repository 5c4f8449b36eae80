"""Quasi-Newton steps through the last factorization (``Strategy.quasi_newton``).

* The recursion of :class:`granular_fluidity.numerics.newton.QuasiNewton` gives the steps of
  Broyden's
  "good" method computed with explicit dense matrices (an independent reference).
* On a toy problem the iteration reaches Newton's root with fewer factorizations; a step whose
  contraction fails the test is rejected and Newton takes over from the old point.
* On a cell, the answer is Newton's to the tolerance, the quasi-Newton records cost no
  factorization, and every accepted one contracts.
"""

from __future__ import annotations

import numpy as np
import pytest
from _toy_newton import direct, run

from granular_fluidity import SolverOptions, solve_split_bottom
from granular_fluidity.numerics.quasi_newton import QN_ENTER, QN_LEAVE, QuasiNewton
from granular_fluidity.solve.strategy import Strategy


# ------------------------------------------------------------------ the recursion
def _F(x):
    """A smooth nonlinear map of R^5 with a well-conditioned Jacobian."""
    A = np.diag([4.0, 3.0, 5.0, 2.0, 6.0]) + 0.5 * np.eye(5, k=1) - 0.3 * np.eye(5, k=-1)
    return A @ x + 0.8 * np.sin(x) + 0.1 * x**3 - np.arange(1.0, 6.0), A


def _J(x):
    A = _F(x)[1]
    return A + np.diag(0.8 * np.cos(x) + 0.3 * x**2)


def test_recursion_gives_dense_broyden_steps():
    x = np.full(5, 2.0)
    J = _J(x)
    dx = -np.linalg.solve(J, _F(x)[0])
    lin = direct(J)
    qn = QuasiNewton(lin, dx)
    x_qn = x + dx
    dq, _ = qn.correction(-lin.solve(_F(x_qn)[0]))
    # the reference: J_(j+1) = J_j + R(x_(j+1)) dx_j^T / |dx_j|^2, solved densely
    B, xb, step = J.copy(), x + dx, dx
    for _ in range(6):
        B = B + np.outer(_F(xb)[0], step) / (step @ step)
        # the secant condition the update is built on
        np.testing.assert_allclose(B @ step, _F(xb)[0] - _F(xb - step)[0], atol=1e-12)
        step = -np.linalg.solve(B, _F(xb)[0])
        np.testing.assert_allclose(dq, step, rtol=1e-9, atol=1e-14)
        xb = xb + step
        x_qn = x_qn + dq
        qn.push(dq)
        dq, theta = qn.correction(-lin.solve(_F(x_qn)[0]))
        assert theta < QN_LEAVE  # this start is well inside the quasi-Newton region
    # and it converged superlinearly to the root
    assert np.linalg.norm(_F(x_qn)[0]) < 1e-8 * np.linalg.norm(_F(x)[0])


def test_correction_reports_a_divergent_step():
    lin = direct(np.eye(2))
    qn = QuasiNewton(lin, np.array([1.0, 0.0]))
    _, theta = qn.correction(np.array([0.0, 2.0]))  # |v| = 2 |dx|
    assert theta == pytest.approx(2.0)
    _, theta = qn.correction(np.array([np.nan, 0.0]))
    assert theta == np.inf


# ------------------------------------------------------------------ nmt_newton
def _run(evaluate, jacobian, x0, quasi_newton, prepare=direct, max_iter=60):
    return run(
        evaluate, jacobian, x0, quasi_newton=quasi_newton, prepare=prepare, max_iter=max_iter
    )


def test_quasi_newton_reaches_newtons_root_with_fewer_factorizations():
    made = []

    def prepare(J):
        made.append(1)
        return direct(J)

    x0 = np.full(5, 2.0)
    x_n, ok_n, _, h_n = _run(lambda x: (_F(x)[0], None), lambda x, a: _J(x), x0, False, prepare)
    newton_lu = len(made)
    made.clear()
    x_q, ok_q, _, h_q = _run(lambda x: (_F(x)[0], None), lambda x, a: _J(x), x0, True, prepare)
    assert ok_n and ok_q
    np.testing.assert_allclose(x_q, x_n, rtol=0, atol=1e-11)
    assert np.linalg.norm(_F(x_q)[0]) < 1e-10
    assert any(r.get("quasi_newton") for r in h_q)
    assert not any(r.get("quasi_newton") for r in h_n)
    # one factorization per Newton record; the quasi-Newton ones made none
    assert len(made) == sum(1 for r in h_q if not r.get("quasi_newton"))
    assert len(made) < newton_lu
    # it entered after a full step that contracted below QN_ENTER
    first = next(i for i, r in enumerate(h_q) if r.get("quasi_newton"))
    assert h_q[first - 1]["lambda"] == 1.0 and h_q[first - 1]["theta"] < QN_ENTER
    assert all(r["theta"] < QN_LEAVE for r in h_q if r.get("quasi_newton") and "theta" in r)


def test_a_rejected_quasi_newton_step_hands_back_to_newton_at_the_old_point():
    """R(x) = x + 100 max(x - 1, 0): from x = 3 the Newton step lands at 0.990 with
    contraction 0.005, but the secant model there still has the slope 100 of x > 1, so the
    quasi-Newton step (to 0.980) contracts by only 0.99 and is rejected; Newton from 0.990
    (slope 1) then finds the root 0."""
    seen = []

    def evaluate(x):
        seen.append(float(x[0]))
        return np.array([x[0] + 100.0 * max(x[0] - 1.0, 0.0)]), None

    def jacobian(x, a):
        return np.eye(1) * (101.0 if x[0] > 1.0 else 1.0)

    x, ok, _, hist = _run(evaluate, jacobian, [3.0], True)
    assert ok and x[0] == pytest.approx(0.0, abs=1e-12)
    x1 = 3.0 - 203.0 / 101.0
    assert seen[:4] == pytest.approx([3.0, x1, x1 - x1 / 101.0 / (1 - 0.0048770), 0.0], rel=1e-4)
    # the second record is Newton's, from x1 (its evaluation reused), after the rejected step
    assert not hist[1].get("quasi_newton")
    assert hist[1]["quasi_newton_rejected"] == pytest.approx(0.990, abs=2e-3)
    assert not any(r.get("quasi_newton") for r in hist)


# ------------------------------------------------------------------ a whole solve
CELL = dict(H=15e-3, d=1.2e-3, h=1.2e-3)


@pytest.fixture(scope="module")
def pair():
    base = dict(coarse_levels=1, linear_solver="direct")
    on = solve_split_bottom(**CELL, options=SolverOptions(**base))
    off = solve_split_bottom(
        **CELL, options=SolverOptions(**base, strategy=Strategy(quasi_newton=False))
    )
    tight = solve_split_bottom(
        **CELL,
        options=SolverOptions(
            **base, step_tol=1e-12, rtol=1e-10, strategy=Strategy(quasi_newton=False)
        ),
    )
    return on, off, tight


def test_quasi_newton_gives_newtons_answer(pair):
    on, off, tight = pair
    assert on.converged and off.converged
    # both to the Newton tolerance of the tightly converged solution (step_tol 1e-7)
    for sol in (on, off):
        assert np.max(np.abs(sol.omega - tight.omega)) <= 1e-7
        assert np.max(np.abs(sol.result.s - tight.result.s)) <= 1e-6
    assert on.fit_erf().W == pytest.approx(tight.fit_erf().W, rel=1e-7)
    assert on.torque("rotating") == pytest.approx(tight.torque("rotating"), rel=1e-7)


def test_quasi_newton_records_cost_no_factorization(pair):
    on, off, _ = pair
    res = on.result
    assert any(r.get("quasi_newton") for r in res.history)
    kept = [r for r in res.history if r.get("quasi_newton") and "theta" in r]
    assert kept and all(r["theta"] < QN_LEAVE for r in kept)
    # the finest level: its Newton records and its own factorizations (the coarse level's and
    # the start's are in the total); the same count without quasi-Newton is larger
    assert res.linear_counts.factorizations < off.result.linear_counts.factorizations


def test_quasi_newton_is_checked():
    with pytest.raises(TypeError, match="quasi_newton"):
        SolverOptions(strategy=Strategy(quasi_newton="yes"))


def test_max_iter_counts_newton_steps_only():
    """``max_iter`` bounds the Newton steps (Jacobians); the quasi-Newton steps through their
    factorizations come on top (at most as many again)."""

    def run(quasi_newton, max_iter):
        return _run(
            lambda x: (_F(x)[0], None),
            lambda x, a: _J(x),
            np.full(5, 2.0),
            quasi_newton,
            max_iter=max_iter,
        )

    _, ok, _, hist = run(False, 60)
    newton = len(hist) - 1  # the Newton steps this start needs (the last record closes)
    max_iter = newton - 1  # one too few for Newton alone (measured: 4 steps)
    _, ok, _, _ = run(False, max_iter)
    _, ok_q, _, hist_q = run(True, max_iter)
    assert not ok and ok_q
    n_qn = sum(1 for r in hist_q if r.get("quasi_newton"))
    assert 0 < n_qn <= max_iter and len(hist_q) - n_qn <= max_iter + 1


def test_the_summary_tells_newton_from_quasi_newton_steps(pair):
    on, off, _ = pair
    qn = on.result.quasi_newton_steps
    assert 0 < qn < on.iterations
    text = f"{on.iterations} iterations ({on.iterations - qn} Newton, {qn} quasi-Newton)"
    assert on.iterations_text == text
    (line,) = [ln for ln in on.summary().splitlines() if ln.startswith("solver: ")]
    assert line.startswith(f"solver: converged in {on.iterations} iterations")
    assert f"({on.iterations - qn} Newton, {qn} quasi-Newton)" in line
    assert line.count("converged") == 1
    assert on.to_dict()["quasi_newton_steps"] == qn
    assert off.iterations_text == f"{off.iterations} Newton iterations"
    assert off.to_dict()["quasi_newton_steps"] == 0


@pytest.mark.parametrize("m, kept, theta", [(1.0, True, 0.4), (2.0, False, 0.6)])
def test_a_quasi_newton_step_is_kept_only_below_one_half(m, kept, theta):
    """R(x) = x + m max(x - 1, 0) from x = 2: Newton lands at 2 - (2 + m) / (1 + m) < 1 with
    a contraction below 1/4, and the quasi-Newton step from there contracts by 0.4 (m = 1:
    kept) or 0.6 (m = 2: rejected, though the monotonicity test's bound 3/4 would pass it)."""

    def evaluate(x):
        return np.array([x[0] + m * max(x[0] - 1.0, 0.0)]), None

    def jacobian(x, a):
        return np.eye(1) * (1.0 + m if x[0] > 1.0 else 1.0)

    x, ok, _, hist = _run(evaluate, jacobian, [2.0], True)
    assert ok and x[0] == pytest.approx(0.0, abs=1e-12)
    assert hist[0]["theta"] < QN_ENTER and not hist[0].get("quasi_newton")
    if kept:
        assert hist[1].get("quasi_newton") and hist[1]["theta"] == pytest.approx(theta)
    else:
        assert not hist[1].get("quasi_newton")
        assert hist[1]["quasi_newton_rejected"] == pytest.approx(theta)
