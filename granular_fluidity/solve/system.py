"""The free unknowns of the coupled problem (:class:`System`): the momentum unknowns off the
Dirichlet nodes, then ln g at every node, and the residual and Jacobian on them."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..fem import forms
from ..fem.forms import Discretization

__all__ = ["System"]


class System:
    """Bookkeeping of free unknowns: x = [u_free, s] (u Dirichlet values are fixed).

    ``split`` and ``join`` convert between the vector of free unknowns and the nodal arrays
    (u, s); ``residual``, ``jacobian`` and ``rel_residuals`` evaluate the coupled problem of
    ``disc`` on the free unknowns. Used by the coupled solve and by the sensitivities, which
    solve with the same Jacobian."""

    def __init__(self, disc: Discretization):
        self.disc = disc
        N = disc.N
        self.N = N
        mask = np.ones(N, dtype=bool)
        mask[disc.dirichlet] = False
        self.ufree = np.flatnonzero(mask)
        self.nu = self.ufree.size
        self.idx = np.concatenate([self.ufree, N + np.arange(N)])

    def split(self, u_base: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        u = u_base.copy()
        u[self.ufree] = x[: self.nu]
        return u, x[self.nu :]

    def join(self, u: np.ndarray, s: np.ndarray) -> np.ndarray:
        return np.concatenate([u[self.ufree], s])

    def describe(self, dx: np.ndarray) -> str:
        """Where a correction ``dx = [du_free, ds]`` is largest, for a user: the unknown, the
        node's coordinates (mm; r or x, then z in a two-dimensional cell, z in a column) and
        the range of the nodes whose correction exceeds 10% of the largest."""
        a = np.abs(dx)
        i = int(np.argmax(a))
        nodes = self.idx % self.N  # the node of each unknown, u's and s's alike
        X = self.disc.basis.doflocs * 1e3
        big = X[:, nodes[a >= 0.1 * a[i]]]
        lo, hi = big.min(axis=1), big.max(axis=1)
        at = ", ".join(f"{v:.4g}" for v in X[:, nodes[i]])
        span = " x ".join(f"[{p:.4g}, {q:.4g}]" for p, q in zip(lo, hi))
        what = "omega" if i < self.nu else "ln g"
        return (
            f"the largest correction, {a[i]:.3g} in {what}, is at ({at}) mm, and the "
            f"corrections above 10% of it lie in {span} mm"
        )

    def residual(
        self, u: np.ndarray, s: np.ndarray, q: forms.QuadState | None = None
    ) -> np.ndarray:
        Ru, Rs = forms.residual(self.disc, u, s, q)
        return np.concatenate([Ru[self.ufree], Rs])

    def jacobian(
        self, u: np.ndarray, s: np.ndarray, q: forms.QuadState | None = None
    ) -> sp.csr_matrix:
        q = forms.quad_state(self.disc, u, s) if q is None else q
        return forms.coupled_jacobian(self.disc, q, self.ufree)

    def rel_residuals(
        self,
        u: np.ndarray,
        s: np.ndarray,
        R: np.ndarray,
        q: forms.QuadState | None = None,
        rtol: float = 1.0,
        ulps: float = 0.0,
        extra: tuple[np.ndarray, np.ndarray] | None = None,
        floors: tuple[float, float] | None = None,
        norms: tuple[float, float] | None = None,
    ) -> tuple[float, float]:
        """Per block, ``||R_b|| / max(||A_b||, F_b / rtol)`` with ``F_b`` the round-off floor
        of ``ulps`` units in the last place (see the module docstring); ``ulps = 0``: the
        plain relative residuals ``||R_b|| / ||A_b||``. ``extra``, nodal magnitudes of terms
        added to the residual (all nodes, u then s; a time step's mass terms), is added to
        ``A_b``. ``norms`` and ``floors``, if given, are the ``||A_b||`` and ``F_b`` to use
        instead of :meth:`term_norms` and :meth:`roundoff_floors` at (u, s)."""
        disc = self.disc
        q = forms.quad_state(disc, u, s) if q is None else q
        scales = list(self.term_norms(u, s, q, extra) if norms is None else norms)
        if ulps > 0.0:
            if floors is None:
                floors = self.roundoff_floors(u, s, q, ulps)
            scales = [max(a, f / rtol) for a, f in zip(scales, floors)]
        Ru, Rs = R[: self.nu], R[self.nu :]
        tiny = np.finfo(float).tiny
        return (
            float(np.linalg.norm(Ru) / max(scales[0], tiny)),
            float(np.linalg.norm(Rs) / max(scales[1], tiny)),
        )

    def roundoff_floors(
        self, u: np.ndarray, s: np.ndarray, q: forms.QuadState, ulps: float
    ) -> tuple[float, float]:
        """The round-off floors ``F_b`` of :meth:`rel_residuals` at (u, s): ``ulps`` units in
        the last place of ``||(|J_b,u| |u| + |J_b,s| |s|)||`` per block, J the Jacobian
        blocks (free momentum rows)."""
        Juu, Jus, Jsu, Jss = forms.jacobian(self.disc, u, s, q)
        au, as_ = np.abs(u), np.abs(s)
        Fu = (abs(Juu) @ au + abs(Jus) @ as_)[self.ufree]
        Fs = abs(Jsu) @ au + abs(Jss) @ as_
        eps = ulps * np.finfo(float).eps
        return float(eps * np.linalg.norm(Fu)), float(eps * np.linalg.norm(Fs))

    def term_norms(
        self,
        u: np.ndarray,
        s: np.ndarray,
        q: forms.QuadState,
        extra: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> tuple[float, float]:
        """``(||A_u||, ||A_s||)`` of :meth:`rel_residuals`: the norms of the magnitudes of the
        terms each block's rows balance (free momentum rows), ``extra`` added."""
        Au, As = forms.residual_scale(self.disc, u, s, q)
        if extra is not None:
            Au, As = Au + extra[0], As + extra[1]
        return float(np.linalg.norm(Au[self.ufree])), float(np.linalg.norm(As))
