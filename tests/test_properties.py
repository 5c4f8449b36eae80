"""Property tests (hypothesis) of the public entry points.

* Bad inputs -- wrong types, NaN, +-inf, zero/negative or out-of-range values, inconsistent
  radii, malformed floor segments -- must raise ValueError or TypeError whose message names the
  parameter, *before any solve*: ``solve_sequenced`` (and the sweep's per-case solve) is
  replaced by a stub that raises ``ReachedSolve``, so an input that is wrongly accepted fails
  at once instead of starting a solve.
* Valid inputs at a coarse mesh either converge or raise SolverError, and never give
  non-finite fields.

Inputs the package once accepted but should not (package bugs, now fixed) are the regression
tests at the end.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import tempfile
import warnings
from contextlib import contextmanager
from pathlib import Path
from unittest import mock

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, assume, given, settings  # noqa: E402
from hypothesis.configuration import set_hypothesis_home_dir  # noqa: E402

# hypothesis keeps caches in ./.hypothesis; keep them out of the repository
if not os.environ.get("HYPOTHESIS_STORAGE_DIRECTORY"):
    set_hypothesis_home_dir(Path(tempfile.gettempdir()) / "granular_fluidity_hypothesis")
from hypothesis import strategies as st  # noqa: E402

import granular_fluidity.analysis as analysis  # noqa: E402
import granular_fluidity.api as api  # noqa: E402
from granular_fluidity import (GLASS_BEADS, AnnularCell, Guards, Material,  # noqa: E402
                               ShallowLayerWarning, SolverError, SolverOptions, solve_cell,
                               solve_split_bottom, split_bottom_cell)

# no example database (it would be written into the repository), no per-example deadline
# flakiness on a loaded machine: an example that is not refused is stopped by the stub anyway
BAD = dict(database=None, deadline=2000, suppress_health_check=[HealthCheck.too_slow])

FAST = SolverOptions(coarse_levels=0, max_iter=5, picard_sweeps=1)
# a valid call on a very coarse mesh (h valid, 8 x 2 elements)
BASE = dict(H=10e-3, d=1.2e-3, h=5e-3, options=FAST)

COUNTS: dict[str, int] = {}
BAD_TESTS = ("split_bottom", "radii", "material", "cell", "floor", "options", "guards",
             "solve_cell", "sweep", "helpers")


class ReachedSolve(Exception):
    """The input got past validation."""


def _stub(*args, **kwargs):
    raise ReachedSolve


@contextmanager
def no_solve():
    with mock.patch.object(api, "solve_sequenced", _stub), \
            mock.patch.object(analysis, "_solve_case", _stub), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        yield


def names(msg: str, name: str) -> bool:
    return re.search(rf"(?<![\w.]){re.escape(name)}(?!\w)", msg) is not None


def refused(counter: str, name: str | tuple, fn, *args, **kwargs) -> None:
    """``fn(*args, **kwargs)`` raises ValueError or TypeError naming ``name`` (each name of a
    tuple), and does not reach the solve."""
    COUNTS[counter] = COUNTS.get(counter, 0) + 1
    with no_solve():
        try:
            fn(*args, **kwargs)
        except (ValueError, TypeError) as err:
            msg = str(err)
        except ReachedSolve:
            pytest.fail(f"accepted: {fn.__name__}(*{args!r}, **{kwargs!r}) reached the solve")
        else:
            pytest.fail(f"accepted: {fn.__name__}(*{args!r}, **{kwargs!r}) returned")
    for n in (name,) if isinstance(name, str) else name:
        assert names(msg, n), f"the message does not name {n!r}: {msg!r}"


# ---------------------------------------------------------------------------- bad values
FINITE = dict(allow_nan=False, allow_infinity=False)
NOT_NUMBER = st.one_of(
    st.text(max_size=4), st.none(), st.booleans(), st.binary(max_size=2),
    st.lists(st.floats(**FINITE), max_size=2), st.tuples(st.floats(0.001, 1)),
    st.complex_numbers(max_magnitude=1.0), st.dictionaries(st.text(max_size=1), st.integers(),
                                                          max_size=1),
    st.builds(np.array, st.lists(st.floats(0.001, 1), min_size=1, max_size=2)),
    st.builds(np.array, st.floats(0.001, 1)),           # 0-d array
    st.just(object()), st.just(GLASS_BEADS),
)
NOT_NUMBER_OR_NONE = NOT_NUMBER.filter(lambda v: v is not None)
NONFINITE = st.sampled_from([math.nan, math.inf, -math.inf, -math.nan, np.float64("nan"),
                             np.float64("inf"), np.float32("-inf")])
NONPOSITIVE = st.one_of(st.floats(max_value=0.0, **FINITE), st.integers(-10**6, 0),
                        st.just(np.float64(-1e-3)), st.just(-5e-324))
NEGATIVE = st.one_of(st.floats(max_value=-5e-324, **FINITE), st.integers(-10**6, -1))


def above(x):
    return st.one_of(st.floats(min_value=x, exclude_min=True, **FINITE), st.just(x * 1.0000001))


def not_positive_real(allow_none=False):
    return st.one_of(NOT_NUMBER if not allow_none else NOT_NUMBER_OR_NONE, NONFINITE,
                     NONPOSITIVE)


def not_real():
    return st.one_of(NOT_NUMBER, NONFINITE)


BAD_FORM = st.one_of(st.text(max_size=12).filter(lambda s: s not in ("pnas2013", "dynamic2014")),
                     st.sampled_from(["PNAS2013", "pnas2013 ", "dynamic", b"pnas2013",
                                      ["pnas2013"], ("dynamic2014",)]),
                     st.none(), st.integers(), st.floats())

SPLIT_BOTTOM_BAD = {
    "H": not_positive_real(),
    "d": not_positive_real(),
    "Ri": st.one_of(not_real(), NEGATIVE),
    "Rs": not_real(),
    "Ro": not_real(),
    "Omega": not_positive_real(),
    "h": not_positive_real(allow_none=True),          # None is valid: the default 0.25 d
    "form": BAD_FORM,
    "surcharge": st.one_of(not_real(), NEGATIVE),
    "fluidity_floor": st.one_of(not_real(), NEGATIVE, above(1e-2)),
    "grad_eps": st.one_of(not_real(), NEGATIVE, above(1e-2)),
    "material": st.one_of(st.none(), st.text(max_size=3), st.floats(),
                          st.builds(dict, mu_s=st.floats(0.1, 1)), st.just(Guards())),
}


@settings(max_examples=160, **BAD)
@given(st.data())
def test_split_bottom_refuses_bad_inputs(data):
    name = data.draw(st.sampled_from(sorted(SPLIT_BOTTOM_BAD)), label="parameter")
    value = data.draw(SPLIT_BOTTOM_BAD[name], label="value")
    refused("split_bottom", name, solve_split_bottom, **{**BASE, name: value})


@settings(max_examples=40, **BAD)
@given(st.tuples(*[st.one_of(st.floats(0.0, 0.3), st.sampled_from([0.0, 0.085, 0.105]))] * 3))
def test_split_bottom_refuses_inconsistent_radii(radii):
    Ri, Rs, Ro = radii
    assume(not (Ri < Rs < Ro))
    # the message quotes all three
    refused("radii", ("Ri", "Rs", "Ro"), solve_split_bottom, **BASE, Ri=Ri, Rs=Rs, Ro=Ro)
    with pytest.raises(ValueError, match="Ri < Rs < Ro"):
        split_bottom_cell(10e-3, Ri=Ri, Rs=Rs, Ro=Ro)


MATERIAL_BAD = {
    "mu_s": st.one_of(not_positive_real(), st.floats(min_value=10.0, **FINITE)),
    "b": not_positive_real(),
    "A": not_positive_real(),
    "rho_s": not_positive_real(),
    "phi": st.one_of(not_positive_real(), above(1.0)),
    "d": not_positive_real(allow_none=True),          # None is valid
}


@settings(max_examples=80, **BAD)
@given(st.data())
def test_material_refuses_bad_fields(data):
    name = data.draw(st.sampled_from(sorted(MATERIAL_BAD)), label="field")
    value = data.draw(MATERIAL_BAD[name], label="value")
    kw = {f.name: getattr(GLASS_BEADS, f.name) for f in dataclasses.fields(Material)}
    kw[name] = value
    refused("material", name, Material, **kw)


CELL = dict(Ri=0.065, Ro=0.105, H=0.01, Omega=0.16, inner=0.0, outer=1.0)
CELL_BAD = {
    "Ri": st.one_of(not_real(), NEGATIVE, st.floats(0.105, 1.0)),     # >= Ro: "Ri must be < Ro"
    "Ro": st.one_of(not_positive_real(), st.floats(0.0, 0.065)),
    "H": not_positive_real(),
    "Omega": not_positive_real(),
    "inner": st.one_of(NOT_NUMBER_OR_NONE, NONFINITE),                  # None = smooth wall
    "outer": st.one_of(NOT_NUMBER_OR_NONE, NONFINITE),
}


@settings(max_examples=80, **BAD)
@given(st.data())
def test_annular_cell_refuses_bad_fields(data):
    name = data.draw(st.sampled_from(sorted(CELL_BAD)), label="field")
    value = data.draw(CELL_BAD[name], label="value")
    refused("cell", name, AnnularCell, **{**CELL, name: value})


def _bad_floors():
    """Floors of [0.065, 0.105] that are sequences of sequences but wrong."""
    Ri, Ro = CELL["Ri"], CELL["Ro"]
    mid = st.floats(Ri + 1e-4, Ro - 1e-4)
    om = st.one_of(st.none(), st.floats(0, 1))
    return st.one_of(
        st.builds(lambda a, b: [(Ri, a, 0.0), (b, Ro, 1.0)], mid, mid).filter(   # gap/overlap
            lambda f: abs(f[0][1] - f[1][0]) > 1e-9),
        st.builds(lambda a: [(Ri, a, 0.0)], mid),                               # short of Ro
        st.builds(lambda a: [(a, Ro, 0.0)], mid),                               # starts late
        st.builds(lambda a: [(Ri, a, 0.0), (a, a, 1.0), (a, Ro, 1.0)], mid),    # empty segment
        st.builds(lambda a: [(a, Ri, 0.0)], st.floats(0.0, Ri)),                # reversed
        st.lists(st.floats(0, 1), min_size=0, max_size=5).filter(lambda s: len(s) != 3).map(
            lambda s: [tuple(s)]),                                              # wrong length
        st.builds(lambda x: [(x, Ro, 0.0)], not_real()),                        # bad r_start
        st.builds(lambda x: [(Ri, x, 0.0)], not_real()),                        # bad r_end
        st.builds(lambda x: [(Ri, Ro, x)], st.one_of(NOT_NUMBER_OR_NONE, NONFINITE)),
        st.builds(lambda o: [(Ri, Ro + 1e-3, o)], om),                          # past Ro
        st.text(min_size=1, max_size=4).map(lambda s: [s]),                     # "abc" segment
    )


@settings(max_examples=60, **BAD)
@given(_bad_floors())
def test_annular_cell_refuses_bad_floors(floor):
    refused("floor", "floor", AnnularCell, **CELL, floor=floor)


def _int_bad(lo, hi=None):
    out = [NOT_NUMBER, st.floats(), st.integers(max_value=lo - 1),
           st.just(np.int64(lo - 1))]
    if hi is not None:
        out.append(st.integers(min_value=hi + 1))
    return st.one_of(*out)


OPTIONS_BAD = {
    "step_tol": not_positive_real(),
    "rtol": not_positive_real(),
    "lambda_min": not_positive_real(),
    "max_step": not_positive_real(),
    "max_iter": _int_bad(1),
    "picard_sweeps": _int_bad(0),
    "coarse_levels": _int_bad(0, 6),
    "linear_solver": st.one_of(st.text(max_size=8).filter(lambda s: s not in ("auto", "direct",
                                                                              "amg")),
                               st.none(), st.integers(), st.just(["direct"])),
    "amg_threshold": _int_bad(0),
    "krylov_tol": st.one_of(not_positive_real(), st.floats(min_value=0.5, exclude_min=True)),
    "krylov_maxiter": _int_bad(1),
}


@settings(max_examples=80, **BAD)
@given(st.data())
def test_solver_options_refuse_bad_fields(data):
    name = data.draw(st.sampled_from(sorted(OPTIONS_BAD)), label="field")
    value = data.draw(OPTIONS_BAD[name], label="value")
    refused("options", name, SolverOptions, **{name: value})


GUARDS_BAD = {k: SPLIT_BOTTOM_BAD[k] for k in ("surcharge", "fluidity_floor", "grad_eps")}


@settings(max_examples=30, **BAD)
@given(st.data())
def test_guards_refuse_bad_fields(data):
    name = data.draw(st.sampled_from(sorted(GUARDS_BAD)), label="field")
    refused("guards", name, Guards, **{name: data.draw(GUARDS_BAD[name], label="value")})


SOLVE_CELL_BAD = {
    "cell": st.one_of(st.none(), st.text(max_size=3), st.floats(), st.just(CELL),
                      st.just(GLASS_BEADS)),
    "d": not_positive_real(),
    "material": SPLIT_BOTTOM_BAD["material"],
    "form": BAD_FORM,
    "h": not_positive_real(allow_none=True),
    "G": st.one_of(not_real(), NEGATIVE),
}


@settings(max_examples=60, **BAD)
@given(st.data())
def test_solve_cell_refuses_bad_inputs(data):
    name = data.draw(st.sampled_from(sorted(SOLVE_CELL_BAD)), label="parameter")
    value = data.draw(SOLVE_CELL_BAD[name], label="value")
    kw = dict(cell=split_bottom_cell(10e-3), d=1.2e-3, h=5e-3, options=FAST)
    kw[name] = value
    refused("solve_cell", name, solve_cell, **kw)


_SWEEP_TMP = tempfile.TemporaryDirectory(prefix="gf_sweep_props_")


@settings(max_examples=50, **BAD)
@given(st.data())
def test_sweep_refuses_bad_cases_before_solving_any(data):
    name = data.draw(st.sampled_from(sorted(set(SPLIT_BOTTOM_BAD) - {"material"})),
                     label="parameter")
    value = data.draw(SPLIT_BOTTOM_BAD[name], label="value")
    good = {"H": 0.01, "d": 0.0012, "h": 0.005}
    position = data.draw(st.integers(0, 2), label="position")
    cases = [dict(good) for _ in range(3)]
    cases[position][name] = value
    out = Path(_SWEEP_TMP.name) / "never_created"
    refused("sweep", name, analysis.sweep, cases, out, workers=1)
    assert not out.exists()


@settings(max_examples=30, **BAD)
@given(st.data())
def test_helpers_refuse_bad_inputs(data):
    which = data.draw(st.sampled_from(["d_mm", "H_mm", "h_over_d", "form", "x", "y"]))
    if which in ("d_mm", "H_mm"):
        bad = data.draw(st.one_of(st.lists(st.one_of(NONPOSITIVE, NONFINITE, NOT_NUMBER),
                                           min_size=1, max_size=3),
                                  st.none(), st.floats(), st.text(max_size=3)))
        assume(not isinstance(bad, list) or bad)
        refused("helpers", which, analysis.table_cases, **{which: bad})
    elif which == "h_over_d":
        refused("helpers", which, analysis.table_cases, h_over_d=data.draw(not_positive_real()))
    elif which == "form":
        refused("helpers", which, analysis.table_cases, form=data.draw(BAD_FORM))
    else:
        bad = data.draw(st.lists(st.one_of(NONPOSITIVE, NONFINITE, NOT_NUMBER), min_size=1,
                                 max_size=3))
        good = [1.0, 2.0, 3.0][:len(bad)] + [4.0] * max(0, 2 - len(bad))
        bad = bad + [5.0] * (len(good) - len(bad))
        kw = {"x": good, "y": good}
        kw[which] = bad
        refused("helpers", which, analysis.fit_power_law, **kw)


def test_count_of_refused_bad_inputs(capsys):
    ran = [k for k in BAD_TESTS if COUNTS.get(k)]
    total = sum(COUNTS[k] for k in ran)
    with capsys.disabled():
        print(f"\ntest_properties: {total} generated bad inputs, all refused with "
              "ValueError/TypeError naming the parameter (" +
              ", ".join(f"{k} {COUNTS[k]}" for k in ran) + ")")
    if len(ran) < len(BAD_TESTS):
        pytest.skip("run the whole module to count")
    assert total >= 300


# ---------------------------------------------------------------------------- valid inputs
def _nodes(H, d, h):
    return (math.ceil(20e-3 / h) + math.ceil(20e-3 / h) + 1) * (math.ceil(H / h) + 1)


@settings(max_examples=10, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(H=st.floats(5e-3, 30e-3), d=st.floats(1e-3, 2.5e-3), per_d=st.floats(1.0, 2.0),
       form=st.sampled_from(["pnas2013", "dynamic2014"]))
def test_valid_inputs_converge_or_raise_solver_error(H, d, per_d, form):
    h = d / per_d
    assume(_nodes(H, d, h) <= 2600)                   # keep each solve near a second
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ShallowLayerWarning)
        try:
            sol = solve_split_bottom(H, d, h=h, form=form)
        except SolverError as err:
            assert err.history is not None
            return
    assert sol.converged
    for name in ("omega", "g", "mu", "P", "I"):
        assert np.all(np.isfinite(getattr(sol, name))), name
    rec = sol.to_dict()
    assert math.isfinite(rec["R_c_m"]) and math.isfinite(rec["W_m"]) and rec["W_m"] > 0


# ------------------------------------------------- regressions: gaps found and fixed


@pytest.mark.parametrize("value", ["fast", {}, 1])
def test_gap_split_bottom_options_type_is_not_checked(value):
    # api.solve_cell: options is used as given; a non-SolverOptions fails later with
    # AttributeError inside the solver
    refused("gaps", "options", solve_split_bottom, **{**BASE, "options": value})


@pytest.mark.parametrize("name, value", [("guards", "x"), ("guards", {"surcharge": 0.1}),
                                         ("options", 1)])
def test_gap_solve_cell_guards_options_types_are_not_checked(name, value):
    refused("gaps", name, solve_cell, split_bottom_cell(10e-3), 1.2e-3, h=5e-3, **{name: value})


@pytest.mark.parametrize("floor", [None, 5, (1.0,), [0.065, 0.105, 0.0], ((0.065, 0.105, 0.0), 3)])
def test_gap_non_iterable_floor_message_does_not_name_floor(floor):
    # geometry.AnnularCell: tuple(tuple(s) for s in floor) raises a bare
    # "'float' object is not iterable"
    refused("gaps", "floor", AnnularCell, **CELL, floor=floor)


@pytest.mark.parametrize("name, value", [("raise_on_failure", "no"), ("raise_on_failure", None),
                                         ("verbose", "yes"), ("lambda_min", 5.0),
                                         ("lambda_min", 1.5)])
def test_gap_solver_options_unchecked_fields(name, value):
    refused("gaps", name, SolverOptions, **{name: value})


@pytest.mark.parametrize("kw", [dict(h=1e-12), dict(d=1e-9, h=None), dict(H=1e3)])
def test_gap_mesh_size_is_unbounded(kw):
    # a valid-looking h (or a tiny d with the default h = d/4, or a huge H) asks for an
    # astronomically large mesh: it should be refused, not start a run out of memory/time
    name = "h" if "h" in kw else ("d" if "d" in kw else "H")
    refused("gaps", name, solve_split_bottom, **{**BASE, **kw})


@pytest.mark.parametrize("case", [
    dict(G=0.0),                                    # refused: no hydrostatic pressure
    dict(G=1e308),
    dict(material=dataclasses.replace(GLASS_BEADS, mu_s=1e-300)),
    dict(material=dataclasses.replace(GLASS_BEADS, A=1e300)),
])
def test_gap_raw_runtime_errors_escape_the_solver(case):
    # RuntimeError("Factor is exactly singular") from SuperLU and OverflowError from
    # (A d)**2 escape instead of SolverError (or a ValueError refusing the input)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises((ValueError, SolverError)):
            solve_cell(split_bottom_cell(10e-3), 1.2e-3, h=5e-3, options=FAST, **case)


def test_gap_shallow_layer_warning_at_exactly_five_grains():
    # 0.011 / 0.0022 == 4.999999999999999 in floating point: H = 5 d warns
    with no_solve(), warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        with pytest.raises(ReachedSolve):
            solve_split_bottom(11e-3, 2.2e-3, h=5e-3)
    assert not [w for w in rec if issubclass(w.category, ShallowLayerWarning)]
