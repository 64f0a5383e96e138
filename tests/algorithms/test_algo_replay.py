"""Replay: uniform ring buffer, the screening unit's routing, alpha sampling, fixed capacities."""

from __future__ import annotations

import numpy as np
import pytest

from algorithms.replay import ExcellenceCriterion, HeterogeneousReplay, UniformReplay

pytestmark = pytest.mark.fast

OBS_DIM, ACT_DIM = 3, 2


def transitions(n: int, reward: float | np.ndarray, tag: float = 0.0) -> tuple[np.ndarray, ...]:
    """n transitions whose obs[:, 0] carries ``tag`` (to tell them apart) and the given rewards."""
    obs = np.zeros((n, OBS_DIM), dtype=np.float32)
    obs[:, 0] = tag
    obs[:, 1] = np.arange(n)
    act = np.full((n, ACT_DIM), 0.5, dtype=np.float32)
    rew = np.broadcast_to(np.asarray(reward, dtype=np.float32), (n,)).copy()
    return obs, act, rew, obs + 1.0, np.zeros(n, dtype=np.float32)


def run_episode(replay: HeterogeneousReplay, env_index: int, rewards: list[float], tag: float) -> bool:
    """Feed one robot's episode step by step (as the algorithms do) and close it."""
    for t, r in enumerate(rewards):
        obs, act, rew, nxt, term = transitions(1, r, tag)
        obs[:, 1] = t
        replay.add(obs, act, rew, nxt, term, env_indices=np.array([env_index]))
    return replay.end_episode(env_index)


def make_hetero(common: int = 1000, excellent: int = 1000, alpha: float = 0.5, num_envs: int = 2,
                criterion: ExcellenceCriterion | None = None) -> HeterogeneousReplay:
    return HeterogeneousReplay(common, excellent, OBS_DIM, ACT_DIM, num_envs, alpha,
                               criterion or ExcellenceCriterion("best_so_far"))


# ----------------------------------------------------------------------------- uniform


def test_uniform_ring_buffer_keeps_newest_at_fixed_capacity() -> None:
    buf = UniformReplay(10, OBS_DIM, ACT_DIM)
    for k in range(5):
        buf.add(*transitions(5, float(k), tag=float(k)))
    assert len(buf) == 10
    assert buf.total_added == 25
    assert sorted(set(buf.obs[:, 0].tolist())) == [3.0, 4.0]  # only the last two chunks survive


def test_uniform_add_more_than_capacity_at_once() -> None:
    buf = UniformReplay(4, OBS_DIM, ACT_DIM)
    obs, act, rew, nxt, term = transitions(7, np.arange(7, dtype=np.float32))
    buf.add(obs, act, rew, nxt, term)
    assert len(buf) == 4
    assert sorted(buf.reward.tolist()) == [3.0, 4.0, 5.0, 6.0]


def test_uniform_sample_shapes_and_empty_error() -> None:
    buf = UniformReplay(8, OBS_DIM, ACT_DIM)
    rng = np.random.default_rng(0)
    with pytest.raises(RuntimeError, match="empty"):
        buf.sample(4, rng)
    buf.add(*transitions(3, 1.0))
    b = buf.sample(16, rng)
    assert b.obs.shape == (16, OBS_DIM) and b.action.shape == (16, ACT_DIM)
    assert b.reward.shape == (16,) and b.next_obs.shape == (16, OBS_DIM) and b.terminated.shape == (16,)
    assert b.obs.dtype == np.float32


def test_uniform_state_roundtrip() -> None:
    buf = UniformReplay(6, OBS_DIM, ACT_DIM)
    buf.add(*transitions(9, np.arange(9, dtype=np.float32)))
    other = UniformReplay(6, OBS_DIM, ACT_DIM)
    other.load_state_dict(buf.state_dict())
    assert other.pos == buf.pos and len(other) == len(buf)
    np.testing.assert_array_equal(other.reward, buf.reward)
    wrong = UniformReplay(5, OBS_DIM, ACT_DIM)
    with pytest.raises(ValueError, match="capacity"):
        wrong.load_state_dict(buf.state_dict())


# ----------------------------------------------------------------------------- routing


def test_every_transition_goes_to_common_and_only_better_episodes_to_excellent() -> None:
    replay = make_hetero()
    assert run_episode(replay, 0, [1.0, 1.0, 1.0], tag=1.0) is True  # first episode: best so far
    assert len(replay.common) == 3 and len(replay.excellent) == 3
    # per-step reward 0.5 < 1.0: common only, although its return (5.0) is larger
    assert run_episode(replay, 1, [0.5] * 10, tag=2.0) is False
    assert len(replay.common) == 13 and len(replay.excellent) == 3
    # equal is not better
    assert run_episode(replay, 0, [1.0, 1.0], tag=3.0) is False
    assert run_episode(replay, 1, [2.0, 2.0], tag=4.0) is True
    assert len(replay.excellent) == 5
    assert sorted(set(replay.excellent.obs[: len(replay.excellent), 0].tolist())) == [1.0, 4.0]
    assert replay.excellent_episodes == 2


def test_screening_unit_keeps_robots_episodes_apart() -> None:
    replay = make_hetero(num_envs=2)
    # interleaved steps of two robots: robot 0 good, robot 1 bad
    for _t in range(4):
        for i, (r, tag) in enumerate([(1.0, 10.0), (-1.0, 20.0)]):
            obs, act, rew, nxt, term = transitions(1, r, tag)
            replay.add(obs, act, rew, nxt, term, env_indices=np.array([i]))
    assert replay.end_episode(1) is True  # the first closed episode is the best so far...
    assert replay.end_episode(0) is True  # ...and robot 0's (1.0 per step) beats it
    excellent_tags = replay.excellent.obs[: len(replay.excellent), 0]
    assert np.sum(excellent_tags == 10.0) == 4 and np.sum(excellent_tags == 20.0) == 4
    assert replay.end_episode(0) is False  # nothing open any more


def test_batch_add_routes_rows_to_their_robots() -> None:
    replay = make_hetero(num_envs=3)
    obs, act, rew, nxt, term = transitions(2, np.array([5.0, -5.0], dtype=np.float32))
    replay.add(obs, act, rew, nxt, term, env_indices=np.array([2, 0]))
    assert replay.end_episode(2) is True
    assert replay.excellent.reward[0] == 5.0
    assert replay.end_episode(0) is False and replay.end_episode(1) is False


def test_pools_have_fixed_capacities() -> None:
    replay = make_hetero(common=50, excellent=20)
    for k in range(30):  # ever better episodes: all excellent
        run_episode(replay, k % 2, [float(k)] * 7, tag=float(k))
    assert len(replay.common) == 50 and len(replay.excellent) == 20
    assert replay.excellent_episodes == 30
    newest = replay.excellent.obs[: len(replay.excellent), 0]
    assert newest.min() >= 27.0  # FIFO: the oldest excellent episodes were dropped


def test_top_quantile_criterion() -> None:
    crit = ExcellenceCriterion("top_quantile", quantile=0.5, window=4)
    assert crit(0.0) is True  # nothing to compare with yet
    assert crit(-1.0) is False
    assert crit(5.0) is True
    assert crit(0.0) is True  # median of [0, -1, 5] is 0
    with pytest.raises(ValueError):
        ExcellenceCriterion("best_ever")


def test_margin_makes_best_so_far_stricter() -> None:
    crit = ExcellenceCriterion("best_so_far", margin=0.5)
    assert crit(1.0) is True
    assert crit(1.4) is False
    assert crit(2.0) is True


# ----------------------------------------------------------------------------- alpha sampling


def filled_replay(alpha: float) -> HeterogeneousReplay:
    replay = make_hetero(alpha=alpha)
    run_episode(replay, 0, [1.0] * 20, tag=1.0)  # excellent (and common)
    run_episode(replay, 1, [-1.0] * 80, tag=2.0)  # common only
    return replay


@pytest.mark.parametrize("alpha", [0.0, 0.3, 0.8, 1.0])
def test_alpha_sets_the_excellent_sampling_frequency(alpha: float) -> None:
    replay = filled_replay(alpha)
    rng = np.random.default_rng(123)
    n = 4000
    sources = [replay.sample(8, rng).source for _ in range(n)]
    frac = sources.count("excellent") / n
    # binomial std <= 0.008 for n = 4000: 4 sigma
    assert abs(frac - alpha) < 0.032, frac
    assert replay.sampled["excellent"] + replay.sampled["common"] == n


def test_batches_come_from_the_pool_they_name() -> None:
    replay = filled_replay(0.5)
    rng = np.random.default_rng(1)
    seen_common_only = False
    for _ in range(200):
        b = replay.sample(32, rng)
        tags = set(b.obs[:, 0].tolist())
        if b.source == "excellent":
            assert tags == {1.0}
        else:
            seen_common_only |= 2.0 in tags
    assert seen_common_only


def test_empty_excellent_pool_falls_back_to_common() -> None:
    replay = make_hetero(alpha=1.0)
    obs, act, rew, nxt, term = transitions(2, 1.0)
    replay.add(obs, act, rew, nxt, term)  # episode still open: nothing excellent yet
    rng = np.random.default_rng(0)
    assert {replay.sample(4, rng).source for _ in range(20)} == {"common"}


def test_invalid_alpha_is_rejected() -> None:
    with pytest.raises(ValueError, match="alpha"):
        make_hetero(alpha=1.5)


def test_hetero_state_roundtrip_keeps_open_episodes() -> None:
    replay = filled_replay(0.3)
    obs, act, rew, nxt, term = transitions(3, 9.0, tag=7.0)
    replay.add(obs, act, rew, nxt, term, env_indices=np.array([0, 1, 0]))
    other = make_hetero(alpha=0.3)
    other.load_state_dict(replay.state_dict())
    assert len(other.common) == len(replay.common) and len(other.excellent) == len(replay.excellent)
    assert other.criterion.best_score == replay.criterion.best_score
    # the open episodes survived: closing robot 0's (9.0 per step) sends 2 transitions to excellent
    assert other.end_episode(0) is True
    assert len(other.excellent) == len(replay.excellent) + 2
