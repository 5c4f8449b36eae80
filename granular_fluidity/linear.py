"""Linear solvers for the Newton steps: sparse LU, or GMRES preconditioned by algebraic multigrid.

Every Newton step solves ``J dx = -R`` with the coupled Jacobian of the free unknowns, ordered
``x = [u_free, s]`` (``nu`` velocity unknowns, then the ln g unknowns)::

    J = [[J_uu, J_us],
         [J_su, J_ss]]

The same matrix then serves the damping trials (the simplified corrections of the monotonicity
test), so each solver is *prepared* once per matrix and *applied* to several right-hand sides.

``"direct"``
    SuperLU (:func:`factor`), exact to round-off.
``"amg"``
    GMRES (``pyamg.krylov.gmres``, left preconditioned, restarted) with a block lower-triangular
    preconditioner: one classical (Ruge-Stuben) AMG V-cycle on the momentum block ``J_uu`` (a
    diffusion operator whose coefficient, the viscosity ``P/g``, varies over many decades), then
    one on the fluidity block ``J_ss`` (diffusion-convection-reaction) for the right-hand side
    corrected by ``J_su``. The coupling ``J_us`` is left to the Krylov method. On the split-bottom
    cell this needs 7-16 iterations for a relative tolerance of 1e-4 and 18-23 for 1e-8,
    independent of the mesh (measured from 1.8e4 to 7e4 unknowns). The stopping test is on the
    *preconditioned* residual, ``|M r| <= tol |M b|``, which measures the error of the correction
    rather than a residual whose rows differ in scale by ten orders of magnitude. When GMRES does
    not reach its tolerance in ``maxiter`` iterations (or the AMG setup fails) the matrix falls
    back to the direct solver for this and all its later solves, and the fallback is counted
    (``fallbacks`` in every Newton record, :attr:`NewtonResult.linear_fallbacks`). An LU of a
    large system needs much more memory than AMG (1.3 GiB at 2.9e5 unknowns).
``"auto"``
    ``"direct"`` for systems up to ``amg_threshold`` unknowns, ``"amg"`` above.
"""

from __future__ import annotations

from dataclasses import dataclass

from typing import Protocol

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ._validate import check_choice, check_int

__all__ = ["LINEAR_SOLVERS", "LinearSolverError", "factor", "DirectSolver", "AMGSolver",
           "make_solver"]

#: Choices of ``SolverOptions.linear_solver``.
LINEAR_SOLVERS: tuple[str, ...] = ("auto", "direct", "amg")


class LinearSolverError(RuntimeError):
    """A linear solve failed (singular matrix)."""


class LinearSolver(Protocol):
    """What the Newton loop needs of a prepared linear solver."""

    name: str
    krylov_iterations: list[int]
    fallbacks: int

    def solve(self, b: np.ndarray, tol: float = ..., x0: np.ndarray | None = ...
              ) -> np.ndarray: ...

    def record(self) -> dict: ...


def factor(A: sp.spmatrix) -> spla.SuperLU:
    """Sparse LU of ``A``. First SuperLU with a minimum-degree ordering of A^T + A and diagonal
    pivoting (about half the fill of COLAMD on these matrices); if that breaks down or is
    inaccurate on a test vector, COLAMD with partial pivoting. Raises
    :class:`LinearSolverError` if ``A`` is singular."""
    A = sp.csc_matrix(A)
    try:
        lu = spla.splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                       options={"SymmetricMode": True})
        x = np.ones(A.shape[0])
        b = A @ x
        y = lu.solve(b)
        if np.all(np.isfinite(y)) and np.linalg.norm(A @ y - b) <= 1e-8 * np.linalg.norm(b):
            return lu
    except RuntimeError:
        pass
    try:
        return spla.splu(A)
    except RuntimeError as err:
        raise LinearSolverError(f"sparse LU failed: {err}") from err


@dataclass
class LinearCounts:
    """What the linear solves of one nonlinear solve cost, counted as they happen.

    ``factorizations`` sparse LU factorizations (direct solves, LU fallbacks); ``amg_setups``
    AMG preconditioners built (one per AMG-solved matrix; the coupled matrix's holds two
    block hierarchies); ``krylov_solves`` Krylov (GMRES/CG) solves and ``krylov_iterations`` their
    iterations; ``direct_solves`` triangular solves with an LU."""

    factorizations: int = 0
    amg_setups: int = 0
    krylov_solves: int = 0
    krylov_iterations: int = 0
    direct_solves: int = 0

    def add(self, other: "LinearCounts") -> None:
        """Add ``other``'s counts to these."""
        for name in self.__dataclass_fields__:
            setattr(self, name, getattr(self, name) + getattr(other, name))

    def as_dict(self) -> dict:
        return {name: getattr(self, name) for name in self.__dataclass_fields__}


class _Stats:
    """Counters shared by the solvers: Krylov iterations per solve and direct fallbacks (per
    solver), and the running :class:`LinearCounts` of the whole nonlinear solve."""

    def __init__(self, counts: LinearCounts | None = None) -> None:
        self.krylov_iterations: list[int] = []
        self.fallbacks = 0
        self.counts = LinearCounts() if counts is None else counts

    def record(self) -> dict:
        return {"krylov_iterations": list(self.krylov_iterations), "fallbacks": self.fallbacks}


class DirectSolver(_Stats):
    """Sparse LU of one matrix; ``solve`` ignores ``tol`` and ``x0``."""

    name = "direct"

    def __init__(self, A: sp.spmatrix, counts: LinearCounts | None = None):
        super().__init__(counts)
        self._lu = factor(A)
        self.counts.factorizations += 1

    def solve(self, b: np.ndarray, tol: float = 1e-8,
              x0: np.ndarray | None = None) -> np.ndarray:
        self.counts.direct_solves += 1
        return self._lu.solve(b)


def _amg(A: sp.csr_matrix):
    """Ruge-Stuben hierarchy of ``A`` applied as one V-cycle (a fixed linear operator)."""
    import pyamg

    return pyamg.ruge_stuben_solver(sp.csr_matrix(A), max_coarse=300,
                                    coarse_solver="splu").aspreconditioner(cycle="V")


class AMGSolver(_Stats):
    """GMRES preconditioned by block lower-triangular AMG (see the module docstring).

    ``A`` is the coupled matrix with ``nu`` leading momentum unknowns; with ``nu = None`` it is
    a single block (a Picard sub-problem) preconditioned by one V-cycle, and ``spd=True``
    switches the Krylov method to conjugate gradients. ``restart`` (>= 1) and ``maxiter``
    (>= 1, all inner iterations counted) bound the Krylov method. If the AMG setup itself
    fails, the solver starts in its LU fallback (counted once).
    """

    name = "amg"

    def __init__(self, A: sp.spmatrix, nu: int | None = None, *, restart: int = 40,
                 maxiter: int = 200, spd: bool = False, counts: LinearCounts | None = None):
        super().__init__(counts)
        check_int("restart", restart, 1)
        check_int("maxiter", maxiter, 1)
        self.A = sp.csr_matrix(A)
        self.restart = restart
        self.maxiter = maxiter
        self.spd = spd
        self._direct = None
        self.M = None
        try:
            self.counts.amg_setups += 1
            self.M = self._preconditioner(nu)
        except (RuntimeError, ValueError, ArithmeticError, np.linalg.LinAlgError):
            self._fall_back()

    def _fall_back(self) -> None:
        """From now on solve with the LU of A (raises :class:`LinearSolverError` if singular)."""
        self.fallbacks += 1
        if self._direct is None:
            self._direct = factor(self.A)
            self.counts.factorizations += 1

    def _preconditioner(self, nu):
        n = self.A.shape[0]
        if nu is None:
            M = _amg(self.A)
        else:
            Pu = _amg(self.A[:nu, :nu])
            Ps = _amg(self.A[nu:, nu:])
            Jsu = self.A[nu:, :nu].tocsr()

            def apply(r):
                r = np.ravel(r)
                xu = Pu @ r[:nu]
                return np.concatenate([xu, Ps @ (r[nu:] - Jsu @ xu)])

            M = spla.LinearOperator((n, n), matvec=apply, dtype=float)
        return M

    def solve(self, b: np.ndarray, tol: float = 1e-8,
              x0: np.ndarray | None = None) -> np.ndarray:
        """Solve ``A x = b`` to ``|M (b - A x)| <= tol |M b|`` (GMRES and CG alike: the
        preconditioned residual); if that fails, and for every later solve of this matrix,
        with its LU."""
        from threadpoolctl import threadpool_limits

        if self._direct is not None:
            self.counts.direct_solves += 1
            return self._direct.solve(b)
        res: list = []
        # The Krylov loop makes many BLAS level-1 calls on vectors of 1e4-1e6 entries; a
        # multithreaded BLAS spends more time waking its threads than computing (measured: the
        # whole step is 2x slower on 2 cores), so the solve runs with one BLAS thread.
        with threadpool_limits(limits=1, user_api="blas"):
            x, info = self._krylov(b, tol, x0, res)
        self.krylov_iterations.append(max(len(res) - 1, 0))
        self.counts.krylov_solves += 1
        self.counts.krylov_iterations += self.krylov_iterations[-1]
        if info == 0 and np.all(np.isfinite(x)):
            return x
        self._fall_back()
        self.counts.direct_solves += 1
        return self._direct.solve(b)

    def _krylov(self, b, tol, x0, res):
        from pyamg.krylov import cg, gmres

        if self.spd:
            x, info = cg(self.A, b, x0=x0, tol=tol, criteria="MrMr", maxiter=self.maxiter,
                         M=self.M, residuals=res)
        else:
            restart = min(self.restart, self.maxiter)
            x, info = gmres(self.A, b, x0=x0, tol=tol, restart=restart,
                            maxiter=-(-self.maxiter // restart), M=self.M, residuals=res,
                            orthog="mgs")
        return x, info


def make_solver(choice: str, A: sp.spmatrix, nu: int | None = None, *, amg_threshold: int,
                restart: int = 40, maxiter: int = 200, spd: bool = False,
                counts: LinearCounts | None = None) -> LinearSolver:
    """The prepared solver for matrix ``A`` under ``SolverOptions.linear_solver = choice``
    (one of :data:`LINEAR_SOLVERS`); its work is added to ``counts`` if given."""
    check_choice("linear_solver", choice, LINEAR_SOLVERS)
    if choice == "auto":
        choice = "amg" if A.shape[0] > amg_threshold else "direct"
    if choice == "direct":
        return DirectSolver(A, counts)
    return AMGSolver(A, nu, restart=restart, maxiter=maxiter, spd=spd, counts=counts)
