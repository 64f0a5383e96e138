"""Start what the environments need on localhost: one server and one agent worker per robot.

Servers are ``python -m server`` (agent sync, no real time, ground truth, per-agent worlds,
no beam noise, no sync timeout) on free ports; every robot gets its own
``python -m agent_client --control tcp://127.0.0.1:0``. By default each robot has a server
of its own (the processes spread over the cores); ``robots_per_server`` > 1 shares servers:
with per-agent worlds each robot has its own world and clock there, so robots never touch
or wait for each other.

Everything started is stopped by :meth:`LocalStack.close` (also on ``with``); children
get SIGTERM if this process dies (Linux).

``python -m gym_bridge.launch --robots N [--host H] [--robots-per-server K]`` starts a stack
for trainers elsewhere: it prints one ``worker tcp://H:PORT`` line per robot, then serves
until Ctrl-C / SIGTERM. Give those addresses to ``worker_address`` / ``worker_addresses``.
"""

from __future__ import annotations

import argparse
import logging
import selectors
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from agent_client.launcher import die_with_parent
from agent_client.local_server import LocalServer
from control_protocol.schema import READY_PREFIX

log = logging.getLogger("gym_bridge.launch")

#: Server flags for training (see protocol.md): deterministic, never waits for wall time.
TRAINING_SERVER_ARGS = ("--ground-truth", "--world", "per-agent", "--no-beam-noise", "--sync-timeout", "0",
                        "--log-level", "WARNING")


class LaunchError(RuntimeError):
    """A server or worker did not start; the message holds the tail of its log."""


@dataclass
class WorkerEndpoint:
    """Where a worker listens, and (when started here) how to tell it is still alive."""

    address: str
    is_alive: Callable[[], bool] | None = None
    pid: int | None = None


class _WorkerProcess:
    def __init__(self, server: LocalServer, robot_type: int, reset_mode: str, start_timeout_s: float,
                 control_host: str) -> None:
        self._log = tempfile.NamedTemporaryFile("w+", prefix="gaitforge-worker-", suffix=".log", delete=False)
        self.log_path = Path(self._log.name)
        cmd = [sys.executable, "-m", "agent_client", "--host", server.host, "--port", str(server.agent_port),
               "--monitor-port", str(server.monitor_port), "--type", str(robot_type), "--reset-mode", reset_mode,
               "--control", f"tcp://{control_host}:0"]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=self._log, text=True,
                                     preexec_fn=die_with_parent)
        self.address = self._wait_ready(start_timeout_s)

    def _wait_ready(self, timeout_s: float) -> str:
        assert self.proc.stdout is not None
        sel = selectors.DefaultSelector()
        sel.register(self.proc.stdout, selectors.EVENT_READ)
        deadline = time.monotonic() + timeout_s
        try:
            while time.monotonic() < deadline:
                if sel.select(0.1):
                    line = self.proc.stdout.readline()
                    if line.startswith(READY_PREFIX):
                        return line[len(READY_PREFIX):].strip()
                    if not line and self.proc.poll() is not None:
                        break
        finally:
            sel.close()
        tail = self.log_tail()
        self.stop()
        raise LaunchError(f"agent worker did not start within {timeout_s} s (exit code {self.proc.returncode}):\n{tail}")

    def alive(self) -> bool:
        return self.proc.poll() is None

    def log_tail(self, lines: int = 20) -> str:
        try:
            return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-lines:])
        except OSError:
            return ""

    def stop(self, grace_s: float = 5.0) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=grace_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if self.proc.stdout is not None:
            self.proc.stdout.close()
        self._log.close()
        self.log_path.unlink(missing_ok=True)


class LocalStack:
    """``num_robots`` servers and workers on localhost; :attr:`endpoints` lists the workers.

    ``robot_types``: one type for all, or one per robot. ``seed`` seeds server ``i`` with
    ``seed + i``. Robot ``i`` lives on server ``i // robots_per_server``. Servers and workers
    bind ``host``; ``control_host`` (default ``host``) is where the workers' control endpoints
    listen instead, e.g. a cluster node's address while its servers stay on 127.0.0.1.
    """

    def __init__(self, num_robots: int, *, robot_types: int | Sequence[int] = 0, seed: int = 0,
                 reset_mode: str = "auto", server_args: Sequence[str] = (), start_timeout_s: float = 60.0,
                 robots_per_server: int = 1, host: str = "127.0.0.1", control_host: str | None = None) -> None:
        if num_robots < 1:
            raise ValueError(f"num_robots must be >= 1, got {num_robots}")
        if not 1 <= robots_per_server <= 11:
            raise ValueError(f"robots_per_server must be in 1..11 (one team), got {robots_per_server}")
        types = [robot_types] * num_robots if isinstance(robot_types, int) else list(robot_types)
        if len(types) != num_robots:
            raise ValueError(f"robot_types needs {num_robots} entries, got {len(types)}")
        self._robots_per_server = robots_per_server
        self.servers: list[LocalServer] = []
        self.workers: list[_WorkerProcess] = []
        self.endpoints: list[WorkerEndpoint] = []
        try:
            for i, robot_type in enumerate(types):
                if i % robots_per_server == 0:
                    server = LocalServer(sync=True, real_time=False, seed=seed + len(self.servers), host=host,
                                         extra_args=[*TRAINING_SERVER_ARGS, *server_args],
                                         start_timeout_s=start_timeout_s)
                    server.start()
                    self.servers.append(server)
                worker = _WorkerProcess(server, robot_type, reset_mode, start_timeout_s, control_host or host)
                self.workers.append(worker)
                self.endpoints.append(WorkerEndpoint(worker.address, worker.alive, worker.proc.pid))
        except BaseException:
            self.close()
            raise

    @property
    def pids(self) -> dict[str, list[int]]:
        """Process ids of the running ``servers`` and ``workers`` (for CPU accounting)."""
        servers = [s.pid for s in self.servers if s.pid is not None]
        return {"servers": servers, "workers": [w.proc.pid for w in self.workers]}

    def alive(self, robot: int) -> bool:
        """Robot ``robot``'s worker and its server are both running."""
        server = self.servers[robot // self._robots_per_server]
        return self.workers[robot].alive() and server.running

    def retire(self, robot: int) -> None:
        """Stop robot ``robot``'s worker, and its server once no running worker is left on it.

        The other robots go on; the retired robot's endpoint stays listed (a replacement
        lives in a stack of its own, see :class:`gym_bridge.robots.LocalRobots`).
        """
        self.workers[robot].stop()
        first = robot - robot % self._robots_per_server
        if not any(w.alive() for w in self.workers[first:first + self._robots_per_server]):
            self.servers[robot // self._robots_per_server].stop()

    def close(self) -> None:
        """Stop every worker, then every server (safe to call twice)."""
        for w in self.workers:
            w.stop()
        for s in self.servers:
            s.stop()
        self.workers, self.servers, self.endpoints = [], [], []

    def __enter__(self) -> LocalStack:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m gym_bridge.launch",
                                 description="Start servers and agent workers for trainers to attach to.")
    ap.add_argument("--robots", type=int, default=1, help="number of robots / workers (default 1)")
    ap.add_argument("--robots-per-server", type=int, default=1, help="robots sharing one server (default 1)")
    ap.add_argument("--type", dest="robot_type", type=int, choices=range(5), default=0, help="Nao robot type")
    ap.add_argument("--host", default="127.0.0.1", help="address servers and workers bind (default %(default)s)")
    ap.add_argument("--seed", type=int, default=0, help="server seed (server i gets seed + i)")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s launch %(levelname)s %(message)s")
    stop = {"flag": False}

    def on_signal(_signum: int, _frame: object) -> None:
        stop["flag"] = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    try:
        stack = LocalStack(args.robots, robot_types=args.robot_type, seed=args.seed, host=args.host,
                           robots_per_server=args.robots_per_server)
    except (LaunchError, RuntimeError, ValueError) as exc:
        log.error("%s", exc)
        return 1
    try:
        for ep in stack.endpoints:
            print(f"worker {ep.address}", flush=True)
        while not stop["flag"]:
            if not all(w.alive() for w in stack.workers):
                log.error("a worker exited; stopping")
                return 1
            time.sleep(0.2)
        return 0
    finally:
        stack.close()


if __name__ == "__main__":
    sys.exit(main())
