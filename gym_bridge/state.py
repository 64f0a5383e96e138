"""From a worker's raw state (see :mod:`agent_client.worker`) to task quantities.

Pure functions: quaternion heading, fall test, foot heights/forces and the
:class:`~gym_bridge.rewards.RewardInputs` of one cycle. Robot facts come from
:mod:`nao.model`; nothing here talks to a worker.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from gym_bridge.rewards import RewardConfig, RewardInputs, reference_heights_m
from nao.model import nao_model

#: Standard gravity used for the robot weight, m/s^2.
GRAVITY_MPS2 = 9.81

State = dict[str, Any]


def rotate(quat_xyzw: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vector ``v`` (3,) by unit quaternion ``quat_xyzw`` (4,)."""
    x, y, z, w = (float(c) for c in quat_xyzw)
    u = np.array([x, y, z])
    v = np.asarray(v, float)
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


def heading_rad(quat_xyzw: np.ndarray) -> float:
    """Direction of the robot's forward axis (robot +y) in the field xy plane; 0 = +x, rad."""
    fwd = rotate(quat_xyzw, np.array([0.0, 1.0, 0.0]))
    return math.atan2(fwd[1], fwd[0])


def tilt_deg(quat_xyzw: np.ndarray) -> float:
    """Angle between the torso's up axis and the field's z axis, deg."""
    up = rotate(quat_xyzw, np.array([0.0, 0.0, 1.0]))
    return math.degrees(math.acos(max(-1.0, min(1.0, float(up[2])))))


def team_heading_rad(side: str | None, beam_rot_deg: float) -> float:
    """Field heading of a robot beamed with ``rot`` (team frame): left team 0 = +x, right team mirrored."""
    base = 0.0 if side != "right" else math.pi
    return base + math.radians(beam_rot_deg)


def has_fallen(state: State, min_torso_z_m: float, max_tilt_deg: float) -> bool:
    """Torso lower than ``min_torso_z_m`` or tilted more than ``max_tilt_deg`` (ground truth; NaN: not fallen)."""
    z = float(state["torso_pos_m"][2])
    quat = np.asarray(state["torso_quat_xyzw"], float)
    if math.isfinite(z) and z < min_torso_z_m:
        return True
    return bool(np.isfinite(quat).all() and tilt_deg(quat) > max_tilt_deg)


def foot_rows(state: State, robot_type: int) -> dict[str, np.ndarray]:
    """Per-foot quantities ``[left, right]``: heights (2,), forces (2,), speeds (2,), positions (2, 3),
    FRP contact points (2, 3). Toe FRPs (type 4) add to the force of their foot."""
    model = nao_model(robot_type)
    half_height_m = model.body("lfoot").size_m[2] / 2.0
    frp_names = list(model.frp_bodies)
    force = np.asarray(state["frp_force_n"], float)
    centre = np.asarray(state["frp_center_m"], float)
    rows: dict[str, list[Any]] = {"force": [], "cop": []}
    for prefix in ("l", "r"):
        total = 0.0
        cop = np.zeros(3)
        for k, name in enumerate(frp_names):
            if name.startswith(prefix):
                total += float(force[k, 2])
                if name == prefix + "f":
                    cop = centre[k]
        rows["force"].append(total)
        rows["cop"].append(cop)
    pos = np.stack([np.asarray(state["left_foot_m"], float), np.asarray(state["right_foot_m"], float)])
    speed = np.array([float(np.linalg.norm(state["left_foot_vel_mps"])),
                      float(np.linalg.norm(state["right_foot_vel_mps"]))])
    return {"height_m": pos[:, 2] - half_height_m, "force_n": np.array(rows["force"]), "speed_mps": speed,
            "pos_m": pos, "cop_local_m": np.stack(rows["cop"])}


def reward_inputs(state: State, *, robot_type: int, phase: float, cfg: RewardConfig,
                  target_heading_rad: float, command_speed_mps: float) -> RewardInputs:
    """The :class:`RewardInputs` of one cycle (``phase``: gait-cycle fraction for eq. 11-12)."""
    feet = foot_rows(state, robot_type)
    quat = np.asarray(state["torso_quat_xyzw"], float)
    head = heading_rad(quat)
    fwd = np.array([math.cos(target_heading_rad), math.sin(target_heading_rad)])
    return RewardInputs(
        ref_height_m=reference_heights_m(phase, cfg),
        foot_height_m=feet["height_m"],
        foot_force_n=feet["force_n"],
        foot_speed_mps=feet["speed_mps"],
        foot_pos_m=feet["pos_m"],
        foot_cop_local_m=feet["cop_local_m"],
        model_yaw_rad=head - math.pi / 2.0,
        com_m=np.asarray(state["com_m"], float),
        torso_vel_mps=np.asarray(state["torso_vel_mps"], float),
        heading_rad=head,
        target_heading_rad=target_heading_rad,
        command_vel_mps=command_speed_mps * fwd,
        weight_n=nao_model(robot_type).total_mass_kg * GRAVITY_MPS2,
    )
