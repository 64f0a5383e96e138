"""Game logs: the monitor stream written to a file (``--game-log FILE``).

Format (protocol.md, "Game logs"): plain text, one monitor message per line,
exactly the S-expression text the monitor port sends a freshly connected monitor
(no 4-byte length prefix). The first line of every file is a full state
``(...)(RSG 0 1)(...)``, later lines are partial ``(RDS 0 1)`` updates (a full
state again whenever the set of robots changes, as on the monitor port). A line
is written every MONITOR_INTERVAL_CYCLES cycles (25 Hz of simulated time),
whether or not a monitor is connected. RoboViz's log mode and ``viewer`` read it.

The encoder is the monitor port's own (:class:`server.scene_encoder.MonitorClientView`,
one per file), fed with :meth:`server.monitor_port.MonitorPort.snapshot`.

Files and durability:

- a name ending in ``.gz`` or ``.bz2`` is compressed as one stream (RoboViz 1.7's
  reader decodes only the first gzip member / bzip2 stream of a file). A ``.gz``
  log is sync-flushed every FLUSH_LINES lines: a killed server leaves a file whose
  lines decode up to the last flush (``zcat`` then warns of the missing end). A
  ``.bz2`` log is complete only once closed (bzip2 has no flush point);
- a plain file gets every line with one unbuffered write: a killed server leaves
  every line it wrote;
- SIGTERM / SIGINT / ``(killsim)`` close the file properly (the server's close).

Cuts (per-episode logs): :meth:`GameLog.cut` closes the current file and starts
the next one (its first line a full state again). The first file is FILE itself;
the file started by the k-th cut is ``<base>-<kkkk><suffix>`` next to it (``game.log``
-> ``game-0001.log``; ``run.log.gz`` -> ``run-0001.log.gz``). The file just closed can
be kept under a label (``<base>-<label><suffix>``, replacing an older file of that
label: ``keep best`` always holds the last episode kept as best) or discarded.
Labels are short atoms of letters, digits, ``_`` and ``-``: a client never names a
path, every file stays in FILE's directory.

A write error (disk full, file removed under a read-only mount ...) is logged once
and stops game logging; the server runs on.
"""

from __future__ import annotations

import bz2
import gzip
import logging
import os
import re
from pathlib import Path

from server.scene_encoder import MonitorClientView, MonitorSnapshot

log = logging.getLogger("server.game_log")

#: ``.gz`` logs: lines between sync flushes (2 s of simulated time at 25 Hz).
FLUSH_LINES = 50
#: gzip level: 6 is zlib's default (9 costs about twice the CPU for a few percent).
GZIP_LEVEL = 6
#: A label for a kept file: what may appear between ``<base>-`` and the suffix.
LABEL_RE = re.compile(r"[A-Za-z0-9_-]{1,32}")
_COMPRESSED_SUFFIXES = (".gz", ".bz2")


class GameLogError(OSError):
    """The game log file cannot be opened or written; the message names the file and the reason."""


def split_name(path: Path) -> tuple[str, str]:
    """``(base, suffix)`` of a log file name: ``game.log.gz`` -> ``("game", ".log.gz")``, ``run`` -> ``("run", "")``.

    The suffix is a compression suffix (if any) with the one extension before it.
    """
    name = path.name
    suffix = ""
    rest = name
    for comp in _COMPRESSED_SUFFIXES:
        if rest.endswith(comp) and len(rest) > len(comp):
            suffix, rest = comp, rest[: -len(comp)]
            break
    ext = os.path.splitext(rest)[1]
    if ext and len(ext) < len(rest):
        suffix, rest = ext + suffix, rest[: -len(ext)]
    return rest, suffix


def check_label(label: str) -> str:
    """``label`` if it may name a kept log file, else ValueError with the rule."""
    if not LABEL_RE.fullmatch(label):
        raise ValueError(f"log label {label[:40]!r} is not 1..32 characters of letters, digits, '_' and '-'")
    return label


class _SegmentFile:
    """One open log file: whole lines out, plain or through one compressed stream."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._raw = open(path, "wb", buffering=0)
        self._stream: gzip.GzipFile | bz2.BZ2File | None = None
        if path.name.endswith(".gz"):
            # One gzip member (RoboViz reads only the first), its name field empty: the same bytes every run.
            self._stream = gzip.GzipFile(filename="", mode="wb", compresslevel=GZIP_LEVEL, fileobj=self._raw,
                                         mtime=0)
        elif path.name.endswith(".bz2"):
            self._stream = bz2.BZ2File(self._raw, "wb")
        self._unflushed = 0

    def write_line(self, line: bytes) -> None:
        if self._stream is None:
            self._write_all(line)
            return
        self._stream.write(line)
        self._unflushed += 1
        if self._unflushed >= FLUSH_LINES and isinstance(self._stream, gzip.GzipFile):
            self._stream.flush()  # Z_SYNC_FLUSH: everything so far decodes (bzip2 has no such point)
            self._unflushed = 0

    def _write_all(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            n = self._raw.write(view)
            if not n:
                raise OSError("short write")
            view = view[n:]

    def close(self) -> None:
        try:
            if self._stream is not None:
                self._stream.close()  # the trailer; the raw file stays open until below
        finally:
            self._raw.close()

    def abandon(self) -> None:
        """Close after a failure, without writing what is pending."""
        for f in (self._stream, self._raw):
            try:
                if f is not None:
                    f.close()
            except OSError:
                pass


class GameLog:
    """The game log of one server: :meth:`write` each monitor cycle, :meth:`cut` between episodes.

    Opening creates (truncates) ``path``; GameLogError says why it cannot.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.first_path = Path(path)
        self._base, self._suffix = split_name(self.first_path)
        self._segments = 0
        self._file: _SegmentFile | None = None
        self._view = MonitorClientView()
        #: Why logging stopped (a write error), or None while it runs.
        self.failed: str | None = None
        self._file = self._open(self.first_path)

    @property
    def active(self) -> bool:
        """True while lines are being written (not failed, not closed)."""
        return self._file is not None

    @property
    def path(self) -> Path | None:
        """The file being written now (None once stopped)."""
        return self._file.path if self._file is not None else None

    def _segment_path(self, tag: str) -> Path:
        return self.first_path.with_name(f"{self._base}-{tag}{self._suffix}")

    def _open(self, path: Path) -> _SegmentFile:
        if path.is_dir():
            raise GameLogError(f"cannot write the game log {path}: it is a directory")
        try:
            f = _SegmentFile(path)
        except OSError as exc:
            raise GameLogError(f"cannot write the game log {path}: {exc.strerror or exc}") from None
        self._view = MonitorClientView()  # a fresh client: the first line is a full state
        log.info("game log: writing %s", path)
        return f

    def write(self, snap: MonitorSnapshot) -> None:
        """Append the next monitor message for ``snap`` (a no-op once stopped)."""
        if self._file is None:
            return
        text = self._view.message(snap)
        # Names that reach a monitor passed the text rule (no whitespace); "replace" keeps a slip harmless.
        line = text.replace("\n", " ").encode("ascii", errors="replace") + b"\n"
        try:
            self._file.write_line(line)
        except OSError as exc:
            self._fail(f"writing {self._file.path} failed: {exc.strerror or exc}")

    def _fail(self, reason: str) -> None:
        if self._file is not None:
            self._file.abandon()
            self._file = None
        self.failed = reason
        log.error("game log: %s; game logging stopped (the server goes on)", reason)

    def cut(self, keep: str | None = None, discard: bool = False) -> Path:
        """Close the current file and start the next one; return the new file's path.

        ``keep``: a label (:func:`check_label`): the closed file is renamed ``<base>-<label><suffix>``,
        replacing an older one. ``discard``: the closed file is deleted. Raises ValueError for a
        bad label or when logging has stopped, GameLogError when the next file cannot be opened
        (logging stops then).
        """
        if keep is not None:
            check_label(keep)
            if discard:
                raise ValueError("a log cut cannot both keep and discard the closed file")
        if self._file is None:
            raise ValueError(f"game logging has stopped ({self.failed or 'closed'})")
        closed = self._file
        self._file = None
        try:
            closed.close()
            if discard:
                closed.path.unlink(missing_ok=True)
            elif keep is not None:
                os.replace(closed.path, self._segment_path(keep))
        except OSError as exc:
            self._fail(f"closing {closed.path} failed: {exc.strerror or exc}")
            raise GameLogError(self.failed or "game log failed") from None
        self._segments += 1
        nxt = self._segment_path(f"{self._segments:04d}")
        try:
            self._file = self._open(nxt)
        except GameLogError as exc:
            self._fail(str(exc))
            raise
        return nxt

    def close(self) -> None:
        """Write what is pending and close (idempotent); errors are logged, not raised."""
        if self._file is None:
            return
        f, self._file = self._file, None
        try:
            f.close()
        except OSError as exc:
            self.failed = f"closing {f.path} failed: {exc.strerror or exc}"
            log.error("game log: %s", self.failed)
