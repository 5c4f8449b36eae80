"""Heap flow between rough side walls (flows/heap.py): the angle found for a given flow rate per
unit width, the flux integral, the flowing thickness and its growth with the width."""

import math

import numpy as np
import pytest

from granular_fluidity import InputError
from granular_fluidity.flows.chute import solve_chute
from granular_fluidity.flows.heap import flowing_thickness, heap_flux, solve_heap
from granular_fluidity.model.materials import GLASS_BEADS, GRAVITY

D = 1e-3
V = math.sqrt(GRAVITY * D)
Q = 0.3 * V * D  # m^2/s per unit width


@pytest.fixture(scope="module")
def heap10():
    return solve_heap(Q, 10 * D, D)


def test_flux_reached_is_q_and_the_bed_is_static(heap10) -> None:
    r = heap10
    assert r.converged and r.success
    assert abs(r.flux / Q - 1.0) < 1e-4  # the root search's flux_rtol
    assert math.atan(GLASS_BEADS.mu_s) < r.theta < math.atan(GLASS_BEADS.mu_s + 0.2)
    # measured 2026-12-25 (Q2, h = d, depth 2 W): theta = 0.440900 rad, thickness 4.913 d
    assert abs(r.thickness / D - 4.913) < 0.01
    # a creeping bed below the flowing layer: the velocity falls by about 100 every 5 d
    # (measured at the centre, relative to the surface: 1.8e-3 at 10 d, 1.7e-5 at 15 d,
    # 2.8e-7 at 19 d, near the base)
    ratio = [np.interp(y * D, r.y, r.v_centre) / r.v_centre[0] for y in (10.0, 15.0)]
    assert ratio[0] < 3e-3 and ratio[1] < 0.02 * ratio[0]
    # the surface velocity is largest at the centre and zero at the rough walls
    assert r.v_surface[0] == 0.0 and r.v_surface[-1] == 0.0
    assert abs(np.max(r.v_surface) - r.u_surface) < 1e-9 * r.u_surface


def test_the_walls_carry_the_weight_and_the_stress_ratio_falls(heap10) -> None:
    # the mechanism: the drag of the walls and the base balances the weight along the slope
    # (and the surcharge's traction on the surface); measured to 1e-12 (the reactions are the
    # weak residual's), the walls carrying 69% of it in a box 2 W deep
    r, m = heap10, GLASS_BEADS
    sol = r.solution
    p_top = sol.params["surcharge"] * m.phi * m.rho_s * GRAVITY * math.cos(r.theta) * D
    weight = m.phi * m.rho_s * GRAVITY * math.sin(r.theta) * r.width * r.depth
    drag = sol.boundary_torques()  # N/m on the grains per rough tag
    total = weight + p_top * math.tan(r.theta) * r.width
    assert abs(sum(drag.values()) / total + 1.0) < 1e-9
    walls = -(drag["wall_left"] + drag["wall_right"]) / total
    assert 0.6 < walls < 0.8
    # at the centre the stress ratio is tan(theta) at the surface and falls with the depth,
    # below mu_s within the flowing layer (measured: 0.466 at 0.05 d, tan(theta) = 0.472;
    # below mu_s from 3.9 d, the thickness 4.9 d: the nonlocal flow reaches beyond)
    y = np.array([0.05, 1.0, 2.0, 3.0, 4.0, 6.0, 10.0, 15.0]) * D
    mu = np.asarray(sol.value_at("mu", np.full_like(y, r.width / 2), r.depth - y))
    assert abs(mu[0] / math.tan(r.theta) - 1.0) < 0.02
    assert np.all(np.diff(mu) < 0.0)
    crossing = float(np.interp(-m.mu_s, -mu, y))
    assert 0.6 * r.thickness < crossing < r.thickness


def test_the_dynamic_form_reaches_q_too(heap10) -> None:
    # the same search with dynamic2014 (measured: theta 0.45053 rad, 0.0096 rad steeper than
    # pnas2013's, whose source keeps g nearer g_loc; thickness 4.913 d, the same to 0.01%)
    r = solve_heap(Q, 10 * D, D, form="dynamic2014")
    assert r.converged and abs(r.flux / Q - 1.0) < 1e-4
    assert abs(r.theta - 0.45053) < 1e-4 and r.theta > heap10.theta
    assert abs(r.thickness / heap10.thickness - 1.0) < 1e-3


def test_flux_integral_against_a_quadrature_of_samples(heap10) -> None:
    # heap_flux integrates the element field exactly; a tensor Simpson rule on samples of the
    # same field (every element's Q2 interpolant is biquadratic: Simpson is exact on each
    # element when its points are the element's nodes) must give the same number
    sol = heap10.solution
    W, H = heap10.width, heap10.depth
    nx, nz = round(W / D), round(H / D)
    x = np.linspace(0.0, W, 2 * nx + 1)
    z = np.linspace(0.0, H, 2 * nz + 1)
    X, Z = np.meshgrid(x, z, indexing="ij")
    u = V * np.asarray(sol.value_at("omega", X, Z))

    def simpson(n: int, h: float) -> np.ndarray:
        w = np.ones(2 * n + 1)
        w[1::2], w[2:-1:2] = 4.0, 2.0
        return w * h / 6.0

    wx, wz = simpson(nx, W / nx), simpson(nz, H / nz)
    total = float(wx @ u @ wz) / W
    assert abs(total / heap_flux(sol, V, W) - 1.0) < 1e-10


def test_flux_grows_with_the_angle() -> None:
    # the root search assumes the flux monotone in theta: measured at three slopes
    flux = []
    for excess in (0.03, 0.05, 0.08):
        sol = solve_chute(math.atan(GLASS_BEADS.mu_s + excess), 10 * D, 20 * D, D)
        flux.append(heap_flux(sol, V, 10 * D))
    assert flux[0] < flux[1] < flux[2]


def test_depth_of_the_box_does_not_move_the_answer(heap10) -> None:
    # measured: from 2 W to 4 W deep theta moves by 1e-8 rad and the thickness by < 1e-5 d;
    # the stated bounds (1e-6 rad, 1e-3 d) leave room for the root search's tolerance
    deep = solve_heap(Q, 10 * D, D, depth=40 * D)
    assert abs(deep.theta - heap10.theta) < 1e-6
    assert abs(deep.thickness - heap10.thickness) < 1e-3 * D


def test_thickness_converges_under_refinement(heap10) -> None:
    # measured (W = 10 d): thickness 4.9066, 4.9134, 4.9163 d at h = 2d, d, d/2 (differences
    # 6.8e-3 and 2.9e-3 d: ratio 2.4); theta 0.441251, 0.440900, 0.441014 rad. The test runs
    # h = 2 d against h = d (the d/2 solve takes 15 s) and checks the difference stated
    coarse = solve_heap(Q, 10 * D, D, h=2 * D)
    assert abs(coarse.thickness - heap10.thickness) < 0.01 * D
    assert abs(coarse.theta - heap10.theta) < 5e-4


def test_thickness_grows_with_the_width() -> None:
    # Jop, Forterre & Pouliquen's observation, at a fixed flow rate per unit width
    # (Q = d sqrt(G d)), on meshes of W/10 so that the test stays short (the benchmark,
    # bench_incline.py --heap, runs h = d). Measured: thickness 5.758, 7.759 and 10.559 d at
    # W = 10, 20 and 40 d, the angle falling from 0.5090 to 0.4288 and 0.3943 rad; the
    # least-squares power law has the exponent 0.437 (0.443 at h = d, over W = 10 to 40 d). The
    # tolerance 0.01 on it is about the change from h = W/10 to h = d
    widths = np.array([10.0, 20.0, 40.0])
    res = [solve_heap(1.0 * V * D, w * D, D, h=w * D / 10) for w in widths]
    t = np.array([r.thickness / D for r in res])
    assert np.all(np.diff(t) > 0.0)
    assert np.all(np.diff([r.theta for r in res]) < 0.0)
    exponent = float(np.polyfit(np.log(widths), np.log(t), 1)[0])
    assert abs(exponent - 0.437) < 0.01


def test_flowing_thickness_of_an_exponential() -> None:
    # v = exp(-y / L) falls to 0.1 at y = L ln 10; the interpolation is linear in ln v, exact
    y = np.linspace(0.0, 10.0, 41)
    assert abs(flowing_thickness(y, np.exp(-y / 1.7), 0.1) - 1.7 * math.log(10.0)) < 1e-12


def test_smooth_walls_have_no_static_bed() -> None:
    # why solve_heap refuses smooth walls: they carry no weight, the stress ratio is tan(theta)
    # at every depth and the whole box flows. Halfway down a box 2 W deep the velocity is
    # still most of the surface's (measured 0.63; Bagnold's local profile gives
    # 1 - 0.5^1.5 = 0.65), against 1.8e-3 at the depth W between rough walls
    theta = math.atan(GLASS_BEADS.mu_s + 0.04)
    sol = solve_chute(theta, 10 * D, 20 * D, D, walls="smooth", h=2 * D)
    top = sol.value_at("omega", 5 * D, 20 * D)
    assert sol.value_at("omega", 5 * D, 10 * D) > 0.5 * top > 0.0


def test_a_search_that_misses_its_tolerance_says_so() -> None:
    # flux_rtol far below what the angle's resolution (xtol 1e-12 rad) can give: the search
    # ends on the bracket's width, and the result says it did not converge, with a warning
    with pytest.warns(RuntimeWarning, match="outside flux_rtol"):
        r = solve_heap(Q, 10 * D, D, h=2 * D, flux_rtol=1e-15)
    assert not r.converged and not r.success and "outside flux_rtol" in r.message
    assert abs(r.flux / Q - 1.0) < 1e-6  # still the best angle found


def test_a_flux_beyond_theta_max_is_refused() -> None:
    with pytest.raises(InputError, match="more than the flux at theta_max"):
        solve_heap(10 * V * D, 10 * D, D, h=2 * D, theta_max=math.atan(GLASS_BEADS.mu_s + 0.05))


def test_bad_input() -> None:
    with pytest.raises(InputError, match="smooth side walls carry no"):
        solve_heap(Q, 10 * D, D, walls="smooth")
    with pytest.raises(InputError, match="Q"):
        solve_heap(-1.0, 10 * D, D)
    with pytest.raises(InputError, match="width"):
        solve_heap(Q, 0.0, D)
    with pytest.raises(InputError, match="theta_max"):
        solve_heap(Q, 10 * D, D, theta_max=0.1)
    with pytest.raises(InputError, match="fraction"):
        solve_heap(Q, 10 * D, D, fraction=1.0)
