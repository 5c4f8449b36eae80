"""Check that a built HTML site loads nothing from another host.

A page may link anywhere (``<a href>``), but every resource it loads (scripts, style sheets,
images, fonts, frames, media; also ``url(...)`` in inline styles and CSS files) must come from
the site itself, so that the documentation works without a network.

Usage::

    python docs/check_offline.py <built html directory>

Exit status 1, with one line per external resource, if there are any.
"""

from __future__ import annotations

import re
import sys
from html.parser import HTMLParser
from pathlib import Path

#: (tag, attribute) pairs that load a resource when the page is shown.
LOADING = {
    ("script", "src"),
    ("img", "src"),
    ("img", "srcset"),
    ("source", "src"),
    ("source", "srcset"),
    ("iframe", "src"),
    ("embed", "src"),
    ("object", "data"),
    ("audio", "src"),
    ("video", "src"),
    ("video", "poster"),
    ("input", "src"),
}
#: ``<link rel=...>`` values that load what ``href`` names.
LOADING_RELS = {"stylesheet", "icon", "preload", "modulepreload", "prefetch", "manifest"}
_EXTERNAL = re.compile(r"^\s*(https?:)?//", re.IGNORECASE)
_CSS_URL = re.compile(r"url\(\s*['\"]?((?:https?:)?//[^'\")\s]+)", re.IGNORECASE)


class _Loads(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.external: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = {k: v or "" for k, v in attrs}
        for (t, attr), value in ((k, a.get(k[1], "")) for k in LOADING if k[0] == tag):
            if value and _EXTERNAL.match(value):
                self.external.append(f"<{t} {attr}={value}>")
        loads = tag == "link" and LOADING_RELS & set(a.get("rel", "").lower().split())
        if loads and _EXTERNAL.match(a.get("href", "")):
            self.external.append(f"<link rel={a['rel']} href={a['href']}>")
        self.external += [f"style url({u})" for u in _CSS_URL.findall(a.get("style", ""))]

    def handle_data(self, data: str) -> None:
        if self.lasttag == "style":
            self.external += [f"<style> url({u})" for u in _CSS_URL.findall(data)]


def external_loads(html: str) -> list[str]:
    """The resources ``html`` loads from another host."""
    parser = _Loads()
    parser.feed(html)
    return parser.external


def check_site(root: Path) -> list[str]:
    """``file: resource`` for every external resource of the HTML and CSS files under
    ``root``."""
    found = []
    for path in sorted(root.rglob("*.html")):
        found += [f"{path.relative_to(root)}: {r}" for r in external_loads(path.read_text())]
    for path in sorted(root.rglob("*.css")):
        found += [f"{path.relative_to(root)}: url({u})" for u in _CSS_URL.findall(path.read_text())]
    return found


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1 or not Path(args[0]).is_dir():
        print(__doc__.strip().splitlines()[0], "\nusage: check_offline.py <html dir>")
        return 2
    found = check_site(Path(args[0]))
    for line in found:
        print(line)
    print(f"{len(found)} external resource(s) in {args[0]}")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
