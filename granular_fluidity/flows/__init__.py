"""The flows of the paper and of the user's cells: the split-bottom cell, mesh cells, annular
and linear shear, and the deep split-bottom sweeps.
"""

__all__: list[str] = []
