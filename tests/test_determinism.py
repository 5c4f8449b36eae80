"""Identical solves give bitwise-identical results (the sweep's resume and its back-end
comparisons rely on it)."""

import numpy as np
import pytest

from granular_fluidity import SolverOptions, solve_split_bottom

FIELDS = ("omega", "g", "mu", "P", "I", "gamma_dot")


@pytest.mark.parametrize(
    "form, options",
    [
        ("pnas2013", None),  # with the coarse pre-solve
        ("dynamic2014", SolverOptions(coarse_levels=0)),
    ],
)
def test_identical_solves_are_bitwise_identical(form, options):
    kw = dict(H=15e-3, d=2.2e-3, h=1.1e-3, form=form, options=options)
    a = solve_split_bottom(**kw)
    b = solve_split_bottom(**kw)
    assert a.converged and b.converged
    for name in FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and np.array_equal(x, y), name
    assert np.array_equal(a.s, b.s)
    assert a.iterations == b.iterations and a.history[-1]["step_max"] == b.history[-1]["step_max"]
    da, db = a.to_dict(), b.to_dict()
    for d in (da, db):
        d.pop("wall_time_s")
        d.pop("coarse_levels", None)  # holds per-level wall times
    assert da == db
