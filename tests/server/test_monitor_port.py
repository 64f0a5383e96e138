"""The monitor/trainer port over real sockets: scene states, partial updates, every trainer command."""

from __future__ import annotations

import signal
from collections.abc import Iterator

import pytest
from conftest import ServerProcess, start_server
from helpers_agent import RawAgent, drive_until_answered
from helpers_monitor import MonitorClient, parse_see

ARGS = ["--sync", "--no-real-time", "--no-beam-noise", "--no-vision-noise", "--ground-truth"]


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    sp = start_server(ARGS, tmp_path_factory.mktemp("monitor") / "server.log")
    try:
        yield sp
    finally:
        sp.stop(signal.SIGKILL, timeout_s=5)


def monitor(sp: ServerProcess) -> MonitorClient:
    return MonitorClient(sp.host, sp.monitor_port)


def trainer(mon: MonitorClient, agent: RawAgent, command: str, cycles: int = 2):
    """Carry out a trainer command, then drive ``cycles`` cycles; return the last perception.

    The first perception after a command was built before it; the second shows its effect.
    """
    mon.command(command)
    p = None
    for _ in range(cycles):
        p = agent.exchange("(syn)")
    return p


def test_full_state_on_connect_and_partial_updates_follow_a_moved_robot(server):
    with monitor(server) as mon, server.agent() as a:
        text = mon.read_one()
        assert text.startswith("((FieldLength 30)") and "(RSG 0 1)" in text
        assert mon.model.meshes("models/naosoccerfield.obj")
        p = a.handshake(0, team="Moved", unum=1, beam=(-6.0, 3.0, 0.0))
        mon.drain()
        # The new robot is a structural change: a full state carries it.
        assert mon.model.full_states >= 2 and len(mon.model.meshes("naobody0.obj")) == 1
        assert mon.model.header["team_left"] == ["Moved"]
        p = trainer(mon, a, "(agent (unum 1) (team Left) (move 2 3 0.4 -90))", cycles=4)
        mon.drain()
        assert p.ground_truth["pos"][:2] == pytest.approx((2.0, 3.0), abs=0.02)
        assert mon.model.partial_updates > 0
        assert mon.model.body_position("naobody0.obj")[:2] == pytest.approx((2.0, 3.0), abs=0.02)
        # Facing +x after the move: the right lower arm is at -y of the torso.
        torso = mon.model.body_position("naobody0.obj")
        assert mon.model.body_position("rlowerarm.obj")[1] < torso[1] - 0.05
        # pos keeps the orientation.
        p = trainer(mon, a, "(agent (unum 1) (team Left) (pos -1 -1 0.4))", cycles=4)
        assert p.ground_truth["pos"][:2] == pytest.approx((-1.0, -1.0), abs=0.02)
        assert p.ground_truth["rot"] == pytest.approx((0.0, 0.0, -0.7071, 0.7071), abs=0.03)


def test_reqfullstate_and_several_monitors_and_a_stuck_one_never_stalls(server):
    stuck = MonitorClient(server.host, server.monitor_port, recv_buffer_bytes=4096)
    with server.agent() as a, monitor(server) as m1, monitor(server) as m2, stuck:
        a.handshake(0, team="Many", unum=1, beam=(-7.0, -3.0, 0.0))
        m1.drain(), m2.drain()
        start = a.exchange("(syn)").time_s
        for k in range(300):  # ``stuck`` never reads a byte meanwhile
            if k == 150:
                m1.command("(agent (unum 1) (team Left) (move 4 -2 0.4 -90))")
            p = a.exchange("(syn)")
        assert p.time_s == pytest.approx(start + 300 * 0.02, abs=1e-6)
        m1.drain(), m2.drain()
        assert len(m1.messages) >= 150 and len(m2.messages) >= 150  # every 2nd cycle
        assert m1.model.partial_updates >= 140
        fulls = m1.model.full_states
        m1.command("")  # just (reqfullstate): answered at once, even with no cycle running
        assert m1.model.full_states == fulls + 1
        assert "(RSG 0 1)" in m1.messages[-1]
        # The stuck monitor was skipped, not dropped, and catches up once it reads again.
        assert not server.wait_for_log(rf"monitor #\d+ .*:{stuck.sock.getsockname()[1]}\).* disconnected", 0.2)
        stuck.drain()
        for _ in range(6):
            a.exchange("(syn)")
        stuck.drain()
        assert stuck.model.body_position("naobody0.obj")[:2] == pytest.approx((4.0, -2.0), abs=0.03)


@pytest.mark.parametrize("command,gs", [
    ("(playMode PlayOn)", {"pm": "PlayOn"}),
    ("(kickOff Right)", {"pm": "KickOff_Right"}),
    ("(score (left 2) (right 3))", {"sl": "2", "sr": "3"}),
    ("(time 42.5)", {"t": "42.50"}),
    ("(playMode BeforeKickOff)", {"pm": "BeforeKickOff"}),
])
def test_game_state_commands_show_in_gs(server, command, gs):
    with server.agent() as a, monitor(server) as mon:
        a.handshake(0, team=f"Gs{abs(hash(command)) % 1000}", beam=(-8.0, 8.0, 0.0))
        p = trainer(mon, a, command)
        for key, value in gs.items():
            assert p.gs[key] == value, p.text[:120]
    with server.agent() as a, monitor(server) as mon:  # leave the clock as it was for other tests
        a.handshake(0, team="Reset", beam=(-8.0, 8.0, 0.0))
        trainer(mon, a, "(time 0)(score (left 0) (right 0))(playMode BeforeKickOff)")


def test_ball_commands_move_the_ball_for_monitors_and_vision(server):
    with server.agent() as a, monitor(server) as mon:
        a.handshake(0, team="Ball", beam=(-3.0, 0.0, 0.0))
        trainer(mon, a, "(ball (pos 1 0.5 0.042))", cycles=1)
        for _ in range(3):
            see = parse_see(a.exchange("(syn)").text)
            if see is not None:
                break
        mon.drain()
        assert see is not None and see["ballpos"] == pytest.approx((1.0, 0.5, 0.04), abs=0.02)
        assert mon.model.body_position("soccerball.obj") == pytest.approx((1.0, 0.5, 0.042), abs=0.01)
        trainer(mon, a, "(ball (vel 2 0 0))", cycles=10)
        mon.drain()
        assert mon.model.body_position("soccerball.obj")[0] > 1.2
        trainer(mon, a, "(ball (pos 0 0 0.042) (vel 0 0 0))", cycles=1)


def test_gf_reset_restores_the_exact_start_state(tmp_path):
    sp = start_server(ARGS, tmp_path / "reset.log")
    try:
        with sp.agent() as a, monitor(sp) as mon:
            a.handshake(0, team="Episode", unum=1, beam=(-5.0, 0.0, 0.0))
            reset = ("(gfReset (unum 1) (team Left) (pos -4 1 0.38) (yaw -90) "
                     "(joints (rlj3 20) (llj3 20) (rlj4 -40) (llj4 -40) (rlj5 20) (llj5 20) (laj1 -90) (rae1 -90)))")
            episodes = []
            for _episode in range(2):
                first = trainer(mon, a, reset, cycles=2)
                texts = [first] + [a.exchange("(syn)") for _ in range(15)]
                episodes.append(texts)
                assert first.joint_deg["rlj3"] == pytest.approx(20.0, abs=0.3)
                assert first.joint_deg["laj1"] == pytest.approx(-90.0, abs=0.3)
                assert first.joint_deg["raj1"] == pytest.approx(-90.0, abs=0.3)
                assert first.ground_truth["pos"][:2] == pytest.approx((-4.0, 1.0), abs=0.01)
                # Mess the robot up between the episodes: joints moving, a push by a trainer move.
                for _ in range(20):
                    a.exchange("(rle3 3)(lle4 -3)(he1 2)(rae2 -1)(syn)")
                trainer(mon, a, "(agent (unum 1) (team Left) (move 3 3 0.5 45))", cycles=3)
            # The same command gives the same trajectory: nothing of the messed-up state survived.
            for p1, p2 in zip(*episodes):
                assert p1.joint_deg == p2.joint_deg
                assert p1.ground_truth == p2.ground_truth
                assert p1.frp == p2.frp
    finally:
        sp.stop(signal.SIGKILL, timeout_s=5)


def test_select_push_back_repos_and_drop_ball(server):
    with server.agent() as a, monitor(server) as mon:
        a.handshake(0, team="Sel", unum=5, beam=(-4.0, -6.0, 0.0))
        team = a.exchange("(syn)").gs.get("team", "left")
        assert team == "left"
        p0 = trainer(mon, a, "(select (unum 5) (team Left))", cycles=2)
        p1 = trainer(mon, a, "(agent)", cycles=2)  # the selected player moves 2.5 m toward its own goal
        assert p1.ground_truth["pos"][0] == pytest.approx(p0.ground_truth["pos"][0] - 2.5, abs=0.05)
        p2 = trainer(mon, a, "(repos (unum 5) (team Left))", cycles=2)
        assert p2.ground_truth["pos"][1] < -10.0 and p2.ground_truth["pos"][0] < 0  # off the field, own half
        trainer(mon, a, "(select (unum -1))")
        p3 = trainer(mon, a, "(agent (unum 5) (team Left) (move -0.5 0 0.4 -90))(ball (pos 0 0 0.042))(dropBall)",
                     cycles=3)
        assert p3.gs["pm"] == "PlayOn"
        d = (p3.ground_truth["pos"][0] ** 2 + p3.ground_truth["pos"][1] ** 2) ** 0.5
        assert d == pytest.approx(2.0, abs=0.05)  # cleared to 2 m from the dropped ball
        trainer(mon, a, "(playMode BeforeKickOff)")


def test_bad_trainer_commands_are_reported_and_the_rest_runs(server):
    with server.agent() as a, monitor(server) as mon:
        a.handshake(0, team="Bad", unum=1, beam=(-9.0, -9.0, 0.0))
        unum = 1
        p = trainer(mon, a, "(agent (unum 99) (team Left) (pos 0 0 1))(dance 1)(score (left 7) (right 1))")
        assert p.gs["sl"] == "7"
        assert server.wait_for_log(r"trainer command \(agent \(unum 99\).*ignored: unum 99 is outside \[1, 11\]")
        assert server.wait_for_log(r"trainer command \(dance 1\) ignored: unknown trainer command")
        # Accepted without effect on the wire: battery/temperature (no Nao perceptor), getAck.
        trainer(mon, a, f"(agent (unum {unum}) (team Left) (battery 50) (temperature 40))(getAck)"
                        "(score (left 0) (right 0))")
        assert not server.wait_for_log(r"\(battery 50\).* ignored|\(getAck\) ignored", 0.3)


def test_kill_removes_the_robot_and_killsim_stops_the_server(tmp_path):
    sp = start_server(ARGS, tmp_path / "kill.log")
    try:
        with sp.agent() as a, sp.agent() as b, monitor(sp) as mon:
            a.handshake(0, team="Stay", unum=1)
            drive_until_answered(a, b, "(scene rsg/agent/nao/nao_hetero.rsg 0)(syn)")
            drive_until_answered(a, b, "(init (unum 2)(teamname Stay))(syn)")
            mon.drain()
            assert len(mon.model.meshes("naobody0.obj")) == 2
            trainer(mon, a, "(kill (unum 2) (team Left))", cycles=3)
            mon.drain()
            assert len(mon.model.meshes("naobody0.obj")) == 1
            assert sp.wait_for_log(r"disconnected: killed by a trainer")
            mon.send("(killsim)")
            a.send("(syn)")
            assert sp.proc.wait(10) == 0
    finally:
        sp.stop(signal.SIGKILL, timeout_s=5)
