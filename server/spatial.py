"""Small rigid-body helpers shared by vision, hearing and the monitor.

Quaternions are pybullet's ``(x, y, z, w)``. Rotation matrices are ``(3, 3)``
numpy arrays whose columns are the body's axes expressed in the world frame
(``world_vec = R @ body_vec``). Team frames: SimSpark's ``FlipView`` turns the
field by 180 degrees about z for the right team, ``(x, y) -> (-x, -y)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

TeamSide = str  # "left" | "right" | "none"


def quat_xyzw_to_matrix(quat_xyzw: Sequence[float]) -> np.ndarray:
    """Rotation matrix ``(3, 3)`` of a unit quaternion ``(x, y, z, w)`` (normalised here)."""
    x, y, z, w = (float(v) for v in quat_xyzw)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if n == 0.0 or not math.isfinite(n):
        raise ValueError(f"not a rotation quaternion: {tuple(quat_xyzw)!r}")
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def yaw_quat_xyzw(yaw_deg: float) -> tuple[float, float, float, float]:
    """Quaternion of a pure rotation by ``yaw_deg`` about world z."""
    half = math.radians(yaw_deg) / 2.0
    return (0.0, 0.0, math.sin(half), math.cos(half))


def pose_matrix4(pos_m: Sequence[float], quat_xyzw: Sequence[float]) -> np.ndarray:
    """Homogeneous ``(4, 4)`` transform of a pose (rotation, then translation ``pos_m``)."""
    m = np.eye(4)
    m[:3, :3] = quat_xyzw_to_matrix(quat_xyzw)
    m[:3, 3] = np.asarray(pos_m, dtype=float)
    return m


def to_team_frame(vec_m: Sequence[float], side: TeamSide) -> np.ndarray:
    """A field-frame vector as the team ``side`` sees it: x and y negated for ``"right"``."""
    v = np.array(vec_m, dtype=float)
    if side == "right":
        v[0] = -v[0]
        v[1] = -v[1]
    return v


def normalize_deg(angle_deg: float) -> float:
    """Angle wrapped to (-180, 180] degrees."""
    a = math.fmod(angle_deg, 360.0)
    if a <= -180.0:
        a += 360.0
    elif a > 180.0:
        a -= 360.0
    return a
