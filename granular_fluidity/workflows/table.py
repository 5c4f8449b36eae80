"""The table of the paper's shallow split-bottom cells (Fig. 2) as sweep cases
(:func:`table_cases`)."""

from collections.abc import Sequence

from .._validate import (
    check_choice,
    check_positive,
    check_sequence,
)
from ..model.rheology import FORMS

__all__ = ["table_cases"]


def table_cases(
    d_mm: Sequence[float] = (0.35, 0.8, 1.2, 2.2),
    H_mm: Sequence[float] = (5, 10, 15, 20, 25, 30, 35),
    h_over_d: float = 0.5,
    form: str = "pnas2013",
) -> list[dict]:
    """The shallow split-bottom table as :func:`sweep` cases (SI units): every
    ``(d, H)`` with ``H/d >= 5``, element size ``h = h_over_d * d``. The defaults give the
    25 cases of ``benchmarks/run_table.py``."""
    ds = [check_positive("d_mm", v, unit="mm") for v in check_sequence("d_mm", d_mm)]
    Hs = [check_positive("H_mm", v, unit="mm") for v in check_sequence("H_mm", H_mm)]
    h_over_d = check_positive("h_over_d", h_over_d)
    check_choice("form", form, FORMS)
    return [
        {"H": H / 1000.0, "d": d / 1000.0, "h": h_over_d * d / 1000.0, "form": form}
        for d in ds
        for H in Hs
        if H >= 5.0 * d * (1.0 - 1e-12)
    ]
