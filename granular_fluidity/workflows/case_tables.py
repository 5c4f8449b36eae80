"""The checks of the tables of a case file (:mod:`granular_fluidity.workflows.case_file`):
each error is an :class:`~granular_fluidity.InputError` whose message names the section and
the key, and shows values and the allowed ones as they are written in TOML (``"smooth"``,
``{rough = 1.0}``, ``true``)."""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Collection, Mapping
from typing import Any

import numpy as np

from .._validate import InputError
from ..cells.mesh_cell import KINDS

__all__ = [
    "CONDITION_FORMS",
    "canonical",
    "check_conditions",
    "check_keys",
    "checked_in",
    "dataclass_from",
    "file_kind_and_rate",
    "non_default",
    "one_of",
    "plain",
    "table_condition",
    "table_error",
    "table_number",
    "table_of",
    "toml_text",
]

#: The conditions of ``[boundaries]`` as a case file writes them.
CONDITION_FORMS = '"smooth", "free_surface", {rough = <rate>} or {plate = <rate>}'


def toml_text(value: object) -> str:
    """``value`` as TOML writes it: ``"text"``, ``true``, ``0.5``, ``[1, 2]``, ``{a = 1}``."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (int, float)):
        return repr(value)  # TOML writes inf, -inf and nan as Python does
    if isinstance(value, Mapping):
        return "{" + ", ".join(f"{k} = {toml_text(v)}" for k, v in value.items()) + "}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_text(v) for v in value) + "]"
    return repr(value)


def one_of(choices: Collection[str]) -> str:
    """The allowed strings as TOML writes them: ``"a", "b" or "c"``."""
    quoted = [json.dumps(c) for c in choices]
    return quoted[0] if len(quoted) == 1 else ", ".join(quoted[:-1]) + " or " + quoted[-1]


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
        raise table_error(section, key, f"must be a number, got {toml_text(value)}")
    if not math.isfinite(value):
        raise table_error(section, key, f"must be finite, got {toml_text(value)}")
    return float(value)


def table_condition(tag: str, value: object) -> str | tuple[str, float]:
    """A TOML condition (``"smooth"``, ``"free_surface"``, ``{rough = rate}``,
    ``{plate = rate}``, or ``["rough", rate]``) as MeshCell takes it."""
    if value in ("smooth", "free_surface"):
        return str(value)
    if value in ("rough", "plate"):
        raise table_error(
            "boundaries",
            tag,
            f"{tag} = {toml_text(value)} needs a rate: {tag} = {{{value} = <rate>}}",
        )
    if isinstance(value, Mapping) and len(value) == 1:
        ((kind, rate),) = value.items()
        if kind in ("rough", "plate"):
            return (kind, table_number("boundaries", tag, rate))
    if isinstance(value, (list, tuple)) and len(value) == 2 and value[0] in ("rough", "plate"):
        return (value[0], table_number("boundaries", tag, value[1]))
    raise table_error("boundaries", tag, f"must be {CONDITION_FORMS}, got {toml_text(value)}")


#: The conditions a mesh cell needs among its boundaries: (any of these kinds, the message).
_REQUIRED_CONDITIONS: tuple[tuple[tuple[str, ...], str], ...] = (
    (
        ("free_surface", "plate"),
        '"free_surface" or {plate = <rate>}: one must be, it sets the pressure reference',
    ),
    (
        ("rough", "plate"),
        "{rough = <rate>} or {plate = <rate>}: at least one must be, or nothing moves the material",
    ),
)


def check_conditions(tags: Collection[str], conditions: Mapping[str, Any]) -> None:
    """The ``[boundaries]`` of a mesh whose boundary tags are ``tags`` (each with facets): a
    condition for every tag and a tag for every condition, a free surface (or plate) and a
    rough boundary (or plate) among them."""
    for tag in tags:
        if tag not in conditions:
            raise table_error(
                "boundaries",
                None,
                f"the mesh's tag {tag!r} has no condition: add {tag} = {CONDITION_FORMS}",
            )
    for tag in conditions:
        if tag not in tags:
            raise table_error(
                "boundaries", tag, f"the mesh has no tag {tag!r}; its tags are {', '.join(tags)}"
            )
    used = [c if isinstance(c, str) else c[0] for c in conditions.values()]
    for kinds, need in _REQUIRED_CONDITIONS:
        if not any(k in kinds for k in used):
            raise table_error("boundaries", None, f"no boundary is {need}")


def file_kind_and_rate(mesh: Mapping[str, Any]) -> tuple[str, float]:
    """``[mesh] kind`` and ``rate`` of a mesh file, both required: a mesh file says neither
    how to read its cross-section nor how fast its rough walls move."""
    units = {"axisymmetric": "Omega in rad/s", "planar": "V in m/s"}
    if "kind" not in mesh:
        raise table_error("mesh", "kind", f"a mesh file needs kind = {one_of(KINDS)}")
    kind = mesh["kind"]
    if kind not in KINDS:
        raise table_error("mesh", "kind", f"must be {one_of(KINDS)}, got {toml_text(kind)}")
    if "rate" not in mesh:
        raise table_error("mesh", "rate", f"a mesh file needs rate = <{units[kind]}>, > 0")
    rate = table_number("mesh", "rate", mesh["rate"])
    if rate <= 0:
        raise table_error("mesh", "rate", f"must be > 0 ({units[kind]}), got {toml_text(rate)}")
    return kind, rate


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


def canonical(value: Any) -> Any:
    """Numbers as floats (so 1 and 1.0 are the same case), other values as they are."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return value
    return float(value)


def non_default(obj: Any) -> dict[str, Any]:
    """The fields of the dataclass ``obj`` that differ from their defaults, as JSON values
    (tuples as lists; integers of integer fields kept, other numbers as floats)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        factory = f.default_factory
        default = f.default if factory is dataclasses.MISSING else factory()
        if v == default:  # (a case never has a strategy of its own: case files refuse one)
            continue
        if isinstance(v, tuple):
            out[f.name] = [canonical(x) for x in v]
        elif isinstance(f.default, int) and not isinstance(f.default, bool) and isinstance(v, int):
            out[f.name] = int(v)
        else:
            out[f.name] = canonical(v)
    return out
