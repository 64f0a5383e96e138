"""gaitforge's Gymnasium environments: the paper's unified gait-optimisation interface.

Registered ids (``import gym_bridge`` registers them; ``gymnasium.make`` needs that import
or the ``gym_bridge:`` prefix):

- ``gaitforge/GaitParams-v0`` (:class:`~gym_bridge.env.GaitParamsEnv`, config
  :class:`~gym_bridge.gait_params.GaitParamsConfig`): one step walks with a normalised
  walk-parameter vector; reward = forward distance (m) + fall penalty.
- ``gaitforge/WalkControl-v0`` (:class:`~gym_bridge.env.WalkControlEnv`, config
  :class:`~gym_bridge.walk_control.WalkControlConfig`): per-cycle joint offsets, reward eq. 22.
- ``gaitforge/GaitPolicy-v0`` (:class:`~gym_bridge.env.GaitPolicyEnv`, config
  :class:`~gym_bridge.gait_policy.GaitPolicyConfig`): the paper's literal setting, the 27 walk
  parameters every 0.1 s from a 24-dim state; reward eq. 22 + forward progress.

:func:`make_env` gives one robot (``gymnasium.make`` with the settings in the task's config),
:func:`make_vector_env` N robots stepped concurrently (:mod:`gym_bridge.vector`). Settings go
in as ``config=`` (the task's config dataclass) and/or keyword overrides of its fields; the
env's time limit is one of them (:class:`~gym_bridge.env.GaitforgeEnv`). The seams: a
:class:`~gym_bridge.task.Task` drives a :class:`~gym_bridge.task.World` (:mod:`gym_bridge.task`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import gymnasium as gym

from gym_bridge.config import RobotConfig, with_overrides
from gym_bridge.env import GaitforgeEnv, GaitParamsEnv, GaitPolicyEnv, WalkControlEnv
from gym_bridge.gait_params import UT_OPTIMIZED_PARAMS, GaitParamsConfig, GaitParamsTask
from gym_bridge.gait_policy import GaitPolicyConfig, GaitPolicyTask
from gym_bridge.rewards import RewardConfig
from gym_bridge.robots import BACKENDS, RobotPool
from gym_bridge.task import Task, World
from gym_bridge.vector import GaitforgeVectorEnv
from gym_bridge.walk_control import OBS_LAYOUT, WalkControlConfig, WalkControlTask

GAIT_PARAMS_ID = "gaitforge/GaitParams-v0"
WALK_CONTROL_ID = "gaitforge/WalkControl-v0"
GAIT_POLICY_ID = "gaitforge/GaitPolicy-v0"


class TaskEntry(NamedTuple):
    """A registered task: what builds it, from which config dataclass."""

    task_cls: Callable[[Any], Task]
    config_cls: type[RobotConfig]


#: env id -> its task and config class.
TASKS: dict[str, TaskEntry] = {
    GAIT_PARAMS_ID: TaskEntry(GaitParamsTask, GaitParamsConfig),
    WALK_CONTROL_ID: TaskEntry(WalkControlTask, WalkControlConfig),
    GAIT_POLICY_ID: TaskEntry(GaitPolicyTask, GaitPolicyConfig),
}


def _entry(env_id: str) -> TaskEntry:
    if env_id not in TASKS:
        raise KeyError(f"unknown gaitforge env id {env_id!r}; known: {sorted(TASKS)}")
    return TASKS[env_id]


def make_env(env_id: str, *, config: RobotConfig | None = None, world: World | None = None,
             **overrides: Any) -> gym.Env:
    """One robot of task ``env_id``: ``gymnasium.make(env_id, config=...)`` (with Gymnasium's checks).

    ``config`` and/or keyword ``overrides`` (fields of the task's config dataclass, the time
    limit ``max_episode_steps`` included) make the task's config: an unknown name is a
    TypeError, a bad value a ValueError, both before anything starts. ``world``: see
    :class:`~gym_bridge.env.GaitforgeEnv`.
    """
    cfg = with_overrides(config, _entry(env_id).config_cls, overrides)
    return gym.make(env_id, config=cfg, world=world)


def make_vector_env(env_id: str, num_envs: int, *, config: RobotConfig | None = None,
                    worker_addresses: Sequence[str] | None = None, worlds: Sequence[World] | None = None,
                    autoreset_mode: str = "NextStep", backend: str = "local", ray_address: str | None = None,
                    cpus_per_robot: float = 0.5, restart_failed: bool = True, **overrides: Any) -> GaitforgeVectorEnv:
    """N robots of task ``env_id`` as one :class:`~gym_bridge.vector.GaitforgeVectorEnv`.

    ``config`` and/or keyword ``overrides`` (fields of the task's config dataclass) apply
    to every robot. Where the robots run: ``backend="local"`` (default) starts N servers and
    workers on localhost; ``backend="ray"`` places them as Ray actors on the cluster at
    ``ray_address`` (None: a private local Ray instance), each holding ``cpus_per_robot`` CPUs
    (:mod:`gym_bridge.ray_backend`); ``worker_addresses`` or ``worlds`` attach to running
    workers or given worlds instead. ``restart_failed``: replace a robot that dies and go on
    (see :mod:`gym_bridge.vector`).
    """
    task_cls, config_cls = _entry(env_id)
    cfg = with_overrides(config, config_cls, overrides)
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    robots = None
    if backend == "ray":
        if worker_addresses is not None or worlds is not None:
            raise ValueError("backend 'ray' starts its own robots; worker_addresses and worlds are for backend 'local'")
        from gym_bridge.ray_backend import RayRobots

        robots = RayRobots(cfg, num_envs, address=ray_address, cpus_per_robot=cpus_per_robot)
    try:
        return GaitforgeVectorEnv(task_cls, cfg, num_envs, worker_addresses=worker_addresses, worlds=worlds,
                                  robots=robots, autoreset_mode=autoreset_mode, restart_failed=restart_failed)
    except BaseException:
        if robots is not None:
            robots.close()
        raise


def _make_vec_entry(env_id: str) -> Any:
    def make(num_envs: int = 1, **kwargs: Any) -> GaitforgeVectorEnv:
        return make_vector_env(env_id, num_envs, **kwargs)
    return make


def _register() -> None:
    for env_id, entry in ((GAIT_PARAMS_ID, "gym_bridge.env:GaitParamsEnv"),
                          (WALK_CONTROL_ID, "gym_bridge.env:WalkControlEnv"),
                          (GAIT_POLICY_ID, "gym_bridge.env:GaitPolicyEnv")):
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry, vector_entry_point=_make_vec_entry(env_id),
                         disable_env_checker=False)


_register()

__all__ = [
    "BACKENDS", "GAIT_PARAMS_ID", "GAIT_POLICY_ID", "OBS_LAYOUT", "TASKS", "UT_OPTIMIZED_PARAMS", "WALK_CONTROL_ID",
    "GaitParamsConfig", "GaitParamsEnv", "GaitPolicyConfig", "GaitPolicyEnv", "GaitforgeEnv", "GaitforgeVectorEnv",
    "RewardConfig", "RobotPool", "Task", "TaskEntry", "WalkControlConfig", "WalkControlEnv", "World", "make_env",
    "make_vector_env", "with_overrides",
]
