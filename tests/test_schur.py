"""The AMG preconditioner's approximate Schur complement (forms.schur_fluidity_block).

The coupled Jacobian's Schur complement S = J_ss - J_su J_uu^-1 J_us is what the fluidity
V-cycle of the block preconditioner should invert. The preconditioner uses J_ss with half of
its term through the stress ratio, M = w_f (dF/g / d mu)(d mu / d s) psi phi. The reasoning
(the docstring of schur_fluidity_block): the velocity's response keeps the stress
divergence-free, so S holds M in full for a fluidity change that is constant along grad u,
and drops it for one that varies along grad u only (the fixed-stress limit). Those two limits
are checked here on the planar linear-shear column, where grad u is vertical everywhere: a
change varying across the column's width, and a change varying with depth. Then the block
itself, against M assembled independently with skfem, and its use by the solver.
"""

from __future__ import annotations

import _reference_forms as reference_forms
import numpy as np
import pytest
import skfem
from _planar_column import planar_column_cell
from skfem import BilinearForm
from test_assembly import _rel

from granular_fluidity import Guards, SolverOptions, solve_split_bottom
from granular_fluidity.fem import forms
from granular_fluidity.flows.linear_shear import LINEAR_SHEAR_P_TOP, solve_linear_shear
from granular_fluidity.flows.mesh_cells import solve_mesh_cell
from granular_fluidity.numerics import amg as amg_mod
from granular_fluidity.numerics.linear import DirectSolver
from granular_fluidity.numerics.newton import builds_jacobian
from granular_fluidity.solve.strategy import Strategy
from granular_fluidity.solve.system import System


@BilinearForm
def _weighted_mass(u, v, w):
    return w["c"] * u * v


@pytest.fixture(scope="module")
def sheared_rectangle():
    """The linear-shear column as a planar rectangle 4 mm wide (8 elements), solved: the
    state, the Jacobian blocks, the exact Schur complement (dense) and M from skfem."""
    col = solve_linear_shear()
    width = 4e-3
    cell = planar_column_cell(col, width, nx=8)
    sol = solve_mesh_cell(cell, col.d, element="Q1", guards=Guards(surcharge=LINEAR_SHEAR_P_TOP))
    assert sol.converged
    disc = sol.disc
    sysm = System(disc)
    u, s = np.asarray(sol.u), np.asarray(sol.s)
    q = forms.quad_state(disc, u, s)
    J = sysm.jacobian(u, s, q).toarray()
    nu = sysm.nu
    Juu, Jus, Jsu, Jss = J[:nu, :nu], J[:nu, nu:], J[nu:, :nu], J[nu:, nu:]
    S = Jss - Jsu @ np.linalg.solve(Juu, Jus)
    dmu_ds = -q.mu * q.g / q.ge
    M = skfem.asm(_weighted_mass, disc.basis, c=disc.w_f * q.df_dmu * dmu_ds).toarray()
    x, y = disc.basis.doflocs
    return {
        "disc": disc,
        "q": q,
        "dmu_ds": dmu_ds,
        "S": S,
        "Jss": Jss,
        "M": M,
        "x": x,
        "z": y,
        "width": width,
    }


def test_the_term_through_mu_matters(sheared_rectangle):
    """M is a sizeable part of J_ss here (else the limits below would test nothing)."""
    t = sheared_rectangle
    ratio = np.diag(t["M"]) / np.diag(t["Jss"])
    assert np.max(np.abs(ratio)) > 0.05


def test_a_change_constant_along_grad_u_keeps_the_whole_term(sheared_rectangle):
    """delta s = cos(pi x / width), constant with depth: the stress it perturbs is
    divergence-free, the velocity does not respond, and S acts as J_ss."""
    t = sheared_rectangle
    ds = np.cos(np.pi * t["x"] / t["width"])
    Md = t["M"] @ ds
    err = np.linalg.norm(t["S"] @ ds - t["Jss"] @ ds) / np.linalg.norm(Md)
    assert err < 1e-4  # measured 1.9e-5
    # the fixed-stress limit is far off for this change
    assert np.linalg.norm(t["S"] @ ds - (t["Jss"] - t["M"]) @ ds) > 0.5 * np.linalg.norm(Md)


def test_a_change_along_grad_u_is_the_fixed_stress_limit(sheared_rectangle):
    """delta s varying with depth only, with zero shear-rate-weighted mean (so the plate's
    stress does not change): the velocity keeps the stress fixed, and S acts as J_ss - M, to
    the discretization error of the depth profile."""
    t = sheared_rectangle
    disc, q = t["disc"], t["q"]
    z = t["z"]
    H = z.max()
    ds = np.cos(2.0 * np.pi * z / H)
    # zero mean with the weight gamma_dot g / g_e: the plate's stress does not change
    w = skfem.asm(skfem.LinearForm(lambda v, w: w["c"] * v), disc.basis, c=q.gamma_dot * q.g / q.ge)
    ds -= (w @ ds) / w.sum()
    Md = t["M"] @ ds
    err = np.linalg.norm(t["S"] @ ds - (t["Jss"] - t["M"]) @ ds) / np.linalg.norm(Md)
    assert err < 1e-2  # measured 2.5e-3
    assert np.linalg.norm(t["S"] @ ds - t["Jss"] @ ds) > 0.5 * np.linalg.norm(Md)


def test_the_block_is_j_ss_less_half_the_term(sheared_rectangle):
    """schur_fluidity_block = J_ss - M/2, the mean of the two limits above: against skfem.asm
    of the fluidity form with the mass coefficient df_ds + df_dmu dmu_ds / 2, and against
    J_ss less half the skfem M; on J_ss's pattern."""
    t = sheared_rectangle
    disc, q = t["disc"], t["q"]
    B = forms.schur_fluidity_block(disc, q)
    assert forms.SCHUR_MU_WEIGHT == 0.5
    ref = skfem.asm(
        reference_forms.fluidity_ss,
        disc.basis,
        gs=q.gs,
        wf=disc.w_f,
        a2=forms.diffusion_coefficient(disc),
        c=q.df_ds + 0.5 * q.df_dmu * t["dmu_ds"],
    )
    assert _rel(B, ref) < 1e-12
    dense = t["Jss"] - 0.5 * t["M"]
    np.testing.assert_allclose(B.toarray(), dense, rtol=0, atol=1e-12 * np.abs(dense).max())
    Jss = forms.diagonal_block(disc, np.zeros(disc.N), np.zeros(disc.N), q=q, block="ss")
    np.testing.assert_array_equal(B.indptr, Jss.indptr)
    np.testing.assert_array_equal(B.indices, Jss.indices)


def test_the_coupled_amg_solves_build_their_v_cycle_on_the_block(monkeypatch):
    """Every coupled Jacobian a solve gives to AMG comes with schur_fluidity_block, and the
    fluidity V-cycle is built on it; the direct solver's Jacobians come without (it is not
    assembled); the answers agree."""
    calls = []
    real = forms.schur_fluidity_block

    def spy(disc, q):
        calls.append(real(disc, q))
        return calls[-1]

    built = []
    real_amg = amg_mod._amg

    def amg_spy(A):
        built.append(A)
        return real_amg(A)

    monkeypatch.setattr(forms, "schur_fluidity_block", spy)
    monkeypatch.setattr(amg_mod, "_amg", amg_spy)
    kw = dict(H=20e-3, d=1.2e-3, h=1.2e-3)

    def opts(choice):  # one level, so that the history holds every coupled step
        return SolverOptions(
            linear_solver=choice, coarse_levels=0, strategy=Strategy(amg_reuse=False)
        )

    amg = solve_split_bottom(**kw, options=opts("amg"))
    n_amg = len(calls)
    coupled = sum(1 for r in amg.history if builds_jacobian(r))
    assert amg.converged and coupled > 0 and n_amg == coupled
    # with amg_reuse off every coupled matrix has a full setup; its second hierarchy is the
    # block's
    assert all(any(B.shape == S.shape and (B != S).nnz == 0 for B in built) for S in calls)
    direct = solve_split_bottom(**kw, options=opts("direct"))
    assert direct.converged and len(calls) == n_amg
    a, b = amg.fit_erf(), direct.fit_erf()
    assert abs(a.R_c - b.R_c) < 1e-9 and abs(a.W / b.W - 1) < 1e-6


def test_auto_solver_with_reuse_builds_on_the_block(monkeypatch):
    """The default "auto" choice (here with every system above its threshold) gets the block
    too, and a hierarchy rebuilt on a kept coarsening (amg_reuse) is built on the block."""
    calls, galerkin = [], []
    real, real_g = forms.schur_fluidity_block, amg_mod._galerkin_hierarchy

    def spy(disc, q):
        calls.append(real(disc, q))
        return calls[-1]

    def galerkin_spy(A, coarsening):
        galerkin.append(A)
        return real_g(A, coarsening)

    monkeypatch.setattr(forms, "schur_fluidity_block", spy)
    monkeypatch.setattr(amg_mod, "_galerkin_hierarchy", galerkin_spy)
    opt = SolverOptions(
        linear_solver="auto", coarse_levels=0, strategy=Strategy(amg_threshold=0, amg_reuse=True)
    )
    sol = solve_split_bottom(H=20e-3, d=1.2e-3, h=1.2e-3, options=opt)
    assert sol.converged
    assert len(calls) == sum(1 for r in sol.history if builds_jacobian(r))
    reused = [S for S in calls if any(B.shape == S.shape and (B != S).nnz == 0 for B in galerkin)]
    assert sol.result.linear_counts.amg_reuses > 0 and reused


def test_amg_solver_with_the_block_solves_to_its_tolerance(newton_state):
    """AMGSolver(schur=...) builds the fluidity V-cycle on that matrix (a multilevel
    hierarchy here) and still meets its tolerance on the error, on a Newton step's system:
    the preconditioner changes the Krylov method's path, not what it solves. A block of the
    wrong shape, or one given without nu, is refused."""
    disc, q, sysm, res = newton_state
    A = sysm.jacobian(res.u, res.s, q).tocsr()
    b = -sysm.residual(res.u, res.s, q)
    S_block = forms.schur_fluidity_block(disc, q)
    lin = amg_mod.AMGSolver(A, sysm.nu, schur=S_block)
    blocks = lin._blocks()
    assert (blocks[1] != S_block).nnz == 0
    assert (blocks[1] != A[sysm.nu :, sysm.nu :]).nnz > 0
    assert len(amg_mod._amg(blocks[1]).levels) > 1
    x = lin.solve(b, tol=1e-10)
    assert lin.fallbacks == 0
    exact = DirectSolver(A).solve(b)
    # as test_linear's check of the J_ss V-cycle: omega is O(1), compare in absolute terms
    assert np.max(np.abs(x - exact)) <= 1e-7 * np.max(np.abs(exact))
    with pytest.raises(ValueError, match=r"^schur must be the"):
        amg_mod.AMGSolver(A, sysm.nu, schur=S_block[:-1, :-1])
    with pytest.raises(ValueError, match="nu = None"):
        amg_mod.AMGSolver(A, None, schur=S_block)
