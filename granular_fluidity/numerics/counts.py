"""What the linear solves of a nonlinear solve cost (:class:`LinearCounts`), and the counters
every linear solver keeps (:class:`SolverStats`)."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["LinearCounts", "SolverStats"]


@dataclass
class LinearCounts:
    """What the linear solves of one nonlinear solve cost, counted as they happen.

    ``factorizations`` sparse LU factorizations (direct solves, LU fallbacks); ``amg_setups``
    AMG preconditioners built: one per AMG-solved matrix (the coupled matrix's holds two block
    hierarchies), plus one per retry; ``amg_reuses`` of those, the ones built from a kept
    coarsening (Galerkin operators and smoothers only, see :class:`AMGReuse`), so that
    ``amg_setups - amg_reuses`` is the number of full Ruge-Stuben setups; ``amg_retries``
    reused preconditioners whose Krylov solve failed and which were replaced by a full setup
    for the same matrix (AMG-solved matrices = ``amg_setups - amg_retries``);
    ``krylov_solves`` Krylov (GMRES/CG) solves and ``krylov_iterations`` their iterations (a
    retried solve counts twice); ``krylov_rejections`` of those solves, the ones that met
    their preconditioned test but not the true-residual check (``VERIFY_FACTOR``), and were
    treated as failed; ``direct_solves`` triangular solves with an LU."""

    factorizations: int = 0
    amg_setups: int = 0
    amg_reuses: int = 0
    amg_retries: int = 0
    krylov_solves: int = 0
    krylov_iterations: int = 0
    krylov_rejections: int = 0
    direct_solves: int = 0

    def add(self, other: LinearCounts) -> None:
        """Add ``other``'s counts to these."""
        for name in self.__dataclass_fields__:
            setattr(self, name, getattr(self, name) + getattr(other, name))

    def as_dict(self) -> dict:
        return {name: getattr(self, name) for name in self.__dataclass_fields__}


class SolverStats:
    """Counters shared by the solvers: Krylov iterations per solve and direct fallbacks (per
    solver), and the running :class:`LinearCounts` of the whole nonlinear solve."""

    def __init__(self, counts: LinearCounts | None = None) -> None:
        self.krylov_iterations: list[int] = []
        self.fallbacks = 0
        self.counts = LinearCounts() if counts is None else counts

    def record(self) -> dict:
        return {"krylov_iterations": list(self.krylov_iterations), "fallbacks": self.fallbacks}
