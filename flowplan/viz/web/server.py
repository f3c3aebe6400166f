"""The viewer's local server (standard library only): the page, its two assets, and the data
as JSON, each item built when first asked for. Bound to 127.0.0.1 unless told otherwise; it
serves only what it was given, never files from disk by path.

Routes: ``/`` the page, ``/viewer.js``, ``/viewer.css``, ``/api/index.json`` the scene list,
``/api/item/<n>.json`` entry n.
"""

from __future__ import annotations

import re
import threading
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

from flowplan.viz.web.document import Entry, dumps
from flowplan.viz.web.page import asset, served_html

_ITEM = re.compile(r"^/api/item/(\d+)\.json$")
_TYPES = {".js": "text/javascript; charset=utf-8", ".css": "text/css; charset=utf-8",
          ".json": "application/json", ".html": "text/html; charset=utf-8"}


class ViewerServer(ThreadingHTTPServer):
    """An HTTP server over a fixed list of entries."""

    daemon_threads = True

    def __init__(self, entries: list[Entry], host: str = "127.0.0.1", port: int = 8765, *, quiet: bool = True):
        self.entries = entries
        self.quiet = quiet
        self._lock = threading.Lock()
        self._cache: dict[int, bytes] = {}
        super().__init__((host, port), _Handler)

    @property
    def url(self) -> str:
        host, port = self.server_address[:2]
        return f"http://{host}:{port}/"

    def item_bytes(self, n: int) -> bytes:
        with self._lock:  # each item is built once, even when asked for twice at the same time
            if n not in self._cache:
                self._cache[n] = dumps(self.entries[n].item()).encode()
            return self._cache[n]

    def index_bytes(self) -> bytes:
        return dumps([e.summary for e in self.entries]).encode()


class _Handler(BaseHTTPRequestHandler):
    server: ViewerServer

    def _send(self, body: bytes, suffix: str, status: HTTPStatus = HTTPStatus.OK) -> None:
        self.send_response(status)
        self.send_header("Content-Type", _TYPES[suffix])
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def do_HEAD(self):  # noqa: N802 (the http.server naming)
        self.do_GET()

    def do_GET(self):  # noqa: N802
        route = self.path.split("?", 1)[0].split("#", 1)[0]
        try:
            if route in ("/", "/index.html"):
                return self._send(served_html().encode(), ".html")
            if route in ("/viewer.js", "/viewer.css"):
                return self._send(asset(route[1:]).encode(), route[route.rindex("."):])
            if route == "/api/index.json":
                return self._send(self.server.index_bytes(), ".json")
            m = _ITEM.match(route)
            if m and int(m.group(1)) < len(self.server.entries):
                return self._send(self.server.item_bytes(int(m.group(1))), ".json")
        except Exception as e:  # a broken item is reported to the page, the server keeps serving
            msg = dumps({"error": f"{type(e).__name__}: {e}"}).encode()
            return self._send(msg, ".json", HTTPStatus.INTERNAL_SERVER_ERROR)
        self._send(dumps({"error": f"no such page: {route}"}).encode(), ".json", HTTPStatus.NOT_FOUND)

    def log_message(self, format, *args):  # noqa: A002 (the http.server signature)
        if not self.server.quiet:
            super().log_message(format, *args)


__all__ = ["ViewerServer"]
