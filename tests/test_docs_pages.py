"""The documentation's generated pages and page sources: the API reference lists the public
names only (docs/api_pages.py), its titles are short, the CLI page states each default once,
and getting started shows the command a user types with its output."""

from __future__ import annotations

import argparse
import importlib.util
import re
from pathlib import Path

import pytest

import granular_fluidity
from granular_fluidity.cli.parser import build_parser

DOCS = Path(__file__).resolve().parents[1] / "docs"
_spec = importlib.util.spec_from_file_location("api_pages", DOCS / "api_pages.py")
api_pages = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(api_pages)

pytest.importorskip("sphinx")  # the constants' summaries are read with sphinx.pycode


@pytest.fixture(scope="module")
def api(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("api")
    api_pages.write_api_pages(out)
    return out


def _private_or_internal(module: str) -> bool:
    return any(p.startswith("_") for p in module.split(".")) or module not in api_pages.API_MODULES


def test_the_api_pages_are_the_public_modules_only(api):
    pages = sorted(p.stem for p in api.glob("*.rst"))
    modules = [p for p in pages if p not in ("index", "granular_fluidity")]
    assert modules == sorted(api_pages.API_MODULES)
    assert not [m for m in modules if _private_or_internal(m)]
    for internal in (
        "granular_fluidity._validate",
        "granular_fluidity.fem.assembly",
        "granular_fluidity.cli.main",
    ):
        assert not (api / f"{internal}.rst").exists()
    index = (api / "index.rst").read_text()
    listed = re.findall(r"^   (granular_fluidity\S*)$", index, flags=re.M)
    assert listed == ["granular_fluidity", *api_pages.API_MODULES]
    assert "_validate" not in index and "fem." not in index and "solve.strategy" not in index


def test_every_public_name_is_documented_once(api):
    where = api_pages.pages()
    documented = set(where.values())
    for n in granular_fluidity.__all__:
        if n != "__version__":
            assert any(d.endswith(f".{n}") for d in documented), n
    assert len(documented) == len(where)
    assert not [d for d in documented if any(p.startswith("_") for p in d.split(".")[:-1])]
    assert len(documented) < 140  # what a user imports, not every internal helper
    # InputError, defined in a private module, is documented on the namespace page
    assert where["granular_fluidity._validate.InputError"] == "granular_fluidity.InputError"
    assert ".. autoexception:: InputError" in (api / "granular_fluidity.rst").read_text()


def test_references_to_internal_names_are_code_not_broken_links():
    names = api_pages.aliases()
    documented = set(api_pages.pages().values())
    assert api_pages.resolve(names, documented, "~granular_fluidity.fem.mesh.rz_mesh") == (
        None,
        True,
    )
    assert api_pages.resolve(names, documented, "granular_fluidity.flows") == (None, True)
    assert api_pages.resolve(names, documented, "granular_fluidity.InputError") == (
        "granular_fluidity.InputError",
        False,
    )
    assert api_pages.resolve(names, documented, "cells.annular.AnnularCell") == (
        "granular_fluidity.cells.annular.AnnularCell",
        False,
    )
    assert api_pages.resolve(names, documented, "granular_fluidity.no_such_name") == (None, False)


def test_page_titles_are_short(api):
    titles = [p.read_text().splitlines()[0] for p in api.glob("granular_fluidity.*.rst")]
    assert titles and max(len(t) for t in titles) <= 30, max(titles, key=len)
    assert not [t for t in titles if "granular_fluidity" in t]
    for template in (DOCS / "_templates" / "autosummary").glob("*.rst"):
        assert template.read_text().startswith("{{ objname | escape | underline }}"), template
    conf = (DOCS / "conf.py").read_text()
    assert 'html_css_files = ["custom.css"]' in conf
    css = (DOCS / "_static" / "custom.css").read_text()
    assert "overflow-wrap: anywhere" in css and ".bd-sidebar-primary" in css


def _options(parser: argparse.ArgumentParser):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                yield from _options(sub)
        elif action.option_strings and action.help not in (None, argparse.SUPPRESS):
            yield parser.prog, action


def test_the_cli_page_states_each_default_once():
    page = (DOCS / "cli.md").read_text()
    directive = re.search(r"```\{argparse\}\n(.*?)```", page, flags=re.S)
    assert directive and ":nodefault:" in directive[1]  # no "Default: ..." under each flag
    prose = page[: directive.start()]
    # the prose states no default value (the help of each flag does)
    assert not re.search(r"by default|\(default|defaults? (?:is |of |to )?[0-9'\"`]", prose, re.I)
    for prog, action in _options(build_parser()):
        if action.nargs == 0 or action.dest == "help":  # store_true and the like
            continue
        assert action.help.count("default") == 1, (prog, action.option_strings, action.help)


def _cells(page: str) -> list[tuple[str, str]]:
    """(options, source) of each code cell of a MyST page."""
    cells = re.findall(r"```\{code-cell\} ipython3\n(.*?)```", page, flags=re.S)
    out = []
    for c in cells:
        head = re.match(r"((?::\w+:.*\n)*)\n?", c)
        out.append((head[1], c[head.end() :]))
    return out


def test_getting_started_shows_the_command_not_the_plumbing():
    page = (DOCS / "getting_started.md").read_text()
    cells = _cells(page)
    shown = [src for opts, src in cells if "remove-input" not in opts and "remove-cell" not in opts]
    assert not [s for s in shown if "subprocess" in s]
    (runner,) = [src for opts, src in cells if "subprocess" in src]
    command = re.search(r'^COMMAND = "(.*)"$', runner, flags=re.M)[1]
    two = re.search(r"## The two commands\n\n```bash\n(.*?)\n", page)[1]
    assert two.split(" && ", 1)[1] == command == "granular-fluidity split-bottom --out out"
    assert 'print(f"$ {COMMAND}")' in runner  # the output starts with the command it ran
