"""The options of the nonlinear solve (:class:`SolverOptions`) and the warning of a solve
that did not converge (:class:`NonConvergenceWarning`).

What each option changes is in :class:`SolverOptions`; the algorithm they steer is described
in :mod:`granular_fluidity.solve.coupled` and :mod:`granular_fluidity.solve.sequenced`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import scipy.sparse as sp

from .._validate import check_bool, check_choice, check_instance, check_int, check_positive
from ..numerics.linear import (
    LINEAR_SOLVERS,
    AMGReuse,
    LinearCounts,
    LinearSolver,
    LinearSolverError,
    direct_backend,
    make_solver,
)
from ..numerics.newton import SolverError
from .strategy import Strategy

__all__ = ["MAX_COARSE_LEVELS", "NonConvergenceWarning", "SolverOptions"]

#: The most coarse levels of the nested iteration (``SolverOptions.coarse_levels``).
MAX_COARSE_LEVELS = 6


class NonConvergenceWarning(RuntimeWarning):
    """Warning issued when a solve returns with ``converged=False``."""


@dataclass(frozen=True)
class SolverOptions:
    """Options of the nonlinear solver: its convergence test, its limits and levels, the
    linear solver, and what a failure does. How the solve gets there is its ``strategy``.

    Parameters
    ----------
    step_tol : float
        Newton converges when the largest correction of omega (absolute) and of ln g is below
        this, together with ``rtol`` (default 1e-7).
    rtol : float
        Relative residual tolerance per block (default 1e-6), see the module docstring.
    max_iter : int
        Maximum number of coupled Newton iterations (default 100) of each stage: every
        continuation stage (``Strategy.ratio_caps``) and the exact problem get this many.
    coarse_levels : int
        Nested iteration (used by
        :func:`~granular_fluidity.solve.sequenced.solve_sequenced`): first solve on meshes 2^k times
        coarser, k = coarse_levels..1, each start interpolated from the previous (default 1).
        A coarse level whose mesh would have fewer than 4 elements across the smallest
        dimension is skipped; one that fails is ignored. Changes the start, not the answer.
    linear_solver : {"auto", "direct", "amg", "pardiso", "superlu"}
        How each Newton step's linear system is solved (see
        :mod:`granular_fluidity.numerics.linear`):
        ``"direct"`` sparse LU by SuperLU, whose results are the same bit for bit in every
        process (:data:`~granular_fluidity.numerics.direct.DEFAULT_BACKEND`); ``"pardiso"``,
        ``"superlu"`` sparse LU by that backend (PARDISO is faster, with the extra
        ``pardiso``) (:mod:`granular_fluidity.numerics.direct`; one that is not installed raises
        :class:`~granular_fluidity.InputError` naming the extra); ``"amg"`` GMRES
        preconditioned by block-triangular algebraic multigrid, falling back to LU if GMRES
        fails; ``"auto"`` (default) ``"direct"`` up to ``Strategy.amg_threshold`` unknowns, AMG
        above. Changes the cost, not the answer (the Newton test is the same).
    raise_on_failure : bool
        If True (default) a failed solve raises :class:`SolverError`; otherwise the result is
        returned with ``converged=False`` and a :class:`NonConvergenceWarning`.
    verbose : bool
        Print one line per Newton iteration.
    strategy : Strategy
        The solver's strategy (:class:`~granular_fluidity.solve.strategy.Strategy`): the
        continuation, the starts, the damping and the linear solves' settings, which change
        the path of a solve and not its answer. Its defaults are the measured best; set it to
        study the solver.
    """

    step_tol: float = 1e-7
    rtol: float = 1e-6
    max_iter: int = 100
    coarse_levels: int = 1
    linear_solver: str = "auto"
    raise_on_failure: bool = True
    verbose: bool = False
    strategy: Strategy = field(default_factory=Strategy)

    def __post_init__(self) -> None:
        check_positive("step_tol", self.step_tol)
        check_positive("rtol", self.rtol)
        check_int("max_iter", self.max_iter, 1)
        check_int("coarse_levels", self.coarse_levels, 0, MAX_COARSE_LEVELS)
        check_choice("linear_solver", self.linear_solver, LINEAR_SOLVERS)
        direct_backend(self.linear_solver)  # a named backend must be installed
        check_bool("raise_on_failure", self.raise_on_failure)
        check_bool("verbose", self.verbose)
        check_instance("strategy", self.strategy, Strategy)

    def with_strategy(self, **changes: Any) -> SolverOptions:
        """These options with the strategy's fields ``changes`` replaced."""
        return replace(self, strategy=replace(self.strategy, **changes))

    def linear(
        self,
        A: sp.spmatrix,
        nu: int | None = None,
        spd: bool = False,
        counts: LinearCounts | None = None,
        cache: AMGReuse | None = None,
        schur: sp.spmatrix | None = None,
    ) -> LinearSolver:
        """The prepared linear solver of ``A`` (``nu`` leading momentum unknowns, or a single
        block), as chosen by ``linear_solver``; its work is added to ``counts`` if given. An
        AMG solver reuses the coarsenings kept in ``cache`` (the nonlinear solve's
        :class:`~granular_fluidity.numerics.amg.AMGReuse`) if given and the strategy's
        ``amg_reuse`` is on, and preconditions the fluidity block with ``schur`` if given (an
        approximate Schur complement, :func:`~granular_fluidity.fem.forms.schur_fluidity_block`).
        A direct solver factorizes on the symbolic analyses kept in ``cache`` if given."""
        try:
            return make_solver(
                self.linear_solver,
                A,
                nu,
                amg_threshold=self.strategy.amg_threshold,
                maxiter=self.strategy.krylov_maxiter,
                spd=spd,
                counts=counts,
                cache=cache if self.strategy.amg_reuse else None,
                schur=schur,
                analyses=None if cache is None else cache.analyses,
            )
        except LinearSolverError as err:
            raise SolverError(str(err), []) from err
