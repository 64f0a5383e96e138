"""The control protocol's result messages as TypedDicts: the one home of their keys, units and shapes.

On the wire each is a plain msgpack map (arrays as typed binary, :mod:`control_protocol.codec`);
these types only name what the worker (:mod:`agent_client.worker`) puts in them and what the
trainer (:mod:`gym_bridge`) reads. Arrays are float64 unless stated. Shapes: ``J`` joints in
:attr:`ConnectInfo.joint_names` order, ``F`` foot-pressure bodies in :attr:`ConnectInfo.frp_names`
order. Positions and velocities marked "ground truth" are in the field frame (x towards the right
team's goal, z up) and NaN when the server runs without ``--ground-truth``.
"""

from __future__ import annotations

from typing import TypedDict

import numpy as np
import numpy.typing as npt

#: float64 array (shape in the field's comment).
FloatArray = npt.NDArray[np.float64]
#: bool array.
BoolArray = npt.NDArray[np.bool_]


class ConnectInfo(TypedDict):
    """The result of ``Connect``: who the robot is and how to read its states."""

    #: Nao robot type, 0..4.
    robot_type: int
    #: Uniform number the server assigned, 1..11.
    unum: int
    #: Team side, "left" or "right".
    side: str
    #: (J,) perceptor names; the order of every joint array in :class:`WorkerState`.
    joint_names: list[str]
    #: (F,) foot-pressure bodies ("lf", "rf", type 4 adds toes "lf1", "rf1"); the order of the ``frp_`` arrays.
    frp_names: list[str]
    #: One simulation cycle, s (0.02).
    cycle_s: float
    #: Reset modes this worker can carry out: "reconnect", and "trainer" when it has a monitor port.
    reset_modes: list[str]


class WorkerState(TypedDict):
    """The robot's raw state after a cycle: the result of ``Reset`` and ``GetState``."""

    #: Server clock of the perception, s (NaN if the perception had none).
    time_s: float
    #: Cycles run since the last Reset (0 right after it, settling not counted).
    cycle: int
    #: (J,) measured joint angles, deg.
    joint_deg: FloatArray
    #: (J,) joint velocities, deg/s (difference over the last cycle; 0 on the first).
    joint_vel_dps: FloatArray
    #: (J,) servo targets of the last cycle (base pose + offsets), deg; NaN before the first.
    targets_deg: FloatArray
    #: (3,) torso gyro, deg/s (torso frame).
    gyro_dps: FloatArray
    #: (3,) torso accelerometer, m/s^2 (torso frame).
    acc_mps2: FloatArray
    #: (F, 3) force-weighted contact point of each foot-pressure body, m, in its body frame
    #: relative to its centre; 0 without contact.
    frp_center_m: FloatArray
    #: (F, 3) sum of the contact forces on each foot-pressure body, N, in its body frame
    #: (z > 0 standing on it); 0 without contact.
    frp_force_n: FloatArray
    #: (F,) bool: the body touches the ground this cycle.
    frp_contact: BoolArray
    #: The server sends ground truth (the fields below are not NaN).
    has_ground_truth: bool
    #: (3,) ground truth torso centre, m.
    torso_pos_m: FloatArray
    #: (4,) ground truth torso orientation, unit quaternion x, y, z, w.
    torso_quat_xyzw: FloatArray
    #: (3,) ground truth torso velocity, m/s.
    torso_vel_mps: FloatArray
    #: (3,) ground truth centre of mass, m.
    com_m: FloatArray
    #: (3,) ground truth left foot centre, m.
    left_foot_m: FloatArray
    #: (3,) ground truth right foot centre, m.
    right_foot_m: FloatArray
    #: (3,) left foot velocity, m/s (ground truth difference over the last cycle; 0 on the first).
    left_foot_vel_mps: FloatArray
    #: (3,) right foot velocity, m/s (as ``left_foot_vel_mps``).
    right_foot_vel_mps: FloatArray
    #: Walk engine gait-cycle fraction in [0, 1): left swing in [0, 0.5), right swing in [0.5, 1).
    phase: float
    #: (2,) [sin(2 pi phase), cos(2 pi phase)].
    phase_vector: FloatArray
    #: Foot the walk engine's trajectory stands on: "left", "right" or "both".
    support_foot: str
    #: The walk engine is walking (not standing).
    walking: bool
    #: The first 5 problems the agent found in this perception (empty when it parsed cleanly).
    perception_errors: list[str]


class StepResult(WorkerState):
    """The result of ``Step``: the state after the last cycle run, and how many ran."""

    #: Cycles run, 1..``cycles`` (fewer when ``stop_below_torso_z_m`` stopped the step early).
    cycles_run: int


class RewardIngredients(TypedDict):
    """The result of ``GetReward``: raw facts since the last Reset that a trainer builds rewards from."""

    #: Cycles run since the Reset.
    cycles: int
    #: (3,) ground truth torso centre right after the Reset, m.
    torso_start_m: FloatArray
    #: (3,) ground truth torso centre now, m.
    torso_now_m: FloatArray
    #: (3,) ``torso_now_m - torso_start_m``, m.
    progress_m: FloatArray
    #: Lowest ground truth torso height since the Reset, m (NaN without ground truth).
    min_torso_z_m: float


__all__ = ["BoolArray", "ConnectInfo", "FloatArray", "RewardIngredients", "StepResult", "WorkerState"]
