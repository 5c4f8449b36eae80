"""Parameter sweeps over split-bottom cells, and the scaling of the shear-band width.

:func:`sweep` runs a list of :func:`~granular_fluidity.solve_split_bottom` cases, in parallel
(a local process pool, or a ``dask.distributed`` client), writes each result to its own JSON
file as soon as it is known and resumes from those files when run again::

    from granular_fluidity.analysis import scaling_fit, sweep, table_cases
    records = sweep(table_cases(), "out/table")       # the shallow table, 25 cases
    print(scaling_fit(records)["all"])                 # W/d ~ (H/d)^alpha

Files and ids
    Each case is a dict of keyword arguments of ``solve_split_bottom`` (SI units), e.g.
    ``{"H": 0.02, "d": 0.0012, "h": 0.0006, "form": "pnas2013"}``. ``options`` and
    ``material`` may be given as :class:`~granular_fluidity.SolverOptions` /
    :class:`~granular_fluidity.Material` or as dicts of their fields. The case (merged over
    ``solve_kwargs``) is normalized to JSON (numbers as floats, ``options`` as its non-default
    fields, ``material`` as all its fields) and its id is the first 16 hex digits of the SHA-256
    of that JSON with sorted keys (:func:`case_id`). The result goes to ``<out_dir>/<id>.json``.

Interruption
    Every file is written atomically (a temporary file in the same directory, ``fsync``,
    ``os.replace``), so a file either holds a complete record or does not exist; a killed
    sweep (Ctrl-C, SIGTERM, SIGKILL) loses at most the cases that were being solved, and the
    next call skips every case whose file parses. Stray ``.<id>.json.*.tmp`` files left by a
    SIGKILL are ignored.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import dataclasses
import hashlib
import inspect
import json
import math
import multiprocessing
import numbers
import os
import signal
import sys
import tempfile
import threading
import time
import uuid
import warnings
from collections.abc import Callable, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from ._validate import check_bool, check_choice, check_int, check_positive, check_real
from .api import check_cell_args, solve_split_bottom, split_bottom_args
from .materials import GRAVITY, Material
from .rheology import FORMS
from .solution import to_jsonable
from .solver import SolverError, SolverOptions

__all__ = ["sweep", "case_id", "table_cases", "fit_power_law", "scaling_fit"]

# a case is solve_split_bottom's keyword arguments, less the warm start (a Solution, which the
# sweep itself passes between neighbouring cases: see ``warm_start``)
_PARAMS = {
    k: p for k, p in inspect.signature(solve_split_bottom).parameters.items() if k != "start"
}
#: Keys of a case dict: the keyword arguments of solve_split_bottom (but ``start``).
CASE_KEYS: tuple[str, ...] = tuple(_PARAMS)
_REQUIRED = tuple(k for k, p in _PARAMS.items() if p.default is inspect.Parameter.empty)
_OPTION_DEFAULTS = {f.name: f.default for f in dataclasses.fields(SolverOptions)}


# ------------------------------------------------------------------------- cases and ids
def _check_case_inputs(kw: dict) -> None:
    """The checks solve_split_bottom makes before solving, so that a bad case is refused
    before any case of the sweep is solved (the solve repeats them)."""
    bound = inspect.signature(solve_split_bottom).bind(**kw)
    bound.apply_defaults()
    a = bound.arguments
    cell, guards = split_bottom_args(
        a["H"],
        a["d"],
        Ri=a["Ri"],
        Rs=a["Rs"],
        Ro=a["Ro"],
        Omega=a["Omega"],
        surcharge=a["surcharge"],
        fluidity_floor=a["fluidity_floor"],
        grad_eps=a["grad_eps"],
    )
    check_cell_args(cell, a["d"], a["material"], a["form"], a["h"], guards, a["options"], GRAVITY)


def _as_objects(case: Mapping) -> dict:
    """Keyword arguments for solve_split_bottom: dict-valued options/material become objects."""
    kw = dict(case)
    if isinstance(kw.get("options"), Mapping):
        kw["options"] = SolverOptions(**kw["options"])
    if isinstance(kw.get("material"), Mapping):
        kw["material"] = Material(**kw["material"])
    return kw


def _jsonable_number(v, keep_int: bool = False):
    """Python scalar for JSON: reals become floats (so 1 and 1.0 give the same id), except
    integers when ``keep_int`` (the integer fields of SolverOptions)."""
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, (bool, str)) or v is None:
        return v
    if isinstance(v, numbers.Integral) and keep_int:
        return int(v)
    if isinstance(v, numbers.Real):
        return float(v)
    return v


def _normalize(case: Mapping, where: str = "case") -> dict:
    """Validate a case and return its JSON form (see the module docstring)."""
    if not isinstance(case, Mapping):
        raise TypeError(
            f"{where} must be a dict of solve_split_bottom keyword arguments, got "
            f"{type(case).__name__}"
        )
    unknown = [k for k in case if k not in _PARAMS]
    if unknown:
        raise TypeError(
            f"{where}: unknown key(s) {', '.join(map(repr, unknown))}; a case takes "
            f"the keyword arguments of solve_split_bottom: {', '.join(CASE_KEYS)}"
        )
    missing = [k for k in _REQUIRED if k not in case]
    if missing:
        raise TypeError(f"{where}: missing key(s) {', '.join(map(repr, missing))}")
    try:
        kw = _as_objects(case)
        _check_case_inputs(kw)
    except (ValueError, TypeError) as err:
        raise type(err)(f"{where}: {err}") from None
    out = {}
    for k, v in kw.items():
        if k == "options":
            v = (
                None
                if v is None
                else {
                    f: _jsonable_number(getattr(v, f), keep_int=True)
                    for f, dflt in _OPTION_DEFAULTS.items()
                    if getattr(v, f) != dflt
                }
            )
        elif k == "material":
            v = {f.name: _jsonable_number(getattr(v, f.name)) for f in dataclasses.fields(v)}
        else:
            v = _jsonable_number(v)
        out[k] = v
    return out


def _id_of(norm: dict) -> str:
    text = json.dumps(norm, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def case_id(case: Mapping, solve_kwargs: Mapping | None = None) -> str:
    """The stable id of ``case`` (merged over ``solve_kwargs``), as used for its file name."""
    merged = {**(solve_kwargs or {}), **case} if isinstance(case, Mapping) else case
    return _id_of(_normalize(merged))  # a case that is not a dict: _normalize's TypeError


# ------------------------------------------------------------------------- one case
def _reset_peak_memory() -> bool:
    """Reset this process's peak resident memory (Linux: ``/proc/self/clear_refs``, "5"), so
    the next reading is the peak of one case. False where that is not possible."""
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
        return True
    except OSError:
        return False


def _peak_memory_mib() -> float:
    """Peak resident memory of this process in MiB (``VmHWM`` on Linux, else ``ru_maxrss``)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    import resource

    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 2.0**20 if sys.platform == "darwin" else peak / 1024.0


def _solve_case(case: dict, cid: str) -> dict:
    """Solve one normalized case; a SolverError becomes a record with converged False.

    The record's ``peak_rss_MiB`` is the solving process's peak resident memory during the
    case where the OS lets the peak be reset (Linux); elsewhere it is the process's peak so
    far, an upper bound (``peak_rss_is_per_case`` says which)."""
    return _solve_from(case, cid)[0]


def _solve_chain(chain: list) -> list:
    """Solve the ``[(cid, case), ...]`` of one warm-start chain in order, each case from the
    previous one's converged solution (the first, and any case after a failed one, cold).
    Returns ``[(cid, record), ...]``; each record's ``start_from`` names its start."""
    out, prev = [], None
    for cid, case in chain:
        rec, sol = _solve_from(case, cid, prev)
        out.append((cid, rec))
        prev = (cid, sol) if sol is not None and sol.converged else None
    return out


def _solve_from(case: dict, cid: str, prev: tuple | None = None) -> tuple:
    """``(record, Solution or None)`` of one case, warm-started from ``prev = (cid, Solution)``
    if given; the record's ``start_from`` is that cid, or None for a cold start."""
    import granular_fluidity

    per_case = _reset_peak_memory()
    t0 = time.perf_counter()
    sol = None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        warnings.filterwarnings("ignore", category=DeprecationWarning)
        try:
            sol = solve_split_bottom(**_as_objects(case), start=None if prev is None else prev[1])
        except SolverError as err:
            rec = {
                "converged": False,
                "message": str(err),
                "error": "SolverError",
                "iterations": len(err.history),
                "wall_time_s": time.perf_counter() - t0,
                "R_c_m": None,
                "W_m": None,
            }
        else:
            try:
                rec = sol.to_dict()
            except Exception as err:  # the fit of Eq. 5 failed: keep the solve's outcome
                rec = {
                    "converged": sol.converged,
                    "message": sol.message,
                    "iterations": sol.iterations,
                    "wall_time_s": sol.wall_time,
                    "nodes": int(sol.disc.N),
                    "residual_history": sol.residual_history,
                    **sol.params,
                    "R_c_m": None,
                    "W_m": None,
                    "fit_error": f"{type(err).__name__}: {err}",
                }
    seen = []
    for w in caught:
        text = f"{w.category.__name__}: {w.message}"
        if text not in seen:
            seen.append(text)
    rec.update({"peak_rss_MiB": _peak_memory_mib(), "peak_rss_is_per_case": per_case})
    out = {
        "case_id": cid,
        **rec,
        "case": case,
        "warnings": seen[:20],
        "start_from": None if prev is None else prev[0],
        "granular_fluidity_version": granular_fluidity.__version__,
    }
    return json.loads(json.dumps(to_jsonable(out), allow_nan=False)), sol


# ------------------------------------------------------------------------- files
def _atomic_write_json(path: Path, obj) -> None:
    text = json.dumps(obj, indent=1, allow_nan=False)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    try:  # make the rename itself durable
        dfd = os.open(path.parent, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(dfd)
    except OSError:
        pass
    finally:
        os.close(dfd)


def _load(path: Path, cid: str) -> dict | None:
    """The record in ``path`` if it exists, parses and belongs to ``cid``; else None."""
    try:
        with open(path) as fh:
            rec = json.load(fh)
    except (OSError, ValueError):
        return None
    if not isinstance(rec, dict) or rec.get("case_id") != cid or "converged" not in rec:
        return None
    return rec


# ------------------------------------------------------------------------- back ends
@contextmanager
def _sigterm_as_exit():
    """While sweeping, SIGTERM unwinds like Ctrl-C (workers are stopped, temp files removed).
    Only installed from the main thread and when nobody else handles SIGTERM."""
    if (
        threading.current_thread() is not threading.main_thread()
        or signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL
    ):
        yield
        return

    def handler(signum, frame):
        raise SystemExit(128 + signum)

    signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _watch_parent(parent_pid: int) -> None:
    """Pool worker initializer: exit when the sweeping process dies (e.g. SIGKILL), instead of
    solving on as an orphan."""
    ppid = os.getppid()

    def watch():
        while True:
            time.sleep(0.5)
            try:
                os.kill(parent_pid, 0)
                alive = os.getppid() == ppid
            except ProcessLookupError:
                alive = False
            except PermissionError:
                alive = True
            if not alive:
                os._exit(70)

    threading.Thread(target=watch, name="granular-fluidity-watch-parent", daemon=True).start()


def _mp_context():
    methods = multiprocessing.get_all_start_methods()
    # not "fork": the sweeping process may run threads (dask, a GUI) that fork would copy
    return multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")


def _chains(todo: list) -> list:
    """The warm-start chains of ``todo = [(cid, case), ...]``: the cases that differ only in
    ``H`` (all other normalized inputs equal), each chain sorted by increasing ``H``; chains in
    the order of their first case in ``todo``. Depends on the cases only, never on timing."""
    groups: dict[str, list] = {}
    for cid, case in todo:
        key = json.dumps({k: v for k, v in case.items() if k != "H"}, sort_keys=True)
        groups.setdefault(key, []).append((cid, case))
    return [sorted(g, key=lambda item: item[1]["H"]) for g in groups.values()]


def _jobs(todo: list, warm_start: bool) -> list:
    """``(function, args, label)`` per unit of work: one case, or one warm-start chain."""
    if not warm_start:
        return [(_solve_case, (case, cid), cid) for cid, case in todo]
    return [(_solve_chain, (chain,), f"chain-{chain[0][0]}") for chain in _chains(todo)]


def _deliver(result, finish) -> None:
    """Pass a job's result (a record, or a chain's ``[(cid, record), ...]``) to ``finish``."""
    if isinstance(result, list):
        for cid, rec in result:
            finish(cid, rec)
    else:
        finish(result["case_id"], result)


def _run_serial(jobs, finish):
    for fn, args, _ in jobs:
        _deliver(fn(*args), finish)


def _run_pool(jobs, finish, workers: int):
    ex = cf.ProcessPoolExecutor(
        max_workers=workers,
        mp_context=_mp_context(),
        initializer=_watch_parent,
        initargs=(os.getpid(),),
    )
    try:
        futs = [ex.submit(fn, *args) for fn, args, _ in jobs]
        for fut in cf.as_completed(futs):
            _deliver(fut.result(), finish)
    except BaseException as err:
        procs = list((getattr(ex, "_processes", None) or {}).values())
        ex.shutdown(wait=False, cancel_futures=True)
        if not isinstance(err, Exception):  # interrupted: do not wait for the cases in flight
            for p in procs:
                with contextlib.suppress(Exception):
                    p.terminate()
            for p in procs:
                with contextlib.suppress(Exception):
                    p.join(timeout=5)
        raise
    ex.shutdown(wait=True)


def _run_dask(client, jobs, finish):
    try:
        from distributed import as_completed
    except ImportError as err:  # pragma: no cover - depends on the optional extra
        raise ImportError(
            "sweep(client=...) needs dask.distributed; install the 'dask' extra "
            "(pip install 'granular-fluidity[dask]')"
        ) from err
    tag = uuid.uuid4().hex[:8]
    futs = [
        client.submit(fn, *args, key=f"granular-fluidity-{label}-{tag}") for fn, args, label in jobs
    ]
    try:
        for fut in as_completed(futs):
            _deliver(fut.result(), finish)
    except BaseException:
        client.cancel(futs)
        raise


# ------------------------------------------------------------------------- sweep
def sweep(
    cases: Sequence[Mapping],
    out_dir: str | os.PathLike,
    *,
    workers: int | None = None,
    client=None,
    progress: Callable[[int, int, dict], object] | None = None,
    solve_kwargs: Mapping | None = None,
    warm_start: bool = False,
) -> list[dict]:
    """Solve every case with :func:`~granular_fluidity.solve_split_bottom`, one JSON file each.

    Parameters
    ----------
    cases : list of dict
        Keyword arguments of ``solve_split_bottom`` per case (SI units), e.g.
        ``{"H": 0.02, "d": 0.0012, "h": 0.0006, "form": "pnas2013"}``. All cases are
        validated before any is solved (``ValueError``/``TypeError`` naming the case index and
        the parameter). Identical cases are solved once.
    out_dir : path
        Directory of the result files ``<case_id>.json`` (created if needed). A case whose
        file exists and parses is not solved again (resume).
    workers : int, optional
        Number of worker processes of the local pool (default ``os.cpu_count()``, at most
        one per case to solve); 1 solves in this process, one case after another. Ignored
        when ``client`` is given. The pool starts its workers with the "forkserver" method
        ("spawn" where there is none), so a script must call ``sweep`` under
        ``if __name__ == "__main__":``. Workers exit by themselves if this process dies.
    client : dask.distributed.Client, optional
        Submit the cases to this client instead (dask is imported only then). The results
        come back to this process, which writes the files, so ``out_dir`` need not be shared.
    progress : callable, optional
        ``progress(done, total, record)`` after each case is finished or found on disk
        (``total`` counts distinct cases).
    solve_kwargs : dict, optional
        Keyword arguments common to all cases; a case's own keys take precedence. They are
        part of each case (and of its id).
    warm_start : bool
        Start each case from an already solved neighbour (default False: every case cold).
        The cases to solve that differ only in ``H`` form a chain, solved in order of
        increasing ``H`` by one worker, each case from the previous one's converged solution
        (:func:`~granular_fluidity.api.neighbour_start`); the first case of a chain, and a case
        after a failed one, start cold. Chains depend only on the cases (never on which worker
        finishes first), so a serial and a parallel sweep give identical records; each
        record's ``start_from`` is the id of the case it started from (None: cold). The answer
        is a cold start's to the Newton tolerance. A case found on disk is not solved again,
        so on a resumed sweep the next case of its chain starts cold. A chain's records are
        written when the whole chain is done, and a chain is the unit of parallel work.

    Returns
    -------
    list of dict
        One record per case, in the order of ``cases``: ``case_id``, ``Solution.to_dict()``
        (``converged``, ``message``, ``iterations``, ``R_c_m``, ``W_m``, ...), ``case`` (the
        normalized inputs), ``warnings``, ``start_from`` (see ``warm_start``) and
        ``granular_fluidity_version``. Non-finite numbers
        are stored as None. A solve that raises ``SolverError`` gives ``converged`` False,
        its message, ``"error": "SolverError"`` and ``R_c_m = W_m = None``; other exceptions
        propagate (the cases already finished stay on disk).
    """
    if isinstance(cases, (Mapping, str, bytes)):
        raise TypeError(f"cases must be a list of dicts, got {type(cases).__name__}")
    cases = list(cases)
    if solve_kwargs is not None and not isinstance(solve_kwargs, Mapping):
        raise TypeError(f"solve_kwargs must be a dict, got {type(solve_kwargs).__name__}")
    if workers is not None:
        workers = check_int("workers", workers, 1)
    warm_start = check_bool("warm_start", warm_start)
    if progress is not None and not callable(progress):
        raise TypeError(f"progress must be callable, got {type(progress).__name__}")
    if client is not None and not callable(getattr(client, "submit", None)):
        raise TypeError(f"client must be a dask.distributed.Client, got {type(client).__name__}")
    common = dict(solve_kwargs or {})
    ids: list[str] = []
    norm: dict[str, dict] = {}
    for i, case in enumerate(cases):
        if not isinstance(case, Mapping):
            raise TypeError(
                f"cases[{i}] must be a dict of solve_split_bottom keyword arguments, "
                f"got {type(case).__name__}"
            )
        nc = _normalize({**common, **case}, f"cases[{i}]")
        cid = _id_of(nc)
        ids.append(cid)
        norm.setdefault(cid, nc)

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    total = len(norm)
    records: dict[str, dict] = {}

    def finish(cid: str, rec: dict, write: bool = True) -> None:
        if write:
            _atomic_write_json(out / f"{cid}.json", rec)
        records[cid] = rec
        if progress is not None:
            progress(len(records), total, rec)

    todo = []
    for cid, nc in norm.items():
        rec = _load(out / f"{cid}.json", cid)
        if rec is None:
            todo.append((cid, nc))
        else:
            finish(cid, rec, write=False)

    if todo:
        jobs = _jobs(todo, warm_start)
        nproc = min(workers or os.cpu_count() or 1, len(jobs))
        with _sigterm_as_exit():
            if client is not None:
                _run_dask(client, jobs, finish)
            elif nproc == 1:
                _run_serial(jobs, finish)
            else:
                _run_pool(jobs, finish, nproc)
    return [records[cid] for cid in ids]


# ------------------------------------------------------------------------- the table
def table_cases(
    d_mm: Sequence[float] = (0.35, 0.8, 1.2, 2.2),
    H_mm: Sequence[float] = (5, 10, 15, 20, 25, 30, 35),
    h_over_d: float = 0.5,
    form: str = "pnas2013",
) -> list[dict]:
    """The shallow split-bottom table as :func:`sweep` cases (SI units): every
    ``(d, H)`` with ``H/d >= 5``, element size ``h = h_over_d * d``. The defaults give the
    25 cases of ``benchmarks/run_table.py``."""
    ds = [check_positive("d_mm", v, unit="mm") for v in _seq("d_mm", d_mm)]
    Hs = [check_positive("H_mm", v, unit="mm") for v in _seq("H_mm", H_mm)]
    h_over_d = check_positive("h_over_d", h_over_d)
    check_choice("form", form, FORMS)
    return [
        {"H": H / 1000.0, "d": d / 1000.0, "h": h_over_d * d / 1000.0, "form": form}
        for d in ds
        for H in Hs
        if H >= 5.0 * d * (1.0 - 1e-12)
    ]


def _seq(name: str, value) -> list:
    if isinstance(value, (str, bytes)) or not isinstance(value, (Sequence, np.ndarray)):
        raise TypeError(f"{name} must be a sequence of numbers, got {type(value).__name__}")
    return list(value)


# ------------------------------------------------------------------------- scaling
def fit_power_law(x, y) -> tuple[float, float]:
    """Least-squares fit of ``y = prefactor * x**alpha`` in log-log; returns
    ``(alpha, prefactor)``. ``x`` and ``y`` are positive and finite, of the same length,
    with at least two distinct ``x``."""
    xa = np.asarray([check_real("x", v) for v in _seq("x", x)], dtype=float)
    ya = np.asarray([check_real("y", v) for v in _seq("y", y)], dtype=float)
    if xa.size != ya.size:
        raise ValueError(f"x and y must have the same length, got {xa.size} and {ya.size}")
    for name, a in (("x", xa), ("y", ya)):
        if np.any(a <= 0):
            raise ValueError(f"{name} must be > 0 for a log-log fit, got {a[a <= 0][0]!r}")
    if np.unique(xa).size < 2:
        raise ValueError(f"x must have at least two distinct values, got {xa.tolist()!r}")
    alpha, logc = np.polyfit(np.log(xa), np.log(ya), 1)
    return float(alpha), float(np.exp(logc))


def _fit_group(points: list[tuple[float, float]]) -> dict:
    x = [p[0] for p in points]
    y = [p[1] for p in points]
    if len(set(x)) < 2:
        return {"alpha": None, "prefactor": None, "n": len(points)}
    alpha, pref = fit_power_law(x, y)
    return {"alpha": alpha, "prefactor": pref, "n": len(points)}


def scaling_fit(records: Sequence[Mapping]) -> dict:
    """Fit ``W/d = prefactor (H/d)^alpha`` over the converged records of :func:`sweep`.

    Returns ``{"per_d": {d_m: fit}, "all": fit}`` where each fit is
    ``{"alpha", "prefactor", "n"}`` (``alpha`` and ``prefactor`` None when fewer than two
    distinct H/d are available). Records that did not converge, or lack a positive finite
    ``W_m``, ``H_m`` or ``d_m``, are left out."""
    groups: dict[float, list] = {}
    pooled = []
    for rec in records:
        if not isinstance(rec, Mapping):
            raise TypeError(f"records must be dicts, got {type(rec).__name__}")
        if rec.get("converged") is not True:
            continue
        try:
            d, H, W = (float(rec[k]) for k in ("d_m", "H_m", "W_m"))
        except (KeyError, TypeError, ValueError):
            continue
        if not all(math.isfinite(v) and v > 0 for v in (d, H, W)):
            continue
        groups.setdefault(d, []).append((H / d, W / d))
        pooled.append((H / d, W / d))
    return {
        "per_d": {d: _fit_group(pts) for d, pts in sorted(groups.items())},
        "all": _fit_group(pooled),
    }
