"""The agent's heading hold: a plain walk command walks straight, steered on the agent's own pose estimate.

The walk engine alone veers (with no steering, type 0 drifts 2-2.6 m sideways over 15 m; issue 11).
:class:`HeadingHold` turns a command into the one the engine gets, once per cycle:

- **When it steers**: the command translates (``vx`` or ``vy`` non-zero) with ``turn == 0``. A
  non-zero turn is the caller's own steering and passes unchanged (the hold never fights it); so does
  a stand command (0, 0, 0), and every cycle without a pose (the agent gives none while the robot lands
  from a beam and until vision has corrected the estimate; during a get-up the hold is not asked).
- **What it holds**: the heading the robot had when the command started, and its position when the
  first pose came: captured at the first steered cycle with a pose, from the estimate's heading less
  what the gyro turned since the command started (a walk's first steps yaw it by up to 10 deg).
  Forward or backwards (``vy == 0``) it holds the line through that position along that heading
  (heading target ``-clip(0.5 rad/m x offset, +-20 deg)``, as ``agent_client.walk_test``'s line hold);
  with a sideways part it holds the heading only (the travel direction of a mixed step is not known
  well enough to hold a line).
- **When it captures again**: after :meth:`recapture` (the agent calls it after a beam and after a
  get-up), after a command change, and after a stand or turn command; a course held stays through
  cycles without a pose.

The law is :func:`walk_engine.steering.line_hold_turn` with its heading-rate damping
(:class:`walk_engine.steering.HeadingRate`), at walk_test's gains (:class:`walk_engine.steering.LineHoldGains`); the
turn it returns is a fraction of the maximum turn step, in [-1, 1]. Poses come from the caller (the
agent feeds :class:`agent_client.localization.VisionLocalizationSource`, never ground truth).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from agent_client.position import TorsoPose
from nao.model import CYCLE_S
from nao.spatial import normalize_rad
from walk_engine import steering


@dataclass(frozen=True)
class HeldCourse:
    """What the hold keeps: heading (rad, team frame) and, for a line, the point it passes through (m)."""

    heading_rad: float
    origin_xy_m: tuple[float, float]
    #: Hold the line through ``origin_xy_m`` too (False: the heading only, a command with a sideways part).
    line: bool
    #: The command walks backwards: the line runs behind the robot.
    backwards: bool


class HeadingHold:
    """Per cycle: ``turn = hold.turn(pose, vx, vy, turn, gyro_z_dps)``; :attr:`course` is what it holds (None: nothing)."""

    def __init__(self, gains: steering.LineHoldGains = steering.LINE_HOLD) -> None:
        self.gains = gains
        self._rate = steering.HeadingRate(self.gains.rate_window_cycles)
        self.course: HeldCourse | None = None
        self._command: tuple[float, float, float] | None = None
        #: The gyro's turn (rad) since the command started while no pose was there to capture from.
        self._turned_rad = 0.0

    def recapture(self) -> None:
        """Forget the held course and the heading rate (after a beam or a get-up): the next cycle captures anew."""
        self.course = None
        self._command = None
        self._turned_rad = 0.0
        self._rate = steering.HeadingRate(self.gains.rate_window_cycles)

    def turn(self, pose: TorsoPose | None, vx: float, vy: float, turn: float, gyro_z_dps: float = 0.0) -> float:
        """The turn command to walk (``vx``, ``vy``, ``turn``) with, given this cycle's pose estimate (or None).

        ``gyro_z_dps``: this cycle's gyro z (deg/s, counter-clockwise positive). Summed while the command
        steers but no pose has come yet, so that the course captured at the first pose is the heading the
        robot had when the command started (the first steps of a walk yaw it by up to 10 deg, type 1).
        """
        heading_rad = math.radians(pose.heading_deg) if pose is not None else math.nan
        rate_rps = self._rate.update(heading_rad)
        if (vx, vy, turn) != self._command:
            self.course = None
            self._command = (vx, vy, turn)
            self._turned_rad = 0.0
        if turn != 0.0 or (vx == 0.0 and vy == 0.0):
            self.course = None
            self._turned_rad = 0.0
            return turn
        if pose is None or not math.isfinite(heading_rad):
            if self.course is None and math.isfinite(gyro_z_dps):
                self._turned_rad += math.radians(gyro_z_dps) * CYCLE_S
            return turn
        if self.course is None:
            self.course = HeldCourse(normalize_rad(heading_rad - self._turned_rad),
                                     (float(pose.pos_m[0]), float(pose.pos_m[1])), line=vy == 0.0,
                                     backwards=vx < 0.0)
            self._turned_rad = 0.0
        course = self.course
        g = self.gains
        if not course.line:
            return steering.line_hold_turn(0.0, heading_rad, course.heading_rad, heading_gain=g.heading_gain,
                                           line_gain_rad_per_m=0.0, max_correction_rad=0.0,
                                           heading_rate_rps=rate_rps, rate_gain_s=g.rate_gain_s)
        # Walking backwards the robot travels along heading + pi: steer that direction onto the line.
        flip = math.pi if course.backwards else 0.0
        line_rad = course.heading_rad + flip
        dx, dy = float(pose.pos_m[0]) - course.origin_xy_m[0], float(pose.pos_m[1]) - course.origin_xy_m[1]
        offset_m = -math.sin(line_rad) * dx + math.cos(line_rad) * dy  # positive: left of the travel direction
        return steering.line_hold_turn(offset_m, heading_rad + flip, line_rad, heading_gain=g.heading_gain,
                                       line_gain_rad_per_m=g.line_gain_rad_per_m,
                                       max_correction_rad=g.max_correction_rad, heading_rate_rps=rate_rps,
                                       rate_gain_s=g.rate_gain_s)
