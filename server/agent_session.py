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
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from server.limits import InputBudget
from server.log_limit import LogLimiter
from simwire import FrameDecoder
from simwire.text import clip

if TYPE_CHECKING:
    from nao.model import NaoModel
    from server.effectors import Action, Problem
    from server.game_state import Uniform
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


@dataclass
class Robot:
    """The robot an agent controls, from its ``(scene ...)`` on, and the world it lives in."""

    #: The World holding it (replaced when world health rebuilds a poisoned world).
    world: Any
    #: Its id in that world.
    robot_id: int
    #: Nao type, 0-4.
    robot_type: int
    model: NaoModel
    #: Writes its perceptions (one per robot type, shared by the robots of that type).
    formatter: PerceptionFormatter
    #: The hinge effector names its joint-velocity messages may use.
    hinge_effectors: frozenset[str] = field(init=False)

    def __post_init__(self) -> None:
        self.hinge_effectors = frozenset(self.model.effector_names)


@dataclass
class SyncState:
    """Sync mode (``--sync``): where the agent stands in the perception / ``(syn)`` exchange."""

    #: Sent (syn) at least once: from then on the server waits for it.
    synced_once: bool = False
    #: A perception was sent and its (syn) has not come yet; monotonic send time, s.
    awaiting_syn_since: float | None = None
    #: Before the first (syn): frames not yet answered with a perception.
    unanswered: int = 0

    @property
    def owes_syn(self) -> bool:
        """The server must wait for this agent's (syn) before the next cycle."""
        return self.synced_once and self.awaiting_syn_since is not None


@dataclass
class PerceptionState:
    """The agent's next perception and what goes into it."""

    #: Built at the end of the last cycle, ready to send (encoded frame); None: nothing to send.
    frame: bytes | None = None
    #: The next GS carries (unum N) (team side) once (set by a successful init).
    announce_uniform: bool = False
    #: ``frame`` is the one carrying it (once sent, the announcement is done).
    frame_announces_uniform: bool = False
    #: Perceptions built for this agent's robot so far (SimSpark's mPerceptorCycle; See fires when % 3 == 0).
    perceptor_cycle: int = 0


@dataclass
class AnswerTiming:
    """How often the robot's physics stepped on old commands (in real time: the agent's answer came late).

    Counted from the agent's first message after its robot exists. SimSpark's effectors are sticky, so
    a step with no new message since the previous step runs the previous velocities again.
    """

    #: A message arrived since the last physics step of this robot.
    fresh: bool = False
    #: Physics steps of this robot since its first message.
    steps: int = 0
    #: Of those, steps with no new message since the step before.
    stale_steps: int = 0

    def step(self) -> None:
        """One physics step of the robot: count it (and whether it had a new message)."""
        if self.steps or self.fresh:
            self.steps += 1
            self.stale_steps += not self.fresh
        self.fresh = False


class AgentSession(Connection):
    """An agent connection: its robot (after ``scene``), uniform (after ``init``) and sync state."""

    kind = "agent"

    def __init__(self, conn_id: int, sock: socket.socket, addr: Any, max_frame_bytes: int,
                 max_send_buffer_bytes: int, budget: InputBudget | None = None) -> None:
        super().__init__(conn_id, sock, addr, max_frame_bytes, max_send_buffer_bytes, budget)
        #: A valid (scene ...) was accepted (the robot is built before the next physics step).
        self.scene_seen = False
        #: Scene, init and beam requests carried out before the next physics step, in that order.
        self.queued: dict[str, Action] = {}
        #: None until the scene request was carried out.
        self.robot: Robot | None = None
        #: Team side, name and number; None until a successful init.
        self.uniform: Uniform | None = None
        self.sync = SyncState()
        self.perception = PerceptionState()
        self.timing = AnswerTiming()

    @property
    def handshaken(self) -> bool:
        """An agent has finished its handshake once a valid ``(scene ...)`` was accepted."""
        return self.scene_seen

    def label(self) -> str:
        u = self.uniform
        who = f"{u.team_name} #{u.unum} ({u.side})" if u is not None else "no team"
        return f"agent #{self.id} {self.peer} [{who}]"


class MonitorSession(Connection):
    """A monitor / trainer connection on the monitor port."""

    kind = "monitor"
