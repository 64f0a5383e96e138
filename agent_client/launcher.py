"""``--count N``: run N agents as separate processes, one robot each, and stop them together.

Each child is ``python -m agent_client`` with the same arguments and its own
``--unum`` (first..first+N-1). Children run in their own sessions so a terminal
Ctrl-C reaches only the launcher, which then sends SIGTERM to every child,
waits, and kills stragglers. On Linux the children also get SIGTERM if the
launcher itself dies (``PR_SET_PDEATHSIG``).

:func:`die_with_parent` is the one place every child process of gaitforge gets that rule
(servers, workers, agents, bench helpers): pass it as ``preexec_fn`` to ``subprocess.Popen``,
or call it first thing in a ``multiprocessing`` child.
"""

from __future__ import annotations

import ctypes
import logging
import os
import signal
import subprocess
import sys
import time
from collections.abc import Sequence

log = logging.getLogger("agent_client.launcher")

#: Seconds to wait for children after SIGTERM before SIGKILL.
STOP_GRACE_S = 5.0


def die_with_parent() -> None:
    """``preexec_fn`` for ``subprocess.Popen``: ask Linux to SIGTERM the child when its parent exits.

    Also covers ``kill -9`` of the parent. If the parent is already gone by the time the rule is
    set (it died between fork and prctl), the child ends itself at once. Note Linux's "parent"
    is the thread that started the child: start long-lived children from a thread that outlives
    them (gaitforge starts them from the main thread). Best effort: does nothing where
    ``prctl(PR_SET_PDEATHSIG)`` is unavailable.
    """
    parent = os.getppid()
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        pr_set_pdeathsig = 1
        libc.prctl(pr_set_pdeathsig, signal.SIGTERM)
    except OSError:
        return
    if os.getppid() != parent:  # re-parented already: the signal will never come
        os.kill(os.getpid(), signal.SIGTERM)


class _Stop(Exception):
    pass


def launch(child_args: Sequence[Sequence[str]]) -> int:
    """Start one ``python -m agent_client`` per argument list; return the worst exit code.

    Returns 0 when every child ended with 0 or was stopped by the launcher.
    """
    procs: list[subprocess.Popen[bytes]] = []

    def on_signal(signum: int, _frame: object) -> None:
        raise _Stop(signal.Signals(signum).name)

    old_int = signal.signal(signal.SIGINT, on_signal)
    old_term = signal.signal(signal.SIGTERM, on_signal)
    stopped_by = None
    try:
        for args in child_args:
            cmd = [sys.executable, "-m", "agent_client", *args]
            procs.append(
                subprocess.Popen(cmd, start_new_session=True, preexec_fn=die_with_parent)
            )
            log.info("started agent pid %d: %s", procs[-1].pid, " ".join(args))
        while any(p.poll() is None for p in procs):
            time.sleep(0.1)
    except _Stop as stop:
        stopped_by = str(stop)
        log.info("%s: stopping %d agents", stopped_by, sum(p.poll() is None for p in procs))
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        _stop_all(procs)
        signal.signal(signal.SIGINT, old_int)
        signal.signal(signal.SIGTERM, old_term)
    codes = [p.returncode for p in procs]
    if stopped_by is not None:
        return 0
    failed = [c for c in codes if c != 0]
    for p in procs:
        if p.returncode != 0:
            log.error("agent pid %d exited with code %d", p.pid, p.returncode)
    return max((abs(c) for c in failed), default=0)


def _stop_all(procs: list[subprocess.Popen[bytes]]) -> None:
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + STOP_GRACE_S
    for p in procs:
        try:
            p.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            log.warning("agent pid %d ignored SIGTERM; killing it", p.pid)
            p.kill()
            p.wait()
