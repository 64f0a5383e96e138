"""Shared fixtures: start ``python -m server`` on free ports and always stop it.

``server_factory(*args, env=None)`` starts a server with ``--agent-port 0 --monitor-port 0``
(the OS picks free ports; the ready line names them), waits for the ready line and returns a
:class:`ServerProcess`. Every server it started is killed at teardown, whatever happened.
``sync_server`` is a module-wide server in sync mode without real time.
"""

from __future__ import annotations

import os
import queue
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from helpers_agent import RawAgent

from agent_client.launcher import die_with_parent

REPO_ROOT = Path(__file__).resolve().parent.parent
READY_RE = re.compile(r"listening: agents (\S+):(\d+), monitor (\S+):(\d+)")
READY_TIMEOUT_S = 60.0


def free_port(host: str = "127.0.0.1") -> int:
    """A port that was free a moment ago (bind port 0). Prefer passing port 0 to the server."""
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def child_pids(pid: int) -> set[int]:
    """PIDs of the live processes whose parent is ``pid`` (read from /proc)."""
    found = set()
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            # The command name in parentheses may contain spaces: the fields after it are safe.
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                found.add(int(entry.name))
    return found


@contextmanager
def running_server(args: Sequence[str], stderr_path: Path) -> Iterator[ServerProcess]:
    """A server for a ``with`` block (a module fixture's body); killed at the end whatever happened."""
    sp = start_server(args, stderr_path)
    try:
        yield sp
    finally:
        sp.stop(signal.SIGKILL, timeout_s=5)


@contextmanager
def good_agent(server: ServerProcess) -> Iterator[RawAgent]:
    """The well-behaved synced agent of the bad-input tests: team Good, #1, beamed to (-3, 0)."""
    a = server.agent()
    a.handshake(0, team="Good", unum=1, beam=(-3.0, 0.0, 0.0))
    try:
        yield a
    finally:
        a.close()


def _child_setup(extra: Callable[[], None] | None) -> Callable[[], None]:
    """The ``preexec_fn`` of test servers: die with the test process, then ``extra``."""
    def setup() -> None:
        die_with_parent()
        if extra is not None:
            extra()
    return setup


def process_gone(pid: int) -> bool:
    """True once ``pid`` no longer runs (absent, or a zombie waiting for its new parent)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ", 1)[1].startswith("Z")
    except (FileNotFoundError, IndexError):
        return True


def wait_gone(pids: set[int] | list[int], timeout_s: float = 20.0) -> set[int]:
    """Wait up to ``timeout_s`` for every pid to be gone; return those still running (then killed)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not all(process_gone(p) for p in pids):
        time.sleep(0.05)
    alive = {p for p in pids if not process_gone(p)}
    for p in alive:
        try:
            os.kill(p, signal.SIGKILL)
        except ProcessLookupError:
            pass
    return alive


@dataclass
class ServerProcess:
    proc: subprocess.Popen
    stderr_path: Path
    ready_line: str = ""
    host: str = "127.0.0.1"
    agent_port: int = 0
    monitor_port: int = 0
    _stdout_lines: queue.Queue[str | None] = field(default_factory=queue.Queue)

    def log_text(self) -> str:
        """Everything the server logged to stderr so far."""
        return self.stderr_path.read_text(errors="replace")

    def wait_for_log(self, pattern: str, timeout_s: float = 10.0) -> re.Match | None:
        """Wait until ``pattern`` (a regex) appears in the log; return the match or None."""
        deadline = time.monotonic() + timeout_s
        while True:
            m = re.search(pattern, self.log_text())
            if m or time.monotonic() > deadline:
                return m
            time.sleep(0.05)

    def agent(self, **kwargs) -> RawAgent:
        return RawAgent(self.agent_port, self.host, **kwargs)

    def monitor_socket(self) -> socket.socket:
        return socket.create_connection((self.host, self.monitor_port), timeout=10)

    def stop(self, sig: int = signal.SIGTERM, timeout_s: float = 15.0) -> int:
        """Send ``sig`` and wait for the exit; kill if it does not come. Returns the exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        return self.proc.returncode


def start_server(args: Sequence[str], stderr_path: Path, env: Mapping[str, str] | None = None,
                 ready_timeout_s: float = READY_TIMEOUT_S, default_ports: bool = True,
                 expect_ready: bool = True, program: Sequence[str] | None = None,
                 preexec: Callable[[], None] | None = None) -> ServerProcess:
    """Start the server; with ``expect_ready`` wait for its ready line (else just start it).

    ``preexec`` runs in the child before the server starts (e.g. to lower a resource limit).
    """
    argv = list(program or [sys.executable, "-m", "server"])
    if default_ports:
        argv += ["--agent-port", "0", "--monitor-port", "0"]
    argv += list(args)
    # Hermetic: the developer's own GAITFORGE_* server settings must not leak into tests.
    full_env = {k: v for k, v in os.environ.items() if not k.startswith(("GAITFORGE_SERVER_", "GAITFORGE_HOST",
                                                                         "GAITFORGE_AGENT_PORT",
                                                                         "GAITFORGE_MONITOR_PORT"))}
    full_env.update(env or {})
    stderr_file = open(stderr_path, "wb")
    proc = subprocess.Popen(argv, cwd=REPO_ROOT, env=full_env, stdout=subprocess.PIPE, stderr=stderr_file,
                            stdin=subprocess.DEVNULL, text=True,
                            preexec_fn=_child_setup(preexec))
    stderr_file.close()
    sp = ServerProcess(proc, stderr_path)

    def pump() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            sp._stdout_lines.put(line)
        sp._stdout_lines.put(None)

    threading.Thread(target=pump, daemon=True).start()
    if not expect_ready:
        return sp
    try:
        line = sp._stdout_lines.get(timeout=ready_timeout_s)
    except queue.Empty:
        line = None
    m = READY_RE.search(line or "")
    if m is None:
        sp.stop(signal.SIGKILL)
        raise RuntimeError(f"server did not print its ready line (got {line!r}); log:\n{sp.log_text()[-3000:]}")
    sp.ready_line = line.strip()
    sp.host, sp.agent_port, sp.monitor_port = m.group(1), int(m.group(2)), int(m.group(4))
    return sp


@pytest.fixture
def server_factory(tmp_path: Path) -> Iterator[Callable[..., ServerProcess]]:
    """``server_factory(*args, env=None, **start_server_kwargs)``; all started servers die at teardown."""
    started: list[ServerProcess] = []

    def factory(*args: str, env: Mapping[str, str] | None = None, **kwargs) -> ServerProcess:
        sp = start_server(args, tmp_path / f"server{len(started)}.log", env=env, **kwargs)
        started.append(sp)
        return sp

    try:
        yield factory
    finally:
        for sp in started:
            sp.stop(signal.SIGKILL if sp.proc.poll() is None else signal.SIGTERM, timeout_s=5)


@pytest.fixture(scope="module")
def sync_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    """One sync-mode, no-real-time server for a whole test module (no beam noise)."""
    path = tmp_path_factory.mktemp("sync_server") / "server.log"
    sp = start_server(["--sync", "--no-real-time", "--no-beam-noise"], path)
    try:
        yield sp
    finally:
        sp.stop(signal.SIGKILL, timeout_s=5)
