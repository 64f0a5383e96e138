"""The agent's TCP connection to a SimSpark-compatible server, framed with :mod:`simwire`."""

from __future__ import annotations

import socket

from simwire import DEFAULT_MAX_FRAME_BYTES, FrameDecoder, FrameTooLarge, encode_frame

#: recv() chunk size in bytes; a perception is a few KiB at most.
_RECV_BYTES = 65536


class AgentConnectionError(ConnectionError):
    """The server could not be reached (refused, unknown host, timeout)."""


class ServerDisconnected(ConnectionError):
    """The server closed the connection, stopped answering, or sent an untrustworthy stream."""


class ServerConnection:
    """One blocking TCP connection: send effector messages, receive perception payloads.

    ``recv_timeout_s`` bounds how long :meth:`receive` waits for the next message;
    a sync-mode server that waits for other agents can be slow, so keep it generous.
    """

    def __init__(
        self,
        host: str,
        port: int,
        *,
        connect_timeout_s: float = 5.0,
        recv_timeout_s: float = 30.0,
        max_frame_bytes: int = DEFAULT_MAX_FRAME_BYTES,
    ) -> None:
        self.host = host
        self.port = port
        self.recv_timeout_s = recv_timeout_s
        self._decoder = FrameDecoder(max_frame_bytes)
        self._pending: list[bytes] = []
        try:
            self._sock = socket.create_connection((host, port), timeout=connect_timeout_s)
        except ConnectionRefusedError as exc:
            raise AgentConnectionError(f"connection to {host}:{port} refused: is the server running?") from exc
        except socket.gaierror as exc:
            raise AgentConnectionError(f"cannot resolve host {host!r}: {exc}") from exc
        except TimeoutError as exc:
            raise AgentConnectionError(f"connecting to {host}:{port} timed out after {connect_timeout_s} s") from exc
        except OSError as exc:
            raise AgentConnectionError(f"cannot connect to {host}:{port}: {exc}") from exc
        self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._sock.settimeout(recv_timeout_s)

    def send(self, message: str) -> None:
        """Send one framed message (several concatenated S-expressions are fine)."""
        try:
            self._sock.sendall(encode_frame(message))
        except OSError as exc:
            raise ServerDisconnected(f"server {self.host}:{self.port} closed the connection ({exc})") from exc

    def receive(self) -> bytes:
        """Block until the next complete message and return its payload (no length prefix)."""
        while not self._pending:
            try:
                data = self._sock.recv(_RECV_BYTES)
            except TimeoutError as exc:
                raise ServerDisconnected(
                    f"server {self.host}:{self.port} sent nothing for {self.recv_timeout_s} s"
                ) from exc
            except OSError as exc:
                raise ServerDisconnected(f"server {self.host}:{self.port} closed the connection ({exc})") from exc
            if not data:
                raise ServerDisconnected(f"server {self.host}:{self.port} closed the connection")
            try:
                self._pending.extend(self._decoder.feed(data))
            except FrameTooLarge as exc:
                raise ServerDisconnected(f"server {self.host}:{self.port} sent a bad frame: {exc}") from exc
        return self._pending.pop(0)

    def receive_latest(self) -> tuple[bytes, int]:
        """Return the newest complete message and how many older buffered ones were skipped.

        Blocks for one message if none is buffered; useful in real-time mode when
        the agent fell behind.
        """
        payload = self.receive()
        skipped = 0
        while self._pending:
            payload = self._pending.pop(0)
            skipped += 1
        return payload, skipped

    def close(self) -> None:
        try:
            self._sock.close()
        except OSError:
            pass

    def __enter__(self) -> ServerConnection:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
