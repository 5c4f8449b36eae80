"""An independent check of the 2-D split-bottom solve (d = 1.2 mm, H = 20 mm).

Two checks that do not rely on the package agreeing with itself:

1. **A second discretization** (``tests/reference_q2.py``): quadratic quadrilaterals, plain
   ``skfem.asm`` of forms written from docs/model.md, its own rheology, Dirichlet data, Newton and
   erf fit; it imports nothing from ``granular_fluidity``. Its Newton starts from the package's
   solution interpolated onto its nodes (a start, not the answer: a test below shows the
   converged Q2 answer is the same from the other form's solution on a coarser mesh).
2. **Richardson extrapolation** of the package's Q1 solver on three nested meshes.

Meshes are given as ``n``, the number of elements per 20 mm: every piece of the cell
([R_i, R_s], [R_s, R_o], [0, H]) is 20 mm long, so ``h = 20 mm / n`` gives exactly nested
meshes with a node at the split. ``n = 16, 32, 64, 128`` is h = 1.04 d, 0.52 d, 0.26 d,
0.13 d. Q2 on ``n`` has the nodes of Q1 on ``2 n`` (same node count, the same surface nodes).

Resolution: by default (CI) Q1 on n = 16, 32, 64 and Q2 on n = 8, 16, 32 (whole file 46 s
on the 2-core machine while other jobs shared it, load 5); with ``GF_TEST_FULL=1`` Q1 on 32,
64, 128 and Q2 on 16, 32, 64 (206 s, load 6; the Q2 solve on n = 64 is most of it).

Measured (this machine, the package at the commit of this file; W, R_c in mm, T in N m):

=====  =========  =========  ==========  =========  =========  =========
pnas2013 Q1                             dynamic2014 Q1
---------------------------------------  --------------------------------
n      W          R_c        T           W          R_c        T
=====  =========  =========  ==========  =========  =========  =========
16     6.628210   82.33950   0.052517    6.441253   82.25882   0.057403
32     6.231708   82.35313   0.053484    6.373271   82.31776   0.058817
64     6.168222   82.35271   0.054279    6.355042   82.33411   0.060536
128    6.159170   82.35363   0.055009    6.350428   82.33816   0.062406
256    6.157249   82.35395   0.055783    6.349298   82.33905   0.064377
512    6.156844   82.35418   0.056607
=====  =========  =========  ==========  =========  =========  =========

Q2 (the reference), pnas2013: n = 8: W 6.170868, R_c 82.38651, T 0.054044; 16: 6.159347,
82.33915, 0.054281; 32: 6.158055, 82.34647, 0.054568; 64: 6.156928, 82.35395, 0.055200;
128: 6.156686, 82.35422, 0.056006 (762 s, outside the suite). dynamic2014: 8: 6.382821,
82.35470, 0.057581; 16: 6.353571, 82.34464, 0.059191; 32: 6.349476, 82.34092, 0.061012;
64: 6.348970, 82.33975, 0.062956.

Observed orders of W (Q1): pnas2013 2.64 (16-32-64), 2.81 (32-64-128), 2.24 (64-128-256),
2.25 (128-256-512); dynamic2014 1.90, 1.98, 2.03. Extrapolated W from the three finest
levels: pnas2013 6.156736 mm (Q1 to 512) and 6.156620 mm (Q2 to 128, order 2.22), i.e. the
two discretizations agree to 2e-5; dynamic2014 6.348865 mm (Q1 32-64-128) and 6.348899 mm
(Q2 16-32-64, order 3.0), 5e-6 apart. The torque is not mesh-converged (it grows by a
constant per halving, a logarithmic divergence at the split; see the torque test).
"""

from __future__ import annotations

import math
import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(__file__))

from conftest import FULL
from granular_fluidity import solve_split_bottom
from reference_q2 import Problem, Reference, erf_fit, pointwise

D = 1.2e-3
H = 20e-3
L = 20e-3  # length of each piece of the cell: h = L / n nests exactly
FORMS = ("pnas2013", "dynamic2014")
Q1_LEVELS = (32, 64, 128) if FULL else (16, 32, 64)
Q2_LEVELS = tuple(n // 2 for n in Q1_LEVELS)  # Q2 on n/2: the nodes of Q1 on n

#: Safety factor on the Richardson error estimates. The estimate is not a bound: on the Q1
#: sequence to n = 512 (pnas2013, table above) the finest of 32-64-128 was in fact 1.6 times
#: its estimate off (the order drifted from 2.8 to 2.25); 2 covers that.
MARGIN = 2.0


def richardson(x1: float, x2: float, x3: float):
    """``(p, x_ext, err)`` from three levels with mesh ratio 2 (coarse to fine).

    ``p = log2(d1/d2)`` is the observed order (``d1 = x2 - x1``, ``d2 = x3 - x2``; nan when
    the differences alternate in sign). The error of the finest level is estimated by the
    geometric tail ``err = |d2| / (2^q - 1)`` with ``q = max(p, 1)`` (q = 1 when p is nan),
    and ``x_ext = x3 + sign(d2) err`` (``x3`` when the differences alternate). With ``p >= 1``
    this is Richardson extrapolation; for a sequence that alternates, or contracts slower than
    first order, or not at all, ``err = |d2|``, the last change: the assumption is that the
    finest level converges at least at first order from there on (for an alternating sequence
    it is the alternating-series bound). That was checked where it matters: the Q2 pnas2013
    R_c changes by +7.3 and +7.5 um from n = 16 to 64, then by +0.27 um to n = 128 (762 s,
    outside the suite)."""
    d1, d2 = x2 - x1, x3 - x2
    if d2 == 0.0:
        return math.inf, x3, 0.0
    p = math.log2(d1 / d2) if d1 * d2 > 0 else math.nan
    q = 1.0 if math.isnan(p) or p < 1.0 else p
    err = abs(d2) / (2.0**q - 1.0)
    if math.isnan(p):  # alternating: the limit lies between x2 and x3; keep x3
        return p, x3, err
    return p, x3 + math.copysign(err, d2), err


# ---------------------------------------------------------------- the solves (module scope)
@pytest.fixture(scope="module")
def q1():
    """The package's structured Q1 solve on the Q1 levels, per form: ``n -> Solution``."""
    return {
        form: {n: solve_split_bottom(H=H, d=D, h=L / n, form=form) for n in Q1_LEVELS}
        for form in FORMS
    }


@pytest.fixture(scope="module")
def q2(q1):
    """The Q2 reference on the Q2 levels, per form: ``n -> (Reference, RefResult)``, each
    started from the package's Q1 solution with the same nodes (Q1 on 2 n)."""
    out = {}
    for form in FORMS:
        out[form] = {}
        for n in Q2_LEVELS:
            ref = Reference(Problem(form=form), L / n)
            sol = q1[form][2 * n]
            res = ref.solve(*ref.start_from_grid(sol.r, sol.z, sol.omega, sol.s))
            assert res.converged, (form, n, res.history)
            out[form][n] = (ref, res)
    return out


def _q1_values(q1, form, what):
    if what == "T":
        return [q1[form][n].torque("rotating") for n in Q1_LEVELS]
    return [getattr(q1[form][n].fit_erf(), what) for n in Q1_LEVELS]


def _q2_values(q2, form, what):
    out = []
    for n in Q2_LEVELS:
        ref, res = q2[form][n]
        if what == "T":
            out.append(ref.torque(res.omega, res.s))
        else:
            Rc, W, _ = ref.fit(res.omega)
            out.append({"R_c": Rc, "W": W}[what])
    return out


# ---------------------------------------------------------------- the reference itself
@pytest.mark.parametrize("form", FORMS)
def test_reference_jacobian_matches_finite_differences(form):
    """The reference's Jacobian (its own bilinear forms) against central differences of its
    own residual, along random directions, at a state that is not a solution but where every
    term of the fluidity rows counts: omega a ramp plus bumps, g around 50 1/s (g_loc is
    O(100) 1/s), s varying by +-1 on a 10 mm wavelength, so that the diffusion, the
    |grad s|^2 term and the source are of similar size (n = 8, 561 nodes).

    Central differences have error O(eps^2): measured relative errors 8e-8 (pnas2013) and 4e-7
    (dynamic2014) in the fluidity rows, 4e-11 in the momentum rows, at eps = 1e-6. Tolerance
    1e-5. Each term broken in turn in a copy of the reference gave (pnas2013, dynamic2014):
    the 2 of ``-2 grad s . grad ds`` as 1: 9e-3, 6e-2; the diffusion x 1.01: 8e-4, 5e-3; the
    chain term ``f_mu dmu/ds`` dropped: 4e-2, 3e-2; d R_omega / d s with its sign flipped:
    2e-2 (momentum rows); d R_s / d omega x 0.99: 1e-2, 9e-3."""
    ref = Reference(Problem(form=form), L / 8)
    r, z = ref.X
    om = np.clip((r - 75e-3) / 20e-3, 0.0, 1.0) + 0.05 * np.sin(40 * r) * np.sin(100 * z)
    k = 2 * np.pi / 10e-3
    s = np.log(50.0) + np.cos(k * (r - 65e-3)) * np.cos(k * z) - 3.0 * z / H
    om[ref.dir] = ref.om_D
    x = ref.join(om, s)
    J = ref.jacobian(x)
    rng = np.random.default_rng(0)
    nf = ref.nf
    eps = 1e-6
    for _ in range(2):
        v = rng.standard_normal(x.size)
        fd = (ref.residual(x + eps * v) - ref.residual(x - eps * v)) / (2 * eps)
        Jv = J @ v
        for blk in (slice(0, nf), slice(nf, None)):
            err = np.linalg.norm(fd[blk] - Jv[blk]) / np.linalg.norm(Jv[blk])
            assert err < 1e-5, (form, blk, err)


def test_reference_pointwise_rheology_limits():
    """The reference's own rheology, against exact statements of docs/model.md: in uniform flow
    both forms vanish at ``g = g_loc`` (mu > mu_s) with g_loc from Eq. 1; for mu < mu_s the
    pnas2013 source over g is ``mu_s - mu``, the dynamic2014 one ``mu_s - mu + b mu g /
    rate``; and the derivatives in the dict are those of the returned f (central
    differences in s at fixed grad omega, i.e. df/ds + df/dmu dmu/ds, at mu = 0.3, 0.5, 0.9).
    A wrong df/dmu above yield (``mu - mu_s`` for ``mu + mu_s``) fails it."""
    prob = Problem()
    z = np.array([5e-3, 10e-3, 15e-3])
    P = prob.weight * (prob.H - z) + prob.p_top
    rate = np.sqrt(P / (prob.rho_s * prob.d**2))
    r = np.full(3, 80e-3)
    mu_t = np.array([0.45, 0.6, 1.2])
    gl = rate * (mu_t - prob.mu_s) / (prob.b * mu_t)
    # choose grad omega so that gamma_dot / (g_loc + g_floor) = mu_t
    gd = mu_t * (gl + prob.g_floor)
    grad_om = np.stack([gd / (prob.Omega * r), np.zeros(3)])
    for form in FORMS:
        pw = pointwise(Problem(form=form), r, z, grad_om, np.log(gl))
        assert np.allclose(pw["mu"], mu_t, rtol=1e-13)
        assert np.max(np.abs(pw["f"])) < 1e-12, (form, pw["f"])
    # below yield
    s = np.log(np.array([1.0, 5.0, 20.0]))
    gd = 0.2 * (np.exp(s) + prob.g_floor)
    grad_om = np.stack([0.6 * gd / (prob.Omega * r), 0.8 * gd / (prob.Omega * r)])
    pw = pointwise(prob, r, z, grad_om, s)
    assert np.allclose(pw["f"], prob.mu_s - 0.2, rtol=1e-12)
    pw = pointwise(Problem(form="dynamic2014"), r, z, grad_om, s)
    assert np.allclose(pw["f"], prob.mu_s - 0.2 + prob.b * 0.2 * np.exp(s) / rate, rtol=1e-12)
    # derivatives along s at fixed grad omega, both forms, below and above yield
    s = np.array([1.0, 3.0, 4.5])
    gd = np.array([0.3, 0.5, 0.9]) * (np.exp(s) + prob.g_floor)  # mu = 0.3, 0.5, 0.9
    grad_om = np.stack([0.8 * gd / (prob.Omega * r), -0.6 * gd / (prob.Omega * r)])
    for form in FORMS:
        p = Problem(form=form)
        pw = pointwise(p, r, z, grad_om, s)
        e = 1e-6
        fd = (pointwise(p, r, z, grad_om, s + e)["f"] - pointwise(p, r, z, grad_om, s - e)["f"]) / (
            2 * e
        )
        assert np.allclose(fd, pw["f_s"] + pw["f_mu"] * pw["dmu_ds"], rtol=1e-6, atol=1e-9), form


def test_reference_answer_does_not_depend_on_start():
    """The Q2 pnas2013 answer on n = 16 (h = 1.04 d) from two different starts: the package's
    pnas2013 solution on the same nodes (Q1 on n = 32) and the package's *dynamic2014*
    solution on a mesh four times coarser (Q1 on n = 8, a W 8% off). Newton converges to the
    same root: R_c and W agree to 1e-9 relative (measured 1e-11; the step tolerance is 1e-9
    on omega and ln g). So the start only saves steps."""
    ref = Reference(Problem(form="pnas2013"), L / 16)
    fits = []
    for form, n in (("pnas2013", 32), ("dynamic2014", 8)):
        sol = solve_split_bottom(H=H, d=D, h=L / n, form=form)
        res = ref.solve(*ref.start_from_grid(sol.r, sol.z, sol.omega, sol.s))
        assert res.converged, (form, n, res.history)
        fits.append(ref.fit(res.omega))
    (Rc1, W1, _), (Rc2, W2, _) = fits
    assert abs(Rc1 - Rc2) < 1e-9 * Rc1 and abs(W1 - W2) < 1e-9 * W1, fits


def test_erf_fit_recovers_exact_parameters():
    """The reference's erf fit on an exact Eq. 5 profile sampled at the Q2 surface nodes
    returns its R_c and W (to 1e-8 relative) with zero misfit."""
    r = np.linspace(65e-3, 105e-3, 129)
    om = 0.5 + 0.5 * np.vectorize(math.erf)((r - 82.3e-3) / 6.2e-3)
    Rc, W, mis = erf_fit(r, om)
    assert abs(Rc - 82.3e-3) < 1e-8 * 82.3e-3 and abs(W - 6.2e-3) < 1e-8 * 6.2e-3
    assert mis < 1e-10


# ---------------------------------------------------------------- Richardson on the package
#: Accepted range of the observed order of W (Q1). Q1 approximates nodal values (and smooth
#: functionals like the erf fit) to O(h^2); measured 1.90-2.03 (dynamic2014) and 2.24-2.25
#: asymptotically for pnas2013 (64-128-256, 128-256-512), but 2.64-2.81 on the coarser triples,
#: where the error of resolving the band (W = 5 h at n = 16) falls off faster than h^2 on top of
#: the h^2 term. Below 1.5 would mean a first-order inconsistency (a boundary datum or a
#: guard wrong by O(h)); above 3.2 a sequence whose differences no longer say anything.
W_ORDER = (1.5, 3.2)

#: Largest accepted Richardson error estimate of W on the finest Q1 level, relative. Measured:
#: CI (finest h = 0.26 d) pnas2013 1.97e-3, dynamic2014 1.05e-3; full (h = 0.13 d) 2.4e-4 and
#: 2.5e-4. Tolerance: MARGIN times the larger of the two forms'.
W_ERR = MARGIN * (2.0e-3 if not FULL else 2.5e-4)


@pytest.mark.slow
@pytest.mark.parametrize("form", FORMS)
def test_q1_W_converges_at_second_order(q1, form):
    """W of the package's Q1 solution on three nested meshes: observed order in ``W_ORDER``,
    and the Richardson-extrapolated value within ``W_ERR`` (relative) of the finest. The
    split at (R_s, 0) is a singularity (omega jumps, gamma_dot ~ 1/distance, the fluidity
    there converges at order ~0.4 only), but W is measured on the surface, 20 mm away, and
    converges at second order; pnas2013 converges slowly in absolute terms (0.85% from 0.5 d
    to 0.25 d) because its coarse-mesh error is large, not because its order is low."""
    W = _q1_values(q1, form, "W")
    p, W_ext, err = richardson(*W)
    print(
        f"\n{form}: W = {[f'{w * 1e3:.6f}' for w in W]} mm, order {p:.3f}, "
        f"extrapolated {W_ext * 1e3:.6f} mm, error of the finest {err / W_ext:.2e}"
    )
    assert W_ORDER[0] <= p <= W_ORDER[1], p
    assert err <= W_ERR * W_ext, err / W_ext


#: R_c: the dynamic2014 form converges at second order (observed 1.85, 2.02, 2.18 on the
#: triples from n = 16 to 256); accepted range as for W. pnas2013 has its R_c converged to the
#: micrometre already at n = 32: its successive changes (-0.42, +0.92, +0.32, +0.23 um from
#: n = 32 to 512) change sign and are 1e-5 of R_c, so no order can be measured and its finest
#: level's error is taken as the last change (the alternating-series bound). Largest accepted
#: error estimate of R_c on the finest level: measured dynamic2014 7.6e-5 (CI), 1.6e-5 (full),
#: pnas2013 5.1e-6 (CI), 1.1e-5 (full), relative; tolerance MARGIN times the larger.
RC_ORDER = (1.5, 3.2)
RC_ERR = MARGIN * (7.6e-5 if not FULL else 1.6e-5)


@pytest.mark.slow
@pytest.mark.parametrize("form", FORMS)
def test_q1_R_c_converges(q1, form):
    """R_c of the package's Q1 solution on three nested meshes: a monotone sequence must show
    an order in ``RC_ORDER``; in all cases the error estimate of the finest level (the
    Richardson one, or the last change if the sequence alternates) is below ``RC_ERR``."""
    Rc = _q1_values(q1, form, "R_c")
    p, Rc_ext, err = richardson(*Rc)
    print(
        f"\n{form}: R_c = {[f'{x * 1e3:.5f}' for x in Rc]} mm, order {p:.3f}, "
        f"extrapolated {Rc_ext * 1e3:.5f} mm, error of the finest {err / Rc_ext:.2e}"
    )
    if not math.isnan(p):
        assert RC_ORDER[0] <= p <= RC_ORDER[1], p
    else:
        assert form == "pnas2013", "only the converged pnas2013 R_c may alternate"
    assert err <= RC_ERR * Rc_ext, err / Rc_ext


# ---------------------------------------------------------------- Q2 against Q1
@pytest.mark.slow
@pytest.mark.parametrize("what", ["W", "R_c"])
@pytest.mark.parametrize("form", FORMS)
def test_q2_reference_agrees_with_q1(q1, q2, form, what):
    """The independent Q2 answer and the package's Q1 answer have a common limit within their
    own measured discretization errors.

    Each sequence (Q1 on ``Q1_LEVELS``, Q2 on ``Q2_LEVELS``) gives the error estimate of its
    finest level, ``e_Q1`` and ``e_Q2`` (:func:`richardson`). Both finest levels have the
    same nodes. If each is within its error of the common limit, their difference is at most
    ``e_Q1 + e_Q2``, and the Q2 value is within that of the Q1 extrapolation too (whose own
    error is smaller than ``e_Q1``: measured 0.6 ``e_Q1`` for pnas2013 W from 32-64-128,
    against the extrapolation from 128-256-512). The test allows ``MARGIN`` = 2 times that
    sum (the estimates are not bounds: measured underestimate 1.6x, see ``MARGIN``).

    Measured (mm), |Q2 - Q1| of the finest levels against the bound ``2 (e_Q1 + e_Q2)``:
    CI: pnas2013 W 0.0102 / 0.0245, R_c 0.0062 / 0.0155; dynamic2014 W 0.0056 / 0.0147, R_c
    0.0068 / 0.0169. Full: pnas2013 W 0.0022 / 0.0053, R_c 0.0003 / 0.0168; dynamic2014 W
    0.0015 / 0.0033, R_c 0.0016 / 0.0038. Beyond the suite, the limits agree far better:
    W extrapolated from Q1 on 128-256-512 is 6.156736 mm, from Q2 on 32-64-128 6.156620 mm
    (pnas2013), and R_c of Q1 on 512 and Q2 on 128 differ by 0.03 um.

    For W the Q2 error at equal node count is the smaller one (0.0002 against 0.0024 mm on the
    full levels, pnas2013); for pnas2013 R_c the Q2 sequence is pre-asymptotic on n = 16 .. 64
    (changes of 7.3 and 7.5 um where Q1 changes by under 1 um), so its own last change sets the
    bound: R_c is checked to 1e-4 only, W to 0.1% (full) or 0.4% (CI).

    Breaking the package fails this in proportion: A x 1.02 moves W by 0.8% and fails the W
    comparison for both forms (|Q2 - Q1| 0.059 mm against bounds 0.023 and 0.015 in CI); a
    g_loc with mu_s in place of mu in its denominator moves W (pnas2013) by 0.2%, which the
    CI bound (0.4%) does not see but the full one does (|Q2 - Q1| 0.011 mm against 0.005).
    """
    x1 = _q1_values(q1, form, what)
    x2 = _q2_values(q2, form, what)
    p1, ext1, e1 = richardson(*x1)
    p2, ext2, e2 = richardson(*x2)
    diff = abs(x2[-1] - x1[-1])
    bound = MARGIN * (e1 + e2)
    print(
        f"\n{form} {what}: Q1 {[f'{v * 1e3:.6f}' for v in x1]} (p {p1:.2f}, ext "
        f"{ext1 * 1e3:.6f}, e {e1 * 1e3:.2e}); Q2 {[f'{v * 1e3:.6f}' for v in x2]} "
        f"(p {p2:.2f}, ext {ext2 * 1e3:.6f}, e {e2 * 1e3:.2e}); |Q2 - Q1| = {diff * 1e3:.2e} "
        f"mm, |Q2 - ext Q1| = {abs(x2[-1] - ext1) * 1e3:.2e} mm, bound {bound * 1e3:.2e} mm"
    )
    assert diff <= bound
    assert abs(x2[-1] - ext1) <= bound


@pytest.mark.slow
@pytest.mark.parametrize("form", FORMS)
def test_torque_q2_against_q1_and_its_log_divergence(q1, q2, form):
    """Torque on the rotating part (2 pi times the momentum reaction, docs/model.md).

    It is **not** a mesh-converged quantity of this problem: omega jumps at the split, so
    ``gamma_dot ~ 1/(pi rho)`` at a distance rho from it, while the fluidity stays bounded
    (g <= max g_loc = sqrt(P/(rho_s d^2))/b by the maximum principle of the fluidity
    equation). The stress ``(P/g) gamma_dot`` is then ~ 1/rho and the floor torque density
    ``r^2 tau`` integrates to a logarithm: each mesh halving adds about
    ``2 ln2 Omega R_s^3 P_floor / g_split``, at least ``2 ln2 Omega R_s^3 b sqrt(rho_s d^2
    P_floor)`` = 1.3e-4 N m (both forms vanish at g = g_loc and have the sign of g - g_loc,
    which gives the maximum principle). Measured increments (Q1): pnas2013 7.9e-4, 7.3e-4,
    7.7e-4, 8.2e-4 N m (n = 32 .. 512), dynamic2014 1.7e-3, 1.9e-3, 2.0e-3 (n = 32 .. 256):
    constant, as a log divergence has, where a converging quantity's would halve or better.
    Q2 shows the same (increments 2.4e-4, 2.9e-4, 6.3e-4, 8.1e-4 N m from n = 8 to 128,
    pnas2013, approaching Q1's).

    Checks: (1) the increments do not contract (ratio >= 0.8) and exceed the lower bound;
    (2) the Q2 torque at the same node count is within one Q1 halving's increment of the Q1
    torque (measured 0.36 and 0.28 of it in CI, 0.26 and 0.29 full) -- Q1 and Q2 resolve
    the singular corner differently, so that is the scale of their disagreement; (3) the Q2
    reference's torques on the fixed and rotating parts balance (the reactions sum to the
    free rows' residual).

    The torque is sensitive to the fluidity near the split: a g_loc with mu_s in place of mu
    in its denominator (unbounded as mu grows) fails (1) and (2) for pnas2013 in CI and full.
    """
    T1 = _q1_values(q1, form, "T")
    d1, d2 = T1[1] - T1[0], T1[2] - T1[1]
    prob = Problem(form=form)
    P_floor = prob.weight * prob.H + prob.p_top
    bound = (
        2
        * math.log(2)
        * prob.Omega
        * prob.Rs**3
        * prob.b
        * math.sqrt(prob.rho_s * prob.d**2 * P_floor)
    )
    print(f"\n{form}: T (Q1) = {T1}, increments {d1:.3e} {d2:.3e}, lower bound {bound:.3e}")
    assert d2 / d1 >= 0.8 and min(d1, d2) > bound
    ref, res = q2[form][Q2_LEVELS[-1]]
    T2 = ref.torque(res.omega, res.s)
    print(f"Q2 torque {T2:.6f}, Q1 {T1[-1]:.6f}, difference {abs(T2 - T1[-1]):.2e}")
    assert abs(T2 - T1[-1]) <= d2
    Ro, _ = ref.residual_full(res.omega, res.s)
    T_total = 2 * math.pi * Ro[ref.dir].sum()
    assert abs(T_total) <= 1e-6 * T2
