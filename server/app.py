"""The SimServer: listeners, the cycle loop, agent sessions, sync and real-time pacing.

One thread, one ``selectors`` loop, non-blocking sockets. One cycle follows SimSpark
(simspark-protocol.md 4.2), so an action sent after perception k acts in step k+2:

1. **start**: read every pending frame; hinge velocities are applied at once, scene /
   init / beam are queued. Sync mode keeps reading until every agent that has synced at
   least once answered its last perception with ``(syn)`` (see :meth:`SimServer._sync_ready_agents`).
2. **sense**: send each agent the perception built at the end of the previous cycle.
3. **step**: run the queued scene / init / beam, step every world 20 ms, advance the game clock.
4. **pace**: real-time mode waits (serving I/O) until 20 ms of wall time have passed.
5. **end**: build every robot's perception for the next cycle; monitor updates.

The cycle runs for the agents that take part in it: all of them, except with ``--world
per-agent --sync``, where every world has its own clock and only the agents whose ``(syn)``
came (and their worlds) take part, so a slow agent never holds up the others.

Vision and hearing are server/senses.py, the monitor port and trainer commands
server/monitor_port.py, the world's health checks server/world_health.py.
"""

from __future__ import annotations

import errno
import logging
import random
import selectors
import socket
import time
from collections.abc import Callable
from typing import Any

from nao import field as fld
from nao.model import nao_model
from server.agent_session import AgentSession, ClientClosed, Connection, MonitorSession, Robot
from server.config import ServerSettings, physics_settings
from server.effectors import (
    BeamRequest,
    InitRequest,
    JointVelocity,
    PassRequest,
    Problem,
    SayRequest,
    SceneRequest,
    SynRequest,
    parse_agent_message,
)
from server.game_log import GameLog, GameLogError
from server.game_state import BeamRejected, GameState, InitRejected
from server.limits import (
    ACCEPT_BACKOFF_S,
    AGENT_MAX_TOKENS,
    FLOOD_DROP_WINDOWS,
    MONITOR_CYCLE_BYTE_BUDGET,
    MONITOR_CYCLE_PARSE_BUDGET_S,
    MONITOR_MAX_COMMANDS,
    MONITOR_MAX_TOKENS,
    InputBudget,
)
from server.log_limit import LogLimiter
from server.monitor_port import MonitorPort
from server.perception import GroundTruth, PerceptionFormatter, format_ground_truth, format_gs, format_time
from server.referee import BasicReferee
from server.scene_encoder import MONITOR_INTERVAL_CYCLES
from server.senses import AgentSenses, vision_config
from server.world_health import WorldHealth
from simwire import FrameTooLarge, encode_frame, parse_sexp_tolerant

log = logging.getLogger("server")

#: Vision fires when the agent's perceptor cycle is a multiple of this (naoneckhead.rsg setInterval 3).
VISION_INTERVAL_CYCLES = 3
#: Longest single wait in the sync loop, s, so timeouts and stop requests are noticed.
MAX_POLL_S = 0.5
_LISTEN_BACKLOG = 64
#: SO_SNDBUF of every client socket, bytes (about 100 perceptions).
KERNEL_SEND_BUFFER_BYTES = 128 * 1024
#: SO_RCVBUF of the listeners (inherited by every client socket), bytes: 8 maximum-size frames. An
#: honest client sends < 1 KiB a cycle; a flooder cannot park megabytes in the kernel per connection.
KERNEL_RECV_BUFFER_BYTES = 64 * 1024
#: How often the handshake / partial-frame timeouts are looked at, s.
TIMEOUT_CHECK_INTERVAL_S = 0.1
#: accept() errors that mean "out of file descriptors or memory": the listeners pause a while.
_RESOURCE_ERRNOS = frozenset({errno.EMFILE, errno.ENFILE, errno.ENOBUFS, errno.ENOMEM})

_AGENT_LISTENER = "agent-listener"
_MONITOR_LISTENER = "monitor-listener"
_WAKEUP = "wakeup"

WorldFactory = Callable[[int], Any]


class BindError(OSError):
    """A listening address could not be bound (typically: the port is taken)."""


def default_world_factory(settings: ServerSettings) -> WorldFactory:
    """``seed -> World`` with the physics settings of ``settings`` (imports pybullet lazily).

    Raises :class:`server.world.PhysicsBuildError` at once when the installed pybullet cannot run them.
    """
    from server.world import World, check_physics_build

    physics = physics_settings(settings)
    check_physics_build(physics)
    return lambda seed: World(physics, seed=seed)


class SimServer:
    """The gaitforge server process state. Use :meth:`bind`, then :meth:`serve_forever`."""

    def __init__(self, settings: ServerSettings, world_factory: WorldFactory | None = None) -> None:
        self.settings = settings
        self.cycle_s = physics_settings(settings).cycle_s
        self._world_factory = world_factory
        self.game = GameState(random.Random(settings.seed), beam_noise=settings.beam_noise,
                              robot_type_limits=settings.robot_type_limits, decimals=settings.decimals)
        self._sel = selectors.DefaultSelector()
        self.agents: dict[int, AgentSession] = {}
        self.monitors: dict[int, MonitorSession] = {}
        self._next_conn_id = 1
        self._listeners: dict[str, socket.socket] = {}
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self._sel.register(self._wake_r, selectors.EVENT_READ, _WAKEUP)
        self._stop = False
        #: Cycles completed; simulation time is cycle * cycle_s.
        self.cycle = 0
        self._shared_world: Any = None
        self._worlds_created = 0
        self._formatters: dict[int, PerceptionFormatter] = {}
        self._next_cycle_at: float | None = None
        self._cpu_start_s = time.process_time()
        #: Vision and hearing (server/senses.py): one vision perceptor per robot, one hearing hub per world.
        self.senses = AgentSenses(vision_config(settings.vision_noise, settings.view_cone_deg,
                                                 settings.ground_truth or settings.training_fields),
                                  settings.seed, settings.decimals)
        #: Monitor views, trainer commands and the game log (server/monitor_port.py).
        self.monitor_service = MonitorPort(self, self._send, self._drop, seed=settings.seed)
        #: Goals and kick-offs in the shared world (no full referee).
        self.referee = BasicReferee()
        #: NaN / escaped robots and balls after each step, and their repair (server/world_health.py).
        self.health = WorldHealth()
        #: Log lines any client can cause (connects, accept errors, internal errors), rate-limited.
        self.log_limit = LogLimiter(burst=100, per_s=20.0)
        #: accept() failed for lack of resources: listeners paused until this monotonic time.
        self._accept_paused_until: float | None = None
        self._next_timeout_check = 0.0

    # -- lifecycle -----------------------------------------------------------------------------

    @property
    def time_s(self) -> float:
        """Simulation time since start, s (what ``(time (now ...))`` reports)."""
        return self.cycle * self.cycle_s

    def bind(self) -> None:
        """Create the listening sockets, the shared world and the game log.

        Raises BindError with a clear message, GameLogError when ``--game-log`` cannot be written
        (both after closing everything), or PhysicsBuildError (before binding anything).
        """
        s = self.settings
        if self._world_factory is None:
            self._world_factory = default_world_factory(s)
        for tag, port, what in ((_AGENT_LISTENER, s.agent_port, "agent"), (_MONITOR_LISTENER, s.monitor_port, "monitor")):
            self._listeners[tag] = self._listen(s.host, port, what)
            self._sel.register(self._listeners[tag], selectors.EVENT_READ, tag)
        if s.world_mode == "shared":
            self._shared_world = self._new_world()
        if s.game_log:
            # The monitor port writes every monitor cycle to it (server/game_log.py).
            try:
                self.monitor_service.game_log = GameLog(s.game_log)
            except GameLogError:
                self.close()
                raise
            self.monitor_service.cut_log_per_episode = s.game_log_per_episode

    def _listen(self, host: str, port: int, what: str) -> socket.socket:
        try:
            infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
        except socket.gaierror as exc:
            raise BindError(errno.EADDRNOTAVAIL, f"cannot resolve host {host!r}: {exc}") from None
        # "localhost" may resolve to ::1 first; agents mostly connect to 127.0.0.1, so prefer IPv4.
        infos.sort(key=lambda info: info[0] != socket.AF_INET)
        family, _, _, _, sockaddr = infos[0]
        sock = socket.socket(family, socket.SOCK_STREAM)
        # SO_REUSEADDR allows restarting over TIME_WAIT, but (on Linux) still refuses a port
        # that another socket listens on, so a taken port is reported.
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, KERNEL_RECV_BUFFER_BYTES)  # before listen: inherited
        try:
            sock.bind(sockaddr)
            sock.listen(_LISTEN_BACKLOG)
        except OSError as exc:
            sock.close()
            self.close()
            reason = "the port is already in use" if exc.errno == errno.EADDRINUSE else (exc.strerror or str(exc))
            raise BindError(exc.errno or 0, f"cannot listen for {what}s on {host}:{port}: {reason}") from None
        sock.setblocking(False)
        return sock

    def address(self, which: str = "agent") -> tuple[str, int]:
        """The bound (host, port) of the ``agent`` or ``monitor`` listener."""
        sock = self._listeners[_AGENT_LISTENER if which == "agent" else _MONITOR_LISTENER]
        host, port = sock.getsockname()[:2]
        return host, port

    def listening_line(self) -> str:
        """The one line printed at start: ``gaitforge server listening: agents H:P, monitor H:P``."""
        ah, ap = self.address("agent")
        mh, mp = self.address("monitor")
        s = self.settings
        mode = f"sync={'on' if s.sync else 'off'} real-time={'on' if s.real_time else 'off'} world={s.world_mode}"
        return f"gaitforge server listening: agents {ah}:{ap}, monitor {mh}:{mp} ({mode})"

    def request_stop(self) -> None:
        """Ask the loop to stop after the current step; safe to call from a signal handler."""
        self._stop = True
        try:
            self._wake_w.send(b"x")
        except OSError:
            pass

    def serve_forever(self) -> None:
        """Run cycles until :meth:`request_stop`; then close everything."""
        try:
            while not self._stop:
                self.run_cycle()
        finally:
            cpu_s = time.process_time() - self._cpu_start_s
            per_cycle = f", {1000 * cpu_s / self.cycle:.3f} ms CPU per cycle" if self.cycle else ""
            log.info("stopping after %d cycles (sim time %.2f s)%s", self.cycle, self.time_s, per_cycle)
            self.close()

    def close(self) -> None:
        """Close every connection, listener and world (idempotent)."""
        for conn in list(self.agents.values()) + list(self.monitors.values()):
            self._drop(conn, "server stopping", logging.DEBUG)
        for sock in self._listeners.values():
            try:
                self._sel.unregister(sock)
            except (KeyError, ValueError):
                pass
            sock.close()
        self._listeners.clear()
        if self._shared_world is not None:
            self._shared_world.close()
            self._shared_world = None
        if self.monitor_service.game_log is not None:
            self.monitor_service.game_log.close()

    # -- one cycle -----------------------------------------------------------------------------

    def run_cycle(self) -> None:
        """One full server cycle (see the module docstring)."""
        self._new_budget_windows()
        agents = self._start_cycle()
        if self._stop:
            return
        self._sense_agents(agents)
        self._step(agents)
        self._pace()
        self._end_cycle(agents)

    @property
    def _worlds_step_alone(self) -> bool:
        """``--world per-agent --sync``: each world steps when its own agent is ready.

        Each world keeps its own clock then; the game clock and the monitor cycle count the server's cycles.
        """
        return self.settings.sync and self.settings.world_mode == "per-agent"

    def _start_cycle(self) -> list[AgentSession]:
        """Take in the agents' frames (in sync mode: until a cycle may run); returns the agents taking part."""
        if not self.settings.sync:
            idle = not self.settings.real_time and not any(
                a.robot is not None or a.queued or a.inbox for a in self.agents.values())
            # Free-running with no robot: block until something happens instead of spinning.
            self._poll(None if idle else 0.0)
            self._process_all_agent_frames()
            return list(self.agents.values())
        if self._worlds_step_alone:
            self._poll(0.0)  # take in every frame already there: more worlds per pass, fewer passes
        while not self._stop:
            self._process_all_agent_frames()
            ready = self._sync_ready_agents()
            if ready:
                return ready
            self._poll(self._sync_wait_s())
            self._drop_silent_agents()
        return []

    def _sync_ready_agents(self) -> list[AgentSession]:
        """Sync mode: the agents whose cycle may run now (empty: wait).

        An agent is held while it owes the ``(syn)`` for its last perception (after its first
        ``(syn)``), and has work when it has a queued scene/init/beam, or a robot and either has
        synced or has an unanswered message (before its first ``(syn)``). So an idle server
        does not spin, and a new agent is answered message by message without ever being
        waited for. One shared clock: the cycle runs for all agents when none is held and one
        has work. Worlds stepping alone: it runs for each agent not held that has work.
        """
        agents = list(self.agents.values())
        if self._worlds_step_alone:
            return [a for a in agents if not a.closed and not a.sync.owes_syn and self._has_sync_work(a)]
        if any(a.sync.owes_syn for a in agents) or not any(self._has_sync_work(a) for a in agents):
            return []
        return agents

    @staticmethod
    def _has_sync_work(a: AgentSession) -> bool:
        """A queued scene/init/beam, or a robot and a (syn) or unanswered message (see _sync_ready_agents)."""
        return bool(a.queued) or (a.robot is not None and (a.sync.synced_once or a.sync.unanswered > 0))

    def _sync_wait_s(self) -> float:
        timeout = self.settings.sync_timeout_s
        if timeout <= 0:
            return MAX_POLL_S
        now = time.monotonic()
        waits = [a.sync.awaiting_syn_since + timeout - now for a in self.agents.values()
                 if a.sync.synced_once and a.sync.awaiting_syn_since is not None]
        return max(0.0, min([MAX_POLL_S, *waits]))

    def _drop_silent_agents(self) -> None:
        timeout = self.settings.sync_timeout_s
        if timeout <= 0:
            return
        now = time.monotonic()
        for a in list(self.agents.values()):
            since = a.sync.awaiting_syn_since
            if a.sync.synced_once and since is not None and now - since > timeout:
                self._drop(a, f"no (syn) for {timeout:g} s in sync mode (--sync-timeout)", logging.WARNING)

    def _sense_agents(self, agents: list[AgentSession]) -> None:
        sync = self.settings.sync
        now = time.monotonic()
        for a in agents:
            p = a.perception
            frame = p.frame
            if frame is None or a.closed:
                continue
            if sync:
                if a.sync.synced_once:
                    a.sync.awaiting_syn_since = now
                elif a.sync.unanswered > 0:
                    a.sync.unanswered -= 1
                else:
                    continue  # never flood an agent that has not synced yet
            p.frame = None
            if p.announce_uniform and p.frame_announces_uniform:
                p.announce_uniform = False
            self._send(a, frame)

    def _step(self, agents: list[AgentSession]) -> None:
        """Carry out the queued scene / init / beam, step the worlds, advance the clocks."""
        for a in agents:
            if a.queued and not a.closed:
                self._guarded(a, self._run_queued, a)
        if self.settings.world_mode == "shared":
            worlds = [self._shared_world] if self._shared_world is not None else []
        else:
            worlds = [a.robot.world for a in agents if a.robot is not None and not a.closed]
        for world in worlds:
            world.step()
            self._check_health(world)
        for a in agents:
            if a.robot is not None and not a.closed:
                a.timing.step()
        self.game.advance(self.cycle_s)
        if self._shared_world is not None:
            self.referee.update(self.game, self._shared_world, self.cycle_s)
        self.cycle += 1

    def _pace(self) -> None:
        """Real-time mode: serve I/O until this cycle's 20 ms of wall time are over."""
        if not self.settings.real_time:
            return
        now = time.monotonic()
        if self._next_cycle_at is None:
            self._next_cycle_at = now
        self._next_cycle_at += self.cycle_s
        if self._next_cycle_at < now - self.cycle_s:
            self._next_cycle_at = now  # fell behind: drop the lost time, as SimSpark does
        while not self._stop:
            remaining = self._next_cycle_at - time.monotonic()
            if remaining <= 0:
                break
            self._poll(remaining)

    def _end_cycle(self, agents: list[AgentSession]) -> None:
        """Build the next perception of every robot that took part; the monitor's every 2nd cycle."""
        for a in agents:
            if a.robot is not None and not a.closed:
                self._guarded(a, self._build_perception, a, a.robot)
        if self.cycle % MONITOR_INTERVAL_CYCLES == 0:
            self.monitor_service.send_updates()

    # -- I/O -----------------------------------------------------------------------------------

    def _poll(self, timeout: float | None) -> None:
        timeout = self._housekeeping(timeout)
        for key, mask in self._sel.select(timeout):
            tag = key.data
            if tag == _AGENT_LISTENER:
                self._accept(AgentSession, self.agents, key.fileobj)
            elif tag == _MONITOR_LISTENER:
                self._accept(MonitorSession, self.monitors, key.fileobj)
            elif tag == _WAKEUP:
                try:
                    self._wake_r.recv(4096)
                except OSError:
                    pass
            else:
                conn: Connection = tag
                if mask & selectors.EVENT_READ and not conn.closed and not conn.read_paused:
                    try:
                        conn.read_available()
                    except ClientClosed as exc:
                        if isinstance(conn, MonitorSession):
                            # A trainer that sends a command and closes at once (rcssserver3d carries it out).
                            self._process_frames(conn, self._handle_monitor_frame)
                        self._drop(conn, str(exc))
                    except FrameTooLarge as exc:
                        self._drop(conn, f"{exc}; the stream cannot be trusted", logging.WARNING)
                    else:
                        if not conn.budget.can_read:
                            self._pause_reading(conn)
                if mask & selectors.EVENT_WRITE and not conn.closed:
                    try:
                        if not conn.flush():
                            self._update_interest(conn)
                    except ClientClosed as exc:
                        self._drop(conn, str(exc), logging.WARNING)

    # -- fairness: budgets, pauses, timeouts (server/limits.py) ------------------------------------

    def _update_interest(self, conn: Connection) -> None:
        """Register exactly the events the connection needs now: read unless paused, write while bytes wait."""
        events = (0 if conn.read_paused else selectors.EVENT_READ) | (selectors.EVENT_WRITE if conn.outbuf else 0)
        if events == conn.events or conn.closed:
            return
        if conn.events and events:
            self._sel.modify(conn.sock, events, conn)
        elif events:
            self._sel.register(conn.sock, events, conn)
        else:
            self._sel.unregister(conn.sock)
        conn.events = events

    def _pause_reading(self, conn: Connection) -> None:
        """The connection spent its budget for this window: read nothing more from it until the next one."""
        if not conn.read_paused:
            conn.read_paused = True
            self._update_interest(conn)

    def _new_budget_windows(self, now: float | None = None, only_expired: bool = False) -> None:
        """Give connections a fresh budget (each cycle; a paused one also after cycle_s of wall time).

        A connection that reads half its byte budget or more in consecutive windows rests between reads, ever
        longer; after FLOOD_DROP_WINDOWS such windows in a row it is dropped.
        """
        now = time.monotonic() if now is None else now
        for conn in [*self.agents.values(), *self.monitors.values()]:
            if conn.closed or (only_expired and now - conn.budget.window_start < self.cycle_s):
                continue
            if conn.budget.resting(now):  # a flooder: read ever less often (server/limits.py)
                self._pause_reading(conn)
                continue
            strikes = conn.budget.new_window(now)
            if strikes >= FLOOD_DROP_WINDOWS:
                self._drop(conn, f"flooding: sent {conn.budget.bytes_per_window // 2}+ bytes (its budget: "
                                 f"{conn.budget.bytes_per_window}) in {strikes} of its cycles in a row",
                           logging.WARNING)
                continue
            if strikes == 1 and conn.read_paused:
                self.log_limit.log(log, logging.WARNING, "throttled",
                                   "%s: over its input budget (%d bytes, %.1f ms per cycle); reading paused until "
                                   "the next cycle", conn.label(), conn.budget.bytes_per_window,
                                   1000 * conn.budget.parse_s_per_window)
            if conn.read_paused:
                conn.read_paused = False
                self._update_interest(conn)

    def _housekeeping(self, timeout: float | None) -> float | None:
        """Before each select: expired budget windows, the accept pause, timeouts; returns the capped timeout."""
        now = time.monotonic()
        deadlines: list[float] = []
        paused = [c.budget.window_start + self.cycle_s for c in [*self.agents.values(), *self.monitors.values()]
                  if c.read_paused and not c.closed]
        if paused:
            if min(paused) <= now:
                self._new_budget_windows(now, only_expired=True)
            deadlines.append(max(now, min(paused)))
        if self._accept_paused_until is not None:
            if now >= self._accept_paused_until:
                self._resume_accepting()
            else:
                deadlines.append(self._accept_paused_until)
        if self._has_timeouts():
            if now >= self._next_timeout_check:
                self._next_timeout_check = now + TIMEOUT_CHECK_INTERVAL_S
                self._drop_timed_out(now)
            deadlines.append(self._next_timeout_check)
        if deadlines:
            wait = max(0.0, min(deadlines) - now)
            timeout = wait if timeout is None else min(timeout, wait)
        return timeout

    def _has_timeouts(self) -> bool:
        s = self.settings
        if s.handshake_timeout_s > 0 and any(not a.handshaken for a in self.agents.values()):
            return True
        return s.partial_frame_timeout_s > 0 and any(
            c.partial_since is not None for c in [*self.agents.values(), *self.monitors.values()])

    def _drop_timed_out(self, now: float) -> None:
        """Drop connections that never finished the handshake or a frame (never a handshaken agent)."""
        s = self.settings
        for conn in [*self.agents.values(), *self.monitors.values()]:
            if conn.closed or (isinstance(conn, AgentSession) and conn.handshaken):
                continue
            if (isinstance(conn, AgentSession) and s.handshake_timeout_s > 0
                    and now - conn.connected_at > s.handshake_timeout_s):
                self._drop(conn, f"no valid (scene ...) within {s.handshake_timeout_s:g} s of connecting "
                                 "(--handshake-timeout)", logging.WARNING)
            elif (conn.partial_since is not None and s.partial_frame_timeout_s > 0
                  and now - conn.partial_since > s.partial_frame_timeout_s):
                self._drop(conn, f"a frame left unfinished for {s.partial_frame_timeout_s:g} s "
                                 "(--partial-frame-timeout)", logging.WARNING)

    def _pause_accepting(self, exc: OSError) -> None:
        """Out of descriptors or memory: stop accepting for ACCEPT_BACKOFF_S instead of spinning on it."""
        self.log_limit.log(log, logging.WARNING, "accept",
                           "accept failed: %s; not accepting for %.1f s", exc, ACCEPT_BACKOFF_S)
        self._accept_paused_until = time.monotonic() + ACCEPT_BACKOFF_S
        for sock in self._listeners.values():
            try:
                self._sel.unregister(sock)
            except (KeyError, ValueError):
                pass

    def _resume_accepting(self) -> None:
        self._accept_paused_until = None
        for tag, sock in self._listeners.items():
            try:
                self._sel.register(sock, selectors.EVENT_READ, tag)
            except (KeyError, ValueError):
                pass

    def _accept(self, cls: type[Connection], table: dict[int, Any], listener: Any) -> None:
        while True:
            try:
                sock, addr = listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                if exc.errno in _RESOURCE_ERRNOS:
                    self._pause_accepting(exc)
                else:  # e.g. ECONNABORTED: that one client is gone, the next may be fine
                    self.log_limit.log(log, logging.WARNING, "accept", "accept failed: %s", exc)
                return
            sock.setblocking(False)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            # A fixed kernel send buffer (instead of autotuning up to megabytes) keeps the
            # per-client limit on unsent data meaningful: a non-reading client is noticed soon.
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, KERNEL_SEND_BUFFER_BYTES)
            budget = (InputBudget(MONITOR_CYCLE_BYTE_BUDGET, MONITOR_CYCLE_PARSE_BUDGET_S)
                      if cls is MonitorSession else InputBudget())
            conn = cls(self._next_conn_id, sock, addr, self.settings.max_frame_bytes,
                       self.settings.max_send_buffer_bytes, budget)
            self._next_conn_id += 1
            table[conn.id] = conn
            self._update_interest(conn)
            self.log_limit.log(log, logging.INFO, "connected", "%s connected", conn.label())
            if isinstance(conn, MonitorSession):
                self.monitor_service.connected(conn)  # SimSpark sends a new monitor a full state at once

    def _send(self, conn: Connection, frame: bytes) -> None:
        """Queue an encoded frame for any client (a failing client is dropped with a log line)."""
        try:
            if conn.send_frame(frame):
                self._update_interest(conn)
        except ClientClosed as exc:
            self._drop(conn, str(exc), logging.WARNING)

    def _drop(self, conn: Connection, reason: str, level: int = logging.INFO) -> None:
        """Disconnect a client; an agent's robot and uniform go with it."""
        if conn.closed:
            return
        self.log_limit.log(log, level, "disconnected", "%s disconnected: %s", conn.label(), reason)
        if isinstance(conn, AgentSession) and conn.timing.steps:
            # In real time a late answer shows here (its commands act a cycle later), not as a missed perception.
            t = conn.timing
            log.info("%s: %d of its robot's %d physics steps ran on old commands (no new message since the "
                     "step before)", conn.label(), t.stale_steps, t.steps)
        if conn.events:
            try:
                self._sel.unregister(conn.sock)
            except (KeyError, ValueError):
                pass
            conn.events = 0
        conn.close()
        if isinstance(conn, AgentSession):
            self.agents.pop(conn.id, None)
            self.health.forget(conn.id)
            robot = conn.robot
            if robot is not None:
                self.senses.robot_removed(conn)
                self.monitor_service.robot_removed(conn.id)
                robot.world.remove_robot(robot.robot_id)
                if robot.world is not self._shared_world:
                    robot.world.close()
            if conn.uniform is not None:
                self.game.release(conn.uniform.side, conn.uniform.unum)
        elif isinstance(conn, MonitorSession):
            self.monitors.pop(conn.id, None)
            self.monitor_service.disconnected(conn)

    # -- agent messages ------------------------------------------------------------------------

    def _process_all_agent_frames(self) -> None:
        for a in list(self.agents.values()):
            self._process_frames(a, self._handle_agent_frame)
        for m in list(self.monitors.values()):
            self._process_frames(m, self._handle_monitor_frame)

    def _process_frames(self, conn: Connection, handle: Callable[[Any, bytes], None]) -> None:
        """Handle queued frames while the connection's handling-time budget lasts (the first one always)."""
        budget = conn.budget
        first = True
        while conn.inbox and not conn.closed and (first or budget.can_parse):
            first = False
            frame = conn.inbox.popleft()
            t0 = time.thread_time()  # CPU time: a loaded machine does not make a client look expensive
            self._guarded(conn, handle, conn, frame)
            budget.spend_time(time.thread_time() - t0)
        if conn.inbox and not conn.closed:
            self._pause_reading(conn)  # the rest waits for the next window

    def _guarded(self, conn: Connection, fn: Callable[..., None], *args: Any) -> None:
        """Run per-client work; an unexpected error drops that client, never the server."""
        try:
            fn(*args)
        except Exception:
            # The traceback is rate-limited too: a client that trips the same bug in a loop cannot flood the log.
            self.log_limit.log(log, logging.ERROR, "internal-error", "%s: internal error while serving it",
                               conn.label(), exc_info=True)
            self._drop(conn, "internal server error (see the traceback above)", logging.ERROR)

    def _handle_agent_frame(self, a: AgentSession, frame: bytes) -> None:
        try:
            text = frame.decode("ascii")
        except UnicodeDecodeError:
            a.report(Problem("non-ascii", "message has non-ASCII bytes; they were replaced"))
            text = frame.decode("ascii", errors="replace")
        robot = a.robot
        if robot is not None:
            a.timing.fresh = True
        msg = parse_agent_message(text, robot.hinge_effectors if robot is not None else None,
                                  max_tokens=AGENT_MAX_TOKENS)
        for problem in msg.problems:
            a.report(problem)
        velocities = [(action.effector, action.velocity_rps) for action in msg.actions
                      if isinstance(action, JointVelocity)]
        if velocities:
            if robot is None:
                a.report(Problem("no-robot", f"({velocities[0][0]} ...) before the robot exists (send scene first)"))
            else:
                robot.world.set_joint_velocities(robot.robot_id, velocities)
        for action in msg.actions:
            if isinstance(action, JointVelocity):
                continue  # applied above, all in one call
            elif isinstance(action, SynRequest):
                a.sync.synced_once = True
                a.sync.awaiting_syn_since = None
            elif isinstance(action, SceneRequest):
                if a.scene_seen:
                    a.report(Problem("second-scene", "second (scene ...) ignored: this agent already has a robot"))
                else:
                    a.scene_seen = True
                    a.queued["scene"] = action
            elif isinstance(action, InitRequest):
                if not a.scene_seen:
                    a.report(Problem("init-early", "(init ...) before (scene ...) ignored"))
                elif a.uniform is not None:
                    a.report(Problem("init-again", f"(init ...) ignored: already {a.uniform.team_name} "
                                                   f"#{a.uniform.unum}"))
                else:
                    a.queued["init"] = action
            elif isinstance(action, BeamRequest):
                if not a.scene_seen:
                    a.report(Problem("beam-early", "(beam ...) before (scene ...) ignored"))
                else:
                    a.queued["beam"] = action
            elif isinstance(action, SayRequest):
                # SimSpark broadcasts a say at parse time, to the robots of the speaker's world.
                world_agents = self._world_agents(robot.world) if robot is not None else []
                dropped = self.senses.say(a, action.message, self.game.game_time_s, world_agents)
                if dropped is not None:
                    a.report(Problem("say", f"(say {action.message}) dropped: {dropped}"))
            elif isinstance(action, PassRequest):
                a.report(Problem("pass", "(pass) ignored: pass mode is not implemented"))
        if self.settings.sync and not a.sync.synced_once and a.scene_seen:
            a.sync.unanswered += 1

    def _run_queued(self, a: AgentSession) -> None:
        """Carry out scene, init and beam (in that order) just before the physics step."""
        queued, a.queued = a.queued, {}
        scene = queued.get("scene")
        if isinstance(scene, SceneRequest):
            self._create_robot(a, scene.robot_type)
        robot = a.robot
        if robot is None:
            return
        init = queued.get("init")
        if isinstance(init, InitRequest):
            try:
                uniform = self.game.request_uniform(init.team_name, init.unum, robot.robot_type)
            except InitRejected as exc:
                a.report(Problem("init-rejected", f"init rejected: {exc}; the agent stays without a team"))
            else:
                a.uniform = uniform
                a.perception.announce_uniform = True
                robot.world.teleport(robot.robot_id, uniform.torso_pos_m, uniform.model_yaw_deg)
                self.senses.uniform_granted(a)
                log.info("%s initialised as %s #%d on the %s side", a.label(), uniform.team_name, uniform.unum,
                         uniform.side)
        beam = queued.get("beam")
        if isinstance(beam, BeamRequest):
            if a.uniform is None:
                a.report(Problem("beam-no-team", "(beam ...) ignored: no successful (init ...) yet"))
            else:
                try:
                    pos, yaw = self.game.beam_target(a.uniform.side, beam.x_m, beam.y_m, beam.rot_deg)
                except BeamRejected as exc:
                    a.report(Problem("beam-rejected", str(exc)))
                else:
                    robot.world.teleport(robot.robot_id, pos, yaw)

    def _create_robot(self, a: AgentSession, robot_type: int) -> None:
        model = nao_model(robot_type)
        # One shared world, or a fresh one per agent (--world per-agent).
        world = self._shared_world if self.settings.world_mode == "shared" else self._new_world()
        pos = self._staging_position(a, model.sole_z_m)
        robot_id = world.add_robot(robot_type, torso_pos_m=pos, model_yaw_deg=0.0)
        fmt = self._formatters.get(robot_type)
        if fmt is None:
            fmt = self._formatters[robot_type] = PerceptionFormatter(model, self.settings.decimals)
        a.robot = Robot(world, robot_id, robot_type, model, fmt)
        self.senses.robot_created(a)
        log.info("%s: robot type %d created", a.label(), robot_type)

    @staticmethod
    def _staging_position(a: AgentSession, sole_z_m: float) -> tuple[float, float, float]:
        """Where a robot stands before init: a spot of its own beyond the -y touch line."""
        slot = a.id - 1
        return (-14.0 + float(slot % 29), -12.0 - float((slot // 29) % 10), -sole_z_m + 0.002)

    # -- perceptions ---------------------------------------------------------------------------

    def _build_perception(self, a: AgentSession, robot: Robot) -> None:
        """The agent's next perception (time, GS, GT, hear, See on vision cycles, body), kept for sending."""
        world = robot.world
        sense = world.sense(robot.robot_id)
        tail = self.game.gs_tail()
        p = a.perception
        p.frame_announces_uniform = p.announce_uniform
        now_s = world.time_s if self.settings.world_mode == "per-agent" else self.time_s  # own clock per world
        uniform = a.uniform if p.announce_uniform else None
        parts = [format_time(now_s, self.settings.decimals),
                 format_gs(tail, uniform.unum, uniform.side) if uniform is not None else format_gs(tail)]
        if self.settings.ground_truth:
            parts.append(self._ground_truth_text(robot))
        hear = self.senses.hear_text(a)
        if hear:
            parts.append(hear)
        # See in every 3rd perception, the robot's first (the reply to scene) included, as in SimSpark.
        vision = (self.senses.see_text(a, self._world_agents(world), self.cycle)
                  if p.perceptor_cycle % VISION_INTERVAL_CYCLES == 0 else "")
        p.perceptor_cycle += 1
        parts.append(robot.formatter.body(sense.gyro_dps, sense.acc_mps2, sense.joint_deg, sense.frp, vision))
        # Every client text in it passed the text rule; "replace" keeps a slip from dropping the agent.
        p.frame = encode_frame("".join(parts).encode("ascii", errors="replace"))

    @staticmethod
    def _ground_truth_text(robot: Robot) -> str:
        """The gaitforge ``(GT ...)`` perceptor, field frame (protocol.md)."""
        w, rid = robot.world, robot.robot_id
        pos, quat = w.torso_pose(rid)
        vel = w.torso_velocity(rid)
        lin = vel[0] if len(vel) == 2 else vel  # (linear, angular) or just linear
        return format_ground_truth(GroundTruth(
            pos, quat, lin, w.center_of_mass(rid), w.body_pose(rid, "lfoot")[0], w.body_pose(rid, "rfoot")[0]))

    # -- worlds --------------------------------------------------------------------------------

    def _world_agents(self, world: Any) -> list[AgentSession]:
        """The agents whose robot lives in ``world``."""
        return [o for o in self.agents.values() if o.robot is not None and o.robot.world is world and not o.closed]

    def _check_health(self, world: Any) -> None:
        """After a step: repair NaN or escaped robots and balls instead of running on (server/world_health.py)."""
        agents = self._world_agents(world)
        report = self.health.inspect(world, {a.id: a.robot.robot_id for a in agents if a.robot is not None},
                                     self.cycle)
        if report.healthy:
            return
        if report.broken:
            self._rebuild_world(world, agents, "; ".join(report.broken[:3]))
            return
        by_id = {a.id: a for a in agents}
        for key, reason in report.escaped.items():
            a = by_id[key]
            robot = a.robot
            assert robot is not None  # _world_agents has robots only
            pos, yaw = self.health.safe_pose(a.id, a.uniform.side if a.uniform is not None else None)
            reset = getattr(world, "reset_robot", None)
            if reset is not None:
                reset(robot.robot_id, pos, yaw, {})
            else:
                world.teleport(robot.robot_id, pos, yaw)
            self.health.robot_reset(a.id, self.cycle)
            self.log_limit.log(log, logging.WARNING, "health", "world health: %s: %s; robot reset at (%.2f, %.2f)",
                               a.label(), reason, pos[0], pos[1])
        if report.ball is not None:
            world.set_ball(fld.BALL_START_POS_M, (0.0, 0.0, 0.0))
            self.log_limit.log(log, logging.WARNING, "health", "world health: %s; ball put back on the centre spot",
                               report.ball)

    def _rebuild_world(self, old: Any, agents: list[AgentSession], reason: str) -> None:
        """Replace a poisoned world by a fresh one holding the same robots at their last healthy spots."""
        new = self._new_world()
        for attr in ("time_s", "cycle"):  # the world's own clock goes on (per-agent mode reports it)
            if hasattr(old, attr):
                setattr(new, attr, getattr(old, attr))
        for a in agents:
            robot = a.robot
            assert robot is not None  # _world_agents has robots only
            self.senses.robot_removed(a)  # keyed by the old world
            pos, yaw = self.health.safe_pose(a.id, a.uniform.side if a.uniform is not None else None)
            robot.robot_id = new.add_robot(robot.robot_type, torso_pos_m=pos, model_yaw_deg=yaw)
            robot.world = new
            self.senses.robot_created(a)
            if a.uniform is not None:
                self.senses.uniform_granted(a)
            self.health.robot_reset(a.id, self.cycle)
        if old is self._shared_world:
            self._shared_world = new
        old.close()
        self.log_limit.log(log, logging.ERROR, "health", "world health: %s; the world was rebuilt with its %d "
                           "robot(s) at their last healthy spots", reason, len(agents))

    def _new_world(self) -> Any:
        seed = self.settings.seed + self._worlds_created
        self._worlds_created += 1
        assert self._world_factory is not None
        return self._world_factory(seed)

    # -- monitor messages ----------------------------------------------------------------------

    def _handle_monitor_frame(self, m: MonitorSession, frame: bytes) -> None:
        """Trainer commands, each applied at once (server/monitor_port.py)."""
        exprs, error = parse_sexp_tolerant(frame.decode("ascii", errors="replace"), max_tokens=MONITOR_MAX_TOKENS)
        if error is not None:
            m.report(Problem("malformed", f"malformed S-expression ({error})"))
        if len(exprs) > MONITOR_MAX_COMMANDS:
            m.report(Problem("too-many", f"{len(exprs)} commands in one message: only the first "
                                         f"{MONITOR_MAX_COMMANDS} are carried out"))
            exprs = exprs[:MONITOR_MAX_COMMANDS]
        for expr in exprs:
            self.monitor_service.handle_command(m, expr)
