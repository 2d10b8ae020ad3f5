"""The envelope and the request schemas (docs/protocol.md §Envelope, §Requests, §run_id)."""

from __future__ import annotations

import hashlib
from typing import Any

import msgpack
import numpy as np
import pytest

from protocol import codec
from protocol.errors import ErrorCode, ProtocolError
from protocol.limits import MAX_RUN_ID_LEN
from protocol.messages import (
    PROTOCOL_VERSION,
    REPLIES,
    REQUESTS,
    Envelope,
    activations_hash,
    check_request,
    check_run_id,
    decode_envelope,
    error_reply,
    new_id,
    reply_to,
)

ACTS = np.full((4, 3), 0.5)

#: A valid body for every request type (only the required fields, plus run_id where known).
VALID_BODIES: dict[str, dict[str, Any]] = {
    "hello": {},
    "start_run": {"run_id": "r1", "activations": ACTS},
    "status": {},
    "fetch": {"run_id": "r1"},
    "list_runs": {},
    "abort": {"run_id": "r1"},
    "estop": {},
    "clear_estop": {},
    "write_calibration": {"zero_deg": {"hip": 0.0, "knee": 0.0}},
}


def raw_envelope(**fields: Any) -> bytes:
    """An envelope built field by field with plain msgpack (so it can be wrong)."""
    return codec.encode(fields)


def refused(data_or_env: bytes | Envelope, code: ErrorCode, *names: str) -> ProtocolError:
    """Decode (bytes) or check (Envelope); assert one ProtocolError of `code` naming `names`."""
    with pytest.raises(ProtocolError) as info:
        if isinstance(data_or_env, bytes):
            check_request(decode_envelope(data_or_env))
        else:
            check_request(data_or_env)
    assert info.value.code == code
    for name in names:
        assert name in info.value.message, info.value.message
    return info.value


# -- the envelope -----------------------------------------------------------------------------

def test_envelope_round_trip() -> None:
    env = Envelope("start_run", {"run_id": "r1", "activations": ACTS}, id="abc-7", ts=123.25)
    out = decode_envelope(env.encode())
    assert (out.type, out.id, out.v, out.ts) == ("start_run", "abc-7", PROTOCOL_VERSION, 123.25)
    assert out.body["run_id"] == "r1"
    np.testing.assert_array_equal(out.body["activations"], ACTS)
    check_request(out)


def test_envelope_is_a_map_of_v_type_id_ts_body() -> None:
    env = Envelope("hello", {"x": 1}, id="i-1", ts=2.5)
    assert msgpack.unpackb(env.encode(), raw=False) == {
        "v": 1, "type": "hello", "id": "i-1", "ts": 2.5, "body": {"x": 1}}


def test_ts_and_body_are_optional() -> None:
    env = decode_envelope(raw_envelope(v=1, type="hello", id="i"))
    assert env.body == {} and env.ts == 0.0
    check_request(env)


def test_integer_ts_is_accepted_as_float() -> None:
    env = decode_envelope(raw_envelope(v=1, type="hello", id="i", ts=5))
    assert env.ts == 5.0 and isinstance(env.ts, float)


@pytest.mark.parametrize("obj", [[1, "hello", "id"], 7, "hello", None, b"\x00", 1.5],
                         ids=["list", "int", "str", "nil", "bin", "float"])
def test_valid_msgpack_that_is_not_a_map_is_bad_message(obj: Any) -> None:
    refused(msgpack.packb(obj), ErrorCode.BAD_MESSAGE, "map")


@pytest.mark.parametrize("fields,name", [
    ({"v": 1, "type": "hello"}, "'id'"),
    ({"v": 1, "type": "hello", "id": ""}, "'id'"),
    ({"v": 1, "type": "hello", "id": 5}, "'id'"),
    ({"v": 1, "type": "hello", "id": None}, "'id'"),
    ({"type": "hello", "id": "i"}, "'v'"),
    ({"v": "1", "type": "hello", "id": "i"}, "'v'"),
    ({"v": 1.0, "type": "hello", "id": "i"}, "'v'"),
    ({"v": True, "type": "hello", "id": "i"}, "'v'"),
    ({"v": 1, "id": "i"}, "'type'"),
    ({"v": 1, "type": 3, "id": "i"}, "'type'"),
    ({"v": 1, "type": "hello", "id": "i", "ts": "now"}, "'ts'"),
    ({"v": 1, "type": "hello", "id": "i", "ts": True}, "'ts'"),
    ({"v": 1, "type": "hello", "id": "i", "ts": None}, "'ts'"),
    ({"v": 1, "type": "hello", "id": "i", "body": [1]}, "'body'"),
    ({"v": 1, "type": "hello", "id": "i", "body": None}, "'body'"),
], ids=["no-id", "empty-id", "int-id", "nil-id", "no-v", "str-v", "float-v", "bool-v", "no-type",
        "int-type", "str-ts", "bool-ts", "nil-ts", "list-body", "nil-body"])
def test_missing_or_mistyped_envelope_field_is_bad_message(fields: dict[str, Any], name: str) -> None:
    refused(raw_envelope(**fields), ErrorCode.BAD_MESSAGE, name)


def test_undecodable_and_oversized_bytes_raise_from_decode_envelope() -> None:
    with pytest.raises(ProtocolError) as info:
        decode_envelope(b"\xc1")
    assert info.value.code == ErrorCode.BAD_MESSAGE
    data = Envelope("hello", {}).encode()
    with pytest.raises(ProtocolError) as info:
        decode_envelope(data, max_bytes=len(data) - 1)
    assert info.value.code == ErrorCode.TOO_LARGE


@pytest.mark.parametrize("v", [0, 2, 99, -1])
def test_wrong_version_is_unsupported_version_naming_it(v: int) -> None:
    err = refused(raw_envelope(v=v, type="hello", id="i"), ErrorCode.UNSUPPORTED_VERSION, str(v))
    assert "[1]" in err.message  # and says what is served


def test_version_is_checked_before_type_and_body() -> None:
    refused(raw_envelope(v=2, type="no_such", id="i", body={"run_id": 5}),
            ErrorCode.UNSUPPORTED_VERSION, "2")


@pytest.mark.parametrize("mtype", ["no_such_thing", "", "HELLO", "hello_reply", "error", "telemetry"])
def test_unknown_type_is_unknown_type_naming_it(mtype: str) -> None:
    refused(raw_envelope(v=1, type=mtype, id="i"), ErrorCode.UNKNOWN_TYPE, repr(mtype))


def test_unknown_envelope_and_body_fields_are_ignored() -> None:
    data = raw_envelope(v=1, type="fetch", id="i", ts=1.0, extra={"nested": [1, 2]}, z=None,
                        body={"run_id": "r1", "offset": 3, "future_field": "x", "other": [1.5]})
    env = decode_envelope(data)
    check_request(env)
    assert env.body["offset"] == 3


# -- request schemas --------------------------------------------------------------------------

def test_the_request_types_are_the_documented_set() -> None:
    assert set(REQUESTS) == set(VALID_BODIES)
    assert set(REPLIES) == {f"{t}_reply" for t in VALID_BODIES} | {"error", "telemetry"}


@pytest.mark.parametrize("mtype", sorted(VALID_BODIES))
def test_every_request_with_its_required_fields_is_valid(mtype: str) -> None:
    check_request(decode_envelope(Envelope(mtype, VALID_BODIES[mtype]).encode()))


@pytest.mark.parametrize("mtype,field", [
    ("start_run", "run_id"), ("start_run", "activations"), ("fetch", "run_id"), ("abort", "run_id"),
])
def test_missing_required_field_is_bad_message_naming_it(mtype: str, field: str) -> None:
    body = dict(VALID_BODIES[mtype])
    del body[field]
    refused(Envelope(mtype, body), ErrorCode.BAD_MESSAGE, mtype, repr(field), "missing")


WRONG_TYPES = [
    ("start_run", "run_id", 7), ("start_run", "run_id", None), ("start_run", "run_id", b"r1"),
    ("start_run", "activations", ACTS.tolist()), ("start_run", "activations", "0.5"),
    ("start_run", "activations", None),
    ("start_run", "rate_hz", True), ("start_run", "rate_hz", "78"), ("start_run", "rate_hz", None),
    ("start_run", "rate_hz", [78.0]),
    ("start_run", "options", [("fault", {})]), ("start_run", "options", "fault"),
    ("start_run", "options", None),
    ("status", "run_id", 3), ("status", "run_id", None), ("status", "run_id", True),
    ("fetch", "run_id", 1.0), ("fetch", "offset", 1.5), ("fetch", "offset", True),
    ("fetch", "offset", "0"), ("fetch", "max_rows", False), ("fetch", "max_rows", 10.0),
    ("fetch", "max_rows", None),
    ("abort", "run_id", ["r1"]),
    ("estop", "reason", 5), ("estop", "reason", None), ("estop", "reason", True),
]


@pytest.mark.parametrize("mtype,field,value", WRONG_TYPES,
                         ids=[f"{m}.{f}={type(v).__name__}" for m, f, v in WRONG_TYPES])
def test_mistyped_field_is_bad_message_naming_it(mtype: str, field: str, value: Any) -> None:
    body = {**VALID_BODIES[mtype], field: value}
    err = refused(decode_envelope(Envelope(mtype, body).encode()), ErrorCode.BAD_MESSAGE,
                  mtype, repr(field))
    assert "must be" in err.message


@pytest.mark.parametrize("body", [
    {"rate_hz": 50}, {"rate_hz": 78.5}, {"options": {}}, {"options": {"fault": {"kind": "x"}}},
])
def test_optional_start_run_fields_of_the_right_type_pass(body: dict[str, Any]) -> None:
    check_request(decode_envelope(Envelope("start_run", {**VALID_BODIES["start_run"], **body}).encode()))


def test_optional_fields_of_the_right_type_pass() -> None:
    for mtype, body in [("status", {"run_id": "r1"}), ("fetch", {"run_id": "r", "offset": 0,
                                                                  "max_rows": 10}),
                        ("estop", {"reason": "test"})]:
        check_request(decode_envelope(Envelope(mtype, body).encode()))


def test_schema_does_not_check_array_contents() -> None:
    """Shape, dtype and range of activations are the daemon's safety check, not the schema's."""
    odd = np.array([[7, 8]], dtype="<i2")
    check_request(Envelope("start_run", {"run_id": "r1", "activations": odd}))


# -- run_id -----------------------------------------------------------------------------------

BAD_RUN_IDS = ["a/b", "/abs", "a" * (MAX_RUN_ID_LEN + 1), "", ".", "..", "héllo", "run id", "a\x00b",
               "a\\b", "\u0661\u0662", "ｒｕｎ", "r\n", "run:1", "~run", "a*"]


@pytest.mark.parametrize("run_id", BAD_RUN_IDS, ids=[repr(r)[:20] for r in BAD_RUN_IDS])
def test_bad_run_id_is_refused(run_id: str) -> None:
    with pytest.raises(ProtocolError) as info:
        check_run_id(run_id)
    assert info.value.code == ErrorCode.BAD_RUN_ID
    assert "[A-Za-z0-9_.-]{1,96}" in info.value.message


@pytest.mark.parametrize("mtype", ["start_run", "status", "fetch", "abort"])
@pytest.mark.parametrize("run_id", ["a/b", "..", "a" * 97, "", "é"])
def test_every_request_checks_its_run_id(mtype: str, run_id: str) -> None:
    body = {**VALID_BODIES[mtype], "run_id": run_id}
    refused(decode_envelope(Envelope(mtype, body).encode()), ErrorCode.BAD_RUN_ID, "run_id")


GOOD_RUN_IDS = ["a" * MAX_RUN_ID_LEN, "r", "0", "babble_2024-05-01.3", "...", "-", "_", "A.b-C_9", ".hidden"]


@pytest.mark.parametrize("run_id", GOOD_RUN_IDS, ids=[r[:20] for r in GOOD_RUN_IDS])
def test_good_run_id_is_accepted(run_id: str) -> None:
    assert check_run_id(run_id) == run_id
    check_request(Envelope("fetch", {"run_id": run_id}))


def test_non_string_run_id_is_bad_run_id_from_check_run_id() -> None:
    with pytest.raises(ProtocolError) as info:
        check_run_id(12)
    assert info.value.code == ErrorCode.BAD_RUN_ID


def test_long_run_id_is_shown_shortened() -> None:
    with pytest.raises(ProtocolError) as info:
        check_run_id("x" * 10_000)
    assert len(info.value.message) < 300


# -- activations_hash -------------------------------------------------------------------------

def test_hash_is_sha256_of_shape_repr_and_little_endian_float64_bytes() -> None:
    arr = np.arange(6, dtype=np.float64).reshape(2, 3) / 7
    expected = hashlib.sha256(b"(2, 3)" + arr.astype("<f8").tobytes()).hexdigest()
    assert activations_hash(arr) == expected


def test_hash_is_stable() -> None:
    arr = np.random.default_rng(1).random((100, 3))
    assert activations_hash(arr) == activations_hash(arr.copy())
    assert activations_hash(arr) == activations_hash(codec.decode(codec.encode(arr)))
    assert len(activations_hash(arr)) == 64


def test_hash_ignores_dtype_byte_order_and_memory_layout() -> None:
    arr = np.array([[0.0, 0.5, 1.0], [1.0, 0.25, 0.0]])  # exact in float32 too
    wide = np.zeros((2, 6))
    wide[:, ::2] = arr
    for same_values in (arr.astype(">f8"), np.asfortranarray(arr), arr.astype(np.float32),
                        wide[:, ::2], arr.tolist()):
        assert activations_hash(same_values) == activations_hash(arr)
    ints = np.array([[0, 1, 1], [1, 0, 0]])
    assert activations_hash(ints) == activations_hash(ints.astype(float))


def test_hash_is_sensitive_to_shape() -> None:
    flat = np.linspace(0, 1, 12)
    hashes = {activations_hash(flat.reshape(shape)) for shape in [(12,), (4, 3), (3, 4), (6, 2),
                                                                  (2, 2, 3)]}
    assert len(hashes) == 5


def test_hash_is_sensitive_to_values_and_their_order() -> None:
    arr = np.full((50, 3), 0.5)
    base = activations_hash(arr)
    nudged = arr.copy()
    nudged[49, 2] = np.nextafter(0.5, 1.0)  # one ulp
    swapped = arr.copy()
    swapped[0] = [0.2, 0.5, 0.5]
    swapped[1] = [0.5, 0.2, 0.5]
    reordered = swapped[::-1].copy()
    hashes = {base, activations_hash(nudged), activations_hash(swapped), activations_hash(reordered)}
    assert len(hashes) == 4


# -- replies and ids --------------------------------------------------------------------------

def test_reply_repeats_the_request_id_and_names_its_type() -> None:
    request = Envelope("status", {})
    reply = decode_envelope(reply_to(request, {"state": "idle"}).encode())
    assert (reply.type, reply.id, reply.body) == ("status_reply", request.id, {"state": "idle"})


def test_error_reply_carries_code_message_and_optional_details() -> None:
    plain = decode_envelope(error_reply("i-1", ErrorCode.BUSY, "run r1 is in progress").encode())
    assert (plain.type, plain.id) == ("error", "i-1")
    assert plain.body == {"code": "busy", "message": "run r1 is in progress"}
    detailed = error_reply("i-2", "unknown_run", "no run", {"run_id": "x"})
    assert detailed.body["details"] == {"run_id": "x"}


def test_error_codes_are_stable_strings() -> None:
    assert {c.value for c in ErrorCode} == {
        "bad_message", "unsupported_version", "unknown_type", "too_large", "bad_run_id",
        "bad_activations", "too_long", "bad_rate", "unsupported_feature", "bad_option",
        "run_id_conflict", "unknown_run", "busy", "estopped", "not_running", "journal_unavailable",
        "internal", "no_config"}


def test_new_ids_are_unique_non_empty_strings() -> None:
    ids = {new_id() for _ in range(1000)} | {Envelope("hello").id for _ in range(1000)}
    assert len(ids) == 2000
    assert all(isinstance(i, str) and i for i in ids)
