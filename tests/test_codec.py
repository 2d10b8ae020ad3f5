"""The msgpack codec (docs/protocol.md §Codec): round trips, and every kind of bad input.

Every bad input must give exactly one `ProtocolError` with a stable code and a message
(never another exception type, never a chained internal error), and the next valid
message must decode as if nothing had happened.
"""

from __future__ import annotations

import pickle
import struct
from typing import Any

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from protocol import codec
from protocol.codec import ALLOWED_DTYPES, ARRAY_EXT, MAX_NDIM
from protocol.errors import ErrorCode, ProtocolError
from protocol.limits import MAX_MESSAGE_BYTES

VALID: dict[str, Any] = {
    "v": 1,
    "type": "hello",
    "id": "abc-1",
    "ts": 12.5,
    "body": {"a": np.arange(6, dtype="<i4").reshape(2, 3), "b": [1.5, None, True, b"\x00"]},
}
VALID_BYTES = codec.encode(VALID)


def same(a: Any, b: Any) -> bool:
    """Exact equality: same types, same float bits (NaN and -0.0 included), arrays alike
    in dtype, shape and bytes."""
    if type(a) is not type(b):
        return False
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float):
        return struct.pack("<d", a) == struct.pack("<d", b)
    if isinstance(a, np.ndarray):
        return a.dtype.str == b.dtype.str and a.shape == b.shape and a.tobytes() == b.tobytes()
    return bool(a == b)


def assert_refused(data: bytes, code: ErrorCode = ErrorCode.BAD_MESSAGE, match: str | None = None,
                   **kwargs: Any) -> ProtocolError:
    """`data` gives one clean ProtocolError; then a valid message still decodes."""
    with pytest.raises(ProtocolError) as info:
        codec.decode(data, **kwargs)
    err = info.value
    assert type(err) is ProtocolError
    assert err.code == code
    assert err.message and str(err) == err.message
    assert err.__cause__ is None
    if match is not None:
        assert match in err.message, err.message
    assert same(codec.decode(VALID_BYTES), VALID)
    return err


def with_array_ext(payload: bytes, code: int = ARRAY_EXT) -> bytes:
    """A message {"a": ExtType(code, payload)}, built without the codec."""
    return msgpack.packb({"a": msgpack.ExtType(code, payload)}, use_bin_type=True)


def array_message(dtype: Any, shape: Any, raw: Any) -> bytes:
    return with_array_ext(msgpack.packb([dtype, shape, raw], use_bin_type=True))


# -- round trips ----------------------------------------------------------------------------

scalars = (
    st.none()
    | st.booleans()
    | st.integers(min_value=-(2**63), max_value=2**64 - 1)
    | st.floats()
    | st.text(max_size=20)
    | st.binary(max_size=20)
)
arrays = st.sampled_from(sorted(ALLOWED_DTYPES)).flatmap(
    lambda dtype: hnp.arrays(
        np.dtype(dtype), hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=4)
    )
)
values = st.recursive(
    scalars | arrays,
    lambda children: st.lists(children, max_size=4)
    | st.dictionaries(st.text(max_size=8), children, max_size=4),
    max_leaves=20,
)


@given(values)
def test_round_trip(value: Any) -> None:
    assert same(codec.decode(codec.encode(value)), value)


@given(arrays)
def test_array_round_trip_inside_a_message(arr: np.ndarray) -> None:
    message = {"v": 1, "type": "x", "id": "i", "body": {"arr": arr, "nested": [{"arr": arr}]}}
    out = codec.decode(codec.encode(message))
    assert same(out, message)
    for decoded in (out["body"]["arr"], out["body"]["nested"][0]["arr"]):
        assert not decoded.flags.writeable  # read-only: a view on the payload, or a copy
        assert decoded.flags.c_contiguous and decoded.flags.aligned
        assert decoded.base is not None  # the reference encoder's payloads decode as views


@given(arrays)
def test_raw_bytes_start_at_a_multiple_of_8_in_the_encoders_payload(arr: np.ndarray) -> None:
    payloads: list[bytes] = []
    msgpack.unpackb(codec.encode(arr), ext_hook=lambda code, data: payloads.append(data))
    (payload,) = payloads
    dtype, shape, raw = msgpack.unpackb(payload, raw=False)  # still plain msgpack to others
    assert (dtype, shape, raw) == (arr.dtype.str.replace("=", "<"), list(arr.shape), arr.tobytes())
    assert payload.endswith(raw) and (len(payload) - len(raw)) % 8 == 0


def _packed_whole(value: Any) -> bytes:
    """`value` as msgpack packs it with each array's ext payload built in full beforehand:
    what the encoder's placeholder-and-join must produce byte for byte."""
    def whole(obj: Any) -> Any:
        if isinstance(obj, np.ndarray):
            return msgpack.ExtType(ARRAY_EXT, b"".join(codec._array_payload(obj)))
        return obj.item()
    return msgpack.packb(value, default=whole, use_bin_type=True)


@given(values)
def test_joining_arrays_in_gives_the_bytes_msgpack_would(value: Any) -> None:
    assert codec.encode(value) == _packed_whole(value)


@pytest.mark.parametrize("size", [0, 1, 2, 5, 6, 200, 40_000, 70_000])
def test_every_ext_format_is_joined_in_as_msgpack_picks_it(size: int) -> None:
    """Payload lengths across fixext 16, ext 8, ext 16 and ext 32 (an empty array's payload
    is 16 bytes: fixext 16, the placeholder's own format)."""
    message = {"a": np.arange(size, dtype="|u1"), "b": [np.zeros((size, 2)), "after"]}
    assert codec.encode(message) == _packed_whole(message)
    assert same(codec.decode(codec.encode(message)), message)


def test_a_message_holding_the_placeholders_bytes_still_round_trips() -> None:
    message = {"data": b"x" + codec._PLACEHOLDER_BYTES + b"y", "arr": np.arange(5.0),
               "ext": codec._PLACEHOLDER}
    encoded = codec.encode(message)
    assert encoded == _packed_whole(message)
    out = msgpack.unpackb(encoded, raw=False, ext_hook=lambda code, data: (code, data))
    assert out["data"] == message["data"]
    assert out["ext"] == (ARRAY_EXT, codec._PLACEHOLDER.data)
    assert np.array_equal(codec._ext_hook(*out["arr"]), np.arange(5.0))


def test_a_decoded_array_cannot_be_written() -> None:
    out = codec.decode(codec.encode(np.zeros((4, 3))))
    with pytest.raises(ValueError, match="read-only"):
        out[0, 0] = 1.0
    copy = out.copy()  # what a caller that needs to change it does
    copy[0, 0] = 1.0
    assert out[0, 0] == 0.0


@pytest.mark.parametrize("dtype,view", [("<f8", False), ("<i4", False), ("<u2", True)])
def test_raw_bytes_at_any_offset_decode_as_a_view_if_aligned_else_one_copy(dtype: str,
                                                                            view: bool) -> None:
    """Another encoder's minimal formats put the raw bytes 10 bytes into the payload (fixarray,
    fixstr, fixarray of two fixints, bin 8): aligned for 2-byte items, not for 4 or 8."""
    arr = np.arange(12, dtype=dtype).reshape(3, 4)
    out = codec.decode(array_message(dtype, [3, 4], arr.tobytes()))["a"]
    np.testing.assert_array_equal(out, arr)
    assert out.flags.aligned and out.flags.c_contiguous and not out.flags.writeable
    assert (out.base is not None) == view  # a copy owns its data


@pytest.mark.parametrize("bin_header", [b"\xc4\x08", b"\xc5\x00\x08", b"\xc6\x00\x00\x00\x08"])
@pytest.mark.parametrize("array_header", [b"\x93", b"\xdc\x00\x03", b"\xdd\x00\x00\x00\x03"])
def test_every_msgpack_format_of_the_payload_decodes(bin_header: bytes, array_header: bytes) -> None:
    """bin 8/16/32 and fixarray/array 16/32 all carry the same array (protocol.md §2.2)."""
    raw = np.arange(2, dtype="<i4").tobytes()
    payload = array_header + b"\xd9\x03<i4" + b"\x91\xcd\x00\x02" + bin_header + raw
    np.testing.assert_array_equal(codec.decode(with_array_ext(payload))["a"], [0, 1])


@pytest.mark.parametrize("dtype", sorted(ALLOWED_DTYPES))
@pytest.mark.parametrize("shape", [(), (0,), (0, 3), (3, 0, 2), (2, 3, 4)])
def test_every_allowed_dtype_and_shape(dtype: str, shape: tuple[int, ...]) -> None:
    arr = (np.arange(int(np.prod(shape)), dtype=np.int64) % 2).astype(dtype).reshape(shape)
    out = codec.decode(codec.encode(arr))
    assert same(out, arr)


def test_allowed_dtypes_are_the_documented_set() -> None:
    assert set(ALLOWED_DTYPES) == {"<f8", "<f4", "<i8", "<i4", "<i2", "|i1",
                                   "<u8", "<u4", "<u2", "|u1", "|b1"}


def test_wire_layout_of_an_array_is_ext_1_holding_dtype_shape_bytes() -> None:
    """What an independent client sees: ext type 1, payload msgpack [dtype, shape, raw]."""
    seen: list[tuple[int, list[Any]]] = []

    def hook(code: int, data: bytes) -> None:
        seen.append((code, msgpack.unpackb(data, raw=False)))

    arr = np.arange(6, dtype="<i4").reshape(2, 3)
    msgpack.unpackb(codec.encode({"a": arr}), ext_hook=hook, raw=False)
    assert seen == [(1, ["<i4", [2, 3], arr.tobytes()])]
    # and a hand-built message in that layout decodes to the array
    assert same(codec.decode(array_message("<i4", [2, 3], arr.tobytes()))["a"], arr)


@pytest.mark.parametrize("dtype", [">f8", ">f4", ">i8", ">i4", ">i2", ">u8", ">u4", ">u2"])
def test_big_endian_arrays_travel_little_endian(dtype: str) -> None:
    arr = np.arange(12).astype(dtype).reshape(3, 4)
    out = codec.decode(codec.encode(arr))
    assert out.dtype.str == "<" + dtype[1:]
    np.testing.assert_array_equal(out, arr)


def test_non_contiguous_arrays_travel_in_c_order() -> None:
    base = np.arange(24, dtype="<f8").reshape(4, 6)
    for view in (base.T, base[::2, 1::2], np.asfortranarray(base)):
        out = codec.decode(codec.encode(view))
        assert out.flags.c_contiguous
        np.testing.assert_array_equal(out, view)


def test_numpy_scalars_become_plain_values() -> None:
    out = codec.decode(codec.encode([np.int64(-3), np.uint8(7), np.float32(1.5), np.bool_(True)]))
    assert same(out, [-3, 7, 1.5, True])


@pytest.mark.parametrize("arr", [
    np.array([object()], dtype=object),
    np.array(["abcd"]),
    np.array([b"abc"]),
    np.array([1 + 2j]),
    np.array([1.0], dtype="<f2"),
    np.array(["2024-01-01"], dtype="datetime64[s]"),
    np.zeros(2, dtype=[("x", "<f8")]),
], ids=["object", "unicode", "bytes", "complex", "float16", "datetime", "structured"])
def test_encode_refuses_forbidden_dtypes(arr: np.ndarray) -> None:
    with pytest.raises(TypeError, match="cannot be sent"):
        codec.encode({"a": arr})


@pytest.mark.parametrize("obj", [{1, 2}, object(), 1 + 2j], ids=["set", "object", "complex"])
def test_encode_refuses_other_objects(obj: object) -> None:
    with pytest.raises(TypeError, match="cannot encode"):
        codec.encode({"a": obj})


# -- bad input ------------------------------------------------------------------------------

@given(st.binary(max_size=300))
def test_random_bytes_decode_or_raise_protocol_error_only(data: bytes) -> None:
    try:
        codec.decode(data)
    except ProtocolError as err:
        assert err.code == ErrorCode.BAD_MESSAGE
    assert same(codec.decode(VALID_BYTES), VALID)


@given(st.binary(max_size=300))
def test_random_bytes_after_a_never_used_byte_are_refused(data: bytes) -> None:
    assert_refused(b"\xc1" + data)  # 0xc1 is the one byte msgpack never uses


@settings(max_examples=300)
@given(st.data())
def test_corrupted_valid_message_decodes_or_raises_protocol_error_only(data: st.DataObject) -> None:
    corrupt = bytearray(VALID_BYTES)
    for _ in range(data.draw(st.integers(1, 4))):
        corrupt[data.draw(st.integers(0, len(corrupt) - 1))] = data.draw(st.integers(0, 255))
    try:
        codec.decode(bytes(corrupt))
    except ProtocolError as err:
        assert err.code == ErrorCode.BAD_MESSAGE
    assert same(codec.decode(VALID_BYTES), VALID)


def test_every_truncation_is_refused() -> None:
    for n in range(len(VALID_BYTES)):
        assert_refused(VALID_BYTES[:n], match="truncated")


@pytest.mark.parametrize("tail", [b"\x00", b"\xc0", VALID_BYTES, b"\x92", b"\xdb\x00\x00\x01\x00",
                                  b"\xc1"],
                         ids=["int", "nil", "message", "incomplete-array", "incomplete-str", "never-used"])
def test_trailing_bytes_are_refused(tail: bytes) -> None:
    assert_refused(VALID_BYTES + tail, match="trailing bytes")


class _Canary:
    """Unpickling this records it: the codec must never unpickle anything."""

    def __reduce__(self) -> tuple[Any, tuple[str]]:
        return (_UNPICKLED.append, ("unpickled",))


_UNPICKLED: list[str] = []


@pytest.mark.parametrize("dtype", ["|O", ">f8", ">i4", "<U4", "|S4", "<c16", "<f2", "<M8[s]", "|V8",
                                   "float64", "f8", "d", "<f8 ", ""])
def test_forbidden_dtype_is_refused(dtype: str) -> None:
    raw = pickle.dumps(_Canary()) if dtype == "|O" else b"\x00" * 8
    assert_refused(array_message(dtype, [len(raw) // 8 or 1], raw), match=f"dtype {dtype!r}")
    assert _UNPICKLED == []


def test_pickle_payload_is_never_unpickled() -> None:
    assert_refused(with_array_ext(pickle.dumps(_Canary())), match="malformed array")
    assert_refused(array_message("|O", [1], pickle.dumps(_Canary())), match="not allowed")
    assert _UNPICKLED == []


@pytest.mark.parametrize("dtype", [8, None, b"<f8", ["<f8"]], ids=["int", "nil", "bin", "list"])
def test_dtype_that_is_not_a_string_is_refused(dtype: Any) -> None:
    assert_refused(array_message(dtype, [1], b"\x00" * 8), match="is not allowed")


@pytest.mark.parametrize("shape", [
    [-1], [2, -3], [1.5], ["3"], [True], [None], [[2]], 3, None, {"n": 1}, "2,3",
    [1] * (MAX_NDIM + 1),
], ids=["negative", "negative-2d", "float", "str", "bool", "nil", "nested", "int", "nil-shape",
        "map", "string", "too-many-dims"])
def test_bad_shape_is_refused(shape: Any) -> None:
    assert_refused(array_message("<f8", shape, b"\x00" * 8), match="shape")


def test_the_most_dims_allowed_is_accepted() -> None:
    arr = np.zeros([1] * MAX_NDIM)
    assert same(codec.decode(array_message("<f8", [1] * MAX_NDIM, arr.tobytes())), {"a": arr})


@pytest.mark.parametrize("dtype,shape,nbytes", [
    ("<f8", [2, 3], 40), ("<f8", [2, 3], 56), ("<f8", [2, 3], 0), ("<i2", [5], 9), ("|b1", [0], 1),
    ("<f8", [2**32, 2**32], 0),  # 2**64 elements: an int64 product would wrap to 0
    ("|u1", [2**64 - 1], 0),
])
def test_declared_size_that_does_not_match_the_bytes_is_refused(dtype: str, shape: list[int],
                                                                 nbytes: int) -> None:
    assert_refused(array_message(dtype, shape, b"\x00" * nbytes), match="carries")


def test_shape_numpy_cannot_hold_is_refused() -> None:
    # zero elements, so zero bytes match; but no numpy array can have this shape
    assert_refused(array_message("<f8", [0, 2**62], b""), match="shape")


@pytest.mark.parametrize("raw", ["\x00" * 8, [0] * 8, None, 0], ids=["str", "list", "nil", "int"])
def test_array_data_that_is_not_bytes_is_refused(raw: Any) -> None:
    assert_refused(array_message("|u1", [8], raw), match="must be bytes")


@pytest.mark.parametrize("payload", [
    b"", b"\xc1", b"\x92\xa3<f8\x91\x01",
    msgpack.packb(["<f8", [1], b"\x00" * 8, "extra"]),
    msgpack.packb(["<f8", [1], b"\x00" * 8]) + b"\x00",
    msgpack.packb(7),
], ids=["empty", "never-used-byte", "two-items", "four-items", "trailing", "int"])
def test_malformed_array_payload_is_refused(payload: bytes) -> None:
    assert_refused(with_array_ext(payload), match="malformed array")


@pytest.mark.parametrize("code", [0, 2, 42, 127, -2, -128])
def test_unknown_ext_type_is_refused(code: int) -> None:
    message = b"\x81\xa1a" + b"\xd4" + struct.pack("b", code) + b"\x00"  # {"a": fixext1}
    assert_refused(message, match=f"extension type {code}")


def test_msgpack_timestamp_ext_is_refused() -> None:
    timestamp = b"\xd6\xff" + struct.pack(">I", 1)  # ext type -1, which msgpack decodes itself
    assert_refused(timestamp, match="timestamp")
    assert_refused(b"\x81\xa1t" + timestamp, match="timestamp")
    assert_refused(b"\x91" + timestamp, match="timestamp")
    assert_refused(b"\x81\xa1t\x91\x81\xa1u" + timestamp, match="timestamp")


def test_message_over_the_limit_is_too_large() -> None:
    assert same(codec.decode(VALID_BYTES, max_bytes=len(VALID_BYTES)), VALID)
    err = assert_refused(VALID_BYTES, ErrorCode.TOO_LARGE, max_bytes=len(VALID_BYTES) - 1)
    assert f"{len(VALID_BYTES)} bytes" in err.message


def test_default_limit_is_the_application_limit() -> None:
    blob = msgpack.packb(b"\x00" * (MAX_MESSAGE_BYTES - 5))
    assert len(blob) == MAX_MESSAGE_BYTES
    assert len(codec.decode(blob)) == MAX_MESSAGE_BYTES - 5
    assert_refused(blob + b"\x00", ErrorCode.TOO_LARGE, match=str(MAX_MESSAGE_BYTES))


def test_non_string_map_keys_are_refused() -> None:
    assert_refused(codec.encode({1: "a"}))
    assert_refused(codec.encode({"body": {(1, 2): "a"}}))


def test_invalid_utf8_string_is_refused() -> None:
    assert_refused(b"\xa2\xff\xfe")


def test_deep_nesting_is_refused() -> None:
    assert_refused(b"\x91" * 100_000 + b"\xc0")


def test_too_many_list_items_or_map_entries_are_refused() -> None:
    assert_refused(b"\xdd" + struct.pack(">I", 1_000_001) + b"\xc0" * 1_000_001)
    entries = b"".join(msgpack.packb(f"k{i}") + b"\xc0" for i in range(100_001))
    assert_refused(b"\xdf" + struct.pack(">I", 100_001) + entries)


def test_a_map_key_given_twice_is_refused() -> None:
    twice = b"\x82\xa1a\x01\xa1a\x02"  # {"a": 1, "a": 2} as msgpack writes it, key repeated
    with pytest.raises(ProtocolError) as info:
        codec.decode(twice)
    assert info.value.code == ErrorCode.BAD_MESSAGE and "'a'" in info.value.message
    assert codec.decode(b"\x82\xa1a\x01\xa1b\x02") == {"a": 1, "b": 2}


def test_the_daemon_checks_decoded_activations_without_writing_into_them() -> None:
    """start_run's activations arrive read-only; the daemon's check returns its own
    writable float64 copy. The end-to-end tests run every other receiving path."""
    from pi_controller.safety import validate_activations

    sent = np.full((10, 3), 0.5)
    received = codec.decode(codec.encode({"activations": sent}))["activations"]
    assert not received.flags.writeable
    checked = validate_activations(received, max_ticks=100)
    assert checked.flags.writeable and checked.dtype == np.float64
    assert not np.shares_memory(checked, received)
