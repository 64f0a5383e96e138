"""Settings every gaitforge task shares: which robot, where it starts, what counts as a fall,
and how the trainer reaches its worker."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, TypeVar

from nao.model import CYCLE_S

C = TypeVar("C", bound="RobotConfig")


@dataclass(frozen=True)
class RobotConfig:
    """Robot, start, fall test and connection (units in the names)."""

    robot_type: int = 0
    #: Start pose in the team frame (x m, y m, rot deg): UT's walk-forward start, facing the opponent goal.
    beam: tuple[float, float, float] = (-12.0, 0.0, 0.0)
    #: Standing time after every reset before the episode starts, s.
    settle_s: float = 1.0
    #: Fallen: ground-truth torso centre below this height (m) or tilted more than this (deg).
    fall_torso_z_m: float = 0.2
    fall_tilt_deg: float = 60.0
    #: How the worker resets the robot: "auto", "trainer" (server gfReset) or "reconnect".
    reset_mode: str = "auto"
    #: Attach to a worker already running there (``tcp://host:port``); None: start server and worker here.
    worker_address: str | None = None
    #: Longest wait for one worker reply, s (a dead or hung worker raises after this).
    request_timeout_s: float = 60.0
    #: Seed of the locally started server(s) (server i gets seed + i).
    server_seed: int = 0
    #: Extra flags for locally started servers (e.g. physics overrides).
    server_args: tuple[str, ...] = ()
    #: Vector envs started locally: robots sharing one server (each in its own world and clock).
    robots_per_server: int = 1

    def __post_init__(self) -> None:
        if self.robot_type not in range(5):
            raise ValueError(f"robot_type must be 0..4, got {self.robot_type}")
        if len(self.beam) != 3 or not all(math.isfinite(v) for v in self.beam):
            raise ValueError(f"beam must be 3 finite numbers (x m, y m, rot deg), got {self.beam}")
        if not (self.settle_s >= 0 and self.request_timeout_s > 0):
            raise ValueError("settle_s must be >= 0 and request_timeout_s > 0")
        if self.reset_mode not in ("auto", "trainer", "reconnect"):
            raise ValueError(f"reset_mode must be auto, trainer or reconnect, got {self.reset_mode!r}")

    @property
    def settle_cycles(self) -> int:
        return int(round(self.settle_s / CYCLE_S))


def with_overrides(config: C | None, cls: type[C], overrides: dict[str, Any]) -> C:
    """``config`` (or ``cls()``) with keyword overrides; unknown names are a clear error."""
    base = config if config is not None else cls()
    if not isinstance(base, cls):
        raise TypeError(f"config must be a {cls.__name__}, got {type(base).__name__}")
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(overrides) - names
    if unknown:
        raise TypeError(f"unknown {cls.__name__} settings {sorted(unknown)}; known: {sorted(names)}")
    fixed: dict[str, Any] = {}
    for key, value in overrides.items():
        current = getattr(base, key)
        if isinstance(value, dict) and dataclasses.is_dataclass(current) and not isinstance(current, type):
            value = dataclasses.replace(current, **value)  # e.g. reward = {w1 = 0.5} from a TOML file
        elif isinstance(value, list):
            value = tuple(value)
        fixed[key] = value
    return dataclasses.replace(base, **fixed)
