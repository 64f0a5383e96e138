"""The soccer field as data: dimensions, vision landmarks, field lines and border walls.

Values are SimSpark's (rcssserver3d 0.7.3 ``naosoccersim.rb``, ``soccer.rsg``,
``goal.rsg``). Frame: the field frame, origin at the centre spot, z up, x along
the length toward the goal the left team attacks (right goal at x = +15), y
across (left touch line at y = +10). Everything here is in metres.

Used by vision (landmarks and lines), the monitor scene (goals, lines, border walls),
the game state, the referee, the trainer commands and the viewer. Pure data; numpy-free.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

Vec3 = tuple[float, float, float]

FIELD_LENGTH_M = 30.0
FIELD_WIDTH_M = 20.0
#: SimSpark's "FieldHeight" (only reported to monitors).
FIELD_HEIGHT_M = 40.0
GOAL_WIDTH_M = 2.1
GOAL_DEPTH_M = 0.6
GOAL_HEIGHT_M = 0.8
#: Depth of the penalty area (from the goal line into the field).
PENALTY_LENGTH_M = 1.8
#: Full width of the penalty area (SimSpark's PenaltyWidth 3.9 + GoalWidth).
PENALTY_WIDTH_M = 3.9 + GOAL_WIDTH_M
#: Centre circle radius = SimSpark's FreeKickDistance.
CENTER_CIRCLE_RADIUS_M = 2.0
FREE_KICK_DISTANCE_M = CENTER_CIRCLE_RADIUS_M
#: How far ``agent`` without unum/team pushes selected players (FreeKickMoveDist).
FREE_KICK_MOVE_DIST_M = 2.5
BORDER_SIZE_M = 0.0
#: Number of straight chords that approximate the centre circle.
CENTER_CIRCLE_SEGMENTS = 10

BALL_RADIUS_M = 0.042
BALL_MASS_KG = 0.026
BALL_START_POS_M: Vec3 = (0.0, 0.0, BALL_RADIUS_M)

HALF_LENGTH_M = FIELD_LENGTH_M / 2.0
HALF_WIDTH_M = FIELD_WIDTH_M / 2.0
#: x of the penalty-area front line on the right side (13.2).
PENALTY_X_M = HALF_LENGTH_M - PENALTY_LENGTH_M
PENALTY_HALF_WIDTH_M = PENALTY_WIDTH_M / 2.0

#: Bar thickness of the goal frame (goal.rsg $BarDiameter).
GOAL_BAR_DIAMETER_M = 0.04


@dataclass(frozen=True)
class Landmark:
    """A point that vision reports by name (SimSpark ObjectState id)."""

    name: str
    pos_m: Vec3


@dataclass(frozen=True)
class FieldLine:
    """A straight field line segment on the ground (z = 0), reported as ``L``."""

    begin_m: Vec3
    end_m: Vec3


@dataclass(frozen=True)
class BoxSolid:
    """An axis-aligned static box: centre and full edge lengths, metres."""

    name: str
    center_m: Vec3
    size_m: Vec3


_GH = GOAL_HEIGHT_M
_GW2 = GOAL_WIDTH_M / 2.0

#: Goal-post markers at crossbar height, in SimSpark's scene order.
GOAL_POSTS: tuple[Landmark, ...] = (
    Landmark("G1L", (-HALF_LENGTH_M, _GW2, _GH)),
    Landmark("G2L", (-HALF_LENGTH_M, -_GW2, _GH)),
    Landmark("G2R", (HALF_LENGTH_M, -_GW2, _GH)),
    Landmark("G1R", (HALF_LENGTH_M, _GW2, _GH)),
)

#: Corner flags (invisible markers at z = 0), in SimSpark's scene order.
FLAGS: tuple[Landmark, ...] = (
    Landmark("F1L", (-HALF_LENGTH_M, HALF_WIDTH_M, 0.0)),
    Landmark("F2L", (-HALF_LENGTH_M, -HALF_WIDTH_M, 0.0)),
    Landmark("F1R", (HALF_LENGTH_M, HALF_WIDTH_M, 0.0)),
    Landmark("F2R", (HALF_LENGTH_M, -HALF_WIDTH_M, 0.0)),
)

#: Every fixed landmark in the order SimSpark's vision lists them (the ball ``B`` follows).
STATIC_LANDMARKS: tuple[Landmark, ...] = GOAL_POSTS + FLAGS

BALL_PERCEPT_NAME = "B"


def _center_circle_chords(radius_m: float, segments: int) -> tuple[FieldLine, ...]:
    """``segments`` chords of the centre circle, vertices at angles k * 360/segments deg from +x."""
    pts = [
        (radius_m * math.cos(2 * math.pi * k / segments), radius_m * math.sin(2 * math.pi * k / segments), 0.0)
        for k in range(segments)
    ]
    return tuple(FieldLine(pts[k], pts[(k + 1) % segments]) for k in range(segments))


def _line(x0: float, y0: float, x1: float, y1: float) -> FieldLine:
    return FieldLine((x0, y0, 0.0), (x1, y1, 0.0))


_L, _W, _PX, _PW = HALF_LENGTH_M, HALF_WIDTH_M, PENALTY_X_M, PENALTY_HALF_WIDTH_M

#: The 21 field lines in soccer.rsg order: halfway line, goal lines (right, left),
#: touch lines (+y, -y), right penalty area (front, +y side, -y side), the same on
#: the left, then the centre circle as 10 chords.
FIELD_LINES: tuple[FieldLine, ...] = (
    _line(0.0, -_W, 0.0, _W),
    _line(_L, -_W, _L, _W),
    _line(-_L, -_W, -_L, _W),
    _line(_L, _W, -_L, _W),
    _line(_L, -_W, -_L, -_W),
    _line(_PX, _PW, _PX, -_PW),
    _line(_PX, _PW, _L, _PW),
    _line(_PX, -_PW, _L, -_PW),
    _line(-_PX, _PW, -_PX, -_PW),
    _line(-_PX, _PW, -_L, _PW),
    _line(-_PX, -_PW, -_L, -_PW),
) + _center_circle_chords(CENTER_CIRCLE_RADIUS_M, CENTER_CIRCLE_SEGMENTS)


#: soccer.rsg border geometry: walls 1 m thick, a third of the length / three quarters of the width out.
_BORDER_LENGTH_M = FIELD_LENGTH_M * 0.333
_BORDER_WIDTH_M = FIELD_WIDTH_M * 0.75
_SIDE_EXT_M = 1.0
_SIDE_LENGTH_M = _SIDE_EXT_M + FIELD_LENGTH_M + 2 * _BORDER_LENGTH_M
_SIDE_WIDTH_M = _SIDE_EXT_M + FIELD_WIDTH_M + 2 * _BORDER_WIDTH_M

#: The four border walls (centred at z = 0): x = -+24.99 and y = +-25.
BORDER_WALLS: tuple[BoxSolid, ...] = (
    BoxSolid("wall_neg_x", (-(HALF_LENGTH_M + _BORDER_LENGTH_M), 0.0, 0.0), (_SIDE_EXT_M, _SIDE_WIDTH_M, _SIDE_EXT_M)),
    BoxSolid("wall_pos_x", (HALF_LENGTH_M + _BORDER_LENGTH_M, 0.0, 0.0), (_SIDE_EXT_M, _SIDE_WIDTH_M, _SIDE_EXT_M)),
    BoxSolid("wall_pos_y", (0.0, HALF_WIDTH_M + _BORDER_WIDTH_M, 0.0), (_SIDE_LENGTH_M, _SIDE_EXT_M, _SIDE_EXT_M)),
    BoxSolid("wall_neg_y", (0.0, -(HALF_WIDTH_M + _BORDER_WIDTH_M), 0.0), (_SIDE_LENGTH_M, _SIDE_EXT_M, _SIDE_EXT_M)),
)


def landmark(name: str) -> Landmark:
    """Look a flag or goal-post marker up by its percept name (``F1L``, ``G2R``, ...)."""
    for lm in STATIC_LANDMARKS:
        if lm.name == name:
            return lm
    raise KeyError(f"unknown landmark {name!r}; known: {[lm.name for lm in STATIC_LANDMARKS]}")


def in_penalty_area(x_m: float, y_m: float) -> str | None:
    """``"left"``/``"right"`` if the field point lies inside that penalty area, else None."""
    if abs(y_m) > PENALTY_HALF_WIDTH_M:
        return None
    if x_m <= -PENALTY_X_M and x_m >= -HALF_LENGTH_M:
        return "left"
    if x_m >= PENALTY_X_M and x_m <= HALF_LENGTH_M:
        return "right"
    return None
