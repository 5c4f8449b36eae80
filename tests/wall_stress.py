"""Torques of an annular-cell solution computed from its fields, independently of the package's
nodal reactions (test helper).

docs/model.md ("Boundary conditions"): with ``v_theta = Omega r omega``, the shear stresses are
``sigma_rtheta = eta Omega r d_r omega`` and ``sigma_ztheta = eta Omega r d_z omega``, the
viscosity ``eta = P / g_e``, and a rough boundary Gamma exerts on the material the torque

    T = 2 pi Omega int_Gamma eta r^3 d_n omega ds          (n the outward normal).

Everything here is retyped from the paper and docs/model.md, not imported from the package: the
glass-bead constants, the hydrostatic pressure ``P = phi rho_s G (H - z) + p_top`` with
``p_top = surcharge phi rho_s G d`` and the fluidity floor ``g_e = g + fluidity_floor
sqrt(P_max / (rho_s d^2))`` (the two guards as documented in ``Guards``; their factors are read
from ``sol.params``). Only the solution's nodal fields ``omega`` and ``s = ln g`` and its mesh
are used. The gradient of omega on a wall is the one-sided gradient of the bilinear field in the
element next to the wall (``skfem.FacetBasis``), a first-order approximation of ``d_n omega``,
so the wall torque converges to the reaction torque (which is second-order accurate,
docs/model.md) at first order in h.
"""

from __future__ import annotations

import math

import numpy as np
from skfem import Basis, ElementQuad1, FacetBasis, Functional
from skfem.helpers import dot

# Glass beads (paper) and gravity, m/s^2.
RHO_S, PHI, G = 2450.0, 0.62, 9.81


def _fields(sol):
    """(H, Omega, d, p_top, g_floor, gamma) of a solution, from its cell and params."""
    c = sol.cell
    d = sol.params["d_m"]
    gam = PHI * RHO_S * G
    p_top = sol.params["surcharge"] * gam * d
    g_floor = sol.params["fluidity_floor"] * math.sqrt((gam * c.H + p_top) / (RHO_S * d * d))
    return c.H, c.Omega, d, p_top, g_floor, gam


def _eta(sol, z, s, P=None):
    """``P / g_e`` with the test's hydrostatic P, or with the given values ``P``."""
    H, _, _, p_top, g_floor, gam = _fields(sol)
    if P is None:
        P = gam * (H - z) + p_top
    return P / (np.exp(s) + g_floor)


def boundary_facets(sol, name: str) -> np.ndarray:
    """Facets of the rough boundary ``name`` ("inner", "outer", "floor[k]") of ``sol.cell``."""
    c = sol.cell
    mesh = sol.mesh
    tol = 1e-9 * c.Ro
    if name == "inner":
        return mesh.facets_satisfying(lambda x: np.abs(x[0] - c.Ri) < tol, boundaries_only=True)
    if name == "outer":
        return mesh.facets_satisfying(lambda x: np.abs(x[0] - c.Ro) < tol, boundaries_only=True)
    if name.startswith("floor["):
        r0, r1, _ = c.floor[int(name[6:-1])]
        return mesh.facets_satisfying(
            lambda x: (np.abs(x[1]) < tol) & (x[0] > r0 - tol) & (x[0] < r1 + tol),
            boundaries_only=True,
        )
    raise ValueError(name)


def wall_torque(sol, name: str, intorder: int = 6) -> float:
    """``2 pi Omega int_Gamma eta r^3 d_n omega ds`` over the rough boundary ``name`` (N m),
    from the one-sided gradient of omega in the elements next to it."""
    fb = FacetBasis(sol.mesh, ElementQuad1(), facets=boundary_facets(sol, name), intorder=intorder)
    Om = sol.cell.Omega

    @Functional
    def flux(w):
        r, z = w.x
        return _eta(sol, z, w.s) * Om * r**3 * dot(w.u.grad, w.n)

    return (
        2.0
        * math.pi
        * float(flux.assemble(fb, u=fb.interpolate(sol.omega), s=fb.interpolate(sol.s)))
    )


def cylinder_torques(sol, n_gauss: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """``(r, T(r))``: the torque ``-2 pi Omega r^3 int_0^H eta d_r omega dz`` that the material
    inside the cylinder of radius r exerts across it on the material outside (N m), on the
    vertical line through the centre of each column of elements (where the r-derivative of the
    bilinear omega is a centred difference). In annular shear (inner wall driving, floor smooth)
    theta-momentum makes it equal to the inner wall's torque at every r."""
    mesh = sol.mesh
    xg, wg = np.polynomial.legendre.leggauss(n_gauss)
    X = np.vstack([np.full(n_gauss, 0.5), 0.5 * (xg + 1.0)])  # reference square [0, 1]^2
    W = 0.5 * wg
    basis = Basis(mesh, ElementQuad1(), quadrature=(X, W))
    u = basis.interpolate(sol.omega)
    s = basis.interpolate(sol.s)
    r, z = basis.global_coordinates()
    r, z = np.asarray(r), np.asarray(z)
    p = mesh.p[:, mesh.t]  # (2, 4, nelems)
    hr = p[0].max(axis=0) - p[0].min(axis=0)  # element width in r
    dz = np.asarray(basis.dx) / hr[:, None]  # quadrature weights of int dz along the line
    Om = sol.cell.Omega
    dens = -_eta(sol, z, np.asarray(s)) * Om * r**3 * np.asarray(u.grad)[0] * dz
    rc = r[:, 0]
    _, inv = np.unique(np.round(rc / (1e-9 * sol.cell.Ro)), return_inverse=True)
    T = 2.0 * math.pi * np.bincount(inv, weights=dens.sum(axis=1))
    rcol = np.bincount(inv, weights=rc) / np.bincount(inv)
    return rcol, T


def dissipation_torque(sol, intorder: int = 4, P: np.ndarray | None = None) -> float:
    """Power balance: the rotating boundaries (rate Omega, omega = 1) put in the power
    ``Omega T_rot`` that the flow dissipates, ``int sigma : D dV = 2 pi int eta gamma_dot^2 r
    dr dz`` with ``gamma_dot = Omega r |grad omega|``. Returns the dissipation divided by Omega
    (N m), which equals the torque on the rotating boundaries. ``P``: nodal pressure to use
    (interpolated bilinearly) instead of the test's hydrostatic formula."""
    basis = Basis(sol.mesh, ElementQuad1(), intorder=intorder)
    Om = sol.cell.Omega
    fields = {"u": basis.interpolate(sol.omega), "s": basis.interpolate(sol.s)}
    if P is not None:
        fields["pres"] = basis.interpolate(np.asarray(P, dtype=float))

    @Functional
    def power(w):
        r, z = w.x
        eta = _eta(sol, z, w.s, None if P is None else w.pres)
        return eta * (Om * r * np.sqrt(dot(w.u.grad, w.u.grad))) ** 2 * r

    return 2.0 * math.pi * float(power.assemble(basis, **fields)) / Om
