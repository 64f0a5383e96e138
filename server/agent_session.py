"""One connected client (agent or monitor): its socket, buffers and protocol state.

Sockets are non-blocking. Incoming bytes go through a :class:`simwire.FrameDecoder` into
``inbox``; outgoing frames go to ``outbuf`` and are written when the socket accepts them, so
a client that reads slowly (or not at all) never blocks the server or the other clients.
The owning :class:`server.app.SimServer` decides what the frames mean.
"""

from __future__ import annotations

import logging
import socket
import time
from collections import deque
from typing import TYPE_CHECKING, Any

from server.limits import InputBudget
from server.log_limit import LogLimiter
from simwire import FrameDecoder
from simwire.text import clip

if TYPE_CHECKING:
    from nao.model import NaoModel
    from server.effectors import Action, Problem
    from server.perception import PerceptionFormatter

log = logging.getLogger("server.session")

#: Bytes asked of the kernel per recv (SimSpark reads 64 KiB too).
RECV_BYTES = 64 * 1024
#: How many times one kind of bad input is logged per client before it is only counted.
PROBLEM_LOG_LIMIT = 3
#: Kinds of bad input logged per client; later kinds are only counted.
PROBLEM_KINDS_LIMIT = 16
#: Longest bad-input log text, characters.
PROBLEM_TEXT_CHARS = 300
#: Bad-input lines of all clients together (a client that reconnects gets a fresh per-client budget).
BAD_INPUT_LOG = LogLimiter(burst=100, per_s=20.0)


class ClientClosed(Exception):
    """The connection is gone or must be dropped; the message says why."""


class Connection:
    """A non-blocking socket with frame decoding and a bounded outgoing buffer."""

    kind = "client"

    def __init__(self, conn_id: int, sock: socket.socket, addr: Any, max_frame_bytes: int,
                 max_send_buffer_bytes: int, budget: InputBudget | None = None) -> None:
        self.id = conn_id
        self.sock = sock
        self.addr = addr
        self.decoder = FrameDecoder(max_frame_bytes)
        #: Complete frames received and not yet processed, oldest first.
        self.inbox: deque[bytes] = deque()
        self.outbuf = bytearray()
        self.max_send_buffer_bytes = max_send_buffer_bytes
        self.closed = False
        self._problem_counts: dict[str, int] = {}
        #: What this connection may read and cost per window (server/limits.py).
        self.budget = budget if budget is not None else InputBudget()
        #: Reading is paused until the next budget window.
        self.read_paused = False
        #: The selector events the server registered for this socket (0: not registered).
        self.events = 0
        #: Monotonic time of connecting, and since when a frame has been left unfinished (None: none).
        self.connected_at = time.monotonic()
        self.partial_since: float | None = None

    @property
    def peer(self) -> str:
        try:
            host, port = self.addr[:2]
            return f"{host}:{port}"
        except (TypeError, ValueError):
            return str(self.addr)

    def label(self) -> str:
        return f"{self.kind} #{self.id} ({self.peer})"

    def fileno(self) -> int:
        return self.sock.fileno()

    @property
    def handshaken(self) -> bool:
        """The client finished its handshake (timeouts for unfinished ones do not apply)."""
        return False

    def read_available(self) -> int:
        """One recv (at most what the budget has left) into the decoder; returns the new complete frames.

        Raises ClientClosed on EOF, a socket error or a frame over the size limit.
        """
        try:
            data = self.sock.recv(max(1, min(RECV_BYTES, self.budget.bytes_left)))
        except (BlockingIOError, InterruptedError):
            return 0
        except OSError as exc:
            raise ClientClosed(f"connection error: {exc.strerror or exc}") from None
        if not data:
            raise ClientClosed("connection closed by the peer")
        self.budget.spend_bytes(len(data))
        frames = self.decoder.feed(data)  # FrameTooLarge propagates: the stream is untrustworthy
        self.inbox.extend(frames)
        if self.decoder.pending_bytes == 0:
            self.partial_since = None
        elif self.partial_since is None or frames:
            self.partial_since = time.monotonic()  # a new unfinished frame began
        return len(frames)

    def send_frame(self, frame: bytes) -> bool:
        """Queue one encoded frame and write what the socket takes now.

        Returns True when bytes remain buffered (the caller should watch for writability).
        Raises ClientClosed when the buffer limit is exceeded or the socket failed.
        """
        if self.outbuf:
            self.outbuf += frame
        else:
            try:
                sent = self.sock.send(frame)
            except (BlockingIOError, InterruptedError):
                sent = 0
            except OSError as exc:
                raise ClientClosed(f"send failed: {exc.strerror or exc}") from None
            if sent < len(frame):
                self.outbuf += frame[sent:]
        if len(self.outbuf) > self.max_send_buffer_bytes:
            raise ClientClosed(f"not reading: more than {self.max_send_buffer_bytes} unsent bytes piled up")
        return bool(self.outbuf)

    def flush(self) -> bool:
        """Write buffered bytes; True while some remain."""
        if not self.outbuf:
            return False
        try:
            sent = self.sock.send(self.outbuf)
        except (BlockingIOError, InterruptedError):
            return True
        except OSError as exc:
            raise ClientClosed(f"send failed: {exc.strerror or exc}") from None
        del self.outbuf[:sent]
        return bool(self.outbuf)

    def report(self, problem: Problem) -> None:
        """Log a bad-input problem: at most PROBLEM_LOG_LIMIT times per kind and PROBLEM_KINDS_LIMIT kinds
        for this client, and within :data:`BAD_INPUT_LOG` for all clients together."""
        key = problem.key
        if key not in self._problem_counts and len(self._problem_counts) >= PROBLEM_KINDS_LIMIT:
            key = "(more kinds)"
        n = self._problem_counts.get(key, 0) + 1
        self._problem_counts[key] = n
        if n > PROBLEM_LOG_LIMIT:
            return
        if key == "(more kinds)":
            text = f"{PROBLEM_KINDS_LIMIT} kinds of bad input logged; later kinds are not logged"
            more = ""
            self._problem_counts[key] = PROBLEM_LOG_LIMIT  # that line once
        else:
            text = clip(problem.text, PROBLEM_TEXT_CHARS)
            more = "; further ones like it are not logged" if n == PROBLEM_LOG_LIMIT else ""
        BAD_INPUT_LOG.log(log, logging.WARNING, "bad-input", "%s: %s%s", self.label(), text, more)

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            try:
                self.sock.close()
            except OSError:
                pass


class AgentSession(Connection):
    """An agent connection and the robot it controls (once it sent ``scene``)."""

    kind = "agent"

    def __init__(self, conn_id: int, sock: socket.socket, addr: Any, max_frame_bytes: int,
                 max_send_buffer_bytes: int, budget: InputBudget | None = None) -> None:
        super().__init__(conn_id, sock, addr, max_frame_bytes, max_send_buffer_bytes, budget)
        # -- robot (after scene) --
        self.robot_id: int | None = None
        self.robot_type: int | None = None
        self.model: NaoModel | None = None
        self.world: Any = None
        self.formatter: PerceptionFormatter | None = None
        self.hinge_effectors: frozenset[str] | None = None
        self.scene_seen = False
        # -- team (after a successful init) --
        self.side: str | None = None
        self.team_name: str | None = None
        self.unum: int | None = None
        #: The next GS carries (unum N) (team side) once.
        self.announce_uniform = False
        # -- effectors that run before the next physics step, in this order --
        self.queued: dict[str, Action] = {}
        # -- sync and pacing --
        #: Sent (syn) at least once: from then on the server waits for it in sync mode.
        self.synced_once = False
        #: Sync mode: a perception was sent and its (syn) has not come yet; monotonic send time.
        self.awaiting_syn_since: float | None = None
        #: Sync mode, before the first (syn): frames not yet answered with a perception.
        self.unanswered = 0
        #: The perception built at the end of the last cycle, ready to send (encoded frame).
        self.perception: bytes | None = None
        #: That perception carries the one-time (unum N) (team side) of GS.
        self.perception_has_uniform = False
        #: Perceptions built for this agent's robot so far (SimSpark's mPerceptorCycle; See fires when % 3 == 0).
        self.perceptor_cycle = 0
        #: The last accepted say of this cycle (for hearing, issue #3).
        self.said: str | None = None

    @property
    def handshaken(self) -> bool:
        """An agent has finished its handshake once a valid ``(scene ...)`` was accepted."""
        return self.scene_seen

    def label(self) -> str:
        who = f"{self.team_name} #{self.unum} ({self.side})" if self.unum is not None else "no team"
        return f"agent #{self.id} {self.peer} [{who}]"


class MonitorSession(Connection):
    """A monitor / trainer connection on the monitor port."""

    kind = "monitor"

    def __init__(self, conn_id: int, sock: socket.socket, addr: Any, max_frame_bytes: int,
                 max_send_buffer_bytes: int, budget: InputBudget | None = None) -> None:
        super().__init__(conn_id, sock, addr, max_frame_bytes, max_send_buffer_bytes, budget)
        self.commands_seen = 0
