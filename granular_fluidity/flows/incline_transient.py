"""The inclined layer in time: start-up from rest, the arrest of a layer below its stopping
height or angle, and the thickness at which arrest sets in, measured from the flow in time.

:func:`transient_incline` integrates the column of
:func:`~granular_fluidity.flows.incline_column.solve_incline_column` (gravity along the flow,
the ``"dynamic2014"`` fluidity equation with its time scale ``material.t0``, inertia in the
momentum balance) through :func:`~granular_fluidity.flows.transient.run_transient`, the one
path of every cell's flow in time. No wall moves: ``drive`` has nothing to scale, and the
flow is set by the angle, the thickness and the start:

* **from rest** (``start=None``): u = 0 and the seed fluidity
  (``TimeOptions.seed_fluidity``). A layer thicker than
  :func:`~granular_fluidity.flows.incline.h_stop` grows to the steady flow; a thinner one
  stops;
* **from a flow** (``start=`` a solution on the same mesh, e.g. the steady flow at a steeper
  angle): the run at ``theta`` relaxes to the flow at ``theta``, or arrests.

Near rest the fluidity is small and the equation linear in it: the least stable mode of the
rest state grows (or decays) as ``exp(lambda t / t0)``, with ``lambda`` the
:func:`~granular_fluidity.flows.incline.rest_state_growth_rate`, and the velocity, which
follows the fluidity at the fixed stress of the layer's weight, with it: the kinetic energy
goes as ``exp(2 lambda t / t0)``, until the fluidity reaches the floor
``Guards.fluidity_floor`` (the creep of rigid zones). :func:`late_growth_rate` measures
``lambda`` from a run, and :func:`arrest_thickness` finds the thickness where it changes sign
by bisection.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .._validate import InputError, check_int, check_positive, check_range
from ..fem.discretize import INCLINE_BASE_LENGTH
from ..model.guards import Guards
from ..model.materials import GLASS_BEADS, GRAVITY, Material
from ..results.transient import TransientSolution
from ..solve.options import SolverOptions
from ..solve.time_step import mass_matrices
from ..solve.transient import TIME_FORM, TimeOptions
from .arguments import resolve_options
from .incline_column import incline_column_disc
from .transient import Start, run_transient

__all__ = [
    "arrest_thickness",
    "late_growth_rate",
    "transient_incline",
]


def transient_incline(
    theta: float,
    H: float,
    d: float,
    t_end: float,
    *,
    material: Material = GLASS_BEADS,
    base: str = "dirichlet",
    G: float = GRAVITY,
    h: float | None = None,
    V: float | None = None,
    guards: Guards | None = None,
    base_length: float = INCLINE_BASE_LENGTH,
    start: Start = None,
    options: SolverOptions | None = None,
    time_options: TimeOptions | None = None,
    until_steady: bool = False,
    save_times: Sequence[float] | None = None,
) -> TransientSolution:
    """The flow in time of a layer of thickness ``H`` on a rough incline at ``theta``.

    Parameters
    ----------
    theta : float
        Inclination in radians, in (0, pi/2).
    H, d : float
        Layer thickness and grain diameter in m, > 0.
    t_end : float
        End time in s, > 0 (with ``until_steady``, the latest end). The material's
        ``t0`` (1e-4 s for glass beads) is the time scale of the fluidity.
    material, base, G, h, V, guards, base_length
        As in :func:`~granular_fluidity.flows.incline_column.solve_incline_column` (the
        velocity scale ``V``, default ``sqrt(G d)``, is also the one of the time step's
        ``u_tol``); the mesh depends on ``H``, ``d``, ``h``, ``base`` and ``base_length``
        only, so a solution at another angle is a start.
    start : Solution, TransientSolution or None
        The state at t = 0 on the same mesh, or None: rest with the seed fluidity.
    options, time_options, until_steady, save_times
        As in :func:`~granular_fluidity.flows.transient.transient_cell`.

    Returns
    -------
    TransientSolution
        ``u`` is ``v / V`` at the nodes ``disc.basis.doflocs[0]`` (heights above the base,
        m); ``kinetic_energy()`` is per unit area of the base (J/m^2).
    """
    disc, params = incline_column_disc(
        theta, H, d, material=material, form=TIME_FORM, base=base, G=G, h=h, V=V,
        guards=guards, base_length=base_length,
    )  # fmt: skip
    t_end = check_positive("t_end", t_end, unit="s")
    return run_transient(
        disc,
        t_end,
        start=start,
        options=resolve_options(options),
        time_options=time_options,
        until_steady=until_steady,
        save_times=save_times,
        params=params,
    )


def late_growth_rate(run: TransientSolution, window: float = 0.5) -> float:
    """The growth rate of a flow near rest, measured from a run: the slope of ``ln ||g||``
    (the fluidity's L2 norm through the layer) fitted by least squares to the saved states in
    the last ``window`` of the run's duration, times ``t0``: comparable with
    :func:`~granular_fluidity.flows.incline.rest_state_growth_rate` (dimensionless, per
    ``t0``; > 0 growing, < 0 arresting). The kinetic energy goes as ``||g||^2`` there.

    The fit is on the fluidity because the integrator carries ``s = ln g``, which is linear
    in time in a single mode: states saved between steps (``save_times``) are interpolated
    in s exactly, where an interpolated velocity, exponential in time, is not.

    Parameters
    ----------
    run : TransientSolution
        A successful run with at least three saved states in the window.
    window : float
        Fraction of the run's duration, at its end, in (0, 1].

    Returns
    -------
    float
    """
    window = check_range("window", window, 0.0, 1.0, lo_open=True)
    if not isinstance(run, TransientSolution):
        raise InputError(f"run must be a TransientSolution, got {type(run).__name__}")
    if not run.success:
        raise InputError(f"run must be a successful run; it ended with: {run.message}")
    t = np.asarray(run.t)
    keep = t >= t[-1] * (1.0 - window)
    if np.count_nonzero(keep) < 3:
        raise InputError(
            f"run must have at least three saved states in the last {window:g} of its "
            "duration (give save_times)"
        )
    mass = mass_matrices(run.disc, np.arange(0)).ss
    log_norm = [0.5 * math.log(float(g @ (mass @ g))) for g in np.exp(run.s[keep])]
    slope = np.polyfit(t[keep], log_norm, 1)[0]
    return float(slope * run.disc.material.t0)


def arrest_thickness(
    theta: float,
    d: float,
    *,
    H_lo: float,
    H_hi: float,
    t_end: float,
    rtol: float = 1e-3,
    max_iter: int = 30,
    **kwargs: object,
) -> float:
    """The thickness at which an inclined layer started from rest stops growing, found by
    bisection on H between ``H_lo`` (it arrests) and ``H_hi`` (it grows), from the sign of
    :func:`late_growth_rate` of :func:`transient_incline` runs from rest to ``t_end``.

    Parameters
    ----------
    theta : float
        Inclination in radians, in (0, pi/2).
    d : float
        Grain diameter in m, > 0.
    H_lo, H_hi : float
        The bracket in m, 0 < H_lo < H_hi: a layer of ``H_lo`` must arrest, one of ``H_hi``
        grow (checked; an InputError otherwise).
    t_end : float
        Duration of each run in s, > 0: long enough for the least stable mode to dominate
        (some ``10 t0`` near the stopping height) and short enough to stay near rest.
    rtol : float
        Relative width of the final bracket, in (0, 0.1].
    max_iter : int
        Bisection steps at most, >= 1.
    **kwargs
        Passed to :func:`transient_incline` (``base``, ``h``, ``time_options``, ...).

    Returns
    -------
    float
        The midpoint of the final bracket, m.
    """
    H_lo = check_positive("H_lo", H_lo, unit="m")
    H_hi = check_range("H_hi", H_hi, H_lo, None, lo_open=True, unit="m")
    rtol = check_range("rtol", rtol, 0.0, 0.1, lo_open=True)
    max_iter = check_int("max_iter", max_iter, 1)

    def rate(H: float) -> float:
        run = transient_incline(theta, H, d, t_end, **kwargs)  # type: ignore[arg-type]
        return late_growth_rate(run)

    if rate(H_lo) >= 0.0:
        raise InputError(f"H_lo must be a thickness whose layer arrests; {H_lo!r} m grows")
    if rate(H_hi) <= 0.0:
        raise InputError(f"H_hi must be a thickness whose layer grows; {H_hi!r} m arrests")
    for _ in range(max_iter):
        if H_hi - H_lo <= rtol * H_hi:
            break
        mid = 0.5 * (H_lo + H_hi)
        if rate(mid) > 0.0:
            H_hi = mid
        else:
            H_lo = mid
    return 0.5 * (H_lo + H_hi)
