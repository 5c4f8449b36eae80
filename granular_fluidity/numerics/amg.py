"""GMRES preconditioned by algebraic multigrid (:class:`AMGSolver`), and the reuse of the
coarsening across the matrices of one nonlinear solve (:class:`AMGReuse`).

The solver
----------
GMRES (``pyamg.krylov.gmres``, left preconditioned, restarted) with a block lower-triangular
preconditioner: one classical (Ruge-Stuben) AMG V-cycle on the momentum block ``J_uu`` (a
diffusion operator whose coefficient, the viscosity ``P/g``, varies over many decades), then
one on the fluidity block (diffusion-convection-reaction) for the right-hand side
corrected by ``J_su``. The coupling ``J_us`` is left to the Krylov method. The fluidity
V-cycle is built on an approximation of the Schur complement ``J_ss - J_su J_uu^-1 J_us``
when the caller gives one (the Newton steps give
:func:`granular_fluidity.fem.forms.schur_fluidity_block`, ``J_ss`` with half its term through
the stress ratio), else on ``J_ss``. On the split-bottom cell, with the V-cycle on
``J_ss``, this needs 7-16 iterations for a relative
tolerance of 1e-4 and 18-23 for 1e-8, independent of the mesh (from 1.8e4 to 7e4
unknowns). The stopping test is on the
*preconditioned* residual, ``|M r| <= tol |M b|``, which measures the error of the correction
rather than a residual whose rows differ in scale by ten orders of magnitude. When GMRES does
not reach its tolerance in ``maxiter`` iterations (or the AMG setup fails) the matrix falls
back to the direct solver for this and all its later solves, and the fallback is counted
(``fallbacks`` in every Newton record, :attr:`NewtonResult.linear_fallbacks`). An LU of a
large system needs much more memory than AMG (1.3 GiB at 2.9e5 unknowns).

Reuse of the coarsening (:class:`AMGReuse`, ``Strategy.amg_reuse``)
    The Newton matrices of one nonlinear solve share their sparsity pattern (the assembly's
    fixed pattern) and differ only in values. A Ruge-Stuben setup is mostly the coarsening:
    strength of connection, C/F splitting and the classical interpolation ``P`` of every level.
    An :class:`AMGReuse` object, one per nonlinear solve, keeps the coarsening of the last full
    setup of each kind of matrix (coupled with ``nu`` momentum unknowns, or a single block) and
    builds the next matrix's hierarchy from it: the same ``P`` and ``R = P^T`` on every level,
    new Galerkin operators ``R A P`` from the new values, new smoothers and a new coarsest LU.
    Only a matrix of the same shape and pattern reuses a coarsening. A reused hierarchy is
    judged by its first Krylov solve (the Newton correction, started from zero) against the
    first solve of the full setup it came from, in iterations per decade of the tolerance:

    * more than ``max_growth`` (default 1.5) times that rate, plus ``slack`` (default 2)
      iterations: the hierarchy has degraded, and the next matrix of this kind gets a full
      setup (the current one keeps its preconditioner for its damping trials);
    * the Krylov solve fails: the matrix gets a full setup at once and the solve is repeated
      (counted in ``amg_retries``), before any LU fallback. A solve fails when the Krylov
      method does not meet its test in ``maxiter`` iterations, breaks down, or meets it with
      a true residual that the check below rejects.

    Every Krylov solve that meets its preconditioned test ``|M r| <= tol |M b|`` is checked
    on its true residual, Jacobi-scaled (``D`` the diagonal of ``A``, so that the blocks'
    scales, 1e10 apart, do not matter): it is accepted if
    ``|D^-1 (b - A x)| / |D^-1 b| <= min(VERIFY_CAP, VERIFY_FACTOR * tol)``. A nearly
    singular preconditioner (a reused hierarchy far from the matrix it came from) can hide
    part of the residual from the preconditioned test; measured on a deep pnas2013 cell's
    coarse level (58k unknowns), good solves had 2-7 times ``tol`` and a wrong one, 100 times
    too large a correction, 19 (docs/numerics.md, "Linear solvers").

    The rule compares iterations because an extra iteration is what a degraded hierarchy costs.
    Measured on the split-bottom Jacobians (7.2e4 and 2.9e5 unknowns), a full setup of the two
    block hierarchies costs about 4-5 GMRES iterations and a rebuild on the kept coarsening
    about 1.3, and a matrix serves 2-5 solves (the correction and the damping trials): a reuse
    that costs a few extra iterations per solve already loses. On those matrices the reused
    hierarchies needed the same iterations as fresh ones, to within one, over whole Newton
    paths; the rule is there for the case where they would not (the state changing by decades
    between steps, a test with x- against y-anisotropy on one pattern: 35 iterations against
    4). The thresholds sit above the step-to-step scatter of a fresh setup's counts, because a
    false alarm costs a full setup. The Krylov stopping test is the same, so reuse changes the
    cost, not the answer beyond the Newton tolerance (the inexact corrections differ, and so
    may the damped path).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .._validate import check_int, check_range
from .counts import LinearCounts, SolverStats
from .direct import DEFAULT_BACKEND, Analyses, Factorization, factorize, pattern_key, same_pattern

__all__ = ["AMGSolver", "AMGReuse", "VERIFY_FACTOR", "VERIFY_CAP"]


#: Ruge-Stuben settings of every hierarchy (fresh or reused): the smoothers are pyamg's
#: defaults, spelled out so that a reused hierarchy gets the same ones.
_SMOOTHER = ("gauss_seidel", {"sweep": "symmetric"})
_MAX_COARSE = 300
_COARSE_SOLVER = "splu"

#: A Krylov solve that met its preconditioned test is accepted only if it also reduced the
#: Jacobi-scaled residual to at most ``min(VERIFY_CAP, VERIFY_FACTOR * tol)``.
VERIFY_FACTOR = 100.0
VERIFY_CAP = 0.5


def _amg(A: sp.csr_matrix) -> Any:
    """A fresh Ruge-Stuben hierarchy (pyamg ``MultilevelSolver``) of ``A``."""
    import pyamg

    return pyamg.ruge_stuben_solver(
        sp.csr_matrix(A),
        max_coarse=_MAX_COARSE,
        coarse_solver=_COARSE_SOLVER,
        presmoother=_SMOOTHER,
        postsmoother=_SMOOTHER,
    )


def _coarsening(ml: Any) -> list:
    """What a hierarchy keeps for reuse: the prolongation, restriction and C/F splitting of
    every level but the coarsest."""
    return [(lvl.P, lvl.R, getattr(lvl, "splitting", None)) for lvl in ml.levels[:-1]]


def _galerkin_hierarchy(A: sp.csr_matrix, coarsening: list) -> Any:
    """The hierarchy of ``A`` on a kept coarsening: the same P and R on every level, the
    coarse operators ``R A P`` of this A, new smoothers and a new coarsest-level LU."""
    from pyamg.multilevel import MultilevelSolver
    from pyamg.relaxation.smoothing import change_smoothers

    levels = []
    Ak = sp.csr_matrix(A)
    for P, R, splitting in coarsening:
        lvl = MultilevelSolver.Level()
        lvl.A, lvl.P, lvl.R = Ak, P, R
        if splitting is not None:
            lvl.splitting = splitting
        levels.append(lvl)
        Ak = sp.csr_matrix(R @ Ak @ P)
    last = MultilevelSolver.Level()
    last.A = Ak
    levels.append(last)
    ml = MultilevelSolver(levels, coarse_solver=_COARSE_SOLVER)
    change_smoothers(ml, _SMOOTHER, _SMOOTHER)
    return ml


def _v_cycle(ml: Any) -> spla.LinearOperator:
    """A hierarchy applied as one V-cycle (a fixed linear operator)."""
    return ml.aspreconditioner(cycle="V")


class _Kept:
    """One kind of matrix's kept coarsening (a list per block), the pattern it was built on,
    the Krylov rate of the full setup's first solve, and whether it has degraded."""

    def __init__(self, pattern: tuple, coarsenings: list) -> None:
        self.pattern = pattern
        self.coarsenings = coarsenings
        self.rate: float | None = None  # iterations per decade of tolerance, first solve
        self.stale = False


def _decades(tol: float) -> float:
    """Decades of reduction a relative tolerance asks for (at least 1)."""
    return max(float(-np.log10(tol)), 1.0) if tol > 0 else 16.0


class AMGReuse:
    """Coarsenings kept across the matrices of one nonlinear solve (see the module docstring,
    "Reuse of the coarsening"). Create one per nonlinear solve and pass it to every
    :class:`AMGSolver` (``cache=``); it holds the prolongations of the last full setup of each
    kind of matrix, so drop it with the solve. It also carries the direct backends' kept
    symbolic analyses (``analyses``, one per pattern), which live as long.

    Parameters
    ----------
    max_growth : float
        A reused hierarchy whose first Krylov solve needs more than ``max_growth`` times the
        iterations per decade of tolerance of its full setup's first solve (plus ``slack``)
        has degraded: the next matrix of its kind gets a full setup (>= 1, default 1.5).
    slack : float
        Iterations allowed above ``max_growth`` times the reference (>= 0, default 2), so that
        the small counts of loose tolerances do not trigger rebuilds.
    """

    def __init__(self, max_growth: float = 1.5, slack: float = 2.0) -> None:
        self.max_growth = check_range("max_growth", max_growth, 1.0, None)
        self.slack = check_range("slack", slack, 0.0, None)
        self._kept: dict = {}
        self.analyses = Analyses()

    def lookup(self, kind: tuple, pattern: tuple) -> _Kept | None:
        """The kept coarsening for a matrix of this kind and pattern, if usable."""
        kept = self._kept.get(kind)
        if kept is None or kept.stale or not same_pattern(kept.pattern, pattern):
            return None
        return kept

    def keep(self, kind: tuple, pattern: tuple, coarsenings: list) -> _Kept:
        """Keep the coarsening of a full setup (replacing this kind's previous one)."""
        kept = _Kept(pattern, coarsenings)
        self._kept[kind] = kept
        return kept

    def judge(self, kept: _Kept, fresh: bool, iterations: int, tol: float) -> None:
        """Record a first Krylov solve: a full setup's sets the reference rate, a reused
        hierarchy's is compared with it."""
        rate = iterations / _decades(tol)
        if fresh:
            kept.rate = rate
        elif kept.rate is not None and (
            iterations > self.max_growth * kept.rate * _decades(tol) + self.slack
        ):
            kept.stale = True


class AMGSolver(SolverStats):
    """GMRES preconditioned by block lower-triangular AMG (see the module docstring).

    ``A`` is the coupled matrix with ``nu`` leading momentum unknowns; with ``nu = None`` it is
    a single block (a Picard sub-problem) preconditioned by one V-cycle, and ``spd=True``
    switches the Krylov method to conjugate gradients. ``restart`` (>= 1) and ``maxiter``
    (>= 1, all inner iterations counted) bound the Krylov method. If the AMG setup itself
    fails, the solver starts in its LU fallback (counted once). With ``cache`` (an
    :class:`AMGReuse`) the hierarchies are built on the coarsening kept from an earlier matrix
    of the same kind and pattern where there is a usable one (``reused`` says so), and this
    matrix's full setup is kept otherwise. ``schur`` (coupled only) is the matrix whose
    V-cycle stands for the fluidity block's inverse, an approximation of the Schur complement
    (:func:`granular_fluidity.fem.forms.schur_fluidity_block`) on the pattern of ``J_ss``; without
    it the V-cycle is on ``J_ss`` itself.
    """

    name = "amg"

    def __init__(
        self,
        A: sp.spmatrix,
        nu: int | None = None,
        *,
        restart: int = 40,
        maxiter: int = 200,
        spd: bool = False,
        counts: LinearCounts | None = None,
        cache: AMGReuse | None = None,
        schur: sp.spmatrix | None = None,
    ):
        super().__init__(counts)
        check_int("restart", restart, 1)
        check_int("maxiter", maxiter, 1)
        self.A = sp.csr_matrix(A)
        self.restart = restart
        self.maxiter = maxiter
        self.spd = spd
        self.nu = nu
        self.cache = cache
        self._schur: sp.csr_matrix | None = None
        if schur is not None:
            m = None if nu is None else self.A.shape[0] - nu
            if m is None or schur.shape != (m, m):
                raise ValueError(
                    f"schur must be the ({m}, {m}) fluidity block of a coupled matrix, got "
                    f"shape {schur.shape}" + (" with nu = None" if nu is None else "")
                )
            self._schur = sp.csr_matrix(schur)
        self._direct: Factorization | None = None
        self._jacobi: np.ndarray | None = None
        self.M: spla.LinearOperator | None = None
        self.reused = False
        self._kept: _Kept | None = None
        self._judged = False
        try:
            self._setup(reuse=True)
        except (RuntimeError, ValueError, ArithmeticError, np.linalg.LinAlgError):
            self._fall_back()

    def _blocks(self) -> list:
        nu = self.nu
        if nu is None:
            return [self.A]
        ss = self.A[nu:, nu:].tocsr() if self._schur is None else self._schur
        return [self.A[:nu, :nu].tocsr(), ss]

    def _setup(self, reuse: bool) -> None:
        """Build the preconditioner: on the kept coarsening if ``reuse`` and the cache has a
        usable one for this matrix, else from scratch (kept in the cache if there is one)."""
        blocks = self._blocks()
        # a coarsening kept from a J_ss V-cycle does not serve a Schur block's, nor the reverse
        kind = (
            ("single", self.spd) if self.nu is None else ("coupled", self.nu, self._schur is None)
        )
        pattern = pattern_key(self.A) if self.cache is not None else None
        kept = (
            self.cache.lookup(kind, pattern)
            if (self.cache is not None and pattern is not None and reuse)
            else None
        )
        self.counts.amg_setups += 1
        if kept is not None:
            mls = [_galerkin_hierarchy(B, c) for B, c in zip(blocks, kept.coarsenings)]
            self.counts.amg_reuses += 1
            self.reused = True
        else:
            mls = [_amg(B) for B in blocks]
            self.reused = False
            if self.cache is not None and pattern is not None:
                kept = self.cache.keep(kind, pattern, [_coarsening(ml) for ml in mls])
        self._kept = kept
        self._judged = False
        self.M = self._preconditioner([_v_cycle(ml) for ml in mls])

    def _fall_back(self) -> Factorization:
        """From now on solve with the LU of A by the default backend (:data:`~.direct.
        DEFAULT_BACKEND`; raises :class:`LinearSolverError` if singular); returns that LU."""
        self.fallbacks += 1
        if self._direct is None:
            self._direct = factorize(self.A, DEFAULT_BACKEND)
            self.counts.factorizations += 1
        return self._direct

    def _preconditioner(self, cycles: list) -> spla.LinearOperator:
        n = self.A.shape[0]
        if self.nu is None:
            return cycles[0]
        nu = self.nu
        Pu, Ps = cycles
        Jsu = self.A[nu:, :nu].tocsr()

        def apply(r: np.ndarray) -> np.ndarray:
            r = np.ravel(r)
            xu = Pu @ r[:nu]
            return np.concatenate([xu, Ps @ (r[nu:] - Jsu @ xu)])

        return spla.LinearOperator((n, n), matvec=apply, dtype=float)

    def solve(self, b: np.ndarray, tol: float = 1e-8, x0: np.ndarray | None = None) -> np.ndarray:
        """Solve ``A x = b`` to ``|M (b - A x)| <= tol |M b|`` (GMRES and CG alike: the
        preconditioned residual). If that fails with a reused hierarchy, once more with a full
        setup; if it fails with a full setup, with the LU of A, as are all later solves of
        this matrix."""
        if self._direct is not None:
            self.counts.direct_solves += 1
            return self._direct.solve(b)
        x, info, its = self._counted_krylov(b, tol, x0)
        if self._kept is not None and self.cache is not None and not self._judged and x0 is None:
            # the first solve from zero judges a reused hierarchy (or sets the reference)
            self._judged = True
            self.cache.judge(self._kept, not self.reused, its if info == 0 else self.maxiter, tol)
        if (info != 0 or not np.all(np.isfinite(x))) and self.reused:
            self.counts.amg_retries += 1
            try:
                self._setup(reuse=False)
            except (RuntimeError, ValueError, ArithmeticError, np.linalg.LinAlgError):
                direct = self._fall_back()
                self.counts.direct_solves += 1
                return direct.solve(b)
            x, info, its = self._counted_krylov(b, tol, x0)
            if x0 is None and self._kept is not None and self.cache is not None:
                self._judged = True
                self.cache.judge(self._kept, True, its, tol)
        if info == 0 and np.all(np.isfinite(x)):
            return x
        direct = self._fall_back()
        self.counts.direct_solves += 1
        return direct.solve(b)

    def _counted_krylov(
        self, b: np.ndarray, tol: float, x0: np.ndarray | None
    ) -> tuple[np.ndarray, int, int]:
        from threadpoolctl import threadpool_limits

        res: list[float] = []
        # The Krylov loop makes many BLAS level-1 calls on vectors of 1e4-1e6 entries; a
        # multithreaded BLAS spends more time waking its threads than computing (measured: the
        # whole step is 2x slower on 2 cores), so the solve runs with one BLAS thread.
        with threadpool_limits(limits=1, user_api="blas"):
            try:
                x, info = self._krylov(b, tol, x0, res)
            except (RuntimeError, ValueError, ArithmeticError, np.linalg.LinAlgError):
                # a breakdown inside the Krylov method (its small least-squares problem
                # overflowing to inf/NaN on a huge right-hand side, or pyamg's lazily built
                # coarsest-level LU found singular) is a failed solve, which the caller
                # retries with a full setup or the LU
                x, info = np.full(b.shape, np.nan), -1
        its = max(len(res) - 1, 0)
        self.krylov_iterations.append(its)
        self.counts.krylov_solves += 1
        self.counts.krylov_iterations += its
        if info == 0 and not self._verified(b, x, tol):
            self.counts.krylov_rejections += 1
            info = -2
        return x, info, its

    def _verified(self, b: np.ndarray, x: np.ndarray, tol: float) -> bool:
        """Whether a solve that met the preconditioned test also reduced the Jacobi-scaled
        residual ``|D^-1 (b - A x)| / |D^-1 b|`` (D the diagonal of A) below
        ``min(VERIFY_CAP, VERIFY_FACTOR * tol)``."""
        if self._jacobi is None:
            d = np.abs(self.A.diagonal())
            self._jacobi = 1.0 / np.where(d > 0, d, 1.0)
        sb = np.linalg.norm(self._jacobi * b)
        if not np.isfinite(sb) or sb == 0.0:
            return True
        rho = float(np.linalg.norm(self._jacobi * (b - self.A @ x)) / sb)
        return bool(np.isfinite(rho) and rho <= min(VERIFY_CAP, VERIFY_FACTOR * tol))

    def _krylov(
        self, b: np.ndarray, tol: float, x0: np.ndarray | None, res: list[float]
    ) -> tuple[np.ndarray, int]:
        from pyamg.krylov import cg, gmres

        if self.spd:
            x, info = cg(
                self.A,
                b,
                x0=x0,
                tol=tol,
                criteria="MrMr",
                maxiter=self.maxiter,
                M=self.M,
                residuals=res,
            )
        else:
            restart = min(self.restart, self.maxiter)
            x, info = gmres(
                self.A,
                b,
                x0=x0,
                tol=tol,
                restart=restart,
                maxiter=-(-self.maxiter // restart),
                M=self.M,
                residuals=res,
                orthog="mgs",
            )
        return x, info
