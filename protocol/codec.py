"""msgpack codec with numpy arrays as {dtype, shape, raw bytes}. Never pickle.

An array travels as msgpack extension type 1 whose payload is the msgpack of
`[dtype_str, shape_list, raw_bytes]` (little-endian, C order). Only the dtypes in
ALLOWED_DTYPES are accepted. `decode` raises `ProtocolError` (BAD_MESSAGE, or TOO_LARGE
over `max_bytes`) for any garbage and never anything else.

Copies of an array's bytes: the encoder copies them once, into the message. msgpack packs
the message with a short placeholder for each array, and the arrays' headers and bytes
are joined in at the placeholders (`encode`). The decoder gets the payload from msgpack
(one copy) and returns a read-only view on it when its raw bytes start at a multiple of
the item size, else one more copy, also read-only. The encoder picks msgpack formats that
put the raw bytes at a multiple of 8 into the payload (docs/protocol.md §2.2), so its own
arrays decode as views.
"""

from __future__ import annotations

import math
import os
from typing import Any

import msgpack
import numpy as np

from protocol.errors import ErrorCode, ProtocolError
from protocol.limits import MAX_MESSAGE_BYTES

ARRAY_EXT = 1
ALLOWED_DTYPES = frozenset(
    {"<f8", "<f4", "<i8", "<i4", "<i2", "|i1", "<u8", "<u4", "<u2", "|u1", "|b1"}
)
MAX_NDIM = 4
#: Raw bytes start at a multiple of this many bytes into the payload: the largest itemsize.
RAW_ALIGNMENT = 8

# msgpack headers with a choice of width, for padding the payload's header (all strings
# are 3 bytes, every allowed dtype string is): padding bytes → header
_ARRAY3 = {0: b"\x93", 2: b"\xdc\x00\x03", 4: b"\xdd\x00\x00\x00\x03"}  # fixarray, array 16, 32
_STR3 = {0: b"\xa3", 1: b"\xd9\x03", 2: b"\xda\x00\x03", 4: b"\xdb\x00\x00\x00\x03"}
#: (outer array, dtype string, shape array) padding that adds up to each padding 0..7.
_PADDINGS = {(a + s + n) % RAW_ALIGNMENT: (a, s, n) for a in _ARRAY3 for s in _STR3
             for n in (0, 2, 4) if a + s + n < RAW_ALIGNMENT}
#: Bytes before `raw` in a payload that holds at most MAX_NDIM dims: array 32, str 32 with
#: three bytes, array 32 with uint64 dims, bin 32.
_MAX_HEADER = 5 + 8 + 5 + 9 * MAX_NDIM + 5
#: bin 8/16/32 marker → bytes of its big-endian length
_BIN_LENGTH_BYTES = {0xC4: 1, 0xC5: 2, 0xC6: 4}


def _shape_array(shape: tuple[int, ...], padding: int) -> bytes:
    n = len(shape)
    header = {0: bytes([0x90 | n]), 2: b"\xdc" + n.to_bytes(2, "big"),
              4: b"\xdd" + n.to_bytes(4, "big")}[padding]
    return header + b"".join(msgpack.packb(d) for d in shape)


_FIXEXT = {1: 0xD4, 2: 0xD5, 4: 0xD6, 8: 0xD7, 16: 0xD8}  #: payload length → fixext marker


def _ext_header(length: int) -> bytes:
    """The msgpack header of an ext-1 object with a `length`-byte payload, in the format
    msgpack itself picks for that length (so a message is the same bytes either way)."""
    if length in _FIXEXT:
        return bytes([_FIXEXT[length], ARRAY_EXT])
    for marker, width in ((0xC7, 1), (0xC8, 2), (0xC9, 4)):  # ext 8, 16, 32
        if length < 1 << (8 * width):
            return bytes([marker]) + length.to_bytes(width, "big") + bytes([ARRAY_EXT])
    raise TypeError(f"an array of {length} bytes cannot be sent")


def _array_payload(obj: np.ndarray) -> tuple[bytes, memoryview | bytes]:
    """An array as its ext payload in two parts: (the msgpack before the raw bytes, the raw
    bytes), the raw bytes a view on the array where it is already little-endian and
    C-contiguous. The header's formats put the raw bytes at a multiple of RAW_ALIGNMENT."""
    arr = obj
    if arr.dtype.byteorder == ">" or (arr.dtype.byteorder == "=" and np.little_endian is False):
        arr = arr.astype(arr.dtype.newbyteorder("<"))
    if not arr.flags.c_contiguous:
        arr = arr.copy(order="C")  # not ascontiguousarray: it turns a 0-d array 1-d
    dtype = arr.dtype.str
    if dtype not in ALLOWED_DTYPES:
        raise TypeError(f"arrays of dtype {arr.dtype} cannot be sent")
    raw = memoryview(arr.reshape(-1)).cast("B") if arr.size else b""  # type: ignore[arg-type]
    plain = 1 + 4 + len(_shape_array(arr.shape, 0)) + 5  # fixarray, fixstr, shape, bin 32
    outer, text, dims = _PADDINGS[-plain % RAW_ALIGNMENT]
    header = (_ARRAY3[outer] + _STR3[text] + dtype.encode("ascii")
              + _shape_array(arr.shape, dims) + b"\xc6" + len(raw).to_bytes(4, "big"))
    return header, raw


def _placeholder() -> msgpack.ExtType:
    """An ext-1 object of 16 random bytes whose wire bytes do not overlap themselves (no
    prefix is also a suffix), so that no occurrence of them can straddle another."""
    while True:
        ext = msgpack.ExtType(ARRAY_EXT, os.urandom(16))
        wire = _ext_header(16) + ext.data
        if all(wire[i:] != wire[:-i] for i in range(1, len(wire))):
            return ext


#: What msgpack packs in an array's place (`encode` then joins the array in there),
#: `_PLACEHOLDER_BYTES` on the wire.
_PLACEHOLDER = _placeholder()
_PLACEHOLDER_BYTES = _ext_header(16) + _PLACEHOLDER.data


def _plain(obj: Any) -> Any:
    """What msgpack packs for an object it has no format of its own for."""
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"cannot encode {type(obj).__name__}")


def _whole_array(obj: Any) -> Any:
    """`default` of the packer that packs arrays whole (see `encode`)."""
    if isinstance(obj, np.ndarray):
        return msgpack.ExtType(ARRAY_EXT, b"".join(_array_payload(obj)))
    return _plain(obj)


def _malformed(detail: str) -> ProtocolError:
    return ProtocolError(ErrorCode.BAD_MESSAGE, f"malformed array: {detail}")


def _split_payload(data: bytes) -> tuple[Any, Any, memoryview]:
    """(dtype, shape, raw) of an array payload, `raw` a view on `data`; msgpack parses the
    header, the bin's own header is read here so that its bytes are not copied."""
    head = msgpack.Unpacker(raw=False, strict_map_key=True, max_buffer_size=_MAX_HEADER)
    head.feed(data[:_MAX_HEADER])
    try:
        items = head.read_array_header()
        dtype, shape = head.unpack(), head.unpack()
    except msgpack.OutOfData:
        raise _malformed("truncated or oversized header") from None
    except Exception as exc:
        raise _malformed(f"{type(exc).__name__} {exc}".rstrip()) from None
    if items != 3:
        raise _malformed(f"{items} items, not [dtype, shape, raw]")
    at = head.tell()
    length_bytes = _BIN_LENGTH_BYTES.get(data[at]) if at < len(data) else None
    if length_bytes is None:
        raise ProtocolError(ErrorCode.BAD_MESSAGE, "array data must be bytes")
    start = at + 1 + length_bytes
    if start > len(data):
        raise _malformed("truncated data header")
    end = start + int.from_bytes(data[at + 1:start], "big")
    if end != len(data):
        raise _malformed(f"{len(data) - end} bytes after the data" if end < len(data)
                         else "truncated data")
    return dtype, shape, memoryview(data)[start:end]


def _ext_hook(code: int, data: bytes) -> Any:
    if code != ARRAY_EXT:
        raise ProtocolError(ErrorCode.BAD_MESSAGE, f"unknown msgpack extension type {code}")
    dtype, shape, raw = _split_payload(data)
    if not isinstance(dtype, str) or dtype not in ALLOWED_DTYPES:
        raise ProtocolError(ErrorCode.BAD_MESSAGE, f"array dtype {dtype!r} is not allowed")
    if (
        not isinstance(shape, list)
        or len(shape) > MAX_NDIM
        or not all(isinstance(d, int) and not isinstance(d, bool) and d >= 0 for d in shape)
    ):
        raise ProtocolError(ErrorCode.BAD_MESSAGE, f"array shape {shape!r} is not valid")
    itemsize = np.dtype(dtype).itemsize
    # Exact integer product: numpy's int64 product wraps (e.g. [2**32, 2**32] -> 0), which
    # would let a bogus shape pass the size check.
    expected = itemsize * math.prod(shape)
    if expected != len(raw):
        raise ProtocolError(
            ErrorCode.BAD_MESSAGE,
            f"array declares shape {shape} of {dtype} ({expected} bytes) but carries {len(raw)}",
        )
    try:
        arr = np.frombuffer(raw, dtype=dtype).reshape(shape)  # read-only: `data` is bytes
    except ValueError as exc:  # e.g. [0, 2**62]: zero bytes, but too big a shape for numpy
        raise ProtocolError(ErrorCode.BAD_MESSAGE, f"array shape {shape!r} is not valid: {exc}") from None
    if not arr.flags.aligned:
        arr = arr.copy()
        arr.flags.writeable = False
    return arr


_TIMESTAMP_REFUSED = "msgpack extension type -1 (timestamp) is not allowed"


def _check_list(items: list[Any]) -> list[Any]:
    # msgpack decodes extension type -1 (timestamp) itself, without calling ext_hook:
    # refuse it here so that decode only ever returns plain data and arrays.
    for item in items:
        if type(item) is msgpack.Timestamp:
            raise ProtocolError(ErrorCode.BAD_MESSAGE, _TIMESTAMP_REFUSED)
    return items


def _check_pairs(pairs: list[tuple[Any, Any]]) -> dict[Any, Any]:
    """A map from its key-value pairs; a key given twice is refused (not last-one-wins)."""
    obj = dict(pairs)
    if len(obj) != len(pairs):
        keys = [k for k, _ in pairs]
        twice = next(k for k in keys if keys.count(k) > 1)
        raise ProtocolError(ErrorCode.BAD_MESSAGE, f"map key {twice!r} appears more than once")
    _check_list(list(obj.values()))
    return obj


def encode(obj: Any) -> bytes:
    """Encode plain data (dict/list/str/int/float/bool/None/bytes) and numpy arrays.

    msgpack packs the message with `_PLACEHOLDER` for each array, then the arrays' ext
    headers, payload headers and raw bytes are joined in at the placeholders: one copy of
    each array's bytes. Should the placeholder's random bytes also occur in the message's
    own data (bytes or ext values), the message is packed again with whole arrays."""
    arrays: list[np.ndarray] = []

    def hold_place(value: Any) -> Any:
        if isinstance(value, np.ndarray):
            arrays.append(value)
            return _PLACEHOLDER
        return _plain(value)

    packed = msgpack.Packer(default=hold_place, use_bin_type=True).pack(obj)
    if not arrays:
        return packed
    pieces = packed.split(_PLACEHOLDER_BYTES)
    if len(pieces) != len(arrays) + 1:
        return msgpack.Packer(default=_whole_array, use_bin_type=True).pack(obj)
    parts: list[bytes | memoryview] = [pieces[0]]
    for arr, after in zip(arrays, pieces[1:], strict=True):
        header, raw = _array_payload(arr)
        parts += (_ext_header(len(header) + len(raw)), header, raw, after)
    return b"".join(parts)


def decode(data: bytes, max_bytes: int = MAX_MESSAGE_BYTES) -> Any:
    """Decode one message; any malformed or oversized input raises ProtocolError.

    Arrays come back read-only (views on the message's array payloads, see the module
    docstring): copy one to change it."""
    if len(data) > max_bytes:
        raise ProtocolError(
            ErrorCode.TOO_LARGE, f"message of {len(data)} bytes is over the {max_bytes}-byte limit"
        )
    try:
        # unpackb reads `data` in place (no copy) and refuses trailing bytes (ExtraData)
        obj = msgpack.unpackb(
            data,
            raw=False,
            ext_hook=_ext_hook,
            list_hook=_check_list,
            object_pairs_hook=_check_pairs,
            strict_map_key=True,
            max_str_len=max_bytes,
            max_bin_len=max_bytes,
            max_ext_len=max_bytes,
            max_array_len=1_000_000,
            max_map_len=100_000,
        )
    except ProtocolError:
        raise
    except msgpack.ExtraData as exc:
        raise ProtocolError(
            ErrorCode.BAD_MESSAGE, f"{len(exc.extra)} trailing bytes after the message"
        ) from None
    except ValueError as exc:
        if "incomplete input" in str(exc):
            raise ProtocolError(ErrorCode.BAD_MESSAGE, "truncated message") from None
        raise ProtocolError(ErrorCode.BAD_MESSAGE, f"undecodable message: ValueError {exc}") from None
    except Exception as exc:
        detail = f"{type(exc).__name__} {exc}".rstrip()
        raise ProtocolError(ErrorCode.BAD_MESSAGE, f"undecodable message: {detail}") from None
    if type(obj) is msgpack.Timestamp:
        raise ProtocolError(ErrorCode.BAD_MESSAGE, _TIMESTAMP_REFUSED)
    return obj
