"""Linear solvers for the Newton steps: sparse LU, or GMRES preconditioned by algebraic multigrid.

Every Newton step solves ``J dx = -R`` with the coupled Jacobian of the free unknowns, ordered
``x = [u_free, s]`` (``nu`` velocity unknowns, then the ln g unknowns)::

    J = [[J_uu, J_us],
         [J_su, J_ss]]

The same matrix then serves the damping trials (the simplified corrections of the monotonicity
test), so each solver is *prepared* once per matrix and *applied* to several right-hand sides.

``"direct"``, ``"superlu"``, ``"pardiso"``
    Sparse LU (:mod:`~granular_fluidity.numerics.direct`), exact to round-off: by the fastest
    installed backend (``"direct"``) or by the one named.
``"amg"``
    GMRES with a block lower-triangular AMG preconditioner, falling back to the direct solver
    where it does not converge (:mod:`~granular_fluidity.numerics.amg`).
``"auto"``
    ``"direct"`` for systems up to ``amg_threshold`` unknowns (by default the backend's
    :data:`~granular_fluidity.numerics.direct.AMG_THRESHOLD`), ``"amg"`` above.

A direct solver (PARDISO) reuses the symbolic analysis of an earlier matrix of its pattern
kept in the nonlinear solve's :class:`AMGReuse` (``analyses``), whatever ``amg_reuse``.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
import scipy.sparse as sp

from .._validate import check_choice
from .amg import AMGReuse, AMGSolver
from .counts import LinearCounts, SolverStats
from .direct import (
    AMG_THRESHOLD,
    DEFAULT_BACKEND,
    DIRECT_BACKENDS,
    Analyses,
    LinearSolverError,
    factor,
    factorize,
    require,
)

__all__ = [
    "LINEAR_SOLVERS",
    "LinearSolverError",
    "LinearCounts",
    "factor",
    "DirectSolver",
    "AMGSolver",
    "AMGReuse",
    "make_solver",
    "uses_amg",
    "direct_backend",
]

#: Choices of ``SolverOptions.linear_solver``: the direct backends by name, ``"direct"`` for
#: the default one (:data:`~.direct.DEFAULT_BACKEND`).
LINEAR_SOLVERS: tuple[str, ...] = ("auto", "direct", "amg", *DIRECT_BACKENDS)


class LinearSolver(Protocol):
    """What the Newton loop needs of a prepared linear solver."""

    name: str
    krylov_iterations: list[int]
    fallbacks: int

    def solve(self, b: np.ndarray, tol: float = ..., x0: np.ndarray | None = ...) -> np.ndarray: ...

    def record(self) -> dict: ...


class DirectSolver(SolverStats):
    """Sparse LU of one matrix by ``backend`` (one of
    :data:`~granular_fluidity.numerics.direct.DIRECT_BACKENDS`, installed), on an analysis
    kept in ``analyses`` where there is one; ``solve`` ignores ``tol`` and ``x0``. Raises
    :class:`LinearSolverError` if ``A`` is singular."""

    name = "direct"

    def __init__(
        self,
        A: sp.spmatrix,
        counts: LinearCounts | None = None,
        backend: str = "superlu",
        analyses: Analyses | None = None,
    ):
        super().__init__(counts)
        self.backend = backend
        self._lu = factorize(A, backend, analyses)
        self.counts.factorizations += 1

    def solve(self, b: np.ndarray, tol: float = 1e-8, x0: np.ndarray | None = None) -> np.ndarray:
        self.counts.direct_solves += 1
        # a kept analysis's factors taken by a later matrix are computed again, and counted
        before = self._lu.refactorizations
        x = self._lu.solve(b)
        self.counts.factorizations += self._lu.refactorizations - before
        return x


def uses_amg(choice: str, n: int, amg_threshold: int | None) -> bool:
    """Whether ``SolverOptions.linear_solver = choice`` (one of :data:`LINEAR_SOLVERS`) gives
    a system of ``n`` unknowns to the AMG solver (``"auto"``: above ``amg_threshold``, None
    for the default backend's :data:`~.direct.AMG_THRESHOLD`)."""
    check_choice("linear_solver", choice, LINEAR_SOLVERS)
    limit = AMG_THRESHOLD[DEFAULT_BACKEND] if amg_threshold is None else amg_threshold
    return choice == "amg" or (choice == "auto" and n > limit)


def direct_backend(choice: str) -> str:
    """The direct backend of ``SolverOptions.linear_solver = choice`` (one of
    :data:`LINEAR_SOLVERS`): the one it names, or for the others :data:`~.direct.
    DEFAULT_BACKEND`. Raises :class:`InputError` naming the extra to install if a named one is
    not installed."""
    check_choice("linear_solver", choice, LINEAR_SOLVERS)
    return require(choice) if choice in DIRECT_BACKENDS else DEFAULT_BACKEND


def make_solver(
    choice: str,
    A: sp.spmatrix,
    nu: int | None = None,
    *,
    amg_threshold: int | None,
    counts: LinearCounts | None = None,
    analyses: Analyses | None = None,
    **amg: Any,
) -> LinearSolver:
    """The prepared solver for matrix ``A`` under ``SolverOptions.linear_solver = choice``
    (one of :data:`LINEAR_SOLVERS`); its work is added to ``counts`` if given. A direct solver
    factorizes on the analyses kept in ``analyses`` if given (see :class:`DirectSolver`); an
    AMG solver takes ``nu`` and the keywords ``amg`` of :class:`AMGSolver` (``restart``,
    ``maxiter``, ``spd``, ``cache``, ``schur``), which a direct solver ignores."""
    if not uses_amg(choice, A.shape[0], amg_threshold):
        return DirectSolver(A, counts, direct_backend(choice), analyses)
    return AMGSolver(A, nu, counts=counts, **amg)
