"""The single place where user input is checked.

Each helper raises :class:`InputError` (a ``ValueError``; ``TypeError`` for a non-number)
whose message names the parameter, the value received and the allowed range. ``InputError``
marks the user's mistake, as opposed to a failure of the package: the command line turns it
into one line and exit status 2, and shows a traceback for anything else.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = [
    "MAX_NODES",
    "InputError",
    "range_text",
    "check_real",
    "check_positive",
    "check_column_h",
    "check_range",
    "check_choice",
    "check_int",
    "check_bool",
    "check_instance",
    "check_sequence",
]


#: Largest mesh the solve functions accept (nodes); a larger one is refused as a likely mistake.
MAX_NODES = 1_000_000


class InputError(ValueError):
    """Bad input from the user: a value out of its allowed range, an unknown choice, an
    impossible combination. A subclass of ``ValueError``, so ``except ValueError`` still
    catches it; its message names the parameter, the value received and the allowed range."""


def range_text(
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
    unit: str = "",
) -> str:
    """The interval ``[lo, hi]`` as text, e.g. ``(0, 10)`` or ``(0, inf) kg/m^3``
    (None = unbounded, always an open end)."""
    left = "-inf" if lo is None else f"{lo:g}"
    right = "inf" if hi is None else f"{hi:g}"
    lb = "(" if (lo_open or lo is None) else "["
    rb = ")" if (hi_open or hi is None) else "]"
    return f"{lb}{left}, {right}{rb}" + (f" {unit}" if unit else "")


def check_real(name: str, value: object) -> float:
    """Return ``value`` as a finite float, or raise naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(
            f"{name} must be a real number, got {value!r} of type {type(value).__name__}"
        )
    v = float(value)
    if not math.isfinite(v):
        raise InputError(f"{name} must be finite, got {value!r}")
    return v


def check_range(
    name: str,
    value: object,
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
    unit: str = "",
) -> float:
    """Return ``value`` as a float after checking ``lo <= value <= hi`` (open ends if asked)."""
    v = check_real(name, value)
    bad = (lo is not None and (v < lo or (lo_open and v == lo))) or (
        hi is not None and (v > hi or (hi_open and v == hi))
    )
    if bad:
        text = range_text(lo, hi, lo_open=lo_open, hi_open=hi_open, unit=unit)
        raise InputError(f"{name} must be in {text}, got {v!r}")
    return v


def check_positive(name: str, value: object, unit: str = "") -> float:
    """Return ``value`` as a float after checking it is finite and > 0."""
    return check_range(name, value, 0.0, None, lo_open=True, unit=unit)


def check_column_h(h: object, length: float, what: str) -> float:
    """The element size ``h`` (m) of a 1-D mesh of ``length`` m, ``what`` naming the length
    (``"the thickness H"``): finite, in (0, length], and at most :data:`MAX_NODES` nodes."""
    h = check_positive("h", h, unit="m")
    if h > length:
        raise InputError(f"h must be in (0, {length!r}] m (at most {what}), got {h!r}")
    if length / h + 1 > MAX_NODES:
        raise InputError(
            f"the column would have {length / h + 1:.3g} nodes, more than {MAX_NODES}: "
            f"h = {h!r} m is too small for {what} = {length!r} m; use h in "
            f"[{length / (MAX_NODES - 1):.3g}, {length!r}] m"
        )
    return h


def check_int(name: str, value: object, lo: int = 1, hi: int | None = None) -> int:
    """Return ``value`` as an int after checking ``lo <= value <= hi``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{name} must be an integer, got {value!r} of type {type(value).__name__}")
    v = int(value)
    if v < lo or (hi is not None and v > hi):
        raise InputError(f"{name} must be in [{lo}, {'inf' if hi is None else hi}], got {v!r}")
    return v


def check_choice(name: str, value: object, choices: tuple[str, ...]) -> str:
    """Return ``value`` after checking it is one of ``choices``."""
    if not isinstance(value, str) or value not in choices:
        raise InputError(
            f"{name} must be one of {', '.join(repr(c) for c in choices)}, got {value!r}"
        )
    return value


def check_bool(name: str, value: object) -> bool:
    """Return ``value`` after checking it is a bool (numpy bools included)."""
    import numpy as np

    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(
            f"{name} must be True or False, got {value!r} of type {type(value).__name__}"
        )
    return bool(value)


def check_instance(name: str, value: object, cls: type) -> Any:
    """Return ``value`` after checking it is an instance of ``cls``."""
    if not isinstance(value, cls):
        raise TypeError(f"{name} must be a {cls.__name__}, got {type(value).__name__}")
    return value


def check_sequence(name: str, value: Any) -> list[Any]:
    """``value`` as a list, after checking it is a sequence (or an array), not a string."""
    if isinstance(value, (str, bytes)) or not isinstance(value, (Sequence, np.ndarray)):
        raise TypeError(f"{name} must be a sequence of numbers, got {type(value).__name__}")
    return list(value)
