"""A failed robot costs its episode, not the run: the vector env's replacement logic over in-process fakes.

A :class:`FakePool` of :class:`~fakes.FakeWorld` robots stands in for the local and Ray pools
(tests/gym_bridge/test_gym_envs.py and test_ray_backend.py do the same with real processes).
"""

from __future__ import annotations

import numpy as np
import pytest
from fakes import FakeWorld

import gym_bridge
from control_protocol import RemoteError, WorkerDied, WorkerTimeout
from gym_bridge import WALK_CONTROL_ID
from gym_bridge.driver import is_robot_failure
from gym_bridge.task import World

pytestmark = [pytest.mark.fast, pytest.mark.filterwarnings("ignore:.*infinity.*:UserWarning")]

ACTIONS = np.zeros((2, 8), np.float32)


class FakePool:
    """Robots as fakes; ``replace`` gives a fresh fake, dead on arrival for the first ``dead_replacements``."""

    replaceable = True

    def __init__(self, num_robots: int, dead_replacements: int = 0) -> None:
        self.worlds: list[World] = [FakeWorld(f"w{i}") for i in range(num_robots)]
        self.replaced: list[int] = []
        self.dead_replacements = dead_replacements

    def replace(self, index: int) -> World:
        self.worlds[index].close()
        world = FakeWorld(f"w{index}-new{len(self.replaced)}")
        if self.dead_replacements > 0:
            self.dead_replacements -= 1
            world.kill()
        self.replaced.append(index)
        self.worlds[index] = world
        return world

    def close(self) -> None:
        for world in self.worlds:
            world.close()

    def fake(self, index: int) -> FakeWorld:
        world = self.worlds[index]
        assert isinstance(world, FakeWorld)
        return world


def _venv(pool: FakePool, **kwargs: object) -> gym_bridge.GaitforgeVectorEnv:
    entry = gym_bridge.TASKS[WALK_CONTROL_ID]
    config = gym_bridge.with_overrides(None, entry.config_cls, {"settle_s": 0.2, "max_episode_steps": 50})
    return gym_bridge.GaitforgeVectorEnv(entry.task_cls, config, 2, robots=pool, **kwargs)  # type: ignore[arg-type]


def test_a_dead_robot_is_replaced_and_its_episode_truncated() -> None:
    pool, twin_pool = FakePool(2), FakePool(2)
    venv, twin = _venv(pool), _venv(twin_pool)  # twin: the same run without the failure
    venv.reset(seed=3)
    twin.reset(seed=3)
    for _ in range(5):
        before, *_ = venv.step(ACTIONS)
        twin.step(ACTIONS)
    pool.fake(1).kill()
    obs, reward, terminated, truncated, info = venv.step(ACTIONS)
    twin_obs, twin_reward, *_ = twin.step(ACTIONS)
    assert pool.replaced == [1] and venv.robot_failures == 1
    assert truncated.tolist() == [False, True] and not terminated.any()
    assert reward[1] == 0.0 and np.array_equal(obs[1], before[1])  # its last good observation
    assert info["_robot_failed"].tolist() == [False, True] and "has exited" in info["robot_failed"][1]
    assert np.array_equal(obs[0], twin_obs[0]) and reward[0] == twin_reward[0]  # robot 0 never noticed
    assert [m for m, _ in pool.fake(1).calls] == ["Connect"]
    obs, reward, terminated, truncated, _ = venv.step(ACTIONS)  # NEXT_STEP: the new robot's first episode
    assert not truncated[1] and reward[1] == 0.0
    assert [m for m, _ in pool.fake(1).calls][:2] == ["Connect", "Reset"]
    for _ in range(3):
        venv.step(ACTIONS)
    venv.close()
    twin.close()


def test_same_step_autoreset_starts_the_replacement_at_once() -> None:
    pool = FakePool(2)
    venv = _venv(pool, autoreset_mode="SameStep")
    venv.reset(seed=0)
    before, *_ = venv.step(ACTIONS)
    pool.fake(0).kill()
    obs, reward, terminated, truncated, info = venv.step(ACTIONS)
    assert truncated.tolist() == [True, False] and reward[0] == 0.0
    assert np.array_equal(info["final_obs"][0], before[0]) and "has exited" in info["final_info"]["robot_failed"][0]
    assert [m for m, _ in pool.fake(0).calls][:2] == ["Connect", "Reset"]
    assert not np.array_equal(obs[0], before[0])
    venv.close()


def test_a_robot_failing_in_reset_is_replaced_and_reset() -> None:
    pool = FakePool(2)
    venv = _venv(pool)
    venv.reset(seed=0)
    pool.fake(1).kill()
    obs, info = venv.reset(seed=0)
    assert pool.replaced == [1] and obs.shape == (2, venv.single_observation_space.shape[0])
    assert info["_robot_failed"].tolist() == [False, True]
    venv.step(ACTIONS)
    venv.close()


def test_dead_replacements_are_retried_then_the_error_is_raised() -> None:
    pool = FakePool(2, dead_replacements=2)  # two dead on arrival, the third works
    venv = _venv(pool, max_failures_in_a_row=3)
    venv.reset(seed=0)
    pool.fake(1).kill()
    _, _, _, truncated, _ = venv.step(ACTIONS)
    assert truncated[1] and pool.replaced == [1, 1, 1] and venv.robot_failures == 3
    venv.close()

    pool = FakePool(2, dead_replacements=10)  # never comes back
    venv = _venv(pool, max_failures_in_a_row=2)
    venv.reset(seed=0)
    pool.fake(0).kill()
    with pytest.raises(WorkerDied) as err:
        venv.step(ACTIONS)
    assert err.value.robot_index == 0 and pool.replaced == [0, 0]
    venv.close()


def test_restart_failed_off_raises_at_the_first_failure() -> None:
    pool = FakePool(2)
    venv = _venv(pool, restart_failed=False)
    venv.reset(seed=0)
    pool.fake(1).kill()
    with pytest.raises(WorkerDied) as err:
        venv.step(ACTIONS)
    assert err.value.robot_index == 1 and pool.replaced == []
    venv.close()


def test_only_a_gone_robot_counts_as_a_failure() -> None:
    assert is_robot_failure(WorkerDied("exited")) and is_robot_failure(WorkerTimeout("no answer"))
    assert is_robot_failure(RemoteError("sim_error", "server vanished"))
    assert not is_robot_failure(RemoteError("bad_params", "offsets_deg has shape (3,)"))
    assert not is_robot_failure(RemoteError("not_connected", "call Connect first"))
