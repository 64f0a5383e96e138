"""The Ray examples (examples/) run for real: RLlib PPO on WalkControl-v0 and a Tune sweep of CMA-ES runs.

Each example runs as a subprocess with its smallest settings and a tag in its environment;
every process it starts (Ray's, the env runners', gaitforge's servers and agent workers)
inherits the tag, so after the example exits no process may carry it. Ray, RLlib and Tune come
with the dev install (the ``[ray]`` extra).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
import tomllib
import uuid
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
RUN_TIMEOUT_S = 540.0


def tagged_processes(tag: str) -> list[str]:
    """``pid command`` of the live processes whose environment holds ``tag`` (``NAME=VALUE``)."""
    needle = tag.encode()
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            if needle not in (entry / "environ").read_bytes().split(b"\0"):
                continue
            state = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
            command = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if state != "Z":
            found.append(f"{entry.name} {command[:120]}")
    return found


def run_example(script: str, *args: str) -> tuple[subprocess.CompletedProcess[str], float]:
    """Run ``examples/<script>`` to its end; returns the process and its wall time (s).

    Fails if any process the example started outlives it by more than 15 s.
    """
    tag = f"GAITFORGE_EXAMPLE_TAG={uuid.uuid4().hex}"
    env = {**os.environ, tag.split("=")[0]: tag.split("=")[1]}
    start = time.monotonic()
    proc = subprocess.run([sys.executable, str(REPO / "examples" / script), *args], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    wall_s = time.monotonic() - start
    deadline = time.monotonic() + 15.0
    while (left := tagged_processes(tag)) and time.monotonic() < deadline:
        time.sleep(0.5)
    assert not left, f"{script} left processes behind:\n" + "\n".join(left)
    return proc, wall_s


def output_of(proc: subprocess.CompletedProcess[str]) -> str:
    return f"exit {proc.returncode}\n--- stdout\n{proc.stdout[-4000:]}\n--- stderr\n{proc.stderr[-4000:]}"


@pytest.mark.timeout(600)
def test_rllib_ppo_trains_on_walk_control(tmp_path: Path) -> None:
    proc, wall_s = run_example("rllib_ppo.py", "--iterations", "1", "--env-runners", "2", "--train-batch-size", "200",
                               "--max-episode-steps", "100", "--out", str(tmp_path / "checkpoint"))
    assert proc.returncode == 0, output_of(proc)
    lines = [json.loads(line.split(" ", 1)[1]) for line in proc.stdout.splitlines() if line.startswith("iteration {")]
    assert len(lines) == 1, output_of(proc)
    it = lines[0]
    assert it["env_steps"] >= 200, it  # both runners sampled their 100-step fragment
    # A 100-step fragment of 100-step episodes ends at least one episode per runner (a fall ends one sooner).
    assert it["episodes"] >= 2 and math.isfinite(it["episode_return_mean"]), it
    assert 1 <= it["episode_len_mean"] <= 100, it
    assert (tmp_path / "checkpoint" / "rllib_checkpoint.json").is_file()
    # 2 runners x (server + agent worker), each stopped by closing its env.
    assert "gaitforge processes started by the envs: 4; left after shutdown: 0" in proc.stdout, output_of(proc)
    print(f"rllib_ppo: {wall_s:.1f} s wall, {it}")


@pytest.mark.timeout(600)
def test_tune_sweeps_cmaes_runs(tmp_path: Path) -> None:
    proc, wall_s = run_example("tune_cmaes.py", "--sigma0", "0.05", "0.1", "--budget", "4", "--popsize", "4",
                               "--walk-time-s", "0.5", "--out", str(tmp_path))
    assert proc.returncode == 0, output_of(proc)
    assert "trials failed: 0; server/worker processes left by trials: 0" in proc.stdout, output_of(proc)
    runs = sorted((tmp_path / "runs").iterdir())
    assert len(runs) == 2, runs
    sigmas, scores = [], []
    for run in runs:  # each trial is an ordinary gaitforge run folder
        config = tomllib.loads((run / "config.toml").read_text())
        sigmas.append(config["algo"]["sigma0"])  # the resolved config: [algo.cmaes] merged into [algo]
        assert config["train"]["budget"] == 4 and config["env"]["settings"]["walk_time_s"] == 0.5
        best = json.loads((run / "best.json").read_text())
        assert math.isfinite(best["score"]) and best["step"] >= 4, best
        assert (run / "best_params.toml").is_file()
        scores.append(best["score"])
    assert sorted(sigmas) == [0.05, 0.1]
    assert f"best_score = {max(scores):.4f}" in proc.stdout, output_of(proc)  # Tune picked the better trial
    print(f"tune_cmaes: {wall_s:.1f} s wall, scores {scores}")
