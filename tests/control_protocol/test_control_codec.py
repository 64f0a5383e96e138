"""control_protocol codec and envelopes: arrays round-trip typed, everything odd is refused clearly."""

from __future__ import annotations

import pickle

import msgpack
import numpy as np
import pytest

from control_protocol.codec import ALLOWED_DTYPES, NDARRAY_EXT, CodecError, decode, encode
from control_protocol.schema import ErrorKind, RequestError, make_request, parse_request

pytestmark = pytest.mark.fast


@pytest.mark.parametrize("dtype", sorted(ALLOWED_DTYPES))
def test_arrays_round_trip_with_dtype_and_shape(dtype: str) -> None:
    arr = (np.arange(24) % 2 == 0) if dtype == "|b1" else np.arange(24).astype(dtype)
    arr = arr.reshape(2, 3, 4)
    out = decode(encode({"a": arr}))["a"]
    assert out.dtype == np.dtype(dtype) and out.shape == (2, 3, 4)
    np.testing.assert_array_equal(out, arr)
    out[0, 0, 0] = out[0, 0, 1]  # decoded arrays are writable copies


def test_odd_shapes_and_non_contiguous_and_big_endian() -> None:
    for arr in (np.zeros((0, 3)), np.array(2.5), np.arange(10.0)[::3], np.arange(4, dtype=">f8")):
        out = decode(encode(arr))
        np.testing.assert_array_equal(out, arr)
        assert out.shape == arr.shape


def test_numpy_scalars_become_plain_values_and_nan_survives() -> None:
    out = decode(encode({"f": np.float32(1.5), "i": np.int64(3), "b": np.bool_(True), "n": float("nan")}))
    assert out["f"] == 1.5 and out["i"] == 3 and out["b"] is True and np.isnan(out["n"])


def test_object_arrays_and_unknown_types_are_refused() -> None:
    with pytest.raises(CodecError, match="dtype"):
        encode(np.array([{"x": 1}], dtype=object))
    with pytest.raises(CodecError):
        encode({"x": object()})


def _ext(dtype: str, shape: list[int], raw: bytes) -> bytes:
    payload = msgpack.packb([dtype, shape, raw], use_bin_type=True)
    return msgpack.packb({"a": msgpack.ExtType(NDARRAY_EXT, payload)}, use_bin_type=True)


def test_decode_refuses_bad_arrays_and_never_unpickles() -> None:
    with pytest.raises(CodecError, match="not allowed"):
        decode(_ext("|O", [1], pickle.dumps([1])))
    with pytest.raises(CodecError, match="needs 24 bytes"):
        decode(_ext("<f8", [3], b"\0" * 8))
    with pytest.raises(CodecError, match="shape"):
        decode(_ext("<f8", [-1], b""))
    with pytest.raises(CodecError, match="unknown msgpack ext"):
        decode(msgpack.packb(msgpack.ExtType(42, b"x")))
    with pytest.raises(CodecError, match="not a valid msgpack"):
        decode(b"\xc1\xc1\xc1")  # 0xc1 is never used by msgpack
    with pytest.raises(CodecError, match="not a valid msgpack"):
        decode(pickle.dumps({"a": 1}))


def test_size_limit_both_ways() -> None:
    big = np.zeros(1000)
    with pytest.raises(CodecError, match="exceeds"):
        encode(big, max_bytes=1000)
    body = encode(big)
    with pytest.raises(CodecError, match="exceeds"):
        decode(body, max_bytes=1000)


def test_parse_request_accepts_the_envelope_and_names_problems() -> None:
    assert parse_request(make_request(3, "Step", {"cycles": 2})) == (3, "Step", {"cycles": 2})
    cases = [
        ([1, 2], ErrorKind.BAD_REQUEST), ({"v": 99, "id": 1, "method": "Step"}, ErrorKind.BAD_REQUEST),
        ({"v": 1, "id": "x", "method": "Step"}, ErrorKind.BAD_REQUEST),
        ({"v": 1, "id": 1, "method": "Jump"}, ErrorKind.BAD_METHOD),
        ({"v": 1, "id": 1, "method": "Step", "params": [1]}, ErrorKind.BAD_PARAMS),
        ({"v": 1, "id": 1, "method": "Step", "extra": 1}, ErrorKind.BAD_REQUEST),
    ]
    for obj, kind in cases:
        with pytest.raises(RequestError) as info:
            parse_request(obj)
        assert info.value.kind is kind, obj
