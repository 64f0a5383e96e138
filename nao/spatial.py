"""Frames, rotations and quaternions of the robot and the field: the one copy of each formula.

Conventions, the project's everywhere:

- Quaternions are pybullet's ``(x, y, z, w)``.
- Rotation matrices are ``(3, 3)`` numpy arrays whose columns are a body's axes
  expressed in the outer (world) frame: ``world_vec = R @ body_vec``.
- Robot frame (:mod:`nao.model`): x = the robot's right, y = forward, z = up. A
  robot's *heading* is the direction of its +y axis in the field's xy plane, rad
  or deg as named, 0 = field +x, counter-clockwise positive. Its *model yaw* is
  the rotation about z from the build pose (which faces field +y), so
  ``heading = model yaw + HEADING_OF_ZERO_YAW_RAD``.
- *Tilt* is the angle between the torso's up axis and the field's z axis, deg
  (0 upright, 90 lying).
- Team frames: SimSpark's ``FlipView`` turns the field by 180 deg about z for the
  right team, ``(x, y) -> (-x, -y)``; the flip is its own inverse.

Pure numpy and the standard library; imports nothing else of gaitforge.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

TeamSide = str  # "left" | "right" | "none"

#: Heading of a robot with model yaw 0 (the build pose faces field +y), rad.
HEADING_OF_ZERO_YAW_RAD = math.pi / 2


# --- rotations about a frame axis ----------------------------------------------------------------


def rot_x(angle_rad: float) -> np.ndarray:
    """Right-hand rotation about the frame's x axis (the robot's right), ``(3, 3)``."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle_rad: float) -> np.ndarray:
    """Right-hand rotation about the frame's y axis (the robot's forward), ``(3, 3)``."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle_rad: float) -> np.ndarray:
    """Right-hand rotation about the frame's z axis (up), ``(3, 3)``."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def lean_matrix(pitch_rad: float, roll_rad: float) -> np.ndarray:
    """Torso orientation relative to level, ``(3, 3)``: torso-frame vectors to a yaw-aligned level frame.

    ``pitch_rad`` > 0 leans forward (a rotation by ``-pitch`` about x), ``roll_rad`` > 0 turns
    about the forward axis; the angles of :class:`walk_engine.tilt.TiltEstimator`.
    """
    return rot_x(-pitch_rad) @ rot_y(roll_rad)


# --- quaternions ---------------------------------------------------------------------------------


def quat_xyzw_to_matrix(quat_xyzw: Sequence[float] | np.ndarray) -> np.ndarray:
    """Rotation matrix ``(3, 3)`` of a quaternion ``(x, y, z, w)``, normalised here.

    Raises ValueError for a zero or non-finite quaternion (no rotation).
    """
    x, y, z, w = (float(v) for v in quat_xyzw)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if n == 0.0 or not math.isfinite(n):
        raise ValueError(f"not a rotation quaternion: {tuple(float(v) for v in quat_xyzw)!r}")
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def yaw_quat_xyzw(yaw_deg: float) -> tuple[float, float, float, float]:
    """Quaternion ``(x, y, z, w)`` of a pure rotation by ``yaw_deg`` degrees about world z."""
    half = math.radians(yaw_deg) / 2.0
    return (0.0, 0.0, math.sin(half), math.cos(half))


def pose_matrix4(pos_m: Sequence[float], quat_xyzw: Sequence[float]) -> np.ndarray:
    """Homogeneous ``(4, 4)`` transform of a pose: rotation ``quat_xyzw``, then translation ``pos_m`` (3,)."""
    m = np.eye(4)
    m[:3, :3] = quat_xyzw_to_matrix(quat_xyzw)
    m[:3, 3] = np.asarray(pos_m, dtype=float)
    return m


# --- heading and tilt ----------------------------------------------------------------------------


def matrix_heading_rad(rot: np.ndarray) -> float:
    """Heading of a robot body with rotation ``rot`` (3, 3): direction of its +y column in xy, rad, (-pi, pi]."""
    return math.atan2(float(rot[1, 1]), float(rot[0, 1]))


def matrix_tilt_deg(rot: np.ndarray) -> float:
    """Tilt of a body with rotation ``rot`` (3, 3): angle between its z column and world z, deg, [0, 180]."""
    return math.degrees(math.acos(max(-1.0, min(1.0, float(rot[2, 2])))))


def heading_rad(quat_xyzw: Sequence[float] | np.ndarray) -> float:
    """Heading of a body with orientation ``quat_xyzw`` (4,), rad, (-pi, pi]; NaN if the quaternion is not finite."""
    if not all(math.isfinite(float(v)) for v in quat_xyzw):
        return math.nan
    return matrix_heading_rad(quat_xyzw_to_matrix(quat_xyzw))


def tilt_deg(quat_xyzw: Sequence[float] | np.ndarray) -> float:
    """Tilt of a body with orientation ``quat_xyzw`` (4,), deg, [0, 180]; NaN if the quaternion is not finite."""
    if not all(math.isfinite(float(v)) for v in quat_xyzw):
        return math.nan
    return matrix_tilt_deg(quat_xyzw_to_matrix(quat_xyzw))


def model_yaw_rad(quat_xyzw: Sequence[float] | np.ndarray) -> float:
    """Model yaw of a body with orientation ``quat_xyzw`` (4,): its heading minus 90 deg, rad; NaN if not finite."""
    return heading_rad(quat_xyzw) - HEADING_OF_ZERO_YAW_RAD


# --- angles and team frames ----------------------------------------------------------------------


def normalize_rad(angle_rad: float) -> float:
    """Angle wrapped to [-pi, pi) radians (vectorised callers use the same formula on arrays)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def normalize_deg(angle_deg: float) -> float:
    """Angle wrapped to (-180, 180] degrees."""
    a = math.fmod(angle_deg, 360.0)
    if a <= -180.0:
        a += 360.0
    elif a > 180.0:
        a -= 360.0
    return a


def to_team_frame(vec_m: Sequence[float] | np.ndarray, side: TeamSide) -> np.ndarray:
    """A field-frame vector (3,) as the team ``side`` sees it: x and y negated for ``"right"`` (and back)."""
    v = np.array(vec_m, dtype=float)
    if side == "right":
        v[0] = -v[0]
        v[1] = -v[1]
    return v


def to_team_heading_deg(heading_deg: float, side: TeamSide) -> float:
    """A field-frame heading as the team ``side`` sees it (and back): +180 deg for ``"right"``, in (-180, 180]."""
    return normalize_deg(heading_deg + 180.0) if side == "right" else heading_deg


def beam_model_yaw_offset_deg(side: TeamSide) -> float:
    """Model yaw minus a beam's ``rot`` for team ``side``, deg: -90 left, +90 right.

    A beam's rot is the heading in the team's frame (0 = toward the opponent goal); model yaw 0
    faces field +y (:data:`HEADING_OF_ZERO_YAW_RAD`), and the right team's frame is turned by 180.
    """
    return normalize_deg((180.0 if side == "right" else 0.0) - math.degrees(HEADING_OF_ZERO_YAW_RAD))
