"""Holding a straight line: the turn command that steers a walk back onto it (pure function).

The 15 m walk test (``agent_client.walk_test``) and the gait-parameter task's robust scoring
(``gym_bridge.gait_params``) both steer with this one law, so a candidate is scored under the same
steering it meets in the test. Angles in radians, offsets in metres; the turn command is the walk
engine's (a fraction of the maximum turn step, in [-1, 1]).
"""

from __future__ import annotations

import math

from nao.spatial import normalize_rad


def line_hold_turn(offset_m: float, heading_rad: float, line_heading_rad: float, *, heading_gain: float,
                   line_gain_rad_per_m: float, max_correction_rad: float, turn0: float = 0.0) -> float:
    """Turn command in [-1, 1] that steers back onto a line.

    ``offset_m``: signed lateral distance from the line (positive to the left of its direction);
    ``heading_rad``: the robot's heading; ``line_heading_rad``: the line's direction. The heading
    target is ``line_heading - clip(line_gain * offset, +-max_correction)``, and
    ``turn = turn0 + heading_gain * (target - heading)`` (wrapped). A non-finite pose leaves ``turn0``.
    """
    correction = max(-max_correction_rad, min(max_correction_rad, line_gain_rad_per_m * offset_m))
    error = normalize_rad(line_heading_rad - correction - heading_rad)
    turn = turn0 + heading_gain * error if math.isfinite(error) else turn0
    return max(-1.0, min(1.0, turn))
