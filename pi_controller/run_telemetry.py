"""Telemetry of the run in progress (docs/protocol.md §9): decimated rows, then a final message.

Only rows already on disk are published, so telemetry never shows what the journal may lose.
Sending is best effort and left to the caller's `send` (the daemon's PUB socket, or a
list in a test).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from protocol.messages import Envelope


@dataclass
class RunStream:
    """Publishing state of one run (main thread only)."""

    run_id: str
    n_ticks: int
    published: int = 0  #: next tick to publish
    run_seq: int = 0  #: messages published for this run so far


class TelemetryPublisher:
    """Publishes ticks 0, d, 2d, … of a run as they reach the disk, d the decimation."""

    def __init__(self, send: Callable[[bytes], None], decimation: int) -> None:
        self.send = send
        self.decimation = max(1, decimation)
        self.seq = 0  #: messages published since the daemon started

    def progress(self, stream: RunStream, rows: np.ndarray, n_on_disk: int) -> None:
        """Every due tick below `n_on_disk`."""
        while stream.published < n_on_disk:
            self._publish(stream, stream.published, "running", rows[stream.published])
            stream.published += self.decimation

    def final(self, stream: RunStream, rows: np.ndarray, n_rows: int, state: str) -> None:
        """Every tick still due below `n_rows`, then the last message: the final state and
        the last row (none when the run logged no row)."""
        self.progress(stream, rows, n_rows)
        self._publish(stream, max(n_rows - 1, 0), state, rows[n_rows - 1] if n_rows else None)

    def _publish(self, stream: RunStream, tick: int, state: str, row: np.void | None) -> None:
        self.seq += 1
        body: dict[str, Any] = {
            "seq": self.seq,
            "run_seq": stream.run_seq,
            "run_id": stream.run_id,
            "state": state,
            "tick": tick,
            "n_ticks": stream.n_ticks,
        }
        stream.run_seq += 1
        if row is not None:
            body.update({
                "t_s": float(row["t_start_s"]),
                "hip_deg": float(row["hip_deg"]),
                "knee_deg": float(row["knee_deg"]),
                "treadmill_mm": float(row["treadmill_mm"]),
                "activations": [float(row[f"act_m{m}"]) for m in range(3)],
                "power_w": [float(row[f"power_m{m}_w"]) for m in range(3)],
                "lateness_ms": float(row["lateness_ms"]),
            })
            desired = (float(row["des_hip_deg"]), float(row["des_knee_deg"]))
            if all(math.isfinite(d) for d in desired):  # a feedback run's desired angles
                body["des_hip_deg"], body["des_knee_deg"] = desired
        self.send(Envelope("telemetry", body).encode())
