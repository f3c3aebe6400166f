"""The viewer's page: served (assets by URL, data from the local API) or one self-contained
file (assets and data inlined; opens offline from disk)."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from flowplan.core.io import write_atomic
from flowplan.viz.web.document import Entry, document, dumps

#: the files the page is made of, shipped as package data
ASSETS = ("index.html", "viewer.js", "viewer.css")


def asset(name: str) -> str:
    """The text of one shipped asset."""
    if name not in ASSETS:
        raise KeyError(name)
    return resources.files("flowplan.viz.web").joinpath("assets", name).read_text(encoding="utf-8")


def _script_safe(text: str) -> str:
    """Text that cannot end the <script> element it is inlined in."""
    return text.replace("</", "<\\/")


def served_html() -> str:
    """The page for the local server: it loads viewer.css / viewer.js and fetches the data."""
    return (asset("index.html").replace("<!--STYLE-->", '<link rel="stylesheet" href="viewer.css">')
            .replace("<!--DATA-->", "").replace("<!--SCRIPT-->", '<script src="viewer.js"></script>'))


def static_html(entries: list[Entry]) -> str:
    """One file with the style, the script and every item inlined (no server, no network)."""
    data = _script_safe(dumps(document(entries)))
    return (asset("index.html").replace("<!--STYLE-->", "<style>\n" + asset("viewer.css") + "</style>")
            .replace("<!--DATA-->", '<script id="flowplan-data" type="application/json">' + data + "</script>")
            .replace("<!--SCRIPT-->", "<script>\n" + _script_safe(asset("viewer.js")) + "</script>"))


def write_static(entries: list[Entry], out: str | Path) -> Path:
    """Write the self-contained page atomically."""
    return write_atomic(out, static_html(entries))


__all__ = ["ASSETS", "asset", "served_html", "static_html", "write_static"]
