"""gaitforge's Gymnasium environments: the paper's unified gait-optimisation interface.

Registered ids (``import gym_bridge`` registers them; ``gymnasium.make`` needs that import
or the ``gym_bridge:`` prefix):

- ``gaitforge/GaitParams-v0`` (:class:`~gym_bridge.env.GaitParamsEnv`, config
  :class:`~gym_bridge.gait_params.GaitParamsConfig`): one step walks with a normalised
  walk-parameter vector; reward = forward distance (m) + fall penalty.
- ``gaitforge/WalkControl-v0`` (:class:`~gym_bridge.env.WalkControlEnv`, config
  :class:`~gym_bridge.walk_control.WalkControlConfig`): per-cycle joint offsets, reward eq. 22.

:func:`make_vector_env` gives N robots stepped concurrently (:mod:`gym_bridge.vector`).

Settings go in as ``config=`` (the task's config dataclass) and/or keyword overrides of its
fields. With ``gymnasium.make`` put the time limit in the config,
``gymnasium.make(WALK_CONTROL_ID, config=WalkControlConfig(max_episode_steps=200))``:
Gymnasium takes a bare ``max_episode_steps=`` keyword for its own ``TimeLimit`` wrapper
and the task never sees it.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from gym_bridge.config import RobotConfig, with_overrides
from gym_bridge.env import GaitforgeEnv, GaitParamsEnv, WalkControlEnv
from gym_bridge.gait_params import UT_OPTIMIZED_PARAMS, GaitParamsConfig, GaitParamsTask
from gym_bridge.rewards import RewardConfig
from gym_bridge.vector import GaitforgeVectorEnv
from gym_bridge.walk_control import OBS_LAYOUT, WalkControlConfig, WalkControlTask

GAIT_PARAMS_ID = "gaitforge/GaitParams-v0"
WALK_CONTROL_ID = "gaitforge/WalkControl-v0"

#: env id -> (task class, config class)
TASKS: dict[str, tuple[type, type]] = {
    GAIT_PARAMS_ID: (GaitParamsTask, GaitParamsConfig),
    WALK_CONTROL_ID: (WalkControlTask, WalkControlConfig),
}


def make_vector_env(env_id: str, num_envs: int, *, config: RobotConfig | None = None,
                    worker_addresses: list[str] | None = None, autoreset_mode: str = "NextStep",
                    **overrides: Any) -> GaitforgeVectorEnv:
    """N robots of task ``env_id`` as one :class:`~gym_bridge.vector.GaitforgeVectorEnv`.

    ``config`` and/or keyword ``overrides`` (fields of the task's config dataclass) apply
    to every robot. Without ``worker_addresses`` N servers and workers start on localhost.
    """
    if env_id not in TASKS:
        raise KeyError(f"unknown gaitforge env id {env_id!r}; known: {sorted(TASKS)}")
    task_cls, config_cls = TASKS[env_id]
    cfg = with_overrides(config, config_cls, overrides)
    return GaitforgeVectorEnv(task_cls, cfg, num_envs, worker_addresses=worker_addresses,
                              autoreset_mode=autoreset_mode)


def _make_vec_entry(env_id: str) -> Any:
    def make(num_envs: int = 1, **kwargs: Any) -> GaitforgeVectorEnv:
        return make_vector_env(env_id, num_envs, **kwargs)
    return make


def _register() -> None:
    for env_id, entry in ((GAIT_PARAMS_ID, "gym_bridge.env:GaitParamsEnv"),
                          (WALK_CONTROL_ID, "gym_bridge.env:WalkControlEnv")):
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry, vector_entry_point=_make_vec_entry(env_id),
                         disable_env_checker=False)


_register()

__all__ = [
    "GAIT_PARAMS_ID", "OBS_LAYOUT", "UT_OPTIMIZED_PARAMS", "WALK_CONTROL_ID", "GaitParamsConfig", "GaitParamsEnv",
    "GaitforgeEnv", "GaitforgeVectorEnv", "RewardConfig", "WalkControlConfig", "WalkControlEnv",
    "make_vector_env", "with_overrides",
]
