"""The per-cycle task's reward, paper eq. 14-22: R = 0.6 R1 + 0.2 R2 + R3 + 0.5 R4.

Every function here is pure (numpy in, floats out) so each term can be checked on a
constructed state. Arrays of two feet are ordered ``[left, right]``. All positions
and velocities are in the field frame (x toward the right goal, z up), m and m/s.

- R1, periodic imitation (eq. 14-16): ``exp(-sum_i (h_ref_i - h_foot_i)^2 / 0.05^2) + r_gro + r_spe``
  with ``r_gro = sum_i I_gro_i F_i`` and ``r_spe = sum_i I_spe_i S_i``. The paper leaves the
  indicators ``I`` open; here a foot whose reference height (eq. 11-12) is above 0 is in swing,
  else in stance, and ``I`` takes the config's swing / stance coefficient (defaults: force
  penalised in swing, speed penalised in stance). ``F_i`` is the foot's vertical contact force
  divided by ``force_scale_n`` (default: the robot's weight), ``S_i`` the foot speed in m/s.
- R2, stability (eq. 17): ``a2 * |ZMP - support centre|`` (xy, m) for the one cycle of a step.
  The ZMP is the centre of pressure of the feet in contact (:mod:`nao.cop`: force-weighted mean
  of the FRP contact points, toes included, feet assumed flat and turned like the torso), the
  support-polygon centre the mean of the centres of the feet in contact. With no foot in contact it is 0.
- R3, body shaking (eq. 18): 0 while ``p_shake`` (xy distance of the CoM from the midpoint of
  the two foot centres, m) is below ``c1``, else the constant ``c``.
- R4, speed tracking (eq. 19-21): ``0.65 exp(-p_v) + 0.25 exp(-p_o)``,
  ``p_v = |v_xy - v_c|^2 / max(0.1^2, 0.5 |v_c|^2)``, ``p_o = sin^2(0.5 angle(o_p, o_u)) / 0.1``
  with ``o_p`` the torso heading and ``o_u`` the commanded heading.

Weights and thresholds are :class:`RewardConfig` fields; the paper's values are the defaults
where it gives one (w1..w4, 0.05, 0.65, 0.25, 0.1^2, 0.5, 0.1); the rest are gaitforge's choices.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from nao.cop import CONTACT_FORCE_N, centre_of_pressure_m
from walk_engine import WalkParams
from walk_engine.foot_height import imitation_reward, sine_reference_height

_DEFAULT_WALK = WalkParams()


@dataclass(frozen=True)
class RewardConfig:
    """Weights and thresholds of eq. 14-22 (units in the names)."""

    #: Eq. 22 weights of R1..R4 (paper: 0.6, 0.2, 1, 0.5).
    w1: float = 0.6
    w2: float = 0.2
    w3: float = 1.0
    w4: float = 0.5
    #: Eq. 14 length scale of the height imitation, m (paper: 0.05).
    imitation_scale_m: float = 0.05
    #: Eq. 11-12 reference: amplitude h, offset dh (m) and phase delta (rad); default the walk engine's.
    ref_h_m: float = _DEFAULT_WALK.sine_h_mm / 1000.0
    ref_dh_m: float = _DEFAULT_WALK.sine_dh_mm / 1000.0
    ref_delta_rad: float = _DEFAULT_WALK.sine_delta_rad
    #: Eq. 15: F is the vertical contact force divided by this, N; None: the robot's weight.
    force_scale_n: float | None = None
    #: Eq. 15 indicator I_gro in swing / stance (per force_scale_n).
    gro_swing_coef: float = -1.0
    gro_stance_coef: float = 0.0
    #: Eq. 16 indicator I_spe in swing / stance (per m/s of foot speed).
    spe_swing_coef: float = 0.0
    spe_stance_coef: float = -1.0
    #: Eq. 17 weight a2 per m of ZMP distance (< 0: a penalty).
    zmp_weight_per_m: float = -1.0
    #: A foot counts as in contact above this vertical force, N.
    contact_force_n: float = CONTACT_FORCE_N
    #: Eq. 18 threshold c1 (m) and penalty c.
    shake_threshold_m: float = 0.05
    shake_penalty: float = -0.5
    #: Eq. 19-21 constants.
    speed_weight: float = 0.65
    heading_weight: float = 0.25
    speed_floor_mps: float = 0.1
    speed_rel: float = 0.5
    heading_scale: float = 0.1


@dataclass
class RewardInputs:
    """One cycle's facts for the reward; ``[left, right]`` rows, field frame."""

    #: Eq. 11-12 reference foot heights, m, (2,).
    ref_height_m: np.ndarray
    #: Sole heights above the ground, m, (2,).
    foot_height_m: np.ndarray
    #: Vertical contact force per foot (toe included), N, (2,).
    foot_force_n: np.ndarray
    #: Foot speeds, m/s, (2,).
    foot_speed_mps: np.ndarray
    #: Foot box centres, m, (2, 3).
    foot_pos_m: np.ndarray
    #: FRP contact point in the foot frame (x right, y forward), m, (2, 3).
    foot_cop_local_m: np.ndarray
    #: Torso model yaw (rotation about z; 0 = facing +y), rad.
    model_yaw_rad: float
    #: Whole-robot centre of mass, m, (3,).
    com_m: np.ndarray
    #: Torso velocity, m/s, (3,).
    torso_vel_mps: np.ndarray
    #: Torso heading (direction of the robot's forward axis, 0 = +x), rad.
    heading_rad: float
    #: Commanded heading, rad, and commanded velocity (xy, m/s, (2,)).
    target_heading_rad: float
    command_vel_mps: np.ndarray
    #: Robot weight, N (for force_scale_n None).
    weight_n: float = 1.0
    extras: dict[str, float] = field(default_factory=dict)


def reference_heights_m(phase: float, cfg: RewardConfig) -> np.ndarray:
    """Eq. 11-12 at gait-cycle fraction ``phase``: (2,) [left, right], m."""
    return np.array([sine_reference_height(phase, side, cfg.ref_h_m, cfg.ref_dh_m, cfg.ref_delta_rad)
                     for side in ("left", "right")])


def periodic_imitation(inp: RewardInputs, cfg: RewardConfig) -> tuple[float, dict[str, float]]:
    """R1 (eq. 14-16) and its parts ``{imitation, r_gro, r_spe}``."""
    imitation = imitation_reward(inp.ref_height_m, inp.foot_height_m, cfg.imitation_scale_m)
    swing = np.asarray(inp.ref_height_m) > 0.0
    scale = cfg.force_scale_n if cfg.force_scale_n is not None else inp.weight_n
    force = np.asarray(inp.foot_force_n, float) / scale
    i_gro = np.where(swing, cfg.gro_swing_coef, cfg.gro_stance_coef)
    i_spe = np.where(swing, cfg.spe_swing_coef, cfg.spe_stance_coef)
    r_gro = float(np.dot(i_gro, force))
    r_spe = float(np.dot(i_spe, np.asarray(inp.foot_speed_mps, float)))
    return imitation + r_gro + r_spe, {"imitation": imitation, "r_gro": r_gro, "r_spe": r_spe}


def zmp_distance_m(inp: RewardInputs, cfg: RewardConfig) -> float:
    """xy distance of the centre of pressure (:func:`nao.cop.centre_of_pressure_m`) from the
    support-polygon centre, m (0 in the air)."""
    contact = np.asarray(inp.foot_force_n, float) > cfg.contact_force_n
    zmp = centre_of_pressure_m(inp.foot_pos_m, inp.foot_cop_local_m, inp.foot_force_n, inp.model_yaw_rad,
                               cfg.contact_force_n)
    if zmp is None:
        return 0.0
    centre = np.asarray(inp.foot_pos_m, float)[contact].mean(axis=0)
    return float(np.hypot(*(zmp[:2] - centre[:2])))


def stability(inp: RewardInputs, cfg: RewardConfig) -> tuple[float, dict[str, float]]:
    """R2 (eq. 17) for one cycle and ``{zmp_distance_m}``."""
    d = zmp_distance_m(inp, cfg)
    return cfg.zmp_weight_per_m * d, {"zmp_distance_m": d}


def body_shaking(inp: RewardInputs, cfg: RewardConfig) -> tuple[float, dict[str, float]]:
    """R3 (eq. 18) and ``{p_shake_m}``."""
    mid = np.asarray(inp.foot_pos_m, float).mean(axis=0)
    p_shake = float(np.hypot(*(np.asarray(inp.com_m, float)[:2] - mid[:2])))
    return (0.0 if p_shake < cfg.shake_threshold_m else cfg.shake_penalty), {"p_shake_m": p_shake}


def speed_tracking(inp: RewardInputs, cfg: RewardConfig) -> tuple[float, dict[str, float]]:
    """R4 (eq. 19-21) and ``{p_v, p_o}``."""
    v_c = np.asarray(inp.command_vel_mps, float)
    err = np.asarray(inp.torso_vel_mps, float)[:2] - v_c
    p_v = float(np.dot(err, err)) / max(cfg.speed_floor_mps ** 2, cfg.speed_rel * float(np.dot(v_c, v_c)))
    angle = inp.heading_rad - inp.target_heading_rad
    p_o = math.sin(0.5 * angle) ** 2 / cfg.heading_scale
    return cfg.speed_weight * math.exp(-p_v) + cfg.heading_weight * math.exp(-p_o), {"p_v": p_v, "p_o": p_o}


def compute_reward(inp: RewardInputs, cfg: RewardConfig) -> tuple[float, dict[str, float]]:
    """Eq. 22: ``R = w1 R1 + w2 R2 + w3 R3 + w4 R4`` and every term and part by name."""
    r1, p1 = periodic_imitation(inp, cfg)
    r2, p2 = stability(inp, cfg)
    r3, p3 = body_shaking(inp, cfg)
    r4, p4 = speed_tracking(inp, cfg)
    total = cfg.w1 * r1 + cfg.w2 * r2 + cfg.w3 * r3 + cfg.w4 * r4
    return total, {"R1": r1, "R2": r2, "R3": r3, "R4": r4, **p1, **p2, **p3, **p4}
