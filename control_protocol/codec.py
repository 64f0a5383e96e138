"""msgpack bodies with numpy arrays, for the control protocol. Never pickle.

An array travels as msgpack ext type :data:`NDARRAY_EXT` whose payload is itself
msgpack: ``[dtype string, shape list, raw C-order bytes]``. Only the dtypes in
:data:`ALLOWED_DTYPES` (little-endian bool/ints/floats) are accepted on decode;
anything else (object arrays, big-endian, structured) is a :class:`CodecError`.
numpy scalars are sent as plain msgpack numbers / booleans. Tuples arrive as lists.

Messages larger than ``max_bytes`` (default :data:`DEFAULT_MAX_MESSAGE_BYTES`) are
refused both when encoding and when decoding.
"""

from __future__ import annotations

import math
from typing import Any

import msgpack
import numpy as np

#: msgpack ext type code of a numpy array.
NDARRAY_EXT = 1
#: Largest message body accepted or produced, bytes (16 MiB).
DEFAULT_MAX_MESSAGE_BYTES = 16 << 20
#: Dimensions an array may have.
MAX_NDIM = 8
#: dtype strings (numpy ``dtype.str``) that may travel.
ALLOWED_DTYPES = frozenset({
    "|b1", "|i1", "|u1", "<i2", "<u2", "<i4", "<u4", "<i8", "<u8", "<f4", "<f8",
})


class CodecError(ValueError):
    """A body that cannot be encoded or decoded (too large, bad array, not msgpack)."""


def _default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        arr = obj
        if arr.dtype.byteorder == ">" or (arr.dtype.byteorder == "=" and not np.little_endian):
            arr = arr.astype(arr.dtype.newbyteorder("<"))
        if arr.dtype.str not in ALLOWED_DTYPES:
            raise CodecError(f"arrays of dtype {obj.dtype} cannot be sent (allowed: {sorted(ALLOWED_DTYPES)})")
        payload = msgpack.packb([arr.dtype.str, list(arr.shape), arr.tobytes(order="C")], use_bin_type=True)
        return msgpack.ExtType(NDARRAY_EXT, payload)
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    raise CodecError(f"cannot encode an object of type {type(obj).__name__}")


def _ext_hook(code: int, data: bytes) -> Any:
    if code != NDARRAY_EXT:
        raise CodecError(f"unknown msgpack ext type {code}")
    try:
        dtype_str, shape, raw = msgpack.unpackb(data, raw=False, use_list=True)
    except (ValueError, TypeError, msgpack.UnpackException) as exc:
        raise CodecError(f"malformed array payload: {exc}") from None
    if not isinstance(dtype_str, str) or dtype_str not in ALLOWED_DTYPES:
        raise CodecError(f"array dtype {dtype_str!r} not allowed (allowed: {sorted(ALLOWED_DTYPES)})")
    if (not isinstance(shape, list) or len(shape) > MAX_NDIM
            or not all(isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in shape)):
        raise CodecError(f"array shape must be a list of at most {MAX_NDIM} integers >= 0, got {shape!r}")
    if not isinstance(raw, bytes):
        raise CodecError("array data must be msgpack bin")
    dtype = np.dtype(dtype_str)
    if math.prod(shape) * dtype.itemsize != len(raw):
        raise CodecError(f"array of shape {shape} and dtype {dtype_str} needs "
                         f"{math.prod(shape) * dtype.itemsize} bytes, got {len(raw)}")
    return np.frombuffer(raw, dtype=dtype).reshape(shape).copy()


def encode(obj: Any, max_bytes: int = DEFAULT_MAX_MESSAGE_BYTES) -> bytes:
    """msgpack bytes of ``obj`` (dicts, lists, str, numbers, bool, None, bytes, numpy arrays)."""
    try:
        data = msgpack.packb(obj, default=_default, use_bin_type=True)
    except CodecError:
        raise
    except (TypeError, ValueError, OverflowError) as exc:
        raise CodecError(f"cannot encode message: {exc}") from None
    if len(data) > max_bytes:
        raise CodecError(f"message of {len(data)} bytes exceeds the limit of {max_bytes} bytes")
    return data


def decode(data: bytes, max_bytes: int = DEFAULT_MAX_MESSAGE_BYTES) -> Any:
    """The object in one msgpack body; :class:`CodecError` for anything malformed or too large."""
    if len(data) > max_bytes:
        raise CodecError(f"message of {len(data)} bytes exceeds the limit of {max_bytes} bytes")
    try:
        return msgpack.unpackb(data, raw=False, use_list=True, ext_hook=_ext_hook, strict_map_key=True)
    except CodecError:
        raise
    except (ValueError, TypeError, msgpack.UnpackException, msgpack.ExtraData) as exc:
        raise CodecError(f"not a valid msgpack message: {type(exc).__name__}: {exc}") from None
