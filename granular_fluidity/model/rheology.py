"""Pointwise physics of the nonlocal granular fluidity model (all arrays, SI units).

Notation (Henann & Kamrin 2013):

* ``mu``  stress ratio tau/P (dimensionless)
* ``P``   pressure, Pa
* ``g``   granular fluidity gamma_dot/mu, 1/s
* ``d``   grain diameter, m

The fluidity equation is written as ``A^2 d^2 lap(g) = F(g, mu, P)`` with two choices of F:

``"pnas2013"`` (the paper's Eq. 3 times xi^2, the default)
    ``F = |mu - mu_s| (g - g_loc(mu, P))``
``"dynamic2014"`` (steady state of Henann & Kamrin's 2014 dynamic equation)
    ``F = (mu_s - mu) g + b sqrt(rho_s d^2 / P) mu g^2``

Both have ``g = g_loc`` as the homogeneous solution for mu > mu_s and ``g = 0`` for
mu <= mu_s. The solver works with ``s = ln g`` and the divided source ``f = F / g``; the
functions here return it together with its exact derivatives ``df/ds`` (= g df/dg at fixed mu)
and ``df/dmu`` (at fixed g). Every function is vectorized over numpy arrays.

The ratio cap (a continuation device of the solver, never part of the answer)
------------------------------------------------------------------------------
Divided by g, the pnas2013 source is ``|mu - mu_s| (1 - rho)`` with ``rho = g_loc / g``. Far
from the solution, where a point of a nearly rigid region (g many decades below g_loc)
strays above mu_s, rho reaches 1e10 and more: one such point dominates a Newton step's
residual, and the damped Newton iteration crawls. With
``ratio_cap = K`` the ratio is replaced by the saturating ``rho_K = rho / (1 + rho / K)``,
which equals rho to O(rho / K) where rho << K and stays below K (K > 1, so that the capped
source still has the root rho_K = 1 above mu_s). The solver solves the capped problems, for
increasing K, and then the exact one (``ratio_cap=None``, the default everywhere):
the cap changes the path to the solution, not the solution. It has no effect on the
dynamic2014 form, whose source has no 1/g term.
"""

from __future__ import annotations

import numpy as np

from .materials import Material

#: A pointwise argument: a number or an array (the arguments broadcast together).
Field = np.ndarray | float

__all__ = [
    "FORMS",
    "g_loc",
    "dg_loc_dmu",
    "xi",
    "inertial_number",
    "inertial_rate",
    "local_fluidity",
    "source",
    "source_over_g",
    "source_over_g_magnitude",
    "ratio_cap_change",
]

#: The fluidity forms the package implements.
FORMS: tuple[str, ...] = ("pnas2013", "dynamic2014")


def inertial_rate(P: Field, mat: Material, d: float) -> np.ndarray:
    """The inertial rate ``sqrt(P / (rho_s d^2))`` in 1/s at pressure ``P`` (Pa, clipped at 0)
    and grain diameter ``d`` (m)."""
    return np.sqrt(np.maximum(P, 0.0) / (mat.rho_s * d * d))


def g_loc(mu: Field, P: Field, mat: Material, d: float) -> np.ndarray:
    """Local fluidity of Eq. 1 divided by mu, in 1/s.

    ``g_loc = sqrt(P / (rho_s d^2)) (mu - mu_s) / (b mu)`` for ``mu > mu_s``, else 0.
    """
    mu = np.asarray(mu, dtype=float)
    excess = np.maximum(mu - mat.mu_s, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(excess > 0.0, inertial_rate(P, mat, d) * excess / (mat.b * mu), 0.0)
    return out


def dg_loc_dmu(mu: Field, P: Field, mat: Material, d: float) -> np.ndarray:
    """Derivative of :func:`g_loc` with respect to mu at fixed P, in 1/s."""
    mu = np.asarray(mu, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(mu > mat.mu_s, inertial_rate(P, mat, d) * mat.mu_s / (mat.b * mu * mu), 0.0)
    return out


def xi(mu: Field, mat: Material, d: float) -> np.ndarray:
    """Cooperativity length of Eq. 4, ``A d / sqrt|mu - mu_s|``, in m (inf at mu = mu_s)."""
    with np.errstate(divide="ignore"):
        return mat.A * d / np.sqrt(np.abs(np.asarray(mu, dtype=float) - mat.mu_s))


def inertial_number(gamma_dot: Field, P: Field, mat: Material, d: float) -> np.ndarray:
    """Inertial number ``I = gamma_dot sqrt(rho_s d^2 / P)`` (dimensionless; inf where P = 0
    and gamma_dot > 0, nan where both vanish)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return (
            np.asarray(gamma_dot, dtype=float) * d * np.sqrt(mat.rho_s / np.asarray(P, dtype=float))
        )


def local_fluidity(gamma_dot: Field, P: Field, mat: Material, d: float) -> np.ndarray:
    """Fluidity ``g = gamma_dot / mu`` of the local law ``mu = mu_s + b I`` at the shear rate
    ``gamma_dot`` (1/s) and pressure ``P`` (Pa), in 1/s: the homogeneous solution of both
    forms for that flow (``g = g_loc(gamma_dot / g, P)``).

    ``g = gamma_dot sqrt(P / (rho_s d^2)) / (mu_s sqrt(P / (rho_s d^2)) + b gamma_dot)``,
    which is 0 where gamma_dot = 0 or P = 0."""
    gd = np.asarray(gamma_dot, dtype=float)
    rate = inertial_rate(P, mat, d)
    den = mat.mu_s * rate + mat.b * gd
    num = gd * rate
    return np.divide(num, den, out=np.zeros(np.broadcast(num, den).shape), where=den > 0)


def source(
    form: str, g: Field, mu: Field, P: Field, mat: Material, d: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Right-hand side F of ``A^2 d^2 lap(g) = F`` and its derivatives.

    Returns ``(F, dF/dg, dF/dmu)`` in units of 1/s, 1 and 1/s (derivatives at fixed P).
    """
    g = np.asarray(g, dtype=float)
    mu = np.asarray(mu, dtype=float)
    x = mu - mat.mu_s
    if form == "pnas2013":
        gl = g_loc(mu, P, mat, d)
        F = np.abs(x) * (g - gl)
        dF_dg = np.abs(x)
        dF_dmu = np.sign(x) * (g - gl) - np.abs(x) * dg_loc_dmu(mu, P, mat, d)
    elif form == "dynamic2014":
        k = mat.b / inertial_rate(P, mat, d)
        F = -x * g + k * mu * g * g
        dF_dg = -x + 2.0 * k * mu * g
        dF_dmu = -g + k * g * g
    else:
        raise ValueError(f"form must be one of {FORMS}, got {form!r}")
    return F, dF_dg, dF_dmu


def _capped(
    gl: np.ndarray, g: np.ndarray, ratio_cap: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The saturated ratio ``rho_K = rho / (1 + rho / K)`` of ``rho = gl / g`` (module
    docstring), written ``K gl / (K g + gl)`` so that it stays finite (= K) where g underflows
    to 0, and its derivatives: returns ``(rho_K, -d rho_K / ds, d rho_K / d gl)``, with
    ``-d rho_K/ds = K^2 g gl / (K g + gl)^2`` and ``d rho_K/d gl = K^2 g / (K g + gl)^2``
    (0 where g = gl = 0, the limit along gl = 0)."""
    K = float(ratio_cap)
    den = K * g + gl
    pos = den > 0.0
    safe = np.where(pos, den, 1.0)
    ratio = np.where(pos, K * gl / safe, 0.0)
    w = np.where(pos, K * K * g / (safe * safe), 0.0)
    return ratio, w * gl, w


def source_over_g(
    form: str,
    g: Field,
    mu: Field,
    P: Field,
    mat: Material,
    d: float,
    ratio_cap: float | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Divided source ``f = F/g`` used with the unknown ``s = ln g``, and its derivatives.

    Returns ``(f, df/ds, df/dmu)`` where ``df/ds = g * d(F/g)/dg`` at fixed mu and P.
    Computed without forming F, so it stays finite for g down to the smallest positive float.
    ``ratio_cap`` (pnas2013 only, > 1, or None for the exact source) replaces
    ``g_loc / g`` by its saturating version (module docstring), which stays finite where g
    underflows to 0. Units: 1, 1, 1.
    """
    g = np.asarray(g, dtype=float)
    mu = np.asarray(mu, dtype=float)
    x = mu - mat.mu_s
    if form == "pnas2013" and ratio_cap is not None:
        gl = g_loc(mu, P, mat, d)
        ratio, r_s, r_gl = _capped(gl, g, ratio_cap)
        f = np.abs(x) * (1.0 - ratio)
        df_ds = np.abs(x) * r_s
        df_dmu = np.sign(x) * (1.0 - ratio) - np.abs(x) * r_gl * dg_loc_dmu(mu, P, mat, d)
    elif form == "pnas2013":
        gl = g_loc(mu, P, mat, d)
        ratio = gl / g
        f = np.abs(x) * (1.0 - ratio)
        df_ds = np.abs(x) * ratio
        df_dmu = np.sign(x) * (1.0 - ratio) - np.abs(x) * dg_loc_dmu(mu, P, mat, d) / g
    elif form == "dynamic2014":
        k = mat.b / inertial_rate(P, mat, d)
        f = -x + k * mu * g
        df_ds = k * mu * g
        df_dmu = -1.0 + k * g
    else:
        raise ValueError(f"form must be one of {FORMS}, got {form!r}")
    return f, df_ds, df_dmu


def ratio_cap_change(
    g: Field, mu: Field, P: Field, mat: Material, d: float, ratio_cap: float
) -> np.ndarray:
    """How much the cap ``K = ratio_cap`` changes the ratio ``rho = g_loc/g`` (module
    docstring): ``1 - rho_K / rho = rho / (K + rho)``, written ``g_loc / (K g + g_loc)`` so
    that it stays finite where g underflows (-> 1); 0 where g_loc = 0 (at or below mu_s).
    Between 0 (the cap inactive) and 1: the capped ratio ``rho_K`` over K. Dimensionless."""
    K = float(ratio_cap)
    return _capped(g_loc(mu, P, mat, d), np.asarray(g, dtype=float), K)[0] / K


def source_over_g_magnitude(
    form: str,
    g: Field,
    mu: Field,
    P: Field,
    mat: Material,
    d: float,
    ratio_cap: float | None = None,
) -> np.ndarray:
    """Size of the terms that make up ``f = F/g`` (the sum of their absolute values).

    ``|mu - mu_s| (1 + g_loc/g)`` for pnas2013 (with the capped ratio for a ``ratio_cap``,
    see :func:`source_over_g`) and ``|mu - mu_s| + b sqrt(rho_s d^2/P) mu g`` for
    dynamic2014. Unlike ``|f|`` it does not vanish at a homogeneous solution, so it is the
    right scale for a relative residual. Dimensionless.
    """
    g = np.asarray(g, dtype=float)
    mu = np.asarray(mu, dtype=float)
    x = np.abs(mu - mat.mu_s)
    if form == "pnas2013" and ratio_cap is not None:
        return x * (1.0 + _capped(g_loc(mu, P, mat, d), g, ratio_cap)[0])
    if form == "pnas2013":
        return x * (1.0 + g_loc(mu, P, mat, d) / g)
    if form == "dynamic2014":
        return x + mat.b / inertial_rate(P, mat, d) * mu * g
    raise ValueError(f"form must be one of {FORMS}, got {form!r}")


# ------------------------------------------------------------------ parameter derivatives
#: The arguments :func:`source_over_g_parameter_derivatives` differentiates with respect to:
#: the material parameters that enter the pointwise source (A enters only the diffusion term),
#: the grain diameter, and the pressure.
SOURCE_PARAMETERS: tuple[str, ...] = ("mu_s", "b", "rho_s", "d", "P")


def g_loc_parameter_derivatives(
    mu: Field, P: Field, mat: Material, d: float
) -> dict[str, np.ndarray]:
    """Partial derivatives of :func:`g_loc` with respect to ``mu_s``, ``b``, ``rho_s``, ``d``
    and ``P``, each at fixed mu and the other arguments.

    With ``g_loc = sqrt(P/(rho_s d^2)) (mu - mu_s)/(b mu)`` above mu_s (0 below):
    ``d/d mu_s = -sqrt(P/(rho_s d^2)) / (b mu)``, ``d/db = -g_loc/b``,
    ``d/d rho_s = -g_loc/(2 rho_s)``, ``d/dd = -g_loc/d``, ``d/dP = g_loc/(2 P)`` (all 0 at
    or below mu_s; ``d/dP`` is 0 where P <= 0). Units: 1/s, 1/s, m^3/(kg s), 1/(m s),
    1/(Pa s). Returns a dict keyed by :data:`SOURCE_PARAMETERS`.
    """
    mu = np.asarray(mu, dtype=float)
    P = np.asarray(P, dtype=float)
    gl = g_loc(mu, P, mat, d)
    above = mu > mat.mu_s
    with np.errstate(divide="ignore", invalid="ignore"):
        dmu_s = np.where(above, -inertial_rate(P, mat, d) / (mat.b * mu), 0.0)
        dP = np.where(above & (P > 0.0), gl / (2.0 * np.where(P > 0.0, P, 1.0)), 0.0)
    return {
        "mu_s": dmu_s,
        "b": -gl / mat.b,
        "rho_s": -gl / (2.0 * mat.rho_s),
        "d": -gl / d,
        "P": dP,
    }


def source_over_g_parameter_derivatives(
    form: str, g: Field, mu: Field, P: Field, mat: Material, d: float
) -> dict[str, np.ndarray]:
    """Partial derivatives of the exact divided source ``f = F/g`` (:func:`source_over_g` with
    ``ratio_cap=None``) with respect to ``mu_s``, ``b``, ``rho_s``, ``d`` and ``P``, each at
    fixed g, mu and the other arguments (used for the sensitivities of a converged solution,
    :mod:`granular_fluidity.results.sensitivity`).

    pnas2013, ``f = |mu - mu_s| (1 - g_loc/g)``:
    ``df/dmu_s = -sign(mu - mu_s) (1 - g_loc/g) - |mu - mu_s| (dg_loc/dmu_s) / g`` and, for
    the others, ``-|mu - mu_s| (dg_loc/dp) / g`` (:func:`g_loc_parameter_derivatives`).
    dynamic2014, ``f = (mu_s - mu) + k mu g`` with ``k = b sqrt(rho_s d^2 / P)``:
    ``df/dmu_s = 1``, ``df/db = k mu g / b``, ``df/drho_s = k mu g / (2 rho_s)``,
    ``df/dd = k mu g / d``, ``df/dP = -k mu g / (2 P)``.
    A does not enter f. Units: 1, 1, m^3/kg, 1/m, 1/Pa. Returns a dict keyed by
    :data:`SOURCE_PARAMETERS`.
    """
    g = np.asarray(g, dtype=float)
    mu = np.asarray(mu, dtype=float)
    P = np.asarray(P, dtype=float)
    x = mu - mat.mu_s
    if form == "pnas2013":
        gl = g_loc(mu, P, mat, d)
        dgl = g_loc_parameter_derivatives(mu, P, mat, d)
        out = {name: -np.abs(x) * dgl[name] / g for name in SOURCE_PARAMETERS}
        out["mu_s"] = out["mu_s"] - np.sign(x) * (1.0 - gl / g)
        return out
    if form == "dynamic2014":
        kmg = mat.b / inertial_rate(P, mat, d) * mu * g
        return {
            "mu_s": np.ones_like(kmg),
            "b": kmg / mat.b,
            "rho_s": kmg / (2.0 * mat.rho_s),
            "d": kmg / d,
            "P": -kmg / (2.0 * P),
        }
    raise ValueError(f"form must be one of {FORMS}, got {form!r}")


__all__ += [
    "SOURCE_PARAMETERS",
    "g_loc_parameter_derivatives",
    "source_over_g_parameter_derivatives",
]
