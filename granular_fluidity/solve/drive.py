"""Boundary rates as functions of time (:class:`BoundaryDrive`): the Dirichlet values of a flow
in time at each time t, from one factor on every prescribed rate or from one factor per named
boundary.

A drive is either

* a callable ``drive(t)``: the factor (dimensionless) on every prescribed boundary rate at
  time t (s), so that the Dirichlet values are ``drive(t) * u_D``; or
* a mapping ``{name: drive_b}`` from the names of the discretization's moving boundaries
  (``Discretization.boundaries``: ``"inner"``, ``"outer"``, ``"floor[k]"`` in an annular
  cell, the tags of a mesh cell, ``"bottom"`` and ``"top"`` in the linear-shear column) to
  callables ``drive_b(t)``; a boundary not named keeps its own rate (factor 1). Each
  boundary's prescribed value is multiplied by its factor and the Dirichlet values are
  recomputed from those by :func:`~granular_fluidity.fem.discretize.dirichlet_values`, as the
  discretization computed them: shared nodes (a corner, the split of a floor) take the
  average of their boundaries' values, and a junction's jump is spread over
  ``Discretization.split_width`` as in the discretization. With every factor 1 the values are
  the discretization's own ``u_D``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping

import numpy as np

from .._validate import InputError
from ..fem.discretize import dirichlet_values
from ..fem.forms import Discretization

__all__ = ["BoundaryDrive", "Drive"]

#: What ``drive=`` accepts: one callable for every boundary, or one per named boundary.
Drive = Callable[[float], float] | Mapping[str, Callable[[float], float]]


def _factor(fn: Callable[[float], float], t: float, what: str) -> float:
    """``fn(t)`` as a finite float; an InputError naming ``what`` if it fails."""
    try:
        f = float(fn(t))
    except Exception as err:  # any failure of the user's function is its input error
        raise InputError(
            f"{what} must be a function of the time t (s) returning a finite number; "
            f"{what}({t!r}) raised {type(err).__name__}: {err}"
        ) from err
    if not math.isfinite(f):
        raise InputError(f"{what} must return a finite number, {what}({t!r}) = {f!r}")
    return f


class BoundaryDrive:
    """The Dirichlet values of ``disc`` at each time, from ``drive`` (see the module
    docstring).

    Parameters
    ----------
    disc : Discretization
        The cell.
    drive : callable, mapping or None
        ``drive(t)``, the factor on every prescribed rate; or ``{boundary name: drive_b}``;
        None: 1 at every time.

    Raises
    ------
    InputError
        ``drive`` is neither, names a boundary ``disc`` has not (the message lists its
        names), or holds a value that is not callable (naming the boundary).
    """

    def __init__(self, disc: Discretization, drive: Drive | None) -> None:
        self.disc = disc
        self.single: Callable[[float], float] | None = None
        self.per_boundary: dict[str, Callable[[float], float]] = {}
        if drive is None:
            return
        if isinstance(drive, Mapping):
            names = list(disc.boundaries)
            for name, fn in drive.items():
                if name not in disc.boundaries:
                    raise InputError(
                        f"drive names the boundary {name!r}, which the cell has not; its "
                        f"moving boundaries are {', '.join(map(repr, names)) or 'none'}"
                    )
                if not callable(fn):
                    raise InputError(
                        f"drive[{name!r}] must be a function of the time t (s), got "
                        f"{type(fn).__name__} {fn!r}"
                    )
            self.per_boundary = dict(drive)
        elif callable(drive):
            self.single = drive
        else:
            raise InputError(
                "drive must be a function of the time t (s) or a mapping from boundary "
                f"names to such functions, got {type(drive).__name__} {drive!r}"
            )

    @property
    def is_constant(self) -> bool:
        """Whether the drive is the default, 1 at every time."""
        return self.single is None and not self.per_boundary

    def factors(self, t: float) -> dict[str, float]:
        """The factor on each moving boundary's rate at time t (s)."""
        if self.single is not None:
            f = _factor(self.single, t, "drive")
            return dict.fromkeys(self.disc.boundaries, f)
        return {
            name: _factor(self.per_boundary[name], t, f"drive[{name!r}]")
            if name in self.per_boundary
            else 1.0
            for name in self.disc.boundaries
        }

    def values(self, t: float) -> np.ndarray:
        """The Dirichlet values at time t (s), on ``disc.dirichlet``."""
        disc = self.disc
        if self.is_constant:
            return disc.u_D.copy()
        if self.single is not None:
            return _factor(self.single, t, "drive") * disc.u_D
        factors = self.factors(t)
        conds = []
        for name, (nodes, _, value) in disc.boundaries.items():
            mask = np.zeros(disc.N, dtype=bool)
            mask[nodes] = True
            conds.append((name, mask, factors[name] * value))
        nodes, vals, _ = dirichlet_values(disc.basis.doflocs, conds, disc.split_width)
        if not np.array_equal(nodes, disc.dirichlet):
            raise InputError(  # a discretization whose boundaries do not cover its Dirichlet set
                "drive per boundary needs a discretization whose named boundaries are its "
                "prescribed nodes"
            )
        return vals

    def boundaries(self, t: float) -> dict:
        """``disc.boundaries`` with each prescribed value at time t (s)."""
        factors = self.factors(t)
        return {
            name: (nodes, w, factors[name] * value)
            for name, (nodes, w, value) in self.disc.boundaries.items()
        }
