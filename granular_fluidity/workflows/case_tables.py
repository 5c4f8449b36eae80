"""The checks of the tables of a case file (:mod:`granular_fluidity.workflows.case_file`):
each error is an :class:`~granular_fluidity.InputError` whose message names the section and
the key."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Collection, Mapping
from typing import Any

import numpy as np

from .._validate import InputError

__all__ = [
    "check_keys",
    "checked_in",
    "dataclass_from",
    "plain",
    "table_condition",
    "table_error",
    "table_number",
    "table_of",
]


def table_error(section: str, key: str | None, message: str) -> InputError:
    """An InputError whose message starts with the section and the key (``[section] key``)."""
    where = f"[{section}]" + (f" {key}" if key else "")
    return InputError(f"{where}: {message}")


def table_of(data: Mapping[str, Any], section: str, required: bool = False) -> dict[str, Any]:
    """The table ``data[section]`` as a dict ({} if absent and not ``required``)."""
    val = data.get(section)
    if val is None:
        if required:
            raise table_error(section, None, "this section is required")
        return {}
    if not isinstance(val, Mapping):
        raise table_error(section, None, f"must be a table ([{section}]), got {type(val).__name__}")
    return dict(val)


def check_keys(section: str, table: Mapping[str, Any], allowed: Collection[str]) -> None:
    """Refuse a key of ``table`` that is not in ``allowed``, naming the keys it takes."""
    for key in table:
        if key not in allowed:
            raise table_error(
                section,
                key,
                f"unknown key; the keys of [{section}] are {', '.join(sorted(allowed))}",
            )


def table_number(section: str, key: str, value: object) -> float:
    """``value`` as a finite float, or an InputError naming the section and the key."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise table_error(section, key, f"must be a number, got {value!r}")
    if not math.isfinite(value):
        raise table_error(section, key, f"must be finite, got {value!r}")
    return float(value)


def table_condition(tag: str, value: object) -> str | tuple[str, float]:
    """A TOML condition as MeshCell takes it."""
    if isinstance(value, str):
        return value
    if isinstance(value, Mapping) and len(value) == 1:
        ((kind, rate),) = value.items()
        if kind in ("rough", "plate"):
            return (kind, table_number("boundaries", tag, rate))
    if isinstance(value, (list, tuple)) and len(value) == 2 and value[0] in ("rough", "plate"):
        return (value[0], table_number("boundaries", tag, value[1]))
    raise table_error(
        "boundaries",
        tag,
        'a condition is "smooth", "free_surface", {rough = rate} '
        f"or {{plate = rate}}, got {value!r}",
    )


def checked_in(
    section: str, key: str | None, fn: Callable[..., Any], *args: Any, **kwargs: Any
) -> Any:
    """Call ``fn``; its InputError or TypeError becomes an InputError naming the section."""
    try:
        return fn(*args, **kwargs)
    except (InputError, TypeError) as err:
        raise table_error(section, key, str(err)) from None


def plain(value: Any) -> Any:
    """``value`` with dicts for mappings, lists for tuples and arrays, Python scalars for
    numpy ones (a case dict built in Python may hold them; TOML gives these already)."""
    if isinstance(value, Mapping):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return plain(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    return value


def dataclass_from(
    section: str,
    table: Mapping[str, Any],
    cls: type[Any],
    base: Any = None,
    skip: Collection[str] = (),
) -> Any:
    """An instance of the dataclass ``cls`` (or ``base`` with the table's fields replaced)
    from ``table``, its keys the fields of ``cls`` but ``skip``; lists become tuples."""
    names = [f.name for f in dataclasses.fields(cls) if f.name not in skip]
    check_keys(section, table, names)
    kwargs = dict(table)
    for k, v in kwargs.items():
        if isinstance(v, list):
            kwargs[k] = tuple(v)
    try:
        return dataclasses.replace(base, **kwargs) if base is not None else cls(**kwargs)
    except (InputError, TypeError, ValueError) as err:
        key = next((k for k in kwargs if k in str(err)), None)
        raise table_error(section, key, str(err)) from None
