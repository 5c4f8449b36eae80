"""Calibration of material parameters (A, mu_s, b, ...) to measured flows of split-bottom cells.

:func:`calibrate` fits the chosen :class:`~granular_fluidity.Material` parameters by
``scipy.optimize.least_squares`` (trust-region reflective, with bounds), the Jacobian of the
residuals from the adjoint sensitivities of the converged solves
(:mod:`granular_fluidity.sensitivity`: one extra linear solve per output or per parameter,
no finite differences)::

    from granular_fluidity.calibration import SurfaceFlow, calibrate, load_surface_flows
    obs = load_surface_flows("data.csv")                 # or SurfaceFlow(...) objects
    fit = calibrate(obs, params=("A", "mu_s"), x0={"A": 0.4, "mu_s": 0.35})
    print(fit.table())

Observations (any mix, from one or many cells; a cell is a dict of keyword arguments of
:func:`~granular_fluidity.solve_split_bottom` without ``material``, ``options`` and
``start``: ``H`` and ``d`` required, ``Ri``, ``Rs``, ``Ro``, ``Omega``, ``form``, ``h``, the
guards optional; SI units)

* :class:`SurfaceFlow`: omega(r_k, H) at radii r_k (m), optional uncertainties sigma_k;
* :class:`ErfObservation`: the centre R_c and width W (m) of the erf fit of Eq. 5;
* :class:`TorqueObservation`: the torque (N m) on a boundary (``"rotating"`` by default).

Observations of the same cell share one solve per evaluation.

Residuals and weights
    ``(model - measured) / sigma``. Either every observation has sigma, then sigma is taken
    as the absolute 1-sigma uncertainty and the covariance of the fitted parameters is
    ``(J^T J)^-1``; or none has, then the residuals are unweighted (SI units) and the
    covariance is ``s^2 (J^T J)^-1`` with ``s^2 = sum(residual^2) / (m - n)`` (m residuals,
    n parameters). Unweighted observations must then all be of one kind (their units differ).

Identifiability (:class:`IdentifiabilityWarning`)
    With J the weighted Jacobian, the scaled normal matrix is ``C = D^-1/2 J^T J D^-1/2``,
    ``D = diag(J^T J)`` (unit diagonal: it measures how nearly parallel the parameters'
    effects on the data are, whatever their units). A warning is issued when its condition
    number exceeds ``cond_bound`` (default :data:`COND_BOUND` = 1e6; for two parameters that
    is a correlation above 0.999996 in magnitude), naming the weakest direction: the
    eigenvector of the smallest eigenvalue of C, written as a combination of relative
    parameter changes ``dA/A``, ``dmu_s/mu_s``, ... (normalized to unit length); and when a
    parameter's relative standard error exceeds ``rel_error_bound`` (default 1: the data do
    not determine it to within its own size), naming it.

Cost
    Each evaluation of the residuals solves every cell once (serially) and computes its
    sensitivities (one LU of the coupled Jacobian, a few solves). With ``warm_start=True``
    (default) every solve after the first starts from the same cell's previous solution,
    on the final mesh only (no nested coarse levels, no Picard sweeps): the same answer to
    the Newton tolerance in fewer Newton steps (measured in tests/test_calibration.py).

CSV files (:func:`load_surface_flows`)
    See its docstring for the columns.
"""

from __future__ import annotations

import csv
import math
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.optimize import OptimizeResult, least_squares

from ._validate import InputError
from .api import solve_split_bottom
from .materials import GLASS_BEADS, Material
from .rheology import FORMS
from .sensitivity import check_params, sensitivity
from .solver import SolverOptions

if TYPE_CHECKING:  # matplotlib is imported by plot_calibration only, when it draws
    import matplotlib.figure

__all__ = [
    "SurfaceFlow",
    "ErfObservation",
    "TorqueObservation",
    "calibrate",
    "CalibrationResult",
    "IdentifiabilityWarning",
    "load_surface_flows",
    "CALIBRATION_PARAMETERS",
    "COND_BOUND",
    "CSV_COLUMNS",
    "calibration_report",
    "plot_calibration",
    "calibrate_csv",
]

#: Material parameters :func:`calibrate` can fit.
CALIBRATION_PARAMETERS: tuple[str, ...] = ("A", "mu_s", "b", "rho_s", "phi")

#: Default bound on the condition number of the scaled normal matrix (module docstring).
COND_BOUND: float = 1e6

#: Default bounds of the fitted parameters (inside the ranges of :class:`Material`).
DEFAULT_BOUNDS: dict[str, tuple[float, float]] = {
    "A": (1e-3, 10.0),
    "mu_s": (1e-3, 5.0),
    "b": (1e-3, 100.0),
    "rho_s": (1.0, 1e5),
    "phi": (1e-3, 1.0),
}

# keyword arguments of solve_split_bottom a cell may have
_CELL_KEYS = (
    "H",
    "d",
    "Ri",
    "Rs",
    "Ro",
    "Omega",
    "form",
    "h",
    "surcharge",
    "fluidity_floor",
    "grad_eps",
)
_CELL_DEFAULTS = {"Ri": 65e-3, "Rs": 85e-3, "Ro": 105e-3, "Omega": 0.16}


class IdentifiabilityWarning(UserWarning):
    """The data do not determine the fitted parameters (module docstring)."""


def _check_cell(cell: Mapping, where: str) -> dict:
    if not isinstance(cell, Mapping):
        raise TypeError(f"{where}: cell must be a dict of solve_split_bottom keyword arguments")
    bad = [k for k in cell if k not in _CELL_KEYS]
    if bad:
        raise InputError(
            f"{where}: unknown cell key(s) {', '.join(map(repr, bad))}; allowed: {_CELL_KEYS}"
        )
    for k in ("H", "d"):
        if k not in cell:
            raise InputError(f"{where}: the cell needs {k!r} (m)")
    out = {}
    for k, v in cell.items():
        if k == "form":
            if v not in FORMS:
                raise InputError(f"{where}: form must be one of {FORMS}, got {v!r}")
            out[k] = v
        elif v is not None:
            v = float(v)
            if not (
                math.isfinite(v)
                and (v > 0 or (k == "Ri" and v == 0.0) or (k == "grad_eps" and v == 0.0))
            ):
                raise InputError(f"{where}: cell {k} must be a finite number > 0, got {v!r}")
            out[k] = v
    return out


def _cell_key(cell: dict) -> tuple:
    return tuple(sorted(cell.items()))


def _sigma(sigma: Any, n: int, where: str) -> np.ndarray | None:
    if sigma is None:
        return None
    s = np.broadcast_to(np.asarray(sigma, dtype=float), (n,)).copy()
    if not np.all(np.isfinite(s) & (s > 0)):
        raise InputError(f"{where}: sigma must be finite and > 0")
    return s


@dataclass(frozen=True)
class SurfaceFlow:
    """A measured surface flow omega(r_k, z = H) of a split-bottom cell.

    Parameters
    ----------
    cell : dict
        Keyword arguments of :func:`~granular_fluidity.solve_split_bottom` (``H``, ``d`` in m
        required; ``Ri``, ``Rs``, ``Ro``, ``Omega``, ``form``, ``h``, guards optional).
    r : array
        Radii in m, inside [Ri, Ro].
    omega : array
        Measured normalized rotation rate, in [0, 1].
    sigma : float or array, optional
        1-sigma uncertainty of omega (> 0).
    """

    cell: dict
    r: np.ndarray
    omega: np.ndarray
    sigma: np.ndarray | None = None

    def __post_init__(self) -> None:
        cell = _check_cell(self.cell, "SurfaceFlow")
        r = np.atleast_1d(np.asarray(self.r, dtype=float))
        om = np.atleast_1d(np.asarray(self.omega, dtype=float))
        if r.ndim != 1 or r.shape != om.shape or r.size == 0:
            raise InputError("SurfaceFlow: r and omega must be 1-D arrays of the same length")
        if not (np.all(np.isfinite(r)) and np.all(np.isfinite(om))):
            raise InputError("SurfaceFlow: r and omega must be finite")
        Ri = cell.get("Ri", _CELL_DEFAULTS["Ri"])
        Ro = cell.get("Ro", _CELL_DEFAULTS["Ro"])
        if np.any((r < Ri) | (r > Ro)):
            raise InputError(f"SurfaceFlow: radii must lie in [Ri, Ro] = [{Ri}, {Ro}] m")
        if np.any((om < 0) | (om > 1)):
            raise InputError("SurfaceFlow: omega must lie in [0, 1]")
        object.__setattr__(self, "cell", cell)
        object.__setattr__(self, "r", r)
        object.__setattr__(self, "omega", om)
        object.__setattr__(self, "sigma", _sigma(self.sigma, r.size, "SurfaceFlow"))

    kind = "omega"

    @property
    def measured(self) -> np.ndarray:
        return self.omega

    def outputs(self) -> list:
        return [("surface", self.r)]

    def labels(self) -> list:
        return [f"omega(r={rk:g} m)" for rk in self.r]


@dataclass(frozen=True)
class ErfObservation:
    """Measured centre ``R_c`` and width ``W`` (m) of the erf fit (Eq. 5) of a surface flow;
    ``sigma_R_c``, ``sigma_W`` their 1-sigma uncertainties (m), optional (both or none)."""

    cell: dict
    R_c: float
    W: float
    sigma_R_c: float | None = None
    sigma_W: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "cell", _check_cell(self.cell, "ErfObservation"))
        for k in ("R_c", "W"):
            v = float(getattr(self, k))
            if not (math.isfinite(v) and v > 0):
                raise InputError(f"ErfObservation: {k} must be > 0 (m), got {v!r}")
            object.__setattr__(self, k, v)
        if (self.sigma_R_c is None) != (self.sigma_W is None):
            raise InputError("ErfObservation: give both sigma_R_c and sigma_W, or neither")

    kind = "length"

    @property
    def measured(self) -> np.ndarray:
        return np.array([self.R_c, self.W])

    @property
    def sigma(self) -> np.ndarray | None:
        if self.sigma_R_c is None:
            return None
        return _sigma([self.sigma_R_c, self.sigma_W], 2, "ErfObservation")

    def outputs(self) -> list:
        return ["R_c", "W"]

    def labels(self) -> list:
        return ["R_c", "W"]


@dataclass(frozen=True)
class TorqueObservation:
    """A measured torque (N m) on the boundary ``which`` (``"rotating"``, ``"fixed"``,
    ``"total"`` or a boundary name, see :meth:`Solution.torque`), 1-sigma ``sigma`` (N m)
    optional."""

    cell: dict
    torque: float
    sigma: float | None = None
    which: str = "rotating"

    def __post_init__(self) -> None:
        object.__setattr__(self, "cell", _check_cell(self.cell, "TorqueObservation"))
        v = float(self.torque)
        if not math.isfinite(v):
            raise InputError(f"TorqueObservation: torque must be finite, got {v!r}")
        object.__setattr__(self, "torque", v)
        if self.sigma is not None:
            object.__setattr__(self, "sigma", _sigma(self.sigma, 1, "TorqueObservation"))

    kind = "torque"

    @property
    def measured(self) -> np.ndarray:
        return np.array([self.torque])

    def outputs(self) -> list:
        return [f"torque:{self.which}"]

    def labels(self) -> list:
        return [f"torque:{self.which}"]


_OBS_TYPES = (SurfaceFlow, ErfObservation, TorqueObservation)


class CalibrationResult(OptimizeResult):
    """Outcome of :func:`calibrate` (a ``scipy.optimize.OptimizeResult``: a dict with
    attribute access).

    Keys: ``params`` (names), ``x`` (fitted values, array), ``fitted`` ({name: value}),
    ``stderr`` (1-sigma standard errors), ``cov`` (covariance), ``corr`` (correlation
    matrix), ``sigma2`` (the residual variance used: 1 with sigma given, else
    ``sum(r^2)/(m-n)``), ``residuals`` (per observation: weighted residuals, arrays),
    ``model_values`` (per observation: the model's values at the fit, in the units of the
    data), ``material`` (the fitted :class:`Material`: the fitted parameters in the given
    material),
    ``fun`` (all weighted residuals), ``jac`` (their Jacobian), ``cost`` (half the sum of
    squares), ``condition_number`` and ``weakest_direction`` (of the scaled normal matrix,
    see the module docstring), ``identifiable`` (False when a warning was issued),
    ``solves`` (nonlinear solves), ``newton_iterations``, ``linear_solves`` (sensitivity
    solves), ``evaluations``, ``nfev``, ``njev``, ``wall_time`` (s), ``success``,
    ``status``, ``message``, ``solutions`` (the final Solution of each cell, in the order of
    first appearance) and ``history`` (one dict per evaluation: x, cost, time).
    """

    def table(self) -> str:
        """Fitted values with standard errors."""
        lines = [f"{'param':<8} {'value':>12} {'std err':>12} {'rel':>9}"]
        for k, v, e in zip(self.params, self.x, self.stderr):
            lines.append(f"{k:<8} {v:12.6g} {e:12.3g} {e / abs(v):9.2e}")
        lines.append(
            f"cost {self.cost:.4g}, {self.solves} solves, {self.evaluations} "
            f"evaluations, {self.wall_time:.1f} s; {self.message}"
        )
        return "\n".join(lines)


def _vector(
    name: str,
    value: Any,
    params: Sequence[str],
    default: Callable[[str], float] | None,
) -> np.ndarray:
    if value is None or isinstance(value, Mapping):
        given: Mapping = {} if value is None else value
        bad = [k for k in given if k not in params]
        if bad:
            raise InputError(
                f"{name}: key(s) {', '.join(map(repr, bad))} are not fitted parameters {params}"
            )
        values = []
        for p in params:
            if p in given:
                values.append(given[p])
            elif default is None:  # the bounds of a (lo, hi) pair have no defaults
                raise InputError(
                    f"{name}: no value for the fitted parameter {p!r} (one value per "
                    f"parameter {params})"
                )
            else:
                values.append(default(p))
        return np.array(values, dtype=float)
    v = np.atleast_1d(np.asarray(value, dtype=float))
    if v.shape != (len(params),):
        raise InputError(f"{name} must have one value per parameter {params}, got {value!r}")
    return v


class _Model:
    """The residuals and their Jacobian at a parameter vector, solving each cell once per
    new vector (cached), warm-started from the previous solution of the same cell."""

    def __init__(
        self,
        observations: list,
        params: tuple[str, ...],
        material: Material,
        options: SolverOptions,
        warm_start: bool,
        verbose: bool,
    ) -> None:
        self.obs = observations
        self.params = params
        self.material = material
        self.options = options
        self.warm_options = replace(options, coarse_levels=0)
        self.warm_start = warm_start
        self.verbose = verbose
        cells: dict = {}
        for k, ob in enumerate(observations):
            cells.setdefault(_cell_key(ob.cell), (ob.cell, []))[1].append(k)
        self.cells = list(cells.values())
        sig = [ob.sigma for ob in observations]
        self.weighted = sig[0] is not None
        self.weights = [
            np.ones(ob.measured.size) if s is None else 1.0 / s for ob, s in zip(observations, sig)
        ]
        self.prev: dict = {}
        self.cache: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self.solves = 0
        self.newton = 0
        self.linear_solves = 0
        self.history: list = []
        self.solutions: list = []

    def material_at(self, x: np.ndarray) -> Material:
        return replace(self.material, **{p: float(v) for p, v in zip(self.params, x)})

    def evaluate(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = np.asarray(x, dtype=float)
        if self.cache is not None and np.array_equal(self.cache[0], x):
            return self.cache[1], self.cache[2]
        t0 = time.perf_counter()
        mat = self.material_at(x)
        # per observation, filled cell by cell
        res: list[Any] = [None] * len(self.obs)
        jac: list[Any] = [None] * len(self.obs)
        vals: list[Any] = [None] * len(self.obs)
        sols = []
        for cell, members in self.cells:
            kw = dict(cell)
            key = _cell_key(cell)
            start = self.prev.get(key) if self.warm_start else None
            sol = solve_split_bottom(
                kw.pop("H"),
                kw.pop("d"),
                material=mat,
                options=self.warm_options if start is not None else self.options,
                start=start,
                **kw,
            )
            self.solves += 1
            self.newton += sol.iterations + sum(lv.get("iterations", 0) for lv in sol.result.levels)
            self.prev[key] = sol
            sols.append(sol)
            outputs: list = []
            spans = []
            for k in members:
                o = self.obs[k].outputs()
                n0 = len(outputs)
                outputs += o
                spans.append((k, n0))
            sens = sensitivity(sol, outputs, self.params)
            self.linear_solves += sens.linear_solves
            # where each observation's values start in the flattened outputs
            sizes = [self.obs[k].measured.size for k in members]
            offs = np.concatenate([[0], np.cumsum(sizes)])
            for (k, _), a, b in zip(spans, offs[:-1], offs[1:]):
                w = self.weights[k]
                vals[k] = sens.values[a:b].copy()
                res[k] = w * (vals[k] - self.obs[k].measured)
                jac[k] = w[:, None] * sens.jacobian[a:b]
        r = np.concatenate(res)
        J = np.vstack(jac)
        self.solutions = sols
        self.per_obs = res
        self.per_obs_model = vals
        self.cache = (x.copy(), r, J)
        cost = 0.5 * float(r @ r)
        self.history.append({"x": x.tolist(), "cost": cost, "time": time.perf_counter() - t0})
        if self.verbose:
            shown = "  ".join(f"{p}={v:.8g}" for p, v in zip(self.params, x))
            print(
                f"calibrate: evaluation {len(self.history):3d}  {shown}  cost {cost:.6e}  "
                f"({time.perf_counter() - t0:.1f} s)",
                flush=True,
            )
        return r, J


def _direction_text(params: Sequence[str], v: np.ndarray) -> str:
    return " ".join(f"{c:+.3f} d{p}/{p}" for p, c in zip(params, v))


def calibrate(
    observations: Sequence,
    params: Sequence[str] = ("A",),
    *,
    x0: Mapping | Sequence | None = None,
    bounds: Mapping | tuple | None = None,
    material: Material = GLASS_BEADS,
    options: SolverOptions | None = None,
    warm_start: bool = True,
    x_scale: np.ndarray | Sequence[float] | None = None,
    ftol: float = 1e-10,
    xtol: float = 1e-10,
    gtol: float = 1e-10,
    max_nfev: int = 50,
    cond_bound: float = COND_BOUND,
    rel_error_bound: float = 1.0,
    verbose: bool = False,
    start: Sequence | None = None,
) -> CalibrationResult:
    """Fit material parameters to measured split-bottom flows (module docstring).

    Parameters
    ----------
    observations : sequence of SurfaceFlow, ErfObservation, TorqueObservation
        The data (one or many cells).
    params : sequence of str
        Parameters to fit, among :data:`CALIBRATION_PARAMETERS` (``"A"``, ``"mu_s"``,
        ``"b"``, ``"rho_s"``, ``"phi"``); the others keep their values in ``material``.
    x0 : dict or sequence, optional
        Start ({name: value} or one value per parameter); default the values in ``material``.
    bounds : dict {name: (lo, hi)} or (lo, hi) sequences, optional
        Default ``DEFAULT_BOUNDS``.
    material : Material
        The material whose other parameters are held fixed (default :data:`GLASS_BEADS`).
    options : SolverOptions, optional
        Solver options of every solve (default ``SolverOptions()``).
    warm_start : bool
        Start each cell's solve from its previous solution (default True).
    x_scale : array, optional
        Passed to ``least_squares`` (default: the absolute start values).
    ftol, xtol, gtol, max_nfev
        Passed to ``least_squares`` (defaults 1e-10, 1e-10, 1e-10, 50).
    cond_bound, rel_error_bound : float
        Identifiability tests (module docstring).
    verbose : bool
        Print one line per evaluation.
    start : sequence of Solution, optional
        Starting solutions of the first evaluation, one per cell in the order of each cell's
        first appearance in ``observations`` (as ``CalibrationResult.solutions`` gives them,
        so a fit can start from another fit's solutions); None for a cell solves it cold
        (nested levels). They change only the Newton start, not the answer. Default: every
        first solve is cold. Ignored with ``warm_start=False``.

    Returns
    -------
    CalibrationResult

    Raises
    ------
    InputError
        (a ``ValueError``) unknown parameter names, bad bounds or start, inconsistent sigma,
        no observations.
    """
    t0 = time.perf_counter()
    params = check_params(params, CALIBRATION_PARAMETERS)
    if not isinstance(material, Material):
        raise TypeError(f"material must be a Material, got {type(material).__name__}")
    options = SolverOptions() if options is None else options
    if not isinstance(options, SolverOptions):
        raise TypeError(f"options must be SolverOptions, got {type(options).__name__}")
    observations = list(observations)
    if not observations:
        raise InputError("observations is empty")
    for k, ob in enumerate(observations):
        if not isinstance(ob, _OBS_TYPES):
            raise TypeError(
                f"observations[{k}] must be a SurfaceFlow, ErfObservation or "
                f"TorqueObservation, got {type(ob).__name__}"
            )
    has = [ob.sigma is not None for ob in observations]
    if any(has) and not all(has):
        raise InputError(
            "give sigma for every observation or for none (observations "
            f"{[k for k, h in enumerate(has) if not h]} have none)"
        )
    if not any(has) and len({ob.kind for ob in observations}) > 1:
        raise InputError(
            "observations of different kinds (omega, lengths, torques) need sigma "
            "to be weighed against each other"
        )
    x0v = _vector("x0", x0, params, lambda p: getattr(material, p))
    if bounds is None or isinstance(bounds, Mapping):
        bd = {} if bounds is None else dict(bounds)
        bad = [k for k in bd if k not in params]
        if bad:
            raise InputError(
                f"bounds: key(s) {', '.join(map(repr, bad))} are not fitted parameters {params}"
            )
        lo = np.array([bd.get(p, DEFAULT_BOUNDS[p])[0] for p in params], dtype=float)
        hi = np.array([bd.get(p, DEFAULT_BOUNDS[p])[1] for p in params], dtype=float)
    else:
        lo = _vector("bounds[0]", bounds[0], params, None)
        hi = _vector("bounds[1]", bounds[1], params, None)
    for p, a, b, v in zip(params, lo, hi, x0v):
        if not (a < b):
            raise InputError(f"bounds of {p}: need lo < hi, got ({a}, {b})")
        if not (a <= v <= b):
            raise InputError(f"x0 of {p} = {v} is outside its bounds [{a}, {b}]")
    material_at_start = replace(material, **{p: float(v) for p, v in zip(params, x0v)})
    del material_at_start  # validates the start against the Material ranges
    scale = np.abs(x0v) if x_scale is None else np.asarray(x_scale, dtype=float)
    model = _Model(observations, params, material, options, warm_start, verbose)
    if start is not None:
        start = list(start)
        if len(start) != len(model.cells):
            raise InputError(
                f"start: one Solution (or None) per cell, {len(model.cells)} "
                f"cells, got {len(start)}"
            )
        for (cell, _), sol in zip(model.cells, start):
            if sol is not None:
                model.prev[_cell_key(cell)] = sol

    out = least_squares(
        lambda x: model.evaluate(x)[0],
        x0v,
        jac=lambda x: model.evaluate(x)[1],
        bounds=(lo, hi),
        x_scale=scale,
        method="trf",
        ftol=ftol,
        xtol=xtol,
        gtol=gtol,
        max_nfev=max_nfev,
    )
    r, J = model.evaluate(out.x)  # the final solutions (cached when out.x was evaluated last)
    m, n = r.size, len(params)
    JtJ = J.T @ J
    if model.weighted:
        sigma2 = 1.0
    elif m > n:
        sigma2 = float(r @ r) / (m - n)
    else:
        sigma2 = float("nan")
    try:
        cov = sigma2 * np.linalg.inv(JtJ)
    except np.linalg.LinAlgError:
        cov = np.full((n, n), np.inf)
    stderr = np.sqrt(np.abs(np.diag(cov)))
    with np.errstate(divide="ignore", invalid="ignore"):
        corr = cov / np.outer(stderr, stderr)
    D = np.sqrt(np.diag(JtJ))
    if np.all(D > 0):
        C = JtJ / np.outer(D, D)
        ev, V = np.linalg.eigh(C)
        cond = float(ev[-1] / ev[0]) if ev[0] > 0 else float("inf")
        # the weakest direction in relative parameter changes: dp_i/p_i = v_i / (D_i p_i)
        w = V[:, 0] / (D * np.abs(out.x))
        w /= np.linalg.norm(w)
        w *= np.sign(w[np.argmax(np.abs(w))])
    else:
        cond, w = float("inf"), (D == 0).astype(float)
    identifiable = True
    if n > 1 and cond > cond_bound:
        identifiable = False
        warnings.warn(
            f"the parameters {params} are not identifiable from these data: the "
            f"condition number of the scaled J^T J is {cond:.3g} > {cond_bound:g}; "
            f"the weakest direction is {_direction_text(params, w)}",
            IdentifiabilityWarning,
            stacklevel=2,
        )
    rel_err = stderr / np.abs(out.x)
    weak = [p for p, e in zip(params, rel_err) if not (e <= rel_error_bound)]
    if weak:
        identifiable = False
        warnings.warn(
            f"parameter(s) {weak} not determined by these data: relative standard "
            f"error {', '.join(f'{e:.3g}' for p, e in zip(params, rel_err) if p in weak)}"
            f" > {rel_error_bound:g}",
            IdentifiabilityWarning,
            stacklevel=2,
        )
    return CalibrationResult(
        params=params,
        x=out.x.copy(),
        fitted=dict(zip(params, map(float, out.x))),
        stderr=stderr,
        cov=cov,
        corr=corr,
        sigma2=sigma2,
        residuals=list(model.per_obs),
        model_values=list(model.per_obs_model),
        material=model.material_at(out.x),
        fun=r,
        jac=J,
        cost=0.5 * float(r @ r),
        condition_number=cond,
        weakest_direction=w,
        identifiable=identifiable,
        solves=model.solves,
        newton_iterations=model.newton,
        linear_solves=model.linear_solves,
        evaluations=len(model.history),
        nfev=int(out.nfev),
        njev=int(out.njev) if out.njev is not None else None,
        wall_time=time.perf_counter() - t0,
        success=bool(out.success),
        status=int(out.status),
        message=str(out.message),
        solutions=list(model.solutions),
        history=model.history,
        optimality=float(out.optimality),
        active_mask=out.active_mask,
    )


# ------------------------------------------------------------------ CSV
#: Columns of a surface-flow CSV file: name -> (required, meaning). SI units.
CSV_COLUMNS: dict[str, tuple[bool, str]] = {
    "H": (True, "fill height, m"),
    "d": (True, "grain diameter, m"),
    "r": (True, "radius of the measurement on the free surface, m"),
    "omega": (True, "measured normalized rotation rate, in [0, 1]"),
    "sigma": (False, "1-sigma uncertainty of omega, > 0 (all rows or none)"),
    "Ri": (False, "inner wall radius, m (default 0.065)"),
    "Rs": (False, "split radius, m (default 0.085)"),
    "Ro": (False, "outer wall radius, m (default 0.105)"),
    "Omega": (False, "rotation rate, rad/s (default 0.16)"),
    "h": (False, "element size, m (default 0.25 d)"),
    "form": (False, "fluidity form, pnas2013 or dynamic2014 (default pnas2013)"),
}


def load_surface_flows(path: str | Path) -> list[SurfaceFlow]:
    """Read measured surface flows from a CSV file.

    The first non-comment line is the header; lines starting with ``#`` and blank lines
    are skipped. Columns (:data:`CSV_COLUMNS`, any order, SI units): ``H``, ``d`` (m),
    ``r`` (m), ``omega`` (in [0, 1]) required; ``sigma`` (> 0), ``Ri``, ``Rs``, ``Ro`` (m),
    ``Omega`` (rad/s), ``h`` (m), ``form`` optional (an empty optional value takes the
    default). Rows with the same cell columns (all but r, omega, sigma) form one
    :class:`SurfaceFlow`, in the order of their first row.

    Raises
    ------
    InputError
        (a ``ValueError``) naming the line (of the file, 1-based) and the column: a missing or
        unknown column,
        a missing or non-numeric value, omega outside [0, 1], sigma <= 0, a radius outside
        [Ri, Ro], a bad form; or a file without data rows, or one that cannot be read.
    """
    path = Path(path)
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            numbered = [
                (k + 1, line)
                for k, line in enumerate(fh)
                if line.strip() and not line.lstrip().startswith("#")
            ]
    except OSError as err:
        raise InputError(f"{path}: cannot read the file: {err.strerror or err}") from None
    except UnicodeDecodeError as err:
        raise InputError(
            f"{path}: not a text (UTF-8) CSV file: {err.reason} at byte {err.start}"
        ) from None
    if not numbered:
        raise InputError(f"{path}: no header line")
    reader = csv.reader([line for _, line in numbered])
    rows = list(reader)
    header = [h.strip() for h in rows[0]]
    where = f"{path}, line {numbered[0][0]}"
    unknown = [h for h in header if h not in CSV_COLUMNS]
    if unknown:
        raise InputError(
            f"{where}: unknown column(s) {', '.join(map(repr, unknown))}; the "
            f"columns are {list(CSV_COLUMNS)}"
        )
    dup = sorted({h for h in header if header.count(h) > 1})
    if dup:
        raise InputError(f"{where}: duplicate column(s) {dup}")
    missing = [c for c, (req, _) in CSV_COLUMNS.items() if req and c not in header]
    if missing:
        raise InputError(f"{where}: missing column(s) {', '.join(map(repr, missing))}")
    if len(rows) < 2:
        raise InputError(f"{path}: no data rows")
    groups: dict = {}
    for (lineno, _), row in zip(numbered[1:], rows[1:]):
        if len(row) != len(header):
            raise InputError(
                f"{path}, line {lineno}: {len(row)} values, the header has {len(header)} columns"
            )
        vals: dict[str, Any] = {}  # the form's name or numbers
        for name, text in zip(header, row):
            text = text.strip()
            at = f"{path}, line {lineno}, column {name!r}"
            if text == "":
                if CSV_COLUMNS[name][0]:
                    raise InputError(f"{at}: missing value")
                continue
            if name == "form":
                if text not in FORMS:
                    raise InputError(f"{at}: form must be one of {FORMS}, got {text!r}")
                vals[name] = text
                continue
            try:
                v = float(text)
            except ValueError:
                raise InputError(f"{at}: {text!r} is not a number") from None
            if not math.isfinite(v):
                raise InputError(f"{at}: {text!r} is not finite")
            if name == "omega" and not (0.0 <= v <= 1.0):
                raise InputError(f"{at}: omega = {v!r} is outside [0, 1]")
            if name in ("H", "d", "sigma", "Rs", "Ro", "Omega", "h") and not v > 0:
                raise InputError(f"{at}: {name} = {v!r} must be > 0")
            if name == "Ri" and v < 0:
                raise InputError(f"{at}: Ri = {v!r} must be >= 0")
            vals[name] = v
        Ri = vals.get("Ri", _CELL_DEFAULTS["Ri"])
        Ro = vals.get("Ro", _CELL_DEFAULTS["Ro"])
        if not (Ri <= vals["r"] <= Ro):
            raise InputError(
                f"{path}, line {lineno}, column 'r': r = {vals['r']!r} m is "
                f"outside the cell [Ri, Ro] = [{Ri!r}, {Ro!r}] m"
            )
        cell = {k: v for k, v in vals.items() if k not in ("r", "omega", "sigma")}
        g = groups.setdefault(
            _cell_key(cell), {"cell": cell, "r": [], "omega": [], "sigma": [], "lines": []}
        )
        g["r"].append(vals["r"])
        g["omega"].append(vals["omega"])
        g["sigma"].append(vals.get("sigma"))
        g["lines"].append(lineno)
    out = []
    for g in groups.values():
        sig = g["sigma"]
        if any(s is None for s in sig) and not all(s is None for s in sig):
            k = next(i for i, s in enumerate(sig) if s is None)
            raise InputError(
                f"{path}, line {g['lines'][k]}, column 'sigma': missing value "
                "(sigma must be given on all rows of a cell or on none)"
            )
        out.append(
            SurfaceFlow(
                cell=g["cell"],
                r=np.array(g["r"]),
                omega=np.array(g["omega"]),
                sigma=None if sig[0] is None else np.array(sig),
            )
        )
    return out


# ------------------------------------------------------------------ report and plot
def _obs_record(
    ob: SurfaceFlow | ErfObservation | TorqueObservation,
    res: np.ndarray,
    model_values: np.ndarray,
) -> dict:
    rec = {
        "kind": type(ob).__name__,
        "cell": dict(ob.cell),
        "labels": ob.labels(),
        "measured": ob.measured,
        "model": model_values,
        "sigma": None if ob.sigma is None else np.asarray(ob.sigma, dtype=float),
        "residual": res,
    }
    if isinstance(ob, SurfaceFlow):
        rec["r_m"] = ob.r
    return rec


def calibration_report(fit: CalibrationResult, observations: Sequence) -> dict:
    """A JSON-ready summary of a fit (numpy values; write it with
    :func:`granular_fluidity.solution.to_jsonable` or the CLI).

    Parameters
    ----------
    fit : CalibrationResult
        The result of :func:`calibrate` on ``observations``.
    observations : sequence
        The observations the fit was made with, in the same order.

    Returns
    -------
    dict
        ``params``; ``fitted`` and ``stderr`` ({name: value}, SI units), ``relative_stderr``;
        ``correlation`` and ``covariance`` (lists of rows, in the order of ``params``);
        ``condition_number``, ``weakest_direction`` ({name: component}), ``identifiable``;
        ``cost`` (half the sum of squared weighted residuals), ``sigma2``, ``weighted``;
        ``solves``, ``newton_iterations``, ``linear_solves``, ``evaluations``,
        ``wall_time_s``, ``success``, ``message``; ``material`` (every field of the fitted
        material); ``observations`` (one dict per observation: ``kind``, ``cell`` (SI),
        ``labels``, ``measured``, ``model`` (the fitted model's values), ``sigma``,
        ``residual`` (as fitted: ``(model - measured) / sigma``, or ``model - measured``
        without sigma) and, for surface flows, ``r_m``); ``history`` (x and cost per
        evaluation).
    """
    observations = list(observations)
    if len(observations) != len(fit.residuals):
        raise InputError(
            f"observations: {len(observations)} given, the fit was made with {len(fit.residuals)}"
        )
    from dataclasses import asdict

    p = list(fit.params)
    return {
        "params": p,
        "fitted": dict(fit.fitted),
        "stderr": dict(zip(p, map(float, fit.stderr))),
        "relative_stderr": dict(zip(p, (float(e / abs(v)) for e, v in zip(fit.stderr, fit.x)))),
        "correlation": np.asarray(fit.corr).tolist(),
        "covariance": np.asarray(fit.cov).tolist(),
        "condition_number": fit.condition_number,
        "weakest_direction": dict(zip(p, map(float, fit.weakest_direction))),
        "identifiable": fit.identifiable,
        "cost": fit.cost,
        "sigma2": fit.sigma2,
        "weighted": observations[0].sigma is not None,
        "solves": fit.solves,
        "newton_iterations": fit.newton_iterations,
        "linear_solves": fit.linear_solves,
        "evaluations": fit.evaluations,
        "wall_time_s": fit.wall_time,
        "success": fit.success,
        "message": fit.message,
        "material": asdict(fit.material),
        "observations": [
            _obs_record(ob, r, m) for ob, r, m in zip(observations, fit.residuals, fit.model_values)
        ],
        "history": fit.history,
    }


def _cell_label(cell: Mapping) -> str:
    text = f"H = {cell['H'] * 1e3:g} mm, d = {cell['d'] * 1e3:g} mm"
    extra = [f"{k} = {cell[k] * 1e3:g} mm" for k in ("Ri", "Rs", "Ro") if k in cell]
    return ", ".join([text, *extra])


def plot_calibration(
    fit: CalibrationResult, observations: Sequence, *, title: str | None = None
) -> matplotlib.figure.Figure:
    """The measured surface flows against the fitted model, and the residuals.

    Top: each :class:`SurfaceFlow` (points, with 1-sigma error bars when given) and the
    fitted model's surface flow omega(r, H) on the final solution of its cell (line); bottom:
    model - measured at the data radii. Other observation kinds are not drawn.

    Parameters
    ----------
    fit : CalibrationResult
        The result of :func:`calibrate` on ``observations``.
    observations : sequence
        The observations of the fit, in the same order (at least one SurfaceFlow).
    title : str, optional
        Title of the top panel (default: the fitted values with their standard errors).

    Returns
    -------
    matplotlib.figure.Figure
    """
    from .plotting import figure_grid

    observations = list(observations)
    if len(observations) != len(fit.residuals):
        raise InputError(
            f"observations: {len(observations)} given, the fit was made with {len(fit.residuals)}"
        )
    flows = [(k, ob) for k, ob in enumerate(observations) if isinstance(ob, SurfaceFlow)]
    if not flows:
        raise InputError("plot_calibration draws surface flows: the observations have none")
    # the final solutions are in the order of each cell's first appearance
    keys = list(dict.fromkeys(_cell_key(ob.cell) for ob in observations))
    sol_of = dict(zip(keys, fit.solutions))
    fig, axes = figure_grid(
        2, 1, figsize=(7.0, 6.5), sharex=True, gridspec_kw={"height_ratios": [3, 1.3]}
    )
    top, bottom = axes[0, 0], axes[1, 0]
    for n, (k, ob) in enumerate(flows):
        color = f"C{n % 10}"
        label = _cell_label(ob.cell)
        sol = sol_of.get(_cell_key(ob.cell))
        if sol is not None:
            rs, oms = sol.surface_profile()
            top.plot(rs * 1e3, oms, "-", color=color, lw=1.4)
        diff = np.asarray(fit.model_values[k]) - ob.omega
        if ob.sigma is None:
            top.plot(ob.r * 1e3, ob.omega, "o", ms=3.5, color=color, label=label)
            bottom.plot(ob.r * 1e3, diff, "o", ms=3.5, color=color)
        else:
            top.errorbar(
                ob.r * 1e3,
                ob.omega,
                yerr=ob.sigma,
                fmt="o",
                ms=3.5,
                color=color,
                capsize=2,
                lw=0.8,
                label=label,
            )
            bottom.errorbar(
                ob.r * 1e3, diff, yerr=ob.sigma, fmt="o", ms=3.5, color=color, capsize=2, lw=0.8
            )
    top.plot([], [], "-", color="0.3", label="fitted model")
    bottom.axhline(0.0, color="0.3", lw=0.8)
    if title is None:
        title = "fit: " + ", ".join(
            f"{p} = {v:.4g} ± {e:.2g}" for p, v, e in zip(fit.params, fit.x, fit.stderr)
        )
    top.set_title(title, loc="left", fontsize=10)
    top.set_ylabel(r"surface flow $\omega(r, H)$")
    top.legend(fontsize=8, loc="upper left")
    bottom.set_xlabel("r (mm)")
    bottom.set_ylabel("model − data")
    return fig


def calibrate_csv(
    path: str | Path,
    params: Sequence[str] = ("A",),
    *,
    material: Material = GLASS_BEADS,
    options: SolverOptions | None = None,
    h_over_d: float | None = None,
    form: str | None = None,
    max_nfev: int = 50,
    out_dir: str | Path | None = None,
    verbose: bool = True,
) -> tuple[CalibrationResult, list, list[Path]]:
    """Load surface flows from a CSV file, fit ``params`` and write the results (the work
    of ``granular-fluidity calibrate``).

    Parameters
    ----------
    path : str or Path
        CSV file (:func:`load_surface_flows`).
    params : sequence of str
        Parameters to fit (:data:`CALIBRATION_PARAMETERS`).
    material : Material
        Start values of the fitted parameters and values of the others.
    options : SolverOptions, optional
        Solver options of every solve.
    h_over_d : float, optional
        Element size in grain diameters for the cells whose rows give no ``h`` (default:
        the solver's, 0.25 d).
    form : str, optional
        Fluidity form for the cells whose rows give no ``form`` (default pnas2013).
    max_nfev : int
        Maximum number of evaluations of the residuals (each solves every cell).
    out_dir : str or Path, optional
        Write ``calibration_<csv stem>.json`` (:func:`calibration_report`) and
        ``calibration_<csv stem>.png`` (:func:`plot_calibration`) there.
    verbose : bool
        Print one line per evaluation.

    Returns
    -------
    (CalibrationResult, list of SurfaceFlow, list of Path)
        The fit, the observations as fitted (with the defaults applied to their cells) and
        the files written.
    """
    path = Path(path)
    obs = load_surface_flows(path)
    if h_over_d is not None and not (math.isfinite(h_over_d) and h_over_d > 0):
        raise InputError(f"h_over_d must be a finite number > 0, got {h_over_d!r}")
    if form is not None and form not in FORMS:
        raise InputError(f"form must be one of {FORMS}, got {form!r}")
    fixed = []
    for ob in obs:
        cell = dict(ob.cell)
        if h_over_d is not None and "h" not in cell:
            cell["h"] = h_over_d * cell["d"]
        if form is not None and "form" not in cell:
            cell["form"] = form
        fixed.append(SurfaceFlow(cell=cell, r=ob.r, omega=ob.omega, sigma=ob.sigma))
    fit = calibrate(
        fixed, params, material=material, options=options, max_nfev=max_nfev, verbose=verbose
    )
    written: list[Path] = []
    if out_dir is not None:
        import json

        from .solution import to_jsonable

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        stem = f"calibration_{path.stem}"
        report = calibration_report(fit, fixed)
        report["data_file"] = str(path)
        (out / f"{stem}.json").write_text(
            json.dumps(to_jsonable(report), indent=2, allow_nan=False)
        )
        fig = plot_calibration(
            fit,
            fixed,
            title=f"{path.name}: "
            + ", ".join(
                f"{p} = {v:.4g} ± {e:.2g}" for p, v, e in zip(fit.params, fit.x, fit.stderr)
            ),
        )
        fig.savefig(out / f"{stem}.png", dpi=130, bbox_inches="tight")
        written = [out / f"{stem}.json", out / f"{stem}.png"]
    return fit, fixed, written
