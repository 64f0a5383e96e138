"""Holding a straight line: the turn command that steers a walk back onto it (pure functions).

The 15 m walk test (``agent_client.walk_test``) and the gait-parameter task's robust scoring
(``gym_bridge.gait_params``) both steer with this one law, so a candidate is scored under the same
steering it meets in the test. Angles in radians, offsets in metres; the turn command is the walk
engine's (a fraction of the maximum turn step, in [-1, 1]). The law's optional rate term (with
:class:`HeadingRate`) damps it; the walk test uses it (issue 11: without it type 1's heading swung
+-10-40 deg at 0.6 Hz and the walk fell in 4 of 20).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from nao.model import CYCLE_S
from nao.spatial import normalize_rad


@dataclass(frozen=True)
class LineHoldGains:
    """The tuned gains of the hold (issue 11: with them types 0-4 walked 20/20 straight on the agent's own
    estimate). One home for walk_test's line hold, the agent's heading hold and the target walk's damping."""

    #: Turn command per radian of heading error.
    heading_gain: float = 1.0
    #: Heading target per metre of lateral offset from the line, rad/m.
    line_gain_rad_per_m: float = 0.5
    #: The largest heading target the line term asks for, rad.
    max_correction_rad: float = math.radians(20.0)
    #: Turn command per rad/s of heading rate: the damping (undamped, type 1's heading swung at 0.6 Hz).
    rate_gain_s: float = 0.15
    #: Cycles the heading rate is measured over (one gait cycle cancels the per-step yaw sway).
    rate_window_cycles: int = 10


#: The defaults every hold starts from.
LINE_HOLD = LineHoldGains()


def damped_turn(error_rad: float, heading_gain: float, heading_rate_rps: float = 0.0, rate_gain_s: float = 0.0) -> float:
    """``heading_gain * error_rad - rate_gain_s * heading_rate_rps`` (not clipped); a non-finite rate
    drops the rate term (the rate is NaN until :class:`HeadingRate`'s window has filled)."""
    turn = heading_gain * error_rad
    if rate_gain_s and math.isfinite(heading_rate_rps):
        turn -= rate_gain_s * heading_rate_rps
    return turn


def line_hold_turn(offset_m: float, heading_rad: float, line_heading_rad: float, *, heading_gain: float,
                   line_gain_rad_per_m: float, max_correction_rad: float, turn0: float = 0.0,
                   heading_rate_rps: float = 0.0, rate_gain_s: float = 0.0) -> float:
    """Turn command in [-1, 1] that steers back onto a line.

    ``offset_m``: signed lateral distance from the line (positive to the left of its direction);
    ``heading_rad``: the robot's heading; ``line_heading_rad``: the line's direction. The heading
    target is ``line_heading - clip(line_gain * offset, +-max_correction)``, and
    ``turn = turn0 + heading_gain * (target - heading) - rate_gain_s * heading_rate_rps`` (wrapped).
    The rate term (``heading_rate_rps``: the heading's rate of change, rad/s, counter-clockwise
    positive) damps the hold: the walk turns through a lag (the engine's turn-step smoothing,
    about 0.7 s), and with the heading term alone the heading swings at about 0.6 Hz.
    A non-finite pose leaves ``turn0``; a non-finite rate drops the rate term.
    """
    correction = max(-max_correction_rad, min(max_correction_rad, line_gain_rad_per_m * offset_m))
    error = normalize_rad(line_heading_rad - correction - heading_rad)
    if not math.isfinite(error):
        return max(-1.0, min(1.0, turn0))
    turn = turn0 + damped_turn(error, heading_gain, heading_rate_rps, rate_gain_s)
    return max(-1.0, min(1.0, turn))


class HeadingRate:
    """The heading's rate of change (rad/s) over the last ``window_cycles`` cycles, for the hold's rate term.

    A difference over a window, not a one-cycle derivative: a walk's heading sways with every step
    (type 1's gait cycle is 10 cycles, type 0's 6), and a window of one gait cycle cancels that sway.
    ``update`` once per cycle; NaN until the window has filled, or after a non-finite heading.
    """

    def __init__(self, window_cycles: int) -> None:
        if window_cycles < 1:
            raise ValueError(f"HeadingRate: window_cycles must be >= 1, got {window_cycles}")
        self.window_cycles = window_cycles
        self._unwrapped: deque[float] = deque(maxlen=window_cycles + 1)

    def update(self, heading_rad: float) -> float:
        """Add this cycle's heading (rad); returns the rate over the window, rad/s (NaN: not known yet)."""
        if not math.isfinite(heading_rad):
            self._unwrapped.clear()
            return math.nan
        last = self._unwrapped[-1] if self._unwrapped else heading_rad
        self._unwrapped.append(last + normalize_rad(heading_rad - last))
        if len(self._unwrapped) <= self.window_cycles:
            return math.nan
        return (self._unwrapped[-1] - self._unwrapped[0]) / (self.window_cycles * CYCLE_S)
