"""The paper's Eq. 5: the surface flow of a split-bottom cell fitted by an error function."""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from scipy.optimize import curve_fit
from scipy.special import erf

__all__ = ["ErfFit", "fit_erf"]


@dataclass(frozen=True)
class ErfFit:
    """Fit of the surface flow to Eq. 5, ``omega = 1/2 + 1/2 erf((r - R_c) / W)``.

    ``R_c`` and ``W`` in m; ``max_misfit`` is the largest absolute difference between the nodal
    surface flow and the fitted curve (dimensionless, the paper's criterion is 0.01)."""

    R_c: float
    W: float
    max_misfit: float


def _erf_model(r: np.ndarray, Rc: float, W: float) -> np.ndarray:
    return 0.5 + 0.5 * erf((r - Rc) / W)


def fit_erf(r: np.ndarray, omega: np.ndarray) -> ErfFit:
    """Least-squares fit of a surface flow ``omega(r)`` (``r`` in m, increasing) to the paper's
    Eq. 5, ``omega = 1/2 + 1/2 erf((r - R_c)/W)``."""
    r = np.asarray(r, dtype=float)
    om = np.asarray(omega, dtype=float)
    # start: the centre where omega crosses 1/2, the width from the 0.16..0.84 spread
    Rc0 = float(np.interp(0.5, om, r)) if np.all(np.diff(om) >= -1e-12) else float(np.mean(r))
    spread = np.interp([0.16, 0.84], om, r) if np.all(np.diff(om) >= -1e-12) else [r[0], r[-1]]
    W0 = max(float(spread[1] - spread[0]) / 1.4, 1e-3 * (r[-1] - r[0]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        p, _ = curve_fit(_erf_model, r, om, p0=[Rc0, W0], maxfev=10000)
    Rc, W = float(p[0]), abs(float(p[1]))
    misfit = float(np.max(np.abs(_erf_model(r, Rc, W) - om)))
    return ErfFit(R_c=Rc, W=W, max_misfit=misfit)
