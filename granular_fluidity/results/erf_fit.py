"""The paper's Eq. 5: the surface flow of a split-bottom cell fitted by an error function."""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from scipy.optimize import curve_fit
from scipy.special import erf

__all__ = ["BAND_MESSAGE", "ErfFit", "fit_erf", "no_band"]


#: The ``message`` of an :class:`ErfFit` of a surface that has a band.
BAND_MESSAGE = "the surface flow crosses 1/2 and the fitted centre lies on the surface"


@dataclass(frozen=True)
class ErfFit:
    """Fit of the surface flow to Eq. 5, ``omega = 1/2 + 1/2 erf((r - R_c) / W)``.

    ``R_c`` and ``W`` in m; ``max_misfit`` is the largest absolute difference between the nodal
    surface flow and the fitted curve (dimensionless, the paper's criterion is 0.01).

    ``success`` says whether the surface has the band that Eq. 5 describes: the surface flow
    crosses 1/2 and the fitted centre lies on the surface. Where it does not (a deep cell whose
    whole surface turns with the outer wall, omega from 0.94 to 1, say), ``message`` says why,
    and ``R_c`` and ``W`` are the least-squares parameters of a curve that describes no band:
    measured, two solves of such a cell whose omega_p agree to 4e-13 gave W = 0.088 and
    0.106 mm."""

    R_c: float
    W: float
    max_misfit: float
    success: bool = True
    message: str = BAND_MESSAGE


def _erf_model(r: np.ndarray, Rc: float, W: float) -> np.ndarray:
    return 0.5 + 0.5 * erf((r - Rc) / W)


def fit_erf(r: np.ndarray, omega: np.ndarray) -> ErfFit:
    """Least-squares fit of a surface flow ``omega(r)`` (``r`` in m, increasing) to the paper's
    Eq. 5, ``omega = 1/2 + 1/2 erf((r - R_c)/W)``. The result's ``success`` is False, with a
    ``message``, where the surface has no band (see :class:`ErfFit`); how well a band is an
    erf is ``max_misfit``, judged separately."""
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
    why = no_band(r, om, Rc)
    if why is None:
        return ErfFit(R_c=Rc, W=W, max_misfit=misfit)
    return ErfFit(R_c=Rc, W=W, max_misfit=misfit, success=False, message=why)


def no_band(r: np.ndarray, omega: np.ndarray, R_c: float) -> str | None:
    """Why a surface flow ``omega(r)`` (``r`` in m, increasing) with the erf centre ``R_c`` (m)
    has no band for Eq. 5 to describe, or None if it has one: omega must cross 1/2, and
    ``R_c`` lie on the surface (the test behind ``ErfFit.success``)."""
    lo, hi = float(np.min(omega)), float(np.max(omega))
    if not lo < 0.5 < hi:
        return (
            f"no band at the surface: omega runs from {lo:.4g} to {hi:.4g} and does not cross 1/2"
        )
    if not r[0] <= R_c <= r[-1]:
        return (
            f"the fitted centre R_c = {R_c * 1e3:.4g} mm lies off the surface "
            f"(r from {r[0] * 1e3:.4g} to {r[-1] * 1e3:.4g} mm)"
        )
    return None
