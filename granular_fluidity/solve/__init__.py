"""The nonlinear solution of the coupled (u, ln g) problem: its options, its result, the
coupled solve on one mesh, the sequenced solve over nested meshes, and the starts.
"""

__all__: list[str] = []
