"""The solver's strategy (:class:`Strategy`): the settings of the continuation, the starts,
the damping, the linear solves and their reuse, that change the path of a solve and not its
answer (the convergence test is :class:`~granular_fluidity.solve.options.SolverOptions`'s).

A user sets :class:`~granular_fluidity.solve.options.SolverOptions`; benchmarks and tests that
study the solver set a :class:`Strategy` through ``SolverOptions(strategy=Strategy(...))``.
The defaults are the ones measured best on the robustness families (``bench_robustness.py``);
what each was measured against is in its entry below and in the design notes.
"""

from __future__ import annotations

from dataclasses import dataclass

from .._validate import check_bool, check_choice, check_int, check_positive, check_range

__all__ = ["ELIMINATE_U", "Strategy"]


#: The choices of ``Strategy.eliminate_u``.
ELIMINATE_U: tuple[str, ...] = ("cold", "always", "never")


@dataclass(frozen=True)
class Strategy:
    """How the nonlinear solve gets to its answer (see the module docstring).

    Parameters
    ----------
    roundoff_ulps : float
        The residual test's round-off floor, in units in the last place of the unknowns
        (default 1.0; 0 turns it off): a block whose residual is within what perturbing every
        unknown by this many ulps would change passes the residual test, so that a solve whose
        residual is limited by floating point is not declared unconverged (see the module
        docstring). Changes no answer on the paper's cells (their floors lie below ``rtol``).
    picard_sweeps : int
        Number of Picard sweeps before Newton (default 3) where the velocity is not
        eliminated (``eliminate_u``: by default a level solved from scratch eliminates it and
        runs none). In :func:`solve_sequenced` every coarse level runs them, from the
        interpolated coarser solution where there is one
        (measured: dropping them there raises those levels' Newton counts, 4 -> 9 and 3 -> 10);
        the finest level, started from a coarser solution, runs none with a momentum solve:
        only a fluidity solve at the interpolated velocity (see
        :func:`~granular_fluidity.solve.sequenced.solve_sequenced`).
    lambda_min : float
        Smallest damping factor before the solve is declared failed (default 1e-6).
    max_step : float
        Largest change of any unknown (omega, or ln g) in the first damping trial of a step
        (default 2): caps the predicted damping factor before the monotonicity test. A growth
        trial after an accepted one (the monotonicity test predicting a factor four times
        larger) is not capped, so an accepted step can change an unknown by more. Changes the
        path, not the answer.
    amg_threshold : int or None
        Size (unknowns) above which ``"auto"`` uses AMG; None (default): the measured switch
        of the default direct backend, SuperLU
        (:data:`~granular_fluidity.numerics.direct.AMG_THRESHOLD`: 40 000). LU is the more
        robust far from the solution and on small coarse levels, and AMG needs less memory on
        large meshes.
    krylov_tol : float
        Largest relative tolerance of the Krylov solves (default 1e-2), on the preconditioned
        residual. The tolerance of step k is the Eisenstat-Walker-type forcing term
        ``0.9 theta_{k-1}^2`` clipped to [1e-10, krylov_tol], ``theta`` the contraction
        ``|dx_bar|/|dx|`` of the previous step: loose far from the solution, tight near it.
        After a full step it is at least ``0.1 tol / max|dx_bar|``, ``tol`` the step tolerance
        of the problem being solved (``step_tol``; ``stage_tol`` in a capped stage, 1e-3 in a
        Picard sweep): the correction that ``dx_bar`` predicts needs no more accuracy for its
        error to stay below about 10% of that tolerance. The simplified corrections of
        full steps are solved to ``min(krylov_tol, 0.1)``. Unused by ``"direct"``.
    krylov_maxiter : int
        Most Krylov iterations per linear solve before falling back to LU (default 200).
    amg_reuse : bool
        Reuse the AMG coarsening across the Newton matrices of one nonlinear solve (default
        True; see :mod:`granular_fluidity.numerics.amg`, "Reuse of the coarsening"): a matrix
        of the same pattern as an earlier one gets its hierarchies from the kept prolongations
        (new Galerkin operators and smoothers only), and a full setup again when the reused one
        needs too many Krylov iterations or fails. Counted in ``LinearCounts.amg_reuses``.
        Changes the cost, not the answer (the Krylov and Newton tests are the same). Unused
        by ``"direct"``.
    band_start : bool
        Start a shallow split-bottom cell's coarsest level from the shear band the experiments
        describe (default True; :func:`~granular_fluidity.solve.starts.band_start`: the erf surface
        flow with R_c from the 5/2 law and W ~ d (H/d)^(2/3), carried down to the split; the
        solver computes its fluidity, then runs Newton), instead of the Picard sweeps; if that
        solve fails the level is solved again from Picard. Used by ``solve_cell`` and
        ``solve_split_bottom`` when no warm start is given; cells that are not shallow
        split-bottom cells (H > R_s / 2, or a band centre R_c at the inner wall) start from Picard.
        Changes the path, not the answer.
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
        :func:`~granular_fluidity.numerics.newton.nmt_newton`): after a full Newton step whose
        contraction theta is below 1/4, with the direct solver and without ``eliminate_u``
        on that level, the iteration goes on with Broyden's "good" update of that Jacobian
        (Deuflhard's QNERR), one residual and one back-substitution a step, while each step
        contracts below 1/2 (a step that does not is rejected, and Newton resumes from the
        point before it). Measured on the default cell (d = 1.2 mm, H = 20 mm, 0.25 d): 22 LU
        factorizations and 0.79-0.84 s against 30 and 1.08-1.17 s without it (commit 5a50c81,
        2026-12-19; 12 LU with the package defaults). The steps count in
        ``iterations`` (``NewtonResult.quasi_newton_steps`` says how many); ``max_iter``
        bounds the Newton steps, and the quasi-Newton steps come on top, at most as many
        again. Changes the path, not the answer (the test is the same). In a flow in time
        it also carries the factorization of one step's matrix ``c M + J`` to the next
        steps (:mod:`~granular_fluidity.solve.step_jacobian`); off, every step's Newton
        iteration builds and factorizes its own Jacobians.
    ratio_caps : tuple of float
        Continuation of the pnas2013 form (default ``(100.0,)``): on each level Newton first
        solves the problems whose ratio g_loc/g is saturated at each of these caps, in order,
        each from the previous one's answer, then the exact problem (see
        :mod:`granular_fluidity.model.rheology`, "The ratio cap"). Far from the solution a point of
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
    """

    roundoff_ulps: float = 1.0
    picard_sweeps: int = 3
    lambda_min: float = 1e-6
    max_step: float = 2.0
    amg_threshold: int | None = None
    krylov_tol: float = 1e-2
    krylov_maxiter: int = 200
    amg_reuse: bool = True
    band_start: bool = True
    eliminate_u: str = "cold"
    quasi_newton: bool = True
    ratio_caps: tuple = (100.0,)
    stage_tol: float = 1e-2

    def __post_init__(self) -> None:
        check_range("roundoff_ulps", self.roundoff_ulps, 0.0, None)
        check_int("picard_sweeps", self.picard_sweeps, 0)
        check_range("lambda_min", self.lambda_min, 0.0, 1.0, lo_open=True)
        check_positive("max_step", self.max_step)
        if self.amg_threshold is not None:
            check_int("amg_threshold", self.amg_threshold, 0)
        check_range("krylov_tol", self.krylov_tol, 0.0, 0.5, lo_open=True)
        check_int("krylov_maxiter", self.krylov_maxiter, 1)
        check_bool("amg_reuse", self.amg_reuse)
        check_bool("band_start", self.band_start)
        check_choice("eliminate_u", self.eliminate_u, ELIMINATE_U)
        check_bool("quasi_newton", self.quasi_newton)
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
