"""Property tests (hypothesis) of the public entry points: the API (solve_split_bottom,
solve_cell, Material, AnnularCell, SolverOptions, Guards, sweep, helpers), the flows
(annular shear, linear shear, deep split-bottom sweeps) and the command line.

* Bad inputs -- wrong types, NaN, +-inf, zero/negative or out-of-range values, inconsistent
  radii, malformed floor segments -- must raise ValueError or TypeError whose message names the
  parameter, *before any solve*: ``solve_sequenced`` (and the sweep's per-case solve, the
  linear-shear discretization and solve) is replaced by a stub that raises ``ReachedSolve``,
  so an input that is wrongly accepted fails at once instead of starting a solve. On the
  command line a bad flag value gives exit status 2 and one line on stderr naming the flag.
* Valid inputs in ranges where convergence was measured (each test says which) must converge
  and satisfy physical invariants: 0 <= omega <= 1 (maximum principle), R_i < R_c < R_o,
  W > 0, a positive torque on the rotating part balanced by the fixed part, mu at a moving
  plate above mu_s.

Inputs the package once accepted but should not (package bugs, now fixed) are the regression
tests at the end.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import os
import re
import tempfile
import warnings
from contextlib import contextmanager, redirect_stderr, redirect_stdout
from pathlib import Path
from unittest import mock

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, Phase, assume, given, settings
from hypothesis.configuration import set_hypothesis_home_dir

# hypothesis keeps caches in ./.hypothesis; keep them out of the repository
if not os.environ.get("HYPOTHESIS_STORAGE_DIRECTORY"):
    set_hypothesis_home_dir(Path(tempfile.gettempdir()) / "granular_fluidity_hypothesis")
from hypothesis import strategies as st

import granular_fluidity.flows.linear_shear as linear_shear
import granular_fluidity.flows.split_bottom as api
import granular_fluidity.workflows.fits as fits
import granular_fluidity.workflows.sweep as analysis
import granular_fluidity.workflows.table as table
from granular_fluidity import (
    GLASS_BEADS,
    AnnularCell,
    Guards,
    Material,
    ShallowLayerWarning,
    SolverError,
    SolverOptions,
    solve_cell,
    solve_split_bottom,
    split_bottom_cell,
)
from granular_fluidity.cli.main import main as cli_main
from granular_fluidity.flows.annular_shear import solve_annular_shear
from granular_fluidity.flows.height_sweeps import deep_split_bottom_sweep
from granular_fluidity.flows.linear_shear import solve_linear_shear
from granular_fluidity.model.guards import GUARD_KEYS
from granular_fluidity.numerics.linear import LINEAR_SOLVERS
from granular_fluidity.solve.strategy import Strategy

# no example database (it would be written into the repository) and no per-example deadline
# (a 2 s deadline flaked on a loaded machine): an example that is not refused is stopped by
# the stub anyway
BAD = dict(database=None, deadline=None, suppress_health_check=[HealthCheck.too_slow])

FAST = SolverOptions(coarse_levels=0, max_iter=5, strategy=Strategy(picard_sweeps=1))
# a valid call on a very coarse mesh (h valid, 8 x 2 elements)
BASE = dict(H=10e-3, d=1.2e-3, h=5e-3, options=FAST)

COUNTS: dict[str, int] = {}
BAD_TESTS = (
    "split_bottom",
    "radii",
    "material",
    "cell",
    "floor",
    "options",
    "guards",
    "solve_cell",
    "sweep",
    "helpers",
    "annular_shear",
    "linear_shear",
    "deep_sweep",
    "cli",
)


class ReachedSolve(Exception):
    """The input got past validation."""


def _stub(*args, **kwargs):
    raise ReachedSolve


@contextmanager
def no_solve():
    with (
        mock.patch.object(api, "solve_sequenced", _stub),
        mock.patch.object(analysis, "solve_case_record", _stub),
        mock.patch.object(linear_shear, "discretize_column", _stub),
        mock.patch.object(linear_shear, "solve_coupled", _stub),
        warnings.catch_warnings(),
    ):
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
    st.text(max_size=4),
    st.none(),
    st.booleans(),
    st.binary(max_size=2),
    st.lists(st.floats(**FINITE), max_size=2),
    st.tuples(st.floats(0.001, 1)),
    st.complex_numbers(max_magnitude=1.0),
    st.dictionaries(st.text(max_size=1), st.integers(), max_size=1),
    st.builds(np.array, st.lists(st.floats(0.001, 1), min_size=1, max_size=2)),
    st.builds(np.array, st.floats(0.001, 1)),  # 0-d array
    st.just(object()),
    st.just(GLASS_BEADS),
)
NOT_NUMBER_OR_NONE = NOT_NUMBER.filter(lambda v: v is not None)
NONFINITE = st.sampled_from(
    [
        math.nan,
        math.inf,
        -math.inf,
        -math.nan,
        np.float64("nan"),
        np.float64("inf"),
        np.float32("-inf"),
    ]
)
NONPOSITIVE = st.one_of(
    st.floats(max_value=0.0, **FINITE),
    st.integers(-(10**6), 0),
    st.just(np.float64(-1e-3)),
    st.just(-5e-324),
)
NEGATIVE = st.one_of(st.floats(max_value=-5e-324, **FINITE), st.integers(-(10**6), -1))


def above(x):
    return st.one_of(st.floats(min_value=x, exclude_min=True, **FINITE), st.just(x * 1.0000001))


def not_positive_real(allow_none=False):
    return st.one_of(NOT_NUMBER if not allow_none else NOT_NUMBER_OR_NONE, NONFINITE, NONPOSITIVE)


def not_real():
    return st.one_of(NOT_NUMBER, NONFINITE)


BAD_FORM = st.one_of(
    st.text(max_size=12).filter(lambda s: s not in ("pnas2013", "dynamic2014")),
    st.sampled_from(
        ["PNAS2013", "pnas2013 ", "dynamic", b"pnas2013", ["pnas2013"], ("dynamic2014",)]
    ),
    st.none(),
    st.integers(),
    st.floats(),
)

SPLIT_BOTTOM_BAD = {
    "H": not_positive_real(),
    "d": not_positive_real(),
    "Ri": st.one_of(not_real(), NEGATIVE),
    "Rs": not_real(),
    "Ro": not_real(),
    "Omega": not_positive_real(),
    "h": not_positive_real(allow_none=True),  # None is valid: the default 0.25 d
    "form": BAD_FORM,
    "surcharge": st.one_of(not_real(), NEGATIVE),
    "fluidity_floor": st.one_of(not_real(), NEGATIVE, above(1e-2)),
    "grad_eps": st.one_of(not_real(), NEGATIVE, above(1e-2)),
    "material": st.one_of(
        st.none(),
        st.text(max_size=3),
        st.floats(),
        st.builds(dict, mu_s=st.floats(0.1, 1)),
        st.just(Guards()),
    ),
}


#: Values of a flow's ``guards`` that are not a Guards (its fields are drawn from
#: ``GUARDS_BAD`` on Guards itself).
NOT_GUARDS = st.one_of(
    st.text(max_size=3),
    st.integers(),
    st.floats(),
    st.just({}),
    st.just({"surcharge": 0.1}),
    st.just(GLASS_BEADS),
    st.just(SolverOptions()),
)
#: The bad arguments of solve_split_bottom: those of a case (but the guards' fields, given
#: there one by one) and a bad ``guards``.
SOLVE_SPLIT_BOTTOM_BAD = {
    **{k: v for k, v in SPLIT_BOTTOM_BAD.items() if k not in GUARD_KEYS},
    "guards": NOT_GUARDS,
}


@settings(max_examples=160, **BAD)
@given(st.data())
def test_split_bottom_refuses_bad_inputs(data):
    name = data.draw(st.sampled_from(sorted(SOLVE_SPLIT_BOTTOM_BAD)), label="parameter")
    value = data.draw(SOLVE_SPLIT_BOTTOM_BAD[name], label="value")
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
    "d": not_positive_real(allow_none=True),  # None is valid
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
    "Ri": st.one_of(not_real(), NEGATIVE, st.floats(0.105, 1.0)),  # >= Ro: "Ri must be < Ro"
    "Ro": st.one_of(not_positive_real(), st.floats(0.0, 0.065)),
    "H": not_positive_real(),
    "Omega": not_positive_real(),
    "inner": st.one_of(NOT_NUMBER_OR_NONE, NONFINITE),  # None = smooth wall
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
        st.builds(lambda a, b: [(Ri, a, 0.0), (b, Ro, 1.0)], mid, mid).filter(  # gap/overlap
            lambda f: abs(f[0][1] - f[1][0]) > 1e-9
        ),
        st.builds(lambda a: [(Ri, a, 0.0)], mid),  # short of Ro
        st.builds(lambda a: [(a, Ro, 0.0)], mid),  # starts late
        st.builds(lambda a: [(Ri, a, 0.0), (a, a, 1.0), (a, Ro, 1.0)], mid),  # empty segment
        st.builds(lambda a: [(a, Ri, 0.0)], st.floats(0.0, Ri)),  # reversed
        st.lists(st.floats(0, 1), min_size=0, max_size=5)
        .filter(lambda s: len(s) != 3)
        .map(lambda s: [tuple(s)]),  # wrong length
        st.builds(lambda x: [(x, Ro, 0.0)], not_real()),  # bad r_start
        st.builds(lambda x: [(Ri, x, 0.0)], not_real()),  # bad r_end
        st.builds(lambda x: [(Ri, Ro, x)], st.one_of(NOT_NUMBER_OR_NONE, NONFINITE)),
        st.builds(lambda o: [(Ri, Ro + 1e-3, o)], om),  # past Ro
        st.text(min_size=1, max_size=4).map(lambda s: [s]),  # "abc" segment
    )


@settings(max_examples=60, **BAD)
@given(_bad_floors())
def test_annular_cell_refuses_bad_floors(floor):
    refused("floor", "floor", AnnularCell, **CELL, floor=floor)


def _int_bad(lo, hi=None):
    out = [NOT_NUMBER, st.floats(), st.integers(max_value=lo - 1), st.just(np.int64(lo - 1))]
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
    "linear_solver": st.one_of(
        st.text(max_size=8).filter(lambda s: s not in LINEAR_SOLVERS),
        st.none(),
        st.integers(),
        st.just(["direct"]),
    ),
    # None is the backend's measured switch
    "amg_threshold": _int_bad(0).filter(lambda v: v is not None),
    "krylov_tol": st.one_of(not_positive_real(), st.floats(min_value=0.5, exclude_min=True)),
    "krylov_maxiter": _int_bad(1),
}


@settings(max_examples=80, **BAD)
@given(st.data())
def test_solver_options_refuse_bad_fields(data):
    name = data.draw(st.sampled_from(sorted(OPTIONS_BAD)), label="field")
    value = data.draw(OPTIONS_BAD[name], label="value")
    cls = Strategy if name in {f.name for f in dataclasses.fields(Strategy)} else SolverOptions
    refused("options", name, cls, **{name: value})


GUARDS_BAD = {k: SPLIT_BOTTOM_BAD[k] for k in ("surcharge", "fluidity_floor", "grad_eps")}


@settings(max_examples=30, **BAD)
@given(st.data())
def test_guards_refuse_bad_fields(data):
    name = data.draw(st.sampled_from(sorted(GUARDS_BAD)), label="field")
    refused("guards", name, Guards, **{name: data.draw(GUARDS_BAD[name], label="value")})


SOLVE_CELL_BAD = {
    "cell": st.one_of(
        st.none(), st.text(max_size=3), st.floats(), st.just(CELL), st.just(GLASS_BEADS)
    ),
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
    name = data.draw(
        st.sampled_from(sorted(set(SPLIT_BOTTOM_BAD) - {"material"})), label="parameter"
    )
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
        bad = data.draw(
            st.one_of(
                st.lists(st.one_of(NONPOSITIVE, NONFINITE, NOT_NUMBER), min_size=1, max_size=3),
                st.none(),
                st.floats(),
                st.text(max_size=3),
            )
        )
        assume(not isinstance(bad, list) or bad)
        refused("helpers", which, table.table_cases, **{which: bad})
    elif which == "h_over_d":
        refused("helpers", which, table.table_cases, h_over_d=data.draw(not_positive_real()))
    elif which == "form":
        refused("helpers", which, table.table_cases, form=data.draw(BAD_FORM))
    else:
        bad = data.draw(
            st.lists(st.one_of(NONPOSITIVE, NONFINITE, NOT_NUMBER), min_size=1, max_size=3)
        )
        good = [1.0, 2.0, 3.0][: len(bad)] + [4.0] * max(0, 2 - len(bad))
        bad = bad + [5.0] * (len(good) - len(bad))
        kw = {"x": good, "y": good}
        kw[which] = bad
        refused("helpers", which, fits.fit_power_law, **kw)


# ---------------------------------------------------------------------------- flows
def bad_window():
    """Velocity windows of the decay-length fits that are not 0 < lo < hi."""
    return st.one_of(
        NOT_NUMBER.filter(
            lambda v: not (isinstance(v, (tuple, list, np.ndarray)) and np.size(v) == 2)
        ),
        st.tuples(st.one_of(NONPOSITIVE, NONFINITE, NOT_NUMBER), st.floats(0.1, 1.0)),
        st.tuples(st.floats(0.01, 0.5), st.one_of(NONFINITE, NOT_NUMBER)),
        st.floats(0.01, 0.5).flatmap(lambda lo: st.tuples(st.just(lo), st.floats(0.0, lo))),
    )


NOT_OPTIONS = st.one_of(
    st.text(max_size=3),
    st.integers(),
    st.floats(),
    st.just({}),
    st.just({"max_iter": 5}),
    st.just(GLASS_BEADS),
    st.just(Guards()),
)
# solve_annular_shear defaults: Ri 51 mm, Ro 63 mm, H 10 mm, d 0.75 mm
ANNULAR_SHEAR_BAD = {
    "Ri": st.one_of(not_positive_real(), st.floats(0.063, 1.0)),  # >= Ro
    "Ro": st.one_of(not_positive_real(), st.floats(0.0, 0.051)),  # <= Ri
    "H": not_positive_real(),
    "d": not_positive_real(),
    "Omega": not_positive_real(),
    "material": SPLIT_BOTTOM_BAD["material"],
    "form": BAD_FORM,
    "h": not_positive_real(allow_none=True),
    "G": st.one_of(not_real(), NEGATIVE),
    "options": NOT_OPTIONS,
    "fit_window": bad_window(),
    "guards": NOT_GUARDS,
}


@settings(max_examples=60, **BAD)
@given(st.data())
def test_annular_shear_refuses_bad_inputs(data):
    name = data.draw(st.sampled_from(sorted(ANNULAR_SHEAR_BAD)), label="parameter")
    value = data.draw(ANNULAR_SHEAR_BAD[name], label="value")
    refused("annular_shear", name, solve_annular_shear, **{"h": 2e-3, name: value})


@pytest.mark.parametrize(
    "fn, kw, name",
    [
        (solve_annular_shear, dict(Ri=0.0), "Ri"),  # a cell accepts Ri = 0, a rotating wall not
        (solve_annular_shear, dict(Ri=0.063), "Ri"),  # = Ro
        (solve_annular_shear, dict(fit_window=(0.5, 0.5)), "fit_window"),
        (solve_linear_shear, dict(h=0.0100000001), "h"),  # just deeper than the layer
        (solve_linear_shear, dict(G=0.0, p_top=10.0), "V"),
        (deep_split_bottom_sweep, dict(Rs=0.105, H_values=[0.05]), "Rs"),  # = Ro
        (deep_split_bottom_sweep, dict(Rs=0.095, H_values=[0.05, 0.0]), "H_values"),
    ],
    ids=lambda v: getattr(v, "__name__", None) or str(v),
)
def test_flows_refuse_boundary_values(fn, kw, name):
    """The edges of the valid ranges, which random draws reach only by chance."""
    refused("gaps", name, fn, **kw)


# solve_linear_shear defaults: depth 10 mm, d 1 mm, G 9.81 (p_top and V then default)
LINEAR_SHEAR_BAD = {
    "depth": not_positive_real(),
    "d": not_positive_real(),
    "p_top": not_positive_real(allow_none=True),
    "V": not_positive_real(allow_none=True),
    "G": st.one_of(not_real(), NEGATIVE),
    "material": SPLIT_BOTTOM_BAD["material"],
    "form": BAD_FORM,
    "h": st.one_of(
        not_positive_real(allow_none=True), st.floats(0.0101, 1.0)
    ),  # deeper than the layer
    "options": NOT_OPTIONS,
    "fit_window": bad_window(),
    "guards": NOT_GUARDS,
}


@settings(max_examples=60, **BAD)
@given(st.data())
def test_linear_shear_refuses_bad_inputs(data):
    name = data.draw(st.sampled_from(sorted(LINEAR_SHEAR_BAD)), label="parameter")
    value = data.draw(LINEAR_SHEAR_BAD[name], label="value")
    refused("linear_shear", name, solve_linear_shear, **{name: value})


@settings(max_examples=10, **BAD)
@given(which=st.sampled_from(["p_top", "V"]), value=st.floats(1e-6, 1e3))
def test_linear_shear_without_gravity_needs_p_top_and_V(which, value):
    # G = 0: the defaults 6.67 phi rho_s G d and 1e-3 sqrt(G d) vanish, so both are required
    other = "V" if which == "p_top" else "p_top"
    refused("linear_shear", which, solve_linear_shear, G=0.0, **{other: value})


def _bad_heights():
    good = st.floats(0.01, 0.1)
    bad = st.one_of(NONPOSITIVE, NONFINITE, st.text(max_size=3), st.none())  # (nested lists
    # of heights are flattened, by design)
    return st.tuples(st.lists(good, max_size=2), bad, st.lists(good, max_size=2)).map(
        lambda t: [*t[0], t[1], *t[2]]
    )


DEEP_SWEEP_BAD = {
    "Rs": st.one_of(not_positive_real(), st.floats(0.105, 1.0)),  # >= Ro
    "H_values": st.one_of(_bad_heights(), st.just([]), st.text(max_size=3)),
    "d": not_positive_real(),
    "Ro": st.one_of(not_positive_real(), st.floats(0.0, 0.095)),  # <= Rs
    "Omega": not_positive_real(),
    "h": not_positive_real(allow_none=True),
    "form": BAD_FORM,
    "material": SPLIT_BOTTOM_BAD["material"],
    "options": NOT_OPTIONS,
    "on_failure": st.one_of(
        st.text(max_size=7).filter(lambda t: t not in ("raise", "record")),
        st.none(),
        st.integers(),
        st.just(["raise"]),
    ),
    "guards": NOT_GUARDS,
}


@settings(max_examples=60, **BAD)
@given(st.data())
def test_deep_sweep_refuses_bad_inputs(data):
    name = data.draw(st.sampled_from(sorted(DEEP_SWEEP_BAD)), label="parameter")
    value = data.draw(DEEP_SWEEP_BAD[name], label="value")
    kw = {"Rs": 0.095, "H_values": [0.05, 0.06], "h": 5e-3, name: value}
    Rs, H = kw.pop("Rs"), kw.pop("H_values")
    refused("deep_sweep", name, deep_split_bottom_sweep, Rs, H, **kw)


# ---------------------------------------------------------------------------- command line
def _parses_as(text: str, kind: str) -> bool:
    """Whether the CLI accepts ``text`` for a flag of this kind (then it is not a bad value)."""
    try:
        v = int(text) if kind == "count" else float(text)
    except ValueError:
        return False
    if kind == "count":
        return v >= 1
    return math.isfinite(v) and (v > 0 if kind == "pos" else v >= 0)


def bad_flag_value(kind: str):
    junk = st.text(alphabet=st.characters(codec="ascii"), max_size=6)
    numbers = st.one_of(
        st.floats(max_value=0.0, allow_nan=False).map(repr),
        st.integers(-(10**6), 0).map(str),
        st.sampled_from(["nan", "inf", "-inf", "NaN", "1e400", "-0", "0x10"]),
    )
    if kind == "count":
        numbers = st.one_of(numbers, st.sampled_from(["1.5", "2.0", "1e3"]))
    return st.one_of(junk, numbers).filter(lambda t: not _parses_as(t, kind))


# subcommand -> flags with their kind ("pos": > 0, "nonneg": >= 0, "count": integer >= 1)
CLI_FLAGS = {
    "split-bottom": {
        "--H": "pos",
        "--d": "pos",
        "--Ri": "nonneg",
        "--Rs": "pos",
        "--Ro": "pos",
        "--Omega": "pos",
        "--h-over-d": "pos",
        "--max-iter": "count",
    },
    "deep": {
        "--H": "pos",
        "--d": "pos",
        "--Rs": "pos",
        "--Ro": "pos",
        "--Omega": "pos",
        "--h-over-d": "pos",
        "--max-iter": "count",
    },
    "annular-shear": {
        "--Ri": "pos",
        "--Ro": "pos",
        "--H": "pos",
        "--d": "pos",
        "--Omega": "pos",
        "--G": "nonneg",
        "--h-over-d": "pos",
        "--max-iter": "count",
    },
    "linear-shear": {
        "--depth": "pos",
        "--p-top": "pos",
        "--V": "pos",
        "--G": "nonneg",
        "--d": "pos",
        "--h-over-d": "pos",
        "--max-iter": "count",
    },
    "sweep": {
        "--d": "pos",
        "--H": "pos",
        "--Ri": "nonneg",
        "--Rs": "pos",
        "--Ro": "pos",
        "--Omega": "pos",
        "--h-over-d": "pos",
        "--max-iter": "count",
        "--workers": "count",
    },
}
NARGS_PLUS = {("deep", "--H"), ("sweep", "--H"), ("sweep", "--d")}  # flags taking 1+ values
CHOICE_FLAGS = {"--form": ("pnas2013", "dynamic2014"), "--linear-solver": ("auto", "direct", "amg")}
_CLI_TMP = tempfile.TemporaryDirectory(prefix="gf_cli_props_")


def cli_refused(argv: list[str], needle: str) -> None:
    """``granular-fluidity argv`` exits with status 2, one line on stderr that names
    ``needle``, without reaching a solve and without creating the output directory."""
    COUNTS["cli"] = COUNTS.get("cli", 0) + 1
    out = Path(_CLI_TMP.name) / "never_created"
    err = io.StringIO()
    with no_solve(), redirect_stderr(err), redirect_stdout(io.StringIO()):
        try:
            rc = cli_main([*argv, "--out", str(out)])
        except SystemExit as e:  # argparse
            rc = e.code
        except ReachedSolve:
            pytest.fail(f"accepted: granular-fluidity {' '.join(argv)} reached the solve")
    lines = err.getvalue().splitlines()
    assert rc == 2, (argv, rc, err.getvalue())
    assert len(lines) == 1 and lines[0].startswith("granular-fluidity"), lines
    assert "error" in lines[0] and "Traceback" not in err.getvalue()
    assert names(lines[0], needle), f"{lines[0]!r} does not name {needle!r}"
    assert not out.exists()


@settings(max_examples=80, **BAD)
@given(st.data())
def test_cli_refuses_bad_flag_values(data):
    cmd = data.draw(st.sampled_from(sorted(CLI_FLAGS)), label="subcommand")
    flag = data.draw(st.sampled_from(sorted(CLI_FLAGS[cmd]) + sorted(CHOICE_FLAGS)), label="flag")
    if flag in CHOICE_FLAGS:
        value = data.draw(
            st.text(max_size=12).filter(lambda t: t not in CHOICE_FLAGS[flag]), label="value"
        )
    else:
        value = data.draw(bad_flag_value(CLI_FLAGS[cmd][flag]), label="value")
    # the bad value after a good one for the nargs="+" flags; "--flag=value" when it starts
    # with "-" (else argparse takes it for an option)
    many = (cmd, flag) in NARGS_PLUS and data.draw(st.booleans())
    if many and not value.startswith("-"):
        argv = [cmd, flag, "20", value]
    else:
        argv = [cmd, f"{flag}={value}"]
    cli_refused(argv, flag)


@settings(max_examples=30, **BAD)
@given(st.tuples(*[st.sampled_from([0.0, 40.0, 65.0, 85.0, 105.0, 120.0])] * 3))
def test_cli_refuses_inconsistent_radii(radii):
    Ri, Rs, Ro = radii
    assume(not (Ri < Rs < Ro))
    assume(Rs > 0 and Ro > 0)  # zero is refused by the flag type (tested above)
    argv = ["split-bottom", "--Ri", f"{Ri:g}", "--Rs", f"{Rs:g}", "--Ro", f"{Ro:g}"]
    cli_refused(argv, "Rs")  # "radii must satisfy Ri < Rs < Ro ..."


def test_count_of_refused_bad_inputs(capsys):
    ran = [k for k in BAD_TESTS if COUNTS.get(k)]
    total = sum(COUNTS[k] for k in ran)
    with capsys.disabled():
        print(
            f"\ntest_properties: {total} generated bad inputs, all refused with "
            "ValueError/TypeError naming the parameter ("
            + ", ".join(f"{k} {COUNTS[k]}" for k in ran)
            + ")"
        )
    if len(ran) < len(BAD_TESTS):
        pytest.skip("run the whole module to count")
    assert total >= 300


# ---------------------------------------------------------------------------- valid inputs
MU_S = 0.3819  # the paper's glass beads
# no shrinking: each example is a solve, and shrinking a failure took 13 min (measured, with
# a deliberately broken boundary value); the first failing example is reported as drawn
VALID = dict(
    deadline=None,
    database=None,
    phases=(Phase.explicit, Phase.generate),
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)


def _nodes(H, d, h):
    """Nodes of the default split-bottom mesh: Ri..Rs and Rs..Ro are 20 mm each, H tall."""
    return (math.ceil(20e-3 / h) + math.ceil(20e-3 / h) + 1) * (math.ceil(H / h) + 1)


def _check_annular_solution(sol, Ri, Ro):
    """Invariants of any converged annular solution: finite fields, g > 0, 0 <= omega <= 1
    up to round-off (maximum principle of div(eta r^3 grad omega) = 0 with Dirichlet data in
    {0, 1}; measured: exactly in [0, 1] in all the solves below), a positive torque on the
    rotating part, balanced by the fixed part up to what the converged Newton iteration
    leaves: the nodal reactions sum to zero (the basis is a partition of unity and the cell
    has no load along the flow), so the torques' sum is exactly minus 2 pi times the sum of
    the free nodes' momentum residuals (to round-off, 1e-12 of the reactions' total; measured
    1e-16), and that residual passed the Newton test (``converged``): the imbalance is below 1e-6
    of the torque on fine meshes (measured 3e-8) and reached 1.7e-6 on a coarse one (390
    nodes, dynamic2014, H = 7 d, h = d / 1.2), so a fixed bound on it would test the mesh,
    not the balance."""
    assert sol.converged
    for name in ("omega", "g", "mu", "P", "I"):
        assert np.all(np.isfinite(getattr(sol, name))), name
    assert np.all(sol.g > 0)
    assert sol.omega.min() >= -1e-12 and sol.omega.max() <= 1.0 + 1e-12
    assert sol.r.min() == pytest.approx(Ri, abs=1e-12) and sol.r.max() == pytest.approx(Ro)
    Tr, Tf = sol.torque("rotating"), sol.torque("fixed")
    assert Tr > 0
    R = sol.reactions()
    free = np.setdiff1d(np.arange(sol.disc.N), sol.disc.dirichlet)
    assert abs((Tr + Tf) + 2.0 * np.pi * np.sum(R[free])) <= 1e-12 * 2.0 * np.pi * np.sum(np.abs(R))


@settings(max_examples=10, **VALID)
@given(
    H_over_d=st.floats(5.0, 20.0),
    d=st.floats(0.8e-3, 2.2e-3),
    per_d=st.floats(1.0, 2.0),
    form=st.sampled_from(["pnas2013", "dynamic2014"]),
)
def test_valid_split_bottom_converges_with_physical_invariants(H_over_d, d, per_d, form):
    """Shallow cells of the paper's geometry with H/d in [5, 20], d in [0.8, 2.2] mm and
    h in [d/2, d] (at most 2600 nodes, to keep each solve under ~0.5 s) must converge with the
    default options. Measured: 452 of 452 random and corner cases of this range converged in
    3-17 Newton steps (both forms), and so did H/d up to 40 and h = 2 d; d = 0.35 mm is left
    out only for the mesh size. Invariants: those of _check_annular_solution, and
    R_i < R_c < R_o, W > 0 (the erf fit of the surface flow)."""
    H, h = H_over_d * d, d / per_d
    assume(_nodes(H, d, h) <= 2600)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ShallowLayerWarning)  # H/d = 5 exactly may round down
        sol = solve_split_bottom(H, d, h=h, form=form)
    _check_annular_solution(sol, 0.065, 0.105)
    fit = sol.fit_erf()
    assert 0.065 < fit.R_c < 0.105 and fit.W > 0
    rec = sol.to_dict()
    assert rec["converged"] and rec["R_c_m"] == fit.R_c and rec["W_m"] == fit.W


@settings(max_examples=5, **VALID)
@given(
    d=st.floats(0.8e-3, 2.2e-3),
    Ri=st.floats(20e-3, 80e-3),
    gap_d=st.floats(8.0, 20.0),
    H_d=st.floats(4.0, 15.0),
    log_Omega=st.floats(-5.0, -2.0),
    per_d=st.floats(1.0, 1.5),
    form=st.sampled_from(["pnas2013", "dynamic2014"]),
)
def test_valid_annular_shear_converges_with_physical_invariants(
    d, Ri, gap_d, H_d, log_Omega, per_d, form
):
    """Annular shear with d in [0.8, 2.2] mm, Ri in [20, 80] mm, a gap of 8-20 d, H of 4-15 d,
    Omega in [1e-5, 1e-2] rad/s, h in [d/1.5, d]: 60 of 60 random cases of this range (h up to
    d/2) converged in 3-36 steps. Invariants: _check_annular_solution; the normalized
    velocity is 1 at the rotating inner wall and 0 at the fixed outer wall; its decay length is
    positive and finite."""
    Ro, H = Ri + gap_d * d, H_d * d
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ShallowLayerWarning)  # H < 5 d: no effect here
        res = solve_annular_shear(Ri, Ro, H, d, 10.0**log_Omega, form=form, h=d / per_d)
    _check_annular_solution(res.solution, Ri, Ro)
    for v in (res.v_mid, res.v_surface):
        assert v[0] == pytest.approx(1.0, abs=1e-12) and v[-1] == pytest.approx(0.0, abs=1e-12)
    assert 0 < res.decay_length < math.inf


@settings(max_examples=10, **VALID)
@given(
    d=st.floats(0.5e-3, 2.5e-3),
    depth_d=st.floats(5.0, 30.0),
    p_top=st.floats(1.0, 30.0),
    log_V=st.floats(-4.0, -2.0),
    elements=st.integers(20, 80),
    gravity=st.booleans(),
    form=st.sampled_from(["pnas2013", "dynamic2014"]),
)
def test_valid_linear_shear_converges_with_physical_invariants(
    d, depth_d, p_top, log_V, elements, gravity, form
):
    """Linear shear (G = 9.81, or G = 0: plane Couette) with d in [0.5, 2.5] mm, a depth of
    5-30 d, p_top of 1-30 phi rho_s G d, V of 1e-4 - 1e-2 sqrt(G d), 20-80 elements: 150 of
    150 random cases converged. Invariants, each a theorem of the 1-D problem:
    * v/V is 1 at the plate, 0 at the bottom and strictly decreasing with depth: the shear
      stress eta dv/dz is the same constant tau > 0 on every element (the discrete
      x-momentum), and eta > 0;
    * mu at the plate is above mu_s: mu = tau/P is largest at the plate, and if mu <= mu_s
      everywhere the zero-flux fluidity equation integrated over the column forces g = 0
      (int |mu - mu_s| g = 0, or int (mu - mu_s) g = int b sqrt(rho_s d^2/P) mu g^2);
    * P = p_top + phi rho_s G (depth below the plate)."""
    gam = 0.62 * 2450.0 * 9.81
    G = 9.81 if gravity else 0.0
    depth = depth_d * d
    res = solve_linear_shear(
        depth,
        d,
        p_top=p_top * gam * d,
        V=10.0**log_V * math.sqrt(9.81 * d),
        G=G,
        form=form,
        h=depth / elements,
    )
    assert res.solution.converged
    v = res.v
    assert v[0] == pytest.approx(1.0, abs=1e-12) and v[-1] == pytest.approx(0.0, abs=1e-12)
    assert np.all(np.diff(v) < 0)
    assert res.tau > 0 and res.mu_plate > MU_S
    np.testing.assert_allclose(res.P, res.p_top + 0.62 * 2450.0 * G * res.y * d, rtol=1e-12)
    assert np.all(res.g > 0) and 0 < res.decay_length < math.inf


@settings(max_examples=3, **VALID)
@given(
    Rs=st.floats(30e-3, 50e-3),
    extra=st.floats(10e-3, 20e-3),
    H_Rs=st.floats(0.3, 0.8),
    form=st.sampled_from(["pnas2013", "dynamic2014"]),
)
def test_valid_deep_sweep_converges_with_physical_invariants(Rs, extra, H_Rs, form):
    """Deep cells without inner wall, d = 2.2 mm, h = d, Rs in [30, 50] mm, Ro = Rs + 10-20 mm,
    H/Rs in [0.3, 0.8]: 30 of 30 random cases of a wider range (Rs up to 60 mm, h down to
    d/1.5) converged in 4-14 steps with the default options. Invariants:
    _check_annular_solution (with Ri = 0: the mesh reaches the axis) and 0 <= omega_p <= 1."""
    d = 2.2e-3
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ShallowLayerWarning)  # H/d < 5 only at small Rs
        (p,) = deep_split_bottom_sweep(
            Rs, [H_Rs * Rs], d, Ro=Rs + extra, h=d, form=form, keep_solutions=True
        )
    assert p.converged and 0.0 <= p.omega_p <= 1.0
    _check_annular_solution(p.solution, 0.0, Rs + extra)
    assert p.torque_rotating == p.solution.torque("rotating")


@settings(max_examples=3, **VALID)
@given(
    depth=st.floats(5.0, 20.0),
    d=st.floats(0.8, 2.2),
    p_top=st.floats(2.0, 20.0),
    V=st.floats(0.01, 1.0),
    form=st.sampled_from(["pnas2013", "dynamic2014"]),
)
def test_valid_cli_linear_shear(depth, d, p_top, V, form):
    """``granular-fluidity linear-shear`` with flags in mm, Pa and mm/s (depth 5-20 mm, d
    0.8-2.2 mm, p_top 2-20 Pa (about 0.2-2.6 phi rho_s G d), V 0.01-1 mm/s, coarse h = d/2):
    exit status 0 and the invariants of test_valid_linear_shear_converges_with_physical_\
    invariants in the JSON it writes."""
    assume(depth >= 2 * d)
    out = Path(_CLI_TMP.name) / f"lin_{depth:.6g}_{d:.6g}_{p_top:.6g}_{V:.6g}_{form}"
    with redirect_stdout(io.StringIO()), redirect_stderr(io.StringIO()) as err:
        rc = cli_main(
            [
                "linear-shear",
                "--quiet",
                "--depth",
                repr(depth),
                "--d",
                repr(d),
                "--p-top",
                repr(p_top),
                "--V",
                repr(V),
                "--form",
                form,
                "--h-over-d",
                "0.5",
                "--out",
                str(out),
            ]
        )
    assert rc == 0, err.getvalue()
    rec = json.loads(next(out.glob("*.json")).read_text())
    assert rec["converged"] and rec["form"] == form
    assert rec["p_top_Pa"] == pytest.approx(p_top) and rec["V_m_s"] == pytest.approx(V * 1e-3)
    v = np.array(rec["v_over_V"])
    assert v[0] == pytest.approx(1.0, abs=1e-12) and v[-1] == pytest.approx(0.0, abs=1e-12)
    assert np.all(np.diff(v) < 0) and rec["tau_Pa"] > 0 and rec["mu_plate"] > MU_S


# ------------------------------------------------- regressions: gaps found and fixed


@pytest.mark.parametrize("value", ["fast", {}, 1])
def test_gap_split_bottom_options_type_is_not_checked(value):
    # api.solve_cell: options is used as given; a non-SolverOptions fails later with
    # AttributeError inside the solver
    refused("gaps", "options", solve_split_bottom, **{**BASE, "options": value})


@pytest.mark.parametrize(
    "name, value", [("guards", "x"), ("guards", {"surcharge": 0.1}), ("options", 1)]
)
def test_gap_solve_cell_guards_options_types_are_not_checked(name, value):
    refused("gaps", name, solve_cell, split_bottom_cell(10e-3), 1.2e-3, h=5e-3, **{name: value})


@pytest.mark.parametrize("floor", [None, 5, (1.0,), [0.065, 0.105, 0.0], ((0.065, 0.105, 0.0), 3)])
def test_gap_non_iterable_floor_message_does_not_name_floor(floor):
    # geometry.AnnularCell: tuple(tuple(s) for s in floor) raises a bare
    # "'float' object is not iterable"
    refused("gaps", "floor", AnnularCell, **CELL, floor=floor)


@pytest.mark.parametrize(
    "name, value",
    [
        ("raise_on_failure", "no"),
        ("raise_on_failure", None),
        ("verbose", "yes"),
        ("lambda_min", 5.0),
        ("lambda_min", 1.5),
    ],
)
def test_gap_solver_options_unchecked_fields(name, value):
    cls = Strategy if name in {f.name for f in dataclasses.fields(Strategy)} else SolverOptions
    refused("gaps", name, cls, **{name: value})


@pytest.mark.parametrize("kw", [dict(h=1e-12), dict(d=1e-9, h=None), dict(H=1e3)])
def test_gap_mesh_size_is_unbounded(kw):
    # a valid-looking h (or a tiny d with the default h = d/4, or a huge H) asks for an
    # astronomically large mesh: it should be refused, not start a run out of memory/time
    name = "h" if "h" in kw else ("d" if "d" in kw else "H")
    refused("gaps", name, solve_split_bottom, **{**BASE, **kw})


@pytest.mark.parametrize(
    "case",
    [
        dict(G=0.0),  # refused: no hydrostatic pressure
        dict(G=1e308),
        dict(material=dataclasses.replace(GLASS_BEADS, mu_s=1e-300)),
        dict(material=dataclasses.replace(GLASS_BEADS, A=1e300)),
    ],
)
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


def test_linear_shear_mesh_size_is_capped():
    # the column mesh is capped as solve_cell caps the r-z mesh: h = 1e-12 m would ask for 1e10
    # nodes (a 74.5 GiB allocation); safe to run: the discretization is stubbed (no_solve), so
    # an accepted input stops there
    refused("gaps", "h", solve_linear_shear, h=1e-12)
