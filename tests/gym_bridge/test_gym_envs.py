"""The registered envs end to end (servers and workers started by the envs themselves):
check_env on both tasks, determinism, the vector env with autoreset, a killed worker."""

from __future__ import annotations

import os
import signal
import time

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from helpers_gym import check_next_step_autoreset, check_same_step_autoreset, check_seeds_matter

import gym_bridge
from control_protocol import ControlError, WorkerDied

# Short episodes keep the suite fast (the defaults are 1 s settling and 10 s walks / episodes).
WALK = {"settle_s": 0.3, "max_episode_steps": 40}
GAIT = {"settle_s": 0.3, "walk_time_s": 2.0, "param_names": ("max_step_size_x", "phase_length", "step_height")}

pytestmark = pytest.mark.filterwarnings("ignore:.*infinity.*:UserWarning")


@pytest.mark.parametrize("env_id, settings", [(gym_bridge.WALK_CONTROL_ID, WALK), (gym_bridge.GAIT_PARAMS_ID, GAIT)])
def test_check_env(env_id: str, settings: dict) -> None:
    env = gym.make(env_id, **settings)
    try:
        check_env(env.unwrapped, skip_render_check=True)
        assert env.observation_space.dtype == np.float32 and env.action_space.dtype == np.float32
    finally:
        env.close()


def _walk_rollout(seed: int, actions: np.ndarray) -> tuple[list[np.ndarray], list[float], list[dict]]:
    env = gym.make(gym_bridge.WALK_CONTROL_ID, **WALK)
    try:
        obs, _ = env.reset(seed=seed)
        observations, rewards, infos = [obs], [], []
        for a in actions:
            obs, r, term, trunc, info = env.step(a)
            observations.append(obs)
            rewards.append(r)
            infos.append(info)
            if term or trunc:
                break
        return observations, rewards, infos
    finally:
        env.close()


def test_walk_control_is_deterministic_and_reports_every_term() -> None:
    actions = np.random.default_rng(3).uniform(-0.3, 0.3, (25, 8)).astype(np.float32)
    obs_a, rew_a, infos = _walk_rollout(7, actions)
    obs_b, rew_b, _ = _walk_rollout(7, actions)
    assert len(obs_a) == len(obs_b) == 26
    for a, b in zip(obs_a, obs_b):
        np.testing.assert_array_equal(a, b)
    assert rew_a == rew_b
    cfg = gym_bridge.RewardConfig()
    for info, r in zip(infos, rew_a):
        assert r == pytest.approx(cfg.w1 * info["R1"] + cfg.w2 * info["R2"] + cfg.w3 * info["R3"]
                                  + cfg.w4 * info["R4"])
    assert obs_a[-1][gym_bridge.OBS_LAYOUT["command_mps"]][0] == pytest.approx(0.4)


def test_gait_params_walk_is_deterministic_and_paper_names_work() -> None:
    results = []
    for _ in range(2):
        env = gym_bridge.GaitParamsEnv(**GAIT)
        try:
            info = env.Connect()
            assert info["robot_type"] == 0
            obs, _ = env.Reset(seed=5)
            _, reward, terminated, truncated, step_info = env.Step(obs)
            assert terminated and not truncated
            assert env.GetReward()["reward"] == reward
            assert env.GetReward(raw=True)["cycles"] == 100
            assert env.GetState()["cycle"] == 100
            results.append((reward, step_info["distance_m"], step_info["fell"]))
        finally:
            env.close()
    assert results[0] == results[1]
    assert results[0][1] > 0.1 and not results[0][2]  # the default parameters walk forward


def test_vector_env_steps_robots_and_autoresets() -> None:
    venv = gym_bridge.make_vector_env(gym_bridge.WALK_CONTROL_ID, 2, settle_s=0.3, max_episode_steps=3)
    try:
        check_next_step_autoreset(venv)
    finally:
        venv.close()


def test_vector_env_same_step_autoreset_keeps_the_final_observation() -> None:
    venv = gym_bridge.make_vector_env(gym_bridge.WALK_CONTROL_ID, 1, settle_s=0.2, max_episode_steps=2,
                                      autoreset_mode="SameStep")
    try:
        check_same_step_autoreset(venv)
    finally:
        venv.close()


def test_killed_worker_is_replaced_and_the_other_robot_steps_on() -> None:
    venv = gym_bridge.make_vector_env(gym_bridge.WALK_CONTROL_ID, 2, settle_s=0.2, request_timeout_s=30.0)
    try:
        venv.reset(seed=0)
        for _ in range(3):
            venv.step(np.zeros((2, 8), np.float32))
        stack = venv.local_stack
        assert stack is not None
        os.kill(stack.endpoints[1].pid, signal.SIGKILL)  # mid-episode
        start = time.monotonic()
        _, reward, terminated, truncated, info = venv.step(np.zeros((2, 8), np.float32))
        assert time.monotonic() - start < 30.0
        assert truncated.tolist() == [False, True] and not terminated.any() and reward[1] == 0.0
        assert "exited" in info["robot_failed"][1] and venv.robot_failures == 1
        assert not stack.servers[1].running  # the dead robot's server went with it
        for _ in range(5):  # the replacement starts its episode; robot 0 never stopped
            _, _, terminated, truncated, _ = venv.step(np.zeros((2, 8), np.float32))
        assert not (terminated | truncated).any()
    finally:
        venv.close()


def test_killed_worker_gives_a_clear_error_not_a_hang_without_restarts() -> None:
    venv = gym_bridge.make_vector_env(gym_bridge.WALK_CONTROL_ID, 2, settle_s=0.2, request_timeout_s=30.0,
                                      restart_failed=False)
    try:
        venv.reset(seed=0)
        venv.step(np.zeros((2, 8), np.float32))
        os.kill(venv.local_stack.endpoints[1].pid, signal.SIGKILL)  # mid-episode
        start = time.monotonic()
        with pytest.raises(ControlError) as info:
            for _ in range(50):
                venv.step(np.zeros((2, 8), np.float32))
        assert time.monotonic() - start < 10.0
        assert isinstance(info.value, WorkerDied) and info.value.robot_index == 1
        assert "exited" in str(info.value)
    finally:
        venv.close()


def test_robots_sharing_a_server_are_isolated_and_identical() -> None:
    # Per-agent worlds: two robots on one server, same start and actions -> the same observations.
    venv = gym_bridge.make_vector_env(gym_bridge.WALK_CONTROL_ID, 2, settle_s=0.3, robots_per_server=2)
    try:
        assert len(venv.local_stack.servers) == 1
        obs, _ = venv.reset(seed=[0, 0])  # the same seed: the same start noise
        np.testing.assert_array_equal(obs[0], obs[1])
        actions = np.random.default_rng(0).uniform(-0.5, 0.5, (1, 8)).astype(np.float32).repeat(2, axis=0)
        for _ in range(10):
            obs, rew, *_ = venv.step(actions)
        np.testing.assert_array_equal(obs[0], obs[1])
        assert rew[0] == rew[1]
    finally:
        venv.close()


def test_seeds_give_different_episodes_by_default_and_the_same_seed_the_same() -> None:
    env = gym_bridge.WalkControlEnv(settle_s=0.2)  # the default start noise (reset_noise_deg)
    try:
        check_seeds_matter(env, 20)
    finally:
        env.close()


def test_attaching_to_running_workers_starts_and_stops_nothing() -> None:
    from gym_bridge.launch import LocalStack

    with LocalStack(1) as stack:
        address = stack.endpoints[0].address
        env = gym.make(gym_bridge.WALK_CONTROL_ID, worker_address=address, settle_s=0.2)
        try:
            env.reset(seed=0)
            env.step(np.zeros(8, np.float32))
            assert env.unwrapped.local_stack is None
        finally:
            env.close()
        venv = gym_bridge.make_vector_env(gym_bridge.WALK_CONTROL_ID, 1, worker_addresses=[address], settle_s=0.2)
        try:
            venv.reset(seed=0)
            venv.step(np.zeros((1, 8), np.float32))
        finally:
            venv.close()
        assert stack.workers[0].alive()


def test_falls_end_episodes_and_cost_the_penalty() -> None:
    env = gym_bridge.WalkControlEnv(settle_s=0.2, base="bias", action_scale_deg=40.0, max_episode_steps=200)
    try:
        env.reset(seed=0)
        hips_forward = np.array([0, 1, 0, 0, 0, 1, 0, 0], np.float32)  # both hip pitches +40 deg
        for _ in range(200):
            _, _, terminated, truncated, info = env.step(hips_forward)
            if terminated or truncated:
                break
        assert terminated and not truncated and info["fell"]
    finally:
        env.close()
    gait = gym_bridge.GaitParamsEnv(settle_s=0.3, walk_time_s=2.0)
    try:
        obs, _ = gait.reset(seed=0)
        _, reward, terminated, _, info = gait.step(np.ones_like(obs))  # every parameter at its upper bound
        assert terminated and info["fell"] and info["walked_s"] < 2.0
        assert reward == pytest.approx(info["distance_m"] + gait.config.fall_penalty)
    finally:
        gait.close()


def test_hung_worker_times_out_and_dead_server_is_a_sim_error() -> None:
    from control_protocol import RemoteError, WorkerTimeout

    env = gym_bridge.WalkControlEnv(settle_s=0.2, request_timeout_s=1.0)
    try:
        env.reset(seed=0)
        stack = env.local_stack
        assert stack is not None
        worker_pid = stack.endpoints[0].pid
        os.kill(worker_pid, signal.SIGSTOP)  # hung, not dead
        try:
            start = time.monotonic()
            with pytest.raises(WorkerTimeout, match="did not answer within 1 s"):
                env.step(np.zeros(8, np.float32))
            assert time.monotonic() - start < 5.0
        finally:
            os.kill(worker_pid, signal.SIGCONT)
        env.world.timeout_s = 30.0  # a loaded machine may need longer than 1 s from here on
        env.step(np.zeros(8, np.float32))  # the client's fresh socket works once the worker is back
        stack.servers[0].stop()
        with pytest.raises(RemoteError) as info:
            env.step(np.zeros(8, np.float32))
        assert info.value.kind == "sim_error"
    finally:
        env.close()


def test_launch_cli_serves_workers_for_trainers_elsewhere() -> None:
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-m", "gym_bridge.launch", "--robots", "2", "--robots-per-server", "2"],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        assert proc.stdout is not None
        addresses = [proc.stdout.readline().split()[1] for _ in range(2)]
        venv = gym_bridge.make_vector_env(gym_bridge.WALK_CONTROL_ID, 2, worker_addresses=addresses, settle_s=0.2)
        try:
            obs, _ = venv.reset(seed=0)
            venv.step(np.zeros((2, 8), np.float32))
            assert sorted(info["unum"] for info in venv.connect_infos) == [1, 2]  # two robots, one server
        finally:
            venv.close()
    finally:
        proc.terminate()
        assert proc.wait(timeout=20) == 0
