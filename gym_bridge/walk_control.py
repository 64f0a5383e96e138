"""The per-cycle control task (the paper's MDP, section 4.3).

Action: (8,) float32 in [-1, 1]: joint-position offsets for ``action_joints``, times
``action_scale_deg``, added to the base pose (``base="walk"``: the walk engine's targets
for ``walk_command``; ``"bias"``: the fixed semi-sitting stand pose), held for
``cycles_per_step`` 20 ms cycles.

Observation: (30,) float32 (:data:`OBS_LAYOUT`):

====== ==================================================================================
0:8    ``action_joints`` angles, rad
8:16   their velocities, rad/s (finite difference over one cycle)
16:19  CoM minus the midpoint of the two foot centres, m, in the start-heading frame
       (x forward, y left, z up)
19:22  torso gyro, rad/s (torso frame)
22:25  torso accelerometer, m/s^2 (torso frame)
25:27  vertical foot contact forces [left, right], N (toes included)
27:29  phase vector [sin(2 pi phase), cos(2 pi phase)]
29     velocity command v_x, m/s
====== ==================================================================================

Reward: eq. 22 (:mod:`gym_bridge.rewards`), every term in ``info``. Terminated on a fall,
truncated after ``max_episode_steps`` steps: the env's own time limit (how to set it:
:class:`~gym_bridge.env.GaitforgeEnv`).

Seeds: every reset draws a start noise from the env's seed (``reset_noise_deg``, default 0.5 deg
of joint offsets for the walk's first 10 cycles), so different seeds give different episodes and
the same seed the same one; ``reset_noise_deg=0`` makes every seed the same episode.

Base walk: by default the worker's own parameter set (``walk_engine/params/default.toml``
as it is when the worker starts). ``walk_params`` (a parameter file, or a map in the form of
a TOML ``[walk]`` table) pins it: the set is read once when the task is built, resolved for
the robot type, and sent complete with every ``Reset``, so the worker's files no longer matter.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces

from control_protocol.schema import DEFAULT_ACTION_JOINTS
from control_protocol.types import ConnectInfo, StepResult, WorkerState
from gym_bridge.config import RobotConfig
from gym_bridge.rewards import RewardConfig, compute_reward
from gym_bridge.state import com_from_feet_m, foot_forces_n, has_fallen, reward_inputs, team_heading_rad
from gym_bridge.task import Calls, ResetReturn, StepReturn
from nao.model import CYCLE_S, nao_model
from walk_engine import WalkParams, load_params
from walk_engine.params import PARAM_SPECS

OBS_LAYOUT = {
    "joint_rad": slice(0, 8), "joint_vel_rps": slice(8, 16), "com_rel_m": slice(16, 19),
    "gyro_rps": slice(19, 22), "acc_mps2": slice(22, 25), "foot_force_n": slice(25, 27),
    "phase": slice(27, 29), "command_mps": slice(29, 30),
}
OBS_SIZE = 30
PHASE_SOURCES = ("auto", "engine", "clock")


@dataclass(frozen=True)
class WalkControlConfig(RobotConfig):
    """Settings of ``gaitforge/WalkControl-v0``."""

    #: "walk": offsets on the walk engine's output; "bias": on the fixed semi-sitting pose.
    base: str = "walk"
    #: The 8 joints the action moves (perceptor or effector names).
    action_joints: tuple[str, ...] = DEFAULT_ACTION_JOINTS
    #: Offset at action +-1, deg.
    action_scale_deg: float = 10.0
    #: 20 ms cycles per env step.
    cycles_per_step: int = 1
    #: The env's time limit in env steps (truncated after it): 500 = 10 s at one cycle per step.
    max_episode_steps: int = 500
    #: The velocity command v_c of the state and of eq. 20, m/s, along the start heading.
    command_speed_mps: float = 0.4
    #: Walk engine command (fractions of the maximum step sizes) when ``base="walk"``.
    walk_command: tuple[float, float, float] = (1.0, 0.0, 0.0)
    #: Phase of eq. 11-12 and of the state: "engine" (the walk engine's), "clock" (t / gait_period_s),
    #: "auto" (engine for base "walk", clock for "bias").
    phase_source: str = "auto"
    #: Gait period of the clock phase, s; None: two steps of the engine's default phase_length.
    gait_period_s: float | None = None
    reward: RewardConfig = field(default_factory=RewardConfig)
    #: Start-state randomisation drawn from the reset seed, so different seeds give different
    #: episodes and the same seed the same one: after settling, random offsets (normal, this std,
    #: deg) on the action joints for ``reset_noise_cycles`` cycles of the walk's start; 0 = none
    #: (every seed the same episode). 0.5 deg: 40 of 40 seeds walk 10 s with zero offsets, 8.34-8.68 m
    #: (``bench/gait_policy_noise.py --noise zero --seeds 40``); 1 deg: 1 of 20 fell, 2 deg: 1 of 6.
    reset_noise_deg: float = 0.5
    reset_noise_cycles: int = 10
    #: The base walk's parameter set, pinned for the run: a file path (``.toml`` or UT ``.txt``,
    #: as :func:`walk_engine.load_params` reads it) or a map like a TOML ``[walk]`` table
    #: (name -> value, ``typeN`` sub-maps for per-type values; names left out keep the
    #: :class:`walk_engine.WalkParams` built-in defaults, as in a file). None: the worker's set.
    walk_params: str | Path | Mapping[str, Any] | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.base not in ("walk", "bias"):
            raise ValueError(f"base must be 'walk' or 'bias', got {self.base!r}")
        if len(self.action_joints) != 8:
            raise ValueError(f"action_joints must name 8 joints, got {len(self.action_joints)}")
        model = nao_model(self.robot_type)
        for name in self.action_joints:
            model.joint(name)  # KeyError for an unknown joint
        if self.phase_source not in PHASE_SOURCES:
            raise ValueError(f"phase_source must be one of {PHASE_SOURCES}, got {self.phase_source!r}")
        if self.cycles_per_step < 1 or self.max_episode_steps < 1:
            raise ValueError("cycles_per_step and max_episode_steps must be >= 1")
        check_reset_noise(self.reset_noise_deg, self.reset_noise_cycles)
        self.pinned_walk_params()  # a bad file or map is an error here, not at the first Reset

    def pinned_walk_params(self) -> WalkParams | None:
        """``walk_params`` read and resolved for ``robot_type`` (:func:`read_walk_params`); None if unset."""
        return read_walk_params(self.walk_params, self.robot_type)


def read_walk_params(source: str | Path | Mapping[str, Any] | None, robot_type: int) -> WalkParams | None:
    """A task's ``walk_params`` setting (a file path or a TOML-``[walk]``-like map) read and resolved
    for ``robot_type`` (no type overrides left); None for None.

    Raises ValueError naming the problem for an unreadable file or a bad map.
    """
    if source is None:
        return None
    if isinstance(source, (str, Path)):
        params = load_params(source)
    elif isinstance(source, Mapping):
        params = _walk_params_from_map(source)
    else:
        raise ValueError(f"walk_params must be a file path or a map name -> value, got {type(source).__name__}")
    return params.for_type(robot_type)


def check_reset_noise(std_deg: float, cycles: int) -> None:
    """ValueError unless the reset-noise settings are a std >= 0 (deg) and cycles >= 0."""
    if not (math.isfinite(std_deg) and std_deg >= 0.0) or isinstance(cycles, bool) or not cycles >= 0:
        raise ValueError(f"reset_noise_deg must be >= 0 and reset_noise_cycles >= 0, got {std_deg}, {cycles}")


def reset_noise_calls(rng: np.random.Generator, std_deg: float, cycles: int, state: WorkerState) -> Calls[WorkerState]:
    """The start randomisation after a Reset (``state``: its result): ``cycles`` cycles with random joint
    offsets (normal, ``std_deg``, on the 8 action joints, drawn from ``rng``: the env's seeded generator),
    then one cycle with none. Returns the state the episode starts from; with 0 std or cycles, ``state``.

    It is what makes seeds matter: without it every seed starts from the same exact (trainer) reset.
    """
    if std_deg > 0.0 and cycles > 0:
        noise = rng.normal(0.0, std_deg, 8)
        yield ("Step", {"cycles": cycles, "offsets_deg": noise})
        state = yield ("Step", {"cycles": 1, "offsets_deg": np.zeros(8)})
    return state


def _walk_params_from_map(table: Mapping[str, Any]) -> WalkParams:
    """A :class:`WalkParams` from a TOML-``[walk]``-like map (``typeN`` keys: per-type sub-maps)."""
    flat: dict[str, Any] = {}
    per_type: dict[int, Mapping[str, Any]] = {}
    for key, value in table.items():
        if isinstance(key, str) and re.fullmatch(r"type[0-9]+", key):
            if not isinstance(value, Mapping):
                raise ValueError(f"walk_params: {key} must be a map name -> value")
            per_type[int(key[4:])] = value
        else:
            flat[key] = value
    allowed = {s.name for s in PARAM_SPECS} | {"swing_profile", "name"}
    unknown = sorted(set(map(str, flat)) - allowed)
    if unknown:
        raise ValueError(f"walk_params: unknown walk parameters {unknown}")
    try:
        return WalkParams(type_overrides=per_type, **flat)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"walk_params: {exc}") from None


def walk_params_message(params: WalkParams) -> dict[str, float | str]:
    """The complete set as a Reset ``walk_params`` map (every parameter, so nothing is left to the worker)."""
    message: dict[str, float | str] = {s.name: float(getattr(params, s.name)) for s in PARAM_SPECS}
    message["swing_profile"] = params.swing_profile
    return message


class WalkControlTask:
    """Spaces, calls, observation and reward of the per-cycle task for one robot (no I/O of its own)."""

    def __init__(self, config: WalkControlConfig) -> None:
        self.config = config
        self.action_space = spaces.Box(-1.0, 1.0, (8,), np.float32)
        self.observation_space = spaces.Box(-np.inf, np.inf, (OBS_SIZE,), np.float32)
        model = nao_model(config.robot_type)
        self._joints = tuple(model.joint(j).perceptor for j in config.action_joints)
        self._joint_index = [model.joint_names.index(j) for j in self._joints]
        self._frp_names = list(model.frp_bodies)
        pinned = config.pinned_walk_params()
        self._walk_params = walk_params_message(pinned) if pinned is not None else None
        # The engine walks with its type's overrides, so the clock phase must use the same period.
        period = config.gait_period_s or 2.0 * (pinned or load_params().for_type(config.robot_type)).phase_length
        self._period_s = float(period)
        source = config.phase_source
        self._clock_phase = source == "clock" or (source == "auto" and config.base == "bias")
        self.side: str | None = None
        self._steps = 0
        self._start_cycle = 0
        self._heading = 0.0
        self.last_reward: dict[str, Any] = {}

    @property
    def max_episode_steps(self) -> int:
        return self.config.max_episode_steps

    def connect_params(self) -> dict[str, Any]:
        return {"robot_type": self.config.robot_type}

    def on_connect(self, info: ConnectInfo) -> None:
        self.side = info["side"]

    def phase(self, state: WorkerState) -> float:
        """Gait-cycle fraction in [0, 1) for eq. 11-12 and the phase vector."""
        if self._clock_phase:
            return (state["cycle"] * CYCLE_S / self._period_s) % 1.0
        return float(state["phase"])

    def observe(self, state: WorkerState) -> np.ndarray:
        """The (30,) float32 observation of a worker state (see the module docstring)."""
        cfg = self.config
        q = np.radians(np.asarray(state["joint_deg"], float)[self._joint_index])
        qd = np.radians(np.asarray(state["joint_vel_dps"], float)[self._joint_index])
        a = 2.0 * math.pi * self.phase(state)
        obs = np.concatenate([q, qd, com_from_feet_m(state, self._heading),
                              np.radians(np.asarray(state["gyro_dps"], float)), np.asarray(state["acc_mps2"], float),
                              foot_forces_n(state, self._frp_names), [math.sin(a), math.cos(a)],
                              [cfg.command_speed_mps]])
        return np.nan_to_num(obs, nan=0.0, posinf=0.0, neginf=0.0).astype(np.float32)

    def reset_calls(self, rng: np.random.Generator, options: dict[str, Any] | None) -> Calls[ResetReturn]:
        cfg = self.config
        reset: dict[str, Any] = {"beam": list(cfg.beam), "base": cfg.base, "action_joints": list(self._joints),
                                 "command": list(cfg.walk_command) if cfg.base == "walk" else [0.0, 0.0, 0.0],
                                 "settle_cycles": cfg.settle_cycles, "reset_mode": cfg.reset_mode}
        if self._walk_params is not None:
            reset["walk_params"] = dict(self._walk_params)
        state: WorkerState = yield ("Reset", reset)
        state = yield from reset_noise_calls(rng, cfg.reset_noise_deg, cfg.reset_noise_cycles, state)
        self._steps = 0
        self._start_cycle = int(state["cycle"])  # after the start noise: episode_s counts this episode's steps
        self._heading = team_heading_rad(self.side, cfg.beam[2])
        self.last_reward = {}
        return self.observe(state), {"episode_s": 0.0}

    def step_calls(self, action: np.ndarray) -> Calls[StepReturn]:
        cfg = self.config
        a = np.clip(np.asarray(action, dtype=float).reshape(-1), -1.0, 1.0)
        if a.shape != (8,):
            raise ValueError(f"action must have shape (8,), got {np.shape(action)}")
        state: StepResult = yield ("Step", {"cycles": cfg.cycles_per_step, "offsets_deg": a * cfg.action_scale_deg,
                                            "stop_below_torso_z_m": cfg.fall_torso_z_m})
        self._steps += 1
        inputs = reward_inputs(state, robot_type=cfg.robot_type, phase=self.phase(state), cfg=cfg.reward,
                               target_heading_rad=self._heading, command_speed_mps=cfg.command_speed_mps)
        reward, terms = compute_reward(inputs, cfg.reward)
        if not math.isfinite(reward):
            raise RuntimeError("reward is not finite: does the server send ground truth (--ground-truth)?")
        fell = has_fallen(state, cfg.fall_torso_z_m, cfg.fall_tilt_deg)
        truncated = not fell and self._steps >= self.max_episode_steps
        info = {**terms, "fell": fell, "episode_s": (state["cycle"] - self._start_cycle) * CYCLE_S, "step": self._steps}
        self.last_reward = {"reward": reward, **terms}
        return self.observe(state), float(reward), fell, truncated, info


__all__ = ["OBS_LAYOUT", "WalkControlConfig", "WalkControlTask", "read_walk_params", "reset_noise_calls",
           "walk_params_message"]
