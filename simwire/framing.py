"""Length-prefixed framing as SimSpark uses it on both the agent and monitor ports.

Each frame is ``[uint32 payload length, big-endian][payload bytes]``; the length
does not count the 4 prefix bytes. SimSpark trusts the length blindly (a huge
length stalls that client forever); gaitforge enforces a documented maximum and
raises :class:`FrameTooLarge` so the caller can drop the connection with a log line.
"""

from __future__ import annotations

import socket
import struct

PREFIX = struct.Struct(">I")
#: Largest payload accepted by default, in bytes. A full Nao effector message is
#: about 600 bytes; vision perceptions stay under 4 KiB. 1 MiB leaves room for
#: monitor full states with many robots.
DEFAULT_MAX_FRAME_BYTES = 1 << 20


class FrameTooLarge(ValueError):
    """A length prefix announced a payload larger than the allowed maximum."""


def encode_frame(payload: bytes | str) -> bytes:
    """Return ``payload`` with its 4-byte big-endian length prefix."""
    if isinstance(payload, str):
        payload = payload.encode("ascii", errors="replace")
    return PREFIX.pack(len(payload)) + payload


class FrameDecoder:
    """Incremental decoder: feed it received bytes, get back complete payloads.

    Incomplete frames stay buffered until more bytes arrive, exactly like
    SimSpark's per-client ``NetBuffer``.
    """

    def __init__(self, max_frame_bytes: int = DEFAULT_MAX_FRAME_BYTES) -> None:
        self.max_frame_bytes = max_frame_bytes
        self._buffer = bytearray()

    def feed(self, data: bytes) -> list[bytes]:
        """Append ``data`` and return every complete payload now buffered, in order.

        Raises :class:`FrameTooLarge` as soon as a prefix exceeds the maximum; the
        stream can no longer be trusted after that.
        """
        self._buffer += data
        frames: list[bytes] = []
        offset = 0
        buf = self._buffer
        while len(buf) - offset >= PREFIX.size:
            (length,) = PREFIX.unpack_from(buf, offset)
            if length > self.max_frame_bytes:
                raise FrameTooLarge(f"frame of {length} bytes exceeds the limit of {self.max_frame_bytes} bytes")
            end = offset + PREFIX.size + length
            if end > len(buf):
                break
            frames.append(bytes(buf[offset + PREFIX.size : end]))
            offset = end
        if offset:
            del buf[:offset]
        return frames

    @property
    def pending_bytes(self) -> int:
        """Bytes buffered that do not yet form a complete frame."""
        return len(self._buffer)


def read_frame(sock: socket.socket, max_frame_bytes: int = DEFAULT_MAX_FRAME_BYTES) -> bytes:
    """Blocking read of exactly one frame from ``sock``.

    Raises ``ConnectionError`` when the peer closes mid-frame or before a frame.
    """
    header = _recv_exact(sock, PREFIX.size)
    (length,) = PREFIX.unpack(header)
    if length > max_frame_bytes:
        raise FrameTooLarge(f"frame of {length} bytes exceeds the limit of {max_frame_bytes} bytes")
    return _recv_exact(sock, length)


def _recv_exact(sock: socket.socket, n: int) -> bytes:
    chunks = bytearray()
    while len(chunks) < n:
        chunk = sock.recv(n - len(chunks))
        if not chunk:
            raise ConnectionError("connection closed by peer")
        chunks += chunk
    return bytes(chunks)
