"""What one client connection may cost the server: frame size, per-cycle input budget, timeouts.

Sized from real traffic (protocol.md, "Limits and bad input"; bench/agent_flood.py):

- The largest honest agent message is a type-4 Nao's 24 hinge velocities plus ``(syn)``,
  ``(say ..)`` and ``(beam ..)``: 398 bytes and 109 tokens; scene + init are 83 bytes.
  FC Portugal's agent reads into an 8 KiB buffer. So a frame may carry at most
  :data:`MAX_FRAME_BYTES` (8 KiB, 20x the largest honest message) on both ports, and an agent
  message is read for at most :data:`AGENT_MAX_TOKENS` tokens. A trainer's ``gfReset`` with every
  joint is 398 bytes, so 8 KiB also holds resets for a whole team in one frame.
- Each connection gets an :class:`InputBudget` per server cycle (or per ``cycle_s`` of wall time
  while a sync-mode cycle waits): :data:`CYCLE_BYTE_BUDGET` bytes read and
  :data:`CYCLE_PARSE_BUDGET_S` of handling time. Once either is spent, the server stops reading
  that socket until the next window (TCP flow control then slows the sender down) and leaves
  its unhandled frames queued. An honest agent uses a twentieth of it.
- A connection that sends at least half its byte budget in consecutive windows is read ever less
  often (it rests 1, 3, 7, then 15 windows between reads), and after :data:`FLOOD_DROP_WINDOWS` such
  windows in a row it is flooding and is dropped. Handling time is measured as CPU time of the
  server thread, so a loaded machine does not make an honest agent look expensive.
- A connection that has not finished its handshake (an agent without an accepted ``scene``) is
  dropped when it has been silent for ``--handshake-timeout`` seconds since connecting, and any
  such connection (or a monitor, which has no handshake) holding an unfinished frame for
  ``--partial-frame-timeout`` seconds is dropped too. Agents with a robot are never timed out
  here (sync mode has its own ``--sync-timeout``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

#: Largest frame payload accepted on either port by default, bytes (``--max-frame-bytes``).
MAX_FRAME_BYTES = 8 * 1024
#: Tokens read from one agent message (the largest honest one has 109, a handshake in the same frame ~15 more).
AGENT_MAX_TOKENS = 160
#: Tokens read from one monitor-port message (a whole team's gfResets with every joint: ~1300).
MONITOR_MAX_TOKENS = 4096
#: Bytes one connection may hand the server per window (one maximum-size frame).
CYCLE_BYTE_BUDGET = MAX_FRAME_BYTES
#: Handling time (parse and apply, CPU time of the server thread) one connection may use per window, s.
#: An honest agent message takes about 0.2 ms; the first frame of a window is always handled.
CYCLE_PARSE_BUDGET_S = 0.0005
#: A monitor / trainer connection's budget per window: bytes, and handling time (a gfReset rebuilds a
#: robot, a few ms), and the commands carried out per message.
MONITOR_CYCLE_BYTE_BUDGET = MAX_FRAME_BYTES
MONITOR_CYCLE_PARSE_BUDGET_S = 0.02
MONITOR_MAX_COMMANDS = 128
#: Consecutive windows with at least half the byte budget read before a connection is dropped as a flood.
FLOOD_DROP_WINDOWS = 20
#: A connection that keeps sending that much is read ever less often: after its n-th such window in a
#: row it rests 2**(n-1) - 1 windows, at most this many, before it is read again.
MAX_REST_WINDOWS = 15
#: Default seconds a connection may stay without a handshake (agents) / mid-frame (all).
HANDSHAKE_TIMEOUT_S = 10.0
PARTIAL_FRAME_TIMEOUT_S = 10.0
#: Seconds the listeners pause after accept() failed for lack of resources (EMFILE and the like).
ACCEPT_BACKOFF_S = 0.1


@dataclass
class InputBudget:
    """One connection's input allowance for the current window (bytes read, handling seconds)."""

    bytes_per_window: int = CYCLE_BYTE_BUDGET
    parse_s_per_window: float = CYCLE_PARSE_BUDGET_S
    bytes_left: int = field(init=False)
    parse_s_left: float = field(init=False)
    #: Monotonic time the window began.
    window_start: float = field(init=False)
    #: Consecutive windows in which at least half the byte budget was read.
    strikes: int = field(init=False, default=0)
    #: Windows still to skip before this connection is read again.
    rest: int = field(init=False, default=0)

    def __post_init__(self) -> None:
        self.bytes_left = self.bytes_per_window
        self.parse_s_left = self.parse_s_per_window
        self.window_start = time.monotonic()

    def spend_bytes(self, n: int) -> None:
        self.bytes_left -= n

    def spend_time(self, seconds: float) -> None:
        self.parse_s_left -= seconds

    @property
    def can_read(self) -> bool:
        return self.bytes_left > 0

    @property
    def can_parse(self) -> bool:
        return self.parse_s_left > 0

    def new_window(self, now: float) -> int:
        """Start a fresh window; returns the strikes so far (heavy windows in a row).

        A window that read at least half the byte budget is heavy (a flood reads all of it, except
        when TCP's window updates leave the socket briefly short); one that read less but something
        ends the run; one that read nothing leaves it as it is (a cycle can end before the server
        looked at the socket at all, which says nothing about the client).
        """
        read = self.bytes_per_window - self.bytes_left
        if read * 2 >= self.bytes_per_window:
            self.strikes += 1
            self.rest = min(2 ** (self.strikes - 1) - 1, MAX_REST_WINDOWS)
        elif read > 0:
            self.strikes = 0
        self.bytes_left = self.bytes_per_window
        self.parse_s_left = self.parse_s_per_window
        self.window_start = now
        return self.strikes

    def resting(self, now: float) -> bool:
        """True (and one rest window used up) while the connection must stay unread."""
        if self.rest <= 0:
            return False
        self.rest -= 1
        self.window_start = now
        return True
