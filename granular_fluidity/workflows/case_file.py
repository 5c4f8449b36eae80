"""Case files: one TOML file describes a mesh cell, its conditions, material, solver and
outputs; ``granular-fluidity run case.toml`` solves it.

Every value is SI (m, rad, rad/s, m/s, Pa, kg/m^3). Sections (only ``[mesh]`` and
``material.d`` are required)::

    [mesh]                      # a named shape (granular_fluidity.cells.shapes) and its numbers ...
    shape = "disk_split_bottom" # split_bottom, conical_floor, disk_split_bottom, rod, sphere,
    H = 0.02                    #   channel, chute; any keyword of that function (H, Rs, Ro,
    Rs = 0.04                   #   angle, a, z_c, width, depth, x_s, Omega, V, h, quads, walls)
    Ro = 0.06
    h = 0.0011                  # element size (default d)
    # file = "cell.msh"         # ... or a mesh file (meshio: gmsh .msh, ...), relative to the
    # kind = "axisymmetric"     #   case file; then kind and rate are required (the file says
    # rate = 0.16               #   neither): "axisymmetric" with Omega in rad/s, or "planar"
                                #   with V in m/s; and a condition for every tag;
    # sha256 = "9f2c..."        #   optional: the SHA-256 of the file's bytes (refused if the
                                #   file's differ)

    [boundaries]                # conditions by tag: "smooth", "free_surface",
    outer = "smooth"            #   {rough = rate}, {plate = rate} (or ["rough", rate]); with a
                                #   shape these replace the shape's own conditions

    [material]                  # any Material field (default glass beads) and the grain size
    d = 0.0022
    A = 0.48

    [solve]
    form = "pnas2013"           # or "dynamic2014"
    element = "P1"              # P1/P2 on triangles, Q1/Q2 on quadrilaterals
    refine = 1                  # uniform refinements of the mesh (nested iteration)
    G = 9.81
    # theta = 0.4189            # a slope (rad) for a planar cell (workflows.case_incline)

    [solve.options]             # any SolverOptions field (max_iter, linear_solver, ...)
    max_iter = 100

    [solve.guards]              # any Guards field (surcharge, fluidity_floor, grad_eps, ...)

    [output]
    directory = "out"           # relative to the case file (default "out")
    name = "disk"               # file stem (default the case file's stem)
    files = ["json", "vtu", "png"]
    erf_fit = true              # the surface flow's erf fit in the JSON (default: split-bottom
                                #   shapes and channels)
    points = [[0.0, 0.02]]      # omega (and g, mu, P) at these (r, z) points in the JSON

    [time]                      # a flow in time (form "dynamic2014"): t_end, save times, start,
                                #   drives per tag (granular_fluidity.workflows.case_time)

:func:`load_case` reads and checks the whole file before anything is solved: an unknown
section or key, a value of the wrong type or out of range is an
:class:`~granular_fluidity.InputError` naming the section and the key.
:func:`run_case` solves and writes the outputs.

The same tables as a dict (``{"mesh": {"shape": "channel", "H": 0.02}, "material": {"d":
0.002}}``, as :mod:`tomllib` reads them) make a case without a file: :func:`case_from_dict`
checks and builds it with the same errors (``load_case`` is ``tomllib`` and
``case_from_dict``), :func:`solve_case` and :func:`case_summary` solve it and give the summary
``run_case`` writes, without writing anything, and :func:`normalize_case` gives its canonical
JSON form without meshing (what :func:`~granular_fluidity.workflows.sweep.sweep` hashes for its
ids).
"""

from __future__ import annotations

import dataclasses
import hashlib
import inspect
import os
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

if sys.version_info >= (3, 11):
    import tomllib
else:  # Python < 3.11
    import tomli as tomllib

from .._validate import InputError
from ..cells.mesh_cell import ELEMENTS, MeshCell, mesh_of_meshio, read_mesh_file
from ..model.guards import Guards
from ..model.materials import GLASS_BEADS, GRAVITY, Material, check_field
from ..model.rheology import FORMS
from ..solve.options import SolverOptions
from .case_incline import INCLINE_SHAPES, check_incline_case, check_shape_values, incline_theta
from .case_tables import (
    canonical,
    check_conditions,
    check_keys,
    checked_in,
    dataclass_from,
    file_kind_and_rate,
    non_default,
    one_of,
    plain,
    table_condition,
    table_error,
    table_number,
    table_of,
    toml_text,
)
from .case_time import CaseTime, time_of

__all__ = [
    "OUTPUT_FILES",
    "SECTIONS",
    "SOLVE_FIELDS",
    "Case",
    "case_from_dict",
    "load_case",
    "normalize_case",
]

#: The sections of a case file and their keys (None: any key, checked by its section).
SECTIONS = dict.fromkeys(("mesh", "boundaries", "material", "solve", "output", "time"))

#: The output files a case can ask for.
OUTPUT_FILES = ("json", "vtu", "png")

_OUTPUT_KEYS = ("directory", "name", "files", "erf_fit", "points")
# the [output] keys about written files: refused when the case writes none (writes=False)
_WRITE_KEYS = ("directory", "name", "files")
_FILE_KEYS = ("file", "kind", "rate", "sha256")
_ERF_SHAPES = ("split_bottom", "conical_floor", "channel")
# options the case file sets itself (the CLI's --quiet), or that make no sense in a file (the
# solver's strategy is not a case setting)
_FIXED_OPTIONS = ("verbose", "strategy")


@dataclass(frozen=True)
class _Solve:
    form: str
    element: str | None
    refine: int
    G: float
    options: SolverOptions
    guards: Guards
    theta: float | None = None  # a slope, rad (workflows.case_incline)


#: The ``[solve]`` settings of a case: the keys of the table, and the fields of
#: :class:`Case` they set.
SOLVE_FIELDS = tuple(f.name for f in dataclasses.fields(_Solve))


def _fields_of(obj: Any) -> dict[str, Any]:
    """The fields of the dataclass ``obj`` by name, as they are (not converted)."""
    return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}


@dataclass(frozen=True)
class Case:
    """A checked case. ``cell`` is built; the rest are the solve's arguments. ``path`` is the
    case file (None for a case from a dict); ``raw`` the tables as read."""

    path: Path | None
    cell: MeshCell
    d: float
    material: Material
    form: str = "pnas2013"
    element: str | None = None
    refine: int = 0
    G: float = GRAVITY
    options: SolverOptions = field(default_factory=SolverOptions)
    guards: Guards = field(default_factory=Guards)
    theta: float | None = None
    out_dir: Path = Path("out")
    name: str = "case"
    files: tuple[str, ...] = OUTPUT_FILES
    erf_fit: bool = False
    points: tuple[tuple[float, float], ...] = ()
    shape: str | None = None
    raw: dict[str, Any] = field(default_factory=dict, repr=False)
    time: CaseTime | None = None  # a flow in time ([time])

    def solve_kwargs(self) -> dict[str, Any]:
        """The keyword arguments of
        :func:`~granular_fluidity.flows.mesh_cells.solve_mesh_cell` that the case gives
        besides its cell and grain size: the material and the ``[solve]`` settings."""
        return {"material": self.material, **{k: getattr(self, k) for k in SOLVE_FIELDS}}


def _check_sections(data: object) -> dict[str, Any]:
    if not isinstance(data, Mapping):
        raise InputError(f"a case must be a dict of tables (sections), got {type(data).__name__}")
    for sec in data:
        if sec not in SECTIONS:
            raise table_error(
                sec,
                None,
                f"unknown section; the sections are {', '.join(f'[{s}]' for s in SECTIONS)}",
            )
    return dict(data)


def _material_of(data: Mapping[str, Any]) -> tuple[float, Material]:
    """The grain size and the material of ``[material]`` (glass beads for what it omits)."""
    mat = table_of(data, "material")
    check_keys("material", mat, [f.name for f in dataclasses.fields(Material)])
    if "d" not in mat:
        raise table_error("material", "d", "the grain diameter d (m) is required")
    values = {}
    for k, v in mat.items():
        values[k] = checked_in("material", k, check_field, k, table_number("material", k, v))
    d = values.pop("d")
    return d, dataclasses.replace(GLASS_BEADS, **values)


def _tables_of(
    data: object, base_dir: str | os.PathLike[str]
) -> tuple[dict[str, Any], Path, float, Material]:
    """``(tables, base, d, material)`` of a case's tables: the tables as plain values (their
    sections checked), the absolute ``base_dir``, the grain size and the material."""
    tables: dict[str, Any] = plain(_check_sections(data))
    d, material = _material_of(tables)
    return tables, Path(base_dir).resolve(), d, material


def _mesh_source(mesh: Mapping[str, Any]) -> bool:
    """True for a mesh file, False for a named shape (exactly one must be given)."""
    from ..cells import shapes as shapes_mod  # imports gmsh lazily, only when a shape is built

    has_shape, has_file = "shape" in mesh, "file" in mesh
    if has_shape == has_file:
        raise table_error(
            "mesh",
            None,
            'give either shape = "<name>" (one of '
            f'{", ".join(shapes_mod.SHAPES)}) or file = "<path>"',
        )
    return has_file


def _file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _mesh_file(mesh: Mapping[str, Any], base: Path) -> tuple[Path, str, float, str]:
    """``(path, kind, rate, sha256)`` of a ``[mesh]`` table with ``file``, checked."""
    check_keys("mesh", mesh, _FILE_KEYS)
    f = mesh["file"]
    if not isinstance(f, str):
        raise table_error("mesh", "file", f"must be a path (a string), got {toml_text(f)}")
    path = (base / f) if not Path(f).is_absolute() else Path(f)
    if not path.is_file():
        raise table_error("mesh", "file", f"no such file: {str(path)!r}")
    kind, rate = file_kind_and_rate(mesh)
    try:
        sha = _file_sha256(path)
    except OSError as err:
        raise table_error("mesh", "file", f"cannot read {str(path)!r}: {err.strerror}") from None
    want = mesh.get("sha256")
    if want is not None and (not isinstance(want, str) or want.lower() != sha):
        raise table_error(
            "mesh",
            "sha256",
            f"the file {str(path)!r} has SHA-256 {sha}, not {toml_text(want)} (was it edited?)",
        )
    return path, kind, rate, sha


def _shape_args(mesh: Mapping[str, Any]) -> tuple[str, Callable[..., MeshCell], dict[str, Any]]:
    """``(name, function, keyword arguments)`` of a ``[mesh]`` table with ``shape``, checked
    for names (the values are checked by the shape function when it meshes)."""
    from ..cells import shapes as shapes_mod

    name, shapes = mesh["shape"], {**shapes_mod.SHAPES, **INCLINE_SHAPES}
    if name not in shapes:
        raise table_error(
            "mesh",
            "shape",
            f"must be {one_of(shapes)}, got {toml_text(name)}",
        )
    check_shape_values(name, mesh)
    fn = shapes[name]
    params = inspect.signature(fn).parameters
    kwargs = {k: v for k, v in mesh.items() if k != "shape"}
    check_keys("mesh", kwargs, [p for p in params if p != "d"])
    missing = [
        p
        for p, spec in params.items()
        if spec.default is inspect.Parameter.empty and p not in kwargs
    ]
    if missing:
        raise table_error("mesh", missing[0], f"shape {name!r} needs {', '.join(missing)}")
    return name, fn, kwargs


def _conditions(boundaries: Mapping[str, Any]) -> dict[str, str | tuple[str, float]]:
    return {tag: table_condition(tag, v) for tag, v in boundaries.items()}


def _mesh(
    data: Mapping[str, Any], base: Path, boundaries: Mapping[str, Any], d: float | None
) -> tuple[MeshCell, str | None]:
    mesh = table_of(data, "mesh", required=True)
    is_file = _mesh_source(mesh)
    conds = _conditions(boundaries)
    if is_file:
        path, kind, rate, _ = _mesh_file(mesh, base)
        if not conds:
            raise table_error(
                "boundaries", None, "a mesh file needs a condition for each of its tags"
            )
        m = checked_in("mesh", "file", read_mesh_file, path)
        skm = checked_in("mesh", "file", mesh_of_meshio, m)
        check_conditions([t for t, f in (skm.boundaries or {}).items() if len(f)], conds)
        try:
            return MeshCell(skm, conds, kind=kind, rate=rate), None
        except (InputError, TypeError) as err:  # a tag or condition, or the mesh itself
            about_tags = "condition" in str(err) or "tag" in str(err)
            raise (
                table_error("boundaries", None, str(err))
                if about_tags
                else table_error("mesh", "file", str(err))
            ) from None
    name, fn, kwargs = _shape_args(mesh)
    if d is not None:
        kwargs["d"] = d
    try:
        cell = fn(**kwargs)
    except (InputError, TypeError) as err:
        key = next((k for k in kwargs if str(err).startswith(k + " ")), None)
        raise table_error("mesh", key, str(err)) from None
    if conds:
        for tag in conds:
            if tag not in cell.conditions:
                raise table_error(
                    "boundaries",
                    tag,
                    f"shape {name!r} has no tag {tag!r}; its tags are {', '.join(cell.conditions)}",
                )
        merged = {**cell.conditions, **conds}
        check_conditions(list(cell.conditions), merged)
        cell = checked_in(
            "boundaries", None, MeshCell, cell.mesh, merged, kind=cell.kind, rate=cell.rate
        )
    return cell, name


def _solve_of(data: Mapping[str, Any]) -> _Solve:
    """The checked ``[solve]`` table (the element is checked against the mesh later)."""
    solve = table_of(data, "solve")
    check_keys("solve", solve, SOLVE_FIELDS)
    form = solve.get("form", "pnas2013")
    if form not in FORMS:
        raise table_error("solve", "form", f"must be {one_of(FORMS)}, got {toml_text(form)}")
    element = solve.get("element")
    if element is not None and not isinstance(element, str):
        raise table_error(
            "solve", "element", f"must be an element name (a string), got {toml_text(element)}"
        )
    refine = solve.get("refine", 0)
    if isinstance(refine, bool) or not isinstance(refine, int) or not 0 <= refine <= 8:
        raise table_error(
            "solve", "refine", f"must be an integer in [0, 8], got {toml_text(refine)}"
        )
    G = table_number("solve", "G", solve.get("G", GRAVITY))
    if G <= 0:
        raise table_error("solve", "G", f"must be > 0 (m/s^2), got {toml_text(G)}")
    options = dataclass_from(
        "solve.options", table_of(solve, "options"), SolverOptions, skip=_FIXED_OPTIONS
    )
    guards = dataclass_from("solve.guards", table_of(solve, "guards"), Guards)
    return _Solve(form, element, refine, G, options, guards, incline_theta(solve))


@dataclass(frozen=True)
class _Output:
    out_dir: Path
    name: str
    files: tuple[str, ...]
    erf_fit: bool | None  # None: the default (by the shape)
    points: tuple[tuple[float, float], ...]


def _output_of(data: Mapping[str, Any], base: Path, stem: str, writes: bool) -> _Output:
    """The checked ``[output]`` table; with ``writes`` False, a case that writes no files."""
    out = table_of(data, "output")
    check_keys("output", out, _OUTPUT_KEYS)
    if not writes:
        for key in _WRITE_KEYS:
            if key in out:
                raise table_error(
                    "output",
                    key,
                    "not used here: this case writes no files of its own (a sweep writes one "
                    "JSON record per case into its out_dir); give only erf_fit and points",
                )
    directory = out.get("directory", "out")
    if not isinstance(directory, str) or not directory:
        raise table_error(
            "output", "directory", f"must be a path (a string), got {toml_text(directory)}"
        )
    out_dir = Path(directory) if Path(directory).is_absolute() else base / directory
    if writes and out_dir.exists() and not out_dir.is_dir():
        raise table_error("output", "directory", f"{str(out_dir)!r} exists and is not a directory")
    name = out.get("name", stem)
    if not isinstance(name, str) or not name or "/" in name or "\\" in name:
        raise table_error(
            "output", "name", f"must be a file stem (no directory), got {toml_text(name)}"
        )
    files = out.get("files", list(OUTPUT_FILES) if writes else [])
    if not isinstance(files, list) or any(f not in OUTPUT_FILES for f in files):
        raise table_error(
            "output",
            "files",
            f"must be a list of {one_of(OUTPUT_FILES)}, got {toml_text(files)}",
        )
    erf_fit = out.get("erf_fit")
    if erf_fit is not None and not isinstance(erf_fit, bool):
        raise table_error("output", "erf_fit", f"must be true or false, got {toml_text(erf_fit)}")
    points = out.get("points", [])
    if not isinstance(points, list) or any(
        not isinstance(p, (list, tuple)) or len(p) != 2 for p in points
    ):
        raise table_error(
            "output", "points", f"must be a list of [r, z] pairs (m), got {toml_text(points)}"
        )
    pts = tuple(
        (table_number("output", "points", p[0]), table_number("output", "points", p[1]))
        for p in points
    )
    return _Output(out_dir, name, tuple(dict.fromkeys(files)), erf_fit, pts)


def case_from_dict(
    data: Mapping[str, Any],
    base_dir: str | os.PathLike[str] = ".",
    *,
    name: str = "case",
    path: str | os.PathLike[str] | None = None,
    writes: bool = True,
) -> Case:
    """Check the tables of a case (as a case file's, see the module docstring) and build its
    cell (meshing a shape).

    Parameters
    ----------
    data : dict
        The sections (``"mesh"``, ``"boundaries"``, ``"material"``, ``"solve"``,
        ``"output"``) as dicts; tuples and numpy scalars are taken for lists and numbers.
    base_dir : path
        What a relative mesh file and output directory are relative to (a case file's
        directory in :func:`load_case`).
    name : str
        The default file stem of the outputs (``[output] name``).
    path : path, optional
        The case file the tables come from, if any (``Case.path``).
    writes : bool
        False for a case that writes no files (a sweep's): ``[output]`` then refuses
        ``directory``, ``name`` and ``files``, and ``Case.files`` is empty.

    Raises
    ------
    InputError
        Naming the section and key, as :func:`load_case`.
    """
    # material first: the grain size sets the shape's default element size
    tables, base, d, material = _tables_of(data, base_dir)
    cell, shape = _mesh(tables, base, table_of(tables, "boundaries"), d)
    s = _solve_of(tables)
    allowed = ELEMENTS[type(cell.mesh)]
    if s.element is not None and s.element not in allowed:
        raise table_error(
            "solve",
            "element",
            f"must be {one_of(allowed)} on this {type(cell.mesh).__name__} mesh, got "
            f"{toml_text(s.element)}",
        )
    check_incline_case(cell, s.theta, tables)
    o = _output_of(tables, base, name, writes)
    if not writes and "time" in tables:
        raise table_error("time", None, "not used here: a sweep solves steady cells")
    moving = [t for t, (kind, _) in cell.conditions.items() if kind in ("rough", "plate")]
    erf_fit = shape in _ERF_SHAPES if o.erf_fit is None else o.erf_fit
    if erf_fit and not cell.tags_of("free_surface"):
        raise table_error("output", "erf_fit", "needs a free_surface tag")
    if o.points:  # refused now rather than after the solve (refining keeps the domain)
        from ..fem.mesh import locate

        try:
            locate(cell.mesh, np.array(o.points, dtype=float).T, what="points")
        except ValueError as err:  # "points: a point is outside the mesh: (r, z) m ..."
            raise table_error("output", "points", str(err).split(": ", 1)[-1]) from None
    return Case(
        path=None if path is None else Path(path),
        cell=cell,
        d=d,
        material=material,
        **_fields_of(s),
        **_fields_of(dataclasses.replace(o, erf_fit=erf_fit)),
        shape=shape,
        raw=tables,
        time=time_of(tables, s.form, moving),
    )


def load_case(path: str | os.PathLike[str]) -> Case:
    """Read and check the case file ``path`` (TOML) and build its cell (meshing a shape):
    :func:`case_from_dict` of its tables, relative paths relative to the file's directory.

    Raises
    ------
    InputError
        Naming the section and key: a file that is not TOML, an unknown section or key, a
        value of the wrong type or out of range, a mesh file that cannot be read, a tag
        without condition (see :class:`~granular_fluidity.cells.mesh_cell.MeshCell`).
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as err:
        raise InputError(f"cannot read the case file {str(path)!r}: {err.strerror}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise InputError(f"the case file {str(path)!r} is not valid TOML: {err}") from None
    return case_from_dict(data, path.resolve().parent, name=path.stem, path=path)


def normalize_case(
    data: Mapping[str, Any], base_dir: str | os.PathLike[str] = ".", *, writes: bool = True
) -> dict[str, Any]:
    """The canonical JSON form of a case's tables, checked as far as it can be without
    meshing (:func:`case_from_dict` of it builds the same case; the shape's own numbers are
    checked when it meshes).

    Defaults are filled in where they do not depend on the mesh (``[solve]`` form, refine and
    G; ``[output]`` erf_fit), numbers are floats but for
    ``refine`` and the integer fields of ``[solve.options]``, ``[material]`` holds every field
    of the material, ``[solve.options]`` and ``[solve.guards]`` only the fields that differ
    from the defaults, and conditions are ``"smooth"``, ``"free_surface"`` or ``[kind,
    rate]``. A mesh file's path is made absolute (relative to ``base_dir``) and its
    content's SHA-256 is added as ``[mesh] sha256``. Empty sections are left out.

    Raises
    ------
    InputError
        Naming the section and key, as :func:`case_from_dict` does for the same tables.
    """
    tables, base, d, material = _tables_of(data, base_dir)
    mesh = table_of(tables, "mesh", required=True)
    boundaries = table_of(tables, "boundaries")
    conds = _conditions(boundaries)
    shape: str | None = None
    if _mesh_source(mesh):
        path, kind, rate, sha = _mesh_file(mesh, base)
        if not conds:
            raise table_error(
                "boundaries", None, "a mesh file needs a condition for each of its tags"
            )
        norm_mesh: dict[str, Any] = {"file": str(path), "sha256": sha, "kind": kind, "rate": rate}
    else:
        shape, _, kwargs = _shape_args(mesh)
        norm_mesh = {"shape": shape, **{k: canonical(v) for k, v in kwargs.items()}}
    s = _solve_of(tables)
    o = _output_of(tables, base, "case", writes)
    out: dict[str, Any] = {
        "mesh": norm_mesh,
        "boundaries": {t: c if isinstance(c, str) else list(c) for t, c in conds.items()},
        "material": {**dataclasses.asdict(material), "d": d},
    }
    solve: dict[str, Any] = {"form": s.form, "refine": s.refine, "G": s.G}
    if s.element is not None:
        solve["element"] = s.element
    solve.update({} if s.theta is None else {"theta": s.theta})
    for key, obj in (("options", s.options), ("guards", s.guards)):
        changed = non_default(obj)
        if changed:
            solve[key] = changed
    out["solve"] = solve
    output: dict[str, Any] = {
        "erf_fit": shape in _ERF_SHAPES if o.erf_fit is None else o.erf_fit,
    }
    if o.points:
        output["points"] = [list(p) for p in o.points]
    if writes:
        raw_out = table_of(tables, "output")
        if "directory" in raw_out:
            output["directory"] = str(o.out_dir)
        if "name" in raw_out:
            output["name"] = o.name
        if "files" in raw_out:
            output["files"] = list(o.files)
    out["output"] = output
    tm = time_of(tables, s.form)
    if tm is not None:
        out["time"] = tm.normalized()
    return {k: v for k, v in out.items() if v != {}}
