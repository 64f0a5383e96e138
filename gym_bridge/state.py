"""From a worker's state (:class:`control_protocol.types.WorkerState`) to task quantities.

Pure functions: fall test, foot heights/forces and the :class:`~gym_bridge.rewards.RewardInputs`
of one cycle. Robot facts come from :mod:`nao` (headings and tilts from :mod:`nao.spatial`, the
feet's centres of pressure from :mod:`nao.cop`); nothing here talks to a worker.
"""

from __future__ import annotations

import math

import numpy as np

from control_protocol.types import WorkerState
from gym_bridge.rewards import RewardConfig, RewardInputs, reference_heights_m
from nao.cop import foot_pressure
from nao.model import GRAVITY_MPS2, nao_model
from nao.spatial import HEADING_OF_ZERO_YAW_RAD, heading_rad, tilt_deg

State = WorkerState


def team_heading_rad(side: str | None, beam_rot_deg: float) -> float:
    """Field heading of a robot beamed with ``rot`` (team frame): left team 0 = +x, right team mirrored."""
    base = 0.0 if side != "right" else math.pi
    return base + math.radians(beam_rot_deg)


def heading_frame(vec_m: np.ndarray, frame_heading_rad: float) -> np.ndarray:
    """A field-frame vector (3,) turned into the frame of ``frame_heading_rad`` (x forward, y left, z up)."""
    c, s = math.cos(frame_heading_rad), math.sin(frame_heading_rad)
    v = np.asarray(vec_m, float)
    return np.array([c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2]])


def com_from_feet_m(state: State, frame_heading_rad: float) -> np.ndarray:
    """CoM minus the midpoint of the two foot centres (3,), m, in the frame of ``frame_heading_rad``."""
    mid = 0.5 * (np.asarray(state["left_foot_m"], float) + np.asarray(state["right_foot_m"], float))
    return heading_frame(np.asarray(state["com_m"], float) - mid, frame_heading_rad)


def foot_forces_n(state: State, frp_names: list[str]) -> np.ndarray:
    """Vertical contact force per foot ``[left, right]`` (2,), N: the FRPs named ``l*`` / ``r*`` (toes included)."""
    frp = np.asarray(state["frp_force_n"], float)
    return np.array([sum(frp[k, 2] for k, n in enumerate(frp_names) if n.startswith(side)) for side in "lr"])


def has_fallen(state: State, min_torso_z_m: float, max_tilt_deg: float) -> bool:
    """Torso lower than ``min_torso_z_m`` or tilted more than ``max_tilt_deg`` (ground truth; NaN: not fallen)."""
    z = float(state["torso_pos_m"][2])
    if math.isfinite(z) and z < min_torso_z_m:
        return True
    return tilt_deg(state["torso_quat_xyzw"]) > max_tilt_deg  # NaN (no ground truth) > x is False


def foot_rows(state: State, robot_type: int) -> dict[str, np.ndarray]:
    """Per-foot quantities ``[left, right]``: heights (2,), forces (2,), speeds (2,), positions (2, 3) and
    centres of pressure in the foot frame (2, 3) (:func:`nao.cop.foot_pressure`: toe FRPs, type 4, add to
    their foot)."""
    model = nao_model(robot_type)
    half_height_m = model.body("lfoot").size_m[2] / 2.0
    force = np.asarray(state["frp_force_n"], float)
    centre = np.asarray(state["frp_center_m"], float)
    cop, total = foot_pressure({name: (centre[k], force[k]) for k, name in enumerate(model.frp_bodies)})
    pos = np.stack([np.asarray(state["left_foot_m"], float), np.asarray(state["right_foot_m"], float)])
    speed = np.array([float(np.linalg.norm(state["left_foot_vel_mps"])),
                      float(np.linalg.norm(state["right_foot_vel_mps"]))])
    return {"height_m": pos[:, 2] - half_height_m, "force_n": total, "speed_mps": speed,
            "pos_m": pos, "cop_local_m": cop}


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
        model_yaw_rad=head - HEADING_OF_ZERO_YAW_RAD,
        com_m=np.asarray(state["com_m"], float),
        torso_vel_mps=np.asarray(state["torso_vel_mps"], float),
        heading_rad=head,
        target_heading_rad=target_heading_rad,
        command_vel_mps=command_speed_mps * fwd,
        weight_n=nao_model(robot_type).total_mass_kg * GRAVITY_MPS2,
    )
