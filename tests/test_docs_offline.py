"""The documentation's offline check (docs/check_offline.py, run by CI on the built site): a
page that loads a script, a style sheet, an image or a CSS ``url()`` from another host is
reported; links to other sites, and resources of the site itself, are not."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

_PATH = Path(__file__).resolve().parents[1] / "docs" / "check_offline.py"
_spec = importlib.util.spec_from_file_location("check_offline", _PATH)
check_offline = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(check_offline)


@pytest.mark.parametrize(
    "html",
    [
        '<script src="https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-chtml.js"></script>',
        '<script defer src="//cdn.example.org/x.js"></script>',
        '<link rel="stylesheet" href="https://fonts.googleapis.com/css?family=Lato">',
        '<img src="http://example.org/a.png">',
        "<div style=\"background: url('https://example.org/bg.png')\"></div>",
        "<style>@font-face { src: url(https://example.org/f.woff2); }</style>",
    ],
)
def test_a_resource_from_another_host_is_reported(html):
    assert len(check_offline.external_loads(html)) == 1


def test_links_and_local_resources_are_not_reported():
    html = (
        '<a href="https://doi.org/10.1073/pnas.1219153110">paper</a>'
        '<link rel="canonical" href="https://example.org/">'
        '<script src="_static/mathjax/tex-svg-full.js?v=1"></script>'
        '<link rel="stylesheet" href="_static/styles/theme.css">'
        '<img src="../benchmarks/results/robustness_h0.25d_random.png">'
    )
    assert check_offline.external_loads(html) == []


def test_a_site_is_checked_file_by_file(tmp_path):
    (tmp_path / "a.html").write_text('<script src="https://cdn.example.org/m.js"></script>')
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "b.css").write_text("body { background: url(//example.org/x.png) }")
    (tmp_path / "c.html").write_text('<a href="https://example.org">ok</a>')
    found = check_offline.check_site(tmp_path)
    assert found == [
        "a.html: <script src=https://cdn.example.org/m.js>",
        "sub/b.css: url(//example.org/x.png)",
    ]
    assert check_offline.main([str(tmp_path)]) == 1
    (tmp_path / "a.html").unlink()
    (tmp_path / "sub" / "b.css").unlink()
    assert check_offline.main([str(tmp_path)]) == 0
