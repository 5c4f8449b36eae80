"""Workflows over many solves: case files, parameter sweeps, power-law fits and the table of
the paper's cases.
"""

__all__: list[str] = []
