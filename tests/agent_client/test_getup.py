"""The get-up: posture from ACC, keyframe tables and interpolation (fast), and over localhost."""

from __future__ import annotations

import math
import signal

import numpy as np
import pytest
from helpers_monitor import MonitorClient

from agent_client.agent import AgentConfig, NaoAgent
from agent_client.getup import (
    FALL_CONFIRM_CYCLES,
    GetUp,
    GetUpState,
    KeyframePlayer,
    Posture,
    default_motions,
    parse_motion,
    posture_from_gravity,
)
from nao.model import GRAVITY_MPS2
from nao.spatial import tilt_deg

G = GRAVITY_MPS2


@pytest.mark.fast
@pytest.mark.parametrize(("acc", "posture"), [
    ((0.0, 0.0, G), Posture.UPRIGHT), ((0.0, -3.0, 9.3), Posture.UPRIGHT),
    ((0.0, -G, 0.0), Posture.FACE_DOWN), ((0.0, G, 0.5), Posture.FACE_UP),
    ((-G, 1.0, 0.0), Posture.RIGHT_SIDE), ((G, -1.0, 0.0), Posture.LEFT_SIDE),
    ((0.0, -7.0, -7.0), Posture.FACE_DOWN),  # head down on its chest
])
def test_posture_from_gravity(acc, posture):
    assert posture_from_gravity(np.array(acc)) is posture


@pytest.mark.fast
def test_posture_needs_a_gravity_direction():
    with pytest.raises(ValueError):
        posture_from_gravity(np.zeros(3))
    with pytest.raises(ValueError):
        posture_from_gravity(np.array([math.nan, 0.0, 9.8]))


@pytest.mark.fast
def test_table_mirrors_left_and_clips_to_ranges():
    m = parse_motion("t", "t_s lj3 lj2 aj2 laj1\n0.5 30 -10 -20 45 # comment\n0.25 200 0 0 0\n")
    first, second = m.keyframes
    assert first.duration_s == 0.5 and m.duration_s == pytest.approx(0.75)
    assert first.targets_deg["rlj3"] == first.targets_deg["llj3"] == 30.0  # pitch: same angle
    assert (first.targets_deg["rlj2"], first.targets_deg["llj2"]) == (-10.0, 10.0)  # roll: mirrored
    assert (first.targets_deg["raj2"], first.targets_deg["laj2"]) == (-20.0, 20.0)
    assert first.targets_deg["laj1"] == 45.0 and "raj1" not in first.targets_deg  # one named joint
    assert second.targets_deg["rlj3"] == 100.0  # clipped to the joint's range


@pytest.mark.fast
@pytest.mark.parametrize("table", ["lj3\n0.5 1", "t_s lj3\n0.5", "t_s lj3\n0 10", "t_s lj3\n0.5 x", "t_s",
                                   "t_s lj7\n0.5 1"])
def test_bad_tables_are_refused(table):
    with pytest.raises((ValueError, KeyError)):
        parse_motion("bad", table)


@pytest.mark.fast
def test_player_interpolates_from_the_start_angles():
    m = parse_motion("t", "t_s lj3\n0.1 10\n0.1 -10\n")
    p = KeyframePlayer(m, {"rlj3": 0.0, "llj3": 0.0}, dt_s=0.02)
    got = [p.targets()["rlj3"] for _ in range(12)]
    np.testing.assert_allclose(got, [2, 4, 6, 8, 10, 6, 2, -2, -6, -10, -10, -10], atol=1e-9)
    assert p.done


@pytest.mark.fast
def test_getup_starts_only_after_a_confirmed_fall():
    up = GetUp(0)
    joints = dict.fromkeys(default_motions(0)[Posture.FACE_UP].keyframes[0].targets_deg, 0.0)
    joints.update(hj1=0.0, hj2=0.0)
    assert up.update(np.array([0.0, 0.0, G]), np.zeros(3), joints) is None
    lying = np.array([0.0, G, 0.0])
    results = [up.update(lying, np.zeros(3), joints) for _ in range(FALL_CONFIRM_CYCLES + 5)]
    assert results[0] is None  # the filter needs a few cycles, then the confirmation
    assert up.active and results[-1] is not None
    for _ in range(60):  # settles (still, lying flat), then picks the face-up motion
        up.update(lying, np.zeros(3), joints)
    assert up.state is GetUpState.MOVING and up.posture is Posture.FACE_UP and up.attempts == 1


@pytest.mark.fast
def test_a_stale_lying_gravity_after_the_motion_is_no_fall():
    """After a motion the filtered gravity can lag (most ACC readings failed the gate while it ran):
    a few "lying" cycles in VERIFYING must not relax a standing robot into the lying pose."""
    up = GetUp(0)
    joints = dict.fromkeys(default_motions(0)[Posture.FACE_UP].keyframes[0].targets_deg, 0.0)
    lying, upright = np.array([0.0, G, 0.0]), np.array([0.0, 0.0, G])
    for _ in range(FALL_CONFIRM_CYCLES + 60):
        up.update(lying, np.zeros(3), joints)
    assert up.state is GetUpState.MOVING
    while up.state is GetUpState.MOVING:
        up.update(lying, np.zeros(3), joints)
    assert up.state is GetUpState.VERIFYING
    for _ in range(FALL_CONFIRM_CYCLES - 1):  # the filter still reads "lying"
        up.update(lying, np.zeros(3), joints)
    assert up.state is GetUpState.VERIFYING
    results = [up.update(upright, np.zeros(3), joints) for _ in range(20)]
    assert up.stood_up or results[-1] is None and up.state is GetUpState.WATCHING
    assert up.successes == 1


@pytest.mark.fast
def test_gravity_follows_the_gyro_while_acc_is_gated_out():
    """A fall whose ACC readings all fail the 1 g gate (limbs hitting the ground) is still seen: the
    gravity estimate turns with the gyro (here 90 deg forward in 0.5 s), and the posture is right."""
    up = GetUp(0)
    joints = dict.fromkeys(default_motions(0)[Posture.FACE_DOWN].keyframes[0].targets_deg, 0.0)
    impact = np.array([0.0, 0.0, 3.0 * G])
    for _ in range(25):
        up.update(impact, np.array([-180.0, 0.0, 0.0]), joints)  # d pitch/dt = -w_x: tipping forward
    for _ in range(FALL_CONFIRM_CYCLES + 1):
        up.update(impact, np.zeros(3), joints)
    assert up.active
    for _ in range(60):
        up.update(np.array([0.0, -G, 0.0]), np.zeros(3), joints)
    assert up.posture is Posture.FACE_DOWN


@pytest.mark.fast
def test_a_landing_shock_after_a_beam_is_no_fall():
    """After reset (a beam) the estimate starts upright: one shock reading 65 deg off that passes the
    gate, then readings that fail it, must not count as a fall."""
    up = GetUp(0)
    joints = dict.fromkeys(default_motions(0)[Posture.FACE_UP].keyframes[0].targets_deg, 0.0)
    spin = np.array([40.0, 0.0, 0.0])
    up.update(np.array([0.0, -8.8, 4.1]), spin, joints)
    for _ in range(3 * FALL_CONFIRM_CYCLES):
        up.update(np.array([0.0, 0.0, 2.5 * G]), spin, joints)
        spin = -spin  # rocking, no net turn
    assert not up.active


# --- over localhost -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def gt_server(tmp_path_factory):
    from conftest import start_server

    sp = start_server(["--sync", "--no-real-time", "--no-beam-noise", "--ground-truth"],
                      tmp_path_factory.mktemp("getup") / "server.log")
    try:
        yield sp
    finally:
        sp.stop(signal.SIGKILL, timeout_s=5)


# The TCP path is the same physics as bench/getup.py (a TCP trace matches an in-process replay to
# 0.1 deg for the first second); what differs from run to run is the cycle in which the monitor's
# gfReset lands (wall-clock timing), so the start state varies. Measured: face down stood and walked
# on in 11 of 11 runs; face up in 20 of 20 with the CMA-tuned face-up table (6 of 16 before it).
@pytest.mark.parametrize("pitch", [-90.0, 90.0])
def test_lying_robot_stands_up_and_walks_on(gt_server, pitch):
    agent = NaoAgent(AgentConfig(port=gt_server.agent_port, command=(1.0, 0.0, 0.0), get_up=True,
                                 beam=(-3.0, 0.0, 0.0)))
    try:
        agent.connect()
        agent.handshake()
        agent.run(max_cycles=20)
        with MonitorClient(gt_server.host, gt_server.monitor_port) as mon:
            mon.command(f"(gfReset (unum {agent.unum}) (team Left) (pos -3 0 0.05) (yaw -90) (pitch {pitch:g}) "
                        "(joints (raj1 -90) (laj1 -90)))")
        stood_cycle: int | None = None
        start_x = 0.0
        for k in range(int(9.0 / 0.02)):
            p = agent.receive()
            agent.act(p)
            gt = p.ground_truth
            assert gt is not None and gt.torso_pos_m is not None and gt.torso_quat_xyzw is not None
            if stood_cycle is None and k > 10 and agent.get_up is not None and agent.get_up.stood_up:
                stood_cycle, start_x = k, float(gt.torso_pos_m[0])
            if stood_cycle is not None:
                assert tilt_deg(gt.torso_quat_xyzw) < 45.0, "fell again while walking on"
                if gt.torso_pos_m[0] - start_x >= 0.5:
                    break
        assert stood_cycle is not None and stood_cycle * 0.02 <= 4.0, "did not stand within 4 s"
        assert gt.torso_pos_m[0] - start_x >= 0.5
    finally:
        agent.close()


def test_every_type_stands_up_from_both_faces_and_walks_on():
    """bench/getup.py's trials in-process, 10 per type and face (seeded, so the same every run): the
    per-type tables (GET_UP_TABLES_BY_TYPE) stand every type up within 4 s and walk it on, at least 8
    times in 10 (92-100 % over 100 starts per type and face: docs/walk_engine.md "Get-up")."""
    from bench.getup import run_trial
    from server.world import World

    failures = []
    for robot_type in range(5):
        with World() as world:
            for face in ("down", "up"):
                rng = np.random.default_rng([robot_type, 11])
                ok = sum(run_trial(world, robot_type, face, rng, 4.0, 1.0, 5.0).ok for _ in range(10))
                if ok < 8:
                    failures.append((robot_type, face, ok))
    assert not failures, f"(type, face, stood and walked on of 10): {failures}"
