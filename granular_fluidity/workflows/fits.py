"""Power-law fits of the shear-band width against the fill height (Fig. 2):
:func:`fit_power_law` of any points, :func:`scaling_fit` of sweep records by grain size."""

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .._validate import (
    check_real,
    check_sequence,
)

__all__ = ["fit_power_law", "scaling_fit"]


def fit_power_law(
    x: Sequence[float] | np.ndarray, y: Sequence[float] | np.ndarray
) -> tuple[float, float]:
    """Least-squares fit of ``y = prefactor * x**alpha`` in log-log; returns
    ``(alpha, prefactor)``. ``x`` and ``y`` are positive and finite, of the same length,
    with at least two distinct ``x``."""
    xa = np.asarray([check_real("x", v) for v in check_sequence("x", x)], dtype=float)
    ya = np.asarray([check_real("y", v) for v in check_sequence("y", y)], dtype=float)
    if xa.size != ya.size:
        raise ValueError(f"x and y must have the same length, got {xa.size} and {ya.size}")
    for name, a in (("x", xa), ("y", ya)):
        if np.any(a <= 0):
            raise ValueError(f"{name} must be > 0 for a log-log fit, got {a[a <= 0][0]!r}")
    if np.unique(xa).size < 2:
        raise ValueError(f"x must have at least two distinct values, got {xa.tolist()!r}")
    alpha, logc = np.polyfit(np.log(xa), np.log(ya), 1)
    return float(alpha), float(np.exp(logc))


def _fit_group(points: list[tuple[float, float]]) -> dict[str, Any]:
    x = [p[0] for p in points]
    y = [p[1] for p in points]
    if len(set(x)) < 2:
        return {"alpha": None, "prefactor": None, "n": len(points)}
    alpha, pref = fit_power_law(x, y)
    return {"alpha": alpha, "prefactor": pref, "n": len(points)}


def scaling_fit(records: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Fit ``W/d = prefactor (H/d)^alpha`` over the converged records of :func:`sweep`.

    Returns ``{"per_d": {d_m: fit}, "all": fit}`` where each fit is
    ``{"alpha", "prefactor", "n"}`` (``alpha`` and ``prefactor`` None when fewer than two
    distinct H/d are available). Records that did not converge, or lack a positive finite
    ``W_m``, ``H_m`` or ``d_m``, are left out."""
    groups: dict[float, list] = {}
    pooled = []
    for rec in records:
        if not isinstance(rec, Mapping):
            raise TypeError(f"records must be dicts, got {type(rec).__name__}")
        if rec.get("converged") is not True:
            continue
        try:
            d, H, W = (float(rec[k]) for k in ("d_m", "H_m", "W_m"))
        except (KeyError, TypeError, ValueError):
            continue
        if not all(math.isfinite(v) and v > 0 for v in (d, H, W)):
            continue
        groups.setdefault(d, []).append((H / d, W / d))
        pooled.append((H / d, W / d))
    return {
        "per_d": {d: _fit_group(pts) for d, pts in sorted(groups.items())},
        "all": _fit_group(pooled),
    }
