"""The view's web server: one page on 127.0.0.1, its data as JSON, telemetry as server-sent
events.

    GET /             the page (static/index.html, view.js and view.css beside it)
    GET /config       what the page shows: live telemetry or not, the session, the leg's lengths
    GET /events       telemetry, one `data:` line of JSON per message (text/event-stream)
    GET /session      the session folder as it is now (session_data.session_state)
    GET /run?id=RUN   one recorded run, every row (session_data.run_trace)

It binds to the loopback address only: nothing on the network can reach it. Each request
is served by a thread of its own (`ThreadingHTTPServer`), so an open event stream does not
hold up the others. Nothing is fetched from elsewhere: the page, its script and its style
are files of this package.
"""

from __future__ import annotations

import errno
import json
import queue
import threading
from collections.abc import Callable
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlsplit

from host_learner.animation.leg import HIP_HEIGHT_M, SHANK_M, THIGH_M
from host_learner.errors import LearnerError
from host_learner.view.feed import TelemetryFeed
from host_learner.view.session_data import run_trace, session_state

HOST = "127.0.0.1"
#: the page's files and their content types
STATIC = {"/": ("index.html", "text/html; charset=utf-8"),
          "/view.js": ("view.js", "text/javascript; charset=utf-8"),
          "/view.css": ("view.css", "text/css; charset=utf-8")}
KEEPALIVE_S = 1.0  #: longest quiet on an event stream before a comment line is sent, s


class ViewServer(ThreadingHTTPServer):
    """The view on `HOST`:`port` (0: a free port). `feed` is the live telemetry (None: a
    recorded session only); `session` the folder shown beside it (None: none)."""

    daemon_threads = True

    def __init__(self, port: int, feed: TelemetryFeed | None, session: Path | None) -> None:
        self.feed = feed
        self.session = session
        self.closing = threading.Event()
        try:
            super().__init__((HOST, port), ViewHandler)
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                raise LearnerError(f"--port {port}: {HOST}:{port} is in use; choose another port, "
                                   "or leave --port out for a free one") from None
            raise LearnerError(f"--port {port}: cannot serve on {HOST}:{port}: "
                               f"{exc.strerror}") from None

    @property
    def url(self) -> str:
        return f"http://{HOST}:{self.server_address[1]}/"

    def config(self) -> dict[str, Any]:
        """What the page asks first: live or not, whether a session is shown, the leg (m)."""
        return {"live": self.feed is not None, "session": self.session is not None,
                "thigh_m": THIGH_M, "shank_m": SHANK_M, "hip_height_m": HIP_HEIGHT_M}

    def start(self) -> threading.Thread:
        """Serve in a thread of its own; `stop` ends it."""
        thread = threading.Thread(target=self.serve_forever, name="view-http", daemon=True)
        thread.start()
        return thread

    def stop(self) -> None:
        """End the event streams and the serving loop, close the socket and the feed."""
        self.closing.set()
        self.shutdown()
        self.server_close()
        if self.feed is not None:
            self.feed.close()


class ViewHandler(BaseHTTPRequestHandler):
    """One request to the view."""

    server: ViewServer
    protocol_version = "HTTP/1.1"

    def do_GET(self) -> None:  # noqa: N802 (the name http.server calls)
        url = urlsplit(self.path)
        if url.path in STATIC:
            name, kind = STATIC[url.path]
            self._send(HTTPStatus.OK, kind, (resources.files(__package__) / "static" / name).read_bytes())
        elif url.path == "/config":
            self._json(self.server.config())
        elif url.path == "/session":
            self._session(session_state)
        elif url.path == "/run":
            run_id = parse_qs(url.query).get("id", [""])[0]
            self._session(lambda root: run_trace(root, run_id))
        elif url.path == "/events" and self.server.feed is not None:
            self._events(self.server.feed)
        else:
            self._send(HTTPStatus.NOT_FOUND, "text/plain; charset=utf-8", b"not found\n")

    def _session(self, read: Callable[[Path], Any]) -> None:
        root = self.server.session
        if root is None:
            self._json({"error": "no session"}, HTTPStatus.NOT_FOUND)
            return
        try:
            self._json(read(root))
        except LearnerError as exc:  # a session still being written, or a run it lacks
            self._json({"error": str(exc)}, HTTPStatus.CONFLICT)

    def _events(self, feed: TelemetryFeed) -> None:
        self.send_response(HTTPStatus.OK)
        self.send_header("Content-Type", "text/event-stream")
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        page = feed.open_page()
        try:
            while not self.server.closing.is_set():
                try:
                    line = f"data: {page.get(timeout=KEEPALIVE_S)}\n\n"
                except queue.Empty:
                    line = ":\n\n"  # a comment: finds a page that has gone
                self.wfile.write(line.encode())
                self.wfile.flush()
        except (BrokenPipeError, ConnectionResetError):
            pass
        finally:
            feed.close_page(page)
            self.close_connection = True

    def _json(self, obj: Any, status: HTTPStatus = HTTPStatus.OK) -> None:
        self._send(status, "application/json", json.dumps(obj, allow_nan=False).encode())

    def _send(self, status: HTTPStatus, kind: str, data: bytes) -> None:
        self.send_response(status)
        self.send_header("Content-Type", kind)
        self.send_header("Content-Length", str(len(data)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.wfile.write(data)

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 (http.server's name)
        """Quiet: the view prints its URL once, not a line per request."""
