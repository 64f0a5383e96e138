"""The envs' own logic over an in-process fake world (tests/fakes.py): no server, no worker, no socket.

Spaces and check_env, the env's time limit (truncated, never terminated; Gymnasium's outer
TimeLimit), falls, rewards and their terms, the GaitParams walk (chunks, heading, penalty),
seeding, the vector env's autoreset modes and a dead worker. The same behaviour against real
workers is tests/gym_bridge/test_gym_envs.py.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from fakes import FakeWorld
from gymnasium.utils.env_checker import check_env
from helpers_gym import check_next_step_autoreset, check_same_step_autoreset

import gym_bridge
from control_protocol import WorkerDied
from control_protocol.types import ConnectInfo, StepResult, WorkerState
from gym_bridge import GAIT_PARAMS_ID, TASKS, WALK_CONTROL_ID
from gym_bridge.gait_params import WALK_CHUNK_CYCLES

pytestmark = [pytest.mark.fast, pytest.mark.filterwarnings("ignore:.*infinity.*:UserWarning")]

ZEROS = np.zeros(8, np.float32)
HIPS_FORWARD = np.array([0, 1, 0, 0, 0, 1, 0, 0], np.float32)  # both hip pitches at +action_scale_deg


def _walk_env(**settings: object) -> gym_bridge.WalkControlEnv:
    return gym_bridge.WalkControlEnv(world=FakeWorld(), settle_s=0.2, **settings)


def _run(env: gym.Env, action: np.ndarray, limit: int) -> list[tuple[float, bool, bool, dict]]:
    """Steps until the episode ends or ``limit`` steps: (reward, terminated, truncated, info) each."""
    out = []
    for _ in range(limit):
        _, reward, terminated, truncated, info = env.step(action)
        out.append((float(reward), terminated, truncated, info))
        if terminated or truncated:
            break
    return out


def test_the_fake_answers_with_the_typed_results() -> None:
    world = FakeWorld()
    info = world.call("Connect", {"robot_type": 4})
    assert set(info) == ConnectInfo.__required_keys__
    state = world.call("Reset", {"settle_cycles": 3})
    assert set(state) == WorkerState.__required_keys__ and state["cycle"] == 0
    step = world.call("Step", {"cycles": 2})
    assert set(step) == StepResult.__required_keys__ and step["cycles_run"] == 2
    assert step["frp_force_n"].shape == (len(info["frp_names"]), 3) == (4, 3)  # type 4 has toes


@pytest.mark.parametrize("env_id", [WALK_CONTROL_ID, GAIT_PARAMS_ID])
def test_check_env_over_the_fake(env_id: str) -> None:
    env = gym_bridge.make_env(env_id, world=FakeWorld(), settle_s=0.2)
    try:
        check_env(env.unwrapped, skip_render_check=True)
        assert env.observation_space.dtype == np.float32 and env.action_space.dtype == np.float32
    finally:
        env.close()


def test_the_env_truncates_at_its_own_time_limit() -> None:
    env = _walk_env(max_episode_steps=7)
    assert env.max_episode_steps == 7
    env.reset(seed=0)
    steps = _run(env, ZEROS, 20)
    assert len(steps) == 7 and steps[-1][2] and not any(term for _, term, _, _ in steps)
    assert not any(trunc for _, _, trunc, _ in steps[:-1])
    assert steps[-1][3]["step"] == 7 and steps[-1][3]["episode_s"] == pytest.approx(7 * 0.02)
    env.reset(seed=0)  # the count starts again
    assert len(_run(env, ZEROS, 20)) == 7


def test_make_env_hands_the_time_limit_to_the_env_and_gymnasiums_keyword_wraps_outside() -> None:
    env = gym_bridge.make_env(WALK_CONTROL_ID, world=FakeWorld(), settle_s=0.2, max_episode_steps=4)
    assert env.unwrapped.max_episode_steps == 4 and env.spec is not None and env.spec.max_episode_steps is None
    env.reset(seed=0)
    assert len(_run(env, ZEROS, 20)) == 4
    # gymnasium.make's own keyword: TimeLimit(3) around an env whose limit stays the default.
    env = gym.make(WALK_CONTROL_ID, world=FakeWorld(), settle_s=0.2, max_episode_steps=3)
    assert env.unwrapped.max_episode_steps == gym_bridge.WalkControlConfig().max_episode_steps
    env.reset(seed=0)
    steps = _run(env, ZEROS, 20)
    assert len(steps) == 3 and steps[-1][2] and not steps[-1][1]
    with pytest.raises(TypeError, match="max_episode_step"):
        gym_bridge.make_env(WALK_CONTROL_ID, max_episode_step=3)  # a typo is an error, before anything starts


def test_a_fall_terminates_and_is_not_truncation() -> None:
    env = _walk_env(base="bias", action_scale_deg=40.0, max_episode_steps=200)
    env.reset(seed=0)
    steps = _run(env, HIPS_FORWARD, 200)
    reward, terminated, truncated, info = steps[-1]
    assert terminated and not truncated and info["fell"] and len(steps) < 200
    env.reset(seed=0)
    assert len(_run(env, ZEROS, 30)) == 30  # standing still does not fall


def test_rollouts_repeat_and_the_reward_is_the_sum_of_its_terms() -> None:
    actions = np.random.default_rng(3).uniform(-0.3, 0.3, (25, 8)).astype(np.float32)

    def rollout() -> tuple[list[np.ndarray], list[tuple[float, bool, bool, dict]]]:
        env = _walk_env(max_episode_steps=40)
        obs, _ = env.reset(seed=7)
        observations, steps = [obs], []
        for a in actions:
            obs, *rest = env.step(a)
            observations.append(obs)
            steps.append(tuple(rest))
        env.close()
        return observations, steps

    (obs_a, steps_a), (obs_b, steps_b) = rollout(), rollout()
    for a, b in zip(obs_a, obs_b):
        np.testing.assert_array_equal(a, b)
    assert [s[0] for s in steps_a] == [s[0] for s in steps_b]
    cfg = gym_bridge.RewardConfig()
    for reward, _, _, info in steps_a:
        assert reward == pytest.approx(cfg.w1 * info["R1"] + cfg.w2 * info["R2"] + cfg.w3 * info["R3"]
                                       + cfg.w4 * info["R4"])
    assert obs_a[-1][gym_bridge.OBS_LAYOUT["command_mps"]][0] == pytest.approx(0.4)


def test_the_start_noise_follows_the_seed() -> None:
    env = _walk_env(reset_noise_deg=4.0)
    one, _ = env.reset(seed=1)
    two, _ = env.reset(seed=2)
    again, _ = env.reset(seed=1)
    np.testing.assert_array_equal(one, again)
    assert not np.array_equal(one, two)


def test_paper_names_and_the_gait_params_walk() -> None:
    world = FakeWorld(side="right")
    env = gym_bridge.GaitParamsEnv(world=world, settle_s=0.2, walk_time_s=2.0)
    assert env.max_episode_steps is None
    assert env.Connect()["side"] == "right"
    obs, _ = env.Reset(seed=5)
    _, reward, terminated, truncated, info = env.Step(obs)  # the default parameters
    assert terminated and not truncated and not info["fell"]
    # 2 s at the fake's 0.25 m/s, measured along the right team's heading (towards -x).
    assert info["distance_m"] == pytest.approx(0.5, abs=0.01) and reward == info["distance_m"]
    assert env.GetReward()["reward"] == reward
    assert env.GetReward(raw=True)["cycles"] == env.GetState()["cycle"] == 100
    env.close()
    assert world.closed and world.calls[-1][0] == "Close"


def test_a_long_walk_goes_in_chunks_and_a_fall_stops_it() -> None:
    world = FakeWorld()
    env = gym_bridge.GaitParamsEnv(world=world, settle_s=0.2, walk_time_s=30.0)
    obs, _ = env.reset(seed=0)
    env.step(obs)
    assert [p["cycles"] for m, p in world.calls if m == "Step"] == [WALK_CHUNK_CYCLES, 1500 - WALK_CHUNK_CYCLES]
    world.calls.clear()
    _, reward, terminated, _, info = env.step(np.ones_like(obs))  # every parameter at its upper bound
    assert terminated and info["fell"] and info["walked_s"] < 1.0
    assert len([m for m, _ in world.calls if m == "Step"]) == 1
    assert reward == pytest.approx(info["distance_m"] + env.task.config.fall_penalty)


def test_without_ground_truth_both_tasks_say_what_is_missing() -> None:
    walk = gym_bridge.WalkControlEnv(world=FakeWorld(ground_truth=False), settle_s=0.2)
    walk.reset(seed=0)
    with pytest.raises(RuntimeError, match="ground-truth"):
        walk.step(ZEROS)
    gait = gym_bridge.GaitParamsEnv(world=FakeWorld(ground_truth=False), settle_s=0.2, walk_time_s=0.2)
    obs, _ = gait.reset(seed=0)
    with pytest.raises(RuntimeError, match="ground-truth"):
        gait.step(obs)


def test_vector_env_next_step_autoreset() -> None:
    venv = gym_bridge.make_vector_env(WALK_CONTROL_ID, 2, worlds=[FakeWorld(), FakeWorld()], settle_s=0.2,
                                      max_episode_steps=3)
    check_next_step_autoreset(venv)
    venv.close()


def test_vector_env_same_step_autoreset_keeps_the_final_observation() -> None:
    venv = gym_bridge.make_vector_env(WALK_CONTROL_ID, 1, worlds=[FakeWorld()], settle_s=0.2, max_episode_steps=2,
                                      autoreset_mode="SameStep")
    info = check_same_step_autoreset(venv)
    assert info["episode_s"][0] == 0.0 and "step" not in info  # the returned observation starts the new episode
    venv.close()


def test_vector_env_robots_get_their_own_seeds_and_end_their_own_episodes() -> None:
    worlds = [FakeWorld(), FakeWorld()]
    venv = gym_bridge.make_vector_env(WALK_CONTROL_ID, 2, worlds=worlds, settle_s=0.2, reset_noise_deg=4.0,
                                      base="bias", action_scale_deg=40.0)
    obs, _ = venv.reset(seed=3)
    assert not np.array_equal(obs[0], obs[1])  # seed 3 and seed 4
    single = gym_bridge.WalkControlEnv(world=FakeWorld(), settle_s=0.2, reset_noise_deg=4.0, base="bias")
    np.testing.assert_array_equal(single.reset(seed=4)[0], obs[1])
    actions = np.stack([HIPS_FORWARD, ZEROS])  # robot 0 falls, robot 1 stands
    for _ in range(100):
        _, _, term, trunc, _ = venv.step(actions)
        if term[0]:
            break
    assert term.tolist() == [True, False] and not trunc.any()
    venv.close()
    assert all(w.closed for w in worlds)


def test_a_dead_worker_names_its_robot() -> None:
    worlds = [FakeWorld("w0"), FakeWorld("w1")]
    venv = gym_bridge.make_vector_env(WALK_CONTROL_ID, 2, worlds=worlds, settle_s=0.2)
    venv.reset(seed=0)
    worlds[1].kill()
    with pytest.raises(WorkerDied) as info:
        venv.step(np.zeros((2, 8), np.float32))
    assert info.value.robot_index == 1 and "w1" in "".join(info.value.__notes__)
    venv.close()


def test_every_registered_id_makes_its_env_and_task() -> None:
    for env_id, entry in TASKS.items():
        env = gym_bridge.make_env(env_id, world=FakeWorld())
        assert isinstance(env.unwrapped.task, entry.task_cls) and isinstance(env.unwrapped.config, entry.config_cls)
        env.close()
    with pytest.raises(KeyError, match="known"):
        gym_bridge.make_vector_env("gaitforge/Nothing-v0", 1)


def test_gait_params_robust_scoring_is_seeded_and_steers_back() -> None:
    """Beam noise and turn noise come from the seed; the line hold turns against the start's yaw error."""
    def walk(seed: int, **settings: object) -> tuple[dict, list[float]]:
        world = FakeWorld()
        env = gym_bridge.GaitParamsEnv(world=world, settle_s=0.2, walk_time_s=1.0, **settings)
        obs, _ = env.reset(seed=seed)
        _, _, _, _, info = env.step(obs)
        env.close()
        return info, [p["command"][2] for m, p in world.calls if m == "Step"]

    noisy = {"beam_noise": (0.05, 10.0), "heading_hold_gain": 1.0, "turn_noise": 0.05, "steer_period_s": 0.1}
    a, turns_a = walk(3, **noisy)
    b, turns_b = walk(3, **noisy)
    c, turns_c = walk(4, **noisy)
    assert a["beam"] == b["beam"] and turns_a == turns_b and a["distance_m"] == b["distance_m"]
    assert a["beam"] != c["beam"] and turns_a != turns_c
    assert len(turns_a) == 10 and len(set(turns_a)) == 10  # one Step per 0.1 s, each with its own turn
    dx, dy, drot = np.subtract(a["beam"], (-12.0, 0.0, 0.0))
    assert max(abs(dx), abs(dy)) <= 0.05 and 0 < abs(drot) <= 10.0 and not a["fell"]
    # Without turn noise the hold alone: the start's yaw error, turned back (the fake does not turn).
    info, turns = walk(3, beam_noise=(0.0, 10.0), heading_hold_gain=1.0)
    assert turns[0] == pytest.approx(-np.radians(info["beam"][2]), abs=1e-6)
    assert all(np.sign(t) == -np.sign(info["beam"][2]) for t in turns)
    # The defaults stay the UT setting: the exact beam and one fixed command.
    exact, fixed = walk(3)
    assert exact["beam"] == (-12.0, 0.0, 0.0) and fixed == [0.0]
    env = gym_bridge.make_env(GAIT_PARAMS_ID, world=FakeWorld(), settle_s=0.2, walk_time_s=0.5, **noisy)
    try:
        check_env(env.unwrapped, skip_render_check=True)
    finally:
        env.close()


def test_gait_params_rejects_bad_noise_settings() -> None:
    with pytest.raises(ValueError, match="beam_noise"):
        gym_bridge.GaitParamsEnv(world=FakeWorld(), beam_noise=(-0.1, 0.0))
    with pytest.raises(ValueError, match="turn_noise"):
        gym_bridge.GaitParamsEnv(world=FakeWorld(), turn_noise=-1.0)
