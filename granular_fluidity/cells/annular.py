"""Cell descriptions: radii, fill height, and which boundaries move.

An :class:`AnnularCell` is the r-z half-plane section ``R_i <= r <= R_o``, ``0 <= z <= H`` of an
axisymmetric cell with an open top. Each side wall and each radial segment of the floor is
either rough, moving at a prescribed normalized revolution rate ``omega`` (0 static, 1 rotating
at ``Omega``), or smooth (``None``: traction-free in theta). With ``R_i = 0`` there is no inner
wall: the axis needs no condition. A :class:`SplitBottomCell` is the annular cell of a split
bottom, built from its split radius. All lengths in m, ``Omega`` in rad/s.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .._validate import InputError, check_positive, check_range, check_real

__all__ = [
    "PAPER_OMEGA",
    "PAPER_RI",
    "PAPER_RO",
    "PAPER_RS",
    "AnnularCell",
    "SplitBottomCell",
    "split_bottom_cell",
]

#: Inner wall radius of the paper's split-bottom cell (Henann & Kamrin 2013, Fig. 1), m.
PAPER_RI = 65e-3
#: Split radius of the paper's split-bottom cell, m: the floor rotates with the outer wall
#: beyond it.
PAPER_RS = 85e-3
#: Outer wall radius of the paper's split-bottom cell, m.
PAPER_RO = 105e-3
#: Rotation rate of the paper's split-bottom cell (its outer wall and outer floor), rad/s.
PAPER_OMEGA = 0.16


@dataclass(frozen=True)
class AnnularCell:
    """An axisymmetric cell in the r-z plane.

    Parameters
    ----------
    Ri, Ro : float
        Inner and outer radius in m, ``0 <= Ri < Ro``.
    H : float
        Fill height in m, > 0.
    Omega : float
        Reference rotation rate in rad/s, > 0 (``omega = 1`` means rotating at Omega).
    inner, outer : float or None
        Normalized rate of the inner/outer wall (rough), or None for a smooth wall.
        ``inner`` is ignored when ``Ri == 0``.
    floor : tuple of (r_start, r_end, omega or None)
        Radial floor segments covering ``[Ri, Ro]`` in order, each rough with rate ``omega`` or
        smooth (None).
    """

    Ri: float
    Ro: float
    H: float
    Omega: float = PAPER_OMEGA
    inner: float | None = 0.0
    outer: float | None = 1.0
    floor: tuple = field(default_factory=tuple)

    def __post_init__(self) -> None:
        Ri = check_range("Ri", self.Ri, 0.0, None, unit="m")
        Ro = check_positive("Ro", self.Ro, unit="m")
        if not Ri < Ro:
            raise InputError(f"Ro must be in ({Ri!r}, inf) m (greater than Ri), got {Ro!r}")
        check_positive("H", self.H, unit="m")
        check_positive("Omega", self.Omega, unit="rad/s")
        for name in ("inner", "outer"):
            val = getattr(self, name)
            if val is not None:
                check_real(name, val)
        try:
            segs = tuple(tuple(s) for s in self.floor) or ((Ri, Ro, None),)
        except TypeError:
            raise TypeError(
                f"floor must be a sequence of (r_start, r_end, omega or None), got {self.floor!r}"
            ) from None
        prev = Ri
        for k, seg in enumerate(segs):
            if len(seg) != 3:
                raise InputError(f"floor[{k}] must be (r_start, r_end, omega or None), got {seg!r}")
            r0 = check_real(f"floor[{k}].r_start", seg[0])
            r1 = check_real(f"floor[{k}].r_end", seg[1])
            om = seg[2]
            if abs(r0 - prev) > 1e-12 * Ro or not r1 > r0:
                raise InputError(
                    f"floor segments must cover [Ri, Ro] in increasing order; "
                    f"floor[{k}] = {seg!r} does not start at {prev!r} or is empty"
                )
            if om is not None:
                check_real(f"floor[{k}].omega", om)
            prev = r1
        if abs(prev - Ro) > 1e-12 * Ro:
            raise InputError(f"floor segments must end at Ro={Ro!r}, last ends at {prev!r}")
        object.__setattr__(self, "floor", segs)

    @property
    def breakpoints(self) -> list[float]:
        """Radii where the floor condition changes (mesh nodes are placed there)."""
        return [self.Ri] + [seg[1] for seg in self.floor]


@dataclass(frozen=True)
class SplitBottomCell(AnnularCell):
    """The split-bottom cell of Fenistein & van Hecke: an :class:`AnnularCell` whose inner wall
    and inner floor (``r < Rs``) are fixed and whose outer wall and outer floor rotate at
    ``Omega``. A solution of this cell is fitted by the paper's Eq. 5 (its surface flow is a
    band around the split).

    Parameters
    ----------
    Ri, Ro, H, Omega
        As :class:`AnnularCell` (m, m, m, rad/s); ``Ri = 0`` means no inner wall.
    Rs : float
        Split radius in m, ``Ri < Rs < Ro`` (default :data:`PAPER_RS`).

    ``inner``, ``outer`` and ``floor`` follow from these (0, 1 and the two floor segments
    ``(Ri, Rs, 0)``, ``(Rs, Ro, 1)``); they are not arguments.
    """

    Rs: float = PAPER_RS
    inner: float | None = field(default=0.0, init=False)
    outer: float | None = field(default=1.0, init=False)
    floor: tuple = field(default=(), init=False)

    def __post_init__(self) -> None:
        Ri = check_range("Ri", self.Ri, 0.0, None, unit="m")
        Rs = check_real("Rs", self.Rs)
        Ro = check_real("Ro", self.Ro)
        if not (Ri < Rs < Ro):
            raise InputError(
                f"radii must satisfy 0 <= Ri < Rs < Ro, got Ri = {Ri!r} m, Rs = {Rs!r} m, "
                f"Ro = {Ro!r} m"
            )
        for name, value in (("Ri", Ri), ("Rs", Rs), ("Ro", Ro)):
            object.__setattr__(self, name, value)
        object.__setattr__(self, "floor", ((Ri, Rs, 0.0), (Rs, Ro, 1.0)))
        super().__post_init__()


def split_bottom_cell(
    H: float,
    *,
    Ri: float = PAPER_RI,
    Rs: float = PAPER_RS,
    Ro: float = PAPER_RO,
    Omega: float = PAPER_OMEGA,
) -> SplitBottomCell:
    """The :class:`SplitBottomCell` of fill height ``H``: fixed inner wall and inner floor
    (``r < Rs``), outer wall and outer floor rotating at ``Omega`` (rad/s). Lengths in m."""
    return SplitBottomCell(Ri=Ri, Ro=Ro, H=H, Omega=Omega, Rs=Rs)
