"""Sparse direct factorizations of the Newton matrices: SuperLU, or MKL PARDISO.

Two backends give the factorization a :class:`~granular_fluidity.numerics.linear.DirectSolver`
applies (``SolverOptions.linear_solver`` names one, or ``"direct"`` takes the best installed):

``"superlu"``
    SuperLU through scipy (:func:`factor`), always installed: a minimum-degree ordering of
    ``A^T + A`` with diagonal pivoting, and COLAMD with partial pivoting where that breaks
    down. scipy's interface factorizes from scratch every time (ordering, symbolic and
    numerical factorization in one call), so nothing is reused between matrices.
``"pardiso"``
    MKL PARDISO through the ``pypardiso`` package (the optional extra ``pardiso``:
    ``pip install granular-fluidity[pardiso]``), for real nonsymmetric matrices: METIS nested
    dissection, a maximum-weight matching with scaling, static pivoting with perturbation
    (1e-13) and iterative refinement where a pivot was perturbed. Its *analysis* (the
    matching, the ordering and the symbolic factorization) depends on the pattern, so the
    matrices of one nonlinear solve, which share the assembly's pattern, reuse it
    (:class:`Analyses`): a matrix of a known pattern costs only the numerical
    factorization. The matching and scaling then stay those of the first matrix of the
    pattern, which only moves the pivots; every factorization is checked (below).

Every factorization is checked on a test vector (``A x`` for ``x = 1``): it is kept if the
solve's residual is at most ``1e-8`` of the right-hand side's norm. A PARDISO factorization
that fails the check is repeated with a fresh analysis, and then replaced by SuperLU's, which
raises :class:`LinearSolverError` on a singular matrix.

Threads: SuperLU runs on one. PARDISO runs on ``MKL_NUM_THREADS`` threads if that is set,
else ``OMP_NUM_THREADS``, else on one (:func:`pardiso_threads`); the count is applied around
each PARDISO call, so it holds inside a solve that limits the BLAS to one thread. One thread
is the default because it was the faster in whole solves on 2 cores (the deep cell 15.4 s
against 19.7 s on two; a factorization alone is faster on two above about 3e4 unknowns, but
the solve's many small calls are not).

Reproducibility: MKL's results can depend on the thread count and on the processor's code
path. Unless the environment sets ``MKL_CBWR``, the package puts MKL in its strict
conditional-numerical-reproducibility mode (``MKL_CBWR_AUTO | MKL_CBWR_STRICT``,
:data:`MKL_CBWR_MODE`) when it loads PARDISO, so that a solve gives the same bits on one
thread or on several (tests/test_backends.py). MKL accepts the mode only before its first
computation; if it refuses (MKL already used in the process), a ``RuntimeWarning`` says
so and PARDISO runs without it.
"""

from __future__ import annotations

import ctypes
import importlib.util
import os
import warnings
import weakref
import zlib
from collections import OrderedDict
from typing import Any, Protocol

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .._validate import InputError, check_choice

__all__ = [
    "DIRECT_BACKENDS",
    "MKL_CBWR_MODE",
    "AMG_THRESHOLD",
    "DEFAULT_BACKEND",
    "EXTRAS",
    "LinearSolverError",
    "Factorization",
    "Analyses",
    "factor",
    "factorize",
    "installed",
    "best_backend",
    "require",
    "pardiso_threads",
    "pardiso_thread_limit",
    "pattern_key",
    "same_pattern",
]

#: The direct backends, fastest first (benchmarks/bench_backends.py).
DIRECT_BACKENDS: tuple[str, ...] = ("pardiso", "superlu")

#: The backend of ``linear_solver="direct"`` and ``"auto"`` and of the AMG path's LU
#: fallback, whatever else is installed: SuperLU, whose results are the same bit for bit in
#: every process. PARDISO is taken when named (``linear_solver="pardiso"``), for its speed
#: (benchmarks/README.md, "bench_backends.py"); in MKL's strict reproducibility mode
#: (:data:`MKL_CBWR_MODE`) its results no longer depend on the thread count, but the
#: figures this package quotes were made with SuperLU and are not yet re-made with PARDISO.
DEFAULT_BACKEND = "superlu"

#: Size (unknowns) above which ``linear_solver="auto"`` gives a system to AMG rather than to
#: this backend, when ``Strategy.amg_threshold`` is None (the default). Measured on the
#: paper's cells (benchmarks/README.md, "bench_backends.py"): PARDISO on every level beat
#: AMG on every level in whole solves up to the largest, the d = 0.35 mm, H = 35 mm cell
#: (9.2e4 and 3.7e5 unknowns: 25-37 s against 56-58 s, with 1.7 GiB of memory against
#: 0.75), so its switch lies above the largest size measured; with SuperLU a Newton step
#: costs the same as with AMG at 1.8e4 unknowns and twice as much at 7.3e4.
AMG_THRESHOLD: dict[str, int] = {"pardiso": 400_000, "superlu": 40_000}

#: The optional extra (``pip install granular-fluidity[extra]``) that installs a backend.
EXTRAS: dict[str, str] = {"pardiso": "pardiso"}

#: Largest relative residual of the test-vector solve for a factorization to be kept.
CHECK_TOL = 1e-8


class LinearSolverError(RuntimeError):
    """A linear solve failed (singular matrix)."""


class Factorization(Protocol):
    """A factorized matrix: ``solve(b)`` applies its inverse; ``backend`` is the backend that
    factorized it (SuperLU where PARDISO's factorization failed its check);
    ``refactorizations`` counts the numerical factorizations its solves had to repeat
    (PARDISO's, see :class:`Analyses`)."""

    backend: str
    refactorizations: int

    def solve(self, b: np.ndarray) -> np.ndarray: ...


class _SuperLUFactor:
    """SuperLU's factorization as a :class:`Factorization`."""

    backend = "superlu"
    refactorizations = 0

    def __init__(self, lu: spla.SuperLU) -> None:
        self.lu = lu

    def solve(self, b: np.ndarray) -> np.ndarray:
        return self.lu.solve(b)


def _accurate(A: sp.spmatrix, solve: Any) -> bool:
    """Whether ``solve`` (a factorization of A) passes the test-vector check."""
    x = np.ones(A.shape[0])
    b = A @ x
    y = solve(b)
    return bool(
        np.all(np.isfinite(y)) and np.linalg.norm(A @ y - b) <= CHECK_TOL * np.linalg.norm(b)
    )


def factor(A: sp.spmatrix) -> spla.SuperLU:
    """Sparse LU of ``A`` by SuperLU. First with a minimum-degree ordering of A^T + A and
    diagonal pivoting (about half the fill of COLAMD on these matrices); if that breaks down
    or fails the test-vector check, COLAMD with partial pivoting. Raises
    :class:`LinearSolverError` if ``A`` is singular."""
    A = sp.csc_matrix(A)
    try:
        lu = spla.splu(
            A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True}
        )
        if _accurate(A, lu.solve):
            return lu
    except RuntimeError:
        pass
    try:
        return spla.splu(A)
    except RuntimeError as err:
        raise LinearSolverError(f"sparse LU failed: {err}") from err


def pattern_key(A: sp.csr_matrix) -> tuple:
    """Shape, number of stored entries, row pointers and a checksum of the column indices of
    a CSR matrix: what must match for a matrix to reuse another's analysis or coarsening."""
    return (A.shape, A.nnz, A.indptr.copy(), zlib.crc32(np.ascontiguousarray(A.indices).data))


def same_pattern(key: tuple, other: tuple) -> bool:
    """Whether two :func:`pattern_key` results are the same pattern."""
    return (
        key[0] == other[0]
        and key[1] == other[1]
        and key[3] == other[3]
        and np.array_equal(key[2], other[2])
    )


# --- PARDISO -------------------------------------------------------------------------------

_MKL: dict[str, Any] = {}  # the bound pardiso entry point and the MKL thread control

#: MKL's conditional-numerical-reproducibility mode set when PARDISO is loaded (module
#: docstring): ``MKL_CBWR_AUTO`` (2) with ``MKL_CBWR_STRICT`` (0x10000), the same bits
#: whatever the thread count. An ``MKL_CBWR`` environment variable takes precedence.
MKL_CBWR_MODE: int = 2 | 0x10000


def _reproducible_mode(lib: Any) -> None:
    """Put MKL in :data:`MKL_CBWR_MODE` unless ``MKL_CBWR`` is set; warn if MKL refuses."""
    if os.environ.get("MKL_CBWR", "").strip():
        return
    set_mode = lib.MKL_CBWR_Set  # the C entry point (the lower-case one is Fortran's)
    set_mode.argtypes = [ctypes.c_int]
    set_mode.restype = ctypes.c_int
    status = set_mode(MKL_CBWR_MODE)
    if status != 0:
        warnings.warn(
            f"MKL refused its reproducible mode (MKL_CBWR_Set returned {status}): PARDISO's "
            "results may depend on the thread count; set MKL_CBWR=AUTO,STRICT before MKL loads",
            RuntimeWarning,
            stacklevel=3,
        )


def _mkl() -> dict[str, Any]:
    """MKL's ``pardiso`` (located by pypardiso) with its argument types, loaded once.
    Raises ImportError or OSError if pypardiso or MKL is missing."""
    import pypardiso  # an ImportError here (or a None entry in sys.modules) means absent

    if not _MKL:
        lib = pypardiso.PyPardisoSolver().libmkl
        _reproducible_mode(lib)
        fn = lib.pardiso
        i32 = ctypes.POINTER(ctypes.c_int32)
        ptr = ctypes.c_void_p
        # pt maxfct mnum mtype phase n a ia ja perm nrhs iparm msglvl b x error
        fn.argtypes = [ptr, i32, i32, i32, i32, i32, ptr, ptr, ptr, ptr, i32, ptr, i32, ptr, ptr]
        fn.argtypes += [i32]
        fn.restype = None
        from threadpoolctl import ThreadpoolController

        _MKL["pardiso"] = fn
        _MKL["threads"] = ThreadpoolController().select(internal_api="mkl")
    return _MKL


def pardiso_threads() -> int:
    """Threads of a PARDISO call: ``MKL_NUM_THREADS`` if set, else ``OMP_NUM_THREADS``, else
    1 (see the module docstring). A set variable must be a positive integer (an
    ``OMP_NUM_THREADS`` list such as ``"2,1"`` counts by its first entry)."""
    for name in ("MKL_NUM_THREADS", "OMP_NUM_THREADS"):
        text = os.environ.get(name, "").strip()
        if text:
            first = text.split(",")[0].strip()
            if not first.isdigit() or int(first) < 1:
                raise InputError(f"{name} must be a positive integer, got {text!r}")
            return int(first)
    return 1


def pardiso_thread_limit() -> Any:
    """A context in which MKL (so PARDISO) runs on :func:`pardiso_threads` threads, whatever
    limit the caller's solve set on the BLAS (threadpoolctl's limit on MKL, restored on
    exit). Loads MKL."""
    return _mkl()["threads"].limit(limits=pardiso_threads())


#: PARDISO's matrix type: real and nonsymmetric.
_REAL_NONSYMMETRIC = 11


def _iparm() -> np.ndarray:
    """PARDISO's control parameters (0-based here; the manual numbers them from 1)."""
    iparm = np.zeros(64, dtype=np.int32)
    iparm[0] = 1  # these values, not MKL's defaults
    iparm[1] = 2  # METIS nested-dissection ordering
    iparm[7] = 0  # iterative refinement (2 steps) only where a pivot was perturbed
    iparm[9] = 13  # perturb pivots below 1e-13 times the norm
    iparm[10] = 1  # scaling ...
    iparm[12] = 1  # ... and maximum-weight matching (nonsymmetric matrices)
    iparm[34] = 1  # zero-based indices (scipy's CSR arrays as they are)
    return iparm


class _Analysis:
    """One PARDISO handle: the analysis of a pattern and the numerical factorization of at
    most one matrix of it at a time (``owner``, the token of the :class:`_PardisoFactor`
    whose values it holds). Its MKL memory is released when the handle is dropped."""

    def __init__(self, A: sp.csr_matrix, key: tuple) -> None:
        self.key = key
        self.n = A.shape[0]
        self.pt = np.zeros(64, dtype=np.int64)
        self.iparm = _iparm()
        self.owner: int | None = None
        self.perturbed_pivots = 0  # of the last numerical factorization
        self.indptr = A.indptr.astype(np.int32)
        self.indices = A.indices.astype(np.int32)
        self._call(11, A.data)
        weakref.finalize(self, _release, self.pt, self.iparm, self.n, -1)

    def _call(self, phase: int, data: np.ndarray, b: np.ndarray | None = None) -> np.ndarray:
        return _pardiso(self.pt, self.iparm, phase, self.n, data, self.indptr, self.indices, b)

    def factorize(self, data: np.ndarray, token: int) -> None:
        """Numerical factorization of the matrix with values ``data`` (this pattern's)."""
        self.owner = token
        self._call(22, data)
        self.perturbed_pivots = int(self.iparm[13])

    def solve(self, data: np.ndarray, b: np.ndarray) -> np.ndarray:
        return self._call(33, data, b)

    def release_factors(self, token: int) -> None:
        """Free the numerical factors if they are still ``token``'s (keeps the analysis)."""
        if self.owner == token:
            self.owner = None
            _release(self.pt, self.iparm, self.n, 0)


def _pardiso(
    pt: np.ndarray,
    iparm: np.ndarray,
    phase: int,
    n: int,
    data: np.ndarray,
    indptr: np.ndarray,
    indices: np.ndarray,
    b: np.ndarray | None = None,
) -> np.ndarray:
    """One call of MKL's ``pardiso`` on a CSR matrix (one factorization slot, one
    right-hand side), on :func:`pardiso_threads` threads; raises :class:`LinearSolverError`
    with PARDISO's error code."""
    mkl = _mkl()
    rhs = np.zeros(n) if b is None else np.ascontiguousarray(b, dtype=float)
    x = np.zeros(n)
    err = ctypes.c_int32(0)

    def i32(v: int) -> Any:
        return ctypes.byref(ctypes.c_int32(v))

    with pardiso_thread_limit():
        mkl["pardiso"](
            pt.ctypes.data,
            i32(1),
            i32(1),
            i32(_REAL_NONSYMMETRIC),
            i32(phase),
            i32(n),
            data.ctypes.data,
            indptr.ctypes.data,
            indices.ctypes.data,
            None,
            i32(1),
            iparm.ctypes.data,
            i32(0),
            rhs.ctypes.data,
            x.ctypes.data,
            ctypes.byref(err),
        )
    if err.value != 0:
        raise LinearSolverError(f"PARDISO failed in phase {phase} with error {err.value}")
    return x


def _release(pt: np.ndarray, iparm: np.ndarray, n: int, phase: int) -> None:
    """Release a handle's factors (phase 0) or all its memory (phase -1)."""
    if np.any(pt) and _MKL:
        idx = np.zeros(1, dtype=np.int32)
        _pardiso(pt, iparm, phase, 0, np.zeros(1), idx, idx)


class _PardisoFactor:
    """A matrix factorized on a kept analysis. If another matrix has taken the handle's
    factors since (the handle holds one matrix's), the next solve factorizes this one again
    (counted in ``refactorizations``); its factors are released when it is dropped."""

    backend = "pardiso"
    _tokens = 0

    def __init__(self, A: sp.csr_matrix, analysis: _Analysis) -> None:
        _PardisoFactor._tokens += 1
        self.token = _PardisoFactor._tokens
        self.analysis = analysis
        self.data = A.data
        self.refactorizations = 0
        analysis.factorize(self.data, self.token)
        weakref.finalize(self, analysis.release_factors, self.token)

    def solve(self, b: np.ndarray) -> np.ndarray:
        if self.analysis.owner != self.token:
            self.refactorizations += 1
            self.analysis.factorize(self.data, self.token)
        return self.analysis.solve(self.data, b)


class Analyses:
    """The PARDISO analyses kept across the matrices of one nonlinear solve, one per
    sparsity pattern, the ``max_patterns`` (>= 1) most recently used (a coupled solve uses
    three: the coupled matrix and the two blocks of its Picard sweeps). A dropped analysis's
    memory is released once no factorization uses it."""

    def __init__(self, max_patterns: int = 3) -> None:
        self.max_patterns = max_patterns
        self._kept: OrderedDict[int, _Analysis] = OrderedDict()
        self.analyses = 0  # symbolic analyses done (the rest of the factorizations reused one)

    def get(self, A: sp.csr_matrix, fresh: bool = False) -> _Analysis:
        """The analysis of ``A``'s pattern: a kept one, or (if none, or ``fresh``) a new one."""
        key = pattern_key(A)
        for k, an in list(self._kept.items()):
            if same_pattern(an.key, key):
                del self._kept[k]
                if not fresh:
                    self._kept[k] = an  # most recently used last
                    return an
        an = _Analysis(A, key)
        self.analyses += 1
        self._kept[id(an)] = an
        while len(self._kept) > self.max_patterns:
            self._kept.popitem(last=False)
        return an


def _csr(A: sp.spmatrix) -> sp.csr_matrix:
    """A as CSR with sorted indices and float64 values (a copy where that changes A)."""
    A = sp.csr_matrix(A, dtype=float)
    if not A.has_sorted_indices:
        A = A.copy()
        A.sort_indices()
    return A


def _pardiso_factor(A: sp.spmatrix, analyses: Analyses | None) -> Factorization:
    """PARDISO's factorization of A (on a kept analysis where ``analyses`` has one), checked;
    SuperLU's where PARDISO's fails twice."""
    A = _csr(A)
    if A.shape[0] > 0 and np.all(np.diff(A.indptr) > 0):  # an empty row: singular
        kept = analyses if analyses is not None else Analyses(max_patterns=1)
        for fresh in (False, True):
            try:
                f = _PardisoFactor(A, kept.get(A, fresh=fresh))
                # a perturbed pivot may hide a singular matrix (the test vector's right-hand
                # side is in the range of A): SuperLU decides those
                if f.analysis.perturbed_pivots == 0 and _accurate(A, f.solve):
                    return f
            except LinearSolverError:
                pass
    return _SuperLUFactor(factor(A))


def installed(backend: str) -> bool:
    """Whether the direct backend ``backend`` (one of :data:`DIRECT_BACKENDS`) is installed
    (its package importable; PARDISO's MKL is loaded at its first factorization)."""
    check_choice("backend", backend, DIRECT_BACKENDS)
    if backend == "superlu":
        return True
    # whether pypardiso can be imported, without importing it (it loads MKL, about 1 s)
    try:
        return importlib.util.find_spec("pypardiso") is not None
    except (ImportError, ValueError):  # ValueError: a None entry in sys.modules
        return False


def best_backend() -> str:
    """The fastest installed direct backend (the first of :data:`DIRECT_BACKENDS`)."""
    return next(b for b in DIRECT_BACKENDS if installed(b))


def require(backend: str) -> str:
    """``backend`` if it is installed; raises :class:`InputError` naming the extra that
    installs it otherwise."""
    if not installed(backend):
        raise InputError(
            f"linear_solver={backend!r} needs a package that is not installed: "
            f"pip install granular-fluidity[{EXTRAS[backend]}]"
        )
    return backend


def factorize(
    A: sp.spmatrix, backend: str = "superlu", analyses: Analyses | None = None
) -> Factorization:
    """The checked factorization of ``A`` by ``backend`` (one of :data:`DIRECT_BACKENDS`,
    installed); ``analyses`` keeps PARDISO's analyses across the matrices of a solve.
    Raises :class:`LinearSolverError` if ``A`` is singular."""
    if require(backend) == "pardiso":
        return _pardiso_factor(A, analyses)
    return _SuperLUFactor(factor(A))
