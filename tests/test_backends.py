"""The direct-solver backends (granular_fluidity.numerics.direct).

Checks that could fail: every installed backend gives SuperLU's R_c, W, torque and omega_p to
the Newton tolerance on the paper's default cell, a deep cell and a mesh cell; PARDISO reuses
one analysis per pattern, gives SuperLU's corrections, refactorizes a matrix whose factors a
later one took (and counts it), and leaves singular matrices to SuperLU; a named backend that
is not installed is refused with the extra to install; the thread count follows the
environment; without pypardiso every choice is SuperLU's, as it has always been.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest
import scipy.sparse as sp

from granular_fluidity import InputError, SolverOptions, solve_split_bottom
from granular_fluidity.cells.mesh_cell import MeshCell
from granular_fluidity.fem.mesh import rz_mesh
from granular_fluidity.flows.mesh_cells import solve_mesh_cell
from granular_fluidity.numerics import direct
from granular_fluidity.numerics.linear import (
    LINEAR_SOLVERS,
    AMGReuse,
    AMGSolver,
    DirectSolver,
    LinearCounts,
    LinearSolverError,
    direct_backend,
    make_solver,
)

D = 1.2e-3
OTHERS = [b for b in direct.DIRECT_BACKENDS if b != "superlu"]
NOT_INSTALLED = {
    b: f"{b} is not installed (pip install granular-fluidity[{direct.EXTRAS[b]}])" for b in OTHERS
}


def backend_param(b: str):
    return pytest.param(
        b, marks=pytest.mark.skipif(not direct.installed(b), reason=NOT_INSTALLED[b])
    )


BACKENDS = [backend_param(b) for b in OTHERS]
needs_pardiso = pytest.mark.skipif(not direct.installed("pardiso"), reason=NOT_INSTALLED["pardiso"])


@pytest.fixture
def no_pardiso(monkeypatch):
    """pypardiso absent, as in an installation without the extra."""
    monkeypatch.setitem(sys.modules, "pypardiso", None)


# ------------------------------------------------------------ the same answers
@pytest.fixture
def factorized_by(monkeypatch):
    """(backend asked for, backend that factorized) of every factorization that follows."""
    import granular_fluidity.numerics.amg as amg
    import granular_fluidity.numerics.linear as linear

    used: list[tuple[str, str]] = []

    def factorize(A, backend="superlu", analyses=None):
        f = direct.factorize(A, backend, analyses)
        used.append((backend, f.backend))
        return f

    monkeypatch.setattr(linear, "factorize", factorize)
    monkeypatch.setattr(amg, "factorize", factorize)  # an AMG solver's LU fallback
    return used


def _solved_by(used: list[tuple[str, str]], backend: str, solve):
    """``solve()``, checking that its factorizations were ``backend``'s (none handed on to
    SuperLU), but for the rigid-limit starts, at most one per level, which are SuperLU's
    (an M-matrix, see solve.starts)."""
    used.clear()
    sol = solve()
    mine = [done for asked, done in used if asked == backend]
    assert mine and set(mine) == {backend}
    others = [asked for asked, _ in used if asked != backend]
    assert set(others) <= {"superlu"} and len(others) <= 1 + len(sol.result.levels)
    return sol


def _same_answer(a, b, omega_p: bool = False) -> None:
    """R_c, W, torque (and omega_p) of two converged solutions to the Newton tolerance (the
    step test is 1e-7 on omega and ln g; measured: 5e-11 relative or less)."""
    assert a.converged and b.converged
    fa, fb = a.fit_erf(), b.fit_erf()
    assert abs(fb.R_c - fa.R_c) <= 1e-7 * fa.R_c
    assert abs(fb.W - fa.W) <= 1e-7 * fa.W
    assert abs(b.torque() - a.torque()) <= 1e-7 * abs(a.torque())
    assert np.max(np.abs(b.omega - a.omega)) <= 1e-7
    if omega_p:
        assert abs(b.omega_p - a.omega_p) <= 1e-7


@pytest.mark.parametrize("backend", BACKENDS)
def test_default_cell_same_answer_as_superlu(backend, factorized_by):
    sols = {
        ls: _solved_by(
            factorized_by,
            ls,
            lambda ls=ls: solve_split_bottom(
                20e-3, D, h=0.5 * D, options=SolverOptions(linear_solver=ls)
            ),
        )
        for ls in ("superlu", backend)
    }
    assert all(r["linear_solver"] == "direct" for r in sols[backend].history)
    _same_answer(sols["superlu"], sols[backend])


@pytest.mark.parametrize("backend", BACKENDS)
def test_deep_cell_same_answer_as_superlu(backend, factorized_by):
    sols = {
        ls: _solved_by(
            factorized_by,
            ls,
            lambda ls=ls: solve_split_bottom(
                48e-3, D, Ri=0.0, Rs=95e-3, h=D, options=SolverOptions(linear_solver=ls)
            ),
        )
        for ls in ("superlu", backend)
    }
    _same_answer(sols["superlu"], sols[backend], omega_p=True)


@pytest.mark.parametrize("backend", BACKENDS)
def test_mesh_cell_same_answer_as_superlu(backend, factorized_by):
    tags = {
        "inner": lambda x: np.abs(x[0] - 65e-3) < 1e-9,
        "outer": lambda x: np.abs(x[0] - 105e-3) < 1e-9,
        "floor_in": lambda x: (np.abs(x[1]) < 1e-9) & (x[0] < 85e-3),
        "floor_out": lambda x: (np.abs(x[1]) < 1e-9) & (x[0] > 85e-3),
        "top": lambda x: np.abs(x[1] - 20e-3) < 1e-9,
    }
    mesh = rz_mesh([65e-3, 85e-3, 105e-3], 20e-3, 2 * D).with_boundaries(tags)
    conditions = {
        "inner": ("rough", 0.0),
        "outer": ("rough", 1.0),
        "floor_in": ("rough", 0.0),
        "floor_out": ("rough", 1.0),
        "top": "free_surface",
    }
    sols = {
        ls: _solved_by(
            factorized_by,
            ls,
            lambda ls=ls: solve_mesh_cell(
                MeshCell(mesh.to_meshtri(style="x"), conditions, rate=0.16),
                D,
                element="P2",
                options=SolverOptions(linear_solver=ls),
            ),
        )
        for ls in ("superlu", backend)
    }
    _same_answer(sols["superlu"], sols[backend])


# ------------------------------------------------------------ choosing a backend
def test_linear_solver_names_every_backend():
    assert set(direct.DIRECT_BACKENDS) <= set(LINEAR_SOLVERS)
    assert {"auto", "direct", "amg"} <= set(LINEAR_SOLVERS)
    assert direct.best_backend() in direct.DIRECT_BACKENDS
    assert direct_backend("superlu") == "superlu"


@pytest.mark.parametrize("backend", OTHERS)
def test_a_missing_backend_is_refused_naming_the_extra(no_pardiso, backend):
    extra = rf"pip install granular-fluidity\[{direct.EXTRAS[backend]}\]"
    assert not direct.installed(backend)
    with pytest.raises(InputError, match=extra):
        SolverOptions(linear_solver=backend)
    with pytest.raises(InputError, match=extra):
        make_solver(backend, sp.identity(3, format="csr"), amg_threshold=0)
    with pytest.raises(InputError, match=extra):
        direct.factorize(sp.identity(3, format="csr"), backend)


def test_without_pardiso_every_choice_is_superlu(no_pardiso):
    assert direct.best_backend() == "superlu"
    A = sp.identity(4, format="csr")
    for choice in ("auto", "direct", "superlu"):
        lin = make_solver(choice, A, amg_threshold=10)
        assert isinstance(lin, DirectSolver) and lin.backend == "superlu"
    sol = solve_split_bottom(20e-3, D, h=0.5 * D)
    assert sol.converged and sol.result.linear_counts.factorizations > 0


@needs_pardiso
def test_with_pardiso_direct_and_auto_keep_superlu():
    """PARDISO is the fastest installed backend, but only its name takes it: the default
    backend is SuperLU, whose results are the same in every process."""
    A = sp.identity(4, format="csr")
    assert direct.best_backend() == "pardiso" and direct.DEFAULT_BACKEND == "superlu"
    for choice in ("auto", "direct", "superlu"):
        assert make_solver(choice, A, amg_threshold=10).backend == "superlu"
    assert make_solver("pardiso", A, amg_threshold=0).backend == "pardiso"
    assert make_solver("superlu", A, amg_threshold=10).backend == "superlu"


def test_thread_count_follows_the_environment(monkeypatch):
    monkeypatch.delenv("MKL_NUM_THREADS", raising=False)
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    assert direct.pardiso_threads() == 1
    monkeypatch.setenv("OMP_NUM_THREADS", "3,1")
    assert direct.pardiso_threads() == 3
    monkeypatch.setenv("MKL_NUM_THREADS", "2")
    assert direct.pardiso_threads() == 2  # MKL's own variable first
    for bad in ("0", "two", "-1"):
        monkeypatch.setenv("MKL_NUM_THREADS", bad)
        with pytest.raises(InputError, match="MKL_NUM_THREADS must be a positive integer"):
            direct.pardiso_threads()


@needs_pardiso
def test_pardiso_runs_on_the_threads_the_environment_asks(monkeypatch):
    from threadpoolctl import threadpool_info, threadpool_limits

    def mkl_threads():
        return [i["num_threads"] for i in threadpool_info() if i["internal_api"] == "mkl"]

    monkeypatch.setenv("MKL_NUM_THREADS", "2")
    with threadpool_limits(limits=1, user_api="blas"):  # as inside a solve
        with direct.pardiso_thread_limit():
            assert mkl_threads() == [2]
        assert mkl_threads() == [1]
    monkeypatch.setenv("MKL_NUM_THREADS", "1")
    with direct.pardiso_thread_limit():
        assert mkl_threads() == [1]


_SAME_BITS = """
import hashlib, os
from granular_fluidity import SolverOptions, solve_split_bottom
for threads in ("1", "2"):
    os.environ["MKL_NUM_THREADS"] = threads
    opt = SolverOptions(linear_solver="pardiso")
    sol = solve_split_bottom(20e-3, 1.2e-3, h=0.6e-3, options=opt)
    print(hashlib.sha1(sol.omega.tobytes()).hexdigest(), repr(sol.fit_erf().W))
"""


@needs_pardiso
def test_pardiso_gives_the_same_bits_on_one_thread_and_on_two():
    """In MKL's strict reproducible mode (set when PARDISO loads, in a fresh process here) a
    solve on one thread and on two gives the same omega to the last bit; without the mode
    (MKL_CBWR_MODE not set) this cell's omega differs in its last bits between the two."""
    import os
    import subprocess

    env = {k: v for k, v in os.environ.items() if k != "MKL_CBWR"}
    out = subprocess.run(
        [sys.executable, "-c", _SAME_BITS], env=env, capture_output=True, text=True, check=True
    ).stdout.split("\n")
    one, two = out[0], out[1]
    assert one == two


# ------------------------------------------------------------ PARDISO's factorizations
def _newton_matrices():
    """Two Jacobians of one pattern (a solve's last two Newton steps on the finest mesh) and
    a residual: a real coupled system of 4.7e3 unknowns."""
    from granular_fluidity.solve.problem import CoupledProblem

    kept = []
    original = CoupledProblem.jacobian

    def keeping(self, x, q):
        out = original(self, x, q)
        kept.append(out[0].tocsr())
        return out

    CoupledProblem.jacobian = keeping
    try:
        solve_split_bottom(20e-3, D, h=0.5 * D, options=SolverOptions(linear_solver="superlu"))
    finally:
        CoupledProblem.jacobian = original
    n = max(J.shape[0] for J in kept)
    J1, J2 = [J for J in kept if J.shape[0] == n][-2:]
    return J1, J2, np.random.default_rng(1).standard_normal(n)


@pytest.fixture(scope="module")
def matrices():
    return _newton_matrices()


@needs_pardiso
def test_pardiso_reuses_the_analysis_of_a_pattern(matrices):
    J1, J2, b = matrices
    assert J1.shape == J2.shape and (J1 != J2).nnz > 0
    an = direct.Analyses()
    f1 = direct.factorize(J1, "pardiso", an)
    f2 = direct.factorize(J2, "pardiso", an)
    assert an.analyses == 1  # the second matrix reused the first one's
    assert f1.backend == f2.backend == "pardiso"
    x2 = f2.solve(b)
    ref = direct.factor(J2).solve(b)
    assert np.max(np.abs(x2 - ref)) <= 1e-9 * np.max(np.abs(ref))
    # a different pattern (the momentum block) gets its own analysis
    nu = J1.shape[0] // 2
    direct.factorize(J1[:nu, :nu].tocsr(), "pardiso", an)
    assert an.analyses == 2
    # the first matrix's factors were taken: its next solve factorizes it again, correctly
    x1 = f1.solve(b)
    assert f1.refactorizations == 1
    ref1 = direct.factor(J1).solve(b)
    assert np.max(np.abs(x1 - ref1)) <= 1e-9 * np.max(np.abs(ref1))
    assert an.analyses == 2


@needs_pardiso
def test_pardiso_keeps_the_latest_patterns_only(matrices):
    J1, _, _ = matrices
    nu = J1.shape[0] // 2
    an = direct.Analyses(max_patterns=1)
    direct.factorize(J1, "pardiso", an)
    direct.factorize(J1[:nu, :nu].tocsr(), "pardiso", an)
    direct.factorize(J1, "pardiso", an)  # its analysis was dropped for the block's
    assert an.analyses == 3


@needs_pardiso
def test_a_taken_factorization_is_counted(matrices):
    J1, J2, b = matrices
    cache, counts = AMGReuse(), LinearCounts()
    first = make_solver("pardiso", J1, amg_threshold=0, counts=counts, analyses=cache.analyses)
    make_solver("pardiso", J2, amg_threshold=0, counts=counts, analyses=cache.analyses)
    assert counts.factorizations == 2 and cache.analyses.analyses == 1
    first.solve(b)
    first.solve(b)
    assert counts.factorizations == 3 and counts.direct_solves == 2


@needs_pardiso
def test_solver_options_reuse_the_solve_s_analyses(matrices):
    J1, J2, _ = matrices
    cache = AMGReuse()
    opt = SolverOptions(linear_solver="pardiso")
    opt.linear(J1, cache=cache)
    opt.linear(J2, cache=cache)
    assert cache.analyses.analyses == 1
    # the AMG coarsening reuse switched off does not switch off the analyses' reuse
    opt.with_strategy(amg_reuse=False).linear(J1, cache=cache)
    assert cache.analyses.analyses == 1


@needs_pardiso
def test_pardiso_leaves_singular_matrices_to_superlu():
    A = sp.csr_matrix(np.array([[1.0, 2.0, 0.0], [2.0, 4.0, 0.0], [0.0, 0.0, 1.0]]))
    with pytest.raises(LinearSolverError, match="singular"):
        direct.factorize(A, "pardiso")
    empty_row = sp.csr_matrix(np.array([[1.0, 0.0], [0.0, 0.0]]))
    with pytest.raises(LinearSolverError):
        direct.factorize(empty_row, "pardiso")


@needs_pardiso
def test_pardiso_matches_superlu_on_unsorted_and_integer_input():
    rng = np.random.default_rng(3)
    A = sp.random(50, 50, density=0.1, random_state=4, format="csr") + 10 * sp.identity(50)
    A = sp.csr_matrix(A)
    b = rng.standard_normal(50)
    ref = direct.factor(A).solve(b)
    # the same matrix with each row's entries reversed (unsorted CSR)
    rows = [slice(A.indptr[i], A.indptr[i + 1]) for i in range(50)]
    idx = np.concatenate([A.indices[s][::-1] for s in rows])
    val = np.concatenate([A.data[s][::-1] for s in rows])
    U = sp.csr_matrix((val, idx, A.indptr), shape=A.shape)
    assert not U.has_sorted_indices
    x = direct.factorize(U, "pardiso").solve(b)
    assert np.max(np.abs(x - ref)) <= 1e-12 * np.max(np.abs(ref))
    I = sp.identity(5, dtype=np.int64, format="csr")
    assert np.allclose(direct.factorize(I, "pardiso").solve(np.arange(5.0)), np.arange(5.0))


def test_the_amg_fallback_uses_the_default_backend(factorized_by, matrices):
    J1, _, b = matrices
    lin = AMGSolver(J1, J1.shape[0] // 2, maxiter=1)
    x = lin.solve(b, tol=1e-12)  # one iteration cannot meet 1e-12: the LU takes over
    assert lin.fallbacks == 1 and [k[1] for k in factorized_by] == [direct.DEFAULT_BACKEND]
    ref = direct.factor(J1).solve(b)
    assert np.max(np.abs(x - ref)) <= 1e-9 * np.max(np.abs(ref))


def test_auto_switches_to_amg_at_the_default_backend_s_measured_size():
    from granular_fluidity.numerics.linear import uses_amg

    n = direct.AMG_THRESHOLD[direct.DEFAULT_BACKEND]
    assert n == 40_000
    assert not uses_amg("auto", n, None) and uses_amg("auto", n + 1, None)
    assert not uses_amg("auto", n, n) and uses_amg("auto", 11, 10)
    for backend in direct.DIRECT_BACKENDS:  # a named backend is never AMG
        assert not uses_amg(backend, 10**9, None) and uses_amg("amg", 1, None)
