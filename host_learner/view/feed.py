"""The telemetry stream, fanned out to every open page.

One thread subscribes to the daemon's PUB socket (`protocol.telemetry.TelemetrySubscriber`,
CURVE when keys are given) and hands each message, as one line of JSON, to a queue per
open page. It only receives: the view never sends the daemon anything, and a PUB socket
never waits for a subscriber, so however slow a page is, the daemon is not held up.
"""

from __future__ import annotations

import json
import math
import queue
import threading
from typing import Any

from protocol.telemetry import TelemetrySubscriber
from protocol.transport import ClientKeys

#: messages kept for a page that has not taken them yet; older ones are dropped (as PUB does)
PAGE_QUEUE = 256
POLL_S = 0.2  #: how often the thread looks whether it should stop, s


class TelemetryFeed:
    """Receives telemetry from `endpoint` in a thread of its own until `close`."""

    def __init__(self, endpoint: str, keys: ClientKeys | None) -> None:
        self.endpoint = endpoint
        self._keys = keys
        self._pages: list[queue.Queue[str]] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._receive, name="view-telemetry", daemon=True)
        self._thread.start()

    def open_page(self) -> queue.Queue[str]:
        """A queue that gets every message from now on, as JSON text."""
        page: queue.Queue[str] = queue.Queue(PAGE_QUEUE)
        with self._lock:
            self._pages.append(page)
        return page

    def close_page(self, page: queue.Queue[str]) -> None:
        with self._lock:
            self._pages.remove(page)

    def close(self) -> None:
        """Stop receiving and close the socket (within POLL_S)."""
        self._stop.set()
        self._thread.join()

    def _receive(self) -> None:
        sub = TelemetrySubscriber(self.endpoint, self._keys)
        try:
            while not self._stop.is_set():
                env = sub.receive(timeout_s=POLL_S)
                if env is not None:
                    self._hand_out(message_json(env.body, env.ts, sub.missed))
        finally:
            sub.close()

    def _hand_out(self, text: str) -> None:
        with self._lock:
            pages = list(self._pages)
        for page in pages:
            while True:
                try:
                    page.put_nowait(text)
                    break
                except queue.Full:  # a page that stopped reading: drop its oldest message
                    try:
                        page.get_nowait()
                    except queue.Empty:
                        pass


def message_json(body: dict[str, Any], ts: float, missed: int) -> str:
    """One telemetry message as the page reads it: the body (docs/protocol.md §9), `ts` the
    daemon's wall time when it published the message (Unix time, s) and `missed` the
    messages lost so far."""
    return json.dumps(_finite({**body, "ts": ts, "missed": missed}), allow_nan=False)


def _finite(value: Any) -> Any:
    """`value` with every float that is not a number (NaN, ±inf) as None: JSON has none."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value
