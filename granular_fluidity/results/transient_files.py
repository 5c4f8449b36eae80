"""The files of a flow in time: a series of VTU files with a ParaView collection (``.pvd``)
that opens them as one animated data set (:func:`save_vtu_series`), and the saved states
with their observables in one numpy archive (:func:`save_npz`)."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # transient.py imports this module: no import at run time
    from .transient import TransientSolution

__all__ = ["save_npz", "save_vtu_series", "write_pvd"]


def write_pvd(path: str | Path, entries: Sequence[tuple[float, str]]) -> Path:
    """Write a ParaView collection file: ``<VTKFile type="Collection"><Collection>`` with one
    ``<DataSet timestep="t" file="name"/>`` per ``(t, name)`` of ``entries`` (t in s, the
    file names relative to the .pvd's directory)."""
    path = Path(path)
    root = ET.Element("VTKFile", type="Collection", version="0.1", byte_order="LittleEndian")
    coll = ET.SubElement(root, "Collection")
    for t, name in entries:
        ET.SubElement(coll, "DataSet", timestep=repr(float(t)), group="", part="0", file=name)
    ET.indent(root)
    ET.ElementTree(root).write(path, encoding="utf-8", xml_declaration=True)
    return path


def _stem(target: str | Path) -> Path:
    """The stem of the series' files: ``<dir>/flow`` for an existing directory, else
    ``target`` without a ``.pvd`` suffix."""
    target = Path(target)
    if target.is_dir():
        return target / "flow"
    # the name may hold dots of its own (``run_d1.2``): only a final ``.pvd`` is a suffix
    return target.with_name(target.name[: -len(".pvd")]) if target.name.endswith(".pvd") else target


def save_vtu_series(tr: TransientSolution, target: str | Path) -> Path:
    """Write the state at every saved time of ``tr`` as a VTU file (meshio) and a ``.pvd``
    collection indexing them by time, which ParaView opens as one animated data set.

    Parameters
    ----------
    tr : TransientSolution
        The flow in time.
    target : str or Path
        An existing directory (the files are ``flow.pvd`` and ``flow_0000.vtu``, ... in it),
        or a stem ``out/run`` or ``out/run.pvd`` (``out/run.pvd`` and ``out/run_0000.vtu``,
        ...; the directory is created if needed).

    Returns
    -------
    Path
        The ``.pvd`` file. The VTU files hold the fields of
        :meth:`Solution.save <granular_fluidity.results.solution.Solution.save>` (``omega``,
        the normalized velocity, ``g``, ``s``, ``mu``, ``I``, ``P``, ``gamma_dot`` and
        ``v_theta`` in an axisymmetric cell or ``v`` in a planar one), of the snapshot at each
        time; the .pvd names
        them relative to its own directory, so the series can be moved as a whole.
    """
    stem = _stem(target)
    stem.parent.mkdir(parents=True, exist_ok=True)
    width = max(4, len(str(len(tr.t) - 1)))
    entries = []
    for k, t in enumerate(tr.t):
        name = f"{stem.name}_{k:0{width}d}.vtu"
        tr.snapshot(k).save(stem.parent / name)
        entries.append((float(t), name))
    return write_pvd(stem.with_name(f"{stem.name}.pvd"), entries)


def save_npz(tr: TransientSolution, path: str | Path) -> Path:
    """Write ``tr``'s saved times and states and its observables to a compressed numpy
    archive (``np.load`` reads it back).

    The arrays: ``t`` (s), ``u`` (the normalized velocity) and ``s`` (ln g), shape
    ``(len(t), N)``, ``g`` (1/s), ``nodes`` (the nodes' coordinates, m, shape ``(N, dim)``:
    r and z, x and z, or the column's heights), ``dirichlet`` (the wall nodes' indices), the
    time series of
    :meth:`TransientSolution.observables
    <granular_fluidity.results.transient.TransientSolution.observables>` under their keys
    (with units), and, in a cell with a free surface, ``surface_r_m`` and ``surface_omega``
    (shape ``(len(t), len(surface_r_m))``)."""
    path = Path(path)
    arrays = {
        "t": tr.t,
        "u": tr.u,
        "s": tr.s,
        "g": tr.g,
        "nodes": tr.disc.basis.doflocs.T,
        "dirichlet": np.asarray(tr.disc.dirichlet),
    }
    arrays.update({k: v for k, v in tr.observables().items() if k != "t_s"})
    if tr.scales.kind != "column":
        try:
            r, om = tr.surface_profiles()
        except ValueError:  # a mesh cell without a free-surface tag
            pass
        else:
            arrays["surface_r_m"], arrays["surface_omega"] = r, om
    with path.open("wb") as fh:
        np.savez_compressed(fh, **arrays)
    return path
