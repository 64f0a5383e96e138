"""Where the torso is: the ``PositionSource`` seam (walk_test, and anything that walks somewhere).

A source is fed every perception in order (``update``) and answers the torso pose
(``TorsoPose``) or None; ``reset()`` forgets its history (after a beam). Steering
code uses an ``estimated`` source; the ground-truth ones are for measuring.

- :class:`agent_client.localization.VisionLocalizationSource` (its own module) is
  the agent's real self-localization: ``See`` landmarks and lines, the gyro and the
  IMU, no server help (docs/localization.md).
- :class:`GroundTruthSource` reads gaitforge's ``(GT ...)`` extension perceptor
  (server ``--ground-truth``): exact field-frame torso position and orientation.
- :class:`VisionTruthSource` reads SimSpark's training switches inside ``See``
  (``mypos``, every 3rd cycle): the head position, exact but sparse; the tilt
  comes from the IMU estimate.
- :class:`LegOdometrySource` is an **estimate** for servers without ground
  truth: the torso hangs from the support foot (the one carrying more FRP
  force), whose field position stays fixed while it supports; yaw comes from the
  integrated gyro, tilt from the IMU filter. It drifts (on gaitforge's physics
  the feet slip and it sees about a third of the torso's travel); results that
  use it are labelled ``estimated``.

All positions are metres in the agent's team frame (the field frame for the
left team), shape (3,).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from agent_client.perception import Perception
from nao.model import GRAVITY_MPS2
from nao.spatial import (
    HEADING_OF_ZERO_YAW_RAD,
    lean_matrix,
    matrix_heading_rad,
    matrix_tilt_deg,
    quat_xyzw_to_matrix,
    rot_z,
    to_team_frame,
    to_team_heading_deg,
)
from walk_engine.tilt import TiltEstimator


@dataclass(frozen=True)
class TorsoPose:
    pos_m: np.ndarray  # (3,) torso centre, team frame
    #: Angle between the torso's up axis and the vertical, deg (0 upright, 90 lying).
    tilt_deg: float
    #: Direction the robot faces (its +y axis) in the team frame, deg (0 = +x).
    heading_deg: float


class PositionSource(Protocol):
    """Turns the perception stream into torso poses. ``estimated`` is False only for ground truth."""

    name: str
    estimated: bool

    def reset(self) -> None: ...

    def update(self, perception: Perception) -> TorsoPose | None:
        """The pose for this perception, or None when this cycle gives none."""
        ...



def gravity_like_acc(acc_mps2: np.ndarray) -> np.ndarray:
    """The ACC reading (3,) m/s^2 if its size is within the agent's gate of gravity, else NaN (3,).

    The same gate as the agent's own tilt filter (:data:`agent_client.agent.ACC_GATE_MPS2`): some
    types' walks (type 2's slow ankles) shake the torso with readings of 30-40 m/s^2 whose direction
    is not gravity's, and an ungated filter drifts to 60-90 deg of tilt on a robot that stands upright.
    """
    from agent_client.agent import ACC_GATE_MPS2

    if abs(float(np.linalg.norm(acc_mps2)) - GRAVITY_MPS2) < ACC_GATE_MPS2:  # also False for NaN
        return acc_mps2
    return np.full(3, math.nan)


def _pose_from_rotation(pos_m: np.ndarray, rot: np.ndarray) -> TorsoPose:
    return TorsoPose(pos_m.copy(), matrix_tilt_deg(rot), math.degrees(matrix_heading_rad(rot)))


class GroundTruthSource:
    """Exact torso pose from the ``GT`` perceptor (field frame; flipped for the right team)."""

    name = "ground truth (GT perceptor)"
    estimated = False

    def __init__(self, side: str = "left") -> None:
        self.side = side
        self.cycles_without = 0

    def reset(self) -> None:
        self.cycles_without = 0

    def update(self, perception: Perception) -> TorsoPose | None:
        gt = perception.ground_truth
        if gt is None or gt.torso_pos_m is None or gt.torso_quat_xyzw is None:
            self.cycles_without += 1
            return None
        if not (np.all(np.isfinite(gt.torso_pos_m)) and np.all(np.isfinite(gt.torso_quat_xyzw))):
            return None
        pose = _pose_from_rotation(gt.torso_pos_m, quat_xyzw_to_matrix(gt.torso_quat_xyzw))
        return TorsoPose(to_team_frame(pose.pos_m, self.side), pose.tilt_deg,
                         to_team_heading_deg(pose.heading_deg, self.side))


class VisionTruthSource:
    """Head position from ``See``'s ``mypos`` (team frame) minus the camera offset; every 3rd cycle."""

    name = "ground truth (See mypos/myorien)"
    estimated = False

    def __init__(self, camera_height_m: float) -> None:
        self.camera_height_m = camera_height_m
        self._tilt = TiltEstimator()

    def reset(self) -> None:
        self._tilt.reset()

    def update(self, perception: Perception) -> TorsoPose | None:
        roll_rad, pitch_rad = self._tilt.update(perception.gyro_dps, perception.acc_mps2)
        v = perception.vision
        if v is None or v.mypos_m is None or not np.all(np.isfinite(v.mypos_m)):
            return None
        tilt_deg = matrix_tilt_deg(lean_matrix(pitch_rad, roll_rad))
        pos = v.mypos_m - np.array([0.0, 0.0, self.camera_height_m * math.cos(math.radians(tilt_deg))])
        heading = v.myorien_deg if v.myorien_deg is not None else math.nan
        return TorsoPose(pos, tilt_deg, heading)


class LegOdometrySource:
    """ESTIMATE of the torso pose from joint angles, foot forces and the IMU (no server help).

    ``foot_pose(joint_deg, side)`` returns (ankle point (3,), rotation (3, 3)) in
    the torso frame (``walk_engine.kinematics.Kinematics.foot_pose``);
    ``sole_below_ankle_m`` is the ankle-to-sole height.
    """

    name = "ESTIMATED (leg odometry + IMU)"
    estimated = True

    def __init__(self, foot_pose, sole_below_ankle_m: float, start_xy_m: tuple[float, float] = (0.0, 0.0),
                 start_heading_deg: float = 0.0) -> None:
        self._foot_pose = foot_pose
        self._sole_m = sole_below_ankle_m
        self._start_xy = start_xy_m
        self._start_heading = math.radians(start_heading_deg)
        self.reset()

    def reset(self, start_xy_m: tuple[float, float] | None = None, start_heading_deg: float | None = None) -> None:
        if start_xy_m is not None:
            self._start_xy = start_xy_m
        if start_heading_deg is not None:
            self._start_heading = math.radians(start_heading_deg)
        self._tilt = TiltEstimator()
        self._yaw_rad = self._start_heading
        self._support: str | None = None
        self._support_world_m = np.zeros(3)
        self._support_rel = np.zeros(3)  # the support sole, torso-relative, field-aligned
        self._joint_deg: dict[str, float] = {}

    def _torso_rotation(self, pitch_rad: float, roll_rad: float) -> np.ndarray:
        """Torso frame -> team frame: yaw (robot +y at heading), then forward pitch and right roll."""
        return rot_z(self._yaw_rad - HEADING_OF_ZERO_YAW_RAD) @ lean_matrix(pitch_rad, roll_rad)

    @property
    def tilt_rad(self) -> tuple[float, float]:
        """The IMU filter's latest (roll_rad, pitch_rad) (:class:`walk_engine.tilt.TiltEstimator`)."""
        return self._tilt.roll_rad, self._tilt.pitch_rad

    def update(self, perception: Perception) -> TorsoPose:
        for name, angle in perception.joint_deg.items():
            if math.isfinite(angle):
                self._joint_deg[name] = angle
        roll_rad, pitch_rad = self._tilt.update(perception.gyro_dps, gravity_like_acc(perception.acc_mps2))
        if np.isfinite(perception.gyro_dps[2]):
            self._yaw_rad += math.radians(float(perception.gyro_dps[2])) * 0.02
        rot = self._torso_rotation(pitch_rad, roll_rad)
        left_n = perception.foot_force_n("lf") + perception.foot_force_n("lf1")
        right_n = perception.foot_force_n("rf") + perception.foot_force_n("rf1")
        side = "left" if left_n >= right_n else "right"
        ankle_rel, _ = self._foot_pose(self._joint_deg, side)
        sole_rel = rot @ (np.asarray(ankle_rel) - np.array([0.0, 0.0, self._sole_m]))
        if self._support is None:  # first cycle: place the torso at the start, sole on the ground
            self._support_world_m = np.array([self._start_xy[0], self._start_xy[1], 0.0]) + np.array(
                [sole_rel[0], sole_rel[1], 0.0]
            )
        elif side != self._support:
            torso_now = self._support_world_m - self._support_rel
            self._support_world_m = torso_now + sole_rel
            self._support_world_m[2] = 0.0
        self._support = side
        self._support_rel = sole_rel
        torso = self._support_world_m - sole_rel
        return TorsoPose(torso, matrix_tilt_deg(rot), math.degrees(matrix_heading_rad(rot)))


def leg_odometry(robot_type: int) -> LegOdometrySource:
    """A :class:`LegOdometrySource` with the kinematics of Nao type ``robot_type`` (starts at (0, 0), heading 0)."""
    from nao.model import nao_model
    from walk_engine.kinematics import kinematics, leg_ik

    ankle = leg_ik(robot_type, "right").ankle_point_build_m
    return LegOdometrySource(kinematics(robot_type).foot_pose,
                             sole_below_ankle_m=float(ankle[2] - nao_model(robot_type).sole_z_m))
