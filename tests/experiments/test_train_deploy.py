"""Deployment paths: the compose file validates, and the trainer attaches to workers it did not start.

The multi-host path (docs/multi_host.md) runs on localhost with explicit addresses: two
``scripts/worker_stack.py`` robots (private server + agent worker each) on free ports, and a
trainer whose config lists their control addresses; the trainer must start no process itself.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
import tomllib
from collections.abc import Iterator
from pathlib import Path

import pytest
from conftest import child_pids, free_port

REPO = Path(__file__).resolve().parents[2]
READY = "gaitforge worker control listening:"


def test_dockerfile_copies_every_package() -> None:
    packages = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]["find"]["include"]
    copied = set(re.findall(r"^COPY (\S+) \1$", (REPO / "Dockerfile").read_text(), flags=re.M))
    for pattern in packages:
        name = pattern.rstrip("*")
        if (REPO / name).is_dir():
            assert name in copied, f"Dockerfile does not COPY {name}"
    for needed in ("configs", "scripts", "control_protocol"):
        assert needed in copied


@pytest.mark.skipif(shutil.which("docker-compose") is None,
                    reason="docker-compose is not installed (Debian: apt-get install docker-compose); "
                           "the compose file was not validated")
def test_compose_file_validates_and_takes_settings_from_the_environment() -> None:
    env = dict(os.environ, GAITFORGE_WORKERS="4", GAITFORGE_CONFIG="configs/ppo.toml", GAITFORGE_AGENT_PORT="3111")
    proc = subprocess.run(["docker-compose", "-f", str(REPO / "docker-compose.yml"), "config"], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    for service in ("server:", "worker:", "trainer:"):
        assert f"  {service}" in out
    assert "env.robots=4" in out and "configs/ppo.toml" in out and "published: 3111" in out
    assert "dns+tcp://worker:5600" in out


class WorkerStack:
    def __init__(self, control_port: int, log_path: Path) -> None:
        self.address = f"tcp://127.0.0.1:{control_port}"
        self.log = open(log_path, "wb")
        self.proc = subprocess.Popen([sys.executable, str(REPO / "scripts" / "worker_stack.py"), "--control",
                                      self.address], cwd=REPO, stdout=subprocess.PIPE, stderr=self.log, text=True)
        self.ready = threading.Event()
        threading.Thread(target=self._pump, daemon=True).start()

    def _pump(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            if line.startswith(READY):
                self.ready.set()

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self.log.close()


@pytest.fixture
def two_robots(tmp_path: Path) -> Iterator[list[WorkerStack]]:
    stacks: list[WorkerStack] = []
    try:
        for k in range(2):
            stacks.append(WorkerStack(free_port(), tmp_path / f"worker{k}.log"))
        for k, s in enumerate(stacks):
            if not s.ready.wait(90):
                log = (tmp_path / f"worker{k}.log").read_text(errors="replace")[-2000:]
                pytest.fail(f"worker stack {k} did not become ready:\n{log}")
        yield stacks
    finally:
        for s in stacks:
            s.stop()


def test_trainer_attaches_to_given_workers_and_spawns_nothing(tmp_path: Path, two_robots: list[WorkerStack]) -> None:
    workers = ", ".join(f'"{s.address}"' for s in two_robots)
    config = tmp_path / "attached.toml"
    config.write_text(f"""algorithm = "cmaes"
[env]
id = "gaitforge/GaitParams-v0"
robots = 2
workers = [{workers}]
[env.settings]
walk_time_s = 1.0
settle_s = 0.2
[train]
budget = 4
seed = 1
progress = false
x0_from_env = true
[algo.cmaes]
popsize = 4
""")
    run = tmp_path / "run"
    trainer = subprocess.Popen([sys.executable, "-m", "experiments.train", "--config", str(config), "--out", str(run)],
                               cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    spawned: set[int] = set()
    try:
        while trainer.poll() is None:
            spawned |= child_pids(trainer.pid)
            time.sleep(0.05)
        out, err = trainer.communicate(timeout=120)
    finally:
        if trainer.poll() is None:
            trainer.kill()
            trainer.wait()
    assert trainer.returncode == 0, err[-3000:]
    assert not spawned, f"the trainer started processes {spawned} although the config names running workers"
    assert json.loads(out.strip().splitlines()[-1])["step"] == 4
    assert (run / "best_params.toml").is_file()
    assert all(s.proc.poll() is None for s in two_robots), "the trainer must not stop workers it did not start"
