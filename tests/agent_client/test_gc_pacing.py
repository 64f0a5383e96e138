"""The agent loop collects Python's cyclic garbage between cycles (agent_client/gc_pacing.py)."""

from __future__ import annotations

import gc
import weakref

import pytest

from agent_client.gc_pacing import CollectBetweenCycles

pytestmark = pytest.mark.fast


class _Node:
    def __init__(self) -> None:
        self.self_ref = self  # a reference cycle: only the cyclic collector frees it


def test_no_automatic_collection_inside_and_everything_restored_after():
    assert gc.isenabled()
    with CollectBetweenCycles():
        assert not gc.isenabled()
        assert gc.get_freeze_count() > 0, "what was alive before the loop is frozen out of collection"
    assert gc.isenabled()
    assert gc.get_freeze_count() == 0


def test_cyclic_garbage_made_in_the_loop_is_freed_by_collect_and_only_there():
    threshold0 = gc.get_threshold()[0]
    with CollectBetweenCycles() as pacing:
        node = _Node()
        alive = weakref.ref(node)
        del node
        for _ in range(3 * threshold0):  # well past the threshold: CPython would have collected by now
            _Node()
        assert alive() is not None, "a collection ran inside the cycle"
        generations = [pacing.collect() for _ in range(2)]
        assert generations[0] >= 0 and alive() is None
        assert generations[1] == -1, "nothing new was allocated: no second collection"


def test_collect_follows_cpythons_generation_thresholds():
    threshold0, threshold1, threshold2 = gc.get_threshold()
    seen = []
    with CollectBetweenCycles() as pacing:
        for _ in range((threshold1 + 1) * (threshold2 + 1) + 1):  # a generation-2 collection is due by then
            for _ in range(threshold0):
                _Node()
            seen.append(pacing.collect())
    assert seen.count(0) > seen.count(1) > seen.count(2) >= 1
