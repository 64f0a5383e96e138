"""The trainer side of the control protocol: one REQ socket to one agent worker.

A REQ socket must alternate send / receive. After a timeout its state is unknown,
so the client closes it (linger 0) and opens a fresh one: the next call works
again if the worker comes back, and a late reply to the abandoned request is
never mistaken for the next one (ids are checked too).

``call`` is ``send`` + ``receive``; a trainer driving N workers sends to all of
them first and then receives from each (see :mod:`gym_bridge.vector`).
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable
from typing import Any

import zmq

from control_protocol.codec import DEFAULT_MAX_MESSAGE_BYTES, CodecError, decode, encode
from control_protocol.schema import ControlError, RemoteError, WorkerDied, WorkerTimeout, make_request

#: Longest single poll while waiting, s, so a dead worker process is noticed quickly.
_POLL_SLICE_S = 0.2


class ControlClient:
    """REQ client of one worker at ``address`` (e.g. ``tcp://127.0.0.1:5555``).

    ``timeout_s`` bounds every wait for a reply unless a call passes its own.
    ``is_alive`` (optional, e.g. ``lambda: proc.poll() is None``) is polled while
    waiting: when it turns False the wait ends at once with :class:`WorkerDied`.
    """

    def __init__(
        self,
        address: str,
        *,
        timeout_s: float = 30.0,
        is_alive: Callable[[], bool] | None = None,
        max_message_bytes: int = DEFAULT_MAX_MESSAGE_BYTES,
        context: zmq.Context | None = None,
        name: str | None = None,
    ) -> None:
        if timeout_s <= 0:
            raise ValueError(f"timeout_s must be > 0, got {timeout_s}")
        self.address = address
        self.name = name or address
        self.timeout_s = timeout_s
        self.is_alive = is_alive
        self.max_message_bytes = max_message_bytes
        self._ctx = context or zmq.Context.instance()
        self._ids = itertools.count(1)
        self._pending: tuple[int, str] | None = None
        self._sock: zmq.Socket | None = None
        self._open()

    def _open(self) -> None:
        sock = self._ctx.socket(zmq.REQ)
        sock.setsockopt(zmq.LINGER, 0)
        sock.setsockopt(zmq.MAXMSGSIZE, self.max_message_bytes)
        sock.connect(self.address)
        self._sock = sock

    def _reset_socket(self) -> None:
        if self._sock is not None:
            self._sock.close(linger=0)
        self._pending = None
        self._open()

    @property
    def pending(self) -> bool:
        """A request was sent and its reply not yet received."""
        return self._pending is not None

    def send(self, method: str, params: dict[str, Any] | None = None) -> None:
        """Send one request (no waiting for the reply; call :meth:`receive` next)."""
        if self._sock is None:
            raise ControlError(f"control client for {self.name} is closed")
        if self._pending is not None:
            raise ControlError(f"{self.name}: {self._pending[1]} is still awaiting its reply; receive() first")
        request_id = next(self._ids)
        body = encode(make_request(request_id, method, params), self.max_message_bytes)
        try:
            self._sock.send(body, flags=zmq.NOBLOCK)
        except zmq.Again:
            # REQ queues the message unless the pipe is full; treat that as a dead peer.
            self._reset_socket()
            raise WorkerTimeout(f"{method}: could not send to the worker at {self.name}") from None
        self._pending = (request_id, method)

    def receive(self, timeout_s: float | None = None) -> Any:
        """Wait for the reply of the last :meth:`send`; its ``result``.

        Raises :class:`RemoteError` for an error reply, :class:`WorkerTimeout`
        when nothing came within the timeout, :class:`WorkerDied` when
        ``is_alive`` reports the worker gone.
        """
        if self._pending is None or self._sock is None:
            raise ControlError(f"{self.name}: nothing sent, nothing to receive")
        request_id, method = self._pending
        limit_s = self.timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + limit_s
        while True:
            left_s = deadline - time.monotonic()
            if left_s <= 0:
                self._reset_socket()
                raise WorkerTimeout(
                    f"{method}: the worker at {self.name} did not answer within {limit_s:g} s "
                    "(hung, overloaded or gone)")
            if self._sock.poll(int(1000 * min(left_s, _POLL_SLICE_S)), zmq.POLLIN):
                body = self._sock.recv()
                break
            if self.is_alive is not None and not self.is_alive():
                self._reset_socket()
                raise WorkerDied(f"{method}: the worker process behind {self.name} has exited")
        self._pending = None
        try:
            reply = decode(body, self.max_message_bytes)
        except CodecError as exc:
            raise ControlError(f"{method}: unreadable reply from {self.name}: {exc}") from None
        if not isinstance(reply, dict) or "ok" not in reply:
            raise ControlError(f"{method}: malformed reply from {self.name}: {str(reply)[:200]}")
        if reply.get("id") not in (request_id, None):
            raise ControlError(f"{method}: reply id {reply.get('id')} from {self.name}, expected {request_id}")
        if not reply["ok"]:
            err = reply.get("error") or {}
            raise RemoteError(str(err.get("kind", "?")), str(err.get("message", "")), method, self.name)
        return reply.get("result")

    def call(self, method: str, params: dict[str, Any] | None = None, timeout_s: float | None = None) -> Any:
        """``send`` then ``receive``: one request, one result."""
        self.send(method, params)
        return self.receive(timeout_s)

    def close(self) -> None:
        """Close the socket (no message is sent to the worker)."""
        if self._sock is not None:
            self._sock.close(linger=0)
            self._sock = None
        self._pending = None

    def __enter__(self) -> ControlClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
