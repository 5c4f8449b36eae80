"""Deuflhard's quasi-Newton iteration QNERR (:class:`QuasiNewton`), the steps through one
factorization that :func:`~granular_fluidity.numerics.newton.nmt_newton` takes once a full
Newton step contracts well, and the contraction bounds that start and end them."""

from __future__ import annotations

import numpy as np

from .linear import LinearSolver

__all__ = ["QN_ENTER", "QN_LEAVE", "QuasiNewton"]

#: Contraction ``theta`` of a full Newton step below which the iteration goes on with
#: quasi-Newton steps (``quasi_newton``): Deuflhard's switch from NLEQ-ERR to QNERR.
QN_ENTER = 0.25
#: Contraction ``Theta`` a quasi-Newton step must stay below to be kept (QNERR's bound 1/2,
#: under which the quasi-Newton iteration provably converges); a step that does not is
#: rejected, and Newton resumes from the point before it.
QN_LEAVE = 0.5


class QuasiNewton:
    """Deuflhard's QNERR: Broyden's "good" rank-one updates of the Jacobian J0 of the step that
    handed over, applied through J0's factorization, so that a step costs one residual and one
    back-substitution and no new matrix. With the steps ``dx_0 .. dx_j`` taken so far and
    ``v = -J0^-1 R(x_(j+1))``, the recursion ``v <- v + (dx_i . v / |dx_i|^2) dx_(i+1)``
    (i < j) gives ``-J_j^-1 R(x_(j+1))``, and the next step is ``v / (1 - alpha)`` with
    ``alpha = dx_j . v / |dx_j|^2``: the update satisfies the secant condition
    ``J_(j+1) dx_j = R(x_(j+1)) - R(x_j)`` (Deuflhard, *Newton Methods for Nonlinear
    Problems*, 2004, section 2.1.4). ``Theta = |v| / |dx_j|`` is the step's contraction; the
    iteration is error oriented and affine invariant like the monotonicity test."""

    def __init__(self, lin: LinearSolver, dx: np.ndarray | None = None) -> None:
        self.lin = lin
        self.steps: list[np.ndarray] = []
        self.sq: list[float] = []
        if dx is not None:  # the Newton step that handed over; none for a handed-over J0
            self.push(dx)

    def push(self, dx: np.ndarray) -> None:
        self.steps.append(dx)
        self.sq.append(float(dx @ dx))

    def correction(self, v: np.ndarray) -> tuple[np.ndarray, float]:
        """The next step from ``v = -J0^-1 R`` at the point the last step led to, and that
        step's contraction ``Theta`` (inf if it is not finite)."""
        for i in range(len(self.steps) - 1):
            v = v + (float(self.steps[i] @ v) / self.sq[i]) * self.steps[i + 1]
        sq = self.sq[-1]
        theta = float(np.sqrt(v @ v / sq)) if sq > 0 else 0.0
        alpha = float(self.steps[-1] @ v) / sq if sq > 0 else 0.0
        if not (theta < 1.0 and alpha < 1.0):  # |alpha| <= theta < 1 fails (or by rounding)
            return v, theta if 1.0 <= theta < np.inf else np.inf
        return v / (1.0 - alpha), theta
