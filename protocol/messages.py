"""The versioned envelope and the schema of every message (docs/protocol.md).

An envelope is a msgpack map `{v, type, id, ts, body}`. Unknown envelope and body
fields are ignored (on every request); a missing or mistyped known field is
`bad_message`; an unknown type is `unknown_type`; a version we do not serve is
`unsupported_version`. The one exception: an `estop` is never refused (`salvage_estop`).
"""

from __future__ import annotations

import hashlib
import itertools
import os
import re
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from protocol import codec
from protocol.errors import ErrorCode, ProtocolError
from protocol.limits import MAX_MESSAGE_BYTES, MAX_RUN_ID_LEN

PROTOCOL_VERSION = 1
SUPPORTED_VERSIONS = frozenset({1})

#: The id of an error reply to a message whose own id could not be read (too large or
#: undecodable); the daemon's dispatch uses this literal.
UNKNOWN_REQUEST_ID = "?"

RUN_ID_RE = re.compile(rf"[A-Za-z0-9_.-]{{1,{MAX_RUN_ID_LEN}}}")


@dataclass(frozen=True)
class Field:
    """One body field: its wire type(s) and whether it must be present."""

    types: tuple[type, ...]
    required: bool = False


_STR = (str,)
_NUM = (int, float)
_INT = (int,)
_MAP = (dict,)
_ARRAY = (np.ndarray,)

#: The reason of an e-stop that gives none (or one that is not a non-empty string).
DEFAULT_ESTOP_REASON = "e-stop command"

#: Requests the daemon accepts (host → daemon).
REQUESTS: dict[str, dict[str, Field]] = {
    "hello": {},
    "start_run": {
        "run_id": Field(_STR, True),
        "activations": Field(_ARRAY, True),
        "rate_hz": Field(_NUM),
        "options": Field(_MAP),
    },
    "status": {"run_id": Field(_STR)},
    "fetch": {"run_id": Field(_STR, True), "offset": Field(_INT), "max_rows": Field(_INT)},
    "list_runs": {"offset": Field(_INT), "max_runs": Field(_INT)},
    "abort": {"run_id": Field(_STR, True)},
    "estop": {"reason": Field(_STR)},
    "clear_estop": {},
    # g2p calibrate and g2p bringup (docs/protocol.md §14): angles in the daemon's current
    # calibration, degrees
    "write_calibration": {"zero_deg": Field(_MAP), "flip": Field(_MAP),
                          "limits_deg": Field(_MAP), "range_deg": Field(_MAP),
                          "lag_ticks": Field(_INT)},
}

#: Messages the daemon sends (replies on the command socket, telemetry on PUB).
REPLIES = frozenset({f"{name}_reply" for name in REQUESTS} | {"error", "telemetry"})

_ids = itertools.count(1)
_id_prefix = f"{os.getpid():x}-{os.urandom(3).hex()}"


def new_id() -> str:
    """A message id unique within this process's lifetime (pid + random + counter)."""
    return f"{_id_prefix}-{next(_ids)}"


@dataclass
class Envelope:
    """A decoded message. `id` of a reply repeats the id of its request."""

    type: str
    body: dict[str, Any] = field(default_factory=dict)
    id: str = field(default_factory=new_id)
    v: int = PROTOCOL_VERSION
    ts: float = field(default_factory=time.time)

    def encode(self) -> bytes:
        return codec.encode({"v": self.v, "type": self.type, "id": self.id, "ts": self.ts,
                             "body": self.body})


def reply_to(request: Envelope, body: Mapping[str, Any]) -> Envelope:
    return Envelope(f"{request.type}_reply", dict(body), id=request.id)


def error_reply(
    request_id: str, code: ErrorCode | str, message: str, details: Mapping[str, Any] | None = None
) -> Envelope:
    body: dict[str, Any] = {"code": str(code), "message": message}
    if details:
        body["details"] = dict(details)
    return Envelope("error", body, id=request_id)


def decode_envelope(data: bytes, max_bytes: int = MAX_MESSAGE_BYTES) -> Envelope:
    """Decode and check the envelope (not the body schema). Raises ProtocolError."""
    obj = codec.decode(data, max_bytes)
    if not isinstance(obj, dict):
        raise ProtocolError(ErrorCode.BAD_MESSAGE, "a message must be a map (the envelope)")
    v, mtype, mid = obj.get("v"), obj.get("type"), obj.get("id")
    if not isinstance(mid, str) or not mid:
        raise ProtocolError(ErrorCode.BAD_MESSAGE, "envelope field 'id' must be a non-empty string")
    if not isinstance(v, int) or isinstance(v, bool):
        raise ProtocolError(ErrorCode.BAD_MESSAGE, "envelope field 'v' must be an integer")
    if not isinstance(mtype, str):
        raise ProtocolError(ErrorCode.BAD_MESSAGE, "envelope field 'type' must be a string")
    ts = obj.get("ts", 0.0)
    if not isinstance(ts, int | float) or isinstance(ts, bool):
        raise ProtocolError(ErrorCode.BAD_MESSAGE, "envelope field 'ts' must be a number")
    body = obj.get("body", {})
    if not isinstance(body, dict):
        raise ProtocolError(ErrorCode.BAD_MESSAGE, "envelope field 'body' must be a map")
    return Envelope(mtype, body, id=mid, v=v, ts=float(ts))


def check_request(env: Envelope) -> None:
    """Check version, type and body schema of a request. Raises ProtocolError naming the problem."""
    if env.v not in SUPPORTED_VERSIONS:
        raise ProtocolError(
            ErrorCode.UNSUPPORTED_VERSION,
            f"protocol version {env.v} is not supported (this daemon speaks "
            f"{sorted(SUPPORTED_VERSIONS)})",
        )
    schema = REQUESTS.get(env.type)
    if schema is None:
        raise ProtocolError(ErrorCode.UNKNOWN_TYPE, f"unknown message type {env.type!r}")
    for name, spec in schema.items():
        if name not in env.body:
            if spec.required:
                raise ProtocolError(
                    ErrorCode.BAD_MESSAGE, f"{env.type}: missing required field {name!r}",
                    {"field": name},
                )
            continue
        value = env.body[name]
        if isinstance(value, bool) or not isinstance(value, spec.types):
            wanted = "/".join(t.__name__ for t in spec.types)
            raise ProtocolError(
                ErrorCode.BAD_MESSAGE,
                f"{env.type}: field {name!r} must be {wanted}, got {type(value).__name__}",
                {"field": name},
            )
    if "run_id" in schema and "run_id" in env.body:
        check_run_id(env.body["run_id"])  # a stray run_id elsewhere is an unknown field: ignored


def salvage_estop(data: bytes) -> Envelope | None:
    """The e-stop in a message that failed the checks, or None if it is not one.

    An e-stop is never refused: a message that decodes to a map whose `type` is
    "estop" latches whatever else it holds (any `v`, a missing or bad `id`, a body that is
    not a map, stray or mistyped fields). Its reply's id is its own when that is a
    non-empty string, else "?"; `reason` is used only when it is a non-empty string.
    """
    try:
        obj = codec.decode(data, MAX_MESSAGE_BYTES)
    except ProtocolError:
        return None
    if not isinstance(obj, dict) or obj.get("type") != "estop":
        return None
    mid = obj.get("id")
    body = obj.get("body")
    reason = body.get("reason") if isinstance(body, dict) else None
    return Envelope("estop", {"reason": reason} if isinstance(reason, str) else {},
                    id=mid if isinstance(mid, str) and mid else UNKNOWN_REQUEST_ID)


def check_run_id(run_id: object) -> str:
    """Return run_id if it matches [A-Za-z0-9_.-]{1,96} and is not "." or ".."."""
    if not isinstance(run_id, str) or not RUN_ID_RE.fullmatch(run_id) or run_id in {".", ".."}:
        shown = run_id if not isinstance(run_id, str) else run_id[:120]
        raise ProtocolError(
            ErrorCode.BAD_RUN_ID,
            f"run_id {shown!r} must match [A-Za-z0-9_.-]{{1,{MAX_RUN_ID_LEN}}}",
            {"field": "run_id"},
        )
    return run_id


def activations_hash(activations: np.ndarray) -> str:
    """sha256 over the shape and float64 little-endian bytes of a sequence (idempotence key)."""
    arr = np.ascontiguousarray(activations, dtype="<f8")
    digest = hashlib.sha256(repr(arr.shape).encode())
    digest.update(arr.tobytes())
    return digest.hexdigest()
