"""The inclined layer in time (flows/incline_transient.py): start-up from rest to the steady
flow, the decay of a thin layer at the rate of the rest state's least stable mode, the arrest
of a flowing layer below its stopping angle, and the thickness where arrest sets in against
h_stop (the eigenvalue problem of flows/incline.py, an independent computation)."""

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from granular_fluidity import InputError
from granular_fluidity.flows.incline import h_stop, rest_state_growth_rate, solve_incline
from granular_fluidity.flows.incline_column import solve_incline_column
from granular_fluidity.flows.incline_transient import (
    arrest_thickness,
    late_growth_rate,
    transient_incline,
)
from granular_fluidity.model.materials import GLASS_BEADS, GRAVITY

D = 1e-3
THETA = math.radians(24.0)
T0 = GLASS_BEADS.t0


@pytest.mark.parametrize("ratio", [0.8, 1.2])
def test_growth_rate_from_rest_is_the_rest_states(ratio: float) -> None:
    # From the seed fluidity the least stable mode dominates after a few 1 / (lambda_2 -
    # lambda_1) = t0 / (8 (tan theta - mu_s)) ~ 2 t0; over 15-30 t0 the measured rate is
    # that of the linear eigenvalue problem of rest_state_growth_rate (400 elements there,
    # 30 here at h = d/10). Measured: relative difference below 3e-3 for both; 1e-2 leaves room
    # for the mesh (h = d/10) and the weak nonlinearity at the seed's fluidity.
    H = ratio * h_stop(THETA, D)
    run = transient_incline(
        THETA, H, D, 30 * T0, h=D / 10, save_times=np.linspace(15 * T0, 30 * T0, 11)
    )
    lam = late_growth_rate(run)
    ref = rest_state_growth_rate(THETA, H, D)
    assert np.sign(lam) == np.sign(ref)
    assert abs(lam / ref - 1.0) < 1e-2


def test_thick_layer_grows_to_the_steady_flow() -> None:
    # from rest, a layer twice h_stop (6 d) flows up to the steady state of the column, and
    # that is solve_incline's dynamic2014 flow up to the column's mesh error at h = d/20
    # (measured 4.9e-4; 1e-3)
    H, h = 6 * D, D / 20
    run = transient_incline(THETA, H, D, 1.0, h=h, until_steady=True)
    assert run.success and run.steady is not None
    top = int(np.argmax(run.disc.basis.doflocs[0]))
    V = math.sqrt(GRAVITY * D)
    col = solve_incline_column(THETA, H, D, form="dynamic2014", h=h)
    ref = solve_incline(THETA, H, D, form="dynamic2014")
    # the run's last state is steady to steady_tol (max|du/dt| below 1e-3 1/s in u = v/V):
    # measured 4.0e-5 from the steady column; 1e-3 allows for what relaxes more slowly
    assert abs(V * run.u[-1][top] / col.u_surface - 1.0) < 1e-3
    assert abs(V * run.steady.omega[top] / col.u_surface - 1.0) < 1e-6
    assert abs(col.u_surface / ref.u_surface - 1.0) < 1e-3


def test_flowing_layer_arrests_below_its_stopping_angle() -> None:
    # the steady flow at 24 degrees, run at 21 degrees, where h_stop = 17 d > H = 6 d: the
    # layer stops (tan(21 deg) > mu_s: only the nonlocal term arrests it), and once slow its
    # fluidity decays at the rest state's rate (measured: -0.013859 against -0.013827)
    H, h = 6 * D, D / 10
    theta = math.radians(21.0)
    assert h_stop(theta, D) > H and math.tan(theta) > GLASS_BEADS.mu_s
    start = solve_incline_column(THETA, H, D, form="dynamic2014", h=h).solution
    t_end = 0.15
    run = transient_incline(
        theta, H, D, t_end, h=h, start=start, save_times=np.linspace(0.1, t_end, 11)
    )
    E = run.kinetic_energy()
    assert run.success and E[-1] < 1e-10 * E[0]
    lam = late_growth_rate(run)
    ref = rest_state_growth_rate(theta, H, D)
    assert ref < 0 and abs(lam / ref - 1.0) < 1e-2


def test_arrest_thickness_is_h_stop() -> None:
    # bisection on H by the sign of the measured growth rate, to a bracket of 2e-4: measured
    # agreement with h_stop within 1e-3 (the mesh h = d/10 and the Robin guard shift the
    # stopping height by well under 1e-3); 2e-3 is the requirement stated here
    H_a = arrest_thickness(
        THETA, D, H_lo=2.5 * D, H_hi=3.5 * D, t_end=20 * T0, h=D / 10, rtol=2e-4,
        save_times=np.linspace(10 * T0, 20 * T0, 6),
    )  # fmt: skip
    assert abs(H_a / h_stop(THETA, D) - 1.0) < 2e-3


def test_robin_base_growth_rate_is_exact() -> None:
    # with a large guard l = 0.1 d the base condition dg/dz = g / l is a Robin condition whose
    # linear modes are cos(k (H - z)) with k tan(k H) = 1 / l: the growth rate is
    # tan(theta) - mu_s - (A d k)^2 (an independent closed form, to its root)
    H, ell = 3 * D, 0.1 * D
    k = brentq(lambda k: k * math.tan(k * H) - 1.0 / ell, 1e-6 / H, (math.pi / 2 - 1e-9) / H)
    ref = math.tan(THETA) - GLASS_BEADS.mu_s - (GLASS_BEADS.A * D * k) ** 2
    run = transient_incline(
        THETA, H, D, 30 * T0, h=D / 20, base_length=0.1,
        save_times=np.linspace(15 * T0, 30 * T0, 11),
    )  # fmt: skip
    assert abs(late_growth_rate(run) - ref) < 2e-4


def test_late_growth_rate_needs_saved_states() -> None:
    run = transient_incline(THETA, 2 * D, D, 2 * T0, h=D / 4)
    with pytest.raises(InputError, match="window"):
        late_growth_rate(run, window=1.5)
    with pytest.raises(InputError, match="t_end"):
        transient_incline(THETA, 2 * D, D, -1.0)


def test_zero_flux_base_has_no_stopping_height() -> None:
    # with zero flux at the base the least stable mode is the constant, growing at
    # tan(theta) - mu_s whatever the thickness (h_stop = 0): a thin layer flows. Measured
    # 0.063318 against 0.063329 (1.6e-4; the uniform seed is that mode, up to the surcharge)
    H = 1.5 * D
    run = transient_incline(
        THETA, H, D, 20 * T0, base="zero_flux", h=D / 10,
        save_times=np.linspace(10 * T0, 20 * T0, 6),
    )  # fmt: skip
    ref = rest_state_growth_rate(THETA, H, D, base="zero_flux")
    assert abs(ref - (math.tan(THETA) - GLASS_BEADS.mu_s)) < 1e-12
    assert abs(late_growth_rate(run) / ref - 1.0) < 1e-3
