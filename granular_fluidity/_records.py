"""The JSON record files, below every layer: every JSON file the package writes (a solution,
a flow in time, a calibration report, a sweep's case records, a case file's summary, the
command line's outputs) is written by :func:`write_record`.

A record is strict JSON (numpy values converted, a non-finite number stored as null,
:func:`to_jsonable`) with the provenance fields of :func:`provenance` at its end, written
atomically (:func:`atomic_write_json`): a file either holds a whole record or does not exist.
"""

import contextlib
import datetime
import functools
import json
import math
import os
import subprocess
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ._version import __version__

__all__ = [
    "PROVENANCE_KEYS",
    "atomic_write_json",
    "provenance",
    "strict_json",
    "to_jsonable",
    "write_record",
]


def to_jsonable(obj: Any) -> Any:
    """A strict-JSON-ready copy of ``obj``: numpy scalars and arrays to Python numbers and
    lists, tuples to lists, non-finite floats to None, mapping keys to str."""
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, np.ndarray)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


#: The keys :func:`provenance` adds to every record, in their order.
PROVENANCE_KEYS = ("granular_fluidity_version", "date", "commit")

#: The package directory, whose git checkout (if any) gives the records' ``commit``.
_PACKAGE_DIR = Path(__file__).resolve().parent


def _git(*args: str) -> str | None:
    """The output of ``git -C <package directory> args``, stripped; None if git fails."""
    try:
        done = subprocess.run(
            ["git", "-C", str(_PACKAGE_DIR), *args],
            capture_output=True,
            text=True,
            timeout=10,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


@functools.lru_cache(maxsize=1)
def _commit() -> str | None:
    """The short hash of the commit of the checkout the package runs from, with ``+dirty``
    when the package's tracked files differ from it; None when the package is not in a git
    checkout (an installed copy) or git is not there. Asked once per process."""
    if _git("ls-files", "--error-unmatch", "__init__.py") is None:
        return None
    commit = _git("rev-parse", "--short", "HEAD")
    if commit and _git("status", "--porcelain", "--untracked-files=no", "--", "."):
        commit += "+dirty"
    return commit or None


def provenance() -> dict[str, Any]:
    """What a record says about where it comes from: ``granular_fluidity_version``, the
    ``date`` it is written (UTC, ``YYYY-MM-DD``) and the ``commit`` of the package's git
    checkout (its short hash, ``+dirty`` when the package's tracked files differ from it;
    None for an installed copy)."""
    return {
        "granular_fluidity_version": __version__,
        "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d"),
        "commit": _commit(),
    }


def strict_json(obj: Any) -> Any:
    """``obj`` as plain JSON values: numpy values converted, every non-finite number None
    (:func:`to_jsonable`), as read back from a file."""
    return json.loads(json.dumps(to_jsonable(obj), allow_nan=False))


def atomic_write_json(path: Path, obj: Any) -> None:
    """Write the JSON values ``obj`` to ``path`` atomically: a temporary file in the same
    directory, flushed and ``fsync``-ed, then renamed over ``path`` (and the directory
    ``fsync``-ed), so that ``path`` either holds the whole record or does not exist.

    Raises
    ------
    ValueError
        For a non-finite number in ``obj`` (strict JSON has none; see :func:`strict_json`).
    """
    text = json.dumps(obj, indent=2, allow_nan=False)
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


def write_record(path: str | os.PathLike[str], record: Mapping[str, Any]) -> dict[str, Any]:
    """Write ``record`` to the JSON file ``path`` (its directory must exist): its keys as
    they are, then the :func:`provenance` fields, as strict JSON (:func:`strict_json`),
    atomically (:func:`atomic_write_json`).

    Returns
    -------
    dict
        The record as written (what reading the file gives back).
    """
    rec = strict_json({**record, **provenance()})
    atomic_write_json(Path(path), rec)
    return rec
