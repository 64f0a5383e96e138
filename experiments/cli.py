"""What every ``python -m experiments.*`` command shares: exit codes, logging, signals, error reports.

A command's ``main`` parses its arguments, calls :func:`setup_logging` and runs its work through
:func:`run_command`::

    def main(argv: Sequence[str] | None = None) -> int:
        args = build_parser().parse_args(argv)
        setup_logging(args.verbose)
        return run_command(lambda: _evaluate(args), usage_errors=(RunFolderError,),
                           interrupted="evaluation interrupted (servers stopped)", failed="evaluation failed")

:func:`run_command` turns SIGTERM into ``KeyboardInterrupt``, as Ctrl-C is, so the ``finally``
blocks that stop a command's servers and workers run on either; a training loop that wants to stop
cleanly at its next episode end instead uses :class:`StopRequest` inside it.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from types import FrameType

EXIT_OK = 0
#: The work itself failed (the traceback is in the log).
EXIT_FAILED = 1
#: Bad arguments, config or run folder (reported before anything was started, where possible).
EXIT_USAGE = 2
#: Ctrl-C or SIGTERM (128 + SIGINT, the shell's code for a Ctrl-C).
EXIT_INTERRUPTED = 130

LOG_FORMAT = "%(asctime)s %(name)s %(levelname)s %(message)s"

log = logging.getLogger("experiments.cli")


def add_verbose_flag(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")


def setup_logging(verbose: bool = False) -> None:
    """Log records to stderr (INFO, DEBUG with ``verbose``) in the one format of every command."""
    logging.basicConfig(level=logging.DEBUG if verbose else logging.INFO, format=LOG_FORMAT, stream=sys.stderr)


@contextlib.contextmanager
def log_to_file(path: Path, level: int = logging.NOTSET) -> Iterator[logging.Handler]:
    """Copy the log records of ``level`` and above to ``path`` (a run folder's ``train.log``) while the block runs."""
    handler = logging.FileHandler(path)
    handler.setFormatter(logging.Formatter(LOG_FORMAT))
    handler.setLevel(level)
    root = logging.getLogger()
    root.addHandler(handler)
    try:
        yield handler
    finally:
        root.removeHandler(handler)
        handler.close()


def usage_error(message: object) -> int:
    """Print ``error: message`` to stderr; returns :data:`EXIT_USAGE`."""
    print(f"error: {message}", file=sys.stderr)
    return EXIT_USAGE


def _in_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()  # signal handlers can only be set there


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM raises ``KeyboardInterrupt`` while the block runs (in the main thread), as Ctrl-C does."""
    def on_term(_signum: int, _frame: FrameType | None) -> None:
        raise KeyboardInterrupt

    if not _in_main_thread():
        yield
        return
    old = signal.signal(signal.SIGTERM, on_term)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


class StopRequest:
    """SIGINT/SIGTERM as a request to stop: the first sets ``requested`` (the loop stops at its next
    stopping point and saves), the second raises ``KeyboardInterrupt`` (stop now). A context manager;
    outside the main thread it installs nothing."""

    def __init__(self, what: str = "stopping at the next episode end and saving a checkpoint") -> None:
        self.requested = False
        self._what = what
        self._old: dict[int, signal.Handlers | Callable[[int, FrameType | None], object] | int | None] = {}

    def __enter__(self) -> StopRequest:
        if _in_main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum: int, _frame: FrameType | None) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        log.warning("%s: %s (again: stop now)", signal.Signals(signum).name, self._what)

    def __exit__(self, *exc: object) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old = {}


def run_command(body: Callable[[], int], *, usage_errors: tuple[type[Exception], ...] = (), interrupted: str,
                failed: str, hint: str = "") -> int:
    """Run a command's work with SIGTERM as Ctrl-C and map how it ends to an exit code.

    ``body()``'s return value, else: one of ``usage_errors`` -> ``error: ...`` and :data:`EXIT_USAGE`;
    Ctrl-C / SIGTERM -> the ``interrupted`` line and :data:`EXIT_INTERRUPTED`; any other exception ->
    its traceback in the log, ``"<failed>: <exception>"`` (and ``hint`` on the next line) on stderr
    and :data:`EXIT_FAILED`.
    """
    with sigterm_as_interrupt():
        try:
            return body()
        except usage_errors as exc:
            return usage_error(exc)
        except KeyboardInterrupt:
            print(interrupted, file=sys.stderr)
            return EXIT_INTERRUPTED
        except Exception as exc:
            log.exception(failed)
            print(f"{failed}: {exc}" + (f"\n{hint}" if hint else ""), file=sys.stderr)
            return EXIT_FAILED
