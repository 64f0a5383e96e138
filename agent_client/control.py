"""The agent side of the control protocol: a pyzmq REP endpoint serving one handler.

:class:`ControlEndpoint` binds (``tcp://127.0.0.1:0`` picks a free port), then
answers every request with exactly one reply, whatever arrives: undecodable
bodies, multipart messages (a request is one frame), unknown methods, bad params
and handler crashes all become error replies
(:func:`control_protocol.schema.error_reply`) and the endpoint keeps serving. Codec and envelopes are :mod:`control_protocol`.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

import zmq

from control_protocol.codec import DEFAULT_MAX_MESSAGE_BYTES, CodecError, decode, encode
from control_protocol.schema import ErrorKind, RequestError, error_reply, ok_reply, parse_request, request_id_of

log = logging.getLogger("agent_client.control")

#: Longest single poll, ms, so a stop request is noticed.
_POLL_MS = 200
#: Bodies up to this much over the limit still get a clear error reply; bigger ones make
#: zmq drop the peer's connection (the client then times out).
_ZMQ_SLACK_BYTES = 1 << 20

Handler = Callable[[str, dict[str, Any]], Any]


class SimError(RuntimeError):
    """The simulation server failed under a request (refused, disconnected, timed out)."""


def _zmq_address(address: str) -> str:
    """``tcp://HOST:0`` -> ``tcp://HOST:*`` (zmq's spelling of "any free port")."""
    return address[:-2] + ":*" if address.startswith("tcp://") and address.endswith(":0") else address


class ControlEndpoint:
    """REP socket at ``address`` dispatching ``(method, params)`` to ``handler``.

    ``handler`` returns the result (anything :func:`control_protocol.codec.encode`
    takes) or raises :class:`~control_protocol.schema.RequestError` (bad params,
    not connected), :class:`SimError`, or anything else (reported as ``internal``).
    """

    def __init__(self, address: str, handler: Handler, *, max_message_bytes: int = DEFAULT_MAX_MESSAGE_BYTES,
                 context: zmq.Context | None = None) -> None:
        self.handler = handler
        self.max_message_bytes = max_message_bytes
        self._ctx = context or zmq.Context.instance()
        self._sock = self._ctx.socket(zmq.REP)
        self._sock.setsockopt(zmq.LINGER, 0)
        self._sock.setsockopt(zmq.MAXMSGSIZE, max_message_bytes + _ZMQ_SLACK_BYTES)
        try:
            self._sock.bind(_zmq_address(address))
        except zmq.ZMQError as exc:
            self._sock.close()
            raise OSError(f"cannot bind the control endpoint {address}: {exc}") from None
        self.address: str = self._sock.getsockopt_string(zmq.LAST_ENDPOINT)
        self.stop_requested = False
        self.requests_served = 0

    def handle_body(self, body: bytes) -> bytes:
        """One request body -> one reply body; never raises."""
        request_id: int | None = None
        try:
            obj = decode(body, self.max_message_bytes)
            request_id = request_id_of(obj)
            request_id, method, params = parse_request(obj)
            result = self.handler(method, params)
            reply = ok_reply(request_id, result)
        except CodecError as exc:
            reply = error_reply(request_id, ErrorKind.BAD_REQUEST, str(exc))
        except RequestError as exc:
            reply = error_reply(request_id, exc.kind, str(exc))
        except SimError as exc:
            reply = error_reply(request_id, ErrorKind.SIM_ERROR, str(exc))
        except Exception as exc:  # a worker bug must not stop the worker
            log.exception("control request failed")
            reply = error_reply(request_id, ErrorKind.INTERNAL, f"{type(exc).__name__}: {exc}")
        try:
            return encode(reply, self.max_message_bytes)
        except CodecError as exc:
            return encode(error_reply(request_id, ErrorKind.INTERNAL, f"the reply could not be encoded: {exc}"))

    def serve(self, should_stop: Callable[[], bool] | None = None) -> None:
        """Answer requests until :attr:`stop_requested` (set by the handler) or ``should_stop()``."""
        while not self.stop_requested and not (should_stop is not None and should_stop()):
            if not self._sock.poll(_POLL_MS, zmq.POLLIN):
                continue
            # All frames of the message: a REP socket must take every part before it may reply.
            frames = self._sock.recv_multipart()
            if len(frames) == 1:
                reply = self.handle_body(frames[0])
            else:
                reply = encode(error_reply(None, ErrorKind.BAD_REQUEST,
                                           f"a request is one message frame, got {len(frames)}"))
            self._sock.send(reply)
            self.requests_served += 1

    def close(self, linger_ms: int = 0) -> None:
        """Close the socket; ``linger_ms`` lets an already queued reply go out first."""
        self._sock.close(linger=linger_ms)
