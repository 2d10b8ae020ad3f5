"""The telemetry publisher's bodies: a feedback run's desired angles ride along, an open-loop
run's NaN ones do not (docs/protocol.md §9)."""

from __future__ import annotations

from typing import Any

import numpy as np

from pi_controller.run_telemetry import RunStream, TelemetryPublisher
from protocol.codec import decode
from protocol.columns import ROW_DTYPE


def published(des_deg: float) -> list[dict[str, Any]]:
    rows = np.zeros(8, dtype=ROW_DTYPE)
    rows["des_hip_deg"], rows["des_knee_deg"] = des_deg, -des_deg
    sent: list[bytes] = []
    TelemetryPublisher(sent.append, decimation=4).final(RunStream("r", 8), rows, 8, "complete")
    return [decode(m)["body"] for m in sent]


def test_desired_angles_only_when_the_run_has_them() -> None:
    feedback = published(12.5)
    assert [b["tick"] for b in feedback] == [0, 4, 7]
    assert all(b["des_hip_deg"] == 12.5 and b["des_knee_deg"] == -12.5 for b in feedback)
    assert not any("des_hip_deg" in b or "des_knee_deg" in b for b in published(np.nan))
