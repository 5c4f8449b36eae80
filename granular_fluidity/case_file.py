"""Case files: one TOML file describes a mesh cell, its conditions, material, solver and
outputs; ``granular-fluidity run case.toml`` solves it.

Every value is SI (m, rad, rad/s, m/s, Pa, kg/m^3). Sections (only ``[mesh]`` and
``material.d`` are required)::

    [mesh]                      # a named shape (granular_fluidity.shapes) and its numbers ...
    shape = "disk_split_bottom" # split_bottom, conical_floor, disk_split_bottom, rod, sphere,
    H = 0.02                    #   channel; any keyword of that function (H, Rs, Ro, angle,
    Rs = 0.04                   #   a, z_c, width, x_s, Omega, V, h, quads, floor, walls ...)
    Ro = 0.06
    h = 0.0011                  # element size (default d)
    # file = "cell.msh"         # ... or a mesh file (meshio: gmsh .msh, ...), relative to the
    # kind = "axisymmetric"     #   case file; then kind and rate (Omega in rad/s, or V in m/s
    # rate = 0.16               #   for a planar cell), and a condition for every tag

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

    [solve.options]             # any SolverOptions field (max_iter, linear_solver, ...)
    max_iter = 100

    [solve.guards]              # any Guards field (surcharge, fluidity_floor, grad_eps)

    [output]
    directory = "out"           # relative to the case file (default "out")
    name = "disk"               # file stem (default the case file's stem)
    files = ["json", "vtu", "png"]
    erf_fit = true              # the surface flow's erf fit in the JSON (default: split-bottom
                                #   shapes and channels)
    points = [[0.0, 0.02]]      # omega (and g, mu, P) at these (r, z) points in the JSON

:func:`load_case` reads and checks the whole file before anything is solved: an unknown
section or key, a value of the wrong type or out of range is an
:class:`~granular_fluidity.InputError` naming the section and the key.
:func:`run_case` solves and writes the outputs.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # Python < 3.11
    import tomli as tomllib

from ._validate import InputError
from .discretize import Guards
from .materials import GLASS_BEADS, GRAVITY, Material, check_field
from .mesh_cell import KINDS, MeshCell
from .rheology import FORMS
from .solver import SolverOptions

__all__ = ["OUTPUT_FILES", "SECTIONS", "Case", "load_case", "run_case"]

#: The sections of a case file and their keys (None: any key, checked by its section).
SECTIONS = {"mesh": None, "boundaries": None, "material": None, "solve": None, "output": None}

#: The output files a case can ask for.
OUTPUT_FILES = ("json", "vtu", "png")

_SOLVE_KEYS = ("form", "element", "refine", "G", "options", "guards")
_OUTPUT_KEYS = ("directory", "name", "files", "erf_fit", "points")
_FILE_KEYS = ("file", "kind", "rate")
_ERF_SHAPES = ("split_bottom", "conical_floor", "channel")
# options the case file sets itself (the CLI's --quiet) or that make no sense in a file
_FIXED_OPTIONS = ("verbose",)


@dataclass(frozen=True)
class Case:
    """A checked case file. ``cell`` is built; the rest are the solve's arguments."""

    path: Path
    cell: MeshCell
    d: float
    material: Material
    form: str = "pnas2013"
    element: str | None = None
    refine: int = 0
    G: float = GRAVITY
    options: SolverOptions = field(default_factory=SolverOptions)
    guards: Guards = field(default_factory=Guards)
    out_dir: Path = Path("out")
    name: str = "case"
    files: tuple[str, ...] = OUTPUT_FILES
    erf_fit: bool = False
    points: tuple[tuple[float, float], ...] = ()
    shape: str | None = None
    raw: dict = field(default_factory=dict, repr=False)


def _err(section: str, key: str | None, message: str) -> InputError:
    where = f"[{section}]" + (f" {key}" if key else "")
    return InputError(f"{where}: {message}")


def _table(data: dict, section: str, required: bool = False) -> dict:
    val = data.get(section)
    if val is None:
        if required:
            raise _err(section, None, "this section is required")
        return {}
    if not isinstance(val, dict):
        raise _err(section, None, f"must be a table ([{section}]), got {type(val).__name__}")
    return val


def _unknown(section: str, table: dict, allowed) -> None:
    for key in table:
        if key not in allowed:
            raise _err(
                section,
                key,
                f"unknown key; the keys of [{section}] are {', '.join(sorted(allowed))}",
            )


def _number(section: str, key: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _err(section, key, f"must be a number, got {value!r}")
    if not math.isfinite(value):
        raise _err(section, key, f"must be finite, got {value!r}")
    return float(value)


def _condition(tag: str, value):
    """A TOML condition as MeshCell takes it."""
    if isinstance(value, str):
        return value
    if isinstance(value, dict) and len(value) == 1:
        ((kind, rate),) = value.items()
        if kind in ("rough", "plate"):
            return (kind, _number("boundaries", tag, rate))
    if isinstance(value, list) and len(value) == 2 and value[0] in ("rough", "plate"):
        return (value[0], _number("boundaries", tag, value[1]))
    raise _err(
        "boundaries",
        tag,
        'a condition is "smooth", "free_surface", {rough = rate} '
        f"or {{plate = rate}}, got {value!r}",
    )


def _checked(section: str, key: str | None, fn, *args, **kwargs):
    """Call ``fn``; its InputError or TypeError becomes an InputError naming the section."""
    try:
        return fn(*args, **kwargs)
    except (InputError, TypeError) as err:
        raise _err(section, key, str(err)) from None


def _mesh(data: dict, base: Path, boundaries: dict, d: float | None):
    from . import (
        shapes as shapes_mod,  # imports gmsh lazily, only when a shape is built
    )

    mesh = _table(data, "mesh", required=True)
    has_shape, has_file = "shape" in mesh, "file" in mesh
    if has_shape == has_file:
        raise _err(
            "mesh",
            None,
            'give either shape = "<name>" (one of '
            f'{", ".join(shapes_mod.SHAPES)}) or file = "<path>"',
        )
    conds = {tag: _condition(tag, v) for tag, v in boundaries.items()}
    if has_file:
        _unknown("mesh", mesh, _FILE_KEYS)
        f = mesh["file"]
        if not isinstance(f, str):
            raise _err("mesh", "file", f"must be a path (a string), got {f!r}")
        path = (base / f) if not Path(f).is_absolute() else Path(f)
        if not path.is_file():
            raise _err("mesh", "file", f"no such file: {str(path)!r}")
        kind = mesh.get("kind", "axisymmetric")
        if kind not in KINDS:
            raise _err(
                "mesh", "kind", f"must be one of {', '.join(map(repr, KINDS))}, got {kind!r}"
            )
        rate = _number("mesh", "rate", mesh.get("rate", 1.0))
        if not conds:
            raise _err("boundaries", None, "a mesh file needs a condition for each of its tags")
        try:
            import meshio

            m = meshio.read(str(path))
        except (Exception, SystemExit) as err:  # meshio exits on a file no reader takes
            raise _err(
                "mesh",
                "file",
                f"cannot read {str(path)!r}: {err if str(err) else type(err).__name__}",
            ) from None
        try:
            return MeshCell.from_meshio(m, conds, kind=kind, rate=rate), None
        except (InputError, TypeError) as err:  # a tag or condition, or the mesh itself
            about_tags = "condition" in str(err) or "tag" in str(err)
            raise (
                _err("boundaries", None, str(err)) if about_tags else _err("mesh", "file", str(err))
            ) from None
    name = mesh["shape"]
    if name not in shapes_mod.SHAPES:
        raise _err(
            "mesh",
            "shape",
            f"must be one of {', '.join(map(repr, shapes_mod.SHAPES))}, got {name!r}",
        )
    fn = shapes_mod.SHAPES[name]
    params = inspect.signature(fn).parameters
    kwargs = {k: v for k, v in mesh.items() if k != "shape"}
    _unknown("mesh", kwargs, [p for p in params if p != "d"])
    missing = [
        p
        for p, spec in params.items()
        if spec.default is inspect.Parameter.empty and p not in kwargs
    ]
    if missing:
        raise _err("mesh", missing[0], f"shape {name!r} needs {', '.join(missing)}")
    if d is not None:
        kwargs["d"] = d
    try:
        cell = fn(**kwargs)
    except (InputError, TypeError) as err:
        key = next((k for k in kwargs if str(err).startswith(k + " ")), None)
        raise _err("mesh", key, str(err)) from None
    if conds:
        for tag in conds:
            if tag not in cell.conditions:
                raise _err(
                    "boundaries",
                    tag,
                    f"shape {name!r} has no tag {tag!r}; its tags are {', '.join(cell.conditions)}",
                )
        merged = {**cell.conditions, **conds}
        cell = _checked(
            "boundaries", None, MeshCell, cell.mesh, merged, kind=cell.kind, rate=cell.rate
        )
    return cell, name


def _dataclass_from(section: str, table: dict, cls, base=None, skip=()):
    names = [f.name for f in dataclasses.fields(cls) if f.name not in skip]
    _unknown(section, table, names)
    kwargs = dict(table)
    for k, v in kwargs.items():
        if isinstance(v, list):
            kwargs[k] = tuple(v)
    try:
        return dataclasses.replace(base, **kwargs) if base is not None else cls(**kwargs)
    except (InputError, TypeError, ValueError) as err:
        key = next((k for k in kwargs if k in str(err)), None)
        raise _err(section, key, str(err)) from None


def load_case(path: str | Path) -> Case:
    """Read and check the case file ``path`` (TOML) and build its cell (meshing a shape).

    Raises
    ------
    InputError
        Naming the section and key: a file that is not TOML, an unknown section or key, a
        value of the wrong type or out of range, a mesh file that cannot be read, a tag
        without condition (see :class:`~granular_fluidity.mesh_cell.MeshCell`).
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
    for sec in data:
        if sec not in SECTIONS:
            raise _err(
                sec,
                None,
                f"unknown section; the sections are {', '.join(f'[{s}]' for s in SECTIONS)}",
            )
    base = path.resolve().parent
    # material first: the grain size sets the shape's default element size
    mat = dict(_table(data, "material"))
    _unknown("material", mat, [f.name for f in dataclasses.fields(Material)])
    if "d" not in mat:
        raise _err("material", "d", "the grain diameter d (m) is required")
    values = {}
    for k, v in mat.items():
        values[k] = _checked("material", k, check_field, k, _number("material", k, v))
    d = values.pop("d")
    material = dataclasses.replace(GLASS_BEADS, **values)
    cell, shape = _mesh(data, base, _table(data, "boundaries"), d)

    solve = _table(data, "solve")
    _unknown("solve", solve, _SOLVE_KEYS)
    form = solve.get("form", "pnas2013")
    if form not in FORMS:
        raise _err("solve", "form", f"must be one of {', '.join(map(repr, FORMS))}, got {form!r}")
    element = solve.get("element")
    from .mesh_cell import ELEMENTS

    allowed = ELEMENTS[type(cell.mesh)]
    if element is not None and element not in allowed:
        raise _err(
            "solve",
            "element",
            f"must be one of {', '.join(map(repr, allowed))} on "
            f"this {type(cell.mesh).__name__} mesh, got {element!r}",
        )
    refine = solve.get("refine", 0)
    if isinstance(refine, bool) or not isinstance(refine, int) or not 0 <= refine <= 8:
        raise _err("solve", "refine", f"must be an integer in [0, 8], got {refine!r}")
    G = _number("solve", "G", solve.get("G", GRAVITY))
    if G <= 0:
        raise _err("solve", "G", f"must be in (0, inf) m/s^2, got {G!r}")
    options = _dataclass_from(
        "solve.options", _table(solve, "options"), SolverOptions, skip=_FIXED_OPTIONS
    )
    guards = _dataclass_from("solve.guards", _table(solve, "guards"), Guards)

    out = _table(data, "output")
    _unknown("output", out, _OUTPUT_KEYS)
    directory = out.get("directory", "out")
    if not isinstance(directory, str) or not directory:
        raise _err("output", "directory", f"must be a path (a string), got {directory!r}")
    out_dir = Path(directory) if Path(directory).is_absolute() else base / directory
    if out_dir.exists() and not out_dir.is_dir():
        raise _err("output", "directory", f"{str(out_dir)!r} exists and is not a directory")
    name = out.get("name", path.stem)
    if not isinstance(name, str) or not name or "/" in name or "\\" in name:
        raise _err("output", "name", f"must be a file stem (no directory), got {name!r}")
    files = out.get("files", list(OUTPUT_FILES))
    if not isinstance(files, list) or any(f not in OUTPUT_FILES for f in files):
        raise _err(
            "output",
            "files",
            f"must be a list of {', '.join(map(repr, OUTPUT_FILES))}, got {files!r}",
        )
    erf_fit = out.get("erf_fit", shape in _ERF_SHAPES)
    if not isinstance(erf_fit, bool):
        raise _err("output", "erf_fit", f"must be true or false, got {erf_fit!r}")
    if erf_fit and not cell.tags_of("free_surface"):
        raise _err("output", "erf_fit", "needs a free_surface tag")
    points = out.get("points", [])
    if not isinstance(points, list) or any(not isinstance(p, list) or len(p) != 2 for p in points):
        raise _err("output", "points", f"must be a list of [r, z] pairs (m), got {points!r}")
    points = tuple(
        (_number("output", "points", p[0]), _number("output", "points", p[1])) for p in points
    )
    return Case(
        path=path,
        cell=cell,
        d=d,
        material=material,
        form=form,
        element=element,
        refine=refine,
        G=G,
        options=options,
        guards=guards,
        out_dir=out_dir,
        name=name,
        files=tuple(dict.fromkeys(files)),
        erf_fit=erf_fit,
        points=points,
        shape=shape,
        raw=data,
    )


def run_case(case: Case, *, verbose: bool = False) -> tuple:
    """Solve ``case`` and write its outputs into ``case.out_dir``.

    Returns ``(solution, summary, written)``: the :class:`~granular_fluidity.Solution`, the
    JSON summary dict (written if ``"json"`` is among the files) and the list of paths
    written. The summary holds :meth:`Solution.to_dict`, the material with its grain size,
    the case as read, the mesh (shape, kind, tags and their conditions, element counts), the
    erf fit of the surface flow if asked and the fields at the requested points.
    """
    from .mesh_cell import solve_mesh_cell
    from .solution import to_jsonable

    options = dataclasses.replace(case.options, verbose=verbose)
    sol = solve_mesh_cell(
        case.cell,
        case.d,
        material=case.material,
        form=case.form,
        element=case.element,
        refine=case.refine,
        guards=case.guards,
        options=options,
        G=case.G,
    )
    summary = sol.to_dict()
    cell = case.cell
    summary["material"] = dataclasses.asdict(case.material.with_grain_size(case.d))
    summary["mesh"] = {
        "shape": case.shape,
        "kind": cell.kind,
        "rate": cell.rate,
        "rate_unit": "rad/s" if cell.kind == "axisymmetric" else "m/s",
        "elements": int(sol.mesh.nelements),
        "vertices": int(sol.mesh.nvertices),
        "conditions": {k: list(v) for k, v in cell.conditions.items()},
    }
    if case.erf_fit:
        fit = sol.fit_erf()
        r, om = sol.surface_profile()
        summary.update(
            {
                "R_c_m": fit.R_c,
                "W_m": fit.W,
                "erf_max_misfit": fit.max_misfit,
                "surface_r_m": r,
                "surface_omega": om,
            }
        )
    if case.points:
        summary["points"] = [
            {
                "r_m": ri,
                "z_m": zi,
                **{f: sol.value_at(f, ri, zi) for f in ("omega", "g", "mu", "P")},
            }
            for ri, zi in case.points
        ]
    summary["case"] = case.raw
    case.out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    stem = case.out_dir / case.name
    if "json" in case.files:
        p = stem.with_suffix(".json")
        p.write_text(json.dumps(to_jsonable(summary), indent=2, allow_nan=False))
        written.append(p)
    if "vtu" in case.files:
        written.append(sol.save(stem.with_suffix(".vtu")))
    if "png" in case.files:
        from .plotting import figure_grid, plot_field, plot_omega_rz

        fig, axes = figure_grid(1, 2, figsize=(12, 4.8))
        plot_omega_rz(sol, ax=axes[0, 0])
        plot_field(sol, "g", ax=axes[0, 1])
        p = stem.with_suffix(".png")
        fig.savefig(p, dpi=130, bbox_inches="tight")
        written.append(p)
    return sol, summary, written
