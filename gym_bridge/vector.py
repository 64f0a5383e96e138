"""N robots as one Gymnasium ``VectorEnv``, stepped concurrently over pyzmq.

Every ``step`` sends each robot's request first and then gathers the replies
(:func:`gym_bridge.driver.run_many`), so N workers and their servers compute in
parallel. Finished robots are reset automatically: ``autoreset_mode`` NEXT_STEP
(Gymnasium's default: the step after the end returns the reset observation with
reward 0) or SAME_STEP (reset within the same step; the last observation and info
go to ``infos["final_obs"]`` / ``infos["final_info"]``).

By default it starts N servers and N workers on localhost and stops them on
``close``; ``worker_addresses`` attaches to workers already running anywhere, ``worlds``
drives N given :class:`~gym_bridge.task.World` objects (e.g. in-process fakes). Each
robot's episode ends as the single env's does (the task's own time limit, see
:class:`~gym_bridge.env.GaitforgeEnv`). Observations are ``(num_envs, *single shape)`` float32; infos follow Gymnasium's
vector convention (``info[key]`` arrays plus ``info["_key"]`` masks).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from control_protocol import ControlClient
from control_protocol.types import ConnectInfo
from gym_bridge.config import RobotConfig
from gym_bridge.driver import run_many
from gym_bridge.launch import LocalStack
from gym_bridge.task import Calls, StepReturn, Task, World


def _connect_calls(task: Task) -> Calls[ConnectInfo]:
    info: ConnectInfo = yield ("Connect", task.connect_params())
    task.on_connect(info)
    return info


class GaitforgeVectorEnv(VectorEnv):
    """``num_envs`` copies of one task, one robot (worker) each.

    ``task_factory(config)`` builds one task; ``config`` is shared by all robots.
    """

    def __init__(self, task_factory: Callable[[Any], Task], config: RobotConfig, num_envs: int, *,
                 worker_addresses: Sequence[str] | None = None, worlds: Sequence[World] | None = None,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP) -> None:
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        if worker_addresses is not None and worlds is not None:
            raise ValueError("give worker_addresses or worlds, not both")
        for name, given in (("worker_addresses", worker_addresses), ("worlds", worlds)):
            if given is not None and len(given) != num_envs:
                raise ValueError(f"{name} needs {num_envs} entries, got {len(given)}")
        if worker_addresses is None and worlds is None and config.worker_address is not None:
            if num_envs != 1:
                raise ValueError("config.worker_address names one worker; pass worker_addresses for several")
            worker_addresses = [config.worker_address]
        self.num_envs = num_envs
        self.config = config
        self.autoreset_mode = AutoresetMode(autoreset_mode)
        if self.autoreset_mode is AutoresetMode.DISABLED:
            raise ValueError("autoreset_mode DISABLED is not supported; use NEXT_STEP or SAME_STEP")
        self.metadata = {"autoreset_mode": self.autoreset_mode}
        self.tasks: list[Task] = [task_factory(config) for _ in range(num_envs)]
        self.single_observation_space = self.tasks[0].observation_space
        self.single_action_space = self.tasks[0].action_space
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._stack: LocalStack | None = None
        #: The robots' worlds (their workers' control clients), in robot order.
        self.worlds: list[World] = []
        try:
            if worlds is not None:
                self.worlds = list(worlds)
            elif worker_addresses is not None:
                self.worlds = [ControlClient(a, timeout_s=config.request_timeout_s) for a in worker_addresses]
            else:
                self._stack = LocalStack(num_envs, robot_types=config.robot_type, seed=config.server_seed,
                                         reset_mode=config.reset_mode, server_args=config.server_args,
                                         robots_per_server=config.robots_per_server)
                self.worlds = [ControlClient(ep.address, timeout_s=config.request_timeout_s, is_alive=ep.is_alive)
                               for ep in self._stack.endpoints]
            self.connect_infos: list[ConnectInfo] = run_many(self.worlds, [_connect_calls(t) for t in self.tasks])
        except BaseException:
            self.close()
            raise
        self._rngs = [seeding.np_random(None)[0] for _ in range(num_envs)]
        self._needs_reset = np.ones(num_envs, dtype=bool)

    @property
    def local_stack(self) -> LocalStack | None:
        """The servers and workers this env started on localhost (None when attached to workers)."""
        return self._stack

    def reset(self, *, seed: int | Sequence[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every robot; ``seed`` int gives robot i ``seed + i``."""
        if seed is None:
            seeds: list[int | None] = [None] * self.num_envs
        elif isinstance(seed, int):
            seeds = [seed + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed list needs {self.num_envs} entries, got {len(seeds)}")
        for i, s in enumerate(seeds):
            if s is not None or self._rngs[i] is None:
                self._rngs[i] = seeding.np_random(s)[0]
        if seed is not None:
            self._np_random, self._np_random_seed = seeding.np_random(seeds[0])
        results = run_many(self.worlds, [t.reset_calls(self._rngs[i], options) for i, t in enumerate(self.tasks)])
        infos: dict[str, Any] = {}
        for i, (_, info) in enumerate(results):
            infos = self._add_info(infos, info, i)
        self._needs_reset[:] = False
        return np.stack([obs for obs, _ in results]), infos

    def _step_calls(self, i: int, action: np.ndarray) -> Calls[StepReturn]:
        task = self.tasks[i]
        if self.autoreset_mode is AutoresetMode.NEXT_STEP and self._needs_reset[i]:
            obs, info = yield from task.reset_calls(self._rngs[i], None)
            return obs, 0.0, False, False, info
        obs, reward, terminated, truncated, info = yield from task.step_calls(action)
        if self.autoreset_mode is AutoresetMode.SAME_STEP and (terminated or truncated):
            new_obs, new_info = yield from task.reset_calls(self._rngs[i], None)
            return new_obs, reward, terminated, truncated, {**new_info, "final_obs": obs, "final_info": info}
        return obs, reward, terminated, truncated, info

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One step of every robot, concurrently (see the module docstring for autoreset)."""
        actions = np.asarray(actions)
        if actions.shape[0] != self.num_envs:
            raise ValueError(f"actions must have {self.num_envs} rows, got shape {actions.shape}")
        results = run_many(self.worlds, [self._step_calls(i, actions[i]) for i in range(self.num_envs)])
        obs = np.stack([r[0] for r in results])
        rewards = np.array([r[1] for r in results], dtype=np.float64)
        terminated = np.array([r[2] for r in results], dtype=bool)
        truncated = np.array([r[3] for r in results], dtype=bool)
        infos: dict[str, Any] = {}
        for i, r in enumerate(results):
            infos = self._add_info(infos, r[4], i)
        if self.autoreset_mode is AutoresetMode.NEXT_STEP:
            self._needs_reset = terminated | truncated
        return obs, rewards, terminated, truncated, infos

    def close_extras(self, **kwargs: Any) -> None:
        for world in self.worlds:
            try:
                world.call("Close", {}, timeout_s=5.0)
            except Exception:
                pass
            world.close()
        self.worlds = []
        if self._stack is not None:
            self._stack.close()
            self._stack = None
