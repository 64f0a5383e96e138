"""Python's cyclic garbage collection between cycles, never inside one.

CPython runs a collection whenever allocations cross its thresholds, wherever that happens:
inside the parse of a perception or the walk engine's step. A generation-1 collection of the
agent took up to 14 ms next to a busy compile (bench/realtime_walk.py with ``gc.callbacks``),
and in real time an answer that misses the server's 20 ms cycle acts a step late. So the agent
loop turns automatic collection off and collects, by CPython's own thresholds, right after each
answer is sent, in the slack before the next perception.
"""

from __future__ import annotations

import gc
from types import TracebackType


class CollectBetweenCycles:
    """Context manager: automatic cyclic GC off inside, :meth:`collect` after each answer.

    On entry the objects alive so far (modules, the robot model, the walk engine's tables) are
    frozen out of collection (``gc.freeze``), so the occasional full collection scans only what
    the loop made since; on exit they are unfrozen and automatic collection is restored as it was.
    """

    def __enter__(self) -> CollectBetweenCycles:
        self._was_enabled = gc.isenabled()
        gc.disable()
        gc.freeze()
        return self

    def collect(self) -> int:
        """Collect the generations CPython would have collected by now; returns the generation (-1: none)."""
        count0, count1, count2 = gc.get_count()
        threshold0, threshold1, threshold2 = gc.get_threshold()
        if threshold0 <= 0 or count0 < threshold0:
            return -1
        # A collection of generation g counts one towards generation g + 1, as CPython's own does.
        generation = 2 if count1 >= threshold1 and count2 >= threshold2 else 1 if count1 >= threshold1 else 0
        gc.collect(generation)
        return generation

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        gc.unfreeze()
        if self._was_enabled:
            gc.enable()
