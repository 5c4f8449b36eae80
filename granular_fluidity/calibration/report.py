"""Report and plot of a calibration, and the work of ``granular-fluidity calibrate``.

* :func:`calibration_report`: a JSON-ready summary of a fit of
  :func:`~granular_fluidity.calibration.calibrate.calibrate` (fitted values, errors, correlations,
  identifiability, cost, and every observation with the model's values and residuals);
* :func:`plot_calibration`: the measured surface flows against the fitted model, and the
  residuals (matplotlib is imported only when it draws);
* :func:`calibrate_csv`: surface flows, and torques, from a CSV file
  (:func:`~granular_fluidity.calibration.observations.load_surface_flows`) fitted, and the report
  and plot written.

This module imports :mod:`granular_fluidity.calibration.calibrate` (the fit) and
:mod:`granular_fluidity.calibration.observations` (the data); neither imports it.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .._validate import InputError
from ..model.materials import GLASS_BEADS, Material
from ..model.rheology import FORMS
from ..solve.options import SolverOptions
from .calibrate import CalibrationResult, calibrate
from .observations import (
    ErfObservation,
    SurfaceFlow,
    TorqueObservation,
    cell_key,
    load_surface_flows,
)

if TYPE_CHECKING:  # matplotlib is imported by plot_calibration only, when it draws
    import matplotlib.figure

__all__ = [
    "calibration_report",
    "plot_calibration",
    "calibrate_csv",
]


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
    :func:`granular_fluidity.results.solution.to_jsonable` or the CLI).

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
        ``condition_number``, ``weakest_direction`` ({name: component}), ``identifiable``
        and ``identifiability_problems`` (why not, empty when identifiable);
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
        "identifiability_problems": list(fit.identifiability_problems),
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
        "material": dataclasses.asdict(fit.material),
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
    from ..plotting.axes import figure_grid

    observations = list(observations)
    if len(observations) != len(fit.residuals):
        raise InputError(
            f"observations: {len(observations)} given, the fit was made with {len(fit.residuals)}"
        )
    flows = [(k, ob) for k, ob in enumerate(observations) if isinstance(ob, SurfaceFlow)]
    if not flows:
        raise InputError("plot_calibration draws surface flows: the observations have none")
    # the final solutions are in the order of each cell's first appearance
    keys = list(dict.fromkeys(cell_key(ob.cell) for ob in observations))
    sol_of = dict(zip(keys, fit.solutions))
    fig, axes = figure_grid(
        2, 1, figsize=(7.0, 6.5), sharex=True, gridspec_kw={"height_ratios": [3, 1.3]}
    )
    top, bottom = axes[0, 0], axes[1, 0]
    for n, (k, ob) in enumerate(flows):
        color = f"C{n % 10}"
        label = _cell_label(ob.cell)
        sol = sol_of.get(cell_key(ob.cell))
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


def _check_out_dir(out: Path) -> None:
    """Refuse an output directory that cannot be made or written, without making it."""
    if out.exists() and not out.is_dir():
        raise InputError(f"out_dir {str(out)!r} exists and is not a directory")
    base = out
    while not base.exists() and base != base.parent:
        base = base.parent
    if not base.is_dir():
        raise InputError(f"out_dir {str(out)!r}: {str(base)!r} is not a directory")
    if not os.access(base, os.W_OK | os.X_OK):
        raise InputError(f"out_dir {str(out)!r}: {str(base)!r} is not writable")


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
    """Load surface flows (and torques) from a CSV file, fit ``params`` and write the
    results (the work of ``granular-fluidity calibrate``).

    The input (the file, ``params``, ``h_over_d``, ``form``, ``out_dir`` and the checks
    :func:`calibrate` makes before it solves) is checked before anything is written:
    ``out_dir`` is made only after the fit, so a bad input leaves no file or directory.
    A fit that is not identifiable (``fit.identifiable`` False, see
    :mod:`granular_fluidity.calibration.calibrate`) is written like any other; its report
    says ``"identifiable": false`` and why.

    Parameters
    ----------
    path : str or Path
        CSV file (:func:`load_surface_flows`: surface flows, and optionally one torque per
        cell).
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
        ``calibration_<csv stem>.png`` (:func:`plot_calibration`) there, making the
        directory (and its parents) after the fit.
    verbose : bool
        Print one line per evaluation.

    Returns
    -------
    (CalibrationResult, list of SurfaceFlow and TorqueObservation, list of Path)
        The fit, the observations as fitted (with the defaults applied to their cells) and
        the files written.

    Raises
    ------
    InputError
        (a ``ValueError``) a bad file (:func:`load_surface_flows`), ``h_over_d`` or
        ``form``; an ``out_dir`` that is a file or whose nearest existing parent is not a
        writable directory; any input :func:`calibrate` refuses.
    """
    path = Path(path)
    obs = load_surface_flows(path)
    if h_over_d is not None and not (math.isfinite(h_over_d) and h_over_d > 0):
        raise InputError(f"h_over_d must be a finite number > 0, got {h_over_d!r}")
    if form is not None and form not in FORMS:
        raise InputError(f"form must be one of {FORMS}, got {form!r}")
    out = None if out_dir is None else Path(out_dir)
    if out is not None:
        _check_out_dir(out)
    fixed = []
    for ob in obs:
        cell = dict(ob.cell)
        if h_over_d is not None and "h" not in cell:
            cell["h"] = h_over_d * cell["d"]
        if form is not None and "form" not in cell:
            cell["form"] = form
        fixed.append(dataclasses.replace(ob, cell=cell))
    fit = calibrate(
        fixed, params, material=material, options=options, max_nfev=max_nfev, verbose=verbose
    )
    written: list[Path] = []
    if out is not None:
        from .._records import write_record

        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise InputError(
                f"out_dir {str(out)!r}: cannot create the directory: {err.strerror or err}"
            ) from err
        stem = f"calibration_{path.stem}"
        report = calibration_report(fit, fixed)
        report["data_file"] = str(path)
        write_record(out / f"{stem}.json", report)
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
