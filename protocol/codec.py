"""msgpack codec with numpy arrays as {dtype, shape, raw bytes}. Never pickle.

An array travels as msgpack extension type 1 whose payload is the msgpack of
`[dtype_str, shape_list, raw_bytes]` (little-endian, C order). Only the dtypes in
ALLOWED_DTYPES are accepted. `decode` raises `ProtocolError(BAD_MESSAGE)` for any
garbage and never anything else.
"""

from __future__ import annotations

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


def _default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        arr = obj
        if arr.dtype.byteorder == ">" or (arr.dtype.byteorder == "=" and np.little_endian is False):
            arr = arr.astype(arr.dtype.newbyteorder("<"))
        arr = np.ascontiguousarray(arr)
        dtype = arr.dtype.str
        if dtype not in ALLOWED_DTYPES:
            raise TypeError(f"arrays of dtype {arr.dtype} cannot be sent")
        payload = msgpack.packb([dtype, list(arr.shape), arr.tobytes()], use_bin_type=True)
        return msgpack.ExtType(ARRAY_EXT, payload)
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"cannot encode {type(obj).__name__}")


def _ext_hook(code: int, data: bytes) -> Any:
    if code != ARRAY_EXT:
        raise ProtocolError(ErrorCode.BAD_MESSAGE, f"unknown msgpack extension type {code}")
    try:
        dtype, shape, raw = msgpack.unpackb(data, raw=False, use_list=True, strict_map_key=True)
    except Exception as exc:
        raise ProtocolError(ErrorCode.BAD_MESSAGE, f"malformed array: {exc}") from None
    if not isinstance(dtype, str) or dtype not in ALLOWED_DTYPES:
        raise ProtocolError(ErrorCode.BAD_MESSAGE, f"array dtype {dtype!r} is not allowed")
    if (
        not isinstance(shape, list)
        or len(shape) > MAX_NDIM
        or not all(isinstance(d, int) and not isinstance(d, bool) and d >= 0 for d in shape)
    ):
        raise ProtocolError(ErrorCode.BAD_MESSAGE, f"array shape {shape!r} is not valid")
    if not isinstance(raw, bytes):
        raise ProtocolError(ErrorCode.BAD_MESSAGE, "array data must be bytes")
    itemsize = np.dtype(dtype).itemsize
    expected = itemsize * int(np.prod(shape, dtype=np.int64))
    if expected != len(raw):
        raise ProtocolError(
            ErrorCode.BAD_MESSAGE,
            f"array declares shape {shape} of {dtype} ({expected} bytes) but carries {len(raw)}",
        )
    return np.frombuffer(raw, dtype=dtype).reshape(shape).copy()


def encode(obj: Any) -> bytes:
    """Encode plain data (dict/list/str/int/float/bool/None/bytes) and numpy arrays."""
    return msgpack.packb(obj, default=_default, use_bin_type=True, strict_types=False)


def decode(data: bytes, max_bytes: int = MAX_MESSAGE_BYTES) -> Any:
    """Decode one message; any malformed or oversized input raises ProtocolError."""
    if len(data) > max_bytes:
        raise ProtocolError(
            ErrorCode.TOO_LARGE, f"message of {len(data)} bytes is over the {max_bytes}-byte limit"
        )
    unpacker = msgpack.Unpacker(
        raw=False,
        ext_hook=_ext_hook,
        strict_map_key=True,
        max_buffer_size=max_bytes,
        max_str_len=max_bytes,
        max_bin_len=max_bytes,
        max_ext_len=max_bytes,
        max_array_len=1_000_000,
        max_map_len=100_000,
    )
    try:
        unpacker.feed(data)
        obj = unpacker.unpack()
    except ProtocolError:
        raise
    except msgpack.OutOfData:
        raise ProtocolError(ErrorCode.BAD_MESSAGE, "truncated message") from None
    except Exception as exc:
        raise ProtocolError(ErrorCode.BAD_MESSAGE, f"undecodable message: {type(exc).__name__} {exc}".rstrip()) from None
    try:
        unpacker.unpack()
    except msgpack.OutOfData:
        return obj
    except Exception:
        pass
    raise ProtocolError(ErrorCode.BAD_MESSAGE, "trailing bytes after the message")
