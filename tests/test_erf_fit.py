"""The erf fit of a surface flow (the paper's Eq. 5) on synthetic profiles, no mesh: it recovers
R_c and W of an exact erf profile, and it says when the surface has no band."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import erf

from conftest import solve_small_deep
from granular_fluidity.results.erf_fit import fit_erf

R = np.linspace(0.0, 0.105, 176)  # the surface of a cell without inner wall, m


def test_an_erf_band_is_recovered():
    om = 0.5 + 0.5 * erf((R - 0.07) / 0.008)
    fit = fit_erf(R, om)
    assert fit.R_c == pytest.approx(0.07, rel=1e-8)
    assert fit.W == pytest.approx(0.008, rel=1e-7)
    assert fit.max_misfit < 1e-8
    assert fit.success


def test_a_band_cut_by_the_wall_is_still_a_band():
    # the centre 4 mm from the outer wall: omega reaches 0.999 there, crosses 1/2 inside
    om = 0.5 + 0.5 * erf((R - 0.101) / 0.0015)
    assert fit_erf(R, om).success


def test_a_surface_turning_with_the_outer_wall_has_no_band():
    """A deep cell's surface (omega from 0.94 on the axis to 1 at the wall, the shape of the
    dynamic2014 H = 78 mm cell): the least-squares curve exists, but it describes no band,
    and the fit says so."""
    om = 1.0 - 0.06 * np.exp(-((R / 0.04) ** 2))
    fit = fit_erf(R, om)
    assert not fit.success
    assert "does not cross 1/2" in fit.message
    assert "0.94" in fit.message


def test_a_centre_off_the_surface_is_not_a_band():
    # a band centred 3 mm beyond the axis, one node on the axis below 1/2: omega crosses 1/2,
    # but the fitted centre lies at r < 0
    om = 0.5 + 0.5 * erf((R + 0.003) / 0.01)
    om[0] = 0.45
    fit = fit_erf(R, om)
    assert not (R[0] <= fit.R_c <= R[-1])
    assert not fit.success
    assert "lies off the surface" in fit.message


@pytest.fixture(scope="module")
def bandless():
    """H = R_s: the whole surface turns with the outer wall (omega_p = 0.97)."""
    return solve_small_deep(40e-3)


def test_a_solution_without_a_band_says_so(bandless):
    import json

    assert bandless.converged and bandless.omega_p > 0.9
    fit = bandless.fit_erf()
    assert not fit.success
    dct = json.loads(json.dumps(bandless.to_dict(), allow_nan=False))
    assert dct["erf_fit_success"] is False
    assert dct["erf_fit_message"] == fit.message
    assert "not a band: no band at the surface" in bandless.summary()
