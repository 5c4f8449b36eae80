"""The outcome of a nonlinear solve (:class:`NewtonResult`): the nodal solution, the records
of its Newton steps, its coarse levels and its linear-solver work."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..numerics.linear import LinearCounts

__all__ = ["NewtonResult", "OptimizeVocabulary"]


class OptimizeVocabulary:
    """``success`` and ``nit``, the names of ``scipy.optimize.OptimizeResult``, for a result
    that has ``converged`` and ``iterations`` (and ``message``)."""

    converged: bool
    iterations: int

    @property
    def success(self) -> bool:
        """Same as ``converged``."""
        return self.converged

    @property
    def nit(self) -> int:
        """Same as ``iterations``."""
        return self.iterations


@dataclass
class NewtonResult(OptimizeVocabulary):
    """Outcome of :func:`solve_coupled`.

    ``history`` has one record per Newton step, the continuation stages' first (each with its
    ``ratio_cap``; None for the exact problem); ``iterations`` counts them, less the closing
    check of a converged solve. ``continuation`` lists the capped stages (dicts with
    ``ratio_cap``, ``converged``, ``iterations``, ``message``), ``linear_counts`` the linear
    solves of the whole solve (Picard start and, after :func:`solve_sequenced`, coarse levels
    included). ``start_factorizations`` counts the factorizations of the start itself (the
    rigid-limit fluidity of a given flow, :func:`~granular_fluidity.solve.starts.rigid_limit_start`;
    in ``linear_counts`` too)."""

    u: np.ndarray
    s: np.ndarray
    converged: bool
    message: str
    iterations: int
    history: list = field(default_factory=list)
    picard_history: list = field(default_factory=list)
    wall_time: float = 0.0
    levels: list = field(default_factory=list)
    continuation: list = field(default_factory=list)
    linear_counts: LinearCounts = field(default_factory=LinearCounts)
    start_factorizations: int = 0

    @property
    def damped_steps(self) -> int:
        """Newton steps of this level (continuation stages included) whose damping factor
        was below 1."""
        return int(
            sum(1 for r in self.history if r.get("lambda") is not None and r["lambda"] < 1.0)
        )

    @property
    def quasi_newton_steps(self) -> int:
        """Steps of this level (continuation stages included) taken by the quasi-Newton
        iteration (``Strategy.quasi_newton``): counted in ``iterations``, but without a
        Jacobian or a factorization of their own. Like ``iterations``, it leaves out the
        closing record of a converged solve (a check, not a step), so that
        ``iterations - quasi_newton_steps`` counts the Newton steps."""
        n = sum(1 for r in self.history if r.get("quasi_newton"))
        if self.converged and self.history and self.history[-1].get("quasi_newton"):
            n -= 1
        return int(n)

    @property
    def factorizations(self) -> int:
        """Sparse LU factorizations of the whole solve: Picard start, continuation stages,
        Newton steps and, after :func:`solve_sequenced`, its coarse levels and any retry."""
        return self.linear_counts.factorizations

    @property
    def krylov_solves(self) -> int:
        """Krylov solves of the whole solve (as :attr:`factorizations`)."""
        return self.linear_counts.krylov_solves

    @property
    def krylov_iterations(self) -> int:
        """Krylov iterations of all the coupled Newton steps (0 with the direct solver)."""
        return int(sum(sum(r.get("krylov_iterations", ())) for r in self.history))

    @property
    def linear_fallbacks(self) -> int:
        """Coupled Newton steps' matrices on which a Krylov solve (or the AMG setup) failed and
        the LU was used instead (0 with the direct solver)."""
        return int(sum(r.get("fallbacks", 0) for r in self.history))

    @property
    def linear_solvers(self) -> list[str]:
        """The linear solvers the coupled Newton steps used, in order of first use."""
        return list(dict.fromkeys(r["linear_solver"] for r in self.history if "linear_solver" in r))
