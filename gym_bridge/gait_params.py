"""The gait-parameter task (episodic, the UT / CMA-ES setting): one step = one walk.

Action: (n,) float32 in [-1, 1], the walk parameters ``param_names`` normalised to their
optimisation bounds (:data:`walk_engine.PARAM_SPECS`): -1 = lower bound, +1 = upper.
Observation: (n,) float32, the normalised start parameters (``base_params`` over the
engine defaults), the same every episode: a starting point for optimisers.
One ``step``: the robot is reset with those parameters, stands ``settle_s``, then walks
forward (``walk_command``) for ``walk_time_s``. Reward: forward distance along the start
heading, m, plus ``fall_penalty`` if it fell (the walk stops at the fall). The episode
always ends after that step (terminated).

Robust scoring (all off by default, the UT setting of one exact, fixed-command walk): the
15 m test (``agent_client.walk_test``) starts from a noisy beam and steers the walk with small
turn commands. ``beam_noise`` perturbs the start like SimSpark's beam noise,
``heading_hold_gain`` steers back onto the start line as that test does (here on ground
truth), and ``turn_noise`` adds the jitter its own-estimate steering puts on the turn command.
The noise is drawn from the env's seed at every ``reset``: the same seed gives the same walk.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from gymnasium import spaces

from control_protocol.types import ConnectInfo, StepResult, WorkerState
from gym_bridge.config import RobotConfig
from gym_bridge.state import has_fallen, team_heading_rad
from gym_bridge.task import Calls, ResetReturn, StepReturn
from nao.model import CYCLE_S
from nao.spatial import heading_rad
from walk_engine import load_params
from walk_engine.params import param_bounds
from walk_engine.steering import line_hold_turn

#: The walk parameters UT Austin Villa optimised for walking (ut-walk.md 2.2; toe/ankle and balance left out).
UT_OPTIMIZED_PARAMS = (
    "max_step_size_angle", "max_step_size_x", "max_step_size_y", "shift_amount", "walk_height", "step_height",
    "fraction_still", "fraction_on_ground", "fraction_moving", "fraction_in_air", "phase_length",
    "default_com_pos_x", "pid_step_size_x", "pid_step_size_y", "pid_step_size_rot", "max_normal_com_error",
    "max_acceptable_com_error", "fwd_offset", "fwd_offset_factor", "swing_ankle_offset", "pid_tilt", "pid_roll",
    "pid_com_x", "pid_com_y", "pid_com_z", "pid_arm_x", "pid_arm_y",
)
#: Longest walk in one Step request, cycles (20 s).
WALK_CHUNK_CYCLES = 1000


@dataclass(frozen=True)
class GaitParamsConfig(RobotConfig):
    """Settings of ``gaitforge/GaitParams-v0``."""

    #: The optimised parameters (the action's entries, in order).
    param_names: tuple[str, ...] = UT_OPTIMIZED_PARAMS
    #: Parameter overrides of the engine's default set (the observation's start point; also
    #: sent with every walk for parameters not in ``param_names``).
    base_params: dict[str, float] = field(default_factory=dict)
    #: Walking time after settling, s (UT: 10 s).
    walk_time_s: float = 10.0
    #: Walk command as fractions of the maximum step sizes (vx, vy, turn).
    walk_command: tuple[float, float, float] = (1.0, 0.0, 0.0)
    #: Added to the reward when the robot fell.
    fall_penalty: float = -5.0
    #: Start noise (xy m, rot deg): uniform in +-xy on the beam's x and y and +-rot on its
    #: rotation, drawn at every reset (SimSpark's beam noise: (0.05, 10)); (0, 0): the exact beam.
    beam_noise: tuple[float, float] = (0.0, 0.0)
    #: Line hold as in the 15 m test, on ground truth: turn = walk_command turn + gain * (target -
    #: heading), target = start heading - clip(line_gain * lateral offset, +-line_max_heading),
    #: per 1/rad; 0: the fixed walk command.
    heading_hold_gain: float = 0.0
    line_gain_rad_per_m: float = 0.5
    line_max_heading_deg: float = 20.0
    #: Std of a random turn command added every ``steer_period_s`` (fraction of the maximum turn
    #: step), drawn at every reset; 0: none.
    turn_noise: float = 0.0
    #: How often the turn command is updated while steering, s.
    steer_period_s: float = 0.1

    def __post_init__(self) -> None:
        super().__post_init__()
        param_bounds(self.param_names)  # raises KeyError for unknown names
        if not self.walk_time_s > 0:
            raise ValueError(f"walk_time_s must be > 0, got {self.walk_time_s}")
        if len(self.beam_noise) != 2 or not all(v >= 0 for v in self.beam_noise):
            raise ValueError(f"beam_noise must be (xy m, rot deg) >= 0, got {self.beam_noise}")
        if not (self.heading_hold_gain >= 0 and self.turn_noise >= 0 and self.steer_period_s >= CYCLE_S):
            raise ValueError("heading_hold_gain and turn_noise must be >= 0 and steer_period_s >= one cycle")

    @property
    def steers(self) -> bool:
        """Whether the turn command changes during the walk (line hold or turn noise)."""
        return self.heading_hold_gain > 0 or self.turn_noise > 0

    @property
    def walk_cycles(self) -> int:
        return max(1, int(round(self.walk_time_s / CYCLE_S)))

    @property
    def chunk_cycles(self) -> int:
        """Cycles per Step request: one steering period, or the longest chunk with a fixed command."""
        return max(1, int(round(self.steer_period_s / CYCLE_S))) if self.steers else WALK_CHUNK_CYCLES


class GaitParamsTask:
    """Spaces, calls and reward of the gait-parameter task for one robot (no I/O of its own)."""

    def __init__(self, config: GaitParamsConfig) -> None:
        self.config = config
        n = len(config.param_names)
        self.lo, self.hi = param_bounds(config.param_names)
        self.action_space = spaces.Box(-1.0, 1.0, (n,), np.float32)
        self.observation_space = spaces.Box(-1.0, 1.0, (n,), np.float32)
        base = load_params().replace(**config.base_params) if config.base_params else load_params()
        self.base_params = {name: float(getattr(base, name)) for name in config.param_names}
        self.start_obs = self.normalize(np.array([self.base_params[k] for k in config.param_names]))
        self.side: str | None = None
        self.last_reward: dict[str, Any] = {}
        # This episode's draws (reset_calls): the start pose and one turn offset per Step request.
        self.beam: tuple[float, float, float] = config.beam
        self.turn_offsets = np.zeros(-(-config.walk_cycles // config.chunk_cycles))

    def normalize(self, values: np.ndarray) -> np.ndarray:
        """Parameter values (n,) in their units -> [-1, 1] (clipped), float32."""
        x = 2.0 * (np.asarray(values, float) - self.lo) / (self.hi - self.lo) - 1.0
        return np.clip(x, -1.0, 1.0).astype(np.float32)

    def denormalize(self, action: np.ndarray) -> dict[str, float]:
        """Action (n,) in [-1, 1] (clipped) -> {parameter name: value in its unit}."""
        a = np.clip(np.asarray(action, float).reshape(-1), -1.0, 1.0)
        if a.shape != self.lo.shape:
            raise ValueError(f"action must have shape {self.lo.shape}, got {np.shape(action)}")
        values = self.lo + 0.5 * (a + 1.0) * (self.hi - self.lo)
        return dict(zip(self.config.param_names, values.tolist()))

    @property
    def max_episode_steps(self) -> None:
        """No time limit: every episode is one walk, and that step terminates it."""
        return None

    def connect_params(self) -> dict[str, Any]:
        return {"robot_type": self.config.robot_type}

    def on_connect(self, info: ConnectInfo) -> None:
        self.side = info["side"]

    def reset_calls(self, rng: np.random.Generator, options: dict[str, Any] | None) -> Calls[ResetReturn]:
        """No worker call (every step resets the robot itself): draws this episode's start and turn noise."""
        cfg = self.config
        xy_m, rot_deg = cfg.beam_noise
        dx, dy, drot = rng.uniform(-1.0, 1.0, 3) * (xy_m, xy_m, rot_deg)
        self.beam = (cfg.beam[0] + float(dx), cfg.beam[1] + float(dy), cfg.beam[2] + float(drot))
        self.turn_offsets = rng.normal(0.0, cfg.turn_noise, self.turn_offsets.shape) if cfg.turn_noise > 0 \
            else np.zeros(self.turn_offsets.shape)
        yield from ()
        return self.start_obs.copy(), {"params": dict(self.base_params), "beam": self.beam}

    def turn_command(self, start: WorkerState, now: WorkerState, chunk: int) -> float:
        """Turn command of Step request ``chunk``: the line hold on ground truth plus its noise, in [-1, 1]."""
        cfg = self.config
        turn = cfg.walk_command[2] + float(self.turn_offsets[chunk])
        if cfg.heading_hold_gain > 0:
            line_heading = team_heading_rad(self.side, cfg.beam[2])
            delta = np.asarray(now["torso_pos_m"], float) - np.asarray(start["torso_pos_m"], float)
            offset_m = float(-delta[0] * math.sin(line_heading) + delta[1] * math.cos(line_heading))
            return line_hold_turn(offset_m, heading_rad(now["torso_quat_xyzw"]), line_heading,
                                  heading_gain=cfg.heading_hold_gain, line_gain_rad_per_m=cfg.line_gain_rad_per_m,
                                  max_correction_rad=math.radians(cfg.line_max_heading_deg), turn0=turn)
        return max(-1.0, min(1.0, turn))

    def step_calls(self, action: np.ndarray) -> Calls[StepReturn]:
        cfg = self.config
        params = {**cfg.base_params, **self.denormalize(action)}
        start: WorkerState = yield ("Reset", {"beam": list(self.beam), "walk_params": params, "base": "walk",
                                              "command": [0.0, 0.0, 0.0], "settle_cycles": cfg.settle_cycles,
                                              "reset_mode": cfg.reset_mode})
        cycles = cfg.walk_cycles
        walked = 0
        end = start
        while walked < cycles:  # in chunks, so no single request runs for minutes (and steering can act)
            chunk = min(cfg.chunk_cycles, cycles - walked)
            command = list(cfg.walk_command)
            if cfg.steers:
                command[2] = self.turn_command(start, end, walked // cfg.chunk_cycles)
            step: StepResult = yield ("Step", {"cycles": chunk, "command": command,
                                               "stop_below_torso_z_m": cfg.fall_torso_z_m})
            end = step
            walked += step["cycles_run"]
            if step["cycles_run"] < chunk:
                break  # it fell
        heading = team_heading_rad(self.side, cfg.beam[2])
        delta = np.asarray(end["torso_pos_m"], float) - np.asarray(start["torso_pos_m"], float)
        distance_m = float(delta[0] * math.cos(heading) + delta[1] * math.sin(heading))
        fell = walked < cycles or has_fallen(end, cfg.fall_torso_z_m, cfg.fall_tilt_deg)
        if not math.isfinite(distance_m):
            raise RuntimeError("the worker sends no ground truth: start its server with --ground-truth")
        reward = distance_m + (cfg.fall_penalty if fell else 0.0)
        info = {"distance_m": distance_m, "fell": fell, "walked_s": walked * CYCLE_S,
                "params": params, "beam": self.beam}
        self.last_reward = {"reward": reward, "distance_m": distance_m, "fell": fell}
        return self.normalize(np.array([params[k] for k in cfg.param_names])), reward, True, False, info
