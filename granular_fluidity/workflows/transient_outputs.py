"""The files of a flow in time besides its JSON record, written by one function for the
command line's ``transient`` and for case files with a ``[time]`` table
(:func:`write_transient_files`)."""

from __future__ import annotations

from collections.abc import Collection
from pathlib import Path

from ..results.transient import TransientSolution

__all__ = ["TRANSIENT_FILES", "write_transient_files"]

#: The kinds of file :func:`write_transient_files` writes: ``"npz"`` (the saved states and
#: the observables, :meth:`TransientSolution.save_npz`), ``"vtu"`` (one VTU file per saved
#: time and the ParaView collection ``.pvd``, :meth:`TransientSolution.save_vtu_series`) and
#: ``"png"`` (the torque against time and the profiles at a selection of times).
TRANSIENT_FILES: tuple[str, ...] = ("npz", "vtu", "png")


def write_transient_files(
    tr: TransientSolution, out: Path, stem: str, kinds: Collection[str] = TRANSIENT_FILES
) -> list[Path]:
    """Write the files of ``kinds`` (a subset of :data:`TRANSIENT_FILES`) of the flow in
    time ``tr`` into the existing directory ``out``, named from ``stem``: ``<stem>.npz``;
    ``<stem>.pvd`` with ``<stem>_0000.vtu``, ... beside it; ``<stem>_torque.png`` and
    ``<stem>_profiles.png``. Returns the paths written (the VTU files of a series are
    reached from its ``.pvd``)."""
    written: list[Path] = []
    if "npz" in kinds:
        written.append(tr.save_npz(out / f"{stem}.npz"))
    if "vtu" in kinds:
        written.append(tr.save_vtu_series(out / f"{stem}.pvd"))
    if "png" in kinds:
        import matplotlib.pyplot as plt
        from matplotlib.figure import Figure

        from ..plotting.transient import plot_profiles_in_time, plot_torque_history

        for name, draw in (("torque", plot_torque_history), ("profiles", plot_profiles_in_time)):
            fig = draw(tr)
            assert isinstance(fig, Figure)  # drawn without ax=, so a whole figure
            path = out / f"{stem}_{name}.png"
            fig.savefig(path, dpi=130, bbox_inches="tight")
            plt.close(fig)
            written.append(path)
    return written
