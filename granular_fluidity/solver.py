"""Nonlinear solution of the coupled (u, s = ln g) problem.

The algorithm:

1. **Picard start** (``picard_sweeps`` sweeps), where the start is not given and the velocity
   is not eliminated (item 4): solve the momentum equation for u at fixed g (linear,
   symmetric positive definite), then the fluidity equation for s at fixed u (a damped Newton
   iteration on that block alone). A start that gives the velocity only (the band start)
   and the finest level of :func:`solve_sequenced` (``SolverOptions.fine_fluidity_sweep``)
   run the fluidity half alone, at the given velocity.
2. **Newton** on the coupled system with the exact Jacobian (:func:`forms.jacobian`), damped by
   Deuflhard's *natural monotonicity test*: a step ``x + lam dx`` is accepted when the
   simplified Newton correction ``dx_bar = -J(x)^-1 R(x + lam dx)``, computed with the same
   factorization, is shorter than ``dx`` (``|dx_bar| < (1 - lam/4) |dx|``). The test is affine
   invariant, so the ~1e10 difference in scale between the momentum and fluidity residuals does
   not matter. The damping factor is predicted from the previous step and corrected from the
   trial (Deuflhard, *Newton Methods for Nonlinear Problems*, 2004, NLEQ-ERR).

3. **Quasi-Newton steps** (``SolverOptions.quasi_newton``): once a full step contracts below
   1/4, with a direct solver, the next steps reuse its factorization through Broyden's rank-one
   updates (Deuflhard's QNERR), as long as each contracts below 1/2 (a step that does not is
   rejected and Newton resumes from the point before it).
4. **Nonlinear elimination** (``SolverOptions.eliminate_u``): on a level solved from the cold
   start, the iteration is Newton's method on the fluidity alone. The momentum equation is
   linear in u at fixed g; its solution ``u(s)`` is computed at the start and at every damping
   trial ``s + lam ds`` (one symmetric positive definite solve each; a trial whose linearized
   velocity already passes the momentum part of the residual test keeps it), so every iterate
   passes that part of the test and the monotonicity test compares the ln g components of the
   corrections. The correction itself is the coupled Newton correction (its ln g part is the
   reduced problem's Newton correction, the Schur complement step). This replaces the Picard
   sweeps there. Where a rigid region's stress ratio strays across mu_s, the trial velocity
   is the one its fluidity actually carries, not the linearized one. (No quasi-Newton steps
   there: every trial's velocity is recomputed.)

Convergence test (both must hold):

* **step**: ``max |dx| <= step_tol`` over all free unknowns. u is dimensionless and s is
  ``ln g``, so this is an absolute tolerance on omega and a relative one on g. After a full
  step (``lam = 1``, contraction ``theta < 1/2``) the simplified correction ``dx_bar`` that the
  monotonicity test has just computed stands in for ``dx`` (it differs from the next Newton
  correction by ``O(theta |dx_bar|)``), which saves the last Jacobian and factorization; the
  result is then ``x + dx_bar`` (such a record has ``simplified_correction: True``);
* **residual**: for each block b in (u, s), ``||R_b||_2 <= max(rtol * ||A_b||_2, F_b)`` where
  ``A_b`` is the same residual assembled from the absolute values of its integrands (the size
  of the terms the residual balances) and ``F_b = roundoff_ulps * eps * ||(|J| |x|)_b||_2``
  is the round-off floor: what the residual changes by, to first order, when every unknown
  (free and Dirichlet) is perturbed by ``roundoff_ulps`` units in its last place (``eps`` the
  machine epsilon, ``|J|`` the entrywise absolute Jacobian). Dirichlet rows excluded. The
  floor matters where a region rotating rigidly with a wall has a large viscosity ``P/g``:
  there the momentum residual of ``omega ~ 1`` cannot be evaluated more accurately than
  ``eps |K| |u|``, which can exceed ``rtol ||A_u||`` (two cells of the random family
  stagnated at 1.5e-6 and 1.6e-6 with steps of 1e-13, their residual 0.08 times that floor).
  On the cells of the paper the floor is far below ``rtol ||A_b||`` and has no effect. The
  floor costs a Jacobian assembly, so it is evaluated only where the step test passes and a
  plain relative residual ``||R_b|| / ||A_b||`` (the records' ``rel_residual``) exceeds
  ``rtol``; the record then also holds ``rel_residual_floored``,
  ``||R_b|| / max(||A_b||, F_b / rtol)``, at most ``rtol`` exactly when the test holds.

Continuation (pnas2013, ``SolverOptions.ratio_caps``): before the exact problem, each solve
runs the same damped Newton iteration, to ``stage_tol``, on the problem whose ratio g_loc/g is
saturated at each cap in turn (:mod:`granular_fluidity.rheology`); the exact problem then has
the test above, so the continuation changes the path, not the answer. With the direct solver,
each problem after a converged stage starts with quasi-Newton steps through that stage's last
factorization (``SolverOptions.stage_handover``; item 3), its first step a chord step.

Positivity of g is built in (g = exp(s)). Every iterate's residual is checked for NaN/inf.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np
import scipy.sparse as sp

from . import forms
from ._validate import check_bool, check_choice, check_int, check_positive, check_range
from .forms import Discretization
from .linear import (
    LINEAR_SOLVERS,
    AMGReuse,
    LinearCounts,
    LinearSolver,
    LinearSolverError,
    make_solver,
    uses_amg,
)
from .newton import Handover, SolverError, _solve, builds_jacobian
from .newton import nmt_newton as _nmt_newton
from .rheology import ratio_cap_change
from .starts import rigid_limit_start

__all__ = [
    "SolverOptions",
    "SolverError",
    "NonConvergenceWarning",
    "NewtonResult",
    "solve_coupled",
    "solve_sequenced",
]


#: The choices of ``SolverOptions.eliminate_u``.
ELIMINATE_U: tuple[str, ...] = ("cold", "always", "never")


class NonConvergenceWarning(RuntimeWarning):
    """Warning issued when a solve returns with ``converged=False``."""


@dataclass(frozen=True)
class SolverOptions:
    """Options of the nonlinear solver.

    Parameters
    ----------
    step_tol : float
        Newton converges when the largest correction of omega (absolute) and of ln g is below
        this, together with ``rtol`` (default 1e-7).
    rtol : float
        Relative residual tolerance per block (default 1e-6), see the module docstring.
    roundoff_ulps : float
        The residual test's round-off floor, in units in the last place of the unknowns
        (default 1.0; 0 turns it off): a block whose residual is within what perturbing every
        unknown by this many ulps would change passes the residual test, so that a solve whose
        residual is limited by floating point is not declared unconverged (see the module
        docstring). Changes no answer on the paper's cells (their floors lie below ``rtol``).
    max_iter : int
        Maximum number of coupled Newton iterations (default 100) of each stage: every
        continuation stage (``ratio_caps``) and the exact problem get this many.
    picard_sweeps : int
        Number of Picard sweeps before Newton (default 3) where the velocity is not
        eliminated (``eliminate_u``: by default a level solved from scratch eliminates it and
        runs none). In :func:`solve_sequenced` every coarse level runs them, from the
        interpolated coarser solution where there is one
        (measured: dropping them there raises those levels' Newton counts, 4 -> 9 and 3 -> 10);
        the finest level, started from a coarser solution, runs none with a momentum solve:
        only the fluidity solve of ``fine_fluidity_sweep``.
    coarse_levels : int
        Nested iteration (used by :func:`solve_sequenced`): first solve on meshes 2^k times
        coarser, k = coarse_levels..1, each start interpolated from the previous (default 1).
        A coarse level whose mesh would have fewer than 4 elements across the smallest
        dimension is skipped; one that fails is ignored. Changes the start, not the answer.
    lambda_min : float
        Smallest damping factor before the solve is declared failed (default 1e-6).
    max_step : float
        Largest change of any unknown (omega, or ln g) in the first damping trial of a step
        (default 2): caps the predicted damping factor before the monotonicity test. A growth
        trial after an accepted one (the monotonicity test predicting a factor four times
        larger) is not capped, so an accepted step can change an unknown by more. Changes the
        path, not the answer.
    linear_solver : {"auto", "direct", "amg"}
        How each Newton step's linear system is solved (see :mod:`granular_fluidity.linear`):
        ``"direct"`` sparse LU; ``"amg"`` GMRES preconditioned by block-triangular algebraic
        multigrid, falling back to LU if GMRES fails; ``"auto"`` (default) LU up to
        ``amg_threshold`` unknowns, AMG above. Changes the cost, not the answer (the Newton
        test is the same).
    amg_threshold : int
        Size (unknowns) above which ``"auto"`` uses AMG (default 40 000). On the split-bottom
        cell (benchmarks/results/scaling.json) a Newton step costs the same with both at 1.8e4
        unknowns and half as much with AMG at 7.3e4; LU is kept below the switch because it is
        the more robust far from the solution and on small coarse levels.
    krylov_tol : float
        Largest relative tolerance of the Krylov solves (default 1e-2), on the preconditioned
        residual. The tolerance of step k is the Eisenstat-Walker-type forcing term
        ``0.9 theta_{k-1}^2`` clipped to [1e-10, krylov_tol], ``theta`` the contraction
        ``|dx_bar|/|dx|`` of the previous step: loose far from the solution, tight near it.
        After a full step it is at least ``0.1 tol / max|dx_bar|``, ``tol`` the step tolerance
        of the problem being solved (``step_tol``; ``stage_tol`` in a capped stage, 1e-3 in a
        Picard sweep): the correction that ``dx_bar`` predicts needs no more accuracy for its
        error to stay below about a tenth of that tolerance. The simplified corrections of
        full steps are solved to ``min(krylov_tol, 0.1)``. Unused by ``"direct"``.
    krylov_maxiter : int
        Most Krylov iterations per linear solve before falling back to LU (default 200).
    amg_reuse : bool
        Reuse the AMG coarsening across the Newton matrices of one nonlinear solve (default
        True; see :mod:`granular_fluidity.linear`, "Reuse of the coarsening"): a matrix of the
        same pattern as an earlier one gets its hierarchies from the kept prolongations (new
        Galerkin operators and smoothers only), and a full setup again when the reused one
        needs too many Krylov iterations or fails. Counted in ``LinearCounts.amg_reuses``.
        Changes the cost, not the answer (the Krylov and Newton tests are the same). Unused
        by ``"direct"``.
    eliminate_u : {"cold", "always", "never"}
        Nonlinear elimination of the velocity (default ``"cold"``). The momentum equation is
        linear in u at fixed g, so Newton's method can be run on the fluidity alone with
        ``u = u(s)`` the momentum solution at each iterate: every damping trial's velocity is
        recomputed by one symmetric positive definite solve at the trial's fluidity, and the
        monotonicity test measures the ln g components (see the module docstring).
        ``"cold"`` does so on a level solved from the package's own start (no coarser
        solution, band or warm start given; the warm start was not measured), where it
        replaces the Picard sweeps;
        ``"always"`` on every level and stage (after the Picard sweeps where there are any);
        ``"never"`` not at all. Measured (pnas2013, one level at h = d from the cold start,
        Newton steps, Picard sweeps against elimination): the deep cells R_s = 95 mm,
        H = 48 / 78 mm and R_s = 65 mm, H = 52 mm 35 / 57 / 61 against 38 / 26 / 23; the
        d = 0.35 mm, H = 35 mm shallow cell at 0.5 d 40 against 25. On the finest level,
        started from the interpolated coarse solution, it does not pay (the deep cell at
        0.25 d: 21 against 23 fine steps, 29.7 against 33.9 s), nor on the default cell's
        band-start level (9 steps and 30 LU against 8 and 36), hence ``"cold"``. Changes the
        path, not the answer.
    quasi_newton : bool
        Quasi-Newton steps through the last factorization (default True;
        :func:`~granular_fluidity.newton.nmt_newton`): after a full Newton step whose
        contraction theta is below 1/4, with the direct solver and without ``eliminate_u``
        on that level, the iteration goes on with Broyden's "good" update of that Jacobian
        (Deuflhard's QNERR), one residual and one back-substitution a step, while each step
        contracts below 1/2 (a step that does not is rejected, and Newton resumes from the
        point before it). Measured on the default cell (d = 1.2 mm, H = 20 mm, 0.25 d): 22 LU
        factorizations and 0.79-0.84 s against 30 and 1.08-1.17 s without it (commit 5a50c81,
        2026-12-19; 12 LU with the package defaults). The steps count in
        ``iterations`` (``NewtonResult.quasi_newton_steps`` says how many); ``max_iter``
        bounds the Newton steps, and the quasi-Newton steps come on top, at most as many
        again. Changes the path, not the answer (the test is the same).
    fine_fluidity_sweep : bool
        On the finest level of :func:`solve_sequenced`, started from the interpolated coarser
        solution: first solve the fluidity equation alone at the interpolated velocity (one
        Picard sweep without a momentum solve, from the interpolated ln g), then Newton
        (default True). Without it the coupled iteration's first steps on the finest, most
        expensive mesh are damped (d = 0.35 mm, H = 35 mm: four at lambda ~ 0.1); the
        fluidity solve at fixed velocity takes a few iterations on an N x N block, and fewer
        coupled steps follow. Measured (finest-level
        steps and cell time, 0.25 d, without -> with, ``bench_robustness.py``): d = 0.35 mm,
        H = 35 mm 11 -> 8 (plus 3 fluidity iterations), 87.3 -> 52.2 s together with the
        rigid-limit start; the deep cell R_s = 95 mm, H = 48 mm 21 -> 15, 32.5 -> 26.7 s; the
        14 deep pnas2013 cells' (upper) median 10 -> 8. If that solve fails, the level is
        solved again from scratch, as when its Newton iteration fails. Changes the path, not
        the answer.
    stage_handover : bool
        Start the exact problem from the last factorization of the capped stage before it
        (default True; :class:`~granular_fluidity.newton.Handover`): with ``quasi_newton`` and
        the direct solver, the exact problem's first step is a chord step through the capped
        stage's last Jacobian, followed by quasi-Newton steps through it while each contracts
        below 1/2; a step that does not hands back to Newton at the point before it. Only a
        stage whose cap no longer acts hands over: one where the cap changes g_loc/g by at
        most ``HANDOVER_CAP_CHANGE`` (10%) at every quadrature point of its solution
        (:func:`~granular_fluidity.rheology.ratio_cap_change`). Where the cap still hides
        stray points (g_loc/g up to 1e3-1e4 on two axis cells of the random family), the
        capped Jacobian does not see them, and a chord step that contracted led the exact
        problem into a crawl (40 fine-level steps against 15); there the exact problem starts
        with Newton. On the default cell the largest change is 7%, and the chord step
        contracts by 0.06-0.07.
        Measured on the default cell (d = 1.2 mm, H = 20 mm, 0.25 d, both levels direct):
        12 LU factorizations against 14, the exact stages in quasi-Newton steps only, and
        0.72-0.78 s against 0.89-1.00 s (2 x 3 runs, alternating); the 50 shallow paper cells
        (``bench_robustness.py``, 2 workers) 156.7 s against 179.2 s, the random family 37.2
        against 43.6 s, the same day. Levels solved with AMG, or with ``eliminate_u``, are
        unchanged. Changes the path, not the answer.
    band_start : bool
        Start a shallow split-bottom cell's coarsest level from the shear band the experiments
        describe (default True; :func:`~granular_fluidity.starts.band_start`: the erf surface
        flow with R_c from the 5/2 law and W ~ d (H/d)^(2/3), carried down to the split; the
        solver computes its fluidity, then runs Newton), instead of the Picard sweeps; if that
        solve fails the level is solved again from Picard. Used by ``solve_cell`` and
        ``solve_split_bottom`` when no warm start is given; cells that are not shallow
        split-bottom cells (H > R_s / 2, or a band centre R_c at the inner wall) start from Picard.
        Changes the path, not the answer.
    ratio_caps : tuple of float
        Continuation of the pnas2013 form (default ``(100.0,)``): on each level Newton first
        solves the problems whose ratio g_loc/g is saturated at each of these caps, in order,
        each from the previous one's answer, then the exact problem (see
        :mod:`granular_fluidity.rheology`, "The ratio cap"). Far from the solution a point of
        a rigid region that strays above mu_s has g_loc/g of 1e10 or more, and the exact
        problem's damped Newton crawls there (the deep cell R_s = 95 mm, H = 48 mm took 136
        steps at h = d, and 159 more on h = d/2 from that start; 35 and 20 with the cap
        100). Changes the path, not the answer: the last stage is the exact problem with the
        same test. Applied from the Picard start and from an interpolated coarser solution
        alike, but not from a start whose exact relative residuals already meet
        ``stage_tol`` and where the first cap changes g_loc/g by at most 10% at every
        quadrature point (a restart, a close warm start); no effect on dynamic2014. ``()``
        turns it off. The Picard sweeps of a level with caps solve their fluidity problems
        with the first cap. Each cap must exceed 1 and the previous one. The records
        of the capped stages come first in ``history`` (with their ``ratio_cap``), and
        ``NewtonResult.continuation`` lists the stages.
    stage_tol : float
        Step and relative-residual tolerance of the capped stages (default 1e-2): they only
        give the exact stage its start, so they stop early. Changes the path, not the answer.
    raise_on_failure : bool
        If True (default) a failed solve raises :class:`SolverError`; otherwise the result is
        returned with ``converged=False`` and a :class:`NonConvergenceWarning`.
    verbose : bool
        Print one line per Newton iteration.
    """

    step_tol: float = 1e-7
    rtol: float = 1e-6
    roundoff_ulps: float = 1.0
    max_iter: int = 100
    picard_sweeps: int = 3
    coarse_levels: int = 1
    lambda_min: float = 1e-6
    max_step: float = 2.0
    linear_solver: str = "auto"
    amg_threshold: int = 40_000
    krylov_tol: float = 1e-2
    krylov_maxiter: int = 200
    amg_reuse: bool = True
    band_start: bool = True
    eliminate_u: str = "cold"
    quasi_newton: bool = True
    fine_fluidity_sweep: bool = True
    stage_handover: bool = True
    ratio_caps: tuple = (100.0,)
    stage_tol: float = 1e-2
    raise_on_failure: bool = True
    verbose: bool = False

    def __post_init__(self) -> None:
        check_positive("step_tol", self.step_tol)
        check_positive("rtol", self.rtol)
        check_range("roundoff_ulps", self.roundoff_ulps, 0.0, None)
        check_int("max_iter", self.max_iter, 1)
        check_int("picard_sweeps", self.picard_sweeps, 0)
        check_int("coarse_levels", self.coarse_levels, 0, 6)
        check_range("lambda_min", self.lambda_min, 0.0, 1.0, lo_open=True)
        check_bool("raise_on_failure", self.raise_on_failure)
        check_bool("verbose", self.verbose)
        check_positive("max_step", self.max_step)
        check_choice("linear_solver", self.linear_solver, LINEAR_SOLVERS)
        check_int("amg_threshold", self.amg_threshold, 0)
        check_range("krylov_tol", self.krylov_tol, 0.0, 0.5, lo_open=True)
        check_int("krylov_maxiter", self.krylov_maxiter, 1)
        check_bool("amg_reuse", self.amg_reuse)
        check_bool("band_start", self.band_start)
        check_choice("eliminate_u", self.eliminate_u, ELIMINATE_U)
        check_bool("quasi_newton", self.quasi_newton)
        check_bool("fine_fluidity_sweep", self.fine_fluidity_sweep)
        check_bool("stage_handover", self.stage_handover)
        try:
            caps = tuple(self.ratio_caps)
        except TypeError:
            raise TypeError(
                f"ratio_caps must be a tuple of numbers > 0, got {self.ratio_caps!r}"
            ) from None
        for k, cap in enumerate(caps):
            # K > 1: below, the capped source has no root above mu_s (rho_K < K <= 1)
            low = caps[k - 1] if k else 1.0
            check_range(f"ratio_caps[{k}]", cap, low, None, lo_open=True)
        check_range("stage_tol", self.stage_tol, 0.0, 1.0, lo_open=True)
        object.__setattr__(self, "ratio_caps", tuple(float(c) for c in caps))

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
        :class:`~granular_fluidity.linear.AMGReuse`) if given and ``amg_reuse`` is on, and
        preconditions the fluidity block with ``schur`` if given (an approximate Schur
        complement, :func:`~granular_fluidity.forms.schur_fluidity_block`)."""
        try:
            return make_solver(
                self.linear_solver,
                A,
                nu,
                amg_threshold=self.amg_threshold,
                maxiter=self.krylov_maxiter,
                spd=spd,
                counts=counts,
                cache=cache if self.amg_reuse else None,
                schur=schur,
            )
        except LinearSolverError as err:
            raise SolverError(str(err), []) from err


@dataclass
class NewtonResult:
    """Outcome of :func:`solve_coupled`.

    ``history`` has one record per Newton step, the continuation stages' first (each with its
    ``ratio_cap``; None for the exact problem); ``iterations`` counts them, less the closing
    check of a converged solve. ``continuation`` lists the capped stages (dicts with
    ``ratio_cap``, ``converged``, ``iterations``, ``message``), ``linear_counts`` the linear
    solves of the whole solve (Picard start and, after :func:`solve_sequenced`, coarse levels
    included). ``start_factorizations`` counts the factorizations of the start itself (the
    rigid-limit fluidity of a given flow, :func:`~granular_fluidity.starts.rigid_limit_start`;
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
        iteration (``SolverOptions.quasi_newton``): counted in ``iterations``, but without a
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


#: A coupled Jacobian with the Schur block its AMG preconditioner takes (None for LU).
_WithSchur = tuple[sp.csr_matrix, sp.csr_matrix | None]


class _System:
    """Bookkeeping of free unknowns: x = [u_free, s] (u Dirichlet values are fixed)."""

    def __init__(self, disc: Discretization):
        self.disc = disc
        N = disc.N
        self.N = N
        mask = np.ones(N, dtype=bool)
        mask[disc.dirichlet] = False
        self.ufree = np.flatnonzero(mask)
        self.nu = self.ufree.size
        self.idx = np.concatenate([self.ufree, N + np.arange(N)])

    def split(self, u_base: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        u = u_base.copy()
        u[self.ufree] = x[: self.nu]
        return u, x[self.nu :]

    def join(self, u: np.ndarray, s: np.ndarray) -> np.ndarray:
        return np.concatenate([u[self.ufree], s])

    def describe(self, dx: np.ndarray) -> str:
        """Where a correction ``dx = [du_free, ds]`` is largest, for a user: the unknown, the
        node's coordinates (the cell's first coordinate, r or x, then z; mm) and the box of
        the nodes whose correction exceeds a tenth of the largest."""
        a = np.abs(dx)
        i = int(np.argmax(a))
        nodes = np.where(
            np.arange(a.size) < self.nu,
            self.ufree[np.minimum(np.arange(a.size), self.nu - 1)],
            np.arange(a.size) - self.nu,
        )
        X = self.disc.basis.doflocs * 1e3
        what = "omega" if i < self.nu else "ln g"
        box = X[:, nodes[a >= 0.1 * a[i]]]
        lo, hi = box.min(axis=1), box.max(axis=1)
        return (
            f"the largest correction, {a[i]:.3g} in {what}, is at ({X[0, nodes[i]]:.4g}, "
            f"{X[1, nodes[i]]:.4g}) mm, and the corrections above a tenth of it lie in "
            f"[{lo[0]:.4g}, {hi[0]:.4g}] x [{lo[1]:.4g}, {hi[1]:.4g}] mm"
        )

    def residual(
        self, u: np.ndarray, s: np.ndarray, q: forms.QuadState | None = None
    ) -> np.ndarray:
        Ru, Rs = forms.residual(self.disc, u, s, q)
        return np.concatenate([Ru[self.ufree], Rs])

    def jacobian(
        self, u: np.ndarray, s: np.ndarray, q: forms.QuadState | None = None
    ) -> sp.csr_matrix:
        q = forms.quad_state(self.disc, u, s) if q is None else q
        return forms.coupled_jacobian(self.disc, q, self.ufree)

    def rel_residuals(
        self,
        u: np.ndarray,
        s: np.ndarray,
        R: np.ndarray,
        q: forms.QuadState | None = None,
        rtol: float = 1.0,
        ulps: float = 0.0,
    ) -> tuple[float, float]:
        """Per block, ``||R_b|| / max(||A_b||, F_b / rtol)`` with ``F_b`` the round-off floor
        of ``ulps`` units in the last place (see the module docstring); ``ulps = 0``: the
        plain relative residuals ``||R_b|| / ||A_b||``."""
        disc = self.disc
        q = forms.quad_state(disc, u, s) if q is None else q
        Au, As = forms.residual_scale(disc, u, s, q)
        scales = [np.linalg.norm(Au[self.ufree]), np.linalg.norm(As)]
        if ulps > 0.0:
            Juu, Jus, Jsu, Jss = forms.jacobian(disc, u, s, q)
            au, as_ = np.abs(u), np.abs(s)
            Fu = (abs(Juu) @ au + abs(Jus) @ as_)[self.ufree]
            Fs = abs(Jsu) @ au + abs(Jss) @ as_
            eps = ulps * np.finfo(float).eps
            floors = [eps * np.linalg.norm(Fu), eps * np.linalg.norm(Fs)]
            scales = [max(a, f / rtol) for a, f in zip(scales, floors)]
        Ru, Rs = R[: self.nu], R[self.nu :]
        tiny = np.finfo(float).tiny
        return (
            float(np.linalg.norm(Ru) / max(scales[0], tiny)),
            float(np.linalg.norm(Rs) / max(scales[1], tiny)),
        )


def _solve_u(
    sysm: _System,
    u: np.ndarray,
    s: np.ndarray,
    opt: SolverOptions,
    counts: LinearCounts | None = None,
    cache: AMGReuse | None = None,
    skip_below: float = 0.0,
) -> np.ndarray:
    """Momentum at fixed g: one linear solve (the equation is linear in u). With
    ``skip_below > 0``, u is returned as it is if its relative momentum residual
    ``||R_u|| / ||A_u||`` (free rows, see the module docstring) is already at most that."""
    disc = sysm.disc
    q = forms.quad_state(disc, u, s)
    Ru = forms.residual(disc, u, s, q)[0]
    f = sysm.ufree
    if skip_below > 0.0:
        Au = forms.residual_scale(disc, u, s, q)[0]
        if np.linalg.norm(Ru[f]) <= skip_below * np.linalg.norm(Au[f]):
            return u
    Juu = forms.jacobian(disc, u, s, q, blocks="uu")[0]
    K = Juu[f][:, f]
    du = _solve(
        opt.linear(K, spd=True, counts=counts, cache=cache),
        -Ru[f],
        1e-10,
        None,
        "momentum solve at fixed g",
        [],
        None,
    )
    out = u.copy()
    out[f] += du
    return out


def initial_guess(disc: Discretization) -> tuple[np.ndarray, np.ndarray]:
    """Start: u solved with a uniform fluidity, then ln g from a constant typical value
    ``g0 = max(speed) / (2 mu_s L)``, L the domain extent: a fluidity whose stress ratio is
    well above mu_s (mu = mu_s exactly is a spurious root of the pnas2013 form in uniform
    shear)."""
    N = disc.N
    u = np.zeros(N)
    u[disc.dirichlet] = disc.u_D
    X = disc.basis.doflocs
    L = float(np.max(X.max(axis=1) - X.min(axis=1)))
    g0 = float(np.max(disc.speed)) / (2.0 * disc.material.mu_s * L)
    s = np.full(N, np.log(g0))
    return u, s


def solve_coupled(
    disc: Discretization,
    options: SolverOptions | None = None,
    x0: tuple[np.ndarray, np.ndarray | None] | None = None,
    *,
    keep_u: bool = False,
) -> NewtonResult:
    """Solve the coupled problem; see the module docstring for the algorithm and the test.

    ``x0 = (u, s)`` is a start (nodal arrays); ``s`` may be None, for the fluidity of
    :func:`~granular_fluidity.starts.rigid_limit_start` at u (the cold start's uniform
    fluidity where u has no shear).
    With ``keep_u`` the Picard sweeps keep ``x0``'s velocity: they solve only the fluidity
    equation at that u (no momentum solves), so that a start that prescribes the flow (a
    band profile, :func:`~granular_fluidity.starts.band_start`) gets its fluidity from it.

    Runs with one BLAS thread: the solve makes many BLAS calls on vectors and thin matrices
    (norms, Krylov updates, SuperLU's level-2 kernels), for which a multithreaded BLAS spends
    more time waking its threads than computing (the AMG path was 2x slower on 2 cores). The
    limit is process-wide while the solve runs (threadpoolctl): other threads of the program
    get one BLAS thread meanwhile.
    """
    from threadpoolctl import threadpool_limits

    counts = LinearCounts()
    with threadpool_limits(limits=1, user_api="blas"):
        try:
            try:
                return _solve_coupled(disc, options, x0, counts, keep_u)
            except (ArithmeticError, ValueError, np.linalg.LinAlgError) as err:
                # a numerical failure below the solver (say a non-finite value reaching a
                # factorization or an AMG setup): a failed solve like any other. The inputs
                # were validated when the discretization was built.
                raise SolverError(
                    f"numerical failure in the solve: {type(err).__name__}: {err}", []
                ) from err
        except SolverError as err:  # what the failed solve cost, for the caller's totals
            err.linear_counts = counts
            raise


def _solve_coupled(
    disc: Discretization,
    options: SolverOptions | None,
    x0: tuple[np.ndarray, np.ndarray | None] | None,
    counts: LinearCounts,
    keep_u: bool = False,
) -> NewtonResult:
    opt = options or SolverOptions()
    t_start = time.perf_counter()
    sysm = _System(disc)
    amg_cache = AMGReuse()  # the AMG coarsenings of this solve's matrices (amg_reuse)
    start_factorizations = 0
    if x0 is None:
        u, s = initial_guess(disc)
    else:
        u = x0[0].copy()
        u[disc.dirichlet] = disc.u_D
        s0 = rigid_limit_start(disc, u, counts) if x0[1] is None else x0[1]
        start_factorizations = counts.factorizations
        s = initial_guess(disc)[1] if s0 is None else s0.copy()
    picard_hist: list = []
    # continuation in the ratio cap (pnas2013), from any start: an interpolated coarser
    # solution has the same strays above mu_s in rigid regions as a Picard start
    caps = tuple(opt.ratio_caps) if disc.form == "pnas2013" else ()
    q0 = forms.quad_state(disc, u, s) if caps and x0 is not None else None
    if (
        q0 is not None
        and _meets(sysm, u, s, opt.stage_tol, q0)
        and _cap_inactive(disc, u, s, caps[0], q0)
    ):
        # a start that already meets the capped stages' tolerance on the exact problem (a
        # restart, a warm start from a neighbouring cell) goes straight to the exact problem,
        # unless the cap would still change g_loc/g somewhere: meeting the tolerance does not
        # make a start safe (measured on the d = 0.35 mm, H = 35 mm cell, whose cap acts at
        # the finest level's start: a start made to meet it took the exact problem 36 steps)
        caps = ()
    q0 = None  # large (a quadrature state): not kept through the solve
    cap0 = caps[0] if caps else None
    # nonlinear elimination of the velocity: from a cold start it replaces the Picard sweeps
    eliminate = opt.eliminate_u == "always" or (
        opt.eliminate_u == "cold" and x0 is None and not keep_u
    )
    sweeps = 0 if eliminate and x0 is None else opt.picard_sweeps

    def eval_s(uf: np.ndarray) -> Callable[[np.ndarray], tuple[np.ndarray, forms.QuadState]]:
        def evaluate(sv: np.ndarray) -> tuple[np.ndarray, forms.QuadState]:
            q = forms.quad_state(disc, uf, sv, ratio_cap=cap0)
            return forms.residual(disc, uf, sv, q)[1], q

        return evaluate

    def jac_s(uf: np.ndarray) -> Callable[[np.ndarray, forms.QuadState], sp.csr_matrix]:
        return lambda sv, q: forms.jacobian(disc, uf, sv, q, blocks="ss")[3]

    for sweep in range(sweeps):
        if not keep_u:
            u = _solve_u(sysm, u, s, opt, counts)
        try:
            s_new, ok, msg, h = _nmt_newton(
                eval_s(u),
                jac_s(u),
                s,
                step_tol=1e-3,
                rtol=np.inf,
                max_iter=30,
                lambda_min=opt.lambda_min,
                check_residual=lambda x, R, q: (0.0,),
                verbose=False,
                label=f"picard {sweep}",
                max_step=opt.max_step,
                prepare=lambda J: opt.linear(J, counts=counts, cache=amg_cache),
                eta_max=opt.krylov_tol,
                quasi_newton=opt.quasi_newton,
            )
        except SolverError as err:  # keep the last finite iterate of the sweep
            s_new, ok, msg, h = err.x, False, str(err), err.history
        picard_hist.append(
            {
                "sweep": sweep,
                "fluidity_iterations": len(h),
                "message": msg,
                "factorizations": sum(1 for r in h if builds_jacobian(r)),
                # the sweep's momentum solve, and the closing one after the last sweep
                "momentum_solves": (0 if keep_u else 1)
                + (1 if sweep == sweeps - 1 and not keep_u else 0),
            }
        )
        s = s_new
        if keep_u and not ok:
            # a prescribed flow whose fluidity cannot be found is a start not worth a Newton
            # iteration (seen: a band start that then crawled at lambda ~ 1e-3 for 200
            # steps): give it up, so that the caller solves the level from Picard instead
            raise SolverError(
                f"the fluidity of the given velocity did not converge ({msg})", picard_hist, None
            )
    if sweeps and not keep_u:
        u = _solve_u(sysm, u, s, opt, counts)
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(s))):
        # there is no finite iterate to return, whatever raise_on_failure says
        raise SolverError("the Picard start produced non-finite values", picard_hist, None)

    u_base = u.copy()

    # the last factorization of a converged capped stage starts the next problem's iteration
    handover = Handover() if opt.stage_handover else None

    def newton(x: np.ndarray, cap: float | None, label: str) -> tuple[np.ndarray, bool, str, list]:
        def evaluate(x: np.ndarray) -> tuple[np.ndarray, forms.QuadState]:
            uu, ss = sysm.split(u_base, x)
            q = forms.quad_state(disc, uu, ss, ratio_cap=cap)
            return sysm.residual(uu, ss, q), q

        def jacobian(x: np.ndarray, q: forms.QuadState) -> _WithSchur:
            # the matrix, and the approximate Schur complement if an AMG solver will take it
            J = sysm.jacobian(*sysm.split(u_base, x), q)
            amg = uses_amg(opt.linear_solver, J.shape[0], opt.amg_threshold)
            return J, forms.schur_fluidity_block(disc, q) if amg else None

        def prepare(JS: _WithSchur) -> LinearSolver:
            return opt.linear(JS[0], sysm.nu, counts=counts, cache=amg_cache, schur=JS[1])

        tol = opt.stage_tol if cap is not None else 0.0
        rtol = max(opt.rtol, tol)

        def check(x: np.ndarray, R: np.ndarray, q: forms.QuadState) -> tuple[float, float]:
            return sysm.rel_residuals(*sysm.split(u_base, x), R, q)

        def floored(x: np.ndarray, R: np.ndarray, q: forms.QuadState) -> tuple[float, float]:
            return sysm.rel_residuals(*sysm.split(u_base, x), R, q, rtol, opt.roundoff_ulps)

        project = monitor = None
        if eliminate:

            def project(x: np.ndarray) -> np.ndarray:
                uu, ss = sysm.split(u_base, x)
                # a trial whose velocity already passes the exact test's momentum residual
                # keeps it (near the solution the full steps' trials do): a new solve there
                # would only add its round-off to the converging iteration
                u_t = _solve_u(sysm, uu, ss, opt, counts, amg_cache, skip_below=opt.rtol)
                return x if u_t is uu else sysm.join(u_t, ss)

            monitor = slice(sysm.nu, None)

        hist: list = []
        try:
            x, ok, msg, hist = _nmt_newton(
                evaluate,
                jacobian,
                x,
                step_tol=max(opt.step_tol, tol),
                rtol=rtol,
                max_iter=opt.max_iter,
                lambda_min=opt.lambda_min,
                check_residual=check,
                verbose=opt.verbose,
                label=label,
                max_step=opt.max_step,
                prepare=prepare,
                eta_max=opt.krylov_tol,
                floor_residual=floored if opt.roundoff_ulps > 0 else None,
                project=project,
                monitor=monitor,
                quasi_newton=opt.quasi_newton,
                handover=handover,
                describe=sysm.describe,
            )
        except SolverError as err:
            hist = err.history
            raise
        finally:  # every record says which problem it belongs to, failed stages' too
            for rec in hist:
                rec["ratio_cap"] = cap
        return x, ok, msg, hist

    x = sysm.join(u, s)
    done: list = []  # the records of the capped stages
    stages: list = []
    for cap in caps:
        x_k: np.ndarray | None
        try:
            x_k, ok_k, msg_k, hist_k = newton(x, cap, f"newton cap {cap:g}")
        except SolverError as err:  # a failed stage is only a worse start (flat x here)
            x_k = err.x if isinstance(err.x, np.ndarray) else None
            ok_k, msg_k, hist_k = False, str(err), err.history
        if x_k is not None and np.all(np.isfinite(x_k)):
            x = x_k
        # a stage whose cap still hides stray points (g_loc/g far above 1, where the capped
        # Jacobian is insensitive) hands nothing on: measured, a chord step through it
        # contracted and led the exact problem into a crawl (lambda = 0.1, 30 steps)
        if (
            handover is not None
            and handover.solver is not None
            and not _cap_inactive(disc, *sysm.split(u_base, x), cap)
        ):
            handover.solver = None
        done += hist_k
        # its records (a converged stage's closing check applies its last correction too)
        stages.append(
            {"ratio_cap": cap, "converged": ok_k, "iterations": len(hist_k), "message": msg_k}
        )
    try:
        x, ok, msg, hist = newton(x, None, "newton")
    except SolverError as err:
        if err.x is None:
            raise
        if opt.raise_on_failure:  # the documented (u, s), not the flat [u_free, s]
            raise SolverError(
                str(err), done + err.history, sysm.split(u_base, cast(np.ndarray, err.x))
            ) from err
        x, ok, msg, hist = cast(np.ndarray, err.x), False, str(err), err.history
    hist = done + hist
    steps = _steps(hist, ok)
    if ok and stages:
        capped = sum(st["iterations"] for st in stages)
        msg = (
            f"converged in {steps} iterations: {capped} with g_loc/g capped, {steps - capped} exact"
        )
    u, s = sysm.split(u_base, x)
    wall = time.perf_counter() - t_start
    if not ok and hist and hist[-1].get("stalled"):
        msg = f"{msg}. {_stall_advice(opt, hist[-1], disc)}"
    if not ok:
        if opt.raise_on_failure:
            raise SolverError(msg, hist, (u, s))
        warnings.warn(msg, NonConvergenceWarning, stacklevel=3)
    return NewtonResult(
        u=u,
        s=s,
        converged=ok,
        message=msg,
        iterations=steps,
        history=hist,
        picard_history=picard_hist,
        wall_time=wall,
        continuation=stages,
        linear_counts=counts,
        start_factorizations=start_factorizations,
    )


def _stall_advice(opt: SolverOptions, rec: dict, disc: Discretization) -> str:
    """What a user can try after a stalled Newton iteration whose last record is ``rec``."""
    tips = []
    if rec.get("linear_solver") != "direct":
        tips.append('linear_solver="direct" (LU instead of AMG-preconditioned GMRES)')
    tips.append(f"coarse_levels={opt.coarse_levels + 1} (a coarser first level)")
    tips.append("a start from a converged neighbouring cell (start=...)")
    if disc.form == "pnas2013":
        tips.append('form="dynamic2014", whose iteration is easier far from the solution')
    return "What to try: " + "; ".join(tips) + "."


#: The largest change the cap may make to g_loc/g at any quadrature point of a capped stage's
#: solution for that stage to hand its factorization to the next problem
#: (``SolverOptions.stage_handover``), and of a start that meets ``stage_tol`` for it to skip
#: the capped stages (``SolverOptions.ratio_caps``).
HANDOVER_CAP_CHANGE = 0.1


def _cap_inactive(
    disc: Discretization,
    u: np.ndarray,
    s: np.ndarray,
    cap: float,
    q: forms.QuadState | None = None,
) -> bool:
    """Whether the cap changes g_loc/g by at most ``HANDOVER_CAP_CHANGE`` (relative) at every
    quadrature point of (u, s) (:func:`~granular_fluidity.rheology.ratio_cap_change`): then
    the capped Jacobian is the exact problem's there, to about that accuracy. ``q`` is the
    uncapped quadrature state at (u, s), if already evaluated."""
    q = forms.quad_state(disc, u, s) if q is None else q
    change = ratio_cap_change(q.g, q.mu, disc.P, disc.material, disc.d, cap)
    return bool(np.max(change, initial=0.0) <= HANDOVER_CAP_CHANGE)


def _meets(
    sysm: _System, u: np.ndarray, s: np.ndarray, tol: float, q: forms.QuadState | None = None
) -> bool:
    """Whether the exact problem's relative residuals at (u, s) are finite and at most
    ``tol`` (``q``: the uncapped quadrature state at (u, s), if already evaluated)."""
    q = forms.quad_state(sysm.disc, u, s) if q is None else q
    R = sysm.residual(u, s, q)
    return bool(np.all(np.isfinite(R)) and max(sysm.rel_residuals(u, s, R, q)) <= tol)


def _steps(hist: list, ok: bool) -> int:
    """Newton steps of one :func:`_nmt_newton` run: its records less the final convergence
    check of a converged run (which closes the solve without a damped step)."""
    return len(hist) - 1 if ok else len(hist)


def _start_from(
    prev: tuple[Discretization, NewtonResult] | None, disc: Discretization
) -> tuple[np.ndarray, np.ndarray] | None:
    """The converged coarser solution ``prev = (disc, result)`` interpolated onto ``disc``, or
    None without one."""
    if prev is None:
        return None
    from .mesh import transfer

    mesh = prev[0].basis.mesh
    return (
        transfer(mesh, prev[1].u, disc.basis.doflocs),
        transfer(mesh, prev[1].s, disc.basis.doflocs),
    )


def _attempt(
    disc: Discretization,
    opt: SolverOptions,
    x0: tuple[np.ndarray, np.ndarray | None] | None,
    quiet: bool,
    keep_u: bool = False,
) -> NewtonResult:
    """One solve whose failure is only recorded (never raised or warned); ``quiet`` turns off
    the per-iteration printing."""
    from dataclasses import replace

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NonConvergenceWarning)
        try:
            return solve_coupled(
                disc,
                replace(opt, raise_on_failure=False, verbose=opt.verbose and not quiet),
                x0=x0,
                keep_u=keep_u,
            )
        except SolverError as err:
            return NewtonResult(
                u=np.zeros(disc.N),
                s=np.zeros(disc.N),
                converged=False,
                message=str(err),
                iterations=len(err.history),
                linear_counts=err.linear_counts,
            )


def _linear_stats(res: NewtonResult) -> dict:
    return {
        "linear_solvers": res.linear_solvers,
        "krylov_iterations": res.krylov_iterations,
        "linear_fallbacks": res.linear_fallbacks,
        "damped_steps": res.damped_steps,
        "quasi_newton_steps": res.quasi_newton_steps,
        "factorizations": res.linear_counts.factorizations,
        "krylov_solves": res.linear_counts.krylov_solves,
        "continuation": [dict(st) for st in res.continuation],
    }


def solve_sequenced(
    build: Callable[[float], Discretization],
    h: float,
    min_extent: float,
    options: SolverOptions | None = None,
    start: Callable[[Discretization], tuple[np.ndarray, np.ndarray | None]] | None = None,
) -> tuple[Discretization, NewtonResult]:
    """Nested iteration: solve on coarser meshes first and start each finer solve from the
    interpolated coarser solution (the finest level with only a fluidity solve at the
    interpolated velocity, ``SolverOptions.fine_fluidity_sweep``; coarse levels with
    ``SolverOptions.picard_sweeps`` Picard sweeps).

    ``build(h)`` returns the :class:`Discretization` for element size ``h`` (m);
    ``min_extent`` (m) is the smallest dimension of the domain. A coarse level that fails is
    only a worse start: the next level starts from Picard. If the finest solve fails from the
    interpolated start, it is repeated from the Picard start. Returns ``(disc, result)`` for
    the finest mesh; ``result.levels`` records each coarse solve (and a failed first fine
    attempt); ``result.wall_time`` and ``result.linear_counts`` include them.

    ``start(disc)``, if given, returns a start ``(u, s)`` at ``disc``'s nodes (a warm start,
    e.g. a neighbouring cell's solution mapped onto this one), or ``(u, None)`` for a start
    that gives the flow only (a band profile): the level then solves the fluidity at that u
    once (one Picard sweep without momentum solves) before Newton. It replaces the Picard
    start of the first (coarsest) level solved, whose record then has ``"start": kind``
    (``start.kind`` if the callable has one, else ``"given"``); if that solve fails, the level
    is solved again from the Picard start (both attempts recorded).
    """
    from dataclasses import replace

    opt = options or SolverOptions()
    t0 = time.perf_counter()
    prev = None
    levels = []
    total = LinearCounts()

    def level_record(
        disc_k: Discretization, res_k: NewtonResult, hk: float, **extra: Any
    ) -> dict[str, Any]:
        return {
            "h": hk,
            "nodes": int(disc_k.N),
            "converged": res_k.converged,
            "iterations": res_k.iterations,
            "wall_time": res_k.wall_time,
            **_linear_stats(res_k),
            **extra,
        }

    kind = str(getattr(start, "kind", "given"))

    def given_start(disc_k: Discretization, hk: float, quiet: bool = True) -> NewtonResult | None:
        """The first level solved from ``start``; None if there is none or it failed. Coarse
        levels are solved quietly, the finest as verbosely as ``opt`` asks."""
        nonlocal start
        if start is None:
            return None
        (u0, s0), start = start(disc_k), None
        if s0 is None:  # the flow only: its fluidity from one Picard sweep at that u
            res_k = _attempt(
                disc_k, replace(opt, picard_sweeps=1), (u0, None), quiet=quiet, keep_u=True
            )
        else:
            res_k = _attempt(disc_k, replace(opt, picard_sweeps=0), (u0, s0), quiet=quiet)
        total.add(res_k.linear_counts)
        if res_k.converged:
            return res_k
        levels.append(level_record(disc_k, res_k, hk, start=kind, message=res_k.message))
        return None

    disc_k: Discretization | None  # freed (set to None) before the finest solve
    for k in range(opt.coarse_levels, 0, -1):
        hk = h * 2**k
        if min_extent / hk < 4:
            continue
        disc_k = build(hk)
        res_k = given_start(disc_k, hk)
        extra: dict[str, Any] = {"start": kind} if res_k is not None else {}
        if res_k is None:
            res_k = _attempt(disc_k, opt, _start_from(prev, disc_k), quiet=True)
            total.add(res_k.linear_counts)
            if not res_k.converged:
                extra["message"] = res_k.message
        levels.append(level_record(disc_k, res_k, hk, **extra))
        prev = (disc_k, res_k) if res_k.converged else None
    disc = build(h)
    res = given_start(disc, h, quiet=False)
    if res is not None:
        res.linear_counts = total
        res.levels = levels
        res.wall_time = time.perf_counter() - t0
        return disc, res
    x0 = _start_from(prev, disc)
    prev = disc_k = res_k = None  # the coarse operators are not needed any more: free them
    if x0 is not None:
        # a start from the coarse solution can be worse than none (seen in deep cells)
        if opt.fine_fluidity_sweep:  # its fluidity re-solved at its velocity first
            res = _attempt(disc, replace(opt, picard_sweeps=1), x0, quiet=False, keep_u=True)
        else:
            res = _attempt(disc, replace(opt, picard_sweeps=0), x0, quiet=False)
        total.add(res.linear_counts)
        if not res.converged:
            levels.append(level_record(disc, res, h, start="coarse solution", message=res.message))
            res = None
    if res is None:
        try:
            res = solve_coupled(disc, opt, x0=None)
        except SolverError as err:
            total.add(err.linear_counts)
            earlier = "; ".join(
                f"h = {lv['h'] * 1e3:.3g} mm"
                + (f" from the {lv['start']}" if "start" in lv else "")
                + (
                    ": converged"
                    if lv["converged"]
                    else f": {lv.get('message', 'failed').rstrip('.')}"
                )
                for lv in levels
            )
            head, dot, advice = str(err).partition(". ")
            where = SolverError(
                f"{head.rstrip('.')} (finest level, h = {h * 1e3:.3g} mm, {disc.N} nodes, from "
                f"the package's start){dot}{advice}"
                + (f"{'' if dot else '.'} Before it: {earlier}." if earlier else ""),
                err.history,
                err.x,
            )
            where.linear_counts = total
            raise where from err
        total.add(res.linear_counts)
    res.linear_counts = total
    res.levels = levels
    res.wall_time = time.perf_counter() - t0
    return disc, res
