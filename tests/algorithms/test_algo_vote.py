"""Median-Q ensemble voting of Parallel DDPG (paper section 4.1)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from algorithms.parallel_ddpg import ParallelDDPG, ParallelDDPGConfig, median_q_vote

pytestmark = pytest.mark.fast


def test_median_of_three_per_robot() -> None:
    q = np.array([[1.0, 5.0, -3.0],
                  [3.0, 4.0, -1.0],
                  [2.0, 6.0, -2.0]])  # (K=3 members, n=3 robots)
    np.testing.assert_array_equal(median_q_vote(q), [2, 0, 2])


def test_even_k_takes_the_lower_median_and_k1_is_trivial() -> None:
    q = np.array([[4.0], [1.0], [3.0], [2.0]])  # sorted: 1 (m1), 2 (m3), 3 (m2), 4 (m0)
    assert median_q_vote(q).tolist() == [3]
    assert median_q_vote(np.array([[7.0, -7.0]])).tolist() == [0, 0]


def test_ties_break_by_member_index() -> None:
    assert median_q_vote(np.array([[1.0], [1.0], [1.0]])).tolist() == [1]
    assert median_q_vote(np.array([[0.0], [1.0], [1.0]])).tolist() == [1]


def test_vote_is_neither_max_nor_min() -> None:
    rng = np.random.default_rng(0)
    q = rng.standard_normal((5, 100))
    chosen = median_q_vote(q)
    picked = q[chosen, np.arange(100)]
    np.testing.assert_array_equal(picked, np.median(q, axis=0))  # odd K: exactly the median


def test_bad_shape_is_rejected() -> None:
    with pytest.raises(ValueError, match="shape"):
        median_q_vote(np.zeros(3))
    with pytest.raises(ValueError, match="shape"):
        median_q_vote(np.zeros((0, 2)))


@pytest.mark.parametrize("vote_q", ["own", "mean"])
def test_executed_action_is_the_median_scored_proposal(vote_q: str) -> None:
    env = gym.vector.SyncVectorEnv([lambda: gym.make("Pendulum-v1") for _ in range(2)])
    try:
        algo = ParallelDDPG(env, ParallelDDPGConfig(num_members=3, hidden_sizes=(16, 16), vote_q=vote_q), seed=3)
        obs = np.random.default_rng(1).uniform(-1, 1, (6, 3)).astype(np.float32)
        proposals, scores = algo.proposals_and_scores(obs)
        assert proposals.shape == (3, 6, 1) and scores.shape == (3, 6)
        # recompute the scores by hand from the networks
        s = torch.as_tensor(obs)
        with torch.no_grad():
            own = np.stack([m.critic(s, torch.as_tensor(proposals[j])).numpy() for j, m in enumerate(algo.members)])
            every = np.stack([[m.critic(s, torch.as_tensor(proposals[j])).numpy() for m in algo.members]
                              for j in range(3)])  # (proposal j, critic k, n)
        expected_scores = own if vote_q == "own" else every.mean(axis=1)
        np.testing.assert_allclose(scores, expected_scores, rtol=1e-5, atol=1e-6)
        action_norm = algo._propose(obs)
        chosen = median_q_vote(expected_scores)
        np.testing.assert_allclose(action_norm, proposals[chosen, np.arange(6)], rtol=1e-6)
        # predict = the voted action in env units ([-2, 2] torque), no noise when deterministic
        np.testing.assert_allclose(algo.predict(obs), 2.0 * action_norm, rtol=1e-5, atol=1e-6)
        assert algo.predict(obs[0]).shape == (1,)
    finally:
        env.close()


def test_members_are_distinct_networks() -> None:
    env = gym.make("Pendulum-v1")
    algo = ParallelDDPG(env, ParallelDDPGConfig(num_members=3, hidden_sizes=(16,)), seed=0)
    w = [m.actor.net[0].weight.detach().numpy() for m in algo.members]
    assert not np.allclose(w[0], w[1]) and not np.allclose(w[1], w[2])


def test_config_validation() -> None:
    with pytest.raises(ValueError, match="vote_q"):
        ParallelDDPGConfig(vote_q="max")
    with pytest.raises(ValueError, match="num_members"):
        ParallelDDPGConfig(num_members=0)
    with pytest.raises(ValueError, match="criterion"):
        ParallelDDPGConfig(criterion="always")
