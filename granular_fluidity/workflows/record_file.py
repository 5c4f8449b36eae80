"""The JSON record files of the workflows: the writer of every record,
:func:`write_record` (with :func:`provenance`, :func:`strict_json` and
:func:`atomic_write_json`, defined below every layer in ``granular_fluidity._records``), and
the record of a failed solve. :func:`failed_solve_record` is the record of a solve that raised
:class:`~granular_fluidity.numerics.newton.SolverError`, written where its result would
have gone.
"""

import os
from pathlib import Path
from typing import Any

from .._records import (
    PROVENANCE_KEYS,
    atomic_write_json,
    provenance,
    strict_json,
    write_record,
)
from ..numerics.newton import SolverError

__all__ = [
    "PROVENANCE_KEYS",
    "atomic_write_json",
    "failed_record_path",
    "failed_solve_record",
    "provenance",
    "strict_json",
    "write_record",
]


def failed_record_path(path: str | os.PathLike[str]) -> Path:
    """Where the record of a failed solve goes when its result would have gone to ``path``:
    beside it, the stem suffixed ``_failed`` (``cell.json`` -> ``cell_failed.json``), so that
    a failed rerun never replaces a converged result of the same cell."""
    p = Path(path)
    return p.with_name(f"{p.stem}_failed{p.suffix}")


def failed_solve_record(err: SolverError, **inputs: Any) -> dict[str, Any]:
    """The record of a solve that raised ``err``: ``success`` and ``converged`` False, the
    ``message``, the number of ``iterations``, then ``inputs`` (what was asked, SI units)
    and the ``history``, one dict per Newton step."""
    return {
        "success": False,
        "converged": False,
        "message": str(err),
        "iterations": len(err.history),
        **inputs,
        "history": err.history,
    }
