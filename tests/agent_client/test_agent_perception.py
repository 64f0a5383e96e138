"""agent_client.perception: the one tolerant parser of server messages."""

import math

import numpy as np
import pytest

from agent_client.perception import parse_perception
from nao.model import nao_model

pytestmark = pytest.mark.fast

# simspark-protocol.md section 3.8, joined into one line as it is on the wire.
EXAMPLE_3_8 = (
    "(time (now 104.36))(GS (unum 1) (team left) (sl 0) (sr 0) (t 0.00) (pm BeforeKickOff))"
    "(hear MyTeam 0.00 self hi)(GYR (n torso) (rt 0.00 0.00 0.00))(ACC (n torso) (a 0.00 0.00 9.81))"
    "(HJ (n hj1) (ax 0.00))(HJ (n hj2) (ax 0.00))"
    "(See (G2R (pol 16.04 -3.75 0.88)) (G1R (pol 16.04 3.75 0.88)) (F1R (pol 18.88 32.01 -1.68))"
    " (F2R (pol 18.88 -32.01 -1.68)) (B (pol 1.12 0.00 -27.16))"
    " (P (team MyTeam) (id 2) (head (pol 2.50 36.87 0.00)) (rlowerarm (pol 2.56 33.23 -1.59))"
    "  (llowerarm (pol 2.67 36.75 -1.52)) (rfoot (pol 2.54 35.51 -12.03)) (lfoot (pol 2.61 37.52 -11.73)))"
    " (P (team MyTeam) (id 1) (rlowerarm (pol 0.19 -34.99 -22.56)) (llowerarm (pol 0.19 34.99 -22.56)))"
    " (L (pol 2.08 -60.00 -15.51) (pol 2.08 60.00 -15.51)) (L (pol 18.88 -32.01 -1.68) (pol 18.88 32.01 -1.68))"
    " (L (pol 14.52 11.93 -2.19) (pol 14.52 -11.93 -2.19)) (L (pol 18.88 32.01 -1.68) (pol 11.56 60.00 -2.75)))"
    "(HJ (n raj1) (ax 0.00))(HJ (n raj2) (ax 0.00))(HJ (n raj3) (ax 0.00))(HJ (n raj4) (ax 0.00))"
    "(HJ (n laj1) (ax 0.00))(HJ (n laj2) (ax 0.00))(HJ (n laj3) (ax 0.00))(HJ (n laj4) (ax 0.00))"
    "(HJ (n rlj1) (ax 0.00))(HJ (n rlj2) (ax 0.00))(HJ (n rlj3) (ax 0.00))(HJ (n rlj4) (ax 0.00))"
    "(HJ (n rlj5) (ax 0.00))"
    "(FRP (n rf) (c 0.00 -0.01 -0.01) (f 0.00 0.00 22.60))(HJ (n rlj6) (ax 0.00))"
    "(HJ (n llj1) (ax 0.00))(HJ (n llj2) (ax 0.00))(HJ (n llj3) (ax 0.00))(HJ (n llj4) (ax 0.00))"
    "(HJ (n llj5) (ax 0.00))"
    "(FRP (n lf) (c 0.00 -0.01 -0.01) (f 0.00 0.00 22.60))(HJ (n llj6) (ax 0.00))"
)


def test_reference_example_parses_completely():
    p = parse_perception(EXAMPLE_3_8.encode("ascii"))
    assert p.errors == []
    assert p.unknown == {}
    assert p.time_s == pytest.approx(104.36)
    gs = p.game_state
    assert (gs.unum, gs.team, gs.score_left, gs.score_right, gs.play_mode) == (1, "left", 0, 0, "BeforeKickOff")
    assert gs.game_time_s == 0.0
    np.testing.assert_allclose(p.acc_mps2, [0.0, 0.0, 9.81])
    np.testing.assert_allclose(p.gyro_dps, [0.0, 0.0, 0.0])
    assert set(p.joint_deg) == set(nao_model(0).joint_names)
    assert p.foot_force_n("lf") == pytest.approx(22.60)
    np.testing.assert_allclose(p.foot_pressure["rf"].center_m, [0.0, -0.01, -0.01])
    assert len(p.heard) == 1 and p.heard[0].is_self and p.heard[0].team == "MyTeam" and p.heard[0].message == "hi"
    v = p.vision
    assert set(v.objects_pol) == {"G2R", "G1R", "F1R", "F2R", "B"}
    np.testing.assert_allclose(v.ball_pol, [1.12, 0.0, -27.16])
    assert [(pl.team, pl.unum) for pl in v.players] == [("MyTeam", 2), ("MyTeam", 1)]
    assert set(v.players[0].parts_pol) == {"head", "rlowerarm", "llowerarm", "rfoot", "lfoot"}
    assert len(v.lines_pol) == 4 and v.lines_pol[0].shape == (2, 3)
    assert v.lines_pol[0][1, 1] == pytest.approx(60.0)


def test_non_vision_cycle_without_gs_unum_and_in_the_air():
    p = parse_perception("(time (now 1.00))(GS (sl 0) (sr 0) (t 0.00) (pm BeforeKickOff))(HJ (n hj1) (ax -3.5))")
    assert p.errors == []
    assert p.vision is None
    assert p.game_state.unum is None and p.game_state.team is None
    assert p.foot_force_n("lf") == 0.0
    assert np.all(np.isnan(p.acc_mps2))
    assert p.joint_deg == {"hj1": -3.5}


def test_nan_and_negative_zero_are_numbers_not_errors():
    p = parse_perception("(See (L (pol nan nan nan) (pol 2.00 -0.00 -10.00)))(HJ (n hj1) (ax -0.00))")
    assert p.errors == []
    line = p.vision.lines_pol[0]
    assert np.all(np.isnan(line[0]))
    assert line[1, 1] == 0.0
    assert p.joint_deg["hj1"] == 0.0


def test_unknown_tags_are_kept_and_extra_gs_fields_collected():
    text = "(AgentState (temp 48) (battery 75))(GS (t 1.0) (pm PlayOn) (k left) (ti (a) (b)))(Foo 1)(Foo 2)"
    p = parse_perception(text)
    assert p.errors == []
    assert set(p.unknown) == {"AgentState", "Foo"}
    assert len(p.unknown["Foo"]) == 2
    assert p.game_state.extra["k"] == ["left"]
    assert p.game_state.play_mode == "PlayOn"


def test_truncated_message_keeps_complete_predicates():
    cut = EXAMPLE_3_8[: EXAMPLE_3_8.index("(HJ (n llj6)") + 8]
    p = parse_perception(cut)
    assert any("syntax" in e for e in p.errors)
    assert "llj5" in p.joint_deg and "llj6" not in p.joint_deg
    assert p.time_s == pytest.approx(104.36)


def test_unmatched_close_paren_stops_like_simspark():
    p = parse_perception("(HJ (n hj1) (ax 1.00)))(HJ (n hj2) (ax 2.00))")
    assert p.joint_deg == {"hj1": 1.0}
    assert p.errors


@pytest.mark.parametrize(
    "text",
    [
        "(HJ (n hj1))",  # missing ax
        "(HJ (ax 1.0))",  # missing name
        "(ACC (n torso) (a 1 2))",  # too few numbers
        "(GYR (n torso))",  # no rt
        "(FRP (n lf) (c 0 0 0))",  # no f
        "(time)",
        "(GS (unum x) (t abc))",
        "(See (B 1 2 3) (P (id zz)) (L (pol 1 2 3)))",
        "(hear 1)",
        "((nested) list)",
        "(GT (pos 1 2) (rot (x)))",
        "\xff\xfe(time (now 1)",
    ],
)
def test_bad_pieces_are_reported_not_raised(text):
    p = parse_perception(text.encode("latin-1"))
    assert p.errors, f"expected an error description for {text!r}"


def test_bad_number_becomes_nan_and_rest_still_parsed():
    p = parse_perception("(ACC (n torso) (a 0.1 zz 9.8))(HJ (n hj2) (ax 4.25))")
    assert math.isnan(p.acc_mps2[1]) and p.acc_mps2[2] == pytest.approx(9.8)
    assert p.joint_deg["hj2"] == 4.25
    assert len(p.errors) == 1


def test_old_server_hear_without_team_and_direction():
    p = parse_perception("(hear 12.30 -45.5 hello)(hear T 1.0 30 a b)")
    assert p.heard[0].team is None and p.heard[0].direction_deg == -45.5 and p.heard[0].message == "hello"
    assert p.heard[1].team == "T" and p.heard[1].message == "a b"


def test_training_switches_in_see():
    p = parse_perception("(See (mypos -1.00 2.00 0.55) (myorien 12.50) (ballpos 0.00 0.00 0.04) (B (pol 1 0 -20)))")
    assert p.errors == []
    np.testing.assert_allclose(p.vision.mypos_m, [-1.0, 2.0, 0.55])
    assert p.vision.myorien_deg == 12.5
    np.testing.assert_allclose(p.vision.ballpos_m, [0.0, 0.0, 0.04])


def test_ground_truth_extension():
    p = parse_perception(
        "(GT (pos -3.00 0.50 0.38) (rot 0.00 0.00 0.71 0.71) (vel 0.30 0.00 0.00) (com -3.00 0.50 0.30)"
        " (lf -3.00 0.55 0.02) (rf -3.00 0.45 0.02) (yaw 90.0))"
    )
    assert p.errors == []
    gt = p.ground_truth
    np.testing.assert_allclose(gt.torso_pos_m, [-3.0, 0.5, 0.38])
    assert gt.torso_quat_xyzw.shape == (4,)
    np.testing.assert_allclose(gt.right_foot_m, [-3.0, 0.45, 0.02])
    assert gt.fields["yaw"][0] == 90.0


def test_type4_toe_perceptors():
    p = parse_perception("(FRP (n lf1) (c 0 0 0) (f 0 0 5.5))(HJ (n llj7) (ax 10.00))")
    assert p.foot_force_n("lf1") == 5.5 and p.joint_deg["llj7"] == 10.0


def test_joint_array_order_and_missing():
    p = parse_perception("(HJ (n hj2) (ax 2))(HJ (n hj1) (ax 1))")
    arr = p.joint_array_deg(["hj1", "hj2", "raj1"])
    assert arr[:2].tolist() == [1.0, 2.0] and math.isnan(arr[2])
