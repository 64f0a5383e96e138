"""The gait-policy task: the paper's literal setting (section 6, Algorithm 2).

Every env step the policy reads the robot's state (24 numbers, the paper's 24 input nodes) and
picks the walk engine's 27 UT parameters (its 27 output nodes); the walk engine turns them into
joint targets ("get the gait parameters by Parallel DDPG ... input gait parameters to gait model
for generation of gaits"). :mod:`gym_bridge.walk_control` is the other reading of section 4.3
(the policy outputs 8 joint offsets) and :mod:`gym_bridge.gait_params` the episodic one (one
parameter set per 10 s walk).

Action: (27,) float32 in [-1, 1], one entry per name of ``param_names``
(:data:`~gym_bridge.gait_params.UT_OPTIMIZED_PARAMS`), an offset around the base set in
GaitParams' normalisation (``x = 2 (v - lo) / (hi - lo) - 1`` over the optimisation bounds of
:data:`walk_engine.PARAM_SPECS`, which maps 0 to the centre of the bounds, not to the base set)::

    value_i = base_i + action_scale * a_i * (hi_i - lo_i) / 2,  clipped to [min(lo_i, base_i), max(hi_i, base_i)]

so ``a = 0`` is exactly the base set (an untrained policy walks the base walk from episode 0),
and ``a_i = +-1`` moves parameter i by ``action_scale`` (default 0.1) of half its bounds'
width, e.g. ``phase_length`` by 0.021 s, ``max_step_size_x`` by 9 mm.

What the walk tolerates (``bench/gait_policy_noise.py``, type 0, 5 seeds of 10 s, action_scale
0.1): action 0 walks exactly as WalkControl with zero offsets (the same distances to the mm);
constant offsets of +-1 on most single parameters still walk, but a set that changes every step
does not for long: Gaussian action noise of std 0.03 per step: 0 of 5 fell, std 0.1: 3 of 5,
uniform in [-1, 1]: 4 of 5 (``phase_length`` and ``fwd_offset_factor`` are the touchy ones).
Exploration for this task must stay well below full scale.

Timing: one env step is ``cycles_per_step`` 20 ms cycles (default 5 = 0.1 s, 100 steps = the
paper's 10 s walk). The step's first ``Step`` request carries the 27 values as ``walk_params``;
the worker's walk engine takes them at its next walk-step boundary (the step in progress ends
with its set, so feet and phase stay continuous; protocol.md, Step). The default set's steps
last 0.054 s (2.7 cycles), so the new set walks from within the env step; with steps longer
than an env step, the newest set waiting at the boundary wins.

Observation: (24,) float32 (:data:`OBS_LAYOUT`), drawn from section 4.3's state list:

======= ================================================================================
0:8     ``action_joints`` angles, rad: the 8 leg joints of section 4.3 (hip roll/pitch, knee,
        ankle pitch of each leg), the posture the walk is in
8:11    CoM minus the midpoint of the two foot centres, m, start-heading frame (x forward,
        y left, z up): the "position of the CoM of each step", what eq. 18 and balance act on
11:13   torso velocity (x forward, y left), m/s, start-heading frame (ground truth): the speed
        that the command v_x and eq. 19-20 are about, which a parameter policy must see
13:16   torso gyro, rad/s (torso frame)
16:19   torso accelerometer, m/s^2 (torso frame)
19:21   vertical foot contact forces [left, right], N (toes included): the pressure sensors
21:23   phase vector [sin(2 pi phase), cos(2 pi phase)] of the walk engine's gait cycle
23      velocity command v_x, m/s (``command_speed_mps``)
======= ================================================================================

The 8 joint velocities of the 30-dim per-cycle state are left out: the policy acts every 0.1 s
(about two walk steps), where one-cycle joint differences alias the 2.7-cycle step and say little
the torso velocity, gyro and accelerometer do not.

Reward per env step: the mean of eq. 22 (:func:`gym_bridge.rewards.compute_reward`) over the
step's cycles, plus ``progress_weight_per_m`` times the forward progress of the torso along the
start heading during the step, m. ``info`` has every term: the eq. 22 terms and parts (means over
the cycles), ``eq22``, ``progress_m``, ``progress_reward``, ``fell``, ``episode_s``, ``step``.
Terminated on a fall (the step stops at the falling cycle), truncated after
``max_episode_steps`` steps, the env's own time limit.

Base set: ``walk_params`` (a parameter file or a TOML-``[walk]``-like map) or, by default, the
packaged set (``walk_engine/params/default.toml``), resolved for the robot type and sent complete
with every ``Reset``, so the worker's files never matter. Seeds: every reset draws a start noise
from the env's seed (``reset_noise_deg``, as in WalkControl): the same seed gives the same
episode, different seeds different ones.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces

from control_protocol.schema import DEFAULT_ACTION_JOINTS
from control_protocol.types import ConnectInfo, StepResult, WorkerState
from gym_bridge.config import RobotConfig
from gym_bridge.gait_params import UT_OPTIMIZED_PARAMS
from gym_bridge.rewards import RewardConfig, compute_reward
from gym_bridge.state import com_from_feet_m, foot_forces_n, has_fallen, heading_frame, reward_inputs, team_heading_rad
from gym_bridge.task import Calls, ResetReturn, StepReturn
from gym_bridge.walk_control import check_reset_noise, read_walk_params, reset_noise_calls, walk_params_message
from nao.model import CYCLE_S, nao_model
from walk_engine import WalkParams, load_params
from walk_engine.params import param_bounds

OBS_LAYOUT = {
    "joint_rad": slice(0, 8), "com_rel_m": slice(8, 11), "torso_vel_mps": slice(11, 13),
    "gyro_rps": slice(13, 16), "acc_mps2": slice(16, 19), "foot_force_n": slice(19, 21),
    "phase": slice(21, 23), "command_mps": slice(23, 24),
}
OBS_SIZE = 24


@dataclass(frozen=True)
class GaitPolicyConfig(RobotConfig):
    """Settings of ``gaitforge/GaitPolicy-v0``."""

    #: The walk parameters the action sets (its entries, in order).
    param_names: tuple[str, ...] = UT_OPTIMIZED_PARAMS
    #: Offset at action +-1 as a fraction of half of each parameter's optimisation bounds.
    action_scale: float = 0.1
    #: 20 ms cycles per env step (the policy picks a parameter set this often).
    cycles_per_step: int = 5
    #: The env's time limit in env steps (truncated after it): 100 = 10 s at 5 cycles per step.
    max_episode_steps: int = 100
    #: Walk engine command (fractions of the maximum step sizes).
    walk_command: tuple[float, float, float] = (1.0, 0.0, 0.0)
    #: The velocity command v_c of the state and of eq. 20, m/s, along the start heading. Above the
    #: base walk's speed (0.85 m/s, type 0), so eq. 20 rewards walking faster than it.
    command_speed_mps: float = 1.0
    #: Reward per m of forward progress in a step (at 0.85 m/s: 0.85 per 0.1 s step).
    progress_weight_per_m: float = 10.0
    reward: RewardConfig = field(default_factory=RewardConfig)
    #: Start randomisation from the reset seed (see WalkControlConfig): std of the joint offsets, deg,
    #: on the 8 leg joints for ``reset_noise_cycles`` cycles after settling; 0 = none.
    reset_noise_deg: float = 0.5
    reset_noise_cycles: int = 10
    #: The 8 joints of the observation (and of the reset noise).
    action_joints: tuple[str, ...] = DEFAULT_ACTION_JOINTS
    #: The base set: a file path (``.toml`` or UT ``.txt``) or a map like a TOML ``[walk]`` table;
    #: None: the packaged default set.
    walk_params: str | Path | Mapping[str, Any] | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        param_bounds(self.param_names)  # KeyError for unknown names
        if len(set(self.param_names)) != len(self.param_names) or not self.param_names:
            raise ValueError(f"param_names must name distinct walk parameters, got {self.param_names}")
        if not (math.isfinite(self.action_scale) and self.action_scale > 0):
            raise ValueError(f"action_scale must be > 0, got {self.action_scale}")
        if self.cycles_per_step < 1 or self.max_episode_steps < 1:
            raise ValueError("cycles_per_step and max_episode_steps must be >= 1")
        if not (math.isfinite(self.progress_weight_per_m) and math.isfinite(self.command_speed_mps)):
            raise ValueError("progress_weight_per_m and command_speed_mps must be finite")
        if len(self.action_joints) != 8:
            raise ValueError(f"action_joints must name 8 joints, got {len(self.action_joints)}")
        model = nao_model(self.robot_type)
        for name in self.action_joints:
            model.joint(name)  # KeyError for an unknown joint
        check_reset_noise(self.reset_noise_deg, self.reset_noise_cycles)
        self.base_params()  # a bad file or map is an error here, not at the first Reset

    def base_params(self) -> WalkParams:
        """The base set: ``walk_params`` or the packaged default, resolved for ``robot_type``."""
        pinned = read_walk_params(self.walk_params, self.robot_type)
        return pinned if pinned is not None else load_params().for_type(self.robot_type)


class GaitPolicyTask:
    """Spaces, calls, observation and reward of the gait-policy task for one robot (no I/O of its own)."""

    def __init__(self, config: GaitPolicyConfig) -> None:
        self.config = config
        n = len(config.param_names)
        self.action_space = spaces.Box(-1.0, 1.0, (n,), np.float32)
        self.observation_space = spaces.Box(-np.inf, np.inf, (OBS_SIZE,), np.float32)
        model = nao_model(config.robot_type)
        self._joints = tuple(model.joint(j).perceptor for j in config.action_joints)
        self._joint_index = [model.joint_names.index(j) for j in self._joints]
        self._frp_names = list(model.frp_bodies)
        base = config.base_params()
        self._reset_walk_params = walk_params_message(base)
        #: The base values of ``param_names`` (what action 0 sends), their offsets at action +-1 and clip range.
        self.base_values = base.to_vector(config.param_names)
        lo, hi = param_bounds(config.param_names)
        self.offset_scale = config.action_scale * (hi - lo) / 2.0
        self._lo, self._hi = np.minimum(lo, self.base_values), np.maximum(hi, self.base_values)
        self.side: str | None = None
        self._steps = 0
        self._start_cycle = 0
        self._heading = 0.0
        self._torso_m = np.zeros(3)
        self.last_reward: dict[str, Any] = {}

    @property
    def max_episode_steps(self) -> int:
        return self.config.max_episode_steps

    def walk_params(self, action: np.ndarray) -> dict[str, float]:
        """Action (n,) in [-1, 1] (clipped) -> {parameter name: value}; action 0 gives the base values exactly."""
        a = np.clip(np.asarray(action, dtype=float).reshape(-1), -1.0, 1.0)
        if a.shape != self.base_values.shape:
            raise ValueError(f"action must have shape {self.base_values.shape}, got {np.shape(action)}")
        if not np.isfinite(a).all():
            raise ValueError("action must be finite")
        values = np.clip(self.base_values + a * self.offset_scale, self._lo, self._hi)
        return dict(zip(self.config.param_names, values.tolist()))

    def connect_params(self) -> dict[str, Any]:
        return {"robot_type": self.config.robot_type}

    def on_connect(self, info: ConnectInfo) -> None:
        self.side = info["side"]

    def observe(self, state: WorkerState) -> np.ndarray:
        """The (24,) float32 observation of a worker state (see the module docstring)."""
        q = np.radians(np.asarray(state["joint_deg"], float)[self._joint_index])
        vel = heading_frame(np.asarray(state["torso_vel_mps"], float), self._heading)[:2]
        a = 2.0 * math.pi * float(state["phase"])
        obs = np.concatenate([q, com_from_feet_m(state, self._heading), vel,
                              np.radians(np.asarray(state["gyro_dps"], float)), np.asarray(state["acc_mps2"], float),
                              foot_forces_n(state, self._frp_names), [math.sin(a), math.cos(a)],
                              [self.config.command_speed_mps]])
        return np.nan_to_num(obs, nan=0.0, posinf=0.0, neginf=0.0).astype(np.float32)

    def reset_calls(self, rng: np.random.Generator, options: dict[str, Any] | None) -> Calls[ResetReturn]:
        cfg = self.config
        state: WorkerState = yield ("Reset", {"beam": list(cfg.beam), "base": "walk", "action_joints": list(self._joints),
                                              "command": list(cfg.walk_command), "settle_cycles": cfg.settle_cycles,
                                              "reset_mode": cfg.reset_mode, "walk_params": dict(self._reset_walk_params)})
        state = yield from reset_noise_calls(rng, cfg.reset_noise_deg, cfg.reset_noise_cycles, state)
        self._steps = 0
        self._start_cycle = int(state["cycle"])  # after the start noise: episode_s counts this episode's steps
        self._heading = team_heading_rad(self.side, cfg.beam[2])
        self._torso_m = np.asarray(state["torso_pos_m"], float)
        self.last_reward = {}
        return self.observe(state), {"episode_s": 0.0}

    def step_calls(self, action: np.ndarray) -> Calls[StepReturn]:
        cfg = self.config
        request: dict[str, Any] = {"cycles": 1, "walk_params": self.walk_params(action),
                                   "stop_below_torso_z_m": cfg.fall_torso_z_m}
        sums: dict[str, float] = {}
        fell = False
        cycles = 0
        state: StepResult | None = None
        while cycles < cfg.cycles_per_step and not fell:  # one cycle per request: eq. 22 is per cycle
            state = yield ("Step", request)
            request = {"cycles": 1, "stop_below_torso_z_m": cfg.fall_torso_z_m}
            cycles += 1
            inputs = reward_inputs(state, robot_type=cfg.robot_type, phase=float(state["phase"]), cfg=cfg.reward,
                                   target_heading_rad=self._heading, command_speed_mps=cfg.command_speed_mps)
            eq22, terms = compute_reward(inputs, cfg.reward)
            for key, value in {"eq22": eq22, **terms}.items():
                sums[key] = sums.get(key, 0.0) + value
            fell = has_fallen(state, cfg.fall_torso_z_m, cfg.fall_tilt_deg)
        assert state is not None
        self._steps += 1
        torso_m = np.asarray(state["torso_pos_m"], float)
        progress_m = float(heading_frame(torso_m - self._torso_m, self._heading)[0])
        self._torso_m = torso_m
        means = {key: total / cycles for key, total in sums.items()}
        reward = means["eq22"] + cfg.progress_weight_per_m * progress_m
        if not math.isfinite(reward):
            raise RuntimeError("reward is not finite: does the server send ground truth (--ground-truth)?")
        truncated = not fell and self._steps >= self.max_episode_steps
        info = {**means, "progress_m": progress_m, "progress_reward": cfg.progress_weight_per_m * progress_m,
                "fell": fell, "episode_s": (state["cycle"] - self._start_cycle) * CYCLE_S, "step": self._steps}
        self.last_reward = {"reward": reward, **means, "progress_m": progress_m}
        return self.observe(state), float(reward), fell, truncated, info


__all__ = ["OBS_LAYOUT", "GaitPolicyConfig", "GaitPolicyTask"]
