"""say / hear rules (server/hearing.py)."""

from __future__ import annotations

import pytest

from server.hearing import HearingHub, say_message_error

pytestmark = pytest.mark.fast


def hub_with(*robots: tuple[int, str]) -> HearingHub:
    hub = HearingHub()
    for rid, side in robots:
        hub.add_listener(rid, side)
    return hub


POS = {1: (0.0, 0.0, 0.4), 2: (3.0, 4.0, 0.4), 3: (-3.0, 0.0, 0.4), 4: (49.0, 0.0, 0.4), 5: (51.0, 0.0, 0.4)}


def test_message_rules() -> None:
    assert say_message_error("hello123") is None
    assert say_message_error("x" * 20) is None
    assert "longer than 20" in (say_message_error("x" * 21) or "")
    for bad in ("a b", "a(b", "a)b", "caf\u00e9", "tab\tx"):
        assert "illegal character" in (say_message_error(bad) or ""), bad
    assert say_message_error("") is not None


def test_speaker_gets_self_and_teammates_hear_with_direction_and_team_label() -> None:
    hub = hub_with((1, "left"), (2, "left"), (3, "right"))
    assert hub.say(1, "left", "Alpha", POS[1], "hi", 12.5, POS) is None
    assert [m.sexp() for m in hub.collect(1)] == ["(hear Alpha 12.50 self hi)"]
    # Listener 2 at (3, 4): speaker is at atan2(-4, -3) in the left team's frame.
    assert [m.sexp() for m in hub.collect(2)] == ["(hear Alpha 12.50 -126.87 hi)"]
    # Listener 3 (right team) at (-3, 0): the speaker is at +x in the field frame, i.e. 180 deg in its frame.
    heard = hub.collect(3)
    assert len(heard) == 1 and heard[0].team_name == "Alpha"
    assert abs(abs(heard[0].direction_deg) - 180.0) < 1e-9  # type: ignore[arg-type]
    # Everything is delivered once.
    assert hub.collect(1) == [] and hub.collect(2) == [] and hub.collect(3) == []


def test_range_is_50_m() -> None:
    hub = hub_with((1, "left"), (4, "left"), (5, "left"))
    hub.say(1, "left", "A", POS[1], "far", 0.0, POS)
    assert len(hub.collect(4)) == 1
    assert hub.collect(5) == []


def test_capacity_one_message_per_team_every_two_cycles_first_wins() -> None:
    hub = hub_with((1, "left"), (2, "left"), (3, "right"), (6, "left"))
    pos = dict(POS)
    pos[6] = (1.0, 1.0, 0.4)
    heard_by_2: list[list[str]] = []
    for cycle in range(4):
        hub.say(1, "left", "A", pos[1], f"a{cycle}", 0.0, pos)  # teammate of 2
        hub.say(6, "left", "A", pos[6], f"b{cycle}", 0.0, pos)  # another teammate, later in the same cycle
        hub.say(3, "right", "B", pos[3], f"c{cycle}", 0.0, pos)  # opponent
        heard_by_2.append([m.message for m in hub.collect(2)])
        for rid in (1, 3, 6):
            hub.collect(rid)
    # Cycle 0: the first teammate message and the opponent's; cycle 1: nothing (capacity 1 < 2); cycle 2 again.
    assert heard_by_2 == [["a0", "c0"], [], ["a2", "c2"], []]


def test_own_team_and_opponent_capacities_are_separate() -> None:
    hub = hub_with((1, "left"), (2, "left"), (3, "right"))
    hub.say(3, "right", "B", POS[3], "opp", 0.0, POS)
    hub.say(1, "left", "A", POS[1], "mate", 0.0, POS)
    assert [m.message for m in hub.collect(2)] == ["mate", "opp"]


def test_dropped_says_report_why() -> None:
    hub = hub_with((1, "none"), (2, "left"))
    assert "no team" in (hub.say(1, "none", None, POS[1], "hi", 0.0, POS) or "")
    assert "illegal" in (hub.say(2, "left", "A", POS[2], "a(b", 0.0, POS) or "")
    assert hub.collect(1) == [] and hub.collect(2) == []


def test_self_message_is_the_last_of_the_cycle() -> None:
    hub = hub_with((1, "left"))
    hub.say(1, "left", "A", POS[1], "one", 1.0, POS)
    hub.say(1, "left", "A", POS[1], "two", 1.0, POS)
    assert [m.message for m in hub.collect(1)] == ["two"]


def test_removed_listener_hears_nothing() -> None:
    hub = hub_with((1, "left"), (2, "left"))
    hub.remove_listener(2)
    hub.say(1, "left", "A", POS[1], "hi", 0.0, POS)
    assert hub.collect(2) == []


@pytest.mark.parametrize("side,expected", [("left", 0.0), ("right", 180.0)])
def test_direction_ignores_listener_heading_and_flips_for_right(side: str, expected: float) -> None:
    hub = hub_with((1, "left"), (2, side))
    pos = {1: (5.0, 0.0, 0.4), 2: (0.0, 0.0, 0.4)}
    hub.say(1, "left", "A", pos[1], "x", 0.0, pos)
    (m,) = hub.collect(2)
    assert abs(m.direction_deg) == pytest.approx(expected)  # type: ignore[arg-type]
