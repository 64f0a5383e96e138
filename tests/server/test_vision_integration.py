"""Vision and hearing over real sockets: See every 3rd cycle, geometry, training fields, noise, say/hear."""

from __future__ import annotations

import math
import signal
from collections.abc import Iterator

import numpy as np
import pytest
from conftest import ServerProcess, start_server
from helpers_agent import RawAgent, drive_until_answered
from helpers_monitor import parse_see

from nao import field as fld
from nao.model import CAMERA_REL_TORSO_M
from nao.spatial import quat_xyzw_to_matrix

EXACT = ["--sync", "--no-real-time", "--no-beam-noise", "--no-vision-noise", "--ground-truth"]


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    sp = start_server(EXACT, tmp_path_factory.mktemp("vision") / "server.log")
    try:
        yield sp
    finally:
        sp.stop(signal.SIGKILL, timeout_s=5)


def next_see(agent: RawAgent, max_cycles: int = 4):
    """Exchange (syn) until a perception with See arrives: (perception, parsed See)."""
    for _ in range(max_cycles):
        p = agent.exchange("(syn)")
        see = parse_see(p.text)
        if see is not None:
            return p, see
    raise AssertionError("no See within 4 cycles")


def head_pose(p) -> tuple[np.ndarray, np.ndarray]:
    """Head position and rotation from the GT torso pose (neck joints at 0)."""
    gt = p.ground_truth
    rot = quat_xyzw_to_matrix(gt["rot"])
    return np.asarray(gt["pos"]) + rot @ np.asarray(CAMERA_REL_TORSO_M), rot


def geometry(head: np.ndarray, rot: np.ndarray, point) -> tuple[float, float, float]:
    rel = rot.T @ (np.asarray(point, dtype=float) - head)
    d = float(np.linalg.norm(rel))
    h = (math.degrees(math.atan2(rel[1], rel[0])) - 90.0 + 180.0) % 360.0 - 180.0
    return d, h, math.degrees(math.asin(rel[2] / d))


def test_see_comes_every_third_cycle_after_hj2(server):
    with server.agent() as a:
        a.handshake(0, team="Cycle", beam=(-10.0, 5.0, 0.0))
        perceptions = [a.exchange("(syn)") for _ in range(12)]
        with_see = [k for k, p in enumerate(perceptions) if "See" in p.names]
        assert len(with_see) == 4 and all(b - a_ == 3 for a_, b in zip(with_see, with_see[1:]))
        names = perceptions[with_see[0]].names
        assert names[names.index("See") - 1] == "HJ" and "(HJ (n hj2)" in perceptions[with_see[0]].text.split(
            "(See")[0][-40:]
        assert perceptions[with_see[0]].text.split("(See")[1].split(")))")[-1].startswith("(HJ (n raj1)")


def test_flags_goals_and_ball_are_where_the_geometry_puts_them(server):
    with server.agent() as a:
        a.handshake(0, team="Geo", beam=(-5.0, 2.0, 30.0))
        for _ in range(25):  # let it settle
            a.exchange("(syn)")
        p, see = next_see(a)
        head, rot = head_pose(p)
        assert {"F1R", "G1R", "G2R", "B"} <= set(see["objects"]) and "F2R" not in see["objects"]  # F2R at h = -61
        for name, (d, h, v) in see["objects"].items():
            point = fld.BALL_START_POS_M if name == "B" else fld.landmark(name).pos_m
            ed, eh, ev = geometry(head, rot, point)
            assert d == pytest.approx(ed, abs=0.02 + 0.002 * ed), name
            assert h == pytest.approx(eh, abs=0.3), name
            assert v == pytest.approx(ev, abs=0.3), name
        # Lines come clipped: every endpoint is inside the +-60 deg cone.
        assert len(see["lines"]) >= 3
        for begin, end in see["lines"]:
            for _, h, v in (begin, end):
                assert abs(h) <= 60.0 and abs(v) <= 60.0
        # The --ground-truth training fields, in the left team's frame.
        assert see["mypos"] == pytest.approx(tuple(head), abs=0.02)
        assert see["myorien"] == pytest.approx(30.0, abs=1.0)
        assert see["ballpos"] == pytest.approx(fld.BALL_START_POS_M, abs=0.02)


def test_right_team_sees_flipped_training_fields_and_the_other_robot(server):
    with server.agent() as left, server.agent() as right:
        left.handshake(0, team="Lefties", beam=(-2.0, 0.0, 0.0))
        drive_until_answered(left, right, "(scene rsg/agent/nao/nao_hetero.rsg 0)(syn)")
        drive_until_answered(left, right, "(init (unum 4)(teamname Righties))(syn)")
        right.send("(beam -3 0 0)(syn)")
        left.send("(syn)")
        right.recv(), left.recv()
        see_l = see_r = None
        for _ in range(12):  # each robot's See comes every 3rd of its own perceptions, not in step
            right.send("(syn)")
            left.send("(syn)")
            pr, pl = right.recv(), left.recv()
            see_l = parse_see(pl.text) or see_l
            see_r = parse_see(pr.text) or see_r
            if see_l is not None and see_r is not None:
                break
        assert see_r is not None and see_l is not None
        # The right team's robot stands at field (3, 0) facing -x: in its team frame (-3, 0) facing 0 deg.
        assert see_r["mypos"][:2] == pytest.approx((-3.0, 0.0), abs=0.05)
        assert see_r["myorien"] == pytest.approx(0.0, abs=1.0)
        # The left robot at (-2, 0) facing +x sees the right one 5 m ahead, with team name and unum.
        others = [pl_ for pl_ in see_l["players"] if pl_["team"] == "Righties"]
        assert len(others) == 1 and others[0]["id"] == 4
        head_d = others[0]["parts"]["head"][0]
        assert head_d == pytest.approx(5.0, abs=0.1)
        # Own lower arms, never the own head.
        own = [pl_ for pl_ in see_l["players"] if pl_["team"] == "Lefties"]
        assert own and "head" not in own[0]["parts"] and "rlowerarm" in own[0]["parts"]


def test_say_is_heard_by_others_with_direction_and_team_and_by_self(server):
    with server.agent() as a, server.agent() as b:
        a.handshake(0, team="Talk", beam=(-1.0, 5.0, 0.0))
        drive_until_answered(a, b, "(scene rsg/agent/nao/nao_hetero.rsg 0)(syn)")
        drive_until_answered(a, b, "(init (unum 0)(teamname Talk))(syn)")
        b.send("(beam -4 5 0)(syn)")
        a.send("(syn)")
        b.recv(), a.recv()
        for _ in range(3):
            a.send("(syn)")
            b.send("(syn)")
            a.recv(), b.recv()
        a.send("(say hello42)(syn)")
        b.send("(syn)")
        pa, pb_ = a.recv(), b.recv()
        a.send("(syn)")
        b.send("(syn)")
        pa2, pb2 = a.recv(), b.recv()
        heard_self = [t for t in (pa.text, pa2.text) if "(hear Talk " in t]
        heard_b = [t for t in (pb_.text, pb2.text) if "(hear Talk " in t]
        assert heard_self and " self hello42)" in heard_self[0]
        assert heard_b
        # b stands at (-4, 5), a at (-1, 5): a is straight at +x, direction 0 in the left team's frame.
        direction = float(heard_b[0].split("(hear Talk ")[1].split()[1])
        assert direction == pytest.approx(0.0, abs=2.0)


def test_noise_is_on_by_default_and_seeded(tmp_path):
    texts = []
    for run, args in enumerate((["--seed", "5"], ["--seed", "5"], ["--seed", "6"])):
        sp = start_server(["--sync", "--no-real-time", "--no-beam-noise", *args], tmp_path / f"s{run}.log")
        try:
            with sp.agent() as a:
                a.handshake(0, team="Noise", beam=(-5.0, 0.0, 0.0))
                _, see = next_see(a)
                texts.append(see)
        finally:
            sp.stop(signal.SIGKILL, timeout_s=5)
    assert texts[0] == texts[1]  # same seed and config: the same See
    assert texts[0] != texts[2]
    # Different seeds: different noise draws, all of them small.
    diffs = [abs(x - y) for name in texts[0]["objects"].keys() & texts[2]["objects"].keys()
             for x, y in zip(texts[0]["objects"][name], texts[2]["objects"][name])]
    assert diffs and max(diffs) > 0.0 and max(diffs) < 1.5
