"""VecStepper: one transition contract for single envs and every vector autoreset mode."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from algorithms.base import ActionScaler, VecStepper, config_from_dict
from algorithms.ddpg import DDPGConfig

pytestmark = pytest.mark.fast

EPISODE_LEN = 3


class CountingEnv(gym.Env):
    """obs = [t, episode number]; terminates after EPISODE_LEN steps; reward = t after the step."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def __init__(self) -> None:
        self.t = 0
        self.episode = -1

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.t = 0
        self.episode += 1
        return self._obs(), {}

    def _obs(self) -> np.ndarray:
        return np.array([self.t, self.episode], dtype=np.float32)

    def step(self, action):
        self.t += 1
        return self._obs(), float(self.t), self.t >= EPISODE_LEN, False, {}


def check_transitions(stepper: VecStepper, vec_steps: int) -> int:
    """Step, check each valid transition is a real successor; return the episodes finished."""
    n = stepper.num_envs
    finished = 0
    for _ in range(vec_steps):
        res = stepper.step(np.zeros((n, 1), dtype=np.float32))
        for i in np.flatnonzero(res.valid):
            t, ep = res.obs[i]
            t2, ep2 = res.next_obs[i]
            assert ep2 == ep and t2 == t + 1, (res.obs[i], res.next_obs[i])
            assert res.reward[i] == t2
            assert bool(res.terminated[i]) == (t2 == EPISODE_LEN)
        for i in np.flatnonzero(~res.valid):
            assert res.reward[i] == 0.0 and not res.terminated[i]
        finished += int(res.done.sum())
        assert np.all(stepper.obs[:, 0] < EPISODE_LEN)  # robots always act on a live episode
    return finished


@pytest.mark.parametrize("mode", list(gym.vector.AutoresetMode))
def test_vector_modes_give_true_transitions(mode: gym.vector.AutoresetMode) -> None:
    env = gym.vector.SyncVectorEnv([CountingEnv, CountingEnv], autoreset_mode=mode)
    try:
        stepper = VecStepper(env)
        stepper.reset(seed=0)
        if mode == gym.vector.AutoresetMode.NEXT_STEP:
            # the vector env hands back the final obs and resets on the next call (an invalid step)
            finished = 0
            for _ in range(4 * (EPISODE_LEN + 1)):
                res = stepper.step(np.zeros((2, 1), dtype=np.float32))
                for i in np.flatnonzero(res.valid):
                    assert res.next_obs[i, 0] == res.obs[i, 0] + 1
                finished += int(res.done.sum())
            assert finished == 2 * 4
        else:
            assert check_transitions(stepper, 4 * EPISODE_LEN) == 2 * 4
    finally:
        env.close()


def test_single_env_is_one_robot() -> None:
    env = CountingEnv()
    stepper = VecStepper(env)
    obs = stepper.reset(seed=1)
    assert obs.shape == (1, 2)
    assert check_transitions(stepper, 3 * EPISODE_LEN) == 3


def test_step_before_reset_is_an_error() -> None:
    with pytest.raises(RuntimeError, match="before reset"):
        VecStepper(CountingEnv()).step(np.zeros((1, 1)))


def test_action_scaler_roundtrip_and_bounds() -> None:
    space = gym.spaces.Box(np.array([-2.0, 0.0], np.float32), np.array([2.0, 10.0], np.float32), dtype=np.float32)
    sc = ActionScaler(space)
    np.testing.assert_allclose(sc.to_env(np.array([0.0, -1.0])), [0.0, 0.0])
    np.testing.assert_allclose(sc.to_env(np.array([5.0, 1.0])), [2.0, 10.0])  # clipped
    x = np.array([[0.3, -0.7]])
    np.testing.assert_allclose(sc.to_norm(sc.to_env(x)), x, atol=1e-6)
    with pytest.raises(ValueError, match="finite"):
        ActionScaler(gym.spaces.Box(-np.inf, np.inf, (2,), np.float32))
    with pytest.raises(TypeError, match="Box"):
        ActionScaler(gym.spaces.Discrete(3))


def test_config_from_dict_rejects_unknown_keys_and_restores_tuples() -> None:
    cfg = config_from_dict(DDPGConfig, {"hidden_sizes": [8, 8], "gamma": 0.9})
    assert cfg.hidden_sizes == (8, 8) and cfg.gamma == 0.9
    with pytest.raises(ValueError, match="unknown field"):
        config_from_dict(DDPGConfig, {"gama": 0.9})
