"""The single-robot Gymnasium environments, with the paper's method names as well.

:class:`GaitParamsEnv` (``gaitforge/GaitParams-v0``), :class:`WalkControlEnv`
(``gaitforge/WalkControl-v0``) and :class:`GaitPolicyEnv` (``gaitforge/GaitPolicy-v0``) take a
config dataclass and/or keyword overrides of its fields::

    from gym_bridge import WalkControlConfig
    env = gymnasium.make("gaitforge/WalkControl-v0", config=WalkControlConfig(base="bias", max_episode_steps=200))
    env = gym_bridge.make_env("gaitforge/WalkControl-v0", base="bias", max_episode_steps=200)  # the same
    env = gym_bridge.WalkControlEnv(base="bias", max_episode_steps=200)  # the same, without Gymnasium's wrappers

Paper names (Table 1): ``Connect()``, ``Reset()`` (= ``reset``), ``Step(action)``
(= ``step``), ``GetState()`` (the worker's raw state), ``GetReward()`` (the last
step's reward and its terms, computed here; ``GetReward(raw=True)``: the worker's raw
ingredients since the reset), ``Close()`` (= ``close``).
"""

from __future__ import annotations

from typing import Any, Generic, TypeVar

import gymnasium as gym
import numpy as np

from control_protocol import ControlClient
from control_protocol.types import ConnectInfo, RewardIngredients, WorkerState
from gym_bridge.config import RobotConfig, with_overrides
from gym_bridge.driver import run_one
from gym_bridge.gait_params import GaitParamsConfig, GaitParamsTask
from gym_bridge.gait_policy import GaitPolicyConfig, GaitPolicyTask
from gym_bridge.launch import LocalStack
from gym_bridge.task import ResetReturn, StepReturn, Task, World
from gym_bridge.walk_control import WalkControlConfig, WalkControlTask

TaskT = TypeVar("TaskT", bound=Task)

#: Seconds a Close request may take at shutdown.
_CLOSE_TIMEOUT_S = 5.0


class GaitforgeEnv(gym.Env[np.ndarray, np.ndarray], Generic[TaskT]):
    """One robot in one world (its agent worker); the task decides spaces, calls, reward and episode end.

    **The world.** By default the first ``reset`` starts a server and an agent worker on
    localhost (:class:`gym_bridge.launch.LocalStack`), stopped by ``close``; with the config's
    ``worker_address`` it attaches to a running worker instead. Either way everything goes
    through the control protocol (:class:`~control_protocol.ControlClient`). ``world``: drive
    this :class:`~gym_bridge.task.World` instead and start nothing (e.g. an in-process fake).

    **The time limit is the env's own**, as in dm_control: the task counts steps and the step
    that reaches :attr:`max_episode_steps` returns ``truncated=True`` (``terminated`` stays for
    a real end, a fall), the same in the vector env, so no ``TimeLimit`` wrapper is needed.
    It is a config field (``WalkControlConfig.max_episode_steps``, default 500 = 10 s; the
    ``GaitParams`` task has none, its one step terminates): set it with ``config=`` or a keyword
    of :func:`gym_bridge.make_env`, :func:`gym_bridge.make_vector_env` or the env class. A bare
    ``gymnasium.make(id, max_episode_steps=N)`` never reaches the env: Gymnasium keeps that
    keyword for its own outer ``TimeLimit(N)`` wrapper, which can only end episodes earlier.
    """

    metadata = {"render_modes": []}

    def __init__(self, task: TaskT, world: World | None = None) -> None:
        super().__init__()
        self.task = task
        self.config: RobotConfig = task.config
        self.observation_space = task.observation_space
        self.action_space = task.action_space
        self._attached = world
        self._world: World | None = None
        self._stack: LocalStack | None = None
        self.connect_info: ConnectInfo | None = None

    @property
    def max_episode_steps(self) -> int | None:
        """The env's time limit in steps (see the class docstring); None: episodes end by themselves."""
        return self.task.max_episode_steps

    @property
    def local_stack(self) -> LocalStack | None:
        """The server and worker this env started on localhost (None before Connect or when attached)."""
        return self._stack

    @property
    def world(self) -> World | None:
        """The world this env drives: its worker's control client (None before Connect and after close)."""
        return self._world

    # -- paper names --------------------------------------------------------------------------

    def Connect(self) -> ConnectInfo:
        """Reach the worker (starting server + worker locally if no address was given) and connect
        its robot to the simulation. Returns the worker's Connect info. Idempotent."""
        if self.connect_info is not None:
            return self.connect_info
        cfg = self.config
        if self._attached is not None:
            self._world = self._attached
        elif cfg.worker_address is None:
            self._stack = LocalStack(1, robot_types=cfg.robot_type, seed=cfg.server_seed, reset_mode=cfg.reset_mode,
                                     server_args=cfg.server_args)
            endpoint = self._stack.endpoints[0]
            self._world = ControlClient(endpoint.address, timeout_s=cfg.request_timeout_s,
                                        is_alive=endpoint.is_alive)
        else:
            self._world = ControlClient(cfg.worker_address, timeout_s=cfg.request_timeout_s)
        info: ConnectInfo = self._world.call("Connect", self.task.connect_params())
        self.task.on_connect(info)
        self.connect_info = info
        return info

    def Reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> ResetReturn:
        return self.reset(seed=seed, options=options)

    def Step(self, action: np.ndarray) -> StepReturn:
        return self.step(action)

    def GetState(self) -> WorkerState:
        """The worker's raw state (:class:`~control_protocol.types.WorkerState`)."""
        state: WorkerState = self._require_world().call("GetState")
        return state

    def GetReward(self, raw: bool = False) -> dict[str, Any] | RewardIngredients:
        """The last step's reward and terms; ``raw``: the worker's reward ingredients since the reset."""
        if raw:
            ingredients: RewardIngredients = self._require_world().call("GetReward")
            return ingredients
        return dict(self.task.last_reward)

    def Close(self) -> None:
        self.close()

    # -- Gymnasium API ------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> ResetReturn:
        super().reset(seed=seed)
        self.Connect()
        return run_one(self._require_world(), self.task.reset_calls(self.np_random, options))

    def step(self, action: np.ndarray) -> StepReturn:
        return run_one(self._require_world(), self.task.step_calls(action))

    def close(self) -> None:
        if self._world is not None:
            if self.connect_info is not None:
                try:
                    self._world.call("Close", {}, timeout_s=_CLOSE_TIMEOUT_S)
                except Exception:
                    pass
            self._world.close()
            self._world = None
        self.connect_info = None
        if self._stack is not None:
            self._stack.close()
            self._stack = None

    def _require_world(self) -> World:
        if self._world is None:
            self.Connect()
        assert self._world is not None
        return self._world


class GaitParamsEnv(GaitforgeEnv[GaitParamsTask]):
    """``gaitforge/GaitParams-v0``: one step = one walk with the given parameters (see gait_params.py)."""

    def __init__(self, config: GaitParamsConfig | None = None, *, world: World | None = None,
                 **overrides: Any) -> None:
        super().__init__(GaitParamsTask(with_overrides(config, GaitParamsConfig, overrides)), world)


class WalkControlEnv(GaitforgeEnv[WalkControlTask]):
    """``gaitforge/WalkControl-v0``: per-cycle joint offsets, reward eq. 22 (see walk_control.py)."""

    def __init__(self, config: WalkControlConfig | None = None, *, world: World | None = None,
                 **overrides: Any) -> None:
        super().__init__(WalkControlTask(with_overrides(config, WalkControlConfig, overrides)), world)


class GaitPolicyEnv(GaitforgeEnv[GaitPolicyTask]):
    """``gaitforge/GaitPolicy-v0``: the 27 walk parameters every 0.1 s from the 24-dim state (see gait_policy.py)."""

    def __init__(self, config: GaitPolicyConfig | None = None, *, world: World | None = None,
                 **overrides: Any) -> None:
        super().__init__(GaitPolicyTask(with_overrides(config, GaitPolicyConfig, overrides)), world)
