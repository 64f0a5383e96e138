"""agent_client.walk_test: end to end against its own server, plus the summary and pose maths."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from agent_client.local_server import LocalServer
from agent_client.perception import parse_perception
from agent_client.position import GroundTruthSource, LegOdometrySource
from agent_client.walk_test import TrialResult, WalkTestConfig, format_table, summarize
from nao.spatial import quat_xyzw_to_matrix

REPO = Path(__file__).resolve().parents[2]


def test_one_metre_trial_end_to_end_writes_valid_json(tmp_path):
    out = tmp_path / "walk.json"
    trace = tmp_path / "trace.csv"
    proc = subprocess.run(
        [sys.executable, "-m", "agent_client.walk_test", "--type", "0", "--distance", "1", "--trials", "1",
         "--timeout-s", "60", "--json", str(out), "--trace", str(trace)],
        capture_output=True, text=True, timeout=240, cwd=REPO,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    doc = json.loads(out.read_text())
    assert set(doc) >= {"trials", "summary"}
    (trial,) = doc["trials"]
    assert set(trial) >= {"time_s", "speed_mps", "max_drift_m", "fell"}
    assert trial["estimated"] is False  # the local server sends ground truth: it measures
    assert trial["steering_estimated"] is True and "vision" in trial["steering_source"]  # the agent's own estimate steers
    assert "loc_errors_m" not in trial and trial["loc_error_median_m"] is not None
    assert "steered by: ESTIMATED (vision localization" in proc.stdout
    assert "measured by: ground truth (GT perceptor)" in proc.stdout and "localization error" in proc.stdout
    summary = doc["summary"]
    for key in ("time_s", "speed_mps"):
        assert set(summary[key]) == {"avg", "max", "min"}
    # How well the robot walks is the walk engine's business; the record must be consistent either way.
    if trial["reached"]:
        assert trial["fell"] is False and trial["distance_m"] >= 1.0
        assert trial["speed_mps"] * trial["time_s"] == pytest.approx(trial["distance_m"], rel=1e-6)
        assert summary["time_s"]["avg"] == pytest.approx(trial["time_s"])
        assert summary["falls"] == 0
    else:
        assert trial["time_s"] is None and trial["speed_mps"] is None
        assert trial["fell"] or trial["elapsed_s"] >= 60.0
        assert summary["time_s"]["avg"] is None and summary["falls"] == int(trial["fell"])
    assert summary["reached"] == int(trial["reached"])
    assert "speed_mps" in proc.stdout and f"falls: {summary['falls']}/1" in proc.stdout
    rows = trace.read_text().splitlines()
    assert rows[0].startswith("trial,time_s,x_m") and len(rows) > 10


def _walk_test_without_ground_truth(*args: str) -> subprocess.CompletedProcess:
    """``walk_test --host`` against a server of its own started without ``--ground-truth``."""
    srv = LocalServer(sync=True, real_time=False)
    try:
        srv.start()
        return subprocess.run(
            [sys.executable, "-m", "agent_client.walk_test", "--host", "127.0.0.1", "--port", str(srv.agent_port),
             "--distance", "0.5", "--trials", "1", *args],
            capture_output=True, text=True, timeout=240, cwd=REPO,
        )
    finally:
        srv.stop()


def test_external_server_without_ground_truth_falls_back_to_labelled_estimate(tmp_path):
    out = tmp_path / "walk.json"
    proc = _walk_test_without_ground_truth("--timeout-s", "30", "--json", str(out))
    assert proc.returncode == 0, proc.stderr[-3000:]
    (trial,) = json.loads(out.read_text())["trials"]
    assert trial["estimated"] is True and "ESTIMATED" in trial["position_source"]
    assert "positions are ESTIMATED" in proc.stdout
    assert trial["distance_m"] > 0.1 or trial["fell"]  # the odometry saw the robot move (or fall)


def test_interrupt_stops_its_server():
    proc = subprocess.Popen(
        [sys.executable, "-m", "agent_client.walk_test", "--distance", "15", "--trials", "3"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO,
    )
    server_pid = None
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and server_pid is None:
            time.sleep(0.2)
            for entry in Path("/proc").iterdir():
                if entry.name.isdigit():
                    try:
                        stat = (entry / "stat").read_text()
                        cmdline = (entry / "cmdline").read_bytes()
                    except OSError:
                        continue
                    if int(stat.rsplit(")", 1)[1].split()[1]) == proc.pid and b"server" in cmdline:
                        server_pid = int(entry.name)
        assert server_pid is not None
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
        assert proc.returncode == 130, f"exit {proc.returncode}; stdout:\n{out[-1500:]}\nstderr:\n{err[-3000:]}"
        assert not Path(f"/proc/{server_pid}").exists(), "the walk test left its server running"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
        proc.stderr.close()


def _trial(time_s, fell=False, drift=0.1):
    reached = time_s is not None
    return TrialResult(time_s=time_s, speed_mps=15.0 / time_s if reached else None, max_drift_m=drift, fell=fell,
                       reached=reached, distance_m=15.0 if reached else 3.0, elapsed_s=time_s or 9.0,
                       start_heading_deg=0.0, position_source="ground truth (GT perceptor)", estimated=False)


def test_summary_is_over_trials_that_reached():
    trials = [_trial(20.0), _trial(30.0), _trial(None, fell=True, drift=0.7)]
    s = summarize(trials)
    assert s["time_s"] == {"avg": 25.0, "max": 30.0, "min": 20.0}
    assert s["speed_mps"]["max"] == pytest.approx(0.75) and s["speed_mps"]["min"] == pytest.approx(0.5)
    assert (s["falls"], s["reached"], s["trials"], s["max_drift_m"]) == (1, 2, 3, 0.7)
    table = format_table(trials, s, WalkTestConfig())
    assert "fell" in table and "falls: 1/3" in table and "25.00" in table


def test_summary_with_no_successful_trial_has_nulls():
    s = summarize([_trial(None, fell=True)])
    assert s["time_s"] == {"avg": None, "max": None, "min": None} and s["falls"] == 1


def test_ground_truth_pose_heading_and_tilt():
    # model yaw -90 deg about z (facing +x): q = (0, 0, sin(-45), cos(-45))
    s = math.sin(math.radians(-45))
    c = math.cos(math.radians(-45))
    p = parse_perception(f"(GT (pos -3.0 1.0 0.35) (rot 0 0 {s:.6f} {c:.6f}) (vel 0 0 0))")
    pose = GroundTruthSource("left").update(p)
    assert pose.heading_deg == pytest.approx(0.0, abs=1e-3)
    assert pose.tilt_deg == pytest.approx(0.0, abs=1e-3)
    np.testing.assert_allclose(pose.pos_m, [-3.0, 1.0, 0.35])
    right = GroundTruthSource("right").update(p)
    np.testing.assert_allclose(right.pos_m, [3.0, -1.0, 0.35])
    assert abs(right.heading_deg) == pytest.approx(180.0, abs=1e-3)
    # lying on its face: rotated 90 deg about x
    q = np.array([math.sin(math.pi / 4), 0.0, 0.0, math.cos(math.pi / 4)])
    assert np.allclose(quat_xyzw_to_matrix(q) @ [0, 0, 1], [0, -1, 0], atol=1e-9)
    lying = GroundTruthSource().update(parse_perception(f"(GT (pos 0 0 0.05) (rot {q[0]} 0 0 {q[3]}))"))
    assert lying.tilt_deg == pytest.approx(90.0)


def test_leg_odometry_accumulates_steps():
    """A fake gait: each support foot slides from 5 cm ahead of the torso to 5 cm behind over 10 cycles."""
    state = {"k": 0}

    def foot_pose(joint_deg, side):
        k = state["k"]
        supporting = "left" if (k // 10) % 2 == 0 else "right"
        i = k % 10
        fwd = 0.05 - 0.1 * i / 9 if side == supporting else -0.05 + 0.1 * i / 9
        return np.array([-0.05 if side == "left" else 0.05, fwd, -0.3]), np.eye(3)

    src = LegOdometrySource(foot_pose, sole_below_ankle_m=0.04, start_xy_m=(-5.0, 1.0), start_heading_deg=0.0)
    poses = []
    for k in range(40):
        state["k"] = k
        lf, rf = (30.0, 0.0) if (k // 10) % 2 == 0 else (0.0, 30.0)
        text = (f"(GYR (n torso) (rt 0 0 0))(ACC (n torso) (a 0 0 9.81))(FRP (n lf) (c 0 0 0) (f 0 0 {lf}))"
                f"(FRP (n rf) (c 0 0 0) (f 0 0 {rf}))")
        poses.append(src.update(parse_perception(text)))
    assert src.estimated
    assert poses[0].pos_m[2] == pytest.approx(0.34)  # torso height above the sole
    np.testing.assert_allclose(poses[0].pos_m[:2], [-5.0, 1.0], atol=0.06)
    # four support phases of 0.1 m each; heading 0 means the robot's forward is +x
    assert poses[-1].pos_m[0] - poses[0].pos_m[0] == pytest.approx(0.4, abs=1e-6)
    assert poses[-1].pos_m[1] == pytest.approx(poses[0].pos_m[1], abs=1e-9)
    assert poses[-1].heading_deg == pytest.approx(0.0, abs=1e-6)


def test_position_source_choice_prefers_truth_and_labels_estimates():
    from agent_client.localization import VisionLocalizationSource
    from agent_client.position import VisionTruthSource
    from agent_client.walk_test import _choose_source, _choose_steering

    plain = parse_perception("(time (now 1.00))(HJ (n hj1) (ax 0))")
    gt = parse_perception("(GT (pos 0 0 0.35) (rot 0 0 0 1))")
    see = parse_perception("(See (mypos -1 0 0.5) (myorien 0))")
    assert isinstance(_choose_source([plain, gt], 0, "left"), GroundTruthSource)
    vision = _choose_source([plain, plain, see], 0, "left")
    assert isinstance(vision, VisionTruthSource) and not vision.estimated
    odometry = _choose_source([plain, plain, plain], 0, "left")
    assert isinstance(odometry, LegOdometrySource) and odometry.estimated
    # Steering never uses the server's truth: vision localization when See shows something, else odometry.
    flags = parse_perception("(See (F1R (pol 20 10 -1)) (G1R (pol 19 3 1)))")
    assert isinstance(_choose_steering([plain, gt, flags], 0), VisionLocalizationSource)
    assert isinstance(_choose_steering([plain, gt, see], 0), LegOdometrySource)  # mypos alone is not a landmark


@pytest.mark.fast
def test_line_hold_steers_back_to_the_line_not_just_the_heading():
    from agent_client.position import TorsoPose
    from agent_client.walk_test import line_hold_turn

    cfg = WalkTestConfig(heading_hold_gain=1.0, line_gain_rad_per_m=0.5, line_max_heading_rad=math.radians(20))

    def turn(y_m, heading_deg):
        return line_hold_turn(TorsoPose(np.array([0.0, y_m, 0.35]), 0.0, heading_deg), -3.0, cfg)

    assert turn(-3.0, 0.0) == 0.0
    assert turn(-2.8, 0.0) == pytest.approx(-0.1)  # left of the line, heading +x: turn right
    assert turn(-3.2, 0.0) == pytest.approx(0.1)
    assert turn(-2.8, -math.degrees(0.1)) == pytest.approx(0.0, abs=1e-12)  # already heading back
    assert turn(7.0, 0.0) == pytest.approx(-math.radians(20))  # far off: the target heading is capped
    assert turn(-3.0, 120.0) == -1.0  # and the command is clipped


@pytest.mark.fast
def test_line_hold_is_damped_by_the_heading_rate_by_default():
    from agent_client.position import TorsoPose
    from agent_client.walk_test import build_parser, line_hold_turn

    cfg = WalkTestConfig()
    assert cfg.heading_rate_gain_s > 0  # issue 11: the undamped hold swung type 1's heading until it fell
    on_line = TorsoPose(np.array([0.0, -3.0, 0.35]), 0.0, 0.0)
    assert line_hold_turn(on_line, -3.0, cfg, 0.5) == pytest.approx(-0.5 * cfg.heading_rate_gain_s)
    assert line_hold_turn(on_line, -3.0, cfg, math.nan) == 0.0
    args = build_parser().parse_args(["--heading-rate-gain", "0", "--heading-rate-window", "6"])
    assert args.heading_rate_gain == 0.0 and args.heading_rate_window == 6


def test_set_play_mode_reaches_the_server_and_monitor_port_needs_host():
    import socket

    from agent_client.walk_test import set_play_mode
    from simwire.framing import read_frame
    from viewer.scene import SceneState

    with LocalServer(sync=False, real_time=True) as srv:  # cycles (and monitor messages) without agents
        set_play_mode("127.0.0.1", srv.monitor_port, "PlayOn")
        scene = SceneState()
        with socket.create_connection(("127.0.0.1", srv.monitor_port), timeout=10) as mon:
            for _ in range(10):  # the play mode is in the message header once it changed
                scene.apply(read_frame(mon).decode())
                if scene.game.play_mode == "PlayOn":
                    break
        assert scene.game.play_mode == "PlayOn"
    proc = subprocess.run([sys.executable, "-m", "agent_client.walk_test", "--monitor-port", "3200"],
                          capture_output=True, text=True, timeout=60, cwd=REPO)
    assert proc.returncode == 2 and "--monitor-port needs --host" in proc.stderr


def test_steering_on_ground_truth_is_an_explicit_opt_in(tmp_path):
    out = tmp_path / "walk.json"
    proc = _walk_test_without_ground_truth("--steer-ground-truth")
    assert proc.returncode == 1 and "--steer-ground-truth: the server sends no GT perceptor" in proc.stderr
    proc = subprocess.run(
        [sys.executable, "-m", "agent_client.walk_test", "--distance", "0.5", "--trials", "1", "--steer-ground-truth",
         "--json", str(out)], capture_output=True, text=True, timeout=240, cwd=REPO)
    assert proc.returncode == 0, proc.stderr[-3000:]
    (trial,) = json.loads(out.read_text())["trials"]
    assert trial["steering_estimated"] is False and trial["steering_source"] == trial["position_source"]
    assert trial["loc_error_median_m"] is None  # nothing estimated, nothing to compare
