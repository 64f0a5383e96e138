"""Rate-limited logging for everything a client can make the server log.

A client decides how often it connects, sends bad input or trips an error, so no log line it
causes may be written unboundedly: :class:`LogLimiter` lets each kind of line through at most
``burst`` times, then refills ``per_s`` a second, and counts what it held back; the next line of
that kind that gets through says how many were suppressed. Per-client bad-input reports
(:meth:`server.agent_session.Connection.report`) have their own per-connection budget on top.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

#: Lines of one kind let through at once, and refilled per second afterwards.
DEFAULT_BURST = 10
DEFAULT_PER_S = 1.0
#: Kinds tracked; beyond that, new kinds share one bucket (the caller chooses kinds, not clients).
MAX_KINDS = 64
_SHARED = "(other)"


class LogLimiter:
    """Token buckets per kind of log line (``kind`` is a fixed string chosen by the server code)."""

    def __init__(self, burst: int = DEFAULT_BURST, per_s: float = DEFAULT_PER_S,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.burst = burst
        self.per_s = per_s
        self._clock = clock
        #: kind -> [tokens, last refill time, suppressed since the last line]
        self._buckets: dict[str, list[float]] = {}

    def allow(self, kind: str) -> tuple[bool, int]:
        """``(may log now, lines suppressed before this one)``; counts a suppressed line when not."""
        if kind not in self._buckets and len(self._buckets) >= MAX_KINDS:
            kind = _SHARED
        now = self._clock()
        bucket = self._buckets.get(kind)
        if bucket is None:
            bucket = self._buckets[kind] = [float(self.burst), now, 0]
        tokens = min(self.burst, bucket[0] + (now - bucket[1]) * self.per_s)
        bucket[1] = now
        if tokens >= 1.0:
            suppressed = int(bucket[2])
            bucket[0], bucket[2] = tokens - 1.0, 0
            return True, suppressed
        bucket[0] = tokens
        bucket[2] += 1
        return False, 0

    def log(self, logger: logging.Logger, level: int, kind: str, msg: str, *args: object,
            exc_info: bool = False) -> bool:
        """``logger.log(level, msg, *args)`` if ``kind`` has budget left; True when written."""
        ok, suppressed = self.allow(kind)
        if ok:
            if suppressed:
                msg += f" ({suppressed} similar line(s) suppressed)"
            logger.log(level, msg, *args, exc_info=exc_info)
        return ok
