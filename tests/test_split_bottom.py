"""The shallow split-bottom cell (Henann & Kamrin 2013, Figs. 1-2), d = 1.2 mm, SI units.

Checks against the experimental laws the paper compares with (shear-zone centre
(R_s - R_c)/R_s = (H/R_s)^(5/2), error-function surface flow within 0.01, W growing with H),
against exact properties of the problem (omega in [0, 1]; the torques of the walls equal the
torques of their wall shear stress as the mesh is refined; the rotating part's torque is the
dissipated power over Omega), mesh convergence, the guards' influence, the failure path of the
solver, and the output. Torques from the fields are computed in tests/wall_stress.py with the
test's own hydrostatic pressure and weights.
"""

import json
import re
import warnings

import meshio
import numpy as np
import pytest
from scipy.optimize import curve_fit
from scipy.special import erf

from granular_fluidity import (
    Guards,
    NonConvergenceWarning,
    ShallowLayerWarning,
    SolverError,
    SolverOptions,
    solve_split_bottom,
)
from wall_stress import dissipation_torque, wall_torque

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


@pytest.fixture(scope="module")
def coarse():
    """The three fill heights at h = d (for rates of convergence)."""
    return {H: _solve(H, h_over_d=1.0) for H in H_LIST}


@pytest.fixture(scope="module")
def fine():
    """The reference case at the paper's mesh, h = 0.25 d."""
    return _solve(H_REF, h_over_d=0.25)


def _rel(a, b):
    return abs(a - b) / abs(b)


# ---------------------------------------------------------------- the three heights
@pytest.mark.parametrize("H", H_LIST, ids=lambda H: f"H={H * 1e3:g}mm")
def test_converged_and_erf_profile(heights, H):
    sol, cats = heights[H]
    assert sol.converged, sol.message
    assert sol.success
    fit = sol.fit_erf()
    print(
        f"\nH = {H * 1e3:g} mm: R_c = {fit.R_c * 1e3:.3f} mm, W = {fit.W * 1e3:.3f} mm, "
        f"misfit {fit.max_misfit:.4f}, {sol.iterations} Newton iterations"
    )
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


@pytest.mark.parametrize("H", H_LIST, ids=lambda H: f"H={H * 1e3:g}mm")
def test_torque_is_the_dissipated_power(heights, coarse, H):
    """The rotating part (omega = 1) puts in the power Omega T_rot that the flow dissipates,
    int sigma:D dV = 2 pi int eta gamma_dot^2 r dr dz (the fixed parts do no work). The
    dissipation is computed from the fields with the test's own hydrostatic pressure
    P = phi rho_s G (H - z) + p_top, viscosity P / g_e and gamma_dot = Omega r |grad omega|
    (tests/wall_stress.py), so this checks the pressure the solver uses through a quantity
    that depends on it (the torque scales with P), the momentum weight Omega r^3 and the
    reactions; and once more with the output pressure field ``sol.P`` in place of the test's.

    Tolerance 5e-4 relative. The two differ only by quadrature (order 4 here, 3 in the solver)
    and the Newton tolerance: measured 8.1e-5 / 2.0e-5 (H = 10 mm, h = d / 0.5 d), 4.7e-5 /
    1.2e-5 (20 mm), 3.5e-5 / 9.5e-6 (30 mm), falling as h^2. The margin over the largest is 6;
    a pressure scaled by 1.02 misses by 2e-2."""
    for sol in (coarse[H], heights[H][0]):
        T_rot = sol.torque("rotating")
        assert T_rot > 0  # the rotating part drives the material
        T_diss = dissipation_torque(sol)
        T_diss_P = dissipation_torque(sol, P=sol.P)
        print(
            f"\nH = {H * 1e3:g} mm, h = {sol.params['h_m'] * 1e3:.2g} mm: T_rot = {T_rot:.7g}, "
            f"dissipation/Omega = {T_diss:.7g} ({T_diss / T_rot - 1:+.1e}), with sol.P "
            f"{T_diss_P / T_rot - 1:+.1e}"
        )
        assert T_diss == pytest.approx(T_rot, rel=5e-4)
        assert T_diss_P == pytest.approx(T_rot, rel=5e-4)


def _wall_differences(sol):
    """Relative difference of the wall-stress torque to the reaction torque, inner and outer
    wall."""
    return np.array(
        [wall_torque(sol, name) / sol.torque(name) - 1.0 for name in ("inner", "outer")]
    )


@pytest.mark.parametrize("H", H_LIST, ids=lambda H: f"H={H * 1e3:g}mm")
def test_wall_torques_from_the_wall_stress(heights, coarse, H):
    """The torque of each wall from its shear stress, T = 2 pi Omega int eta r^3 d_n omega ds
    (one-sided gradient of the bilinear omega in the wall elements, first-order accurate;
    tests/wall_stress.py), converges to the wall's reaction torque: the relative difference
    at least halves from h = d to h = 0.5 d (first order) and is below 15% at 0.5 d (measured
    at most 8.9%, a margin of 1.7). Measured ratios 3.4 to 6.4
    (inner -25% -> -6.3%, outer +32% -> +8.9% at 10 mm; -12% -> -2.8%, +24% -> +7.1% at
    20 mm; -6.0% -> -0.94%, +20% -> +5.9% at 30 mm). A wrong momentum weight (r^2) is off by
    a factor r ~ 0.1 on the walls.

    The walls only: the floor segments meet at the split, where omega jumps (docs/model.md), the
    fluidity stays bounded and the shear stress grows like 1/distance, so each floor torque
    grows like ln(1/h) in the continuum (the reactions of floor[0] and floor[1] grow by
    7e-4 N m per halving of h down to 0.125 d) and their wall-stress torques do not converge
    to them at a rate. The inner wall (omega = 0) and the outer wall (omega = 1) are 20 mm from
    the split."""
    e_c, e_f = _wall_differences(coarse[H]), _wall_differences(heights[H][0])
    print(
        f"\nH = {H * 1e3:g} mm, (T_wall - T_reaction)/T_reaction, inner/outer: h = d {e_c}, "
        f"h = 0.5 d {e_f}"
    )
    assert np.all(np.abs(e_f) <= 0.5 * np.abs(e_c)), (e_c, e_f)
    assert np.all(np.abs(e_f) < 0.15), e_f


def test_wall_torques_converge_under_refinement(ref, coarse, fine):
    """The same on three meshes (d, 0.5 d, 0.25 d) at H = 20 mm: the relative difference
    falls at least at first order at each halving, and is below 3% at 0.25 d. Measured inner
    -12.4%, -2.76%, -0.40% (order 2.2, 2.8), outer +24.4%, +7.05%, +2.08% (order 1.8, 1.8);
    at 0.125 d (not run here) +0.07% and +0.63%. The wall reactions themselves change by
    2e-3 and 5e-4 (inner, outer) from 0.5 d to 0.25 d."""
    e = np.array([_wall_differences(s) for s in (coarse[H_REF], ref, fine)])
    order = np.log2(np.abs(e[:-1]) / np.abs(e[1:]))
    print(
        f"\n(T_wall - T_reaction)/T_reaction, rows h = d, 0.5 d, 0.25 d; inner, outer:\n{e}"
        f"\norder:\n{order}"
    )
    assert np.all(order >= 1.0), order
    assert np.all(np.abs(e[-1]) < 0.03), e[-1]
    for name in ("inner", "outer"):
        assert _rel(ref.torque(name), fine.torque(name)) < 0.01


def test_torque_grows_with_height(heights):
    T = [heights[H][0].torque("rotating") for H in H_LIST]
    assert np.all(np.diff(T) > 0), T


# ---------------------------------------------------------------- mesh convergence
def test_mesh_convergence(ref, coarse, fine, record_property):
    """R_c and W on h = d, 0.5 d, 0.25 d: each change at least halves with each halving of h
    (first order; measured ratios 35 for R_c, 6.6 for W), R_c moves by less than 1e-3 (about
    1% of W) and W by less than 1% from 0.5 d to 0.25 d (measured 3.9e-6 and 0.85%; W at
    0.125 d, not run here, is 0.13% below its 0.25 d value).

    The torque of the rotating part is not among the converging quantities: its floor
    segment meets the split, where omega jumps, |grad omega| ~ 1/(pi distance), while the
    fluidity stays bounded (g <= max g_loc <= sqrt(P/rho_s)/(b d), maximum principle of the
    fluidity equation), so eta = P/g is bounded below, the floor shear stress grows like
    1/distance and each floor torque like ln(1/h). Measured: 0.05261, 0.05356, 0.05433,
    0.05506 N m at h = d, 0.5 d, 0.25 d, 0.125 d, 9.5e-4, 7.7e-4, 7.3e-4 N m more per halving.
    The walls' torques, away from the split, converge
    (test_wall_torques_converge_under_refinement)."""
    assert fine.converged
    fits = [s.fit_erf() for s in (coarse[H_REF], ref, fine)]
    Rc = np.array([f.R_c for f in fits])
    W = np.array([f.W for f in fits])
    dRc, dW = _rel(Rc[1], Rc[2]), _rel(W[1], W[2])
    print(f"\nmesh d, 0.5 d, 0.25 d: R_c {Rc * 1e3} mm, W {W * 1e3} mm")
    record_property("mesh_dRc_rel", dRc)
    record_property("mesh_dW_rel", dW)
    for x in (Rc, W):
        steps = np.abs(np.diff(x))
        assert steps[1] <= 0.5 * steps[0], x
    assert dRc < 1e-3
    assert dW < 0.01
    assert fits[2].max_misfit < 0.01


# ---------------------------------------------------------------- the two forms
def test_form_difference(ref, fine, record_property, capsys):
    """The two fluidity forms share the local limit and differ in how the fluidity decays
    where the flow is slower than local. docs/model.md: mesh-converged, at d = 1.2 mm and H = 20 mm,
    W differs by about 3% between them (one significant digit: 2.5% to 3.5%).

    The discretization error of dW = (W_dyn - W_pnas)/W_pnas at 0.25 d is bounded by its
    change from 0.5 d, delta (for any order of convergence >= 1), so |dW(0.25 d)| must lie
    within 0.5% + delta of 3%. Measured dW: -2.08% (h = d), +2.43% (0.5 d), +3.04% (0.25 d),
    +3.11% (0.125 d, not run here); delta = 0.61%. The band centres coincide to within 1% of W:
    measured 0.52% (0.5 d), 0.30% (0.25 d), 0.25% (0.125 d), a margin of 3."""
    dyn = {
        0.5: _solve(H_REF, form="dynamic2014"),
        0.25: _solve(H_REF, h_over_d=0.25, form="dynamic2014"),
    }
    pnas = {0.5: ref, 0.25: fine}
    dW, dRc = {}, {}
    for k in (0.5, 0.25):
        assert pnas[k].converged and dyn[k].converged
        a, b = pnas[k].fit_erf(), dyn[k].fit_erf()
        dW[k] = (b.W - a.W) / a.W
        dRc[k] = (b.R_c - a.R_c) / a.W
    delta = abs(dW[0.25] - dW[0.5])
    a, b = fine.fit_erf(), dyn[0.25].fit_erf()
    with capsys.disabled():  # shown in the CI log even when the test passes
        print(
            f"\nh = 0.25 d: pnas2013:    R_c = {a.R_c * 1e3:.4f} mm, W = {a.W * 1e3:.4f} mm"
            f"\n            dynamic2014: R_c = {b.R_c * 1e3:.4f} mm, W = {b.W * 1e3:.4f} mm"
            f"\n(dynamic - pnas)/pnas W: {dW[0.5]:+.3e} (0.5 d), {dW[0.25]:+.3e} (0.25 d); "
            f"R_c shift / W: {dRc[0.5]:+.2e}, {dRc[0.25]:+.2e}"
        )
    record_property("form_dRc_over_W", dRc[0.25])
    record_property("form_dW_rel", dW[0.25])
    assert abs(abs(dW[0.25]) - 0.03) <= 0.005 + delta, (dW, delta)
    assert abs(dRc[0.25]) < 0.01, dRc


# ---------------------------------------------------------------- guards
GUARD_DEFAULTS = Guards()


def _guard_shift(ref, name, value):
    sol = _solve(H_REF, guards=Guards(**{name: value}))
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
    for f, (_dRc, dW) in surcharge_shifts.items():
        assert dW < 1e-3, f"surcharge x{f}: W moved by {dW:.2e}"


def test_smaller_surcharge_is_negligible():
    # supports the suggested fix: around surcharge = 0.01 the guard no longer moves R_c, W
    base = _solve(H_REF, guards=Guards(surcharge=0.01))
    a = base.fit_erf()
    for v in (0.005, 0.02):
        b = _solve(H_REF, guards=Guards(surcharge=v)).fit_erf()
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
    print(
        "\n" + ", ".join(f"grad_eps {e:g}: R_c {a:.2e}, W {b:.2e}" for e, (a, b) in shifts.items())
    )
    dRc, dW = shifts[1e-5]
    record_property("dRc_rel", dRc)
    record_property("dW_rel", dW)
    assert dRc < 1e-3
    assert dW < 1e-3
    assert dW < 0.3 * shifts[1e-4][1]


# ---------------------------------------------------------------- solver failure path
def test_unconverged_solve_returns_with_warning():
    with pytest.warns(NonConvergenceWarning):
        sol = solve_split_bottom(
            H=10e-3, d=D, h=0.5 * D, options=SolverOptions(max_iter=1, raise_on_failure=False)
        )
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
        np.testing.assert_allclose(
            m.point_data[name], getattr(ref, name), rtol=1e-15, atol=0, err_msg=name
        )
    assert sum(len(c.data) for c in m.cells) == ref.mesh.t.shape[1]


def _independent_erf_fit(r, om):
    """Least-squares fit of Eq. 5 done here with scipy (not the package's fit_erf): start at
    the split radius and a width of 5 mm, tight tolerances."""

    def model(x, Rc, W):
        return 0.5 + 0.5 * erf((x - Rc) / W)

    p, _ = curve_fit(model, r, om, p0=[RS, 5e-3], xtol=1e-12, ftol=1e-12, maxfev=20000)
    Rc, W = float(p[0]), abs(float(p[1]))
    return Rc, W, float(np.max(np.abs(model(r, Rc, W) - om)))


def test_summary_and_dict(ref, tmp_path):
    """summary(), to_dict() and save_json() report the erf fit of the surface flow and the
    torque: compared with a fit done here on the nodes at z = H picked from the fields, and
    with the dissipated power over Omega (tests/wall_stress.py). The least-squares optimum is
    unique, so the two fits agree to the fits' tolerance (1e-6 relative here; measured 1e-9);
    the summary rounds R_c and W to 1 um and the torque to 5 digits."""
    top = np.abs(ref.z - H_REF) <= 1e-9 * H_REF
    k = np.argsort(ref.r[top])
    r, om = ref.r[top][k], ref.omega[top][k]
    r_s, om_s = ref.surface_profile()
    np.testing.assert_array_equal(r_s, r)
    np.testing.assert_array_equal(om_s, om)
    Rc, W, misfit = _independent_erf_fit(r, om)
    T = dissipation_torque(ref)

    dct = ref.to_dict()
    json.dumps(dct)  # serializable
    assert dct["converged"] is True
    assert dct["R_c_m"] == pytest.approx(Rc, rel=1e-6)
    assert dct["W_m"] == pytest.approx(W, rel=1e-6)
    assert dct["erf_max_misfit"] == pytest.approx(misfit, rel=1e-4, abs=1e-6)
    assert dct["torque_rotating_Nm"] == pytest.approx(T, rel=5e-4)
    np.testing.assert_array_equal(dct["surface_r_m"], r)
    np.testing.assert_array_equal(dct["surface_omega"], om)

    back = json.loads(ref.save_json(tmp_path / "x.json").read_text())
    from granular_fluidity.workflows.record_file import PROVENANCE_KEYS

    assert list(back)[-len(PROVENANCE_KEYS) :] == list(PROVENANCE_KEYS)  # one writer
    assert back["W_m"] == pytest.approx(W, rel=1e-6)
    assert back["R_c_m"] == pytest.approx(Rc, rel=1e-6)

    text = ref.summary()
    m = re.search(r"R_c = ([0-9.]+) mm\s+W = ([0-9.]+) mm\s+erf misfit = ([0-9.]+)", text)
    assert m, text
    assert float(m.group(1)) == pytest.approx(Rc * 1e3, abs=5.1e-4)
    assert float(m.group(2)) == pytest.approx(W * 1e3, abs=5.1e-4)
    assert float(m.group(3)) == pytest.approx(misfit, abs=5.1e-5)
    m = re.search(r"torque on rotating part = ([0-9.eE+-]+) N m", text)
    assert m, text
    assert float(m.group(1)) == pytest.approx(T, rel=5e-4)
