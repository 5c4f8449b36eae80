"""A gmsh 2.2 file of the disk split-bottom cell with its tags as physical groups, written
through meshio: the mesh-file input of case files and sweeps (tests only; needs gmsh)."""

from __future__ import annotations

from pathlib import Path

import meshio
import numpy as np

from granular_fluidity.cells import shapes


def write_disk_msh(path: Path, h: float = 0.004) -> Path:
    """Write ``shapes.disk_split_bottom(0.02, Rs=0.04, Ro=0.06, h=h)`` to ``path`` (gmsh 2.2,
    ASCII): triangles in physical group 99 ("material"), each boundary tag a physical line
    group. Returns ``path``."""
    m = shapes.disk_split_bottom(0.02, Rs=0.04, Ro=0.06, h=h).mesh
    names = list(m.boundaries)
    lines = np.concatenate([m.facets[:, m.boundaries[n]].T for n in names])
    ids = np.concatenate([np.full(m.boundaries[n].size, k + 1) for k, n in enumerate(names)])
    tri = m.t.T.copy()
    a, b, c = (m.p[:, tri[:, k]] for k in range(3))  # meshio triangles counter-clockwise
    cw = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]) < 0
    tri[cw] = tri[cw][:, ::-1]
    phys = [np.full(len(tri), 99), ids]
    field_data = {n: np.array([k + 1, 1]) for k, n in enumerate(names)}
    field_data["material"] = np.array([99, 2])
    mm = meshio.Mesh(
        np.column_stack([m.p.T, np.zeros(m.nvertices)]),
        [("triangle", tri), ("line", lines)],
        cell_data={"gmsh:physical": phys, "gmsh:geometrical": phys},
        field_data=field_data,
    )
    meshio.write(str(path), mm, file_format="gmsh22", binary=False)
    return path
