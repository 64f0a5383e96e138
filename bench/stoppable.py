"""Run a bench's main so that Ctrl-C, SIGTERM and SIGHUP stop every process it started (stdlib only).

The FC Portugal benches use it; ``fcp_fidelity.py`` also runs under FC Portugal's own Python,
so this module imports nothing of gaitforge.
"""

from __future__ import annotations

import signal
import sys
from collections.abc import Callable


def run_stoppable(name: str, run: Callable[[], int], stop_all: Callable[[], None]) -> int:
    """``run()``'s exit code; 130 when interrupted. ``stop_all()`` always runs last, uninterrupted."""

    def _term(signum: int, _frame: object) -> None:
        raise KeyboardInterrupt(f"signal {signum}")

    signal.signal(signal.SIGINT, signal.default_int_handler)  # also when started in the background
    signal.signal(signal.SIGTERM, _term)
    signal.signal(signal.SIGHUP, _term)
    try:
        return run()
    except KeyboardInterrupt:
        print(f"\n[{name}] interrupted; stopping everything it started", file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        stop_all()
