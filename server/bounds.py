"""The one validation layer for numbers that enter the world from a client.

Every position, speed, angle, time, score and count a client sends (agent effectors, trainer
commands) passes one of these checks where it is parsed, before anything acts on it. A value
must be finite *and* inside a physical range: pybullet takes ``1e160`` m/s without complaint and
its broadphase is then broken for good (issue 14), so "finite" is not enough. A value out of
range raises :class:`OutOfBounds` (a ``ValueError``) whose message names the quantity, its unit,
the range and the value; the parsers turn it into their own bad-input report, which the server
logs (rate-limited) and drops, keeping everything else of the message.

The ranges are generous for real use and far from where the physics breaks:

=====================  ===========================  ==========================================
quantity               range                        why
=====================  ===========================  ==========================================
position x, y          +-``MAX_POSITION_XY_M`` m    the ground is 60 m x 60 m, the field 30 x 20
position z             0 .. ``MAX_POSITION_Z_M`` m  nothing belongs below the floor
ball speed, per axis   +-``MAX_BALL_SPEED_MPS``     a hard Nao kick is ~10 m/s
angle (yaw, rot)       +-``MAX_ANGLE_DEG`` deg      one turn either way
game time              0 .. ``MAX_GAME_TIME_S`` s   a game is 600 s
score                  0 .. ``MAX_SCORE``           integer
battery, temperature   0 .. ``MAX_BATTERY``         SimSpark's AgentState scale
uniform number         1 .. 11 (init: 0 = pick)     SimSpark's team size
joint angle            the joint's own range        ``nao.model``, +-``JOINT_SLACK_DEG``
=====================  ===========================  ==========================================

Hinge velocities are not rejected here: SimSpark clamps them to the joint's speed limit and so
does :meth:`server.world.World.set_joint_velocity` (finite values only; the effector parser
drops NaN and inf).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from server.game_state import MAX_PLAYERS_PER_TEAM

MAX_POSITION_XY_M = 30.0
MAX_POSITION_Z_M = 10.0
MAX_BALL_SPEED_MPS = 30.0
MAX_ANGLE_DEG = 360.0
MAX_GAME_TIME_S = 86400.0
MAX_SCORE = 999
MAX_BATTERY = 100.0
#: A joint angle may be this far beyond the joint's stop (the model's own rounding), degrees.
JOINT_SLACK_DEG = 0.5

Vec3 = tuple[float, float, float]


class OutOfBounds(ValueError):
    """A number that is not finite or outside its physical range; the message says which."""


def number(value: float, what: str, lo: float, hi: float, unit: str = "") -> float:
    """``value`` as a float if it is finite and in ``[lo, hi]``, else :class:`OutOfBounds`."""
    v = float(value)
    u = f" {unit}" if unit else ""
    if not math.isfinite(v):
        raise OutOfBounds(f"{what} must be finite, got {value!r}")
    if not lo <= v <= hi:
        raise OutOfBounds(f"{what} {v:g}{u} is outside [{lo:g}, {hi:g}]{u}")
    return v


def integer(value: float, what: str, lo: int, hi: int) -> int:
    """``value`` as an int if it is a whole number in ``[lo, hi]``, else :class:`OutOfBounds`."""
    v = number(value, what, lo, hi)
    if not v.is_integer():
        raise OutOfBounds(f"{what} must be an integer, got {value!r}")
    return int(v)


def position(xyz: Sequence[float], what: str = "position") -> Vec3:
    """A world position, m: x and y within +-MAX_POSITION_XY_M, z within 0..MAX_POSITION_Z_M."""
    x, y, z = _three(xyz, what)
    return (number(x, f"{what} x", -MAX_POSITION_XY_M, MAX_POSITION_XY_M, "m"),
            number(y, f"{what} y", -MAX_POSITION_XY_M, MAX_POSITION_XY_M, "m"),
            number(z, f"{what} z", 0.0, MAX_POSITION_Z_M, "m"))


def ball_velocity(vxyz: Sequence[float], what: str = "ball velocity") -> Vec3:
    """A ball velocity, m/s, each axis within +-MAX_BALL_SPEED_MPS."""
    return tuple(number(v, f"{what} {axis}", -MAX_BALL_SPEED_MPS, MAX_BALL_SPEED_MPS, "m/s")  # type: ignore[return-value]
                 for v, axis in zip(_three(vxyz, what), "xyz"))


def angle_deg(value: float, what: str = "angle") -> float:
    """An angle such as a yaw or a beam rot, degrees, within +-MAX_ANGLE_DEG."""
    return number(value, what, -MAX_ANGLE_DEG, MAX_ANGLE_DEG, "deg")


def game_time_s(value: float) -> float:
    """A game clock value, s, within 0..MAX_GAME_TIME_S."""
    return number(value, "time", 0.0, MAX_GAME_TIME_S, "s")


def score(value: float, what: str = "score") -> int:
    """A goal count, 0..MAX_SCORE."""
    return integer(value, what, 0, MAX_SCORE)


def battery(value: float, what: str = "battery") -> float:
    """A battery (or temperature) value, 0..MAX_BATTERY."""
    return number(value, what, 0.0, MAX_BATTERY)


def unum(value: float, what: str = "unum", allow_zero: bool = False) -> int:
    """A uniform number 1..11; ``allow_zero``: 0 too (init: the server picks)."""
    return integer(value, what, 0 if allow_zero else 1, MAX_PLAYERS_PER_TEAM)


def joint_deg(value: float, what: str, min_deg: float, max_deg: float) -> float:
    """A joint angle, degrees, within the joint's range (+-JOINT_SLACK_DEG)."""
    return number(value, what, min_deg - JOINT_SLACK_DEG, max_deg + JOINT_SLACK_DEG, "deg")


def _three(values: Sequence[float], what: str) -> tuple[float, float, float]:
    try:
        x, y, z = (float(v) for v in values)
    except (TypeError, ValueError):
        raise OutOfBounds(f"{what} must be three numbers, got {values!r}") from None
    return x, y, z
