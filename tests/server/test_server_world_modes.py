"""--world shared versus per-agent: own clocks, own pace in sync mode, no seeing, hearing or touching."""

from __future__ import annotations

import signal
from collections.abc import Iterator

import pytest
from conftest import ServerProcess, start_server
from helpers_agent import RawAgent, drive_until_answered
from helpers_monitor import MonitorClient, parse_see

ARGS = ["--sync", "--no-real-time", "--no-beam-noise", "--no-vision-noise", "--ground-truth"]


@pytest.fixture(scope="module")
def per_agent(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    sp = start_server(ARGS + ["--world", "per-agent"], tmp_path_factory.mktemp("per_agent") / "server.log")
    try:
        yield sp
    finally:
        sp.stop(signal.SIGKILL, timeout_s=5)


def two_robots(sp: ServerProcess, a: RawAgent, b: RawAgent, team: str) -> None:
    """a and b with robots and teams, both beamed to the same spot (-2, 0)."""
    a.handshake(0, team=team, unum=1, beam=(-2.0, 0.0, 0.0))
    b.handshake(0, team=team, unum=2, beam=(-2.0, 0.0, 0.0))


def test_per_agent_worlds_step_at_their_own_pace(per_agent):
    with per_agent.agent() as a, per_agent.agent() as b:
        two_robots(per_agent, a, b, "Pace")
        ta0, tb0 = a.exchange("(syn)").time_s, b.exchange("(syn)").time_s
        # a runs 40 cycles while b says nothing: nobody waits for b.
        for _ in range(40):
            pa = a.exchange("(syn)")
        assert pa.time_s == pytest.approx(ta0 + 40 * 0.02, abs=1e-6)
        for _ in range(5):
            pb_ = b.exchange("(syn)")
        assert pb_.time_s == pytest.approx(tb0 + 5 * 0.02, abs=1e-6)
        # Each world keeps its own clock.
        assert pa.time_s - pb_.time_s > 0.5


def test_per_agent_robots_do_not_see_hear_or_touch_each_other(per_agent):
    with per_agent.agent() as a, per_agent.agent() as b, MonitorClient(per_agent.host, per_agent.monitor_port) as mon:
        two_robots(per_agent, a, b, "Alone")
        # The very same start state on the very same spot, in two worlds.
        mon.command("(gfReset (unum 1) (team Left) (pos -2 0 0.385) (yaw -90))"
                    "(gfReset (unum 2) (team Left) (pos -2 0 0.385) (yaw -90))")
        for _ in range(2):  # the two perceptions built before the reset
            a.exchange("(syn)"), b.exchange("(syn)")
        a.send("(say hello)(syn)")
        b.send("(say world)(syn)")
        got: dict[str, list] = {"a": [], "b": []}
        for _ in range(40):
            a.send("(syn)")
            b.send("(syn)")
            got["a"].append(a.recv())
            got["b"].append(b.recv())
        for name, perceptions in got.items():
            texts = " ".join(p.text for p in perceptions)
            assert "(hear Alone" in texts and " self " in texts  # own message only
            assert "hello" not in texts if name == "b" else "world" not in texts
            sees = [parse_see(p.text) for p in perceptions if "See" in p.names]
            assert sees
            for see in sees:
                assert [pl["id"] for pl in see["players"]] in ([], [1 if name == "a" else 2])
        # Same start, same spot, two worlds: the very same motion, nothing of the other robot in it.
        for pa, pb_ in zip(got["a"], got["b"]):
            assert pa.ground_truth == pb_.ground_truth
            assert pa.joint_deg == pb_.joint_deg


def test_trainer_commands_reach_the_world_of_the_addressed_robot(per_agent):
    with per_agent.agent() as a, per_agent.agent() as b, MonitorClient(per_agent.host, per_agent.monitor_port) as mon:
        two_robots(per_agent, a, b, "Addr")
        mon.command("(agent (unum 2) (team Left) (move 5 5 0.4 0))")
        for _ in range(3):
            pa, pb_ = a.exchange("(syn)"), b.exchange("(syn)")
        assert pb_.ground_truth["pos"][:2] == pytest.approx((5.0, 5.0), abs=0.02)
        assert pa.ground_truth["pos"][:2] == pytest.approx((-2.0, 0.0), abs=0.03)
        mon.drain()
        bodies = sorted(tuple(round(v, 1) for v in mon.model.body_position("naobody0.obj", k)[:2]) for k in range(2))
        assert bodies == [(-2.0, 0.0), (5.0, 5.0)]


def test_shared_world_robots_meet(tmp_path):
    sp = start_server(ARGS, tmp_path / "shared.log")
    try:
        with sp.agent() as a, sp.agent() as b:
            a.handshake(0, team="Meet", unum=1, beam=(-2.0, 0.0, 0.0))
            drive_until_answered(a, b, "(scene rsg/agent/nao/nao_hetero.rsg 0)(syn)")
            drive_until_answered(a, b, "(init (unum 2)(teamname Meet))(syn)")
            b.send("(beam -1 0 0)(syn)")
            a.send("(syn)")
            b.recv(), a.recv()
            seen = False
            for _ in range(6):
                a.send("(syn)")
                b.send("(syn)")
                pa, pb_ = a.recv(), b.recv()
                assert pa.time_s == pb_.time_s  # one clock
                see = parse_see(pa.text)
                if see is not None:
                    seen = any(pl["id"] == 2 for pl in see["players"])
            assert seen
    finally:
        sp.stop(signal.SIGKILL, timeout_s=5)
