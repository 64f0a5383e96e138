"""Checks the real-worker gym tests (test_gym_envs.py) and the fake-world ones (test_gym_fake_world.py)
both make: the same behaviour asserted over either world."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from gym_bridge import GaitforgeVectorEnv


def check_next_step_autoreset(venv: GaitforgeVectorEnv) -> None:
    """Two WalkControl robots with ``max_episode_steps=3`` and NEXT_STEP autoreset: both truncate
    at step 3, the next step resets them (reward 0, no episode end), the one after is step 1."""
    assert venv.num_envs == 2 and venv.observation_space.shape == (2, 30)
    obs, _ = venv.reset(seed=1)
    assert obs.shape == (2, 30) and obs.dtype == np.float32
    zeros = np.zeros((2, 8), np.float32)
    for _k in range(3):
        obs, rew, term, trunc, info = venv.step(zeros)
    assert trunc.all() and not term.any() and info["_R1"].all()
    obs, rew, term, trunc, info = venv.step(zeros)  # NEXT_STEP: this step resets both
    assert (rew == 0).all() and not (term | trunc).any() and "R1" not in info
    obs, rew, term, trunc, info = venv.step(zeros)
    assert info["step"].tolist() == [1, 1]


def check_same_step_autoreset(venv: GaitforgeVectorEnv) -> dict:
    """One WalkControl robot with ``max_episode_steps=2`` and SAME_STEP autoreset: step 2 truncates
    and hands the final observation and info over in ``info``. Returns that step's info."""
    venv.reset(seed=0)
    venv.step(np.zeros((1, 8), np.float32))
    obs, rew, term, trunc, info = venv.step(np.zeros((1, 8), np.float32))
    assert trunc[0] and info["final_obs"][0].shape == (30,) and info["final_info"]["step"][0] == 2
    return info


def check_seeds_matter(env: gym.Env, steps: int) -> None:
    """Episodes of ``steps`` zero actions: seeds 1 and 2 differ (start and rewards), seed 1 twice is identical."""
    zero = np.zeros(env.action_space.shape, np.float32)

    def episode(seed: int) -> tuple[list[np.ndarray], list[float]]:
        obs, _ = env.reset(seed=seed)
        results = [env.step(zero) for _ in range(steps)]
        return [obs] + [r[0] for r in results], [float(r[1]) for r in results]

    one, two, again = episode(1), episode(2), episode(1)
    for a, b in zip(one[0], again[0]):
        np.testing.assert_array_equal(a, b)
    assert one[1] == again[1]
    assert not np.array_equal(one[0][0], two[0][0]) and one[1] != two[1]
