"""SimSpark's say / hear rules (reference section 3.9) as one small class.

- A ``say`` is broadcast at parse time from the speaker's torso position.
- Messages are at most 20 characters from 0x21..0x7E except ``(`` and ``)``;
  a longer message is dropped silently in SimSpark, an illegal one with an error.
  ``say`` returns why it was dropped so the caller can log it.
- Listeners within 50 m hear it; the speaker itself gets ``self``.
- Capacity per listener, separately for its own team and for the opponents:
  start 2, maximum 2, +1 per perception cycle, accepting a message costs 2. So
  at most one message per team every 2 cycles; the first to arrive wins.
- Direction: ``atan2`` of (speaker - listener), degrees, in the listener's team
  frame (flipped for the right team); not relative to head or body yaw.
- Wire form: ``(hear TEAM TIME self MSG)`` or ``(hear TEAM TIME DIR MSG)`` with
  TEAM the speaker's team name and TIME the game time.

gaitforge departures: a speaker without a team is not broadcast (SimSpark would
label it with an empty team name); a team-less listener hears everybody as an
opponent.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from nao.spatial import to_team_frame
from simwire.sexp import fmt_fixed
from simwire.text import atom_error

MAX_SAY_CHARS = 20
HEARING_RANGE_M = 50.0
HEAR_CAPACITY_MAX = 2
HEAR_MESSAGE_COST = 2


def say_message_error(message: str) -> str | None:
    """Why ``message`` may not be said (``None`` if it may): empty, too long or an illegal character."""
    return atom_error(message, "say message", MAX_SAY_CHARS)


@dataclass(frozen=True)
class HeardMessage:
    """One ``hear`` entry for one listener."""

    team_name: str
    game_time_s: float
    #: Direction in degrees in the listener's team frame; ``None`` for its own message ("self").
    direction_deg: float | None
    message: str

    def sexp(self, decimals: int = 2) -> str:
        where = "self" if self.direction_deg is None else fmt_fixed(self.direction_deg, decimals)
        return f"(hear {self.team_name} {fmt_fixed(self.game_time_s, decimals)} {where} {self.message})"


@dataclass
class _Listener:
    team_side: str  # "left" | "right" | "none"
    mate_capacity: int = HEAR_CAPACITY_MAX
    opp_capacity: int = HEAR_CAPACITY_MAX
    self_msg: HeardMessage | None = None
    mate_msg: HeardMessage | None = None
    opp_msg: HeardMessage | None = None


class HearingHub:
    """Say/hear bookkeeping for the robots of one world (one hub per isolated world).

    Call :meth:`say` when a ``say`` effector is parsed and :meth:`collect` once
    per listener when its perception is built (that also refills its capacity).
    """

    def __init__(self) -> None:
        self._listeners: dict[int, _Listener] = {}

    def add_listener(self, robot_id: int, team_side: str = "none") -> None:
        self._listeners[robot_id] = _Listener(team_side)

    def set_team(self, robot_id: int, team_side: str) -> None:
        """Record the listener's side once ``init`` gave it one."""
        self._listeners[robot_id].team_side = team_side

    def remove_listener(self, robot_id: int) -> None:
        self._listeners.pop(robot_id, None)

    @property
    def empty(self) -> bool:
        return not self._listeners

    def say(
        self,
        speaker_id: int,
        speaker_side: str,
        speaker_team_name: str | None,
        speaker_pos_m: Sequence[float],
        message: str,
        game_time_s: float,
        listener_pos_m: dict[int, Sequence[float]],
    ) -> str | None:
        """Broadcast ``message``; return ``None`` if broadcast, else why it was dropped.

        ``listener_pos_m`` maps robot id -> torso world position (m) for every
        listener that exists in the speaker's world.
        """
        error = say_message_error(message)
        if error is not None:
            return error
        if speaker_team_name is None or speaker_side not in ("left", "right"):
            return "speaker has no team (send init first)"
        sx, sy = float(speaker_pos_m[0]), float(speaker_pos_m[1])
        for rid, listener in self._listeners.items():
            if rid == speaker_id:
                listener.self_msg = HeardMessage(speaker_team_name, game_time_s, None, message)
                continue
            pos = listener_pos_m.get(rid)
            if pos is None:
                continue
            dx, dy = sx - float(pos[0]), sy - float(pos[1])
            if math.hypot(dx, dy, float(speaker_pos_m[2]) - float(pos[2])) > HEARING_RANGE_M:
                continue
            rel = to_team_frame((dx, dy, 0.0), listener.team_side)
            heard = HeardMessage(speaker_team_name, game_time_s, math.degrees(math.atan2(rel[1], rel[0])), message)
            if listener.team_side == speaker_side:
                if listener.mate_capacity >= HEAR_MESSAGE_COST:
                    listener.mate_capacity -= HEAR_MESSAGE_COST
                    listener.mate_msg = heard
            elif listener.opp_capacity >= HEAR_MESSAGE_COST:
                listener.opp_capacity -= HEAR_MESSAGE_COST
                listener.opp_msg = heard
        return None

    def collect(self, robot_id: int) -> list[HeardMessage]:
        """The messages for this perception (self, teammate, opponent; 0-3), then refill capacity."""
        listener = self._listeners.get(robot_id)
        if listener is None:
            return []
        out = [m for m in (listener.self_msg, listener.mate_msg, listener.opp_msg) if m is not None]
        listener.self_msg = listener.mate_msg = listener.opp_msg = None
        listener.mate_capacity = min(HEAR_CAPACITY_MAX, listener.mate_capacity + 1)
        listener.opp_capacity = min(HEAR_CAPACITY_MAX, listener.opp_capacity + 1)
        return out
