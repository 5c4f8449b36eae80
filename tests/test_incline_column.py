"""The inclined layer on the finite-element column (gravity along the flow in the momentum
weak form) against the independent 1-D solver of flows/incline.py, which integrates the
velocity from the fluidity in closed form at the known stress ratio tan(theta)."""

import math

import numpy as np
import pytest

from granular_fluidity import InputError
from granular_fluidity.fem.forms import quad_state
from granular_fluidity.flows.incline import solve_incline
from granular_fluidity.flows.incline_column import solve_incline_column
from granular_fluidity.model.guards import Guards
from granular_fluidity.model.materials import GLASS_BEADS, GRAVITY

D = 1e-3
THETA = math.radians(24.0)


@pytest.mark.parametrize("form", ["pnas2013", "dynamic2014"])
@pytest.mark.parametrize("base", ["dirichlet", "zero_flux"])
def test_surface_velocity_matches_the_1d_solver(form: str, base: str) -> None:
    # The stated requirement is 1e-4. Measured (h = d/40, H = 20 d): 7.2e-5 (pnas2013,
    # g = 0 at the base), 2.0e-5 (dynamic2014, g = 0), 7.8e-6 and 7.1e-6 (zero flux); the
    # 1-D reference is converged to 1e-6 at this h (its own refinement to d/80).
    H = 20 * D
    col = solve_incline_column(THETA, H, D, form=form, base=base)
    ref = solve_incline(THETA, H, D, form=form, base=base)
    assert col.solution.converged
    assert abs(col.u_surface / ref.u_surface - 1.0) < 1e-4
    # the whole profile, on the same uniform nodes (zero flux) or interpolated (graded)
    v_ref = np.interp(col.z, ref.z, ref.v)
    assert np.max(np.abs(col.v - v_ref)) < 2e-4 * ref.u_surface


def test_zero_flux_converges_at_second_order() -> None:
    # linear elements: the surface velocity's error falls by 4 per halving of h (measured
    # 1.26e-4, 3.1e-5, 7.8e-6 at d/10, d/20, d/40); 3 leaves room for the reference's own
    # error (1e-6)
    H = 20 * D
    ref = solve_incline(THETA, H, D, base="zero_flux", h=D / 80)
    errs = [
        abs(solve_incline_column(THETA, H, D, base="zero_flux", h=h).u_surface / ref.u_surface - 1)
        for h in (D / 10, D / 20, D / 40)
    ]
    assert errs[0] / errs[1] > 3.0 and errs[1] / errs[2] > 3.0


def test_g_zero_base_converges_under_refinement() -> None:
    # the graded elements at the base (ln g falls steeply there) make the error first order
    # (measured 2.3e-4 pnas2013 at d/20, 7.1e-5 at d/40); it must fall with h
    H = 20 * D
    ref = solve_incline(THETA, H, D, base="dirichlet", h=D / 80)
    errs = [
        abs(solve_incline_column(THETA, H, D, h=h).u_surface / ref.u_surface - 1)
        for h in (D / 10, D / 20, D / 40)
    ]
    assert errs[0] > errs[1] > errs[2]
    assert errs[2] < 1e-4


def test_base_guard_does_not_move_the_answer() -> None:
    # the Robin guard l = base_length d of g = 0 shifts the layer by about l: from the
    # default 1e-4 to 1e-5 the surface velocity moves by 1.0e-5 (pnas2013) and 1.1e-5
    # (dynamic2014), measured; 3e-5 is three times that, and 1e-3 moves it by 1e-4
    H = 20 * D
    for form in ("pnas2013", "dynamic2014"):
        a = solve_incline_column(THETA, H, D, form=form).u_surface
        b = solve_incline_column(THETA, H, D, form=form, base_length=1e-5).u_surface
        assert abs(a / b - 1.0) < 3e-5


def test_shear_stress_is_the_weight_along_the_slope() -> None:
    # Galerkin with linear elements: the element mean of the shear stress eta gamma_dot is the
    # exact tau = phi rho_s G sin(theta) (H - z) + p_top tan(theta) at the element's midpoint
    # (the load of a constant body force); round-off only
    H = 5 * D
    col = solve_incline_column(THETA, H, D, base="zero_flux", h=D / 4)
    disc = col.solution.disc
    st = quad_state(disc, col.solution.u, col.solution.s)
    dx = np.asarray(disc.basis.dx)
    tau_mean = np.sum(st.eta * st.gamma_dot * dx, axis=1) / np.sum(dx, axis=1)
    z_mid = np.mean(np.asarray(disc.basis.mesh.p)[0][disc.basis.mesh.t], axis=0)
    gamma = GLASS_BEADS.bulk_weight(GRAVITY)
    p_top = 0.01 * gamma * math.cos(THETA) * D
    tau = gamma * math.sin(THETA) * (H - z_mid) + p_top * math.tan(THETA)
    assert np.max(np.abs(tau_mean / tau - 1.0)) < 1e-8


@pytest.mark.parametrize(
    "kw, name",
    [
        ({"theta": 0.0}, "theta"),
        ({"theta": 2.0}, "theta"),
        ({"base": "slip"}, "base"),
        ({"base_length": 0.5}, "base_length"),
        ({"V": -1.0}, "V"),
        ({"h": 1.0}, "h"),
    ],
)
def test_bad_input_names_the_parameter(kw: dict, name: str) -> None:
    args = {"theta": THETA, "H": 5 * D, "d": D, **kw}
    with pytest.raises(InputError, match=name):
        solve_incline_column(**args)


def test_surcharge_guard_is_a_thin_extra_layer() -> None:
    # the surcharge is the weight (and drag) of a layer surcharge * d thick on the surface:
    # doubling it from 0.01 to 0.02 makes the layer 0.01 d thicker, which for a local-like
    # flow (u ~ H^(3/2)) is a relative 1.5 * 0.01 d / H = 7.5e-4 at H = 20 d. Measured: 8.0e-4
    # (pnas2013) and 1.46e-3 (dynamic2014); the guard moves the answer by less than 2e-3
    H = 20 * D
    for form in ("pnas2013", "dynamic2014"):
        a = solve_incline_column(THETA, H, D, form=form).u_surface
        b = solve_incline_column(THETA, H, D, form=form, guards=Guards(surcharge=0.02)).u_surface
        assert 0.0 < b / a - 1.0 < 2e-3
