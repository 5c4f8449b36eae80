"""The finite-element discretization: meshes, assembly, the weak forms, and the
discretizations of the annular cells and of mesh cells.
"""

__all__: list[str] = []
