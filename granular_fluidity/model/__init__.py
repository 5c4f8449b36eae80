"""The model: the material, the local rheology (the mu(I) law, g_loc, the ratio cap) and the
numerical guards on it. No finite elements here.
"""

__all__: list[str] = []
