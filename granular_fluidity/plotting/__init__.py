"""Figures (matplotlib, imported lazily)."""

__all__: list[str] = []
