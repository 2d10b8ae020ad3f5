"""`write_calibration`: put the results of `g2p calibrate` into the daemon's TOML config.

The host measures in the daemon's current calibration (docs/protocol.md §14): the joint
angles read at the zero posture, which encoders count the wrong way, and the soft limits
found by a slow sweep. This module turns those into config values, with the file's
comments and layout kept (tomlkit), validates the result as the daemon would load it,
backs the old file up next to it and replaces it atomically. The running daemon keeps
its loaded config: the new one applies at the next start.

Zeroing and direction live in the hardware rig's `[rig.encoders.<joint>]` tables
(`offset_deg`, `direction`); other rigs have no encoder calibration, so for them only
the soft limits (`[safety] hip_deg`, `knee_deg`) are written and the reply says so.
Bring-up's other measurements, the lag and the range reached, go into `[calibration]`
(pi_controller/rig_calibration.py) for the host's experiments.
"""

from __future__ import annotations

import math
import shutil
import time
from pathlib import Path
from typing import Any

import tomlkit

from pi_controller.config import load_config
from pi_controller.errors import RigError
from pi_controller.rig_calibration import MAX_LAG_TICKS
from protocol.errors import ErrorCode, ProtocolError
from protocol.files import write_atomic

JOINTS = ("hip", "knee")


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ProtocolError(ErrorCode.BAD_MESSAGE, f"write_calibration: {where} must be a finite number")
    return float(value)


def _joint_map(body: dict[str, Any], name: str) -> dict[str, Any] | None:
    value = body.get(name)
    if value is None:
        return None
    if not isinstance(value, dict) or set(value) != set(JOINTS):
        raise ProtocolError(ErrorCode.BAD_MESSAGE,
                            f"write_calibration: {name} must map exactly hip and knee")
    return value


def plan_calibration(document: Any, body: dict[str, Any]) -> dict[str, Any]:
    """Change `document` (a tomlkit document of the config) in place; return what was written."""
    zero = _joint_map(body, "zero_deg")
    flip = _joint_map(body, "flip")
    limits = _joint_map(body, "limits_deg")
    reached = _joint_map(body, "range_deg")
    if zero is None and flip is not None:
        raise ProtocolError(ErrorCode.BAD_MESSAGE, "write_calibration: flip needs zero_deg")
    flip = flip or {j: False for j in JOINTS}
    zero_deg = {j: _number(zero[j], f"zero_deg.{j}") if zero is not None else 0.0 for j in JOINTS}
    sign = {}
    for j in JOINTS:
        if not isinstance(flip[j], bool):
            raise ProtocolError(ErrorCode.BAD_MESSAGE, f"write_calibration: flip.{j} must be true or false")
        sign[j] = -1.0 if flip[j] else 1.0
    rig = document.get("rig", {})
    encoders: Any = rig.get("encoders") or {}
    written: dict[str, Any] = {}
    has_encoders = all(j in encoders for j in JOINTS)
    if has_encoders and zero is not None:
        for j in JOINTS:
            table = encoders[j]
            old_offset = float(table.get("offset_deg", 0.0))
            old_direction = int(table.get("direction", 1))
            # angle = direction·raw − offset; the zero posture must read 0 after the change
            table["direction"] = int(sign[j] * old_direction)
            table["offset_deg"] = round(sign[j] * (zero_deg[j] + old_offset), 4)
            written[f"rig.encoders.{j}"] = {"offset_deg": table["offset_deg"],
                                            "direction": table["direction"]}
    elif any(sign[j] < 0 for j in JOINTS) or any(abs(zero_deg[j]) > 0 for j in JOINTS):
        written["encoders"] = f"not applicable: the {rig.get('name', 'fake')} rig has no [rig.encoders]"
    for name, pairs, table in (("limits_deg", limits, "safety"), ("range_deg", reached, "calibration")):
        if pairs is None:
            continue
        if table not in document:
            document[table] = tomlkit.table()
        for j in JOINTS:
            pair = pairs[j]
            if not isinstance(pair, list | tuple) or len(pair) != 2:
                raise ProtocolError(ErrorCode.BAD_MESSAGE,
                                    f"write_calibration: {name}.{j} must be [low, high]")
            low, high = (_number(v, f"{name}.{j}") for v in pair)
            if not low < high:  # checked as given, before a flip reverses the pair
                raise ProtocolError(ErrorCode.BAD_MESSAGE, f"write_calibration: {name}.{j} is empty")
            if has_encoders:  # into the new frame: sign·(angle − zero)
                low, high = sorted((sign[j] * (low - zero_deg[j]), sign[j] * (high - zero_deg[j])))
            document[table][f"{j}_deg"] = [round(low, 2), round(high, 2)]
            written[f"{table}.{j}_deg"] = [round(low, 2), round(high, 2)]
    if "lag_ticks" in body:
        lag = body["lag_ticks"]
        if isinstance(lag, bool) or not isinstance(lag, int) or not 0 <= lag <= MAX_LAG_TICKS:
            raise ProtocolError(ErrorCode.BAD_MESSAGE, "write_calibration: lag_ticks must be an "
                                f"integer between 0 and {MAX_LAG_TICKS}")
        if "calibration" not in document:
            document["calibration"] = tomlkit.table()
        document["calibration"]["lag_ticks"] = lag
        written["calibration.lag_ticks"] = lag
    if not written:
        raise ProtocolError(ErrorCode.BAD_MESSAGE, "write_calibration: nothing to write (give "
                            "zero_deg, limits_deg, range_deg or lag_ticks)")
    return written


def write_calibration(config_path: Path | None, body: dict[str, Any]) -> dict[str, Any]:
    """Apply `body` to the config file: validate, back up, replace. Returns the reply body."""
    if config_path is None:
        raise ProtocolError(ErrorCode.NO_CONFIG,
                            "this daemon was started without --config: there is no file to write")
    try:
        document = tomlkit.parse(config_path.read_text())
    except (OSError, tomlkit.exceptions.ParseError) as exc:
        raise ProtocolError(ErrorCode.NO_CONFIG, f"cannot read {config_path}: {exc}") from None
    written = plan_calibration(document, body)
    text = tomlkit.dumps(document)
    candidate = config_path.with_name(f".{config_path.name}.calibrated")
    candidate.write_text(text)
    try:
        config = load_config(candidate, {})
        if config.rig_name == "hardware":
            from pi_controller.hardware_config import parse_config

            parse_config(config.rig)
    except (RigError, ValueError) as exc:
        raise ProtocolError(ErrorCode.BAD_MESSAGE,
                            f"write_calibration: the result would not load: {exc}") from None
    finally:
        candidate.unlink(missing_ok=True)
    backup = config_path.with_name(f"{config_path.name}.bak-{time.strftime('%Y%m%dT%H%M%S')}")
    shutil.copy2(config_path, backup)
    write_atomic(config_path, text)
    return {"config": str(config_path), "backup": str(backup), "written": written,
            "applies": "at the daemon's next start"}
