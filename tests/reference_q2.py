"""An independent reference discretization of the 2-D split-bottom cell.

This test helper solves the same continuum problem as the package (``docs/model.md``,
the package's default guards) with a *different* discretization, written separately
from the package's fast path:

* **quadratic quadrilaterals** (``skfem.ElementQuad2``) instead of bilinear ones, 4 x 4 Gauss
  points per element (``intorder=6``) instead of 2 x 2;
* every residual and Jacobian block assembled with plain ``skfem.asm`` of the forms below;
* its own pointwise rheology (written from docs/model.md, algebraically rearranged: the pnas2013
  source over g is ``x - rate x^2 / (b mu g)`` for ``x = mu - mu_s > 0``, not the package's
  ``|x| (1 - g_loc/g)``), its own Dirichlet data, its own damped Newton iteration with a sparse
  LU (``scipy.sparse.linalg.splu``) and its own erf fit.

It imports nothing from ``granular_fluidity``: a bug in the package's forms, rheology,
discretization or solver is not shared. The only thing it may take from the package is a
*start* for Newton (nodal values on a tensor grid, interpolated here): a start does not
determine the converged answer, which is the root of the equations below.

The equations (unknowns ``omega = v_theta / (Omega r)`` and ``s = ln(g / 1 s^-1)``)::

    R_omega[phi] = int  eta Omega r^3 grad omega . grad phi  dr dz                     = 0
    R_s[psi]     = int  r [ A^2 d^2 (grad s . grad psi - |grad s|^2 psi) + (F/g) psi ] = 0

with ``P = phi rho_s G (H - z) + p_top``, ``p_top = surcharge phi rho_s G d`` (surcharge
0.01), ``g = e^s``, ``g_e = g + g_floor``, ``g_floor = 1e-9 sqrt(P_max / (rho_s d^2))``
(``P_max = phi rho_s G H + p_top``), ``eta = P / g_e``, ``gamma_dot = Omega r |grad omega|``
(no gradient rounding), ``mu = gamma_dot / g_e``, and ``F/g`` one of

* ``"pnas2013"``:    ``|mu - mu_s| (1 - g_loc / g)``, ``g_loc = sqrt(P/(rho_s d^2)) (mu - mu_s)
  / (b mu)`` for mu > mu_s, else 0;
* ``"dynamic2014"``: ``(mu_s - mu) + b sqrt(rho_s d^2 / P) mu g``.

The fluidity form is the paper's ``A^2 d^2 lap g = F`` tested with ``psi / g``
(``lap g / g = lap s + |grad s|^2``), with ``r`` the axisymmetric weight. Zero flux of g is
natural. Dirichlet data of omega: 0 on the inner wall and the floor ``r < R_s``, 1 on the outer
wall and the floor ``r > R_s``; a node where two conditions meet takes their average (the split
node ``(R_s, 0)`` takes 1/2, as the package does).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.interpolate import RegularGridInterpolator
from scipy.optimize import curve_fit
from scipy.special import erf
from skfem import Basis, BilinearForm, ElementQuad2, LinearForm, MeshQuad, asm
from skfem.helpers import dot, grad

__all__ = ["Problem", "RefResult", "Reference", "erf_fit", "pointwise"]


@dataclass(frozen=True)
class Problem:
    """The split-bottom cell, glass beads and guards (SI units), the paper's defaults."""

    Ri: float = 65e-3
    Rs: float = 85e-3
    Ro: float = 105e-3
    H: float = 20e-3
    Omega: float = 0.16
    d: float = 1.2e-3
    mu_s: float = 0.3819
    b: float = 0.9377
    rho_s: float = 2450.0
    phi: float = 0.62
    A: float = 0.48
    G: float = 9.81
    form: str = "pnas2013"
    surcharge: float = 0.01
    floor: float = 1e-9

    @property
    def weight(self) -> float:
        """phi rho_s G, Pa/m."""
        return self.phi * self.rho_s * self.G

    @property
    def p_top(self) -> float:
        return self.surcharge * self.weight * self.d

    @property
    def g_floor(self) -> float:
        P_max = self.weight * self.H + self.p_top
        return self.floor * math.sqrt(P_max / (self.rho_s * self.d**2))

    @property
    def a2(self) -> float:
        return (self.A * self.d) ** 2


def pointwise(prob: Problem, r, z, grad_om, s):
    """The rheology at points: returns a dict with ``P, g, ge, eta, mu, f`` and the exact
    derivatives ``deta_ds``, ``f_s`` (d f/d s at fixed mu), ``f_mu`` (d f/d mu at fixed s),
    ``dmu_ds`` and ``dmu_dgrad`` (a vector, d mu / d grad omega; 0 where the gradient is 0).

    ``f = F/g``. Written from docs/model.md, without the package's helpers."""
    P = prob.weight * (prob.H - z) + prob.p_top
    with np.errstate(over="ignore", under="ignore"):
        g = np.exp(s)
    ge = g + prob.g_floor
    eta = P / ge
    n = np.sqrt(grad_om[0] ** 2 + grad_om[1] ** 2)
    mu = prob.Omega * r * n / ge
    x = mu - prob.mu_s
    rate = np.sqrt(P / (prob.rho_s * prob.d**2))
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        if prob.form == "pnas2013":
            pos = x > 0.0
            # x > 0:  f = x (1 - g_loc/g) = x - rate x^2 / (b mu g);  x <= 0:  f = -x
            q = rate * x / (prob.b * mu * g)  # = g_loc / g where x > 0
            f = np.where(pos, x - x * q, -x)
            f_s = np.where(pos, x * q, 0.0)  # d/ds of -x q (q ~ 1/g) at fixed mu
            # d/dmu of x - rate x^2/(b mu g) = 1 - rate (2 x mu - x^2)/(b mu^2 g)
            f_mu = np.where(pos, 1.0 - rate * x * (mu + prob.mu_s) / (prob.b * mu * mu * g), -1.0)
        elif prob.form == "dynamic2014":
            k = prob.b / rate
            f = -x + k * mu * g
            f_s = k * mu * g
            f_mu = -1.0 + k * g
        else:
            raise ValueError(prob.form)
        fac = np.where(n > 0, prob.Omega * r / (n * ge), 0.0)
    return {
        "P": P,
        "g": g,
        "ge": ge,
        "eta": eta,
        "mu": mu,
        "f": f,
        "f_s": f_s,
        "f_mu": f_mu,
        "deta_ds": -P * g / ge**2,
        "dmu_ds": -mu * g / ge,
        "dmu_dgrad": fac * grad_om,
    }


# ------------------------------------------------------------------ the weak forms
# Coefficients are quadrature-point arrays (nelems, nqp) passed to skfem.asm as keywords; the
# solution fields are skfem DiscreteFields (w["om"], w["s"]) with .grad.


@LinearForm
def res_omega(v, w):
    r = w.x[0]
    return w["eta"] * w["Om"] * r**3 * dot(w["om"].grad, grad(v))


@LinearForm
def res_s(v, w):
    r = w.x[0]
    gs = w["s"].grad
    return r * (w["a2"] * (dot(gs, grad(v)) - dot(gs, gs) * v) + w["f"] * v)


@BilinearForm
def jac_oo(u, v, w):
    r = w.x[0]
    return w["eta"] * w["Om"] * r**3 * dot(grad(u), grad(v))


@BilinearForm
def jac_os(u, v, w):
    # d R_omega / d s: eta depends on s
    r = w.x[0]
    return w["deta_ds"] * w["Om"] * r**3 * dot(w["om"].grad, grad(v)) * u


@BilinearForm
def jac_so(u, v, w):
    # d R_s / d omega: through mu(grad omega) in f
    r = w.x[0]
    return r * w["f_mu"] * dot(w["dmu_dgrad"], grad(u)) * v


@BilinearForm
def jac_ss(u, v, w):
    r = w.x[0]
    gs = w["s"].grad
    return r * (
        w["a2"] * (dot(grad(u), grad(v)) - 2.0 * dot(gs, grad(u)) * v)
        + (w["f_s"] + w["f_mu"] * w["dmu_ds"]) * u * v
    )


def erf_fit(r, om):
    """Least-squares fit of ``om(r)`` to ``1/2 + 1/2 erf((r - R_c)/W)``: ``(R_c, W, misfit)``."""

    def model(x, Rc, W):
        return 0.5 + 0.5 * erf((x - Rc) / W)

    k = np.argsort(r)
    r, om = np.asarray(r)[k], np.asarray(om)[k]
    Rc0 = r[np.argmin(np.abs(om - 0.5))]
    W0 = 0.25 * (r[-1] - r[0])
    p, _ = curve_fit(model, r, om, p0=[Rc0, W0], maxfev=20000)
    Rc, W = float(p[0]), abs(float(p[1]))
    return Rc, W, float(np.max(np.abs(model(r, Rc, W) - om)))


@dataclass
class RefResult:
    omega: np.ndarray
    s: np.ndarray
    converged: bool
    iterations: int
    history: list = field(default_factory=list)
    wall_time: float = 0.0


class Reference:
    """Q2 discretization of the split-bottom cell with elements of size at most ``h`` (m):
    each of [R_i, R_s], [R_s, R_o] and [0, H] is cut into ``ceil(length / h)`` equal
    elements, so a vertex sits at R_s. ``intorder=6``: 4 x 4 Gauss points per element."""

    def __init__(self, prob: Problem, h: float, intorder: int = 6):
        self.prob = prob
        self.h = h

        def pts(a, b):
            n = max(1, math.ceil((b - a) / h - 1e-9))
            return np.linspace(a, b, n + 1)

        rr = np.concatenate([pts(prob.Ri, prob.Rs)[:-1], pts(prob.Rs, prob.Ro)])
        zz = pts(0.0, prob.H)
        self.mesh = MeshQuad.init_tensor(rr, zz)
        self.basis = Basis(self.mesh, ElementQuad2(), intorder=intorder)
        self.N = self.basis.N
        X = self.basis.doflocs
        self.X = X
        tol = 1e-9 * prob.Ro
        # Dirichlet data: average of the conditions that apply at each node
        conds = [
            (np.abs(X[0] - prob.Ri) < tol, 0.0),  # inner wall
            (np.abs(X[0] - prob.Ro) < tol, 1.0),  # outer wall
            ((np.abs(X[1]) < tol) & (X[0] <= prob.Rs + tol), 0.0),  # floor r <= R_s
            ((np.abs(X[1]) < tol) & (X[0] >= prob.Rs - tol), 1.0),
        ]  # floor r >= R_s
        total = np.zeros(self.N)
        count = np.zeros(self.N)
        for mask, val in conds:
            total[mask] += val
            count[mask] += 1
        self.dir = np.flatnonzero(count > 0)
        self.om_D = total[self.dir] / count[self.dir]
        self.free = np.flatnonzero(count == 0)
        self.nf = self.free.size
        self.top = np.flatnonzero(np.abs(X[1] - prob.H) < tol)
        qr, qz = self.basis.global_coordinates()
        self.qr, self.qz = np.asarray(qr), np.asarray(qz)

    # -- fields ------------------------------------------------------------------------
    def split(self, x):
        om = np.zeros(self.N)
        om[self.dir] = self.om_D
        om[self.free] = x[: self.nf]
        return om, x[self.nf :]

    def join(self, om, s):
        return np.concatenate([om[self.free], s])

    def _coef(self, om, s):
        b = self.basis
        omf, sf = b.interpolate(om), b.interpolate(s)
        pw = pointwise(self.prob, self.qr, self.qz, np.asarray(omf.grad), np.asarray(sf))
        return omf, sf, pw

    def residual_full(self, om, s):
        """(R_omega, R_s) at all nodes (Dirichlet rows included)."""
        omf, sf, pw = self._coef(om, s)
        b = self.basis
        Ro = asm(res_omega, b, om=omf, eta=pw["eta"], Om=self.prob.Omega)
        Rs = asm(res_s, b, s=sf, a2=self.prob.a2, f=pw["f"])
        return Ro, Rs

    def residual(self, x):
        om, s = self.split(x)
        Ro, Rs = self.residual_full(om, s)
        return np.concatenate([Ro[self.free], Rs])

    def jacobian(self, x):
        om, s = self.split(x)
        omf, sf, pw = self._coef(om, s)
        b, Om = self.basis, self.prob.Omega
        Joo = asm(jac_oo, b, eta=pw["eta"], Om=Om).tocsr()
        Jos = asm(jac_os, b, om=omf, deta_ds=pw["deta_ds"], Om=Om).tocsr()
        Jso = asm(jac_so, b, f_mu=pw["f_mu"], dmu_dgrad=pw["dmu_dgrad"]).tocsr()
        Jss = asm(
            jac_ss, b, s=sf, a2=self.prob.a2, f_s=pw["f_s"], f_mu=pw["f_mu"], dmu_ds=pw["dmu_ds"]
        ).tocsr()
        f = self.free
        return sp.bmat([[Joo[f][:, f], Jos[f]], [Jso[:, f], Jss]], format="csc")

    # -- start -------------------------------------------------------------------------
    def start_from_grid(self, r_nodes, z_nodes, om_nodes, s_nodes):
        """Interpolate nodal values given on a tensor grid (e.g. a Q1 solution: arrays of
        node coordinates and values, any order) bilinearly onto this mesh's nodes."""
        r_nodes, z_nodes = np.asarray(r_nodes), np.asarray(z_nodes)
        rs, ir = np.unique(r_nodes, return_inverse=True)
        zs, iz = np.unique(z_nodes, return_inverse=True)
        out = []
        for vals in (om_nodes, s_nodes):
            grid = np.full((rs.size, zs.size), np.nan)
            grid[ir, iz] = vals
            if np.isnan(grid).any():
                raise ValueError("the start must be given on a full tensor grid")
            f = RegularGridInterpolator((rs, zs), grid, method="linear")
            out.append(
                f(
                    np.column_stack(
                        [np.clip(self.X[0], rs[0], rs[-1]), np.clip(self.X[1], zs[0], zs[-1])]
                    )
                )
            )
        om, s = out
        om[self.dir] = self.om_D
        return om, s

    # -- Newton ------------------------------------------------------------------------
    def solve(self, om0, s0, tol=1e-9, max_iter=40, max_step=2.0, verbose=False) -> RefResult:
        """Damped Newton with the exact Jacobian. Damping: a step ``lam dx`` is accepted when
        the simplified correction ``J(x)^-1 R(x + lam dx)`` (same LU) is shorter than
        ``(1 - lam/4) |dx|`` (natural monotonicity; scale-free, which matters because the two
        residual blocks differ by orders of magnitude), else lam is halved. Converged when
        the largest Newton correction (omega absolute, ln g, i.e. g relative) is below tol."""
        t0 = time.perf_counter()
        x = self.join(om0, s0)
        hist = []
        lam = 1.0
        for k in range(max_iter):
            R = self.residual(x)
            lu = spla.splu(self.jacobian(x))
            dx = -lu.solve(R)
            step = float(np.max(np.abs(dx)))
            if not np.isfinite(step):
                raise FloatingPointError(f"non-finite Newton correction at iteration {k}")
            if step <= tol:
                x = x + dx
                hist.append({"it": k, "step": step, "lam": 1.0})
                om, s = self.split(x)
                return RefResult(om, s, True, k, hist, time.perf_counter() - t0)
            nd = np.linalg.norm(dx)
            lam = min(1.0, 2.0 * lam, max_step / step)
            while True:
                xt = x + lam * dx
                Rt = self.residual(xt)
                dbar = -lu.solve(Rt) if np.all(np.isfinite(Rt)) else None
                if dbar is not None and np.linalg.norm(dbar) < (1.0 - lam / 4.0) * nd:
                    break
                lam *= 0.5
                if lam < 1e-8:
                    om, s = self.split(x)
                    return RefResult(om, s, False, k, hist, time.perf_counter() - t0)
            x = xt
            hist.append({"it": k, "step": step, "lam": lam})
            if verbose:
                print(f"  q2 newton {k:2d} step {step:9.2e} lam {lam:6.3f}", flush=True)
        om, s = self.split(x)
        return RefResult(om, s, False, max_iter, hist, time.perf_counter() - t0)

    # -- outputs -----------------------------------------------------------------------
    def surface(self, om):
        k = self.top[np.argsort(self.X[0, self.top])]
        return self.X[0, k], om[k]

    def fit(self, om):
        """(R_c, W, max misfit) of the surface flow, fitted on this mesh's surface nodes."""
        return erf_fit(*self.surface(om))

    def torque(self, om, s):
        """Torque on the rotating part (N m): 2 pi times the momentum reaction tested with the
        Dirichlet lift (1 on the rotating boundary, 0 on the fixed one, 1/2 at the split
        node), i.e. ``2 pi sum_i omega_D[i] R_omega[i]`` over the Dirichlet nodes."""
        Ro, _ = self.residual_full(om, s)
        return float(2.0 * math.pi * np.sum(self.om_D * Ro[self.dir]))
