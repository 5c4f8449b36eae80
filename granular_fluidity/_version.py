"""The version of the package, set here once (``granular_fluidity.__version__``; pyproject.toml
reads it from here)."""

# the package namespace exports it (granular_fluidity.__version__); nothing to document here
__all__: list[str] = []

__version__ = "0.1.0"
