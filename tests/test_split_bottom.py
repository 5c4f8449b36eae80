"""The shallow split-bottom cell (Henann & Kamrin 2013, Figs. 1-2), d = 1.2 mm, SI units.

Checks against the experimental laws the paper compares with (shear-zone centre
(R_s - R_c)/R_s = (H/R_s)^(5/2), error-function surface flow within 0.01, W growing with H),
against exact properties of the discrete problem (omega in [0, 1], torque balance), mesh
convergence, the guards' influence, the failure path of the solver, and the output.
"""

import json
import math
import warnings

import meshio
import numpy as np
import pytest

import granular_fluidity
from granular_fluidity import (Guards, NonConvergenceWarning, ShallowLayerWarning, SolverError,
                               SolverOptions, solve_split_bottom)

D = 1.2e-3
RS = 85e-3
RI = 65e-3
H_LIST = (10e-3, 20e-3, 30e-3)
H_REF = 20e-3


def _solve(H, h_over_d=0.5, **kw):
    return solve_split_bottom(H=H, d=D, h=h_over_d * D, **kw)


@pytest.fixture(scope="module")
def heights():
    """The three fill heights at h = 0.5 d, each solved once; warnings recorded."""
    out = {}
    for H in H_LIST:
        with warnings.catch_warnings(record=True) as rec:
            warnings.simplefilter("always")
            sol = _solve(H)
        out[H] = (sol, [w.category for w in rec])
    return out


@pytest.fixture(scope="module")
def ref(heights):
    """The reference case d = 1.2 mm, H = 20 mm, h = 0.5 d, default guards and form."""
    return heights[H_REF][0]


def _rel(a, b):
    return abs(a - b) / abs(b)


# ---------------------------------------------------------------- the three heights
@pytest.mark.parametrize("H", H_LIST, ids=lambda H: f"H={H * 1e3:g}mm")
def test_converged_and_erf_profile(heights, H):
    sol, cats = heights[H]
    assert sol.converged, sol.message
    assert sol.success
    fit = sol.fit_erf()
    print(f"\nH = {H * 1e3:g} mm: R_c = {fit.R_c * 1e3:.3f} mm, W = {fit.W * 1e3:.3f} mm, "
          f"misfit {fit.max_misfit:.4f}, {sol.iterations} Newton iterations")
    assert fit.max_misfit < 0.01
    # the band is inside the cell, on the inner side of the split
    assert RI < fit.R_c < RS
    assert 0 < fit.W < RS - RI
    assert ShallowLayerWarning not in cats
    assert NonConvergenceWarning not in cats


@pytest.mark.parametrize("H", H_LIST, ids=lambda H: f"H={H * 1e3:g}mm")
def test_shear_zone_centre_follows_the_experimental_law(heights, H):
    sol, _ = heights[H]
    Rc_law = RS * (1.0 - (H / RS) ** 2.5)
    Rc = sol.fit_erf().R_c
    assert abs(Rc - Rc_law) < 1e-3, (Rc, Rc_law)
    # at H = 10 mm the law's inward shift is only 0.4 mm, inside the 1 mm above: the band must
    # also have moved inward from the split by at least half of it
    assert RS - Rc > 0.5 * (RS - Rc_law), (Rc, Rc_law)


def test_width_grows_with_height(heights):
    W = [heights[H][0].fit_erf().W for H in H_LIST]
    assert np.all(np.diff(W) > 0), W


def test_centre_moves_inwards_with_height(heights):
    Rc = [heights[H][0].fit_erf().R_c for H in H_LIST]
    assert np.all(np.diff(Rc) < 0), Rc


@pytest.mark.parametrize("H", H_LIST, ids=lambda H: f"H={H * 1e3:g}mm")
def test_fields_finite_and_omega_bounded(heights, H):
    sol, _ = heights[H]
    for name in ("omega", "g", "mu", "I", "P", "v_theta", "gamma_dot"):
        arr = np.asarray(getattr(sol, name))
        assert arr.shape == sol.r.shape, name
        assert np.all(np.isfinite(arr)), name
    # maximum principle of the momentum equation: 0 <= omega <= 1
    assert sol.omega.min() >= -1e-6
    assert sol.omega.max() <= 1.0 + 1e-6
    assert np.all(sol.g > 0)


def _P_exact(H, z):
    # hydrostatic pressure with the surcharge: P = phi rho_s G (H - z) + surcharge phi rho_s G d
    mat = granular_fluidity.GLASS_BEADS
    gam = mat.phi * mat.rho_s * granular_fluidity.GRAVITY
    return gam * (H - z) + Guards().surcharge * gam * D


def test_nodal_pressure_matches_the_quadrature_point_pressure(ref):
    # the nodal P (used for the output fields) and the quadrature-point P (used by the
    # equations) come from different code paths; P is linear in z, so the nodal field
    # interpolated to the quadrature points must reproduce the latter exactly
    val, _ = ref.disc.to_quadrature(ref.P)
    np.testing.assert_allclose(val, ref.disc.P, rtol=1e-12)


def test_nodal_pressure_is_hydrostatic_on_top_and_floor(ref):
    np.testing.assert_allclose(ref.P, _P_exact(H_REF, ref.z), rtol=1e-9)


@pytest.mark.parametrize("H", H_LIST, ids=lambda H: f"H={H * 1e3:g}mm")
def test_torque_balance(heights, H):
    sol, _ = heights[H]
    T_rot = sol.torque("rotating")
    T_fix = sol.torque("fixed")
    assert T_rot > 0  # the rotating part drives the material
    assert abs(T_rot + T_fix) < 1e-6 * abs(T_rot)
    assert sol.torque("total") == pytest.approx(T_rot + T_fix, abs=1e-12 * abs(T_rot))


def test_torque_grows_with_height(heights):
    T = [heights[H][0].torque("rotating") for H in H_LIST]
    assert np.all(np.diff(T) > 0), T


# ---------------------------------------------------------------- mesh convergence
def test_mesh_convergence(ref, record_property):
    fine = _solve(H_REF, h_over_d=0.25)
    assert fine.converged
    a, b = ref.fit_erf(), fine.fit_erf()
    dRc, dW = _rel(a.R_c, b.R_c), _rel(a.W, b.W)
    print(f"\nmesh 0.5d -> 0.25d: R_c {a.R_c * 1e3:.4f} -> {b.R_c * 1e3:.4f} mm ({dRc:.2e}), "
          f"W {a.W * 1e3:.4f} -> {b.W * 1e3:.4f} mm ({dW:.2e})")
    record_property("mesh_dRc_rel", dRc)
    record_property("mesh_dW_rel", dW)
    assert dRc < 1e-3  # 0.08 mm, about 1% of W
    assert dW < 0.01
    assert b.max_misfit < 0.01
    # torque (a quantity away from the split singularity) converges too
    assert _rel(ref.torque("rotating"), fine.torque("rotating")) < 0.03


# ---------------------------------------------------------------- the two forms
def test_form_difference(ref, record_property, capsys):
    dyn = _solve(H_REF, form="dynamic2014")
    assert ref.converged and dyn.converged
    a, b = ref.fit_erf(), dyn.fit_erf()
    for v in (a.R_c, a.W, b.R_c, b.W):
        assert math.isfinite(v)
    assert a.W > 0 and b.W > 0
    # the forms share the local limit (g = g_loc above mu_s, 0 below) and differ only in how
    # the fluidity decays: the bands must coincide to a small fraction of their width
    assert abs(b.R_c - a.R_c) < 0.1 * a.W
    assert abs(b.W - a.W) < 0.1 * a.W
    dRc, dW = (b.R_c - a.R_c) / a.R_c, (b.W - a.W) / a.W
    with capsys.disabled():  # shown in the CI log even when the test passes
        print(f"\npnas2013:    R_c = {a.R_c * 1e3:.4f} mm, W = {a.W * 1e3:.4f} mm"
              f"\ndynamic2014: R_c = {b.R_c * 1e3:.4f} mm, W = {b.W * 1e3:.4f} mm"
              f"\n(dynamic - pnas)/pnas: R_c {dRc:+.3e}, W {dW:+.3e}")
    record_property("form_dRc_rel", dRc)
    record_property("form_dW_rel", dW)


# ---------------------------------------------------------------- guards
GUARD_DEFAULTS = Guards()


def _guard_shift(ref, name, value):
    sol = _solve(H_REF, **{name: value})
    assert sol.converged
    assert sol.params[name] == value
    a, b = ref.fit_erf(), sol.fit_erf()
    return _rel(b.R_c, a.R_c), _rel(b.W, a.W)


def test_guard_defaults_are_the_documented_ones():
    assert GUARD_DEFAULTS.surcharge == 0.01
    assert GUARD_DEFAULTS.fluidity_floor == 1e-9
    assert GUARD_DEFAULTS.grad_eps == 0.0


@pytest.fixture(scope="module")
def surcharge_shifts(ref):
    s0 = GUARD_DEFAULTS.surcharge
    return {f: _guard_shift(ref, "surcharge", f * s0) for f in (0.5, 2.0)}


def test_surcharge_does_not_move_Rc(surcharge_shifts, record_property):
    for f, (dRc, dW) in surcharge_shifts.items():
        print(f"\nsurcharge x{f}: R_c {dRc:.2e}, W {dW:.2e}")
        record_property(f"surcharge_x{f}_dRc_rel", dRc)
        record_property(f"surcharge_x{f}_dW_rel", dW)
        assert dRc < 1e-3


def test_surcharge_does_not_move_W(surcharge_shifts):
    for f, (dRc, dW) in surcharge_shifts.items():
        assert dW < 1e-3, f"surcharge x{f}: W moved by {dW:.2e}"


def test_smaller_surcharge_is_negligible():
    # supports the suggested fix: around surcharge = 0.01 the guard no longer moves R_c, W
    base = _solve(H_REF, surcharge=0.01)
    a = base.fit_erf()
    for v in (0.005, 0.02):
        b = _solve(H_REF, surcharge=v).fit_erf()
        assert _rel(b.R_c, a.R_c) < 1e-3
        assert _rel(b.W, a.W) < 1e-3


@pytest.mark.parametrize("factor", [0.5, 2.0])
def test_fluidity_floor_does_not_move_the_answer(ref, factor, record_property):
    dRc, dW = _guard_shift(ref, "fluidity_floor", factor * GUARD_DEFAULTS.fluidity_floor)
    print(f"\nfluidity_floor x{factor}: R_c {dRc:.2e}, W {dW:.2e}")
    record_property("dRc_rel", dRc)
    record_property("dW_rel", dW)
    assert dRc < 1e-3
    assert dW < 1e-3


def test_grad_eps_off_by_default_hides_no_dependence(ref, record_property):
    assert GUARD_DEFAULTS.grad_eps == 0.0
    assert ref.params["grad_eps"] == 0.0
    # the rounding has a visible effect at 1e-4 and it vanishes as grad_eps -> 0, so leaving
    # it off hides no dependence on it
    shifts = {eps: _guard_shift(ref, "grad_eps", eps) for eps in (1e-4, 1e-5)}
    print("\n" + ", ".join(f"grad_eps {e:g}: R_c {a:.2e}, W {b:.2e}"
                           for e, (a, b) in shifts.items()))
    dRc, dW = shifts[1e-5]
    record_property("dRc_rel", dRc)
    record_property("dW_rel", dW)
    assert dRc < 1e-3
    assert dW < 1e-3
    assert dW < 0.3 * shifts[1e-4][1]


# ---------------------------------------------------------------- solver failure path
def test_unconverged_solve_returns_with_warning():
    with pytest.warns(NonConvergenceWarning):
        sol = solve_split_bottom(H=10e-3, d=D, h=0.5 * D,
                                 options=SolverOptions(max_iter=1, raise_on_failure=False))
    assert sol.converged is False
    assert sol.success is False
    assert len(sol.history) > 0
    for name in ("omega", "g", "mu", "I", "P"):
        assert np.all(np.isfinite(getattr(sol, name))), name


def test_unconverged_solve_raises_by_default():
    with pytest.raises(SolverError) as info:
        solve_split_bottom(H=10e-3, d=D, h=0.5 * D, options=SolverOptions(max_iter=1))
    err = info.value
    assert len(err.history) > 0
    u, s = err.x  # the last iterate as nodal (omega, ln g)
    assert u.shape == s.shape and np.all(np.isfinite(u)) and np.all(np.isfinite(s))


# ---------------------------------------------------------------- output
def test_save_vtu_roundtrip(ref, tmp_path):
    path = ref.save(tmp_path / "x.vtu")
    m = meshio.read(path)
    np.testing.assert_array_equal(m.points[:, 0], ref.r)
    np.testing.assert_array_equal(m.points[:, 1], ref.z)
    for name in ("omega", "g", "mu", "I", "P", "v_theta"):
        np.testing.assert_allclose(m.point_data[name], getattr(ref, name), rtol=1e-15, atol=0,
                                   err_msg=name)
    assert sum(len(c.data) for c in m.cells) == ref.mesh.t.shape[1]


def test_summary_and_dict(ref, tmp_path):
    text = ref.summary()
    assert "R_c" in text and "W" in text
    dct = ref.to_dict()
    json.dumps(dct)  # serializable
    fit = ref.fit_erf()
    assert dct["R_c_m"] == fit.R_c
    assert dct["W_m"] == fit.W
    assert dct["converged"] is True
    p = ref.save_json(tmp_path / "x.json")
    assert json.loads(p.read_text())["W_m"] == fit.W
