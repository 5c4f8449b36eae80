"""Parameter sweeps over split-bottom and mesh cells, and the scaling of the shear-band width.

:func:`sweep` runs a list of :func:`~granular_fluidity.solve_split_bottom` cases and mesh-cell
cases (the tables of a case file, :mod:`granular_fluidity.workflows.case_file`), in parallel (a local
process pool, or a ``dask.distributed`` client), writes each result to its own JSON file as
soon as it is known and resumes from those files when run again::

    from granular_fluidity.workflows.sweep import scaling_fit, sweep, table_cases
    records = sweep(table_cases(), "out/table")       # the shallow table, 25 cases
    print(scaling_fit(records)["all"])                 # W/d ~ (H/d)^alpha

Files and ids
    A split-bottom case is a dict of keyword arguments of ``solve_split_bottom`` (SI units), e.g.
    ``{"H": 0.02, "d": 0.0012, "h": 0.0006, "form": "pnas2013"}``. ``options`` and
    ``material`` may be given as :class:`~granular_fluidity.SolverOptions` /
    :class:`~granular_fluidity.Material` or as dicts of their fields. The case (merged over
    ``solve_kwargs``) is normalized to JSON (numbers as floats, ``options`` as its non-default
    fields, ``material`` as all its fields) and its id is the first 16 hex digits of the SHA-256
    of that JSON with sorted keys (:func:`case_id`). The result goes to ``<out_dir>/<id>.json``.

Mesh cases
    A dict with a ``"mesh"`` table (or any of ``"boundaries"``, ``"solve"``, ``"output"``) is
    a mesh case: the tables of a case file, e.g. ``{"mesh": {"shape": "disk_split_bottom",
    "H": 0.02, "Rs": 0.04, "Ro": 0.06, "h": 0.004}, "material": {"d": 0.0022}, "solve":
    {"element": "P1"}, "output": {"points": [[0.0, 0.02]]}}``, checked by
    :func:`~granular_fluidity.workflows.case_file.case_from_dict` with its errors
    (:class:`~granular_fluidity.InputError` naming the section and the key) and solved by
    :func:`~granular_fluidity.workflows.case_file.solve_case`. ``[output]`` takes ``erf_fit`` and
    ``points`` only (the sweep writes the records). Its id hashes
    :func:`~granular_fluidity.workflows.case_file.normalize_case` of the case; a mesh file enters it by
    the SHA-256 of its bytes, not by its path (an edited file is a new case, a moved or
    copied one the same case; the record's ``case`` holds the absolute path and, as ``[mesh]
    sha256``, the content it was solved with). Relative mesh-file paths are relative to the
    current directory. Mesh cases take no ``solve_kwargs`` and no warm start (they are solved
    cold; ``warm_start=True`` with one among the cases is a ValueError).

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
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from types import FrameType
from typing import Any

import numpy as np

from .._validate import (
    InputError,
    check_bool,
    check_choice,
    check_int,
    check_positive,
    check_real,
)
from ..flows.split_bottom import check_cell_args, solve_split_bottom, split_bottom_args
from ..model.materials import GRAVITY, Material
from ..model.rheology import FORMS
from ..numerics.newton import SolverError
from ..results.solution import Solution, to_jsonable
from ..solve.options import SolverOptions
from .case_file import Case, _mesh_info, case_from_dict, case_summary, normalize_case, solve_case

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
#: A case dict with any of these keys is a mesh case (the tables of a case file); no
#: keyword argument of solve_split_bottom has these names.
MESH_CASE_KEYS: tuple[str, ...] = ("mesh", "boundaries", "solve", "output")
assert not set(MESH_CASE_KEYS) & set(_PARAMS)
_MESH_KWARGS = (
    "solve_kwargs apply to split-bottom cases only; give a mesh case's settings in its own "
    "tables ([material], [solve], [solve.options], [solve.guards])"
)
# a unit of work: (function, arguments, label)
_Job = tuple[Callable[..., Any], tuple[Any, ...], str]


# ------------------------------------------------------------------------- cases and ids
def _check_case_inputs(kw: Mapping[str, Any]) -> None:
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
        split_width=a["split_width"],
    )
    check_cell_args(cell, a["d"], a["material"], a["form"], a["h"], guards, a["options"], GRAVITY)


def _as_objects(case: Mapping[str, Any]) -> dict[str, Any]:
    """Keyword arguments for solve_split_bottom: dict-valued options/material become objects."""
    kw = dict(case)
    if isinstance(kw.get("options"), Mapping):
        kw["options"] = SolverOptions(**kw["options"])
    if isinstance(kw.get("material"), Mapping):
        kw["material"] = Material(**kw["material"])
    return kw


def _jsonable_number(v: Any, keep_int: bool = False) -> Any:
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


def _normalize(case: Mapping[str, Any], where: str = "case") -> dict[str, Any]:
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
    out: dict[str, Any] = {}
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


def _id_of(norm: Mapping[str, Any]) -> str:
    text = json.dumps(norm, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _is_mesh_case(case: Mapping[str, Any]) -> bool:
    return any(k in case for k in MESH_CASE_KEYS)


def _normalize_mesh(case: Mapping[str, Any], where: str = "case") -> dict[str, Any]:
    """Check a mesh case as far as it can be without meshing, and return its JSON form."""
    try:
        return normalize_case(case, Path.cwd(), writes=False)
    except InputError as err:
        raise InputError(f"{where}: {err}") from None


def _mesh_id(norm: Mapping[str, Any]) -> str:
    """The id of a normalized mesh case: a mesh file by its content (``sha256``), not its
    path."""
    mesh = {k: v for k, v in norm["mesh"].items() if k != "file"}
    return _id_of({**norm, "mesh": mesh})


def _build_mesh(norm: Mapping[str, Any], where: str) -> Case:
    """The checked case of a normalized mesh case, its cell built (a shape is meshed)."""
    try:
        return case_from_dict(norm, Path.cwd(), writes=False)
    except InputError as err:
        raise InputError(f"{where}: {err}") from None


def case_id(case: Mapping[str, Any], solve_kwargs: Mapping[str, Any] | None = None) -> str:
    """The stable id of ``case`` (merged over ``solve_kwargs``), as used for its file name.

    A mesh case (see the module docstring) takes no ``solve_kwargs``; a mesh file enters its
    id by its content."""
    if isinstance(case, Mapping) and _is_mesh_case(case):
        if solve_kwargs:
            raise TypeError(f"case is a mesh case: {_MESH_KWARGS}")
        return _mesh_id(_normalize_mesh(case))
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


def _solve_case(case: dict[str, Any], cid: str) -> dict[str, Any]:
    """Solve one normalized split-bottom case; a SolverError becomes a record with converged
    False.

    The record's ``peak_rss_MiB`` is the solving process's peak resident memory during the
    case where the OS lets the peak be reset (Linux); elsewhere it is the process's peak so
    far, an upper bound (``peak_rss_is_per_case`` says which)."""
    return _solve_from(case, cid)[0]


def _solve_chain(chain: list[tuple[str, dict[str, Any]]]) -> list[tuple[str, dict[str, Any]]]:
    """Solve the ``[(cid, case), ...]`` of one warm-start chain in order, each case from the
    previous one's converged solution (the first, and any case after a failed one, cold).
    Returns ``[(cid, record), ...]``; each record's ``start_from`` names its start."""
    out: list[tuple[str, dict[str, Any]]] = []
    prev: tuple[str, Solution] | None = None
    for cid, case in chain:
        rec, sol = _solve_from(case, cid, prev)
        out.append((cid, rec))
        prev = (cid, sol) if sol is not None and sol.converged else None
    return out


def _recorded(
    cid: str,
    case: Mapping[str, Any],
    solve: Callable[[], tuple[dict[str, Any], Solution | None]],
    start_from: str | None = None,
) -> tuple[dict[str, Any], Solution | None]:
    """``(record, Solution or None)`` of ``solve()``, which returns the record's results:
    with the case id, the peak memory, the warnings raised (each once, at most 20), the
    normalized ``case``, ``start_from`` and the package version, as strict JSON values."""
    import granular_fluidity

    per_case = _reset_peak_memory()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        warnings.filterwarnings("ignore", category=DeprecationWarning)
        rec, sol = solve()
    seen: list[str] = []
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
        "start_from": start_from,
        "granular_fluidity_version": granular_fluidity.__version__,
    }
    return json.loads(json.dumps(to_jsonable(out), allow_nan=False)), sol


def _solve_from(
    case: dict[str, Any], cid: str, prev: tuple[str, Solution] | None = None
) -> tuple[dict[str, Any], Solution | None]:
    """``(record, Solution or None)`` of one split-bottom case, warm-started from
    ``prev = (cid, Solution)`` if given; the record's ``start_from`` is that cid, or None for
    a cold start."""

    def solve() -> tuple[dict[str, Any], Solution | None]:
        t0 = time.perf_counter()
        try:
            sol = solve_split_bottom(**_as_objects(case), start=None if prev is None else prev[1])
        except SolverError as err:
            return {
                "converged": False,
                "message": str(err),
                "error": "SolverError",
                "iterations": len(err.history),
                "wall_time_s": time.perf_counter() - t0,
                "R_c_m": None,
                "W_m": None,
            }, None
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
        return rec, sol

    return _recorded(cid, case, solve, None if prev is None else prev[0])


def _solve_mesh_case(case: Case, norm: dict[str, Any], cid: str) -> dict[str, Any]:
    """The record of one mesh case (always a cold start): :func:`case_summary` of its solve;
    a SolverError becomes a record with converged False, a failed erf fit one with
    ``R_c_m = W_m = None`` and ``fit_error``."""

    def solve() -> tuple[dict[str, Any], Solution | None]:
        t0 = time.perf_counter()
        try:
            sol = solve_case(case)
        except SolverError as err:
            rec: dict[str, Any] = {
                "converged": False,
                "message": str(err),
                "error": "SolverError",
                "iterations": len(err.history),
                "wall_time_s": time.perf_counter() - t0,
                "material": dataclasses.asdict(case.material.with_grain_size(case.d)),
                "mesh": _mesh_info(case),
            }
            if case.erf_fit:
                rec.update({"R_c_m": None, "W_m": None})
            return rec, None
        try:
            rec = case_summary(case, sol)
        except Exception as err:  # the erf fit failed: keep the solve's outcome
            if not case.erf_fit:
                raise
            rec = case_summary(dataclasses.replace(case, erf_fit=False), sol)
            rec.update({"R_c_m": None, "W_m": None, "fit_error": f"{type(err).__name__}: {err}"})
        return rec, sol

    return _recorded(cid, norm, solve)[0]


# ------------------------------------------------------------------------- files
def _atomic_write_json(path: Path, obj: Any) -> None:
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


def _load(path: Path, cid: str) -> dict[str, Any] | None:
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
def _sigterm_as_exit() -> Iterator[None]:
    """While sweeping, SIGTERM unwinds like Ctrl-C (workers are stopped, temp files removed).
    Only installed from the main thread and when nobody else handles SIGTERM."""
    if (
        threading.current_thread() is not threading.main_thread()
        or signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL
    ):
        yield
        return

    def handler(signum: int, frame: FrameType | None) -> None:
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

    def watch() -> None:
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


def _mp_context() -> multiprocessing.context.BaseContext:
    methods = multiprocessing.get_all_start_methods()
    # not "fork": the sweeping process may run threads (dask, a GUI) that fork would copy
    return multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")


def _chains(
    todo: list[tuple[str, dict[str, Any]]],
) -> list[list[tuple[str, dict[str, Any]]]]:
    """The warm-start chains of ``todo = [(cid, case), ...]``: the cases that differ only in
    ``H`` (all other normalized inputs equal), each chain sorted by increasing ``H``; chains in
    the order of their first case in ``todo``. Depends on the cases only, never on timing."""
    groups: dict[str, list[tuple[str, dict[str, Any]]]] = {}
    for cid, case in todo:
        key = json.dumps({k: v for k, v in case.items() if k != "H"}, sort_keys=True)
        groups.setdefault(key, []).append((cid, case))
    return [sorted(g, key=lambda item: item[1]["H"]) for g in groups.values()]


def _jobs(
    todo: list[tuple[str, dict[str, Any]]],
    warm_start: bool,
    built: Mapping[str, Case] | None = None,
) -> list[_Job]:
    """``(function, args, label)`` per unit of work: one case, or one warm-start chain.
    ``built`` holds the built cases of the mesh cases by id (a sweep with mesh cases has no
    warm start)."""
    built = built or {}
    if not warm_start:
        return [
            (_solve_mesh_case, (built[cid], case, cid), cid)
            if cid in built
            else (_solve_case, (case, cid), cid)
            for cid, case in todo
        ]
    if built:
        raise ValueError("warm_start=True: mesh cases have no warm start")
    return [(_solve_chain, (chain,), f"chain-{chain[0][0]}") for chain in _chains(todo)]


_Finish = Callable[[str, dict[str, Any]], None]


def _deliver(result: Any, finish: _Finish) -> None:
    """Pass a job's result (a record, or a chain's ``[(cid, record), ...]``) to ``finish``."""
    if isinstance(result, list):
        for cid, rec in result:
            finish(cid, rec)
    else:
        finish(result["case_id"], result)


def _run_serial(jobs: Sequence[_Job], finish: _Finish) -> None:
    for fn, args, _ in jobs:
        _deliver(fn(*args), finish)


def _run_pool(jobs: Sequence[_Job], finish: _Finish, workers: int) -> None:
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


def _run_dask(client: Any, jobs: Sequence[_Job], finish: _Finish) -> None:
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
    cases: Sequence[Mapping[str, Any]],
    out_dir: str | os.PathLike[str],
    *,
    workers: int | None = None,
    client: Any = None,
    progress: Callable[[int, int, dict[str, Any]], object] | None = None,
    solve_kwargs: Mapping[str, Any] | None = None,
    warm_start: bool = False,
) -> list[dict[str, Any]]:
    """Solve every case, split-bottom (:func:`~granular_fluidity.solve_split_bottom`) or mesh
    cell (:func:`~granular_fluidity.workflows.case_file.solve_case`), one JSON file each.

    Parameters
    ----------
    cases : list of dict
        Per case (SI units), either the keyword arguments of ``solve_split_bottom``, e.g.
        ``{"H": 0.02, "d": 0.0012, "h": 0.0006, "form": "pnas2013"}``, or the tables of a
        case file (a mesh case: a dict with a ``"mesh"`` table, see the module docstring),
        e.g. ``{"mesh": {"shape": "channel", "H": 0.02, "h": 0.004}, "material": {"d":
        0.002}}``; both kinds may be mixed. All cases are validated before any is solved
        (``ValueError``/``TypeError`` naming the case index and the parameter; for a mesh case
        :class:`~granular_fluidity.InputError` naming the case index, the section and the key,
        its shape meshed to check it). Identical cases are solved once.
    out_dir : path
        Directory of the result files ``<case_id>.json`` (created if needed). A case whose
        file exists and parses is not solved again (resume; a mesh case on disk is not meshed
        again either).
    workers : int, optional
        Number of worker processes of the local pool (default ``os.cpu_count()``, at most
        one per case to solve); 1 solves in this process, one case after another. Ignored
        when ``client`` is given. The pool starts its workers with the "forkserver" method
        ("spawn" where there is none), so a script must call ``sweep`` under
        ``if __name__ == "__main__":``. Workers exit by themselves if this process dies.
        Mesh cases are meshed in this process and their cells sent to the workers.
    client : dask.distributed.Client, optional
        Submit the cases to this client instead (dask is imported only then). The results
        come back to this process, which writes the files, so ``out_dir`` need not be shared.
    progress : callable, optional
        ``progress(done, total, record)`` after each case is finished or found on disk
        (``total`` counts distinct cases).
    solve_kwargs : dict, optional
        Keyword arguments common to all split-bottom cases; a case's own keys take
        precedence. They are part of each case (and of its id). A sweep with mesh cases takes
        none (TypeError): a mesh case carries its settings in its own tables.
    warm_start : bool
        Start each case from an already solved neighbour (default False: every case cold).
        The cases to solve that differ only in ``H`` form a chain, solved in order of
        increasing ``H`` by one worker, each case from the previous one's converged solution
        (:func:`~granular_fluidity.flows.split_bottom.neighbour_start`); the first case of a chain, and a case
        after a failed one, start cold. Chains depend only on the cases (never on which worker
        finishes first), so a serial and a parallel sweep give identical records; each
        record's ``start_from`` is the id of the case it started from (None: cold). The answer
        is a cold start's to the Newton tolerance. A case found on disk is not solved again,
        so on a resumed sweep the next case of its chain starts cold. A chain's records are
        written when the whole chain is done, and a chain is the unit of parallel work.
        Split-bottom cases only: with a mesh case among the cases, ``warm_start=True`` is a
        ValueError (mesh cases are always solved cold, ``start_from`` None).

    Returns
    -------
    list of dict
        One record per case, in the order of ``cases``: ``case_id``, ``Solution.to_dict()``
        (``converged``, ``message``, ``iterations``, ``R_c_m``, ``W_m``, ...), ``case`` (the
        normalized inputs), ``warnings``, ``start_from`` (see ``warm_start``) and
        ``granular_fluidity_version``. A mesh case's record holds what
        :func:`~granular_fluidity.workflows.case_file.run_case` writes
        (:func:`~granular_fluidity.workflows.case_file.case_summary`: the torque or force per rough tag
        ``boundary_<tag>_Nm`` or ``boundary_<tag>_N_per_m``, ``points``, ``R_c_m`` and ``W_m``
        when ``erf_fit``, ``material``, ``mesh`` with element counts and conditions, the
        convergence and linear-solve counts) with its normalized tables as ``case``.
        Non-finite numbers are stored as None. A solve that raises ``SolverError`` gives
        ``converged`` False, its message, ``"error": "SolverError"`` and ``R_c_m = W_m =
        None`` (a mesh case: those two only if it asks for the erf fit); other exceptions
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
    norm: dict[str, dict[str, Any]] = {}
    first: dict[str, int] = {}  # the index of each distinct mesh case, for its errors
    for i, case in enumerate(cases):
        if not isinstance(case, Mapping):
            raise TypeError(
                f"cases[{i}] must be a dict of solve_split_bottom keyword arguments or of "
                f"case-file tables, got {type(case).__name__}"
            )
        if _is_mesh_case(case):
            if warm_start:
                raise ValueError(
                    f"cases[{i}] is a mesh case: warm_start=True applies to split-bottom cases "
                    "only (mesh cases are solved cold); sweep them with warm_start=False"
                )
            if common:
                raise TypeError(f"cases[{i}] is a mesh case: {_MESH_KWARGS}")
            nc = _normalize_mesh(case, f"cases[{i}]")
            cid = _mesh_id(nc)
            first.setdefault(cid, i)
        else:
            nc = _normalize({**common, **case}, f"cases[{i}]")
            cid = _id_of(nc)
        ids.append(cid)
        norm.setdefault(cid, nc)

    out = Path(out_dir)
    found: dict[str, dict[str, Any]] = {}
    todo: list[tuple[str, dict[str, Any]]] = []
    for cid, nc in norm.items():
        rec = _load(out / f"{cid}.json", cid)
        if rec is None:
            todo.append((cid, nc))
        else:
            found[cid] = rec
    # the mesh cases to solve are built (meshed, fully checked) before anything is written
    built = {cid: _build_mesh(nc, f"cases[{first[cid]}]") for cid, nc in todo if cid in first}

    out.mkdir(parents=True, exist_ok=True)
    total = len(norm)
    records: dict[str, dict[str, Any]] = {}

    def finish(cid: str, rec: dict[str, Any], write: bool = True) -> None:
        if write:
            _atomic_write_json(out / f"{cid}.json", rec)
        records[cid] = rec
        if progress is not None:
            progress(len(records), total, rec)

    for cid, rec in found.items():
        finish(cid, rec, write=False)

    if todo:
        jobs = _jobs(todo, warm_start, built)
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


def _seq(name: str, value: Any) -> list[Any]:
    if isinstance(value, (str, bytes)) or not isinstance(value, (Sequence, np.ndarray)):
        raise TypeError(f"{name} must be a sequence of numbers, got {type(value).__name__}")
    return list(value)


# ------------------------------------------------------------------------- scaling
def fit_power_law(
    x: Sequence[float] | np.ndarray, y: Sequence[float] | np.ndarray
) -> tuple[float, float]:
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


def _fit_group(points: list[tuple[float, float]]) -> dict[str, Any]:
    x = [p[0] for p in points]
    y = [p[1] for p in points]
    if len(set(x)) < 2:
        return {"alpha": None, "prefactor": None, "n": len(points)}
    alpha, pref = fit_power_law(x, y)
    return {"alpha": alpha, "prefactor": pref, "n": len(points)}


def scaling_fit(records: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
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
