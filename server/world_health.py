"""The world health check: after each step, find NaN and escaped robots or balls, and say what to repair.

Input validation (:mod:`server.bounds`) keeps absurd numbers out, so this is the second line: if
the physics still blows up (a solver explosion, a bug, a value that slipped through), the server
must not run on a poisoned world. pybullet never recovers by itself: once a body's position is
NaN its broadphase is broken, every robot of that world falls through the floor, and neither
moving the ball back nor rebuilding the robot helps (issue 14). So:

- anything non-finite (ball or any robot's torso) means the **world** is rebuilt: a fresh World,
  every robot re-created at its last healthy spot, the clock kept;
- a finite robot that escaped (below ``MIN_Z_M``, beyond ``MAX_XY_M``, faster than
  ``MAX_SPEED_MPS``) is **reset** at its last healthy spot; if the same robot escapes again within
  ``REPEAT_CYCLES`` cycles, the world is rebuilt instead;
- a finite ball that escaped goes back to the centre spot, stopped.

The check reads only ``torso_pose``, ``torso_velocity`` and ``ball_state`` (World's public
methods; a world without them is not checked), about 10 us per robot. The server
(:class:`server.app.SimServer`) carries out the repair and logs it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from nao.model import BEAM_TORSO_HEIGHT_M
from server.game_state import TEAM_YAW_OFFSET_DEG

#: Beyond the 120 m x 120 m ground (PhysicsSettings.ground_half_size_m) with a margin, m.
MAX_XY_M = 70.0
#: A torso or ball this far below the floor has fallen through it, m.
MIN_Z_M = -1.0
MAX_Z_M = 50.0
#: Torso or ball speed no honest physics produces, m/s.
MAX_SPEED_MPS = 100.0
#: A robot that escapes again this many cycles after a reset makes the world count as broken.
REPEAT_CYCLES = 50


@dataclass
class HealthReport:
    """What is wrong with one world after a step."""

    #: Reasons the whole world must be rebuilt (something non-finite).
    broken: list[str] = field(default_factory=list)
    #: key -> reason, for finite robots that left the world.
    escaped: dict[Any, str] = field(default_factory=dict)
    #: Why the ball must go back to the centre, or None.
    ball: str | None = None

    @property
    def healthy(self) -> bool:
        return not self.broken and not self.escaped and self.ball is None


def _bad_vector(values: Any, what: str, check_place: bool) -> tuple[str | None, bool]:
    """``(reason, non-finite)`` for a position (``check_place``) or a velocity; ``(None, False)`` if fine."""
    x, y, z = map(float, values)  # plain floats: numpy scalars compare several times slower
    # The every-cycle case first: a comparison with nan is False, so nan and inf take the long way.
    if check_place:
        if -MAX_XY_M <= x <= MAX_XY_M and -MAX_XY_M <= y <= MAX_XY_M and MIN_Z_M <= z <= MAX_Z_M:
            return None, False
    elif x * x + y * y + z * z <= MAX_SPEED_MPS * MAX_SPEED_MPS:
        return None, False
    v = [float(c) for c in values]
    if not all(math.isfinite(c) for c in v):
        return f"{what} is {tuple(v)}", True
    if check_place:
        if abs(v[0]) > MAX_XY_M or abs(v[1]) > MAX_XY_M or not MIN_Z_M <= v[2] <= MAX_Z_M:
            return f"{what} {tuple(round(c, 2) for c in v)} m is outside the world", False
    elif math.sqrt(sum(c * c for c in v)) > MAX_SPEED_MPS:
        return f"{what} {math.sqrt(sum(c * c for c in v)):.3g} m/s is over {MAX_SPEED_MPS:g} m/s", False
    return None, False


class WorldHealth:
    """Checks worlds and remembers every robot's last healthy spot (keyed by the caller, e.g. agent id)."""

    def __init__(self) -> None:
        #: key -> (x, y) m of the last healthy torso position.
        self._last_xy: dict[Any, tuple[float, float]] = {}
        #: key -> server cycle of its last reset.
        self._last_reset: dict[Any, int] = {}

    def inspect(self, world: Any, robots: Mapping[Any, int], cycle: int) -> HealthReport:
        """Check ``world`` whose robots are ``robots`` (key -> robot id) after the step of ``cycle``."""
        report = HealthReport()
        ball_state = getattr(world, "ball_state", None)
        if ball_state is not None:
            pos, vel = ball_state()
            for values, what, place in ((pos, "ball position", True), (vel, "ball velocity", False)):
                reason, non_finite = _bad_vector(values, what, place)
                if non_finite:
                    report.broken.append(reason)  # type: ignore[arg-type]
                elif reason is not None and report.ball is None:
                    report.ball = reason
        torso_pose = getattr(world, "torso_pose", None)
        torso_velocity = getattr(world, "torso_velocity", None)
        # server.world.World hands out the raw states of all torsos in one call (cheaper per robot).
        torso_states = getattr(world, "torso_states", None)
        if torso_pose is None:
            return report
        states = torso_states(robots.values()) if torso_states is not None else None
        for key, robot_id in robots.items():
            if states is not None:
                pos, _, vel, _ = states[robot_id]
            else:
                pos = torso_pose(robot_id)[0]
                vel = torso_velocity(robot_id)[0] if torso_velocity is not None else None
            reason, non_finite = _bad_vector(pos, "torso position", True)
            if reason is None and vel is not None:
                reason, non_finite = _bad_vector(vel, "torso velocity", False)
            if non_finite:
                report.broken.append(f"robot {key}: {reason}")
            elif reason is not None:
                last = self._last_reset.get(key)
                if last is not None and cycle - last < REPEAT_CYCLES:
                    report.broken.append(f"robot {key}: {reason} again {cycle - last} cycles after a reset")
                else:
                    report.escaped[key] = reason
            else:
                self._last_xy[key] = (float(pos[0]), float(pos[1]))
        return report

    def safe_pose(self, key: Any, side: str | None) -> tuple[tuple[float, float, float], float]:
        """Where a repaired robot goes: its last healthy x, y (else the centre line), standing height,
        facing the opponent goal. Returns ``(torso position m, model yaw deg)``."""
        x, y = self._last_xy.get(key, (0.0, -12.0))
        return (x, y, BEAM_TORSO_HEIGHT_M), TEAM_YAW_OFFSET_DEG.get(side or "", 0.0)

    def robot_reset(self, key: Any, cycle: int) -> None:
        self._last_reset[key] = cycle

    def forget(self, key: Any) -> None:
        """The robot is gone."""
        self._last_xy.pop(key, None)
        self._last_reset.pop(key, None)
