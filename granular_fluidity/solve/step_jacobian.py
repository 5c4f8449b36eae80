"""The step matrix of a flow in time kept across its steps (:class:`KeptJacobian`): the
factorization of ``c M + J`` at one Newton iterate, which later steps and iterations reuse.

A time step is a damped Newton iteration on a
:class:`~granular_fluidity.solve.time_step.TimeStepProblem`. Between two consecutive steps
the Jacobian changes little, so the integrator hands the factorization that ended one
step's iteration to the next one (:class:`~granular_fluidity.numerics.newton.Handover`):
that iteration starts with the chord step ``-(c' M + J')^-1 R(x_0)`` through it, ``c'`` and
``J'`` those of the kept matrix, and goes on with Broyden's updates of that matrix
(Deuflhard's QNERR) while each step contracts below
:data:`~granular_fluidity.numerics.quasi_newton.QN_LEAVE`. A step that does not is rejected and
Newton resumes with a new Jacobian and factorization, which the iteration then keeps; an
iteration through a kept matrix that fails is run again from the predictor without it
(:class:`~granular_fluidity.solve.stepper.Stepper`), before the step counts as rejected. The
convergence test is the step's own (a correction of at most ``step_tol`` and the momentum
block's residual test, :mod:`~granular_fluidity.solve.time_step`), so the kept matrix changes
the path of a step, never what it accepts.
The step size changes ``c = a0 / h``; the kept matrix is used whatever its ``c``, as the
contraction test decides whether it is still good enough.

A checkpoint holds where the kept matrix was evaluated, the nodal ``(u, s)`` and ``c``
(:attr:`KeptJacobian.point`), and a resumed run factorizes it again there
(:func:`factorize_at`): the same matrix, bit for bit, so that the resumed run repeats the
uninterrupted run's operations.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..numerics.linear import AMGReuse, LinearCounts, LinearSolver
from .options import SolverOptions
from .system import System
from .time_step import MassMatrices, TimeStepProblem

__all__ = ["KeptJacobian", "factorize_at"]


@dataclass
class KeptJacobian:
    """A factorized step matrix ``c M + J(u, s)`` kept for later steps.

    Attributes
    ----------
    solver : LinearSolver
        Its factorization (a direct solver).
    u, s : ndarray
        The nodal velocity (normalized, Dirichlet values included) and ln g at which ``J``
        was evaluated.
    c : float
        The mass coefficient ``a0 / h``, 1/s.
    """

    solver: LinearSolver
    u: np.ndarray
    s: np.ndarray
    c: float

    @property
    def point(self) -> tuple[np.ndarray, np.ndarray, float]:
        """``(u, s, c)``: what :func:`factorize_at` rebuilds it from."""
        return self.u, self.s, self.c


def factorize_at(
    sysm: System,
    opt: SolverOptions,
    counts: LinearCounts,
    cache: AMGReuse,
    mass: MassMatrices,
    point: tuple[np.ndarray, np.ndarray, float],
) -> KeptJacobian:
    """The step matrix ``c M + J(u, s)`` at ``point = (u, s, c)`` (nodal u and s, c in 1/s),
    assembled and factorized as a step's Newton iteration does it (the same numbers)."""
    u, s, c = point
    prob = TimeStepProblem(sysm, u, opt, counts, cache, mass, 1.0, (1.0, 0.0, 0.0), [(u, s)])
    prob.c = c
    x = sysm.join(u, s)
    _, q = prob.evaluate(x)
    return KeptJacobian(prob.prepare(prob.jacobian(x, q)), u.copy(), s.copy(), c)
