"""The linear-shear column as a planar mesh cell: a rectangle of the column's depth (its
nodes in z), rough fixed bottom, a plate moving at V on top, smooth side walls."""

from __future__ import annotations

import numpy as np
import skfem

from granular_fluidity.cells.mesh_cell import MeshCell
from granular_fluidity.flows.linear_shear import LinearShearResult

EPS = 1e-9


def planar_column_cell(ls: LinearShearResult, width: float, nx: int = 1) -> MeshCell:
    """The cell of the column ``ls`` (a
    :func:`~granular_fluidity.flows.linear_shear.solve_linear_shear` result), ``width`` (m) wide
    in ``nx`` elements, Q1 on the column's own z nodes."""
    z = np.sort(ls.solution.z)
    m = skfem.MeshQuad.init_tensor(np.linspace(0.0, width, nx + 1), z).with_boundaries(
        {
            "bottom": lambda x: np.abs(x[1]) < EPS,
            "plate": lambda x: np.abs(x[1] - z[-1]) < EPS,
            "sides": lambda x: (np.abs(x[0]) < EPS) | (np.abs(x[0] - width) < EPS),
        }
    )
    return MeshCell(
        m,
        {"bottom": ("rough", 0.0), "plate": ("plate", 1.0), "sides": "smooth"},
        kind="planar",
        rate=ls.V,
    )
