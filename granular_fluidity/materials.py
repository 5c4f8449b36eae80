"""Material parameters of the nonlocal granular fluidity model.

All quantities are SI. The names follow Henann & Kamrin (PNAS 2013):

* ``mu_s``  -- static yield value of the stress ratio mu = tau/P (dimensionless)
* ``b``     -- slope of the local mu(I) law, Eq. 1 (dimensionless)
* ``A``     -- nonlocal amplitude, Eq. 4 (dimensionless; the model's only fitted parameter)
* ``rho_s`` -- grain (solid) density, kg/m^3
* ``phi``   -- packing fraction (dimensionless); the bulk density is ``phi * rho_s``
* ``d``     -- grain diameter, m (optional on the material: solvers take ``d`` separately)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from ._validate import check_positive, check_range

__all__ = ["Material", "GLASS_BEADS", "GRAVITY"]

#: Gravitational acceleration used by the paper, m/s^2.
GRAVITY: float = 9.81


@dataclass(frozen=True)
class Material:
    """Parameters of a granular material (SI units, immutable).

    Parameters
    ----------
    mu_s : float
        Static friction coefficient, 0 < mu_s < 10.
    b : float
        Local-rheology slope of Eq. 1, b > 0.
    A : float
        Nonlocal amplitude of Eq. 4, A > 0.
    rho_s : float
        Grain density in kg/m^3, > 0.
    phi : float
        Packing fraction, 0 < phi <= 1.
    d : float or None
        Grain diameter in m (> 0), or None when the solver is given ``d``.
    """

    mu_s: float
    b: float
    A: float
    rho_s: float
    phi: float
    d: float | None = None

    def __post_init__(self) -> None:
        check_range("mu_s", self.mu_s, 0.0, 10.0, lo_open=True, hi_open=True)
        check_positive("b", self.b)
        check_positive("A", self.A)
        check_positive("rho_s", self.rho_s)
        check_range("phi", self.phi, 0.0, 1.0, lo_open=True)
        if self.d is not None:
            check_positive("d", self.d)

    def with_grain_size(self, d: float) -> "Material":
        """Return a copy of this material with grain diameter ``d`` (m)."""
        return replace(self, d=check_positive("d", d))

    def bulk_weight(self, G: float = GRAVITY) -> float:
        """Weight per unit volume ``phi * rho_s * G`` in Pa/m."""
        return self.phi * self.rho_s * G

    def inertial_rate(self, P: float, d: float) -> float:
        """The rate ``sqrt(P / (rho_s d^2))`` in 1/s at pressure ``P`` (Pa) and diameter ``d`` (m)."""
        return math.sqrt(P / (self.rho_s * d * d))


#: Glass beads as calibrated in the paper (Henann & Kamrin 2013).
GLASS_BEADS = Material(mu_s=0.3819, b=0.9377, A=0.48, rho_s=2450.0, phi=0.62)
