"""N robots as one Gymnasium ``VectorEnv``, stepped concurrently over pyzmq.

Every ``step`` sends each robot's request first and then gathers the replies
(:func:`gym_bridge.driver.run_many`), so N workers and their servers compute in
parallel. Finished robots are reset automatically: ``autoreset_mode`` NEXT_STEP
(Gymnasium's default: the step after the end returns the reset observation with
reward 0) or SAME_STEP (reset within the same step; the last observation and info
go to ``infos["final_obs"]`` / ``infos["final_info"]``).

Where the robots run is a :class:`~gym_bridge.robots.RobotPool`: by default N servers and
N workers on localhost, stopped on ``close`` (backend ``"local"``); ``backend="ray"`` places
them as Ray actors on a Ray cluster (:mod:`gym_bridge.ray_backend`); ``worker_addresses``
attaches to workers already running anywhere, ``worlds`` drives N given
:class:`~gym_bridge.task.World` objects (e.g. in-process fakes). Each robot's episode ends
as the single env's does (the task's own time limit, see :class:`~gym_bridge.env.GaitforgeEnv`).
Observations are ``(num_envs, *single shape)`` float32; infos follow Gymnasium's vector
convention (``info[key]`` arrays plus ``info["_key"]`` masks).

**A failed robot costs its episode, not the run** (``restart_failed``, on by default, as
RLlib's ``restart_failed_env_runners``): when a robot's worker dies, hangs past
``request_timeout_s`` or loses its server (:func:`~gym_bridge.driver.is_robot_failure`), the
pool replaces it (a new server and worker, a new Ray actor, or a fresh connection), the env
connects it, and that step reports the robot ``truncated`` with reward 0, its last good
observation, and ``info["robot_failed"]`` (the error's text); the next step (SAME_STEP: this
one) starts its new episode. The other robots step on untouched. :attr:`robot_failures` counts
the failures and a warning is logged for each. A robot that fails ``max_failures_in_a_row``
times without one good step in between, or a pool that cannot replace (given worlds), raises
the error as ``restart_failed=False`` does, with ``robot_index`` set.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from control_protocol import ControlError
from control_protocol.types import ConnectInfo
from gym_bridge.config import RobotConfig
from gym_bridge.driver import is_robot_failure, run_many, run_one
from gym_bridge.launch import LocalStack
from gym_bridge.robots import AttachedRobots, GivenWorlds, LocalRobots, RobotPool
from gym_bridge.task import Calls, ResetReturn, StepReturn, Task, World

log = logging.getLogger("gym_bridge.vector")


def _connect_calls(task: Task) -> Calls[ConnectInfo]:
    info: ConnectInfo = yield ("Connect", task.connect_params())
    task.on_connect(info)
    return info


def _robot_failure(exc: ControlError, i: int) -> ControlError:
    """``exc`` as robot ``i``'s failure, to replace it again; anything else (a refused request) is raised."""
    if not is_robot_failure(exc):
        raise exc
    exc.robot_index = i
    return exc


class GaitforgeVectorEnv(VectorEnv):
    """``num_envs`` copies of one task, one robot (worker) each.

    ``task_factory(config)`` builds one task; ``config`` is shared by all robots. ``robots``:
    the pool the robots live in (default: :class:`~gym_bridge.robots.LocalRobots`, or the one
    ``worker_addresses`` / ``worlds`` name); the env closes it on ``close``. See the module
    docstring for ``restart_failed`` and ``max_failures_in_a_row``.
    """

    def __init__(self, task_factory: Callable[[Any], Task], config: RobotConfig, num_envs: int, *,
                 worker_addresses: Sequence[str] | None = None, worlds: Sequence[World] | None = None,
                 robots: RobotPool | None = None, autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                 restart_failed: bool = True, max_failures_in_a_row: int = 3) -> None:
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        if sum(x is not None for x in (worker_addresses, worlds, robots)) > 1:
            raise ValueError("give one of worker_addresses, worlds or robots")
        for name, given in (("worker_addresses", worker_addresses), ("worlds", worlds)):
            if given is not None and len(given) != num_envs:
                raise ValueError(f"{name} needs {num_envs} entries, got {len(given)}")
        if robots is not None and len(robots.worlds) != num_envs:
            raise ValueError(f"the robot pool holds {len(robots.worlds)} robots, num_envs is {num_envs}")
        if worker_addresses is None and worlds is None and robots is None and config.worker_address is not None:
            if num_envs != 1:
                raise ValueError("config.worker_address names one worker; pass worker_addresses for several")
            worker_addresses = [config.worker_address]
        if max_failures_in_a_row < 1:
            raise ValueError(f"max_failures_in_a_row must be >= 1, got {max_failures_in_a_row}")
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
        self.restart_failed = restart_failed
        self.max_failures_in_a_row = max_failures_in_a_row
        #: Robot failures survived so far (each cost that robot's episode; see the module docstring).
        self.robot_failures = 0
        self._failures_in_a_row = [0] * num_envs
        self._robots: RobotPool | None = robots
        try:
            if self._robots is None:
                if worlds is not None:
                    self._robots = GivenWorlds(worlds)
                elif worker_addresses is not None:
                    self._robots = AttachedRobots(config, worker_addresses)
                else:
                    self._robots = LocalRobots(config, num_envs)
            self.connect_infos: list[ConnectInfo] = run_many(self.worlds, [_connect_calls(t) for t in self.tasks])
        except BaseException:
            self.close()
            raise
        self._rngs = [seeding.np_random(None)[0] for _ in range(num_envs)]
        self._needs_reset = np.ones(num_envs, dtype=bool)
        self._last_obs: list[np.ndarray | None] = [None] * num_envs

    @property
    def worlds(self) -> list[World]:
        """The robots' worlds (their workers' control clients), in robot order."""
        return self._robots.worlds if self._robots is not None else []

    @property
    def robots(self) -> RobotPool | None:
        """The pool the robots live in (None after close)."""
        return self._robots

    @property
    def local_stack(self) -> LocalStack | None:
        """The servers and workers this env started on localhost (None for other backends).

        A replaced robot's new server and worker are not in it (see :class:`~gym_bridge.robots.LocalRobots`).
        """
        return self._robots.stack if isinstance(self._robots, LocalRobots) else None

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
        failures: dict[int, ControlError] = {}
        results = run_many(self.worlds, [t.reset_calls(self._rngs[i], options) for i, t in enumerate(self.tasks)],
                           failures=failures if self.restart_failed else None)
        for i, error in failures.items():
            obs, info = self._reset_new_robot(i, error, options)
            results[i] = (obs, {**info, "robot_failed": str(error)})
        infos: dict[str, Any] = {}
        for i, (obs, info) in enumerate(results):
            infos = self._add_info(infos, info, i)
            self._last_obs[i] = obs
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
        failures: dict[int, ControlError] = {}
        results = run_many(self.worlds, [self._step_calls(i, actions[i]) for i in range(self.num_envs)],
                           failures=failures if self.restart_failed else None)
        for i in range(self.num_envs):
            if i in failures:
                results[i] = self._cut_short(i, failures[i])
            else:
                self._failures_in_a_row[i] = 0
                self._last_obs[i] = results[i][0]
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

    # -- failed robots --------------------------------------------------------------------------

    def _replace(self, i: int, error: ControlError) -> None:
        """Replace robot ``i`` after ``error`` and connect the new one (see the module docstring)."""
        while True:
            self._failures_in_a_row[i] += 1
            if (self._robots is None or not self._robots.replaceable
                    or self._failures_in_a_row[i] > self.max_failures_in_a_row):
                raise error
            self.robot_failures += 1
            log.warning("robot %d failed (%s: %s); replacing it, its episode is cut short (failure %d of this run)",
                        i, type(error).__name__, error, self.robot_failures)
            try:
                world = self._robots.replace(i)
                self.connect_infos[i] = run_one(world, _connect_calls(self.tasks[i]))
                return
            except ControlError as exc:
                error = _robot_failure(exc, i)

    def _reset_new_robot(self, i: int, error: ControlError, options: dict[str, Any] | None) -> ResetReturn:
        """Replace robot ``i`` after ``error`` and reset the new one (again while replacements fail)."""
        while True:
            self._replace(i, error)
            try:
                return run_one(self.worlds[i], self.tasks[i].reset_calls(self._rngs[i], options))
            except ControlError as exc:
                error = _robot_failure(exc, i)

    def _cut_short(self, i: int, error: ControlError) -> StepReturn:
        """Robot ``i`` failed during a step: its episode ends here, truncated; the replacement starts the next."""
        last_obs = self._last_obs[i]
        assert last_obs is not None  # a step follows a reset, which set it
        failed_info = {"robot_failed": str(error)}
        if self.autoreset_mode is AutoresetMode.SAME_STEP:
            new_obs, new_info = self._reset_new_robot(i, error, None)
            return new_obs, 0.0, False, True, {**new_info, **failed_info, "final_obs": last_obs, "final_info": failed_info}
        self._replace(i, error)
        return last_obs, 0.0, False, True, failed_info

    def close_extras(self, **kwargs: Any) -> None:
        for world in self.worlds:
            try:
                world.call("Close", {}, timeout_s=5.0)
            except Exception:
                pass
        if self._robots is not None:
            self._robots.close()
            self._robots = None
