"""Independent 1-D references for the CLI and property tests: linear shear with gravity and
radial annular shear, solved with ``scipy.integrate.solve_bvp`` on ODEs written from the paper
(Henann & Kamrin, PNAS 2013, Eqs. 1-4) and docs/model.md ("Stress, stress ratio and fluidity",
"Boundary conditions").

Nothing here imports the package: the glass-bead parameters are typed in from the paper, and the
fluidity sources are written out again. Used by tests/test_flows.py, tests/test_cli.py and
tests/test_properties.py.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_bvp

# Glass beads, from the paper's text; G in m/s^2.
MU_S, B, A, RHO_S, PHI, G = 0.3819, 0.9377, 0.48, 2450.0, 0.62, 9.81


def source_over_g(form: str, s, mu, P, d):
    """F/g of the fluidity equation ``A^2 d^2 lap g = F`` (docs/model.md), with ``g = exp(s)``."""
    g = np.exp(s)
    if form == "pnas2013":
        # Eq. 1 solved for the local fluidity g_loc = gamma_dot_loc / mu, zero for mu <= mu_s
        g_loc = np.sqrt(P / (RHO_S * d * d)) * np.maximum(mu - MU_S, 0.0) / (B * mu)
        return np.abs(mu - MU_S) * (1.0 - g_loc / g)
    if form == "dynamic2014":
        return (MU_S - mu) + B * np.sqrt(RHO_S * d * d / P) * mu * g
    raise ValueError(form)


def linear_shear(
    depth: float, d: float, p_top: float, V: float, G_: float = G, form: str = "pnas2013"
):
    """Linear shear with gravity: z is the height above the fixed bottom, the plate (speed V,
    pressure p_top) at z = depth. Unknowns s = ln g, q = s', u = v/V; unknown parameter tau
    (Pa), constant in z (x-momentum). ``mu = tau / P``, ``P = p_top + phi rho_s G (depth - z)``;
    ``A^2 d^2 g'' = F  <=>  q' = (F/g)/(A^2 d^2) - q^2``; ``v' = gamma_dot = mu g``.
    ``g' = 0`` at both ends; ``u(0) = 0``, ``u(depth) = 1``. Returns the solve_bvp result
    (``.sol(z)[2]`` is v/V, ``.p[0]`` is tau)."""
    gam = PHI * RHO_S * G_
    a2 = (A * d) ** 2

    def P(z):
        return p_top + gam * (depth - z)

    def rhs(z, y, p):
        s, q, _u = y
        mu = p[0] / P(z)
        return np.vstack([q, source_over_g(form, s, mu, P(z), d) / a2 - q * q, mu * np.exp(s) / V])

    def bc(ya, yb, p):
        return np.array([ya[1], yb[1], ya[2], yb[2] - 1.0])

    z = np.linspace(0.0, depth, 401)
    ell = 1.5 * d  # generic guess: exponential decay from the plate
    prof = np.exp(-(depth - z) / ell)
    y0 = np.vstack([np.log(V / ell / MU_S * prof), np.full_like(z, 1.0 / ell), prof])
    sol = solve_bvp(rhs, bc, z, y0, p=[MU_S * p_top], tol=1e-6, max_nodes=20000)
    if sol.status != 0:
        raise RuntimeError(f"linear-shear reference: {sol.message}")
    return sol


def annular_effective_pressure(H: float, d: float, surcharge: float, G_: float = G) -> float:
    """The pressure the r-only slow-flow fluidity sees in an annular cell of fill height H with
    top pressure ``surcharge * phi rho_s G d``: ``<sqrt(P)>^2`` over ``0 <= z <= H`` (the
    depth average of g_loc ~ sqrt(P); see tests/test_flows.py,
    test_annular_shear_is_radial_and_matches_1d, for the reduction)."""
    gam = PHI * RHO_S * G_
    p_top = surcharge * gam * d
    mean_sqrt_P = (2.0 / 3.0) * ((gam * H + p_top) ** 1.5 - p_top**1.5) / (gam * H)
    return mean_sqrt_P**2


def annular_shear(
    Ri: float, Ro: float, d: float, Omega: float, P_eff: float, form: str = "pnas2013"
):
    """Radial annular shear, inner wall rotating (omega = 1), outer fixed. Unknowns s = ln g,
    q = s', omega; unknown parameter C = mu r^2 (theta-momentum: r^2 sigma_rtheta constant).
    ``A^2 d^2 (1/r)(r g')' = F  <=>  q' = (F/g)/(A^2 d^2) - q^2 - q/r``;
    ``Omega r |omega'| = gamma_dot = mu g`` with omega decreasing outward.
    ``g' = 0`` at both walls; ``omega(Ri) = 1``, ``omega(Ro) = 0``. Returns the solve_bvp result
    (``.sol(r)[2]`` is omega, ``.p[0]`` is C)."""
    a2 = (A * d) ** 2

    def rhs(r, y, p):
        s, q, _w = y
        mu = p[0] / r**2
        return np.vstack(
            [
                q,
                source_over_g(form, s, mu, P_eff, d) / a2 - q * q - q / r,
                -mu * np.exp(s) / (Omega * r),
            ]
        )

    def bc(ya, yb, p):
        return np.array([ya[1], yb[1], ya[2] - 1.0, yb[2]])

    r = np.linspace(Ri, Ro, 401)
    ell = 2.0 * d
    prof = np.exp(-(r - Ri) / ell)
    y0 = np.vstack([np.log(Omega * Ri / ell / MU_S * prof), np.full_like(r, -1.0 / ell), prof])
    sol = solve_bvp(rhs, bc, r, y0, p=[MU_S * Ri**2], tol=1e-6, max_nodes=50000)
    if sol.status != 0:
        raise RuntimeError(f"annular-shear reference: {sol.message}")
    return sol


def annular_torque(C: float, H: float, d: float, surcharge: float, G_: float = G) -> float:
    """Torque on the inner wall of the r-only annular flow: ``r^2 sigma_rtheta = C P(z)``
    integrated over the wall, ``2 pi C int_0^H P dz`` (N m)."""
    gam = PHI * RHO_S * G_
    p_top = surcharge * gam * d
    return 2.0 * math.pi * C * (0.5 * gam * H**2 + p_top * H)


def decay_length(x, v, window=(1e-3, 0.5)) -> float:
    """Least-squares ``ln v = a - x / lambda`` over ``window[0] <= v <= window[1]`` (the same
    definition as the package's flows.fit_decay_length, written out again)."""
    x = np.asarray(x, dtype=float)
    v = np.asarray(v, dtype=float)
    m = (v >= window[0]) & (v <= window[1])
    slope = np.polyfit(x[m], np.log(v[m]), 1)[0]
    return float(-1.0 / slope)
