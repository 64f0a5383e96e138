"""Every algorithm end to end on small stock envs: trains, learns a toy task, save -> load ->
continues, the same seed gives identical results, the callback can stop it.

RL algorithms run on Pendulum-v1 (single or SyncVectorEnv) and a one-step contextual bandit;
CMA-ES on a one-step episodic "parameter" task (a noisy quadratic), as on the gait-parameter task.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterator
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch

import algorithms
from algorithms import registry

NAMES = ["ddpg", "parallel_ddpg", "ppo", "a3c", "cmaes"]
BUDGET = {"ddpg": 500, "parallel_ddpg": 500, "ppo": 500, "a3c": 500, "cmaes": 60}
BANDIT_BUDGET = 1000
BANDIT_MAX_ERROR = 0.2  # under half the always-the-centre error
REQUIRED_METRICS = {"step": int, "episodes": int, "reward": float, "time_s": float}


class QuadraticParams(gym.Env):
    """One step per episode: the action is a 4-D parameter vector, reward = -|a - target|^2 + noise."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    action_space = gym.spaces.Box(-2.0, 2.0, (4,), np.float32)
    target = np.array([-1.0, -0.3, 0.4, 1.2])

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        return np.zeros(1, np.float32), {}

    def step(self, action):
        reward = -float(np.sum((np.asarray(action, dtype=np.float64) - self.target) ** 2))
        return np.zeros(1, np.float32), reward + 0.01 * float(self.np_random.standard_normal()), True, False, {}


class Bandit(gym.Env):
    """One-step contextual bandit: obs = a random 2-D target, reward = -|a - target|^2."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.goal = self.np_random.uniform(-0.8, 0.8, 2).astype(np.float32)
        return self.goal.copy(), {}

    def step(self, action):
        reward = -float(np.sum((np.asarray(action) - self.goal) ** 2))
        return self.goal.copy(), reward, True, False, {}


def small_config(name: str, **overrides: Any) -> Any:
    cls = registry.get(name)
    kw: dict[str, Any] = {}
    if name != "cmaes":
        kw["hidden_sizes"] = (32, 32)
    if name in ("ddpg", "parallel_ddpg"):
        kw.update(learning_starts=100, batch_size=32, buffer_size=2_000)
    if name == "parallel_ddpg":
        kw.update(num_members=3, excellent_size=500)
    if name == "ppo":
        kw.update(n_steps=64, minibatch_size=32, update_epochs=2)
    if name == "a3c":
        kw.update(deterministic=True, num_workers=2)
    kw.update(overrides)
    return cls.Config(**kw)


def make_env(name: str, kind: type[gym.Env] | None = None) -> Any:
    """The env each algorithm gets in these tests (A3C: a factory, one env per learner)."""
    if name == "cmaes":
        return gym.vector.SyncVectorEnv([QuadraticParams] * 3)
    if name == "a3c":
        return (lambda i: kind()) if kind is not None else (lambda i: gym.make("Pendulum-v1"))
    if name == "ddpg":
        return kind() if kind is not None else gym.make("Pendulum-v1")
    make = kind if kind is not None else (lambda: gym.make("Pendulum-v1"))
    return gym.vector.SyncVectorEnv([make, make])


@pytest.fixture
def built() -> Iterator[Callable[..., Any]]:
    """build(name, seed, config=None, kind=None) -> algorithm; every env is closed at teardown."""
    algos: list[Any] = []

    def build(name: str, seed: int = 0, config: Any = None, kind: type[gym.Env] | None = None, path: Any = None) -> Any:
        env = make_env(name, kind)
        cls = registry.get(name)
        if path is not None:
            algo = cls.load(path, env, config)
        else:
            algo = cls(env, config if config is not None else small_config(name), seed)
        algos.append(algo)
        return algo

    yield build
    for algo in algos:
        envs = [lr.env for lr in algo.learners] if hasattr(algo, "learners") else [algo.env]
        for env in envs:
            env.close()


def probe_obs(algo: Any) -> np.ndarray:
    dim = algo.obs_dim if hasattr(algo, "obs_dim") else 1
    return np.random.default_rng(99).uniform(-1, 1, (5, dim)).astype(np.float32)


def run(algo: Any, budget: int) -> list[dict[str, Any]]:
    log: list[dict[str, Any]] = []
    algo.learn(budget, callback=lambda m: log.append(dict(m)))
    return log


def counter(algo: Any) -> int:
    """The budget counter, through the runner's contract (CMA-ES: evaluations; the others: env steps)."""
    return algo.progress().budget_used


def fingerprint(algo: Any) -> list[float]:
    """A few numbers that change when anything learned changes."""
    if algo.name == "cmaes":
        sigma = float(algo.es.sigma) if algo.es is not None else float("nan")
        return algo.mean_norm().tolist() + [sigma]
    return algo.predict(probe_obs(algo)).astype(np.float64).ravel().tolist()


# ----------------------------------------------------------------------------- registry


def test_registry_knows_every_algorithm() -> None:
    assert registry.names() == sorted(NAMES)
    assert registry.get("parallel_ddpg") is algorithms.ParallelDDPG
    with pytest.raises(KeyError, match="known"):
        registry.get("sac")
    for name in NAMES:
        cls = registry.get(name)
        assert issubclass(cls, algorithms.Algorithm) and cls.name == name
        cls.Config()  # every field has a default


def test_paper_defaults() -> None:
    c = algorithms.ParallelDDPGConfig()
    assert c.hidden_sizes == (300, 300, 300)
    assert (c.actor_lr, c.critic_lr, c.gamma, c.tau) == (1e-4, 1e-3, 0.995, 0.01)
    assert algorithms.DDPGConfig().hidden_sizes == (300, 300, 300)


# ----------------------------------------------------------------------------- end to end


@pytest.mark.parametrize("name", NAMES)
def test_trains_end_to_end(name: str, built: Callable[..., Any]) -> None:
    algo = built(name)
    before = fingerprint(algo)
    log = run(algo, BUDGET[name])
    assert counter(algo) >= BUDGET[name]
    assert log, "the callback never ran"
    for m in log:
        for key, typ in REQUIRED_METRICS.items():
            assert isinstance(m[key], typ), (key, m[key])
        assert np.isfinite(m["reward"])
    assert [m["step"] for m in log] == sorted(m["step"] for m in log)
    assert fingerprint(algo) != before, "nothing was learned"
    best = algo.best()
    assert np.isfinite(best["score"]) and best["score"] >= max(m["reward"] for m in log) - 1e-9
    action = algo.predict(probe_obs(algo)[0])
    assert action.shape == (4,) if name == "cmaes" else (1,)
    # a learn() with an already reached budget does nothing
    n = counter(algo)
    algo.learn(BUDGET[name])
    assert counter(algo) == n


@pytest.mark.parametrize("name", NAMES)
def test_progress_reports_the_counters_and_results_the_runner_reads(name: str, built: Callable[..., Any],
                                                                    tmp_path) -> None:
    algo = built(name)
    fresh = algo.progress()
    assert (fresh.budget_used, fresh.num_timesteps, fresh.num_episodes) == (0, 0, 0)
    assert math.isnan(fresh.last_reward) and fresh.best_score == -math.inf
    log = run(algo, BUDGET[name])
    p = algo.progress()
    assert algo.progress_unit == ("episodes" if name == "cmaes" else "env_steps")
    assert p.budget_used == (p.num_episodes if name == "cmaes" else p.num_timesteps) >= BUDGET[name]
    assert p.num_episodes == log[-1]["episodes"] and p.last_reward == log[-1]["reward"]
    assert p.best_score == algo.best()["score"] == max(m["reward"] for m in log)
    if name == "cmaes":
        assert p.num_timesteps == algo.evaluations == p.num_episodes  # one env step per evaluation
    else:
        assert p.num_timesteps >= log[-1]["step"] and p.num_episodes == len(log)  # a report per episode
    path = tmp_path / "p.pt"
    algo.save(path)
    loaded = built(name, path=path).progress()
    assert dataclasses.replace(loaded, last_reward=p.last_reward) == p  # the latest reward is not checkpointed


@pytest.mark.parametrize("name", NAMES)
def test_same_seed_same_result(name: str, built: Callable[..., Any]) -> None:
    a, b, c = built(name, seed=5), built(name, seed=5), built(name, seed=6)
    log_a, log_b, _log_c = run(a, BUDGET[name]), run(b, BUDGET[name]), run(c, BUDGET[name])
    assert [m["reward"] for m in log_a] == [m["reward"] for m in log_b]
    assert fingerprint(a) == fingerprint(b)
    assert fingerprint(a) != fingerprint(c)


@pytest.mark.parametrize("name", NAMES)
def test_save_load_continues(name: str, built: Callable[..., Any], tmp_path) -> None:
    algo = built(name, seed=1)
    log = run(algo, BUDGET[name])
    path = tmp_path / f"{name}.pt"
    algo.save(path)
    assert not (tmp_path / f"{name}.pt.tmp").exists()
    payload = torch.load(path, weights_only=True)  # no pickled objects in the checkpoint
    assert payload["algorithm"] == name

    first, second = built(name, path=path), built(name, path=path)
    assert counter(first) == counter(algo)
    assert fingerprint(first) == fingerprint(algo)
    assert first.best()["score"] == algo.best()["score"]
    # resuming continues the counters, and does so reproducibly
    log_1, log_2 = run(first, 2 * BUDGET[name]), run(second, 2 * BUDGET[name])
    assert counter(first) >= 2 * BUDGET[name]
    assert log_1 and log_1[0]["episodes"] > log[-1]["episodes"]
    assert log_1[0]["step"] > counter(algo)
    assert [m["reward"] for m in log_1] == [m["reward"] for m in log_2]
    assert fingerprint(first) == fingerprint(second)


def test_load_checks_algorithm_and_shapes(built: Callable[..., Any], tmp_path) -> None:
    ddpg = built("ddpg")
    path = tmp_path / "ddpg.pt"
    ddpg.save(path)
    with pytest.raises(ValueError, match="'ddpg', not 'ppo'"):
        registry.get("ppo").load(path, gym.make("Pendulum-v1"))
    pddpg = built("parallel_ddpg")
    path2 = tmp_path / "pddpg.pt"
    pddpg.save(path2)
    with pytest.raises(ValueError, match="members"):
        built("parallel_ddpg", config=small_config("parallel_ddpg", num_members=2), path=path2)
    garbage = tmp_path / "garbage.pt"
    torch.save({"hello": 1}, garbage)
    with pytest.raises(ValueError, match="not a gaitforge"):
        registry.get("ddpg").load(garbage, gym.make("Pendulum-v1"))


@pytest.mark.parametrize("name", NAMES)
def test_callback_false_stops_early(name: str, built: Callable[..., Any]) -> None:
    algo = built(name)
    calls: list[int] = []

    def stop(m: dict[str, Any]) -> bool:
        calls.append(m["step"])
        return False

    algo.learn(100 * BUDGET[name], callback=stop)
    # it stops after the step that ended the episode (robots finishing in that same step are
    # still reported), so every call saw the same step counter
    assert calls and len(set(calls)) == 1
    assert counter(algo) < 100 * BUDGET[name]


# ----------------------------------------------------------------------------- learning


@pytest.mark.parametrize("name", ["ddpg", "parallel_ddpg", "ppo", "a3c"])
def test_rl_learns_a_contextual_bandit(name: str, built: Callable[..., Any]) -> None:
    overrides: dict[str, Any] = {}
    if name == "ppo":
        overrides = {"n_steps": 32, "learning_rate": 1e-3}
    if name == "a3c":
        overrides = {"n_steps": 5, "learning_rate": 1e-3}
    algo = built(name, config=small_config(name, **overrides), kind=Bandit)
    rewards = [m["reward"] for m in run(algo, BANDIT_BUDGET)]
    assert np.mean(rewards[:50]) < -0.7  # random actions score about -1.1
    goals = np.random.default_rng(7).uniform(-0.8, 0.8, (200, 2)).astype(np.float32)
    error = float(np.mean(np.sum((algo.predict(goals) - goals) ** 2, axis=1)))
    # always answering the centre would score 0.43
    assert error < BANDIT_MAX_ERROR, error


def test_ddpg_action_l2_pulls_the_actor_towards_action_0(built: Callable[..., Any]) -> None:
    """Reward -|a - g|^2: the actor loss |a - g|^2 / m + action_l2 |a|^2 (m = mean|Q|) has its optimum at
    a = g / (1 + action_l2 m): the actor still points at the goal, shrunk towards 0 (eq. 7 alone: a ~ g)."""
    algo = built("ddpg", config=small_config("ddpg", action_l2=10.0), kind=Bandit)
    run(algo, BANDIT_BUDGET)
    goals = np.random.default_rng(7).uniform(-0.8, 0.8, (200, 2)).astype(np.float32)
    actions = algo.predict(goals)
    shrink = float(np.sum(actions * goals) / np.sum(goals * goals))  # least squares a ~ shrink * g
    assert 0.1 < shrink < 0.5, shrink  # action_l2 = 0 learns shrink ~0.86 here
    assert float(np.mean(np.sum((actions - shrink * goals) ** 2, axis=1))) < 0.01  # along the goal


def test_cmaes_finds_the_optimum_of_the_parameter_task(built: Callable[..., Any]) -> None:
    algo = built("cmaes")
    log = run(algo, 400)
    assert log[0]["generation"] == 1 and log[-1]["generation"] == len(log)
    assert algo.best()["score"] > -0.05 > log[0]["reward"]
    np.testing.assert_allclose(algo.best()["params"], QuadraticParams.target, atol=0.2)
    np.testing.assert_allclose(algo.mean_params(), QuadraticParams.target, atol=0.2)


def test_cmaes_starts_at_x0_and_works_on_a_single_env() -> None:
    x0 = (0.5, 0.5, 0.5, 0.5)
    env = QuadraticParams()
    algo = registry.get("cmaes")(env, algorithms.CMAESConfig(x0=x0, sigma0=0.1, popsize=6), seed=0)
    np.testing.assert_allclose(algo.mean_params(), x0, atol=1e-6)
    log = run(algo, 12)
    assert algo.evaluations == 12 and len(log) == 2
    with pytest.raises(ValueError, match="x0"):
        registry.get("cmaes")(env, algorithms.CMAESConfig(x0=(0.0, 1.0)), seed=0)


def test_cmaes_evaluates_its_start_point_first_so_the_best_is_never_worse() -> None:
    x0 = (0.3, -0.2, 0.1, 0.4)
    env = QuadraticParams()
    algo = registry.get("cmaes")(env, algorithms.CMAESConfig(x0=x0, sigma0=0.5, popsize=6), seed=0)
    run(algo, 6)
    first_generation = algo.scaler.to_env(algo._history_x[0])
    assert np.abs(first_generation - np.asarray(x0)).max(axis=1).min() < 1e-6  # float32 actions
    start_reward = float(env.step(np.asarray(x0, np.float32))[1])
    assert algo.best()["score"] >= start_reward - 0.05  # the env adds 0.01-sigma noise
    off = registry.get("cmaes")(QuadraticParams(), algorithms.CMAESConfig(x0=x0, sigma0=0.5, popsize=6,
                                                                          evaluate_start=False), seed=0)
    run(off, 6)
    assert np.abs(off.scaler.to_env(off._history_x[0]) - np.asarray(x0)).max(axis=1).min() > 1e-6


class StartObsParams(QuadraticParams):
    """Like QuadraticParams but the observation is a start point in action units (as GaitParams-v0)."""

    observation_space = gym.spaces.Box(-2.0, 2.0, (4,), np.float32)
    start = np.array([1.0, -1.0, 0.5, 0.0], np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        return self.start.copy(), {}

    def step(self, action):
        _, reward, terminated, truncated, info = super().step(action)
        return self.start.copy(), reward, terminated, truncated, info


def test_cmaes_starts_from_the_observation_by_default(tmp_path) -> None:
    env = gym.vector.SyncVectorEnv([StartObsParams] * 2)
    try:
        algo = registry.get("cmaes")(env, algorithms.CMAESConfig(sigma0=1e-3), seed=0)
        assert algo.es is None  # nothing started before learn
        log = run(algo, 1)
        assert len(log) == 1 and algo.evaluations == algo.popsize
        np.testing.assert_allclose(algo.mean_params(), StartObsParams.start, atol=0.02)
        algo.save(tmp_path / "c.pt")
        again = registry.get("cmaes").load(tmp_path / "c.pt", env)
        np.testing.assert_allclose(again.mean_params(), algo.mean_params())
        centre = registry.get("cmaes")(env, algorithms.CMAESConfig(start_from_obs=False, sigma0=1e-3), seed=0)
        run(centre, 1)
        np.testing.assert_allclose(centre.mean_params(), 0.0, atol=0.02)
    finally:
        env.close()


def test_parallel_ddpg_fills_the_excellent_pool(built: Callable[..., Any]) -> None:
    algo = built("parallel_ddpg", config=small_config("parallel_ddpg", alpha=0.5), kind=Bandit)
    log = run(algo, 400)
    replay = algo.replay
    assert len(replay.common) == 400
    assert 0 < len(replay.excellent) < 400  # best-so-far episodes only
    assert replay.excellent_episodes == sum(m["excellent"] for m in log)
    assert replay.sampled["excellent"] > 0 and replay.sampled["common"] > 0


def test_a3c_threads_train_every_learner(built: Callable[..., Any]) -> None:
    algo = built("a3c", config=small_config("a3c", deterministic=False, num_workers=3))
    log = run(algo, 1300)
    assert algo.num_timesteps >= 1300
    assert {m["robot"] for m in log} == {0, 1, 2}  # each learner finished episodes on its own robot
    assert algo.updates >= 1300 // algo.config.n_steps


class OpaqueVectorEnv(gym.vector.VectorEnv):
    num_envs = 2


def test_a3c_accepts_the_runners_env_forms() -> None:
    from algorithms.a3c import resolve_envs

    vec = gym.vector.SyncVectorEnv([lambda: gym.make("Pendulum-v1")] * 2)
    try:
        assert len(resolve_envs(vec, 5)) == 2
        assert len(resolve_envs(lambda i: gym.make("Pendulum-v1"), 3)) == 3
        assert len(resolve_envs(gym.make("Pendulum-v1"), 3)) == 1
        with pytest.raises(TypeError, match="factory"):
            resolve_envs(OpaqueVectorEnv(), 2)  # sub-envs out of reach (e.g. another process)
    finally:
        vec.close()


class FlakyParams(QuadraticParams):
    """QuadraticParams whose step raises while ``fail`` is set (a worker dying mid-generation)."""

    fail = False

    def step(self, action):
        if FlakyParams.fail:
            raise RuntimeError("worker died")
        return super().step(action)


def test_cmaes_env_failure_mid_generation_loses_nothing() -> None:
    config = algorithms.CMAESConfig(popsize=6)
    plain = registry.get("cmaes")(QuadraticParams(), config, seed=3)
    run(plain, 18)
    flaky = registry.get("cmaes")(FlakyParams(), config, seed=3)
    run(flaky, 6)
    FlakyParams.fail = True
    try:
        with pytest.raises(RuntimeError, match="worker died"):
            flaky.learn(12)
    finally:
        FlakyParams.fail = False
    assert flaky.evaluations == 6 and flaky.generations == 1
    run(flaky, 18)
    assert flaky.evaluations == plain.evaluations == 18
    np.testing.assert_array_equal(np.stack(flaky._history_x), np.stack(plain._history_x))
    np.testing.assert_array_equal(flaky.mean_norm(), plain.mean_norm())


def test_ddpg_episode_end_schedule_does_the_same_updates_later(built: Callable[..., Any]) -> None:
    per_step = built("parallel_ddpg", config=small_config("parallel_ddpg", update_at="step"))
    at_end = built("parallel_ddpg", config=small_config("parallel_ddpg", update_at="episode_end"))
    run(per_step, 300)  # 150 vector steps: Pendulum's 200-step episodes are still running
    run(at_end, 300)
    assert per_step.updates == 3 * (300 - 100) // 2 + 3  # K=3 members, from learning_starts on
    assert at_end.updates == 0
    log_step, log_end = run(per_step, 400), run(at_end, 400)  # both robots finish at step 400
    assert at_end.updates == per_step.updates
    assert [m["updates"] for m in log_end] == [m["updates"] for m in log_step]


class ActionLog(Bandit):
    """The bandit, keeping every action it is given."""

    actions: list[np.ndarray] = []

    def step(self, action):
        ActionLog.actions.append(np.asarray(action, dtype=np.float64).copy())
        return super().step(action)


@pytest.mark.parametrize("warmup, std", [("uniform", 0.1), ("gaussian", 0.02), ("gaussian", 0.3)])
def test_ddpg_warmup_actions_are_uniform_or_a_gaussian_around_action_0(warmup: str, std: float,
                                                                        built: Callable[..., Any]) -> None:
    ActionLog.actions = []
    algo = built("ddpg", config=small_config("ddpg", warmup=warmup, warmup_std=std, learning_starts=1000), kind=ActionLog)
    run(algo, 400)
    a = np.stack(ActionLog.actions)
    assert a.shape == (400, 2) and algo.updates == 0  # all warm-up
    if warmup == "uniform":
        assert a.min() < -0.95 and a.max() > 0.95 and abs(a.std() - 1 / math.sqrt(3)) < 0.05
    else:  # N(0, std^2): a walk whose action 0 works is not thrown about at full scale
        assert abs(a.mean()) < 0.2 * std and abs(a.std() - std) < 0.1 * std and np.abs(a).max() < 5 * std


def test_ddpg_rejects_an_unknown_warmup_or_a_negative_std() -> None:
    with pytest.raises(ValueError, match="warmup"):
        algorithms.DDPGConfig(warmup="random")
    with pytest.raises(ValueError, match="noise_std"):
        algorithms.DDPGConfig(noise_std=-0.1)
    with pytest.raises(ValueError, match="warmup_std"):
        algorithms.ParallelDDPGConfig(warmup_std=float("nan"))


def test_untrained_ddpg_actor_is_near_action_0(built: Callable[..., Any]) -> None:
    """The actor's output layer starts near zero, so an untrained policy leaves a working base (the walk) alone."""
    algo = built("ddpg", config=algorithms.DDPGConfig(), kind=Bandit)
    algo.obs_norm.update(np.random.default_rng(1).normal(0.0, 3.0, (100, algo.obs_dim)))
    obs = np.random.default_rng(2).normal(0.0, 3.0, (200, algo.obs_dim)).astype(np.float32)
    assert np.abs(algo.scaler.to_norm(algo.predict(obs))).max() < 0.05


def test_cmaes_eval_repeats_average_and_count_every_walk() -> None:
    env = gym.vector.SyncVectorEnv([QuadraticParams] * 4)
    try:
        algo = registry.get("cmaes")(env, algorithms.CMAESConfig(popsize=5, eval_repeats=3), seed=0)
        log = run(algo, 1)
        assert algo.evaluations == 15 and len(log) == 1  # 5 candidates x 3 walks, in batches of 4
        # the averaged reward of each candidate is close to its noise-free value
        x = algo._history_x[0]
        exact = -np.sum((algo.scaler.to_env(x).astype(np.float64) - QuadraticParams.target) ** 2, axis=1)
        np.testing.assert_allclose(-algo._history_f[0], exact, atol=0.03)
    finally:
        env.close()


class NaNAfter(Bandit):
    """A bandit whose fourth step returns a NaN reward (a broken simulator)."""

    def __init__(self) -> None:
        self.calls = 0

    def step(self, action):
        self.calls += 1
        obs, reward, terminated, truncated, info = super().step(action)
        return obs, (float("nan") if self.calls == 4 else reward), terminated, truncated, info


@pytest.mark.parametrize("name", ["ddpg", "parallel_ddpg", "ppo"])
def test_non_finite_env_output_is_a_clear_error_and_nothing_is_stored(name: str) -> None:
    env = NaNAfter() if name == "ddpg" else gym.vector.SyncVectorEnv([NaNAfter])
    algo = registry.get(name)(env, small_config(name), seed=0)
    with pytest.raises(FloatingPointError, match="non-finite reward"):
        algo.learn(100)
    assert algo.num_timesteps == 3
    if name != "ppo":
        pool = algo.replay.common if name == "parallel_ddpg" else algo.replay
        assert len(pool) == 3 and np.all(np.isfinite(pool.reward[:3]))


def test_cmaes_non_finite_reward_rewinds_the_generation() -> None:
    class NaNParams(QuadraticParams):
        def step(self, action):
            return np.zeros(1, np.float32), float("nan"), True, False, {}

    algo = registry.get("cmaes")(NaNParams(), algorithms.CMAESConfig(popsize=4), seed=0)
    with pytest.raises(FloatingPointError, match="non-finite"):
        algo.learn(8)
    assert algo.evaluations == 0 and algo.generations == 0
