"""The server over real localhost sockets: handshake, perceptor formats, timing, sync, two agents."""

from __future__ import annotations

import math
import re

import pytest
from helpers_agent import ACC_RE, FRP_RE, GS_RE, GYR_RE, HJ_RE, TIME_RE, drive_until_answered

from nao.model import nao_model

#: he1 at 0.5 rad/s for one 20 ms cycle, degrees.
HE1_STEP_DEG = math.degrees(0.5 * 0.02)


def test_nothing_is_sent_before_scene_then_one_perception_per_message(sync_server):
    with sync_server.agent() as a:
        a.send("(he1 0.1)")
        assert a.nothing_arrives(0.3), "the server must send nothing before the robot exists"
        p = a.exchange("(scene rsg/agent/nao/nao_hetero.rsg 0)")
        assert p.names[:2] == ["time", "GS"]
        assert "unum" not in p.gs
        # rcssserver3d's reply to scene already carries a See (the robot hanging at its drop point).
        assert "(See " in p.text
        # Before its first (syn) the agent gets exactly one perception per message, never a flood.
        assert a.nothing_arrives(0.3)
        p2 = a.exchange("(init (unum 0)(teamname Hand))")
        assert p2.time_s > p.time_s
        assert a.nothing_arrives(0.3)


def test_handshake_gs_carries_unum_and_team_once(sync_server):
    with sync_server.agent() as a:
        a.exchange("(scene rsg/agent/nao/nao.rsg)(syn)")
        p = a.exchange("(init (unum 7)(teamname Once))(syn)")
        assert "unum" not in p.gs  # init runs in the step after this perception was built
        p = a.exchange("(syn)")
        assert p.gs["unum"] == "7" and p.gs["team"] in ("left", "right")
        assert re.search(r"\(GS \(unum 7\) \(team (left|right)\) \(sl 0\) \(sr 0\) \(t 0\.00\) \(pm BeforeKickOff\)\)",
                         p.text)
        p = a.exchange("(syn)")
        assert "unum" not in p.gs, "unum/team appear in exactly one GS"


@pytest.mark.parametrize("robot_type", [0, 4])
def test_every_perceptor_matches_simspark_text(sync_server, robot_type):
    model = nao_model(robot_type)
    with sync_server.agent() as a:
        a.handshake(robot_type, team=f"Fmt{robot_type}", beam=(-6.0, 2.0 * robot_type - 4.0, 0.0))
        for _ in range(15):
            p = a.exchange("(syn)")
        text = p.text
        assert TIME_RE.match(text)
        assert GS_RE.search(text) and GYR_RE.search(text) and ACC_RE.search(text)
        hj = HJ_RE.findall(text)
        assert len(hj) == len(model.joints)
        assert FRP_RE.search(text)
        # Order: time, GS, GYR, ACC, then sense_order (FRP only in contact, See absent: no vision yet).
        expected = [f"{kind} {name}" for kind, name in model.sense_order if kind != "See"]
        got = [f"{m.group(1)} {m.group(2)}" for m in re.finditer(r"\((HJ|FRP) \(n (\w+)\)", text)]
        assert got == [e for e in expected if not e.startswith("FRP") or e.split()[1] in p.frp]
        assert p.names[:4] == ["time", "GS", "GYR", "ACC"]
        # SimSpark's exact spacing: no space between predicates, single spaces inside.
        assert ")(" in text and "  " not in text and "\n" not in text
        assert not re.search(r"\d\.\d{3}", text), "perceptor numbers have exactly 2 decimals"
        # Standing still: gravity on ACC z, no rotation.
        assert p.acc_mps2[2] == pytest.approx(9.81, abs=0.3)
        assert all(abs(w) < 5.0 for w in p.gyro_dps)


def test_he1_turns_hj1_by_0573_deg_per_cycle_after_one_cycle_delay(sync_server):
    with sync_server.agent() as a:
        a.handshake(0, team="Neck", beam=(-8.0, 3.0, 0.0))
        for _ in range(10):
            p0 = a.exchange("(syn)")
        p1 = a.exchange("(he1 0.5)(syn)")  # built before the command was read
        p2 = a.exchange("(syn)")  # step after the reply to p0... still the old velocity
        later = [a.exchange("(syn)") for _ in range(5)]
        base = p0.joint_deg["hj1"]
        assert p1.joint_deg["hj1"] == pytest.approx(base, abs=0.05)
        # The reply to perception k acts in step k+2: p2 is the first to show the motion.
        assert p2.joint_deg["hj1"] - base == pytest.approx(HE1_STEP_DEG, abs=0.02)
        seq = [p2] + later
        for prev, cur in zip(seq, seq[1:]):
            assert cur.joint_deg["hj1"] - prev.joint_deg["hj1"] == pytest.approx(HE1_STEP_DEG, abs=0.02)  # HJ has 2 decimals
        total = later[-1].joint_deg["hj1"] - base
        assert total == pytest.approx(6 * HE1_STEP_DEG, abs=0.03)


def test_standing_type0_feet_carry_half_the_weight_each(sync_server):
    with sync_server.agent() as a:
        a.handshake(0, team="Stand", beam=(-3.0, -6.0, 0.0))
        for _ in range(60):
            p = a.exchange("(syn)")
        assert set(p.frp) == {"lf", "rf"}
        weight_n = nao_model(0).total_mass_kg * 9.81  # 45.2 N: about 22.6 N per foot
        fz = {name: f[2] for name, (_, f) in p.frp.items()}
        assert fz["lf"] + fz["rf"] == pytest.approx(weight_n, rel=0.05)
        for name in ("lf", "rf"):
            assert fz[name] == pytest.approx(weight_n / 2, abs=2.5), f"{name} carries {fz[name]} N"
            c, _ = p.frp[name]
            assert c[2] == pytest.approx(-0.01, abs=0.006), "centre of pressure at the sole (half foot thickness)"


def test_sync_mode_advances_time_by_exactly_002_per_synced_cycle(sync_server):
    with sync_server.agent() as a:
        a.handshake(0, team="Clock")
        times = [a.exchange("(syn)").time_s for _ in range(30)]
        steps = {f"{b - a_:.2f}" for a_, b in zip(times, times[1:])}
        assert steps == {"0.02"}


def test_two_agents_at_once_lockstep(sync_server):
    with sync_server.agent() as a, sync_server.agent() as b:
        a.handshake(0, team="Pair")
        # b joins while a runs: a keeps driving cycles until b's robot exists.
        pa, pb_ = drive_until_answered(a, b, "(scene rsg/agent/nao/nao_hetero.rsg 1)(syn)")
        assert pb_.time_s == pa.time_s
        b.send("(init (unum 0)(teamname Pair))(syn)")
        a.send("(syn)")
        b.recv(), a.recv()
        b.send("(syn)")
        a.send("(syn)")
        pb_, pa = b.recv(), a.recv()
        assert pb_.gs["unum"] == "2" and pb_.gs["team"] == pa.gs.get("team", "left")
        for _ in range(10):
            a.send("(syn)")
            b.send("(syn)")
            pa, pb_ = a.recv(), b.recv()
            assert pa.time_s == pb_.time_s
            assert len(pb_.joint_deg) == 22
        # While b holds back its (syn), a gets nothing: the server waits for every synced agent.
        a.send("(syn)")
        assert a.nothing_arrives(0.3)
        b.send("(syn)")
        p_after = a.recv()
        b.recv()
        assert f"{p_after.time_s - pa.time_s:.2f}" == "0.02"


def test_ground_truth_extension_is_off_by_default(sync_server):
    with sync_server.agent() as a:
        p = a.handshake(0, team="NoGT")
        assert "GT" not in p.names


def test_ground_truth_extension_reports_field_frame_pose(server_factory):
    sp = server_factory("--sync", "--no-real-time", "--ground-truth", "--no-beam-noise")
    with sp.agent() as a:
        a.handshake(0, team="Truth", beam=(-4.0, 1.5, 0.0))
        for _ in range(20):
            p = a.exchange("(syn)")
        assert p.names[:3] == ["time", "GS", "GT"]
        gt = p.ground_truth
        assert gt["pos"][:2] == pytest.approx((-4.0, 1.5), abs=0.03)
        assert gt["pos"][2] == pytest.approx(0.385, abs=0.02)
        # Facing +x: model yaw -90, quaternion (0, 0, -sin 45, cos 45).
        assert gt["rot"] == pytest.approx((0.0, 0.0, -0.7071, 0.7071), abs=0.02)
        assert all(abs(v) < 0.05 for v in gt["vel"])
        assert gt["com"][2] < gt["pos"][2]
        # Facing +x, the robot's left foot is at +y.
        assert gt["lf"][1] > gt["rf"][1]
        assert re.search(r"\(GT \(pos -?\d+\.\d{3} ", p.text)


def test_per_agent_worlds_keep_robots_apart(server_factory):
    sp = server_factory("--sync", "--no-real-time", "--ground-truth", "--no-beam-noise", "--world", "per-agent")
    assert "world=per-agent" in sp.ready_line
    with sp.agent() as a, sp.agent() as b:
        a.handshake(0, team="Solo")
        drive_until_answered(a, b, "(scene rsg/agent/nao/nao_hetero.rsg 0)(syn)")
        a_msgs = ["(beam -2 0 0)(syn)"] + ["(syn)"] * 30
        b_msgs = ["(init (unum 0)(teamname Solo))(beam -2 0 0)(syn)"] + ["(syn)"] * 30
        for text_a, text_b in zip(a_msgs, b_msgs):
            a.send(text_a)
            b.send(text_b)
            pa, pb_ = a.recv(), b.recv()
        # Both stand on the same spot, each alone in its own world.
        for p in (pa, pb_):
            assert p.ground_truth["pos"] == pytest.approx((-2.0, 0.0, 0.385), abs=0.03)


def scripted_run(sp) -> list[str]:
    """A fixed agent script; returns every perception text it received."""
    texts = []
    with sp.agent() as a:
        texts.append(a.exchange("(scene rsg/agent/nao/nao_hetero.rsg 0)(syn)").text)
        texts.append(a.exchange("(init (unum 0)(teamname Det))(syn)").text)
        texts.append(a.exchange("(beam -7 2 30)(syn)").text)
        for i in range(25):
            texts.append(a.exchange(f"(he1 {0.1 * (i % 7):.2f})(rle3 {-0.4 if i < 12 else 0.4})(syn)").text)
    return texts


def test_same_seed_same_perceptions_other_seed_other_beam_noise(server_factory):
    runs = {}
    for key, seed in (("a", "5"), ("b", "5"), ("c", "6")):
        sp = server_factory("--sync", "--no-real-time", "--ground-truth", "--seed", seed)
        runs[key] = scripted_run(sp)
        sp.stop()
    assert runs["a"] == runs["b"]
    assert runs["a"] != runs["c"]


def test_real_time_mode_streams_every_cycle_without_syn(server_factory):
    sp = server_factory("--real-time")
    with sp.agent() as a:
        a.send("(scene rsg/agent/nao/nao_hetero.rsg 0)")
        first = a.recv()
        a.send("(init (unum 0)(teamname RT))")
        # No (syn), no further messages: perceptions keep coming, one per 20 ms cycle.
        times = [first.time_s] + [a.recv().time_s for _ in range(25)]
        assert {f"{t1 - t0:.2f}" for t0, t1 in zip(times, times[1:])} == {"0.02"}


def test_sync_with_real_time_still_waits_and_advances_one_cycle_per_syn(server_factory):
    sp = server_factory("--sync", "--real-time")
    with sp.agent() as a:
        a.handshake(0, team="Both")
        times = [a.exchange("(syn)").time_s for _ in range(10)]
        assert {f"{t1 - t0:.2f}" for t0, t1 in zip(times, times[1:])} == {"0.02"}
        a.send("(syn)")
        a.recv()
        assert a.nothing_arrives(0.2), "synced: no perception without the next (syn)"


@pytest.mark.parametrize("decimals", [2, 3])
def test_decimals_sets_every_perception_number_format(server_factory, decimals):
    """--decimals 3 writes numbers as the SimSpark-SPL fork does (0.042), 2 as rcssserver3d 0.7.x (0.04)."""
    sp = server_factory("--sync", "--no-real-time", "--training-fields", "--decimals", str(decimals))
    with sp.agent() as a:
        a.handshake(0, team="Digits", beam=(-4.0, 1.5, 0.0))
        texts = [a.exchange("(syn)").text for _ in range(6)]
    text = next(t for t in texts if "(See " in t and "(FRP " in t)
    number = rf"-?\d+\.\d{{{decimals}}}"
    for pattern in (rf"\(time \(now {number}\)\)", rf"\(t {number}\)", rf"\(ax {number}\)", rf"\(rt {number} ",
                    rf"\(pol {number} {number} {number}\)", rf"\(ballpos {number} ", rf"\(c {number} "):
        assert re.search(pattern, text), (pattern, text[:300])
    assert not re.search(rf"\(ax -?\d+\.\d{{{5 - decimals}}}\)", text)
