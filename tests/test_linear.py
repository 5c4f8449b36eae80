"""The linear-solver layer: AMG-preconditioned GMRES against sparse LU.

Checks that could fail: the Krylov correction of a real Newton system equals the LU one; a
whole solve with ``linear_solver="amg"`` gives the direct solver's R_c, W and torque within the
Newton tolerance; a Krylov solve that cannot converge falls back to LU and says so; the
forcing term and the ``"auto"`` switch behave as documented.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from granular_fluidity import SolverOptions, solve_split_bottom
from granular_fluidity.cells.annular import split_bottom_cell
from granular_fluidity.fem.discretize import discretize_annular
from granular_fluidity.flows.linear_shear import solve_linear_shear
from granular_fluidity.model.materials import GLASS_BEADS
from granular_fluidity.numerics.linear import AMGSolver, DirectSolver, make_solver
from granular_fluidity.numerics.newton import _forcing
from granular_fluidity.solve.coupled import solve_coupled
from granular_fluidity.solve.strategy import Strategy
from granular_fluidity.solve.system import System

D = 1.2e-3


@pytest.fixture(scope="module")
def newton_system(newton_state):
    """The coupled Jacobian and residual at that state."""
    _, q, sysm, res = newton_state
    return sysm.jacobian(res.u, res.s, q).tocsr(), sysm.residual(res.u, res.s, q), sysm.nu


def test_amg_correction_equals_lu(newton_system):
    J, R, nu = newton_system
    exact = DirectSolver(J).solve(-R)
    amg = AMGSolver(J, nu)
    x = amg.solve(-R, tol=1e-10)
    assert amg.fallbacks == 0
    # the block preconditioner keeps GMRES short (about 25 iterations at 1e-10)
    assert 0 < amg.krylov_iterations[0] < 60
    # the unknowns are omega (O(1)) and ln g: compare in absolute terms
    assert np.max(np.abs(x - exact)) <= 1e-7 * np.max(np.abs(exact))


def test_amg_tolerance_is_met_on_the_error(newton_system):
    # the stopping test is on the preconditioned residual, a proxy for the relative error of
    # the correction: a loose tolerance gives a correspondingly loose correction
    J, R, nu = newton_system
    exact = DirectSolver(J).solve(-R)
    errs = []
    for tol in (1e-2, 1e-6):
        x = AMGSolver(J, nu).solve(-R, tol=tol)
        errs.append(np.linalg.norm(x - exact) / np.linalg.norm(exact))
    assert errs[1] < 1e-3 * errs[0]
    assert errs[1] < 1e-4


def test_krylov_failure_falls_back_to_lu(newton_system):
    J, R, nu = newton_system
    amg = AMGSolver(J, nu, maxiter=1)
    x = amg.solve(-R, tol=1e-14)
    assert amg.fallbacks == 1
    assert np.allclose(x, DirectSolver(J).solve(-R), rtol=0, atol=1e-12 * np.max(np.abs(x)))


def test_cg_on_the_momentum_block(newton_system):
    J, R, nu = newton_system
    K = J[:nu, :nu]
    b = -R[:nu]
    solver = make_solver("amg", K, spd=True, amg_threshold=0)
    x = solver.solve(b, tol=1e-12)
    assert solver.fallbacks == 0
    assert np.linalg.norm(K @ x - b) <= 1e-9 * np.linalg.norm(b)


def test_auto_switches_at_the_threshold():
    A = sp.identity(50, format="csr") * 2.0
    assert isinstance(make_solver("auto", A, amg_threshold=50), DirectSolver)
    assert isinstance(make_solver("auto", A, amg_threshold=49), AMGSolver)
    assert isinstance(make_solver("direct", A, amg_threshold=0), DirectSolver)
    assert isinstance(make_solver("amg", A, amg_threshold=10**9), AMGSolver)


def test_forcing_term():
    assert _forcing(0, None, 1e-3, 1e-3) == 1e-3
    # tighter as the contraction falls, never above the cap or below 1e-10
    assert _forcing(3, 0.5, 1e-3, 1e-3) == 1e-3
    assert _forcing(3, 1e-2, 1e-3, 1e-3) == pytest.approx(0.9e-4)
    assert _forcing(3, 1e-9, 1e-4, 1e-3) == 1e-10
    # Eisenstat-Walker safeguard: no sudden drop after a loose step
    assert _forcing(3, 1e-3, 0.4, 0.5) == pytest.approx(0.9 * 0.4**2)


@pytest.mark.parametrize("form", ["pnas2013", "dynamic2014"])
def test_amg_solve_equals_direct_solve(form):
    sols = {
        ls: solve_split_bottom(
            15e-3, D, h=0.5 * D, form=form, options=SolverOptions(linear_solver=ls)
        )
        for ls in ("direct", "amg")
    }
    assert all(s.converged for s in sols.values())
    amg = sols["amg"].history
    assert all(r["linear_solver"] == "amg" and r["fallbacks"] == 0 for r in amg)
    assert all(sum(r["krylov_iterations"]) > 0 for r in amg if not r.get("simplified_correction"))
    fd, fa = sols["direct"].fit_erf(), sols["amg"].fit_erf()
    # the target: R_c and W to 1e-4 relative; the Newton tolerance gives far better
    assert abs(fa.R_c - fd.R_c) <= 1e-6 * fd.R_c
    assert abs(fa.W - fd.W) <= 1e-5 * fd.W
    td, ta = sols["direct"].torque(), sols["amg"].torque()
    assert abs(ta - td) <= 1e-5 * abs(td)
    assert np.max(np.abs(sols["amg"].omega - sols["direct"].omega)) < 1e-5


def test_amg_planar_column_equals_direct():
    a = solve_linear_shear(options=SolverOptions(linear_solver="direct"))
    b = solve_linear_shear(options=SolverOptions(linear_solver="amg"))
    assert np.max(np.abs(a.v - b.v)) <= 1e-6 * np.max(np.abs(a.v))
    assert b.tau == pytest.approx(a.tau, rel=1e-6)


def test_default_is_auto_and_small_cells_use_lu():
    assert SolverOptions().linear_solver == "auto"
    sol = solve_split_bottom(10e-3, D, h=0.5 * D)
    assert all(r["linear_solver"] == "direct" for r in sol.history)


def test_make_solver_refuses_unknown_choices():
    A = sp.identity(5, format="csr")
    with pytest.raises(ValueError, match=r"^linear_solver must"):
        make_solver("lu", A, amg_threshold=0)
    for name in ("restart", "maxiter"):
        with pytest.raises(ValueError, match=rf"^{name} must"):
            AMGSolver(A, **{name: 0})


def test_fallback_is_reused_for_later_solves(newton_system):
    J, R, nu = newton_system
    amg = AMGSolver(J, nu, maxiter=1)
    amg.solve(-R, tol=1e-14)
    amg.solve(-0.5 * R, tol=1e-14)
    # one fallback for the matrix; the second solve went straight to its LU
    assert amg.fallbacks == 1 and len(amg.krylov_iterations) == 1


def test_fallbacks_inside_a_whole_solve_are_counted_and_harmless():
    # GMRES allowed a single iteration fails on every Newton matrix: each step falls back to
    # LU, the result is the direct one, and the count says so
    opt = dict(coarse_levels=0)
    a = solve_split_bottom(
        15e-3, D, h=0.5 * D, options=SolverOptions(linear_solver="direct", **opt)
    )
    b = solve_split_bottom(
        15e-3,
        D,
        h=0.5 * D,
        options=SolverOptions(linear_solver="amg", **opt, strategy=Strategy(krylov_maxiter=1)),
    )
    # one fallback per Newton matrix (every record but a closing simplified-correction check,
    # which builds none)
    matrices = sum(1 for r in b.history if not r.get("simplified_correction"))
    assert b.converged and b.result.linear_fallbacks == matrices >= b.iterations - 1
    assert b.to_dict()["linear_fallbacks"] == b.result.linear_fallbacks
    assert "fallbacks to LU" in b.summary()
    assert np.max(np.abs(a.omega - b.omega)) < 1e-8
    assert a.fit_erf().W == pytest.approx(b.fit_erf().W, rel=1e-8)


def test_singular_lu_in_a_fallback_is_a_solver_error(monkeypatch):
    import granular_fluidity.numerics.amg as amg_module
    from granular_fluidity.numerics.direct import LinearSolverError
    from granular_fluidity.numerics.newton import SolverError

    def broken(A, backend="superlu", analyses=None):
        raise LinearSolverError("sparse LU failed: Factor is exactly singular")

    monkeypatch.setattr(amg_module, "factorize", broken)
    opt = SolverOptions(
        linear_solver="amg",
        coarse_levels=0,
        raise_on_failure=False,
        strategy=Strategy(krylov_maxiter=1),
    )
    with pytest.raises(SolverError, match="singular"):
        solve_split_bottom(15e-3, D, h=0.5 * D, options=opt)


def test_simplified_correction_closes_the_solve():
    # the last record is the check on the trial's simplified correction: no Jacobian, the
    # result is x + dx_bar, and a full Newton step from the returned state is below the
    # tolerance (without the quasi-Newton steps, which would close the solve instead)
    sol = solve_split_bottom(
        15e-3,
        D,
        h=0.5 * D,
        options=SolverOptions(
            linear_solver="direct", coarse_levels=0, strategy=Strategy(quasi_newton=False)
        ),
    )
    last = sol.history[-1]
    assert last.get("simplified_correction") is True
    exact = [r for r in sol.history if r["ratio_cap"] is None]  # after the capped stages
    assert last["iteration"] == len(exact) - 1 and sol.iterations == len(sol.history) - 1
    assert last["step_max"] <= SolverOptions().step_tol
    sysm = System(sol.disc)
    R = sysm.residual(sol.u, sol.s)
    dx = DirectSolver(sysm.jacobian(sol.u, sol.s)).solve(-R)
    # converging fast, the returned x + dx_bar is much closer than x (whose Newton step would be
    # about |dx_bar| itself)
    assert np.max(np.abs(dx)) <= 0.1 * last["step_max"]


@pytest.mark.filterwarnings("ignore::granular_fluidity.flows.split_bottom.ShallowLayerWarning")
def test_amg_on_a_deep_cell_equals_direct():
    # Ri = 0: the momentum weight Omega r^3 vanishes on the axis; whatever AMG does there
    # (fallbacks are allowed and counted), the answer is the direct solver's
    from granular_fluidity.flows.height_sweeps import deep_split_bottom_sweep

    pts = {
        ls: deep_split_bottom_sweep(
            40e-3,
            [20e-3],
            2.2e-3,
            h=2.2e-3,
            Ro=60e-3,
            options=SolverOptions(linear_solver=ls, max_iter=400),
        )[0]
        for ls in ("direct", "amg")
    }
    assert pts["direct"].converged and pts["amg"].converged
    assert pts["amg"].omega_p == pytest.approx(pts["direct"].omega_p, abs=1e-6)


def test_a_raised_failure_carries_the_nodal_iterate(monkeypatch):
    # a failure inside the Newton loop (here a singular LU in the fallback) reaches the caller
    # with the documented (u, s) at the nodes, not the solver's internal [u_free, s] vector
    import granular_fluidity.numerics.amg as amg_module
    from granular_fluidity.numerics.direct import LinearSolverError
    from granular_fluidity.numerics.newton import SolverError

    def broken(A, backend="superlu", analyses=None):
        raise LinearSolverError("sparse LU failed: Factor is exactly singular")

    disc = discretize_annular(split_bottom_cell(15e-3), GLASS_BEADS, D, h=0.5 * D)
    monkeypatch.setattr(amg_module, "factorize", broken)
    # (without elimination: its start projection, a momentum solve, would fail before any
    # iterate exists, and that failure is raised without one)
    opt = SolverOptions(
        linear_solver="amg",
        strategy=Strategy(krylov_maxiter=1, picard_sweeps=0, eliminate_u="never"),
    )
    with pytest.raises(SolverError) as info:
        solve_coupled(disc, opt)
    u, s = info.value.x
    assert u.shape == s.shape == (disc.N,)


# --- reuse of the AMG coarsening (Strategy.amg_reuse, linear.AMGReuse) ---------------


def _anisotropic(eps_x: float, eps_y: float, n: int = 40) -> sp.csr_matrix:
    """5-point diffusion on an n x n grid with couplings eps_x along x and eps_y along y:
    the same pattern whatever the (nonzero) couplings."""
    I = sp.identity(n, format="csr")
    T = sp.diags([-np.ones(n - 1), 2 * np.ones(n), -np.ones(n - 1)], [-1, 0, 1], format="csr")
    return (eps_x * sp.kron(I, T) + eps_y * sp.kron(T, I)).tocsr()


def test_reused_hierarchy_rebuilds_the_galerkin_operators(newton_system):
    # Ruge-Stuben coarsening and classical interpolation are invariant under A -> c A, so the
    # hierarchy of 1e3 J on the coarsening kept from J is the fresh one of 1e3 J: its V-cycles
    # agree to round-off. Keeping J's coarse operators (no Galerkin rebuild) would be off by
    # the factor 1e3 on every coarse correction.
    from granular_fluidity.numerics.linear import AMGReuse, LinearCounts

    J, R, nu = newton_system
    cache, counts = AMGReuse(), LinearCounts()
    first = AMGSolver(J, nu, cache=cache, counts=counts)
    reused = AMGSolver(1e3 * J, nu, cache=cache, counts=counts)
    fresh = AMGSolver(1e3 * J, nu)
    assert not first.reused and reused.reused and not fresh.reused
    assert counts.amg_setups == 2 and counts.amg_reuses == 1
    v = np.random.default_rng(1).standard_normal(J.shape[0])
    a, b = reused.M @ v, fresh.M @ v
    assert np.max(np.abs(a - b)) <= 1e-10 * np.max(np.abs(b))
    # and the answer is the direct one
    x = reused.solve(-1e3 * R, tol=1e-10)
    exact = DirectSolver(J).solve(-R)
    assert np.max(np.abs(x - exact)) <= 1e-7 * np.max(np.abs(exact))


def test_other_pattern_or_kind_gets_a_full_setup(newton_system):
    from granular_fluidity.numerics.linear import AMGReuse

    J, _, nu = newton_system
    cache = AMGReuse()
    AMGSolver(J, nu, cache=cache)
    # one more stored entry: another pattern
    J2 = (J + sp.csr_matrix(([1e-30], ([0], [J.shape[0] - 1])), shape=J.shape)).tocsr()
    assert J2.nnz == J.nnz + 1
    assert not AMGSolver(J2, nu, cache=cache).reused
    # a single block is another kind of matrix than the coupled one, even on its pattern
    K = J[:nu, :nu].tocsr()
    assert not AMGSolver(K, cache=cache).reused
    assert AMGSolver(K, cache=cache).reused
    assert not AMGSolver(K, spd=True, cache=cache).reused


def test_degraded_reuse_triggers_a_full_setup():
    # a coarsening made for strong x couplings (semi-coarsening along x) is poor for strong y
    # couplings on the same pattern: the reused hierarchy needs many more iterations than its
    # full setup did, so the next matrix of the kind gets a full setup again
    from granular_fluidity.numerics.linear import AMGReuse, LinearCounts

    Ax, Ay = _anisotropic(1.0, 1e-3), _anisotropic(1e-3, 1.0)
    b = np.ones(Ax.shape[0])
    cache, counts = AMGReuse(), LinearCounts()
    s1 = AMGSolver(Ax, cache=cache, counts=counts)
    s1.solve(b, tol=1e-8)
    s2 = AMGSolver(Ay, cache=cache, counts=counts)
    x2 = s2.solve(b, tol=1e-8)
    assert s2.reused and s2.fallbacks == 0
    fresh = AMGSolver(Ay)
    fresh.solve(b, tol=1e-8)
    its1, its2, its_f = s1.krylov_iterations[0], s2.krylov_iterations[0], fresh.krylov_iterations[0]
    assert its2 > 1.5 * max(its1, its_f) + 2
    assert np.linalg.norm(Ay @ x2 - b) <= 1e-6 * np.linalg.norm(b)  # slow, not wrong
    s3 = AMGSolver(Ay, cache=cache, counts=counts)
    assert not s3.reused
    s3.solve(b, tol=1e-8)
    # the new full setup is the reference now: the same matrix reuses it again
    assert AMGSolver(Ay, cache=cache, counts=counts).reused
    assert (counts.amg_setups, counts.amg_reuses, counts.amg_retries) == (4, 2, 0)


def test_failed_reused_solve_is_retried_with_a_full_setup():
    # a Krylov budget that a full setup meets but the degraded reused hierarchy does not:
    # the matrix gets a full setup and the solve is repeated, without an LU fallback
    from granular_fluidity.numerics.linear import AMGReuse, LinearCounts

    Ax, Ay = _anisotropic(1.0, 1e-3), _anisotropic(1e-3, 1.0)
    b = np.ones(Ax.shape[0])
    fresh = AMGSolver(Ay)
    fresh.solve(b, tol=1e-8)
    budget = fresh.krylov_iterations[0] + 2
    cache, counts = AMGReuse(), LinearCounts()
    AMGSolver(Ax, cache=cache, counts=counts, maxiter=budget).solve(b, tol=1e-8)
    s2 = AMGSolver(Ay, cache=cache, counts=counts, maxiter=budget)
    assert s2.reused
    x = s2.solve(b, tol=1e-8)
    assert s2.fallbacks == 0 and counts.factorizations == 0 and not s2.reused
    assert counts.amg_retries == 1 and counts.amg_setups == 3 and counts.amg_reuses == 1
    assert len(s2.krylov_iterations) == 2 and s2.krylov_iterations[0] >= budget - 1
    assert np.linalg.norm(Ay @ x - b) <= 1e-6 * np.linalg.norm(b)


def test_amg_reuse_gives_the_same_solution_and_consistent_counts():
    opt = {"linear_solver": "amg", "coarse_levels": 0}
    sols = {
        reuse: solve_split_bottom(
            15e-3, D, h=0.5 * D, options=SolverOptions(**opt, strategy=Strategy(amg_reuse=reuse))
        )
        for reuse in (False, True)
    }
    assert all(s.converged for s in sols.values())
    off, on = sols[False], sols[True]
    # the same answer to the Newton tolerance (as for AMG against LU)
    assert np.max(np.abs(on.omega - off.omega)) < 1e-5
    fo, fn = off.fit_erf(), on.fit_erf()
    assert abs(fn.R_c - fo.R_c) <= 1e-6 * fo.R_c and abs(fn.W - fo.W) <= 1e-5 * fo.W
    for sol in (off, on):
        res, c = sol.result, sol.result.linear_counts
        ph = res.picard_history
        # AMG-solved matrices: the coupled Newton steps, the Picard fluidity steps and the
        # momentum solves of the Picard start (one per sweep and a last one; none from the
        # band start, whose single sweep keeps its velocity)
        newton = sum(1 for r in res.history if not r.get("simplified_correction"))
        picard = sum(p["factorizations"] for p in ph)
        momentum = sum(p["momentum_solves"] for p in ph)
        assert c.amg_setups - c.amg_retries == newton + picard + momentum
        # no LU but the band start's rigid-limit fluidity (always direct)
        assert res.start_factorizations == 1
        assert c.factorizations == res.start_factorizations and res.linear_fallbacks == 0
        assert sol.to_dict()["linear_counts"]["amg_reuses"] == c.amg_reuses
    c_off, c_on = off.result.linear_counts, on.result.linear_counts
    assert c_off.amg_reuses == 0
    # with reuse the momentum solves (no cache) and the first matrix of each kind (coupled,
    # Picard fluidity) have full setups; the rest reuse unless a reuse degraded
    full = c_on.amg_setups - c_on.amg_reuses
    momentum = sum(p["momentum_solves"] for p in on.result.picard_history)
    assert full >= momentum + 2
    assert c_on.amg_reuses >= 0.8 * (c_on.amg_setups - momentum - 2) > 0


def test_amg_reuse_option_is_validated():
    from granular_fluidity.numerics.linear import AMGReuse

    with pytest.raises(TypeError, match=r"^amg_reuse must"):
        SolverOptions(strategy=Strategy(amg_reuse="yes"))
    for kw in ({"max_growth": 0.5}, {"slack": -1.0}):
        with pytest.raises(ValueError, match=f"^{next(iter(kw))} must"):
            AMGReuse(**kw)


@pytest.mark.parametrize("error", [RuntimeError, ValueError])
def test_a_breakdown_inside_the_krylov_method_falls_back_to_lu(error):
    """An exception raised inside the Krylov iteration (pyamg builds its coarsest-level LU on
    the first V-cycle and raises RuntimeError if it is singular; its GMRES raises ValueError
    when its least-squares problem overflows) is a failed solve: LU, counted as a fallback."""
    import scipy.sparse.linalg as spla

    n = 400
    A = sp.diags([-np.ones(n - 1), 2.5 * np.ones(n), -np.ones(n - 1)], [-1, 0, 1]).tocsr()
    b = np.linspace(1.0, 2.0, n)
    amg = AMGSolver(A)

    def broken(r):
        raise error("breakdown")

    amg.M = spla.LinearOperator((n, n), matvec=broken, dtype=float)
    x = amg.solve(b, tol=1e-8)
    assert amg.fallbacks == 1
    assert np.linalg.norm(A @ x - b) <= 1e-10 * np.linalg.norm(b)


def _blind_preconditioner(n: int, blind: np.ndarray):
    """A preconditioner that cannot see the residual on the entries ``blind``: GMRES on
    ``M A`` then meets ``|M r| <= tol |M b|`` with a solution that is wrong there (as a nearly
    singular AMG hierarchy does)."""
    import scipy.sparse.linalg as spla

    mask = np.ones(n)
    mask[blind] = 0.0
    return spla.LinearOperator((n, n), matvec=lambda r: mask * np.ravel(r) / 2.5, dtype=float)


def test_a_krylov_solve_blind_to_part_of_the_residual_is_rejected():
    """A solve that met the preconditioned test but left the Jacobi-scaled true residual
    large is not returned: it is counted as rejected and the LU solves the system."""
    n = 400
    A = sp.diags([-np.ones(n - 1), 2.5 * np.ones(n), -np.ones(n - 1)], [-1, 0, 1]).tocsr()
    b = np.linspace(1.0, 2.0, n)
    amg = AMGSolver(A)
    amg.M = _blind_preconditioner(n, np.arange(n // 2, n))
    x = amg.solve(b, tol=1e-2)
    assert amg.counts.krylov_rejections == 1
    assert amg.fallbacks == 1
    assert np.linalg.norm(A @ x - b) <= 1e-10 * np.linalg.norm(b)


@pytest.mark.parametrize("tol", [1e-2, 1e-4, 1e-6])
def test_good_krylov_solves_pass_the_true_residual_check(newton_system, tol):
    """The check accepts what the block-AMG GMRES normally returns: on a Newton system of the
    split-bottom cell the Jacobi-scaled residual of a converged solve is a few times ``tol``
    (a hundred times is the bound), so no solve is rejected and none falls back."""
    from granular_fluidity.numerics.amg import VERIFY_FACTOR

    J, R, nu = newton_system
    amg = AMGSolver(J, nu)
    x = amg.solve(-R, tol=tol)
    assert amg.counts.krylov_rejections == 0 and amg.fallbacks == 0
    jac = 1.0 / np.abs(J.diagonal())
    rho = np.linalg.norm(jac * (-R - J @ x)) / np.linalg.norm(jac * R)
    assert rho <= 0.1 * VERIFY_FACTOR * tol
