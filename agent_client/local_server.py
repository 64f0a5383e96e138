"""Start a gaitforge server subprocess on free ports (the OS picks them), and always stop it.

Used by the walk test when no ``--host`` is given, the gym stack and the trainers, and by tests.
The server is ``python -m server`` with the flags issue #2 defines; the process prints one
line naming its addresses when it listens, which is what :meth:`LocalServer.start`
waits for. The server gets SIGTERM when the process that started it dies, ``kill -9``
included (:func:`agent_client.launcher.die_with_parent`).
"""

from __future__ import annotations

import re
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from agent_client.launcher import die_with_parent

#: The server's ready line, e.g. "gaitforge server listening: agents 127.0.0.1:3100, monitor 127.0.0.1:3200 (...)".
#: Called with every LocalServer of this process once it listens (see :func:`on_server_start`).
_start_listeners: list[Callable[[LocalServer], None]] = []


def on_server_start(listener: Callable[[LocalServer], None]) -> Callable[[], None]:
    """Call ``listener(server)`` each time a LocalServer of this process is ready; returns the remover.

    For watchers of servers that start deep inside training and evaluation, e.g. the demo's
    browser viewer, which follows each new server. A listener's exception is the caller's bug and
    propagates from :meth:`LocalServer.start`.
    """
    _start_listeners.append(listener)
    return lambda: _start_listeners.remove(listener)


READY_LINE = re.compile(
    r"listening: agents (?P<ahost>[^\s,]+):(?P<aport>\d+), monitor (?P<mhost>[^\s,]+):(?P<mport>\d+)"
)


class ServerStartError(RuntimeError):
    """The server process exited or stayed silent instead of listening."""


class LocalServer:
    """``with LocalServer(...) as srv:`` runs ``python -m server`` on ``srv.agent_port``.

    ``extra_args`` are appended to the command line (e.g. ``["--ground-truth"]``).
    Both ports are 0 on the command line (the OS picks free ones, so parallel test
    runs never collide); the real ones are read from the ready line.
    The server's stderr goes to ``srv.log_path`` (shown in errors).
    """

    def __init__(
        self,
        *,
        sync: bool = True,
        real_time: bool = False,
        seed: int | None = None,
        extra_args: Sequence[str] = (),
        host: str = "127.0.0.1",
        start_timeout_s: float = 60.0,
    ) -> None:
        self.host = host
        self.agent_port = 0
        self.monitor_port = 0
        self.start_timeout_s = start_timeout_s
        cmd = [sys.executable, "-m", "server", "--host", host, "--agent-port", "0", "--monitor-port", "0"]
        cmd.append("--sync" if sync else "--no-sync")
        cmd.append("--real-time" if real_time else "--no-real-time")
        if seed is not None:
            cmd += ["--seed", str(seed)]
        cmd += list(extra_args)
        self.command = cmd
        self.ready_line: str | None = None
        self._proc: subprocess.Popen[str] | None = None
        self._log = tempfile.NamedTemporaryFile("w+", prefix="gaitforge-server-", suffix=".log", delete=False)
        self.log_path = Path(self._log.name)
        self._stdout_lines: list[str] = []
        self._ready = threading.Event()

    def start(self) -> LocalServer:
        self._proc = subprocess.Popen(
            self.command, stdout=subprocess.PIPE, stderr=self._log, text=True, bufsize=1,
            preexec_fn=die_with_parent,
        )
        threading.Thread(target=self._drain_stdout, daemon=True).start()
        deadline = time.monotonic() + self.start_timeout_s
        while time.monotonic() < deadline:
            if self._ready.wait(0.05):
                assert self.ready_line is not None
                match = READY_LINE.search(self.ready_line)
                assert match is not None
                self.agent_port, self.monitor_port = int(match["aport"]), int(match["mport"])
                for listener in _start_listeners:
                    listener(self)
                return self
            if self._proc.poll() is not None:
                tail = self.log_tail()
                self.stop()
                raise ServerStartError(f"server exited with code {self._proc.returncode} before listening:\n{tail}")
        tail = self.log_tail()
        self.stop()
        seen = "".join(self._stdout_lines[-5:])
        raise ServerStartError(
            f"server printed no ready line within {self.start_timeout_s} s; stdout:\n{seen}stderr:\n{tail}"
        )

    def _drain_stdout(self) -> None:
        assert self._proc is not None and self._proc.stdout is not None
        for line in self._proc.stdout:
            self._stdout_lines.append(line)
            if self.ready_line is None and READY_LINE.search(line):
                self.ready_line = line.strip()
                self._ready.set()

    @property
    def pid(self) -> int | None:
        """Process id of the server (None before :meth:`start`); kept after it exits."""
        return self._proc.pid if self._proc is not None else None

    @property
    def running(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    def log_tail(self, lines: int = 20) -> str:
        try:
            return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-lines:])
        except OSError:
            return ""

    def stop(self, grace_s: float = 5.0) -> int | None:
        """SIGTERM, wait ``grace_s``, then SIGKILL. Returns the exit code. Safe to call twice."""
        proc = self._proc
        if proc is None:
            return None
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=grace_s)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        self._log.close()
        self.log_path.unlink(missing_ok=True)
        return proc.returncode

    def __enter__(self) -> LocalServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
