"""The progress line of a flow in time (:class:`Progress`): how far the run is in simulated
time, its current step and its step counts, on stderr, at most once per ``interval`` wall
seconds (and once at the end)."""

from __future__ import annotations

import sys
import time
from typing import TextIO

from .._validate import InputError, check_range

__all__ = ["PROGRESS_INTERVAL", "Progress"]

#: The default least wall time between two progress lines, s.
PROGRESS_INTERVAL = 1.0


class Progress:
    """Progress lines of one run.

    Parameters
    ----------
    progress : bool or float
        False: no lines; True: a line at most every :data:`PROGRESS_INTERVAL` wall seconds; a
        number >= 0: at most every that many wall seconds (0: after every accepted step).
    t_end : float
        The run's end time, s.
    file : text stream, optional
        Where the lines go (default ``sys.stderr``).
    """

    def __init__(self, progress: bool | float, t_end: float, file: TextIO | None = None) -> None:
        if isinstance(progress, bool):
            self.interval: float | None = PROGRESS_INTERVAL if progress else None
        elif isinstance(progress, (int, float)):
            self.interval = check_range("progress", float(progress), 0.0, None)
        else:
            raise InputError(
                f"progress must be a bool or a number of wall seconds >= 0, got "
                f"{type(progress).__name__} {progress!r}"
            )
        self.t_end = t_end
        self.file = file
        self.start = time.perf_counter()
        self.last = -float("inf")

    def line(self, t: float, h: float, accepted: int, rejected: int) -> str:
        """The progress line at time t (s) with the last step h (s)."""
        wall = time.perf_counter() - self.start
        return (
            f"flow in time: t = {t:.4g} s of {self.t_end:g} s ({100 * t / self.t_end:.1f}%), "
            f"step {h:.3g} s, {accepted} steps accepted, {rejected} rejected, {wall:.1f} s"
        )

    def update(self, hist: list, accepted: int, rejected: int, *, final: bool = False) -> None:
        """Print the line of the last accepted state of ``hist`` (``[(t, state), ...]``, t in
        s) if ``interval`` wall seconds have passed since the last line (or ``final``)."""
        if self.interval is None:
            return
        now = time.perf_counter()
        if final or now - self.last >= self.interval:
            self.last = now
            t = hist[-1][0]
            h = t - hist[-2][0] if len(hist) > 1 else 0.0
            print(self.line(t, h, accepted, rejected), file=self.file or sys.stderr, flush=True)
