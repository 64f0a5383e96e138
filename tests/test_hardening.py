"""Issue 14 over real sockets: nothing one client sends crashes the server, poisons the world or
starves the others; no child process outlives a killed parent.

One module server (sync, no real time, ground truth) with a synced, well-behaved agent ``good``
(Left #1) drives the cycles; misbehaving clients connect next to it. Cases that need other server
settings (file-descriptor limit, short timeouts) start their own server.
"""

from __future__ import annotations

import re
import resource
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from conftest import (
    REPO_ROOT,
    ServerProcess,
    child_pids,
    good_agent,
    running_server,
    start_server,
    wait_gone,
)
from helpers_agent import RawAgent, assert_disconnected, drive_until_answered

from server.limits import FLOOD_DROP_WINDOWS, MAX_FRAME_BYTES
from simwire import encode_frame, read_frame


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    args = ["--sync", "--no-real-time", "--no-beam-noise", "--ground-truth", "--sync-timeout", "30"]
    with running_server(args, tmp_path_factory.mktemp("hardening") / "server.log") as sp:
        yield sp


@pytest.fixture(scope="module")
def good(server: ServerProcess) -> Iterator[RawAgent]:
    with good_agent(server) as a:
        yield a


def cycles(good: RawAgent, n: int) -> list[str]:
    """Run ``n`` cycles with the good agent standing still; return its perception texts."""
    return [good.exchange("(syn)").text for _ in range(n)]


def assert_good_is_well(good: RawAgent, n: int = 30) -> None:
    """The good robot keeps standing on the floor, its perceptions are finite and its clock ticks."""
    texts = cycles(good, n)
    assert not any("nan" in t for t in texts), [t for t in texts if "nan" in t][:1]
    first, last = re.search(r"\(now ([\d.]+)\)", texts[0]), re.search(r"\(now ([\d.]+)\)", texts[-1])
    assert first and last and float(last[1]) - float(first[1]) == pytest.approx(0.02 * (n - 1), abs=1e-6)
    z = float(re.search(r"\(GT \(pos \S+ \S+ (\S+)\)", texts[-1])[1])
    assert 0.25 < z < 0.6, texts[-1][:300]


def new_bad_agent(server: ServerProcess, good: RawAgent) -> RawAgent:
    """An agent with a robot (not synced, so the cycles never wait for it)."""
    b = server.agent()
    drive_until_answered(good, b, "(scene rsg/agent/nao/nao_hetero.rsg 1)")
    return b


def monitor(server: ServerProcess) -> tuple[socket.socket, threading.Event]:
    """A monitor connection that keeps reading in a thread; the event is set while frames arrive."""
    sock = server.monitor_socket()
    got = threading.Event()

    def reader() -> None:
        try:
            while True:
                read_frame(sock)
                got.set()
        except (OSError, ConnectionError):
            pass

    threading.Thread(target=reader, daemon=True).start()
    return sock, got


# -- 1. non-ASCII team names ---------------------------------------------------------------------------

def test_non_ascii_team_name_is_refused_with_a_monitor_and_agents_watching(server, good):
    mon, got = monitor(server)
    watcher = new_bad_agent(server, good)
    drive_until_answered(good, watcher, "(init (unum 0)(teamname Watch))")
    bad = new_bad_agent(server, good)
    try:
        drive_until_answered(good, bad, b"(init (unum 2)(teamname \xc3\xa9t\xc3\xa9))")
        assert server.wait_for_log(r"bad \(init \.\.\.\) ignored: illegal character .* in team name", 5)
        assert_good_is_well(good)
        got.clear()
        cycles(good, 4)  # two monitor updates
        assert got.wait(5), "the monitor gets no more updates"
        # The watcher (which sees and hears the bad robot's world) is still served.
        _, p = drive_until_answered(good, watcher, "(he1 0)")
        assert "nan" not in p.text
        assert server.proc.poll() is None
    finally:
        mon.close()
        bad.close()
        watcher.close()


# -- 2. absurd numbers from the trainer port ----------------------------------------------------------

@pytest.mark.parametrize("command, reason", [
    ("(ball (vel 1e160 0 0))", r"ball vel x 1e\+160 m/s is outside \[-30, 30\]"),
    ("(ball (pos 0 0 -5))", r"ball pos z -5 m is outside \[0, 10\]"),
    ("(agent (unum 1) (team Left) (pos 1e308 0 0.4))", r"pos x 1e\+308 m is outside"),
    ("(agent (unum 1) (team Left) (move 0 0 0.4 1e30))", r"move yaw 1e\+30 deg is outside"),
    ("(gfReset (unum 1) (team Left) (pos -3 0 0.385) (joints (rlj3 1e308)))", r"joint rlj3 1e\+308 deg is outside"),
    ("(time 1e308)", r"time 1e\+308 s is outside \[0, 86400\]"),
    ("(score (left 1e18) (right 0))", r"left score 1e\+18 is outside \[0, 999\]"),
    ("(agent (unum 1) (team Left) (battery 1e300))", r"battery 1e\+300 is outside"),
])
def test_absurd_trainer_values_are_refused_and_the_world_stays_sound(server, good, command, reason):
    with server.monitor_socket() as mon:
        mon.sendall(encode_frame(command))
        cycles(good, 3)
        assert server.wait_for_log(reason, 5), f"no log line matching {reason!r}"
        assert_good_is_well(good, 40)
        p = good.exchange("(syn)")
        assert p.gs["sl"] == "0" and p.gs["sr"] == "0" and float(p.gs["t"]) < 1000


def test_a_ball_kick_in_range_still_works_and_a_new_robot_stands(server, good):
    with server.monitor_socket() as mon:
        mon.sendall(encode_frame("(ball (pos 1 1 0.042) (vel 5 0 0))"))
        cycles(good, 10)
    newcomer = server.agent()
    try:
        drive_until_answered(good, newcomer, "(scene rsg/agent/nao/nao_hetero.rsg 0)")
        drive_until_answered(good, newcomer, "(init (unum 0)(teamname Good))")
        cycles(good, 40)
        _, p = drive_until_answered(good, newcomer, "(he1 0)")
        assert 0.25 < p.ground_truth["pos"][2] < 0.6
    finally:
        newcomer.close()


# -- 5. a huge team name -------------------------------------------------------------------------------

def test_long_team_name_is_refused_and_log_lines_stay_short(server, good):
    bad = new_bad_agent(server, good)
    try:
        drive_until_answered(good, bad, "(init (unum 0)(teamname " + "N" * 7000 + "))")
        assert server.wait_for_log(r"team name longer than 32 characters \(7000\)", 5)
        assert max(len(line) for line in server.log_text().splitlines()) < 1000
        assert_good_is_well(good)
    finally:
        bad.close()


def test_frame_over_8_kib_disconnects_that_agent_only(server, good):
    bad = new_bad_agent(server, good)
    bad.send_raw(encode_frame(b"(init (unum 0)(teamname " + b"N" * (1 << 20) + b"))"))
    cycles(good, 3)
    assert_disconnected(bad)
    assert server.wait_for_log(rf"frame of \d+ bytes exceeds the limit of {MAX_FRAME_BYTES} bytes", 5)
    assert_good_is_well(good)


# -- 6. one client slows everyone: floods, log floods, deep nesting ------------------------------------

def test_flooding_connection_is_throttled_then_dropped(server, good):
    """A client sending maximum-size frames as fast as it can: throttled, then dropped; good stays served."""
    flood = socket.create_connection((server.host, server.agent_port))
    frame = encode_frame(b"(x)" * (MAX_FRAME_BYTES // 3))
    assert len(frame) - 4 <= MAX_FRAME_BYTES
    stop = threading.Event()
    dropped = threading.Event()

    def flooder() -> None:
        flood.settimeout(0.2)
        while not stop.is_set():
            try:
                flood.send(frame * 16)
            except TimeoutError:
                continue  # throttled: the server is not reading
            except OSError:
                dropped.set()
                return

    thread = threading.Thread(target=flooder, daemon=True)
    thread.start()
    try:
        for _ in range(FLOOD_DROP_WINDOWS * 40):  # it rests ever longer between reads before the drop
            good.exchange("(syn)")
            if dropped.is_set() and server.wait_for_log("disconnected: flooding", 0):
                break
        assert server.wait_for_log(r"over its input budget \(8192 bytes", 5), "never throttled"
        assert dropped.wait(5) and server.wait_for_log(r"disconnected: flooding: sent 4096\+ bytes", 5)
        assert_good_is_well(good)
    finally:
        stop.set()
        thread.join(5)
        flood.close()


def test_distinct_unknown_effectors_share_one_log_budget(server, good):
    bad = new_bad_agent(server, good)
    try:
        before = server.log_text().count("unknown effector")
        for k in range(10):
            text = "".join(f"(zz{k}x{i} 1)" for i in range(8))
            drive_until_answered(good, bad, text)
        cycles(good, 3)
        logged = server.log_text().count("unknown effector") - before
        assert 1 <= logged <= 3, logged
    finally:
        bad.close()


def test_deep_nesting_is_one_short_log_line_on_both_ports(server, good):
    bad = new_bad_agent(server, good)
    deep = "(" * 100_000 + ")" * 100_000
    try:
        bad.send_raw(encode_frame(deep[:MAX_FRAME_BYTES // 2] + deep[-MAX_FRAME_BYTES // 2:]))
        with server.monitor_socket() as mon:
            mon.sendall(encode_frame("(" * 4000 + ")" * 4000))
            cycles(good, 5)
            assert server.wait_for_log(r"agent #\d+ .*lists nested deeper than 64 levels", 5)
            assert server.wait_for_log(r"monitor #\d+ .*lists nested deeper than 64 levels", 5)
        log = server.log_text()
        assert "Traceback" not in log and "RecursionError" not in log
        assert_good_is_well(good)
    finally:
        bad.close()


# -- 7. unum outside 1..11 -----------------------------------------------------------------------------

@pytest.mark.parametrize("unum", ["99", "1000000000000000", "12"])
def test_unum_outside_1_to_11_is_refused(server, good, unum):
    bad = new_bad_agent(server, good)
    try:
        drive_until_answered(good, bad, f"(init (unum {unum})(teamname Good))")
        _, p = drive_until_answered(good, bad, "(he1 0)")
        assert "unum" not in p.gs
        assert server.wait_for_log(r"unum \(0 = server picks\) \d+ is outside \[0, 11\]", 5)
    finally:
        bad.close()


# -- 6. accept at the file-descriptor limit, handshake and partial-frame timeouts -----------------------

def test_accept_at_the_fd_limit_is_rate_limited_and_recovers(tmp_path: Path):
    def low_fd_limit() -> None:
        resource.setrlimit(resource.RLIMIT_NOFILE, (48, 48))

    sp = start_server(["--sync", "--no-real-time"], tmp_path / "server.log", preexec=low_fd_limit)
    held: list[socket.socket] = []
    try:
        for _ in range(80):
            held.append(socket.create_connection((sp.host, sp.agent_port), timeout=5))
        time.sleep(1.5)  # the server sits at its limit for a while (not a timing assert: it bounds the count)
        log = sp.log_text()
        failures = len(re.findall(r"accept failed: \[Errno 24\]", log))
        assert 1 <= failures <= 40, failures
        for s in held:
            s.close()
        held.clear()
        with sp.agent() as a:  # descriptors free again: a new agent is served
            a.handshake(0, team="Back")
        assert sp.proc.poll() is None
    finally:
        for s in held:
            s.close()
        sp.stop(signal.SIGKILL, timeout_s=5)


def test_handshake_and_partial_frame_timeouts_spare_handshaken_agents_and_monitors(tmp_path: Path):
    # Real time, so the robot that reads nothing for a while is not dropped for piling up perceptions.
    sp = start_server(["--no-sync", "--real-time", "--handshake-timeout", "3", "--partial-frame-timeout", "1"],
                      tmp_path / "server.log")
    try:
        silent = sp.agent()
        partial = sp.agent()
        partial.send_raw(encode_frame(b"(scene rsg/agent/nao/nao.rsg)")[:10])
        mon_partial = sp.monitor_socket()
        mon_partial.sendall(encode_frame(b"(playMode PlayOn)")[:8])
        mon_quiet = sp.monitor_socket()
        robot = sp.agent()
        robot.exchange("(scene rsg/agent/nao/nao.rsg)")
        robot.send_raw(encode_frame(b"(he1 0.1)")[:6])  # handshaken: an unfinished frame is its own business
        assert_disconnected(silent, 10)
        assert_disconnected(partial, 10)
        assert closed_by_server(mon_partial, 10)
        assert sp.wait_for_log(r"no valid \(scene \.\.\.\) within 3 s of connecting", 5)
        assert sp.wait_for_log(r"agent #\d+ .*disconnected: a frame left unfinished for 1 s", 5)
        assert sp.wait_for_log(r"monitor #\d+ .*disconnected: a frame left unfinished for 1 s", 5)
        # Well past both timeouts, the quiet monitor and the handshaken agent are still served.
        time.sleep(1.5)
        robot.send_raw(encode_frame(b"(he1 0.1)")[6:])  # the rest of its frame
        mon_quiet.settimeout(10)
        assert read_frame(mon_quiet) and "HJ" in robot.recv_text(10)
        assert len(re.findall(r"disconnected", sp.log_text())) == 3
        for c in (silent, partial, robot):
            c.close()
        mon_partial.close()
        mon_quiet.close()
    finally:
        sp.stop(signal.SIGKILL, timeout_s=5)


def closed_by_server(sock: socket.socket, timeout_s: float) -> bool:
    """Read (and discard) until EOF or a reset; False if the connection is still open after ``timeout_s``."""
    sock.settimeout(timeout_s)
    try:
        while sock.recv(1 << 16):
            pass
    except ConnectionResetError:
        pass
    except TimeoutError:
        return False
    return True


# -- 3. every child process dies with its parent, kill -9 included -------------------------------------

def _children_when_started(proc: subprocess.Popen, count: int, timeout_s: float = 90.0) -> set[int]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        kids = child_pids(proc.pid)
        if len(kids) >= count:
            return kids
        assert proc.poll() is None, f"parent exited with {proc.returncode}"
        time.sleep(0.1)
    raise AssertionError(f"parent started {len(child_pids(proc.pid))} of {count} children")


def _kill_9_leaves_no_child(argv: list[str], children: int, tmp_path: Path) -> None:
    log = open(tmp_path / "parent.log", "wb")
    proc = subprocess.Popen(argv, cwd=REPO_ROOT, stdout=subprocess.DEVNULL, stderr=log, stdin=subprocess.DEVNULL)
    log.close()
    try:
        kids = _children_when_started(proc, children)
        time.sleep(1.0)  # let them get going (past their start-up)
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
        assert wait_gone(kids) == set(), f"orphans after kill -9 of {argv[2]}: {(tmp_path / 'parent.log').read_text()[-2000:]}"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)


def test_kill_9_of_experiments_train_leaves_no_server_or_worker(tmp_path: Path):
    cfg = REPO_ROOT / "configs" / "cmaes.toml"
    argv = [sys.executable, "-m", "experiments.train", "--config", str(cfg), "--out", str(tmp_path / "run"),
            "--no-progress", "--set", "env.robots=1", "--set", "train.budget=1000"]
    _kill_9_leaves_no_child(argv, 2, tmp_path)


def test_kill_9_of_the_agent_launcher_and_the_worker_stack_leaves_no_child(tmp_path: Path, server):
    _kill_9_leaves_no_child([sys.executable, "-m", "agent_client", "--count", "2", "--port", str(server.agent_port),
                             "--team", "Kids"], 2, tmp_path)
    _kill_9_leaves_no_child([sys.executable, "scripts/worker_stack.py", "--control", "tcp://127.0.0.1:0"], 2,
                            tmp_path)
