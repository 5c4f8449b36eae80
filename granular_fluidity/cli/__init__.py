"""The command-line interface (``granular-fluidity``)."""

__all__: list[str] = []
