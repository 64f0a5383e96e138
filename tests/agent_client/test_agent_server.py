"""The agent against the real gaitforge server subprocess (sync mode, no real time, free ports)."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from conftest import child_pids

from agent_client.agent import AgentConfig, NaoAgent
from agent_client.local_server import LocalServer
from nao.model import nao_model
from walk_engine import servo_velocities

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture
def server():
    srv = LocalServer(sync=True, real_time=False, seed=1, extra_args=["--ground-truth", "--no-beam-noise"])
    try:
        srv.start()
        yield srv
    finally:
        srv.stop()


class TargetEngine:
    """Stand-in walk engine with fixed joint targets (deg), so the servo path is checked exactly."""

    def __init__(self, targets_deg: dict[str, float]) -> None:
        self.targets_deg = targets_deg

    def reset(self) -> None:
        pass

    def step(self, command, sensors):
        return self.targets_deg


def test_handshake_unum_team_and_joints_follow_targets(server):
    targets = dict.fromkeys(nao_model(0).joint_names, 0.0)
    targets.update({"hj1": 30.0, "laj1": -40.0, "raj2": -20.0})
    agent = NaoAgent(
        AgentConfig(port=server.agent_port, unum=3, team="Alpha", beam=(-5.0, 1.0, 0.0), recv_timeout_s=20.0),
        engine=TargetEngine(targets),
        servo=servo_velocities,
        make_command=lambda vx, vy, turn: (vx, vy, turn),
        make_sensors=lambda **kw: kw,
    )
    agent.connect()
    try:
        agent.handshake()
        assert (agent.unum, agent.side) == (3, "left")
        times = []

        def record(_agent, perception):
            times.append(perception.time_s)
            return True

        agent.run(max_cycles=60, on_cycle=record)
        last = agent.last_perception
    finally:
        agent.close()
    assert agent.stats.bad_perceptions == 0, agent.stats.last_errors
    assert last.joint_deg["hj1"] == pytest.approx(30.0, abs=1.5)
    assert last.joint_deg["laj1"] == pytest.approx(-40.0, abs=1.5)
    assert last.joint_deg["raj2"] == pytest.approx(-20.0, abs=1.5)
    # sync mode: one 20 ms step per answered perception
    steps = [round(b - a, 3) for a, b in zip(times, times[1:])]
    assert set(steps) == {0.02}
    gt = last.ground_truth
    assert gt is not None and gt.torso_pos_m[0] == pytest.approx(-5.0, abs=0.3)


def test_walk_engine_stands_without_falling(server):
    agent = NaoAgent(AgentConfig(port=server.agent_port, unum=1, beam=(-4.0, -2.0, 0.0), recv_timeout_s=20.0))
    agent.connect()
    try:
        agent.handshake()
        agent.run(max_cycles=100)
        z = agent.last_perception.ground_truth.torso_pos_m[2]
    finally:
        agent.close()
    assert agent.stats.bad_perceptions == 0, agent.stats.last_errors
    assert z > 0.25, f"torso at {z:.3f} m after 2 s of standing"


def _agent_cmd(port: int, *extra: str) -> list[str]:
    return [sys.executable, "-m", "agent_client", "--port", str(port), "--recv-timeout", "20", *extra]


def test_count_two_runs_two_robots_to_completion(server):
    proc = subprocess.run(_agent_cmd(server.agent_port, "--count", "2", "--cycles", "30", "--team", "Duo"),
                          capture_output=True, text=True, timeout=120, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    assert "agent[Duo:1]" in proc.stderr and "agent[Duo:2]" in proc.stderr
    assert proc.stderr.count("done after 30 cycles") == 2


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_count_two_stops_both_on_signal(server, sig):
    proc = subprocess.Popen(_agent_cmd(server.agent_port, "--count", "2"), stderr=subprocess.PIPE, text=True,
                            cwd=REPO)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stderr), daemon=True)
    reader.start()
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and sum("beamed" in line for line in lines) < 2:
            time.sleep(0.1)  # wait until both agents are through the handshake and walking
        assert sum("beamed" in line for line in lines) == 2, "".join(lines)
        kids = child_pids(proc.pid)
        assert len(kids) == 2
        assert proc.poll() is None, "the launcher ended by itself"
        proc.send_signal(sig)
        assert proc.wait(timeout=30) == 0
        reader.join(10)
        assert sum("stopped after" in line for line in lines) == 2, "".join(lines)  # both shut down cleanly
        for kid in kids:
            assert not Path(f"/proc/{kid}").exists(), f"agent pid {kid} still running"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        reader.join(10)
        proc.stderr.close()


def test_server_going_away_ends_agent_with_exit_code_4():
    srv = LocalServer(sync=True, real_time=False)
    agent = None
    try:
        srv.start()
        agent = subprocess.Popen(_agent_cmd(srv.agent_port), stderr=subprocess.PIPE, text=True, cwd=REPO)
        lines: list[str] = []
        reader = threading.Thread(target=lambda: lines.extend(agent.stderr), daemon=True)
        reader.start()
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and not any("beamed" in line for line in lines):
            time.sleep(0.1)
        assert agent.poll() is None, "".join(lines)
        srv.stop()
        code = agent.wait(timeout=30)
        reader.join(10)
        err = "".join(lines)
    finally:
        srv.stop()
        if agent is not None:
            if agent.poll() is None:
                agent.kill()
                agent.wait()
            agent.stderr.close()
    assert code == 4, err
    assert "closed the connection" in err
    assert "ERROR" in err


def test_real_time_server_without_sync():
    srv = LocalServer(sync=False, real_time=True)
    try:
        srv.start()
        proc = subprocess.run(_agent_cmd(srv.agent_port, "--cycles", "50", "--command", "1,0,0"),
                              capture_output=True, text=True, timeout=120, cwd=REPO)
    finally:
        srv.stop()
    assert proc.returncode == 0, proc.stderr
    assert "done after 50 cycles" in proc.stderr and " 0 odd perceptions" in proc.stderr
