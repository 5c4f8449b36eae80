"""Flows down a slope in case files (:mod:`granular_fluidity.workflows.case_file`): the chute's
cross-section as a ``[mesh]`` shape and the slope's angle as ``[solve] theta``.

``[mesh] shape = "chute"`` builds :func:`~granular_fluidity.cells.chute.chute` (no gmsh) with
its keywords ``width``, ``depth`` (m), ``walls`` (``"rough"`` or ``"smooth"``), ``h``, ``V``,
``base_first`` and ``quads``. ``[solve] theta`` is the inclination in radians, as every angle
of a case file (the file is SI throughout), in (0, pi/2); it needs a planar cell and a steady
case (no ``[time]`` table). With them the case is :func:`~granular_fluidity.flows.chute.solve_chute`
with ``base = "zero_flux"``::

    [mesh]
    shape = "chute"
    width = 0.01
    depth = 0.005
    walls = "rough"

    [solve]
    theta = 0.4189             # 24 degrees, in radians
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

from ..cells.chute import CHUTE_WALLS, chute
from ..cells.mesh_cell import MeshCell
from .case_tables import one_of, table_error, table_number, toml_text

__all__ = ["INCLINE_SHAPES", "check_incline_case", "check_shape_values", "incline_theta"]

#: The shapes of flows down a slope, beside the gmsh shapes of
#: :data:`~granular_fluidity.cells.shapes.SHAPES`.
INCLINE_SHAPES: dict[str, Callable[..., MeshCell]] = {"chute": chute}


def check_shape_values(name: str, mesh: Mapping[str, Any]) -> None:
    """The values of a ``[mesh]`` table with ``shape = "chute"`` in TOML terms: ``walls`` one
    of ``"rough"``, ``"smooth"``; ``width`` and ``depth`` numbers > 0 (m). Other shapes'
    values are checked by their functions when they mesh."""
    if name != "chute":
        return
    if "walls" in mesh and mesh["walls"] not in CHUTE_WALLS:
        raise table_error(
            "mesh", "walls", f"must be {one_of(CHUTE_WALLS)}, got {toml_text(mesh['walls'])}"
        )
    for key in ("width", "depth"):
        if key in mesh and not table_number("mesh", key, mesh[key]) > 0.0:
            raise table_error("mesh", key, f"must be > 0 (m), got {toml_text(mesh[key])}")


def incline_theta(solve: Mapping[str, Any]) -> float | None:
    """``[solve] theta`` (rad) checked in (0, pi/2), or None if absent."""
    if "theta" not in solve:
        return None
    theta = table_number("solve", "theta", solve["theta"])
    if not 0.0 < theta < math.pi / 2:
        raise table_error(
            "solve",
            "theta",
            f"must be in (0, {math.pi / 2:.6g}) rad, an inclination in radians (24 degrees is "
            f"{math.radians(24.0):.4f}), got {toml_text(solve['theta'])}",
        )
    return theta


def check_incline_case(cell: MeshCell, theta: float | None, tables: Mapping[str, Any]) -> None:
    """A case with ``[solve] theta`` needs a planar cell and no ``[time]`` table."""
    if theta is None:
        return
    if cell.kind != "planar":
        raise table_error(
            "solve", "theta", f"needs a planar cell (flow along a slope), got a {cell.kind} cell"
        )
    if "time" in tables:
        raise table_error(
            "solve", "theta", "a flow in time on a slope is not run from case files; drop [time]"
        )
