"""The band start of shallow split-bottom cells (``granular_fluidity.solve.starts``).

* It changes the path, not the answer: with and without it the same R_c, W, torque and
  fields to the Newton tolerance, and the coarse level records its start.
* The profile is the one documented: the erf surface flow centred at the 5/2 law's R_c, the
  Dirichlet values kept, and only the velocity given.
* It is used only where it applies (shallow split-bottom cells), and a solve that fails from
  it is solved again from the Picard start.
"""

from __future__ import annotations

import numpy as np
import pytest

from granular_fluidity import GLASS_BEADS, SolverOptions, solve_split_bottom, split_bottom_cell
from granular_fluidity.cells.annular import AnnularCell
from granular_fluidity.fem.discretize import discretize_annular
from granular_fluidity.solve import starts as starts_mod
from granular_fluidity.solve.starts import band_start, band_start_for
from granular_fluidity.solve.strategy import Strategy

D = 0.8e-3
CELL = dict(H=20e-3, d=D, h=0.5 * D)  # coarse level h = d: 1 d -> 0.5 d


@pytest.fixture(scope="module")
def pair():
    band = solve_split_bottom(**CELL)
    picard = solve_split_bottom(**CELL, options=SolverOptions(strategy=Strategy(band_start=False)))
    return band, picard


def test_band_start_gives_the_picard_answer_in_fewer_steps(pair):
    band, picard = pair
    assert band.converged and picard.converged
    a, b = band.fit_erf(), picard.fit_erf()
    assert abs(a.R_c - b.R_c) < 1e-9 and abs(a.W / b.W - 1) < 1e-7
    assert band.torque("rotating") == pytest.approx(picard.torque("rotating"), rel=1e-7)
    assert np.max(np.abs(band.omega - picard.omega)) < 1e-7
    coarse_b, coarse_p = band.result.levels[0], picard.result.levels[0]
    assert coarse_b["start"] == "band" and "start" not in coarse_p
    # measured: 11 coarse steps (then 12 fine) and 39 factorizations in all, against 20 (25)
    # and 146
    assert coarse_b["iterations"] < coarse_p["iterations"]
    assert band.result.factorizations < picard.result.factorizations


def test_the_profile():
    H, Ri, Rs, Ro = 20e-3, 65e-3, 85e-3, 105e-3
    start = band_start(H, D, Ri, Rs, Ro)
    assert start is not None and start.kind == "band"
    disc = discretize_annular(
        split_bottom_cell(H, Ri=Ri, Rs=Rs, Ro=Ro), GLASS_BEADS, D, h=D, form="pnas2013"
    )
    u, s = start(disc)
    assert s is None  # the fluidity is the solver's
    assert np.array_equal(u[disc.dirichlet], disc.u_D)
    r, z = disc.basis.doflocs
    top = np.isclose(z, H) & ~np.isin(np.arange(disc.N), disc.dirichlet)
    R_c = Rs * (1 - (H / Rs) ** 2.5)
    # at the surface the erf profile is 1/2 at R_c, rising outward
    order = np.argsort(r[top])
    assert np.interp(0.5, u[top][order], r[top][order]) == pytest.approx(R_c, abs=0.3 * D)
    assert np.all(np.diff(u[top][order]) >= 0)
    assert np.all((u >= 0) & (u <= 1))


def test_where_it_applies():
    assert band_start(20e-3, D, 65e-3, 85e-3, 105e-3) is not None
    assert band_start(48e-3, 1.2e-3, 0.0, 95e-3, 105e-3) is None  # H > Rs / 2: a dome
    assert band_start(40e-3, 1.2e-3, 75e-3, 80e-3, 105e-3) is None  # R_c inside the wall
    assert band_start_for(split_bottom_cell(20e-3), D) is not None
    annulus = AnnularCell(Ri=65e-3, Ro=105e-3, H=20e-3, inner=0.0, outer=1.0)
    assert band_start_for(annulus, D) is None  # not a split-bottom cell
    reversed_floor = AnnularCell(
        Ri=65e-3,
        Ro=105e-3,
        H=20e-3,
        floor=((65e-3, 85e-3, 1.0), (85e-3, 105e-3, 0.0)),
    )
    assert band_start_for(reversed_floor, D) is None


def test_a_failed_band_start_falls_back_to_picard(monkeypatch, pair):
    def broken(self, disc):
        u = np.full(disc.N, np.nan)
        return u, None

    monkeypatch.setattr(starts_mod._BandStart, "__call__", broken)
    sol = solve_split_bottom(**CELL)
    assert sol.converged
    first = sol.result.levels[0]
    assert first["start"] == "band" and not first["converged"]
    # given up after the fluidity sweep, before any coupled Newton step
    assert "fluidity of the given velocity did not converge" in first["message"]
    assert sol.fit_erf().W == pytest.approx(pair[1].fit_erf().W, rel=1e-7)


def test_band_start_is_validated():
    with pytest.raises(TypeError, match="band_start"):
        SolverOptions(strategy=Strategy(band_start=1))
