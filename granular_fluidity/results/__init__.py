"""What a solve gives: the solution and its derived quantities, the erf fit of the surface
flow, and the sensitivities to the material parameters.
"""

__all__: list[str] = []
