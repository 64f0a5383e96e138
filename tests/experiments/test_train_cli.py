"""``python -m experiments.train`` end to end on a stock Gymnasium env (Pendulum-v1), tiny budgets.

The toy algorithm (tests/helpers_train.py) exercises the trainer itself in a second; the real
DDPG / Parallel DDPG / PPO run a few hundred steps each. Checked: the run folder's files, the
resolved config, same seed -> identical metrics, checkpoint reload, ``--resume`` after Ctrl-C
(SIGINT to the CLI process) and after a finished chunk, and clear errors for bad input.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest

from experiments.config import load_config
from experiments.run_folder import RunFolder
from experiments.train import algorithm_class, build_env, train

REPO = Path(__file__).resolve().parents[2]
TESTS = Path(__file__).resolve().parents[1]
#: Columns that depend on the wall clock, never on the seed.
CLOCK_COLUMNS = {"time_s", "wall_s"}


def write_config(path: Path, algorithm: str, budget: int, *, robots: int = 1, every: int = 0,
                 algo: str = "", seed: int = 3) -> Path:
    path.write_text(f"""algorithm = "{algorithm}"
[env]
id = "Pendulum-v1"
robots = {robots}
[train]
budget = {budget}
seed = {seed}
checkpoint_every = {every}
progress = false
[algo]
{algo}
""")
    return path


def cli(*args: str, timeout_s: float = 120.0) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(TESTS), str(REPO)]))
    return subprocess.run([sys.executable, "-m", "experiments.train", *args], cwd=REPO, env=env, text=True,
                          capture_output=True, timeout=timeout_s)


def metric_rows(run: Path) -> list[dict[str, str]]:
    with (run / "metrics.csv").open(newline="") as f:
        return list(csv.DictReader(f))


def seeded_part(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    return [{k: v for k, v in r.items() if k not in CLOCK_COLUMNS} for r in rows]


TOY = "helpers_train:HillClimb"


def test_cli_writes_a_complete_run_folder(tmp_path: Path) -> None:
    cfg = write_config(tmp_path / "toy.toml", TOY, 400, every=150, algo="noise_std = 0.4")
    run = tmp_path / "run"
    proc = cli("--config", str(cfg), "--out", str(run), "--set", "train.seed=5", "--set", "algo.max_episode_steps=40")
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["step"] == 400 and summary["episodes"] == 10 and not summary["interrupted"]
    for name in ("config.toml", "metrics.csv", "checkpoint.pt", "checkpoint.json", "best.pt", "best.json",
                 "learning_curve.png", "train.log"):
        assert (run / name).is_file(), name
    resolved = tomllib.loads((run / "config.toml").read_text())
    assert resolved["train"]["seed"] == 5
    assert resolved["algo"] == {"noise_std": 0.4, "max_episode_steps": 40}  # every hyperparameter spelled out
    rows = metric_rows(run)
    assert [int(r["step"]) for r in rows] == list(range(40, 401, 40))
    assert json.loads((run / "checkpoint.json").read_text())["step"] == 400
    assert json.loads((run / "best.json").read_text())["score"] == max(float(r["reward"]) for r in rows)
    assert (run / "learning_curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not (run / "default_params.toml").exists()  # only gaitforge envs walk on the engine's defaults
    assert "checkpoint at step 150" not in (run / "train.log").read_text()  # cadence crosses at 160
    assert "checkpoint at step 160" in (run / "train.log").read_text()


def test_bad_input_is_a_clear_error_and_writes_nothing(tmp_path: Path) -> None:
    cfg = write_config(tmp_path / "toy.toml", TOY, 100)
    proc = cli("--config", str(cfg), "--out", str(tmp_path / "r1"), "--set", "train.budget=many")
    assert proc.returncode == 2 and "train.budget" in proc.stderr and not (tmp_path / "r1").exists()
    proc = cli("--config", str(cfg), "--out", str(tmp_path / "r2"), "--set", "algo.bogus=1")
    assert proc.returncode == 2 and "algo.bogus" in proc.stderr
    proc = cli("--config", str(cfg), "--out", str(tmp_path / "r3"), "--set", "algorithm=nope")
    assert proc.returncode == 2 and "nope" in proc.stderr and "ddpg" in proc.stderr
    proc = cli("--config", str(cfg), "--out", str(tmp_path / "r4"), "--set", "env.id=NoSuchEnv-v9")
    assert proc.returncode == 2 and "env.id" in proc.stderr
    proc = cli("--out", str(tmp_path / "r5"), "--resume")
    assert proc.returncode == 2 and "not a run folder" in proc.stderr
    proc = cli("--config", str(tmp_path / "missing.toml"))
    assert proc.returncode == 2 and "missing.toml" in proc.stderr
    ok = cli("--config", str(cfg), "--out", str(tmp_path / "r6"))
    assert ok.returncode == 0, ok.stderr
    again = cli("--config", str(cfg), "--out", str(tmp_path / "r6"))
    assert again.returncode == 2 and "--resume" in again.stderr  # never overwrites a run


def test_same_seed_same_metrics_and_resume_continues(tmp_path: Path) -> None:
    cfg = load_config(write_config(tmp_path / "toy.toml", TOY, 300, every=100))
    a = train(cfg, tmp_path / "a", progress=False)
    b = train(cfg, tmp_path / "b", progress=False)
    assert seeded_part(metric_rows(a.run_dir)) == seeded_part(metric_rows(b.run_dir))
    other = train(load_config(tmp_path / "toy.toml", ["train.seed=4"]), tmp_path / "c", progress=False)
    assert seeded_part(metric_rows(other.run_dir)) != seeded_part(metric_rows(a.run_dir))

    # A run stopped after its 100-step chunk and resumed follows the uninterrupted one exactly.
    half = train(load_config(tmp_path / "toy.toml", ["train.budget=100"]), tmp_path / "d", progress=False)
    assert half.step == 100
    rest = train(load_config(tmp_path / "toy.toml"), tmp_path / "d", resume=True, progress=False)
    assert rest.step == 300
    assert seeded_part(metric_rows(tmp_path / "d")) == seeded_part(metric_rows(a.run_dir))


def test_ctrl_c_checkpoints_and_resume_finishes(tmp_path: Path) -> None:
    cfg = write_config(tmp_path / "toy.toml", TOY, 2_000_000, algo="max_episode_steps = 200")
    run = tmp_path / "run"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(TESTS), str(REPO)]))
    proc = subprocess.Popen([sys.executable, "-m", "experiments.train", "--config", str(cfg), "--out", str(run)],
                            cwd=REPO, env=env, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and len(RunFolder(run).read_metrics()) < 3:
            time.sleep(0.1)
        assert RunFolder(run).read_metrics(), "no metrics within 60 s"
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err
    assert "--resume" in err
    info = json.loads((run / "checkpoint.json").read_text())
    assert 0 < info["step"] < 2_000_000
    assert int(metric_rows(run)[-1]["step"]) == info["step"]
    done = cli("--out", str(run), "--resume", "--set", f"train.budget={info['step'] + 400}")
    assert done.returncode == 0, done.stderr
    steps = [int(r["step"]) for r in metric_rows(run)]
    assert steps == sorted(steps) and steps[-1] == info["step"] + 400
    assert tomllib.loads((run / "config.toml").read_text())["train"]["budget"] == info["step"] + 400


def test_resume_drops_metrics_written_after_the_checkpoint(tmp_path: Path) -> None:
    cfg = load_config(write_config(tmp_path / "toy.toml", TOY, 200))
    first = train(cfg, tmp_path / "r", progress=False)
    rows = metric_rows(first.run_dir)
    with (first.run_dir / "metrics.csv").open("a") as f:  # a crash after the checkpoint left extra rows
        f.write("250,99,-1.0,0.1,0.1\n")
    again = train(load_config(tmp_path / "toy.toml", ["train.budget=250"]), tmp_path / "r", resume=True,
                  progress=False)
    new_rows = metric_rows(again.run_dir)
    assert new_rows[:len(rows)] == rows and "99" not in [r["episodes"] for r in new_rows]


@pytest.mark.parametrize("algorithm, robots, algo", [
    ("ddpg", 1, "learning_starts = 100\nbatch_size = 16\nhidden_sizes = [16, 16]"),
    ("parallel_ddpg", 2, "learning_starts = 100\nbatch_size = 16\nhidden_sizes = [16, 16]\nnum_members = 3"),
    ("ppo", 2, "n_steps = 50\nminibatch_size = 25\nupdate_epochs = 2\nhidden_sizes = [16, 16]"),
    ("a3c", 2, "n_steps = 10\nhidden_sizes = [16, 16]\ndeterministic = true"),
])
def test_real_algorithms_train_reload_and_repeat(tmp_path: Path, algorithm: str, robots: int, algo: str) -> None:
    try:
        algorithm_class(algorithm)
    except Exception as exc:
        pytest.skip(f"{algorithm} not available yet: {exc}")
    path = write_config(tmp_path / f"{algorithm}.toml", algorithm, 600, robots=robots, every=300, algo=algo)
    cfg = load_config(path, ["env.settings.max_episode_steps=100"])
    a = train(cfg, tmp_path / "a", progress=False)
    b = train(cfg, tmp_path / "b", progress=False)
    assert a.step >= 600 and metric_rows(a.run_dir)
    assert seeded_part(metric_rows(a.run_dir)) == seeded_part(metric_rows(b.run_dir))
    assert (a.run_dir / "best.pt").is_file() and (a.run_dir / "learning_curve.png").is_file()
    cls = algorithm_class(algorithm)
    env = build_env(cfg)
    try:
        loaded = cls.load(a.run_dir / "checkpoint.pt", env)
        obs = np.zeros((cfg.env.robots, 3), dtype=np.float32) + 0.3
        again = cls.load(b.run_dir / "checkpoint.pt", env)
        assert np.array_equal(loaded.predict(obs[0]), again.predict(obs[0]))
    finally:
        env.close()
