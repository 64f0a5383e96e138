"""The Ray backend on a private local Ray instance: robots as actors, step data identical to local
robots, a killed robot replaced mid-training, and nothing left running afterwards."""

from __future__ import annotations

import logging
import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import ray

import gym_bridge
from experiments.config import load_config
from experiments.train import train
from gym_bridge import WALK_CONTROL_ID
from gym_bridge.ray_backend import RayWorld

REPO = Path(__file__).resolve().parents[2]
SHORT = {"settle_s": 0.2, "max_episode_steps": 30}
#: parallel_ddpg on 2 robots, tiny networks, 20-step episodes (as tests/experiments/test_train_real_env.py).
TRAIN = ["env.robots=2", "algo.parallel_ddpg.learning_starts=20", "algo.parallel_ddpg.batch_size=8",
         "algo.parallel_ddpg.hidden_sizes=[16, 16]", "env.settings.max_episode_steps=20", "env.settings.settle_s=0.2",
         "train.checkpoint_every=0"]


def actor_workers() -> list[int]:
    """Pids of agent workers whose parent is a gaitforge Ray actor (Linux /proc)."""
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            cmd = Path(f"/proc/{entry}/cmdline").read_bytes().split(b"\0")
            ppid = int(Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()[1])
            parent = Path(f"/proc/{ppid}/cmdline").read_bytes()
        except (OSError, ValueError, IndexError):
            continue
        if b"agent_client" in cmd and b"--control" in cmd and parent.startswith(b"ray::RobotStackActor"):
            found.append(int(entry))
    return found


def wait_gone(deadline_s: float = 20.0) -> list[int]:
    end = time.monotonic() + deadline_s
    while actor_workers() and time.monotonic() < end:
        time.sleep(0.2)
    return actor_workers()


def test_ray_robots_step_exactly_like_local_robots_and_leave_nothing_behind() -> None:
    actions = np.random.default_rng(0).uniform(-0.3, 0.3, (40, 2, 8)).astype(np.float32)
    runs = []
    for backend in ("local", "ray"):
        venv = gym_bridge.make_vector_env(WALK_CONTROL_ID, 2, backend=backend, **SHORT)
        try:
            if backend == "ray":
                assert all(isinstance(w, RayWorld) and w.address.startswith("tcp://127.0.0.1:") for w in venv.worlds)
                assert len(actor_workers()) == 2
            obs, _ = venv.reset(seed=5)
            steps = [obs]
            for a in actions:
                obs, reward, terminated, truncated, _ = venv.step(a)
                steps += [obs, reward, terminated, truncated]
            runs.append(steps)
        finally:
            venv.close()
    assert all(np.array_equal(x, y) for x, y in zip(*runs)), "the same seed gave different steps on Ray"
    assert wait_gone() == [] and not ray.is_initialized()  # the env shut down the Ray it started


def test_a_killed_ray_robot_is_replaced_by_a_new_actor() -> None:
    venv = gym_bridge.make_vector_env(WALK_CONTROL_ID, 2, backend="ray", **SHORT)
    try:
        venv.reset(seed=0)
        venv.step(np.zeros((2, 8), np.float32))
        old = venv.worlds[1]
        assert isinstance(old, RayWorld)
        os.kill(old.pids()["workers"][0], signal.SIGKILL)
        start = time.monotonic()
        _, _, _, truncated, info = venv.step(np.zeros((2, 8), np.float32))
        assert time.monotonic() - start < 30.0
        assert truncated.tolist() == [False, True] and "exited" in info["robot_failed"][1]
        assert venv.worlds[1] is not old and old.actor is None  # the old actor was ended
        for _ in range(3):
            _, _, terminated, truncated, _ = venv.step(np.zeros((2, 8), np.float32))
        assert not (terminated | truncated).any()
        # The actor itself dies (its node went away, say): its processes go with it, the env notices.
        gone = venv.worlds[0]
        assert isinstance(gone, RayWorld)
        ray.kill(gone.actor, no_restart=True)  # asynchronous: the worker answers until the actor is gone
        end = time.monotonic() + 20.0
        while venv.robot_failures < 2 and time.monotonic() < end:
            _, _, _, truncated, info = venv.step(np.zeros((2, 8), np.float32))
        assert venv.robot_failures == 2 and truncated[0] and info["_robot_failed"].tolist() == [True, False]
        venv.step(np.zeros((2, 8), np.float32))
    finally:
        venv.close()
    assert wait_gone() == []


def test_training_on_ray_matches_local_and_survives_a_killed_robot(tmp_path: Path,
                                                                   caplog: pytest.LogCaptureFixture) -> None:
    config = REPO / "configs" / "parallel_ddpg.toml"
    local = load_config(config, [*TRAIN, "train.budget=120"])
    on_ray = load_config(config, [*TRAIN, "train.budget=120", "env.backend=ray"])
    train(local, tmp_path / "local", progress=False)
    train(on_ray, tmp_path / "ray", progress=False)
    clocks = ("time_s", "wall_s")

    def rows(run: str) -> list[list[str]]:
        lines = (tmp_path / run / "metrics.csv").read_text().splitlines()
        header = lines[0].split(",")
        keep = [i for i, name in enumerate(header) if name not in clocks]
        return [[line.split(",")[i] for i in keep] for line in lines]

    assert len(rows("local")) > 2 and rows("local") == rows("ray"), "the Ray backend changed the learning curve"

    # Kill one robot's worker as soon as the run has reported its first episode.
    killed: list[int] = []

    def kill_one() -> None:
        metrics = tmp_path / "killed" / "metrics.csv"
        end = time.monotonic() + 120
        while time.monotonic() < end and not killed:
            if metrics.is_file() and len(metrics.read_text().splitlines()) >= 2 and actor_workers():
                pid = actor_workers()[0]
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
            time.sleep(0.05)

    killer = threading.Thread(target=kill_one, daemon=True)
    killer.start()
    with caplog.at_level(logging.WARNING, logger="gym_bridge"):
        result = train(load_config(config, [*TRAIN, "train.budget=600", "env.backend=ray"]), tmp_path / "killed",
                       progress=False)
    killer.join(5)
    assert killed, "the run ended before a robot could be killed"
    assert result.step >= 600  # the run went on to its budget
    last = dict(zip(rows("killed")[0], rows("killed")[-1]))
    assert int(last["robot_failures"]) == 1
    assert any("replacing it, its episode is cut short" in r.getMessage() for r in caplog.records)
    assert wait_gone() == [] and not ray.is_initialized()
