"""Every kind of bad agent input gets a clear log line and never disturbs a well-behaved agent.

A synced, well-behaved agent ``good`` drives the cycles; the misbehaving agent ``bad`` has
not synced (so the server never waits for it) and is answered one perception per message.
"""

from __future__ import annotations

import socket
import struct
from collections.abc import Iterator

import pytest
from conftest import ServerProcess, good_agent, running_server
from helpers_agent import Perception, RawAgent, assert_disconnected, drive_until_answered

from simwire import encode_frame

MAX_FRAME_BYTES = 4096


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    with running_server(["--sync", "--no-real-time", "--no-beam-noise", "--max-frame-bytes", str(MAX_FRAME_BYTES),
                          "--sync-timeout", "20"], tmp_path_factory.mktemp("bad_input") / "server.log") as sp:
        yield sp


@pytest.fixture(scope="module")
def good(server: ServerProcess) -> Iterator[RawAgent]:
    with good_agent(server) as a:
        yield a


def assert_good_still_served(good: RawAgent) -> None:
    """The good agent's commands still act and its clock advances 0.02 per cycle."""
    p0 = good.exchange("(he1 0.3)(syn)")
    p1 = good.exchange("(syn)")
    p2 = good.exchange("(he1 0)(syn)")
    assert f"{p1.time_s - p0.time_s:.2f}" == "0.02" and f"{p2.time_s - p1.time_s:.2f}" == "0.02"
    assert p2.joint_deg["hj1"] > p0.joint_deg["hj1"] + 0.2


def bad_agent(server: ServerProcess, good: RawAgent, team: str = "Bad") -> RawAgent:
    """A second agent with a robot and a team that never sends (syn)."""
    b = server.agent()
    drive_until_answered(good, b, "(scene rsg/agent/nao/nao_hetero.rsg 2)")
    drive_until_answered(good, b, f"(init (unum 0)(teamname {team}))")
    return b


def send_bad(server: ServerProcess, good: RawAgent, bad: RawAgent, text: str | bytes,
             log_pattern: str) -> Perception:
    """Send ``text`` from ``bad``; expect an answer and ``log_pattern`` in the server log."""
    _, answer = drive_until_answered(good, bad, text)
    assert server.wait_for_log(log_pattern, 5.0), f"no log line matching {log_pattern!r}"
    return answer


def test_malformed_sexp_keeps_the_complete_predicates(server, good):
    with bad_agent(server, good) as b:
        before = send_bad(server, good, b, "(syn", r"malformed S-expression \(unterminated")
        send_bad(server, good, b, "(he1 1.0))(he2 garbage", r"malformed S-expression \(unmatched '\)'")
        _, after = drive_until_answered(good, b, "(say ok)")
        _, after = drive_until_answered(good, b, "(say ok)")
        assert after.joint_deg["hj1"] > before.joint_deg["hj1"] + 1.0, "the predicate before the error ran"
    assert_good_still_served(good)


def test_unknown_effector_is_logged_and_skipped(server, good):
    with bad_agent(server, good) as b:
        send_bad(server, good, b, "(kick 1 2)(he1 0)", r"unknown effector 'kick' ignored")
        send_bad(server, good, b, "(rle7 1.0)", r"unknown effector 'rle7' ignored")  # type 2 has no toes
    assert_good_still_served(good)


@pytest.mark.parametrize("text, pattern", [
    ("(he1)", r"bad \(he1 \.\.\.\) ignored: missing velocity"),
    ("(he2 abc)", r"bad \(he2 \.\.\.\) ignored: velocity in rad/s: not a number: abc"),
    ("(beam 1 2)", r"bad \(beam \.\.\.\) ignored: missing rot"),
    ("(init (unum x)(teamname Z))", r"bad \(init \.\.\.\) ignored: unum: not a number"),
    ("(scene)", r"bad \(scene \.\.\.\) ignored: missing scene file"),
    ("(say (a b))", r"bad \(say \.\.\.\) ignored: missing message"),
    ("(say this_message_is_far_too_long)", r"say message longer than 20 characters"),
])
def test_missing_or_non_numeric_arguments(server, good, text, pattern):
    with bad_agent(server, good) as b:
        send_bad(server, good, b, text, pattern)
    assert_good_still_served(good)


def test_nan_and_inf_are_dropped_and_the_old_velocity_stays(server, good):
    with bad_agent(server, good) as b:
        drive_until_answered(good, b, "(he1 0.5)")
        send_bad(server, good, b, "(he1 nan)", r"bad \(he1 \.\.\.\) ignored: velocity in rad/s is nan")
        _, p1 = drive_until_answered(good, b, "(say a)")
        _, p2 = drive_until_answered(good, b, "(he2 inf)")
        assert server.wait_for_log(r"velocity in rad/s is inf")
        assert p2.joint_deg["hj1"] > p1.joint_deg["hj1"] + 0.2, "sticky 0.5 rad/s kept after nan"
        send_bad(server, good, b, "(beam nan 0 0)", r"bad \(beam \.\.\.\) ignored: x is nan")
    assert_good_still_served(good)


def test_second_scene_is_refused(server, good):
    with bad_agent(server, good) as b:
        p = send_bad(server, good, b, "(scene rsg/agent/nao/nao_hetero.rsg 4)", r"second \(scene \.\.\.\) ignored")
        assert "rlj7" not in p.joint_deg and len(p.joint_deg) == 22
    assert_good_still_served(good)


def test_unsupported_scene_file(server, good):
    with server.agent() as b:
        b.send("(scene rsg/agent/soccerbot.rsg)")
        assert server.wait_for_log(r"unsupported scene file 'rsg/agent/soccerbot.rsg'")
        b.send("(scene rsg/agent/nao/nao_hetero.rsg 9)")
        assert server.wait_for_log(r"robot type 9 is not one of")
        good.exchange("(syn)")
        assert b.nothing_arrives(0.2), "no robot, so nothing is sent"
    assert_good_still_served(good)


def test_init_for_a_taken_unum_leaves_the_agent_without_team(server, good):
    with server.agent() as b:
        drive_until_answered(good, b, "(scene rsg/agent/nao/nao_hetero.rsg 1)")
        send_bad(server, good, b, "(init (unum 1)(teamname Good))",
                 r"init rejected: uniform number 1 of team 'Good' is already taken")
        for _ in range(3):
            _, p = drive_until_answered(good, b, "(say x)")
            assert "unum" not in p.gs
        send_bad(server, good, b, "(beam -1 -1 0)", r"\(beam \.\.\.\) ignored: no successful \(init \.\.\.\) yet")
        # A retry with a free number works.
        drive_until_answered(good, b, "(init (unum 5)(teamname Good))")
        _, p = drive_until_answered(good, b, "(say x)")
        assert p.gs.get("unum") == "5"
    assert_good_still_served(good)


def test_third_team_name_is_rejected(server, good):
    with bad_agent(server, good, team="Second"), server.agent() as c:
        drive_until_answered(good, c, "(scene rsg/agent/nao/nao_hetero.rsg 3)")
        send_bad(server, good, c, "(init (teamname Third))", r"invalid teamname 'Third': both sides are taken")
    assert_good_still_served(good)


def test_over_long_frame_disconnects_only_that_agent(server, good):
    b = bad_agent(server, good)
    b.send_raw(struct.pack(">I", MAX_FRAME_BYTES + 1) + b"(he1 1)")
    assert server.wait_for_log(rf"frame of {MAX_FRAME_BYTES + 1} bytes exceeds the limit of {MAX_FRAME_BYTES} bytes")
    assert_disconnected(b)
    assert_good_still_served(good)
    b.close()


def test_over_long_frame_from_a_synced_agent_does_not_stall_the_cycle(server, good):
    b = server.agent()
    drive_until_answered(good, b, "(scene rsg/agent/nao/nao_hetero.rsg 0)(syn)")
    # b is synced now: the server waits for it ... until its stream is dropped.
    good.send("(syn)")
    b.send_raw(struct.pack(">I", 1 << 30))
    good.recv()
    assert server.wait_for_log(r"frame of 1073741824 bytes exceeds the limit")
    assert_disconnected(b)
    assert_good_still_served(good)
    b.close()


def test_abrupt_disconnect_mid_frame(server, good):
    b = bad_agent(server, good)
    b.send_raw(struct.pack(">I", 100) + b"(he1 1")  # half a frame, then a reset
    b.sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
    b.sock.close()
    assert server.wait_for_log(r"\[Bad #\d+ \(right\)\] disconnected: (connection closed by the peer|connection error)")
    assert_good_still_served(good)


def test_non_ascii_bytes_are_replaced_and_logged(server, good):
    with bad_agent(server, good) as b:
        send_bad(server, good, b, b"(he1 \xff)", r"non-ASCII bytes")
    assert_good_still_served(good)


def test_monitor_port_accepts_and_ignores_commands(server, good):
    with server.monitor_socket() as m:
        m.sendall(encode_frame("(playMode NoSuchMode)"))
        assert server.wait_for_log(r"monitor #\d+ .*trainer command \(playMode NoSuchMode\) ignored")
        m.sendall(struct.pack(">I", 1 << 30))
        assert server.wait_for_log(r"monitor #\d+ .*disconnected: frame of 1073741824 bytes exceeds")
    assert_good_still_served(good)


def test_silent_synced_agent_is_disconnected_after_sync_timeout(server_factory):
    sp = server_factory("--sync", "--no-real-time", "--sync-timeout", "0.5")
    with sp.agent() as a, sp.agent() as b:
        a.handshake(0, team="Live")
        drive_until_answered(a, b, "(scene rsg/agent/nao/nao_hetero.rsg 0)(syn)")
        # b got a perception and never answers it: a is blocked only until the timeout.
        a.send("(syn)")
        p = a.recv(timeout_s=10)
        assert sp.wait_for_log(r"disconnected: no \(syn\) for 0.5 s in sync mode")
        for _ in range(5):
            p2 = a.exchange("(syn)")
        assert p2.time_s > p.time_s


def test_agent_that_stops_reading_is_dropped_without_blocking_others(server_factory):
    sp = server_factory("--no-sync", "--no-real-time", "--max-send-buffer-bytes", "65536")
    slow = socket.socket()
    slow.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    slow.connect((sp.host, sp.agent_port))
    slow.sendall(encode_frame("(scene rsg/agent/nao/nao_hetero.rsg 0)"))
    with sp.agent() as reader:
        reader.send("(scene rsg/agent/nao/nao_hetero.rsg 1)")
        last = 0.0
        # The reader keeps reading the free-running stream; the slow one never reads.
        while not sp.wait_for_log(r"disconnected: not reading: more than 65536 unsent bytes", 0.0):
            for _ in range(50):
                p = reader.recv()
                assert p.time_s > last
                last = p.time_s
            assert last < 600.0, "the slow agent was never dropped"
        for _ in range(20):
            assert reader.recv().time_s > last
    slow.close()
