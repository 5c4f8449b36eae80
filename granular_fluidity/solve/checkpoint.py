"""Checkpoints of a flow in time (:class:`IntegratorState`, :func:`write_checkpoint`,
:func:`read_checkpoint`): the integrator's full state after an accepted step, in one NPZ file,
so that a run interrupted (its ``max_steps`` reached, an error, the machine stopped) continues
from it as if it had never stopped.

The state is what the next step needs and what the run has gathered: the last three accepted
states and their times (BDF2's history and the predictor's; the step sizes are their
differences), the step-size controller (the next step, the consecutive rejections, whether
the next step may grow), where the step matrix the next step starts through was evaluated
(:mod:`~granular_fluidity.solve.step_jacobian`; the resumed run factorizes it again there),
the saved trajectory, the step records and the linear-solve counts.
Every array is stored in float64 as it is, so a resumed run takes the same steps from the same
numbers; the only state not kept is the linear solvers' cache of AMG coarsenings (it changes
no direct solve, and an AMG solve only within its Krylov tolerance).

A checkpoint names its problem by a fingerprint (SHA-256) of the discretization: the nodes,
the prescribed nodes and values, the pressure, the material, the grain size, the fluidity form
and the guards' values in it. Reading it for another problem is an InputError. The file is
written atomically: to a temporary file in the same directory, then renamed over the target
(``os.replace``), so that a checkpoint on disk is always a whole one.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._validate import InputError, check_int, check_positive
from ..fem.forms import Discretization
from ..numerics.linear import LinearCounts

__all__ = [
    "CHECKPOINT_FORMAT",
    "IntegratorState",
    "problem_fingerprint",
    "read_checkpoint",
    "write_checkpoint",
]

#: The format tag of a checkpoint file.
CHECKPOINT_FORMAT = "granular-fluidity transient checkpoint 1"

State = tuple[np.ndarray, np.ndarray]


@dataclass
class IntegratorState:
    """The state of :func:`~granular_fluidity.solve.transient.integrate` after an accepted
    step.

    Attributes
    ----------
    hist : list of (float, (ndarray, ndarray))
        The last three accepted ``(t, (u, s))``, oldest first (t in s).
    h_next : float
        The step the controller proposes next, s.
    accepted, rejections : int
        Accepted steps so far, and consecutive rejections since the last acceptance.
    grow : bool
        Whether the next step may grow (no growth right after a rejection).
    saved_t : list of float
        The saved times, s.
    saved : list of (ndarray, ndarray)
        The saved states.
    records : list of dict
        The step records (:attr:`~granular_fluidity.solve.transient.TransientRun.steps`).
    counts : LinearCounts
        The linear solves so far.
    wall_time : float
        The wall time of the run so far, s.
    kept : (ndarray, ndarray, float) or None
        Where the step matrix the next step starts through was evaluated: the nodal u and
        s and its ``c`` (1/s) (:class:`~granular_fluidity.solve.step_jacobian.KeptJacobian`);
        None: the next step starts with a new Jacobian.
    """

    hist: list
    h_next: float
    accepted: int
    rejections: int
    grow: bool
    saved_t: list
    saved: list
    records: list = field(default_factory=list)
    counts: LinearCounts = field(default_factory=LinearCounts)
    wall_time: float = 0.0
    kept: tuple | None = None


def problem_fingerprint(disc: Discretization) -> str:
    """The SHA-256 (hex) of what defines the problem of ``disc``: nodes, prescribed nodes and
    values, nodal pressure, material, grain size (m), form, fluidity floor, gradient guard and
    split width."""
    sha = hashlib.sha256()
    for a in (disc.basis.doflocs, disc.dirichlet, disc.u_D, disc.P_nodal):
        arr = np.ascontiguousarray(a)
        sha.update(str(arr.shape).encode())
        sha.update(arr.tobytes())
    scalars = [disc.d, disc.form, disc.g_floor, disc.grad_eps, disc.split_width]
    sha.update(repr(scalars).encode())
    sha.update(repr(dataclasses.astuple(disc.material)).encode())
    sha.update(type(disc.basis.elem).__name__.encode())
    return sha.hexdigest()


def write_checkpoint(path: str | os.PathLike, disc: Discretization, st: IntegratorState) -> Path:
    """Write ``st`` of a run on ``disc`` to ``path`` (NPZ) atomically; returns the path."""
    path = Path(path)
    hist_t = np.array([t for t, _ in st.hist])
    data = {
        "format": np.array(CHECKPOINT_FORMAT),
        "fingerprint": np.array(problem_fingerprint(disc)),
        "hist_t": hist_t,
        "hist_u": np.array([x[0] for _, x in st.hist]),
        "hist_s": np.array([x[1] for _, x in st.hist]),
        "h_next": np.array(st.h_next),
        "accepted": np.array(st.accepted),
        "rejections": np.array(st.rejections),
        "grow": np.array(st.grow),
        "saved_t": np.array(st.saved_t),
        "saved_u": np.array([x[0] for x in st.saved]),
        "saved_s": np.array([x[1] for x in st.saved]),
        "records": np.array(json.dumps(st.records)),
        "counts": np.array(json.dumps(dataclasses.asdict(st.counts))),
        "wall_time": np.array(st.wall_time),
    }
    if st.kept is not None:
        data.update(kept_u=st.kept[0], kept_s=st.kept[1], kept_c=np.array(st.kept[2]))
    directory = path.parent if str(path.parent) else Path(".")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=directory)
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez(f, **data)  # type: ignore[arg-type]
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def read_checkpoint(path: str | os.PathLike, disc: Discretization) -> IntegratorState:
    """The state of the checkpoint ``path`` for a run on ``disc``.

    Raises
    ------
    InputError
        ``path`` is missing or not a checkpoint, or its problem is not ``disc``'s (another
        mesh, material, grain size, form or boundary rates).
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError) as err:
        raise InputError(f"resume must be a checkpoint file (NPZ), {str(path)!r}: {err}") from err
    if "format" not in data or str(data["format"]) != CHECKPOINT_FORMAT:
        raise InputError(f"resume must be a checkpoint of a flow in time, {str(path)!r} is not")
    if str(data["fingerprint"]) != problem_fingerprint(disc):
        n = data["hist_u"].shape[-1]
        raise InputError(
            f"resume: the checkpoint {str(path)!r} is of another problem ({n} nodes; this one "
            f"has {disc.N}): its mesh, material, grain size, form or boundary rates differ"
        )
    hist = [
        (float(t), (u.copy(), s.copy()))
        for t, u, s in zip(data["hist_t"], data["hist_u"], data["hist_s"])
    ]
    saved = [(u.copy(), s.copy()) for u, s in zip(data["saved_u"], data["saved_s"])]
    return IntegratorState(
        hist=hist,
        h_next=float(data["h_next"]),
        accepted=int(data["accepted"]),
        rejections=int(data["rejections"]),
        grow=bool(data["grow"]),
        saved_t=[float(t) for t in data["saved_t"]],
        saved=saved,
        records=json.loads(str(data["records"])),
        counts=LinearCounts(**json.loads(str(data["counts"]))),
        wall_time=float(data["wall_time"]),
        kept=(
            (data["kept_u"].copy(), data["kept_s"].copy(), float(data["kept_c"]))
            if "kept_c" in data
            else None
        ),
    )


class CheckpointWriter:
    """When a run writes its checkpoints.

    Parameters
    ----------
    path : path or None
        The checkpoint file (NPZ); None: no checkpoints.
    disc : Discretization
        The run's problem.
    every : int
        Accepted steps between two checkpoints, >= 1.
    seconds : float or None
        Wall seconds (> 0) after which the next accepted step writes one anyway; None: steps
        only.
    wall0 : float
        The wall time (s) of the run before this call (a resumed run's).
    """

    def __init__(
        self,
        path: str | os.PathLike | None,
        disc: Discretization,
        every: int,
        seconds: float | None,
        wall0: float = 0.0,
    ) -> None:
        self.path, self.disc = path, disc
        self.every = check_int("checkpoint_every", every, 1)
        self.seconds = (
            None if seconds is None else check_positive("checkpoint_seconds", seconds, unit="s")
        )
        self.wall0 = wall0
        self.start = self.last_time = time.perf_counter()
        self.last_step: int | None = None

    def write(self, st: IntegratorState, *, force: bool = False) -> None:
        """Write ``st`` if a checkpoint is due (or ``force``), once it has BDF2's history."""
        if self.path is None or len(st.hist) < 3:
            return
        if self.last_step is None:
            self.last_step = st.accepted - (st.accepted % self.every or self.every)
        now = time.perf_counter()
        due = st.accepted - self.last_step >= self.every or (
            self.seconds is not None and now - self.last_time >= self.seconds
        )
        if force or due:
            st.wall_time = self.wall0 + now - self.start
            write_checkpoint(self.path, self.disc, st)
            self.last_step, self.last_time = st.accepted, now
