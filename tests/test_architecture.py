"""The import direction of docs/architecture.md: every module of the package imports only from
its own subpackage and from the layers below it (calibration and workflows side by side,
neither importing the other); only the command line imports the package namespace. Read from
the source with ``ast`` (imports inside functions count too)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "granular_fluidity"

#: Layers from the bottom (docs/architecture.md, "Direction of imports").
RANK = {
    "_version": -1,
    "_validate": 0,
    "_records": 0,
    "model": 1,
    "cells": 2,
    "numerics": 3,
    "fem": 4,
    "solve": 5,
    "results": 6,
    "plotting": 7,
    "flows": 8,
    "calibration": 9,
    "workflows": 9,
    "cli": 10,
}


def _modules() -> list[Path]:
    return sorted(
        p for p in PACKAGE.rglob("*.py") if p.name != "__init__.py" or p.parent != PACKAGE
    )


def _layer(path: Path) -> str:
    first = path.relative_to(PACKAGE).parts[0]
    return first[:-3] if first.endswith(".py") else first


def _imported_layers(path: Path) -> set[str]:
    """The first component below ``granular_fluidity`` of every module ``path`` imports
    (``""`` for the package namespace itself)."""
    tree = ast.parse(path.read_text())
    parts = path.relative_to(PACKAGE).with_suffix("").parts
    package = parts[:-1]  # the package the module is in, below granular_fluidity
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = list(package[: len(package) - (node.level - 1)])
                target = base + (node.module.split(".") if node.module else [])
                if not target:  # from .. import x at the top: a layer, or a name of the namespace
                    names = [a.name for a in node.names]
                    found.update(n if n in RANK else "" for n in names)
                    continue
            elif node.module and node.module.split(".")[0] == "granular_fluidity":
                target = node.module.split(".")[1:]
            else:
                continue
            found.add(target[0] if target else "")
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] == "granular_fluidity":
                    rest = a.name.split(".")[1:]
                    found.add(rest[0] if rest else "")
    return found


def test_every_module_is_in_a_layer():
    assert {_layer(p) for p in _modules()} - {"data"} <= set(RANK)


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(PACKAGE)))
def test_imports_run_down_the_layers(path):
    own = _layer(path)
    for layer in _imported_layers(path) - {own}:
        if layer == "":
            assert own == "cli", f"{path.name} imports the package namespace"
            continue
        assert layer in RANK, f"{path.name} imports granular_fluidity.{layer}"
        assert RANK[layer] < RANK[own], f"{own}/{path.name} imports upwards from {layer}"


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(PACKAGE)))
def test_no_module_imports_another_module_s_private_names(path):
    """A name that starts with an underscore stays in its module (the modules below every
    layer, ``_validate``, ``_version`` and ``_records``, are private modules with public
    names)."""
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (
            node.level or (node.module or "").startswith("granular_fluidity")
        ):
            private = [
                a.name for a in node.names if a.name.startswith("_") and a.name != "__version__"
            ]
            assert not private, f"{path.name} imports {private} from {node.module}"
