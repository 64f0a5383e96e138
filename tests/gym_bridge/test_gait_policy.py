"""``gaitforge/GaitPolicy-v0``, the paper's literal setting: the 27 walk parameters from the 24-dim state.

Over the in-process fake world (fast): spaces, check_env, determinism per seed, every reward
term in ``info``, action 0 = the base set in the Reset and Step messages, the offset mapping,
falls and the time limit, the registry. Over a real worker: action 0 walks as the base walk,
a fall ends the episode, and seeds change the episode.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from fakes import FakeWorld
from gymnasium.utils.env_checker import check_env
from helpers_gym import check_seeds_matter

import gym_bridge
from gym_bridge import GAIT_POLICY_ID, TASKS, UT_OPTIMIZED_PARAMS, GaitPolicyConfig, GaitPolicyEnv
from gym_bridge.gait_policy import OBS_LAYOUT, OBS_SIZE, GaitPolicyTask
from gym_bridge.walk_control import walk_params_message
from walk_engine import load_params
from walk_engine.params import param_bounds

pytestmark = pytest.mark.filterwarnings("ignore:.*infinity.*:UserWarning")
fast = pytest.mark.fast

ZERO = np.zeros(len(UT_OPTIMIZED_PARAMS), np.float32)


def _fake_env(**settings: object) -> tuple[GaitPolicyEnv, FakeWorld]:
    world = FakeWorld()
    return GaitPolicyEnv(world=world, settle_s=0.2, **settings), world


def _rollout(env: gym.Env, seed: int, actions: np.ndarray) -> tuple[list[np.ndarray], list[float], list[dict]]:
    obs, _ = env.reset(seed=seed)
    observations, rewards, infos = [obs], [], []
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        observations.append(obs)
        rewards.append(float(reward))
        infos.append(info)
        if terminated or truncated:
            break
    return observations, rewards, infos


@fast
def test_spaces_and_the_documented_layout() -> None:
    env, _ = _fake_env()
    assert env.action_space.shape == (27,) and env.action_space.dtype == np.float32
    assert env.observation_space.shape == (24,) == (OBS_SIZE,) and env.observation_space.dtype == np.float32
    covered = sorted(i for s in OBS_LAYOUT.values() for i in range(*s.indices(OBS_SIZE)))
    assert covered == list(range(OBS_SIZE))  # every entry named once
    obs, _ = env.reset(seed=0)
    assert obs.shape == (24,) and obs[OBS_LAYOUT["command_mps"]][0] == pytest.approx(env.config.command_speed_mps)
    assert np.linalg.norm(obs[OBS_LAYOUT["phase"]]) == pytest.approx(1.0, abs=1e-6)
    assert env.max_episode_steps == 100 and env.config.cycles_per_step == 5  # the paper's 10 s walk


@fast
def test_check_env_over_the_fake() -> None:
    env = gym_bridge.make_env(GAIT_POLICY_ID, world=FakeWorld(), settle_s=0.2)
    try:
        check_env(env.unwrapped, skip_render_check=True)
    finally:
        env.close()


@fast
def test_action_zero_sends_exactly_the_base_set() -> None:
    env, world = _fake_env()
    base = load_params().for_type(0)
    env.reset(seed=0)
    env.step(ZERO)
    resets = [p for m, p in world.calls if m == "Reset"]
    steps_with_params = [p for m, p in world.calls if m == "Step" and "walk_params" in p]
    assert resets[-1]["walk_params"] == walk_params_message(base)  # the complete base set, pinned
    assert steps_with_params[-1]["walk_params"] == {name: getattr(base, name) for name in UT_OPTIMIZED_PARAMS}
    # one set per env step, in its first request; the rest of the step's cycles keep it
    assert sum("walk_params" in p for m, p in world.calls[-env.config.cycles_per_step:] if m == "Step") == 1


@fast
def test_the_action_is_an_offset_around_the_base_scaled_per_parameter() -> None:
    task = GaitPolicyTask(GaitPolicyConfig(action_scale=0.2))
    lo, hi = param_bounds(UT_OPTIMIZED_PARAMS)
    a = np.linspace(-1.0, 1.0, 27)
    values = np.array(list(task.walk_params(a).values()))
    expected = np.clip(task.base_values + 0.2 * a * (hi - lo) / 2.0, lo, hi)
    np.testing.assert_allclose(values, expected)
    k = UT_OPTIMIZED_PARAMS.index("phase_length")
    one = np.zeros(27)
    one[k] = 1.0
    assert task.walk_params(one)["phase_length"] == pytest.approx(task.base_values[k] + 0.2 * (0.45 - 0.03) / 2)
    assert task.walk_params(np.full(27, 50.0)) == task.walk_params(np.ones(27))  # clipped to [-1, 1]
    with pytest.raises(ValueError, match="shape"):
        task.walk_params(np.zeros(8))
    with pytest.raises(ValueError, match="finite"):
        task.walk_params(np.full(27, np.nan))
    # a base value outside the optimisation bounds: action 0 still sends it unchanged
    outside = GaitPolicyTask(GaitPolicyConfig(walk_params={"step_height": 130.0}))
    assert outside.walk_params(np.zeros(27))["step_height"] == 130.0
    assert outside.walk_params(np.ones(27))["step_height"] == 130.0  # clipped to [lo, base]


@fast
def test_deterministic_per_seed_and_every_reward_term_in_info() -> None:
    actions = np.random.default_rng(2).uniform(-0.5, 0.5, (12, 27)).astype(np.float32)
    obs_a, rew_a, infos = _rollout(_fake_env()[0], 3, actions)
    obs_b, rew_b, _ = _rollout(_fake_env()[0], 3, actions)
    obs_c, _, _ = _rollout(_fake_env()[0], 4, actions)
    assert len(obs_a) == 13 and rew_a == rew_b
    for a, b in zip(obs_a, obs_b):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(obs_a[0], obs_c[0])  # another seed, another start
    cfg = GaitPolicyConfig()
    w = cfg.reward
    for info, reward in zip(infos, rew_a):
        assert info["eq22"] == pytest.approx(w.w1 * info["R1"] + w.w2 * info["R2"] + w.w3 * info["R3"] + w.w4 * info["R4"])
        assert reward == pytest.approx(info["eq22"] + cfg.progress_weight_per_m * info["progress_m"])
        assert info["progress_reward"] == pytest.approx(cfg.progress_weight_per_m * info["progress_m"])
        assert {"imitation", "r_gro", "r_spe", "zmp_distance_m", "p_shake_m", "p_v", "p_o", "fell"} <= set(info)
    assert infos[-1]["step"] == 12 and infos[-1]["episode_s"] == pytest.approx(12 * 5 * 0.02)
    assert all(i["progress_m"] > 0 for i in infos)  # the fake walks forward


@fast
def test_a_fall_terminates_and_the_time_limit_truncates() -> None:
    env, _ = _fake_env(action_scale=1.0)
    _, _, infos = _rollout(env, 0, np.ones((200, 27), np.float32))  # far from home: the fake leans over
    assert infos[-1]["fell"] and len(infos) < 200
    env, _ = _fake_env(max_episode_steps=4)
    env.reset(seed=0)
    ends = [env.step(ZERO)[2:4] for _ in range(4)]
    assert ends == [(False, False)] * 3 + [(False, True)]


@fast
def test_registered_and_configurable() -> None:
    assert TASKS[GAIT_POLICY_ID].config_cls is GaitPolicyConfig and GAIT_POLICY_ID in gym.registry
    env = gym.make(GAIT_POLICY_ID, world=FakeWorld(), config=GaitPolicyConfig(cycles_per_step=2, settle_s=0.2))
    try:
        assert env.unwrapped.config.cycles_per_step == 2
    finally:
        env.close()
    venv = gym_bridge.make_vector_env(GAIT_POLICY_ID, 2, worlds=[FakeWorld(), FakeWorld()], settle_s=0.2)
    try:
        obs, _ = venv.reset(seed=0)
        assert obs.shape == (2, 24)
        venv.step(np.zeros((2, 27), np.float32))
    finally:
        venv.close()
    for bad in ({"action_scale": 0.0}, {"param_names": ("no_such_param",)}, {"cycles_per_step": 0},
                {"reset_noise_deg": -1.0}, {"walk_params": {"no_such_param": 1.0}}):
        with pytest.raises((ValueError, KeyError)):
            GaitPolicyConfig(**bad)  # type: ignore[arg-type]


# -- over a real worker ------------------------------------------------------------------------

def _walked_m(env: gym.Env, action: np.ndarray, steps: int, seed: int = 0) -> tuple[float, bool]:
    """Forward distance (m, ground truth) over ``steps`` env steps from the reset, and whether it fell."""
    env.reset(seed=seed)
    start = env.unwrapped.GetState()["torso_pos_m"].copy()
    fell = False
    for _ in range(steps):
        _, _, terminated, truncated, info = env.step(action)
        fell = bool(info["fell"])
        if terminated or truncated:
            break
    return float(env.unwrapped.GetState()["torso_pos_m"][0] - start[0]), fell


def test_action_zero_walks_like_the_base_walk_and_a_fall_ends_the_episode() -> None:
    policy = GaitPolicyEnv(settle_s=0.2, max_episode_steps=50, action_scale=1.0)  # action 0 is the base at any scale
    control = gym_bridge.WalkControlEnv(settle_s=0.2, max_episode_steps=250)  # the same 250 cycles
    try:
        walked, fell = _walked_m(policy, ZERO, 50)
        base, base_fell = _walked_m(control, np.zeros(8, np.float32), 250)
        assert not fell and not base_fell and base > 2.0  # the base walk covers over 2 m in 5 s
        assert walked == pytest.approx(base, abs=0.05)
        policy.reset(seed=0)
        terminated = False
        for _ in range(50):  # every parameter moved by half its bounds' width (at most to the bound): it falls
            _, _, terminated, truncated, info = policy.step(np.ones(27, np.float32))
            if terminated or truncated:
                break
        assert terminated and not truncated and info["fell"]
    finally:
        policy.close()
        control.close()


def test_seeds_change_the_episode_and_the_same_seed_repeats_it() -> None:
    env = GaitPolicyEnv(settle_s=0.2, max_episode_steps=10)  # the default start noise (reset_noise_deg)
    try:
        check_seeds_matter(env, 10)
    finally:
        env.close()
