"""Model-independent numerics: the linear solvers and the damped Newton iteration."""

__all__: list[str] = []
