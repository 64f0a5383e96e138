"""The single-robot Gymnasium environments, with the paper's method names as well.

:class:`GaitParamsEnv` (``gaitforge/GaitParams-v0``) and :class:`WalkControlEnv`
(``gaitforge/WalkControl-v0``) take a config dataclass and/or keyword overrides::

    from gym_bridge import WalkControlConfig
    env = gymnasium.make("gaitforge/WalkControl-v0", config=WalkControlConfig(base="bias", max_episode_steps=200))
    env = gym_bridge.WalkControlEnv(base="bias", max_episode_steps=200)  # the same, without gymnasium.make

Keywords of ``gymnasium.make`` reach the config except Gymnasium's own (``max_episode_steps``,
``autoreset``, ``disable_env_checker``, ...): ``gymnasium.make(id, max_episode_steps=N)`` only
wraps the env in ``TimeLimit(N)`` and leaves the task's own limit (``WalkControlConfig.max_episode_steps``,
default 500) as it was, so pass that one inside ``config=``.

By default the first ``reset`` starts a server and an agent worker on localhost
(:class:`gym_bridge.launch.LocalStack`), stopped by ``close``; with ``worker_address``
it attaches to a running worker instead. Everything goes through the control protocol.

Paper names (Table 1): ``Connect()``, ``Reset()`` (= ``reset``), ``Step(action)``
(= ``step``), ``GetState()`` (the worker's raw state dict), ``GetReward()`` (the last
step's reward and its terms, computed here; ``GetReward(raw=True)``: the worker's raw
ingredients since the reset), ``Close()`` (= ``close``).
"""

from __future__ import annotations

from typing import Any, Generic, TypeVar

import gymnasium as gym
import numpy as np

from control_protocol import ControlClient
from gym_bridge.config import with_overrides
from gym_bridge.driver import run_one
from gym_bridge.gait_params import GaitParamsConfig, GaitParamsTask
from gym_bridge.launch import LocalStack
from gym_bridge.walk_control import WalkControlConfig, WalkControlTask

TaskT = TypeVar("TaskT", GaitParamsTask, WalkControlTask)

#: Seconds a Close request may take at shutdown.
_CLOSE_TIMEOUT_S = 5.0


class GaitforgeEnv(gym.Env, Generic[TaskT]):
    """One robot behind one worker; the task object decides spaces, calls and reward."""

    metadata = {"render_modes": []}

    def __init__(self, task: TaskT) -> None:
        super().__init__()
        self.task = task
        self.config = task.config
        self.observation_space = task.observation_space
        self.action_space = task.action_space
        self._stack: LocalStack | None = None
        self._client: ControlClient | None = None
        self.connect_info: dict[str, Any] | None = None

    @property
    def local_stack(self) -> LocalStack | None:
        """The server and worker this env started on localhost (None before Connect or when attached)."""
        return self._stack

    @property
    def client(self) -> ControlClient | None:
        """The control client of this env's worker (None before Connect and after close)."""
        return self._client

    # -- paper names --------------------------------------------------------------------------

    def Connect(self) -> dict[str, Any]:
        """Reach the worker (starting server + worker locally if no address was given) and connect
        its robot to the simulation. Returns the worker's Connect info. Idempotent."""
        if self.connect_info is not None:
            return self.connect_info
        cfg = self.config
        if cfg.worker_address is None:
            self._stack = LocalStack(1, robot_types=cfg.robot_type, seed=cfg.server_seed, reset_mode=cfg.reset_mode,
                                     server_args=cfg.server_args)
            endpoint = self._stack.endpoints[0]
            self._client = ControlClient(endpoint.address, timeout_s=cfg.request_timeout_s,
                                         is_alive=endpoint.is_alive)
        else:
            self._client = ControlClient(cfg.worker_address, timeout_s=cfg.request_timeout_s)
        self.connect_info = self._client.call("Connect", self.task.connect_params())
        self.task.on_connect(self.connect_info)
        return self.connect_info

    def Reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        return self.reset(seed=seed, options=options)

    def Step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        return self.step(action)

    def GetState(self) -> dict[str, Any]:
        """The worker's raw state (see :mod:`agent_client.worker`)."""
        return self._require_client().call("GetState")

    def GetReward(self, raw: bool = False) -> dict[str, Any]:
        """The last step's reward and terms; ``raw``: the worker's reward ingredients since the reset."""
        if raw:
            return self._require_client().call("GetReward")
        return dict(self.task.last_reward)

    def Close(self) -> None:
        self.close()

    # -- Gymnasium API ------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.Connect()
        return run_one(self._require_client(), self.task.reset_calls(self.np_random, options))

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        return run_one(self._require_client(), self.task.step_calls(action))

    def close(self) -> None:
        if self._client is not None:
            if self.connect_info is not None:
                try:
                    self._client.call("Close", {}, timeout_s=_CLOSE_TIMEOUT_S)
                except Exception:
                    pass
            self._client.close()
            self._client = None
        self.connect_info = None
        if self._stack is not None:
            self._stack.close()
            self._stack = None

    def _require_client(self) -> ControlClient:
        if self._client is None:
            self.Connect()
        assert self._client is not None
        return self._client


class GaitParamsEnv(GaitforgeEnv[GaitParamsTask]):
    """``gaitforge/GaitParams-v0``: one step = one walk with the given parameters (see gait_params.py)."""

    def __init__(self, config: GaitParamsConfig | None = None, **overrides: Any) -> None:
        super().__init__(GaitParamsTask(with_overrides(config, GaitParamsConfig, overrides)))


class WalkControlEnv(GaitforgeEnv[WalkControlTask]):
    """``gaitforge/WalkControl-v0``: per-cycle joint offsets, reward eq. 22 (see walk_control.py)."""

    def __init__(self, config: WalkControlConfig | None = None, **overrides: Any) -> None:
        super().__init__(WalkControlTask(with_overrides(config, WalkControlConfig, overrides)))
