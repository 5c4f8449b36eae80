"""The cells: the annular split-bottom cell of the paper and general cross-sections given as
meshes (MeshCell), and the gmsh shapes that build them.
"""

__all__: list[str] = []
