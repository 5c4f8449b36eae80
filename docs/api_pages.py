"""The API reference of the documentation (``docs/api/``), written from the public names.

The reference documents what a user imports: the names of ``granular_fluidity.__all__`` and
the public names of the modules in :data:`API_MODULES`, each on the page of the module that
defines it. The package's other modules (the finite elements, the solver internals, the
command line's plumbing) are not listed; a docstring's reference to one of their names is
shown as code without a link (:func:`resolve`). ``docs/conf.py`` calls :func:`write_api_pages`
and connects :func:`resolve`; the tests call them on their own.
"""

from __future__ import annotations

import ast
import importlib
import inspect
import pkgutil
from pathlib import Path
from typing import Any

import granular_fluidity

PACKAGE = "granular_fluidity"

#: The modules a user imports from, and which of their ``__all__`` names are documented
#: (None: all of them). The modules that define the names of ``granular_fluidity.__all__``
#: are here too, with those names at least (a name defined in a private module is documented
#: on the page of the package namespace instead).
API_MODULES: dict[str, tuple[str, ...] | None] = {
    "granular_fluidity.cells.annular": None,
    "granular_fluidity.cells.mesh_cell": None,
    "granular_fluidity.cells.shapes": None,
    "granular_fluidity.flows.split_bottom": (
        "solve_split_bottom",
        "solve_cell",
        "ShallowLayerWarning",
        "GRAIN_FIT",
        "neighbour_start",
    ),
    "granular_fluidity.flows.mesh_cells": None,
    "granular_fluidity.flows.annular_shear": None,
    "granular_fluidity.flows.linear_shear": None,
    "granular_fluidity.flows.height_sweeps": None,
    "granular_fluidity.flows.transient": None,
    "granular_fluidity.flows.incline": (
        "solve_incline",
        "h_stop",
        "InclineResult",
        "rest_state_growth_rate",
        "INCLINE_BASES",
    ),
    "granular_fluidity.flows.incline_section": ("h_stop_chute", "h_stop_section"),
    "granular_fluidity.flows.chute": ("solve_chute",),
    "granular_fluidity.flows.heap": ("solve_heap", "HeapResult"),
    "granular_fluidity.flows.incline_transient": ("transient_incline",),
    "granular_fluidity.flows.pouliquen": None,
    "granular_fluidity.model.materials": ("Material", "GLASS_BEADS", "GRAVITY", "FIELD_RANGES"),
    "granular_fluidity.model.guards": None,
    "granular_fluidity.results.solution": ("Solution",),
    "granular_fluidity.results.transient": None,
    "granular_fluidity.results.erf_fit": ("ErfFit", "fit_erf"),
    "granular_fluidity.results.sensitivity": ("SensitivityResult", "sensitivity", "PARAMETERS"),
    "granular_fluidity.solve.options": None,
    "granular_fluidity.solve.transient": ("TimeOptions", "TIME_FORM"),
    "granular_fluidity.numerics.newton": ("SolverError",),
    "granular_fluidity.workflows.sweep": None,
    "granular_fluidity.workflows.case_file": None,
    "granular_fluidity.workflows.case_run": ("run_case", "solve_case", "case_summary"),
    "granular_fluidity.workflows.table": None,
    "granular_fluidity.workflows.fits": None,
    "granular_fluidity.calibration.calibrate": (
        "calibrate",
        "CalibrationResult",
        "IdentifiabilityWarning",
        "CALIBRATION_PARAMETERS",
    ),
    "granular_fluidity.calibration.observations": (
        "SurfaceFlow",
        "ErfObservation",
        "TorqueObservation",
        "load_surface_flows",
        "CSV_COLUMNS",
    ),
    "granular_fluidity.calibration.report": None,
    "granular_fluidity.plotting.axes": ("figure_grid",),
    "granular_fluidity.plotting.fields": None,
    "granular_fluidity.plotting.surface": (
        "plot_surface_flows",
        "plot_erf_collapse",
        "plot_Rc_vs_H",
        "plot_W_vs_H",
        "plot_W_over_d_loglog",
        "plot_shallow_scaling",
        "plot_omega_p",
    ),
    "granular_fluidity.plotting.shear": None,
    "granular_fluidity.plotting.transient": None,
}


def all_modules() -> list[str]:
    """Every module and subpackage of the package (not ``__main__``, which runs the CLI)."""
    names = []
    for m in pkgutil.walk_packages(granular_fluidity.__path__, PACKAGE + "."):
        if m.name.rpartition(".")[2] != "__main__":
            names.append(m.name)
    return sorted(names)


def _defines(module: str, name: str) -> bool:
    """True if ``name`` is assigned at the top level of ``module``'s source (a constant)."""
    tree = ast.parse(Path(importlib.import_module(module).__file__).read_text())
    for node in tree.body:
        targets: list[ast.expr] = []
        if isinstance(node, ast.Assign):
            targets = node.targets
        elif isinstance(node, ast.AnnAssign):
            targets = [node.target]
        if any(isinstance(t, ast.Name) and t.id == name for t in targets):
            return True
    return False


def home(module: str, name: str) -> str:
    """The module that defines ``name`` of ``module``'s namespace."""
    obj = getattr(importlib.import_module(module), name)
    if inspect.isclass(obj) or inspect.isfunction(obj):
        return obj.__module__
    if _defines(module, name):
        return module
    for other in all_modules():
        mod = importlib.import_module(other)
        if name in getattr(mod, "__all__", ()) and _defines(other, name):
            return other
    return module


def _names(module: str) -> list[str]:
    """The documented names of ``module`` (an error for a name it does not export)."""
    exported = list(getattr(importlib.import_module(module), "__all__", ()))
    chosen = API_MODULES[module]
    if chosen is None:
        return exported
    missing = [n for n in chosen if n not in exported]
    if missing:
        raise RuntimeError(f"API_MODULES names {missing} that {module}.__all__ does not list")
    return list(chosen)


def pages() -> dict[str, str]:
    """Documented object -> where it is documented, both as ``module.name``: each name of an
    API module defined there, and each name of ``granular_fluidity.__all__`` (defined in a
    private module: documented in the package namespace)."""
    where: dict[str, str] = {}
    for module in API_MODULES:
        for n in _names(module):
            if home(module, n) == module:
                where[f"{module}.{n}"] = f"{module}.{n}"
    for n in granular_fluidity.__all__:
        if n == "__version__":
            continue
        h = f"{home(PACKAGE, n)}.{n}"
        if h not in where:
            if not _private(h):
                raise RuntimeError(f"{PACKAGE}.{n} is defined in {h}, which API_MODULES omits")
            where[h] = f"{PACKAGE}.{n}"
    return where


def _private(dotted: str) -> bool:
    return any(part.startswith("_") for part in dotted.split(".")[1:-1])


def _summary(obj: Any, module: str, name: str) -> str:
    """The first paragraph of the docstring (of the ``#:`` comment for a constant)."""
    if inspect.isclass(obj) or inspect.isfunction(obj):
        doc = inspect.getdoc(obj) or ""
    else:
        from sphinx.pycode import ModuleAnalyzer

        doc = "\n".join(ModuleAnalyzer.for_module(module).find_attr_docs().get(("", name), []))
    return doc.strip().split("\n\n")[0].replace("\n", " ")


def short(module: str) -> str:
    """A module's name without the package's: ``cells.annular``."""
    return module.removeprefix(PACKAGE + ".")


def _module_page(module: str, where: dict[str, str]) -> str:
    names = _names(module)
    own = [n for n in names if where.get(f"{module}.{n}") == f"{module}.{n}"]
    elsewhere = [(n, where[f"{home(module, n)}.{n}"]) for n in names if n not in own]
    title = f"``{short(module)}``"
    lines = [title, "=" * len(title), "", f".. automodule:: {module}", ""]
    lines += [f".. currentmodule:: {module}", ""]
    if own:
        lines += [".. autosummary::", "   :toctree: generated", "   :nosignatures:", ""]
        lines += [f"   {n}" for n in own] + [""]
    if elsewhere:
        lines += ["Also importable from here (documented where they are defined):", ""]
        lines += [f"* :py:obj:`~{target}`" for _, target in elsewhere] + [""]
    return "\n".join(lines)


def _namespace_page(where: dict[str, str]) -> str:
    top = [
        "The package namespace",
        "=====================",
        "",
        f".. automodule:: {PACKAGE}",
        "",
        f"``from {PACKAGE} import ...`` gives these names (``{PACKAGE}.__all__``); each is "
        "documented in the module that defines it.",
        "",
        ".. list-table::",
        "   :header-rows: 1",
        "   :widths: 30 70",
        "",
        "   * - name",
        "     - summary",
    ]
    here = []
    for n in granular_fluidity.__all__:
        if n == "__version__":
            top += [
                "   * - ``__version__``",
                f'     - the package version, ``"{granular_fluidity.__version__}"`` '
                "(set once, in ``granular_fluidity/_version.py``)",
            ]
            continue
        h = home(PACKAGE, n)
        target = where[f"{h}.{n}"]
        if target == f"{PACKAGE}.{n}":
            here.append(n)
        summary = _summary(getattr(granular_fluidity, n), h, n) or n
        top += [f"   * - :py:obj:`~{target}`", f"     - {summary}"]
    top += ["", f".. currentmodule:: {PACKAGE}", ""]
    if here:
        top += ["Defined in a private module of the package, and documented here:", ""]
    for n in here:
        kind = "autoexception" if _is_exception(getattr(granular_fluidity, n)) else "autoclass"
        top += [f".. {kind}:: {n}", "   :show-inheritance:", ""]
    return "\n".join(top)


def _is_exception(obj: Any) -> bool:
    return inspect.isclass(obj) and issubclass(obj, BaseException)


def write_api_pages(out: Path) -> None:
    """Write ``index.rst``, the page of the package namespace and one page per module of
    :data:`API_MODULES` into ``out``: the module docstring, an autosummary (one generated page
    each) of the documented names it defines, and links to those it re-exports. Pages of
    modules and names that are not documented are removed."""
    out.mkdir(parents=True, exist_ok=True)
    where = pages()
    index = [
        "API reference",
        "=============",
        "",
        f"What a user imports: the package namespace (``from {PACKAGE} import ...``), then "
        "the modules with more, each with its public names. Lengths, pressures and times are "
        "in SI units (m, Pa, s) throughout the Python API; the command line takes millimetres "
        "(see :doc:`../cli`).",
        "",
        ".. toctree::",
        "   :maxdepth: 1",
        "",
        f"   {PACKAGE}",
    ]
    index += [f"   {m}" for m in API_MODULES] + [""]
    files = {"index.rst": "\n".join(index), f"{PACKAGE}.rst": _namespace_page(where) + "\n"}
    files.update({f"{m}.rst": _module_page(m, where) for m in API_MODULES})
    for fname, text in files.items():
        path = out / fname
        if not path.exists() or path.read_text() != text:  # unchanged pages stay unchanged
            path.write_text(text)
    for path in out.glob("*.rst"):
        if path.name not in files:
            path.unlink()
    documented = set(where.values())
    for path in (out / "generated").glob("*.rst"):
        if path.stem not in documented:
            path.unlink()


def aliases() -> dict[str, str | None]:
    """The names by which docstrings refer to objects of the package -> where each is
    documented (None: not documented, an internal name).

    For every name ``n`` of a module ``granular_fluidity.m``'s ``__all__``, defined in module
    ``h``: ``granular_fluidity.m.n``, ``m.n`` and ``h.n`` all mean the same object, and so does
    the bare ``n`` when only one object has that name."""
    where = pages()
    found: dict[str, str | None] = {}
    bare: dict[str, set[str]] = {}
    for module in [*all_modules(), PACKAGE]:
        mod = importlib.import_module(module)
        for n in getattr(mod, "__all__", ()):
            if n == "__version__":
                continue
            defined = f"{home(module, n)}.{n}"
            target = where.get(defined)
            found[f"{module}.{n}"] = target
            found[defined] = target
            if module != PACKAGE:
                found[f"{short(module)}.{n}"] = target
            bare.setdefault(n, set()).add(defined)
    for n, homes in bare.items():
        if len(homes) == 1:
            found.setdefault(n, where.get(next(iter(homes))))
    return found


def _exists(dotted: str) -> bool:
    """True if ``dotted`` names a module of the package or an attribute of one."""
    parts = dotted.split(".")
    if parts[0] != PACKAGE:
        return False
    for i in range(len(parts), 0, -1):
        try:
            obj: Any = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for p in parts[i:]:
            if not hasattr(obj, p):
                return False
            obj = getattr(obj, p)
        return True
    return False


def resolve(
    names: dict[str, str | None], documented: set[str] | Any, target: str
) -> tuple[str | None, bool]:
    """What a Python reference to ``target`` that Sphinx did not find means:
    ``(documented object, False)`` to link to, ``(None, True)`` for an object of the package
    that exists but is not documented (shown as code, no link), ``(None, False)`` for anything
    else (a broken reference). ``documented`` holds the full names of the documented objects
    (their members included)."""
    parts = target.lstrip(".~").split(".")
    for i in range(len(parts), 0, -1):
        key = ".".join(parts[:i])
        if key in names:
            base = names[key]
            if base is None:
                return None, True
            full = ".".join([base, *parts[i:]])
            return (full, False) if full in documented else (None, False)
    return None, _exists(".".join(parts))
