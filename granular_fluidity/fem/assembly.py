"""The assembly engine: element matrices and loads of scalar H1 bases on fixed sparsity
patterns, without ``skfem.asm``.

Every bilinear integrand of :mod:`granular_fluidity.fem.forms` is a sum of terms
``coef * D_a phi_j * D_b phi_i`` (trial j, test i), with D_0 the value and D_k (k = 1..dim)
the derivative along x_k, and coef a (nelems, nqp) quadrature-point array. The element
matrices of all elements are computed at
once and scattered into a CSR pattern built once per discretization, with no Python loop over
elements or nodes. This replaces ``skfem.asm`` in the Newton loop (COO triplets and their sort
into CSR, every Newton step and every damping trial) and ``bmat`` plus fancy indexing for the
reduced coupled matrix, which together took 40% of the default split-bottom solve (28% at
h = 0.15 mm); now 15% and 10%, against 65-70% for the sparse LU.

This module knows nothing of the physics: :mod:`granular_fluidity.fem.forms` states the weak
forms and hands their coefficients to :class:`Assembly` as lists of terms.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from skfem import Basis
from skfem.element import ElementH1

__all__ = ["Assembly", "CoupledPattern", "csr_on_pattern"]


def _index_dtype(n: int) -> type[np.signedinteger]:
    """int32 when every index (and count) up to ``n`` fits, else int64."""
    return np.int32 if n < np.iinfo(np.int32).max else np.int64


def _readonly(a: np.ndarray) -> np.ndarray:
    # cached patterns are shared by every matrix assembled on them: an in-place change of one
    # matrix's pattern (e.g. eliminate_zeros) must fail instead of corrupting the others
    a.flags.writeable = False
    return a


def csr_on_pattern(
    data: np.ndarray, indices: np.ndarray, indptr: np.ndarray, n: int
) -> sp.csr_matrix:
    """A CSR matrix on a cached pattern (rows sorted, no duplicates)."""
    A = sp.csr_matrix((data, indices, indptr), shape=(n, n))
    A.has_sorted_indices = True
    A.has_canonical_format = True
    return A


# Largest matrix product (multiply-adds) done in one BLAS call. OpenBLAS (numpy's wheels) runs
# products up to 2^18 multiply-adds on the calling thread and splits larger ones over its
# threads, which for these thin products costs more than it saves: 14.6 ms against 0.8 ms for
# the 36 000 element matrices of one Jacobian block on a 2-core machine with another process
# running (and a sleeping BLAS thread takes milliseconds to wake up).
_MATMUL_SIZE = 1 << 18


def _matmul_rows(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``A @ B`` for a tall ``A`` (n, k) and a small ``B`` (k, m), in blocks of rows of at most
    ``_MATMUL_SIZE`` multiply-adds each."""
    n, k = A.shape
    out = np.empty((n, B.shape[1]))
    step = max(1, _MATMUL_SIZE // max(1, k * B.shape[1]))
    for start in range(0, n, step):
        np.matmul(A[start : start + step], B, out=out[start : start + step])
    return out


def _inverse(J: np.ndarray) -> np.ndarray:
    """Inverse of each ``J[:, :, e]``, same layout."""
    dim = J.shape[0]
    if dim == 1:
        return 1.0 / J
    if dim == 2:
        # explicit, so that the zeros of an axis-aligned rectangle's Jacobian stay exact zeros
        a, b, c, d = J[0, 0], J[0, 1], J[1, 0], J[1, 1]
        det = a * d - b * c
        return np.array([[d, -b], [-c, a]]) / det
    return np.linalg.inv(J.transpose(2, 0, 1)).transpose(1, 2, 0)


def _affine_tables(basis: Basis) -> tuple[np.ndarray, np.ndarray] | None:
    """Reference tables of an affinely mapped scalar H1 basis, or None if it is not one.

    If every element is the image ``x = x0 + J xi`` of the reference element with J constant
    per element (segments; parallelograms, e.g. the axis-aligned rectangles of
    ``MeshQuad.init_tensor``), the basis values at the quadrature points are the reference
    values and the gradients are ``J^-T`` times the reference gradients. Returns
    ``(ref, jinv)``: ``ref[0, i]`` the value and ``ref[1 + l, i]`` the derivative along xi_l of
    local function i at the (reference) quadrature points, shape ``(1 + dim, nloc, nqp)``;
    ``jinv[l, k, e] = d xi_l / d x_k`` of element e, shape ``(dim, dim, nelems)``.

    J is taken from node differences (bitwise exact zeros for the sides of a tensor-product
    mesh) and the mapping is accepted as affine only if every node of every element is on the
    affine image to within a few ulps of the coordinates, i.e. the iso-parametric map of skfem
    and the affine one agree to round-off. A final check against skfem's own gradient tables
    guards the conventions (node order of the reference element, ``gbasis``).
    """
    elem, mesh = basis.elem, basis.mesh
    if type(elem).gbasis is not ElementH1.gbasis:  # not value = phi_ref, grad = J^-T grad phi_ref
        return None
    # the nodes of skfem's mapping (MappingIsoparametric and MappingAffine alike) and their
    # positions on the reference element
    p = np.asarray(mesh.doflocs, dtype=float)
    dim = p.shape[0]
    t = mesh.dofs.element_dofs
    t = t if basis.tind is None else t[:, basis.tind]
    nodes = np.asarray(getattr(mesh.elem, "doflocs", np.zeros((0, 0))), dtype=float)
    if nodes.shape != (t.shape[0], dim):
        return None
    origin = np.flatnonzero(np.all(nodes == 0.0, axis=1))
    axes = [np.flatnonzero(np.all(nodes == e, axis=1)) for e in np.eye(dim)]
    if origin.size != 1 or any(a.size != 1 for a in axes):
        return None
    x0 = p[:, t[origin[0]]]
    J = np.stack([p[:, t[a[0]]] - x0 for a in axes], axis=1)  # J[k, l] = d x_k / d xi_l
    tol = 8.0 * np.finfo(float).eps * float(np.max(np.abs(p)))
    for k in range(t.shape[0]):
        if np.max(np.abs(p[:, t[k]] - x0 - np.einsum("kle,l->ke", J, nodes[k]))) > tol:
            return None
    with np.errstate(divide="ignore", invalid="ignore"):
        jinv = _inverse(J)
    nloc, nq = basis.element_dofs.shape[0], basis.X.shape[-1]
    ref = np.empty((1 + dim, nloc, nq))
    for i in range(nloc):
        phi, dphi = elem.lbasis(basis.X, i)
        ref[0, i] = phi
        ref[1:, i] = dphi
    for i in range(nloc):
        f = basis.basis[i][0]
        grad_ = np.einsum("lke,lq->keq", jinv, ref[1:, i])
        scale = max(float(np.max(np.abs(f.grad))), np.finfo(float).tiny)
        if not (
            np.all(np.isfinite(grad_))
            and np.max(np.abs(np.asarray(f) - ref[0, i])) <= 1e-12
            and np.max(np.abs(grad_ - f.grad)) <= 1e-8 * scale
        ):
            return None
    return ref, jinv


@dataclass(frozen=True)
class CoupledPattern:
    """CSR pattern of the reduced coupled matrix ``[[J_uu, J_us], [J_su, J_ss]]`` restricted to
    the unknowns ``[u_free, s]``. ``maps[b]`` sends each data slot of block b (on the N x N
    block pattern) to its coupled slot, or to the dummy slot ``nnz`` when dropped (a u row or
    column at a Dirichlet node)."""

    free: np.ndarray
    indptr: np.ndarray
    indices: np.ndarray
    maps: dict
    nnz: int
    n: int


class Assembly:
    """Element tables and sparsity patterns of one basis, built once per discretization.

    Memory: besides the arrays skfem already holds (element dofs, ``dx`` and the basis tables,
    used as they are), only the N x N block pattern (``indptr``, ``indices``) and one slot per
    element-local entry, ``slot[e, i, j]`` (int32 where it fits), i.e. 4 bytes x nloc^2 per
    element; with an affine mapping (all meshes of this package), the reference tables and
    ``jinv`` (dim^2 floats per element). The coupled pattern (its CSR arrays and one map per
    block, int32) is built on first use: about 60 MiB at 290 000 unknowns, all told.

    ``affine`` says which kernels are used: the reference-table ones (all element matrices as
    one matrix product, ``(nelems, pairs * nqp) @ (pairs * nqp, nloc^2)``) or, for a non-affine
    mapping (a distorted quadrilateral mesh), a generic loop over pairs of local functions on
    skfem's tables (several times slower, same result). Element-wise arithmetic is laid out as
    ``(..., nelems)``: numpy's loops over a last axis of length nqp (4) are slow.
    """

    CHUNK = 16384  # elements per chunk of element matrices (2 MiB of Q1 matrices)

    def __init__(self, basis: Basis):
        self.basis = basis
        self.dofs = basis.element_dofs  # (nloc, nelems)
        self.dx = basis.dx  # (nelems, nqp): |det J| times the quadrature weight
        self.nloc, self.nel = self.dofs.shape
        self.nq = self.dx.shape[1]
        self.dim = basis.mesh.p.shape[0]
        self.N = basis.N
        tables = _affine_tables(basis)
        self.affine = tables is not None
        # reference tables (1 + dim, nloc, nqp) and inverse Jacobians (dim, dim, nelems) of an
        # affine mesh; empty otherwise (the methods that read them are for affine meshes only)
        no_tables = (np.empty((0, 0, 0)), np.empty((0, 0, 0)))
        self.ref: np.ndarray
        self.jinv: np.ndarray
        self.ref, self.jinv = tables if tables is not None else no_tables
        self.jinv_nz = np.any(self.jinv != 0.0, axis=2)
        self._products: dict = {}
        self._coupled: CoupledPattern | None = None
        self._build_pattern()

    def _build_pattern(self) -> None:
        """CSR pattern of one N x N block (nodes sharing an element) and ``slot``."""
        dofs, N, nel, nloc = self.dofs, self.N, self.nel, self.nloc
        inc = sp.csr_matrix(
            (np.ones(dofs.size), (dofs.ravel(), np.tile(np.arange(nel), nloc))), shape=(N, nel)
        )
        adj = (inc @ inc.T).tocsr()
        adj.sort_indices()
        nnz = adj.nnz
        itype = _index_dtype(max(nnz, N + 1))
        indptr = adj.indptr.astype(itype)
        indices = adj.indices.astype(itype)
        # global key row * N + col of every slot, increasing (rows in order, columns sorted)
        keys = np.repeat(np.arange(N, dtype=np.int64), np.diff(indptr)) * N + indices
        del adj, inc
        slot = np.empty((nel, nloc, nloc), dtype=itype)
        for i in range(nloc):
            row = dofs[i].astype(np.int64) * N
            for j in range(nloc):
                key = row + dofs[j]
                found = np.searchsorted(keys, key)
                assert np.array_equal(keys[found], key)
                slot[:, i, j] = found
        self.nnz = nnz
        self.indptr = _readonly(indptr)
        self.indices = _readonly(indices)
        self.slot = _readonly(slot.reshape(-1))

    # -- element kernels --------------------------------------------------------------------

    def _table(self, a: int, i: int) -> np.ndarray:
        """skfem's ``D_a phi_i`` at the quadrature points, (nelems, nqp) (generic kernels)."""
        f = self.basis.basis[i][0]
        return np.asarray(f) if a == 0 else f.grad[a - 1]

    def _pull_back(self, a: int) -> list:
        """``D_a = sum factor * D^ref_l``: [(factor (nelems,) or None for 1, reference l)]."""
        if a == 0:
            return [(None, 0)]
        k = a - 1
        return [(self.jinv[l, k], l + 1) for l in range(self.dim) if self.jinv_nz[l, k]]

    def _product_table(self, keys: tuple) -> np.ndarray:
        """``M[(t, q), (i, j)] = ref[lb, i, q] * ref[la, j, q]`` for ``keys[t] = (la, lb)``."""
        M = self._products.get(keys)
        if M is None:
            nl2 = self.nloc * self.nloc
            M = np.ascontiguousarray(
                np.concatenate(
                    [
                        np.einsum("iq,jq->qij", self.ref[lb], self.ref[la]).reshape(self.nq, nl2)
                        for la, lb in keys
                    ]
                )
            )
            self._products[keys] = M
        return M

    def element_matrices(self, terms: list, part: slice = slice(None)) -> np.ndarray:
        """``K[e, i, j] = sum over terms (coef, a, b) of int_e coef D_a phi_j D_b phi_i`` for
        the elements ``part``, returned as (elements in part, nloc^2)."""
        nq, nloc = self.nq, self.nloc
        dx = self.dx[part]
        nel = dx.shape[0]
        if not self.affine:
            K = np.zeros((nel, nloc, nloc))
            for coef, a, b in terms:
                wdx = coef[part] * dx
                for j in range(nloc):
                    T = wdx * self._table(a, j)[part]
                    for i in range(nloc):
                        K[:, i, j] += np.einsum("eq,eq->e", T, self._table(b, i)[part])
            return K.reshape(nel, nloc * nloc)
        # pull the coefficients back to the reference derivatives: one row block of X per pair
        # (la, lb) of reference derivatives, filled term by term
        keys = tuple(
            sorted(
                {
                    (la, lb)
                    for _, a, b in terms
                    for _, la in self._pull_back(a)
                    for _, lb in self._pull_back(b)
                }
            )
        )
        X = np.zeros((len(keys), nq, nel))
        for coef, a, b in terms:
            wdxT = (coef[part] * dx).T
            for fa, la in self._pull_back(a):
                for fb, lb in self._pull_back(b):
                    w = wdxT
                    for f in (fa, fb):
                        if f is not None:
                            w = w * f[part]
                    X[keys.index((la, lb))] += w
        return _matmul_rows(X.reshape(-1, nel).T, self._product_table(keys))

    def matrix_data(self, terms: list) -> np.ndarray:
        """Data of the N x N block on the cached pattern (``self.indices``, ``self.indptr``).

        Elements are taken in chunks of ``CHUNK``, so the element matrices in flight stay at a
        few MiB whatever the mesh size."""
        data = np.zeros(self.nnz)
        nl2 = self.nloc * self.nloc
        for start in range(0, self.nel, self.CHUNK):
            part = slice(start, start + self.CHUNK)
            K = self.element_matrices(terms, part)
            # ufunc.at rather than bincount: no int64 copy of the slots
            np.add.at(data, self.slot[start * nl2 : start * nl2 + K.size], K.reshape(-1))
        return data

    def matrix(self, terms: list) -> sp.csr_matrix:
        return csr_on_pattern(self.matrix_data(terms), self.indices, self.indptr, self.N)

    def _load(self, local: Callable[[slice], np.ndarray]) -> np.ndarray:
        """Nodal vector ``sum_e loc[i, e]`` into node ``dofs[i, e]``, with ``local(part)``
        giving ``loc`` (nloc, elements in part) for chunks of ``CHUNK`` elements."""
        out = np.zeros(self.N)
        for start in range(0, self.nel, self.CHUNK):
            part = slice(start, start + self.CHUNK)
            loc = local(part)
            for i in range(self.nloc):
                np.add.at(out, self.dofs[i, part], loc[i])
        return out

    def interpolate(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(value, grad)`` of the nodal field ``x`` at the quadrature points, shapes
        ``(nelems, nqp)`` and ``(dim, nelems, nqp)``; affine meshes only (reference tables and
        ``jinv``: no stored interpolation matrices)."""
        xe = x[self.dofs].T  # (nelems, nloc)
        val = _matmul_rows(xe, self.ref[0])
        gref = [_matmul_rows(xe, self.ref[1 + l]) for l in range(self.dim)]
        grad_ = np.zeros((self.dim, self.nel, self.nq))
        for k in range(self.dim):
            for l in range(self.dim):
                if self.jinv_nz[l, k]:
                    grad_[k] += self.jinv[l, k][:, None] * gref[l]
        return val, grad_

    def load(self, cv: np.ndarray | None, cg: np.ndarray | None) -> np.ndarray:
        """``sum_e sum_q (cv phi_i + cg . grad phi_i)`` for every node i, the quadrature
        weights ``dx`` already in ``cv`` (nelems, nqp) and ``cg`` (dim, nelems, nqp); either may
        be None. Affine meshes only (the transpose of :meth:`interpolate`)."""

        def local(part: slice) -> np.ndarray:
            loc = np.zeros((self.dx[part].shape[0], self.nloc))
            if cv is not None:
                loc += _matmul_rows(cv[part], self.ref[0].T)
            if cg is not None:
                for l in range(self.dim):
                    c = None
                    for k in range(self.dim):
                        if self.jinv_nz[l, k]:
                            term = self.jinv[l, k][part][:, None] * cg[k][part]
                            c = term if c is None else c + term
                    if c is not None:
                        loc += _matmul_rows(c, self.ref[1 + l].T)
            return loc.T

        return self._load(local)

    def value_load(self, coef: np.ndarray, absolute: bool = False) -> np.ndarray:
        """``int coef phi_i`` (``int coef |phi_i|`` if ``absolute``) for every node i."""

        def local(part: slice) -> np.ndarray:
            wdx = coef[part] * self.dx[part]
            if self.affine:
                R = np.abs(self.ref[0]) if absolute else self.ref[0]
                return _matmul_rows(wdx, R.T).T
            loc = np.empty((self.nloc, wdx.shape[0]))
            for i in range(self.nloc):
                v = self._table(0, i)[part]
                loc[i] = np.einsum("eq,eq->e", wdx, np.abs(v) if absolute else v)
            return loc

        return self._load(local)

    def abs_grad_load(self, vec: np.ndarray, outer: np.ndarray | None = None) -> np.ndarray:
        """``int outer |vec . grad phi_i|`` for every node i; ``vec`` (dim, nelems, nqp),
        ``outer`` (nelems, nqp) or None for 1."""

        def local(part: slice) -> np.ndarray:
            dx = self.dx[part]
            wdx = np.ascontiguousarray((dx if outer is None else outer[part] * dx).T)
            loc = np.empty((self.nloc, wdx.shape[1]))
            acc = np.empty_like(wdx)  # (nqp, elements) buffers shared by all local functions
            tmp = np.empty_like(wdx)
            if self.affine:
                # vec . grad phi_i = sum_l c_l d phi_i / d xi_l, c_l = sum_k jinv[l, k] vec_k
                factors = []
                for l in range(self.dim):
                    c = None
                    for k in range(self.dim):
                        if self.jinv_nz[l, k]:
                            term = np.multiply(vec[k][part].T, self.jinv[l, k][part])
                            c = term if c is None else np.add(c, term, out=c)
                    if c is not None:
                        factors.append((c, lambda i, l=l: self.ref[1 + l, i][:, None]))
            else:
                factors = [
                    (vec[k][part].T, lambda i, k=k: self._table(1 + k, i)[part].T)
                    for k in range(self.dim)
                ]
            for i in range(self.nloc):
                for n, (c, table) in enumerate(factors):
                    np.multiply(c, table(i), out=acc if n == 0 else tmp)
                    if n:
                        acc += tmp
                np.abs(acc, out=acc)
                acc *= wdx
                loc[i] = acc.sum(axis=0)
            return loc

        return self._load(local)

    # -- the reduced coupled matrix ---------------------------------------------------------

    def coupled_pattern(self, free: np.ndarray) -> CoupledPattern:
        """Pattern of the coupled matrix on ``[u_free, s]`` (``free`` strictly increasing node
        indices), cached for the last ``free`` asked for.

        Row of u_free[r] (node a): the J_uu entries of row a in free columns, then all J_us
        entries of row a; row of s at node a: the J_su entries in free columns, then J_ss. With
        ``free`` increasing, both parts keep the sorted column order of the block pattern, so
        the maps follow from counts alone (no sort)."""
        c = self._coupled
        if c is not None and np.array_equal(c.free, free):
            return c
        free = np.asarray(free)
        N = self.N
        if free.ndim != 1 or (
            free.size and (free[0] < 0 or free[-1] >= N or np.any(np.diff(free) <= 0))
        ):
            raise ValueError("free must be strictly increasing node indices in [0, N)")
        nu = free.size
        n = nu + N
        # one index type for all the bookkeeping below: int32 unless the coupled matrix (at
        # most four blocks) could overflow it
        it = _index_dtype(4 * self.nnz + n + 1)
        indptr = self.indptr.astype(it)
        deg = np.diff(indptr)
        is_free = np.zeros(N, dtype=bool)
        is_free[free] = True
        new_u = np.full(N, -1, dtype=it)
        new_u[free] = np.arange(nu, dtype=it)
        col_free = is_free[self.indices]
        before = np.zeros(self.nnz + 1, dtype=it)
        np.cumsum(col_free, out=before[1:])
        nfree = before[indptr[1:]] - before[indptr[:-1]]  # free columns per block row
        lengths = np.concatenate([(nfree + deg)[free], nfree + deg])
        cptr = np.zeros(n + 1, dtype=it)
        np.cumsum(lengths, out=cptr[1:])
        nnz = int(cptr[-1])
        del lengths
        # per block slot p in block row a: rank = free columns before p in row a; tail = its
        # position after the free-column part of the coupled row
        rows = np.repeat(np.arange(N, dtype=it), deg)
        rank = before[:-1] - before[indptr[rows]]
        tail = np.arange(self.nnz, dtype=it) - indptr[rows] + nfree[rows]
        del before
        row_free = is_free[rows]
        u_start = cptr[np.maximum(new_u, 0)]  # start of the coupled row of u at each node
        cind = np.empty(nnz, dtype=it)
        maps = {}
        for name in ("uu", "us", "su", "ss"):
            m = u_start[rows] if name[0] == "u" else cptr[nu + rows]
            m += rank if name[1] == "u" else tail
            cols = new_u[self.indices] if name[1] == "u" else nu + self.indices.astype(it)
            keep = {"uu": row_free & col_free, "us": row_free, "su": col_free, "ss": None}[name]
            if keep is None:
                cind[m] = cols
            else:
                cind[m[keep]] = cols[keep]
                m[~keep] = nnz  # the dummy slot
            maps[name] = _readonly(m)
        pat = CoupledPattern(
            free=_readonly(free.copy()),
            indptr=_readonly(cptr),
            indices=_readonly(cind),
            maps=maps,
            nnz=nnz,
            n=n,
        )
        self._coupled = pat
        return pat
