"""Pure server logic without sockets: effector parsing, game state rules, perception text."""

from __future__ import annotations

import math
import random

import pytest

from nao.model import nao_model
from server.effectors import (
    BeamRequest,
    InitRequest,
    JointVelocity,
    SayRequest,
    SceneRequest,
    SynRequest,
    parse_agent_message,
)
from server.game_state import BeamRejected, GameState, InitRejected
from server.perception import GroundTruth, PerceptionFormatter, format_ground_truth, format_gs, format_time
from simwire import fmt2

pytestmark = pytest.mark.fast

# -- effectors -------------------------------------------------------------------------------------


def test_typical_agent_message():
    msg = parse_agent_message("(he1 0.00)(he2 -0.50)(rle6 1.2e-1)(syn)")
    assert msg.problems == []
    assert msg.actions == [JointVelocity("he1", 0.0), JointVelocity("he2", -0.5), JointVelocity("rle6", 0.12),
                           SynRequest()]


def test_scene_init_beam_say():
    msg = parse_agent_message("(scene rsg/agent/nao/nao_hetero.rsg 3)(init (teamname UT) (unum 7))"
                              "(beam -3.5 0.0 45)(say hi_there)")
    assert msg.problems == []
    assert msg.actions == [SceneRequest("rsg/agent/nao/nao_hetero.rsg", 3), InitRequest(7, "UT"),
                           BeamRequest(-3.5, 0.0, 45.0), SayRequest("hi_there")]
    assert parse_agent_message("(scene rsg/agent/nao/nao.rsg)").actions == [SceneRequest("rsg/agent/nao/nao.rsg", 0)]
    assert parse_agent_message("(init (teamname X))").actions == [InitRequest(0, "X")]


@pytest.mark.parametrize("text, fragment", [
    ("(he1 1_0)", "not a number: 1_0"),
    ("(he1 0x10)", "not a number"),
    ("(he1 -inf)", "must be finite"),
    ("(he1 (1))", "not a number: (1)"),
    ("((he1) 1)", "predicate without a name"),
    ("()", "predicate without a name"),
    ("(drive 1 2 3)", "unknown effector 'drive'"),
    ("(scene rsg/agent/nao/nao_hetero.rsg 2.5)", "robot type 2.5 is not one of"),
    ("(say a(b)", "malformed"),
])
def test_bad_predicates_are_problems(text, fragment):
    msg = parse_agent_message(text)
    assert any(fragment in p.text for p in msg.problems), [p.text for p in msg.problems]


def test_one_bad_predicate_does_not_stop_the_others():
    msg = parse_agent_message("(he1 x)(he2 1)(bogus)(syn)")
    assert msg.actions == [JointVelocity("he2", 1.0), SynRequest()]
    assert len(msg.problems) == 2


def test_robot_specific_hinges():
    type0 = frozenset(nao_model(0).effector_names)
    problem = parse_agent_message("(lle7 1)", type0).problems[0]
    # Every unknown name shares one log budget (a client can invent a new name per predicate).
    assert problem.key == "unknown" and "'lle7'" in problem.text
    assert parse_agent_message("(lle7 1)").actions == [JointVelocity("lle7", 1.0)]


def test_fast_path_reads_every_message_as_the_general_parser_does():
    """The every-cycle fast path (hinges + syn) gives exactly the general parser's result, or defers to it."""
    from server.effectors import MAX_PREDICATES, _parse_any_message, _parse_flat_message

    rng = random.Random(3)
    type0 = frozenset(nao_model(0).effector_names)
    atoms = ["0.5", "-1.25", "+3", ".5", "1e-3", "2E+2", "7.", "1e999", "nan", "-inf", "0x1", "1_0", "", "1 2"]
    names = [*sorted(type0), "lle7", "syn", "beam", "he1x"]
    fast_taken = 0
    for _ in range(3000):
        parts = []
        for _ in range(rng.choice([1, 3, 22, 23, MAX_PREDICATES + 1])):
            name = rng.choice(names)
            parts.append("(syn)" if name == "syn" and rng.random() < 0.8 else f"({name} {rng.choice(atoms)})")
        text = rng.choice(["", " "]).join(parts) if rng.random() < 0.9 else "".join(parts) + rng.choice([" ", ")", "("])
        max_tokens = rng.choice([None, 2000, 60])
        general = _parse_any_message(text, type0, max_tokens)
        fast = _parse_flat_message(text, type0, max_tokens)
        if fast is not None:
            fast_taken += 1
            assert fast == general, text
            assert general.problems == []
        assert parse_agent_message(text, type0, max_tokens) == general, text
    assert fast_taken > 200  # the fast path is really exercised


# -- game state ------------------------------------------------------------------------------------


def game(**kwargs) -> GameState:
    return GameState(random.Random(0), **kwargs)


def test_init_positions_follow_simspark():
    g = game(robot_type_limits=False)
    left = [g.request_uniform("L", 0, 0) for _ in range(11)]
    assert [u.unum for u in left] == list(range(1, 12))
    assert left[0].torso_pos_m == pytest.approx((-14.2, 9.2, 0.4))
    assert left[1].torso_pos_m == pytest.approx((-14.2, 8.0, 0.4))
    # y would pass -10 after 17 spacings; the 11 players fit one column: 9.2 - 10 * 1.2 = -2.8
    assert left[10].torso_pos_m == pytest.approx((-14.2, -2.8, 0.4))
    assert all(u.side == "left" and u.model_yaw_deg == -90.0 for u in left)
    right = g.request_uniform("R", 0, 0)
    assert right.side == "right" and right.model_yaw_deg == 90.0
    assert right.torso_pos_m == pytest.approx((14.2, 9.2, 0.4))


def test_init_column_wraps_below_minus_ten():
    """SimSpark's init cursor only advances: released numbers do not give positions back."""
    g = game(robot_type_limits=False)
    for _ in range(11):
        g.request_uniform("L", 0, 0)
    for unum in range(2, 12):
        g.release("left", unum)
    more = [g.request_uniform("L", 0, 0).torso_pos_m for _ in range(10)]
    assert all(y >= -10.0 - 1e-9 for _, y, _ in more)
    assert more[0][:2] == pytest.approx((-14.2, -4.0))
    wrapped = [p for p in more if p[0] == pytest.approx(-13.4)]
    assert wrapped and wrapped[0][1] == pytest.approx(9.2)


def test_uniform_rules():
    g = game()
    g.request_uniform("A", 3, 0)
    with pytest.raises(InitRejected, match="already taken"):
        g.request_uniform("A", 3, 1)
    g.request_uniform("B", 0, 0)
    with pytest.raises(InitRejected, match="both sides are taken"):
        g.request_uniform("C", 0, 0)
    with pytest.raises(InitRejected, match="without"):
        g.request_uniform(None, 0, 0)
    # An emptied team frees its side.
    g.release("right", 1)
    assert g.request_uniform("C", 0, 0).side == "right"


def test_robot_type_limits_per_team():
    g = game()
    for _ in range(7):
        g.request_uniform("A", 0, 0)
    with pytest.raises(InitRejected, match="already has 7 robots of type 0"):
        g.request_uniform("A", 0, 0)
    g.request_uniform("A", 0, 1)
    g.request_uniform("A", 0, 1)
    # 9 of types 0+1 now; a third type-1 would break the two-type sum and the 3-types rule.
    with pytest.raises(InitRejected):
        g.request_uniform("A", 0, 1)
    g.request_uniform("A", 0, 2)
    assert len(g.teams["left"].players) == 10
    unlimited = game(robot_type_limits=False)
    for _ in range(11):
        unlimited.request_uniform("A", 0, 0)


def test_beam_clamps_flips_and_adds_seeded_noise():
    quiet = game(beam_noise=False)
    assert quiet.beam_target("left", 3.0, 12.0, 10.0) == ((0.0, 10.0, 0.4), -80.0)
    assert quiet.beam_target("right", -2.0, 1.0, 0.0) == ((2.0, -1.0, 0.4), 90.0)
    assert quiet.beam_target("left", -20.0, -1.0, 0.0)[0] == (-15.0, -1.0, 0.4)
    a = game().beam_target("left", -5.0, 0.0, 0.0)
    b = game().beam_target("left", -5.0, 0.0, 0.0)
    assert a == b, "same seed -> same noise"
    (x, y, _), yaw = a
    assert abs(x + 5.0) <= 0.05 and abs(y) <= 0.05 and abs(yaw + 90.0) <= 10.0 and (x, y) != (-5.0, 0.0)


def test_beam_only_before_kickoff_and_goals():
    g = game(beam_noise=False)
    g.set_play_mode("PlayOn")
    with pytest.raises(BeamRejected, match="PlayOn"):
        g.beam_target("left", -1.0, 0.0, 0.0)
    g.set_play_mode("Goal_Left")
    g.beam_target("left", -1.0, 0.0, 0.0)
    with pytest.raises(BeamRejected, match="non-finite"):
        g.beam_target("left", math.nan, 0.0, 0.0)


def test_game_clock_and_gs_tail():
    g = game()
    g.advance(0.02)
    assert g.gs_tail() == "(sl 0) (sr 0) (t 0.00) (pm BeforeKickOff))"
    g.set_play_mode("PlayOn")
    for _ in range(50):
        g.advance(0.02)
    g.set_score(2, 1)
    assert g.gs_tail() == "(sl 2) (sr 1) (t 1.00) (pm PlayOn))"
    g.game_time_s = 299.99
    g.advance(0.02)
    assert (g.half, g.play_mode) == (2, "BeforeKickOff")


# -- perception text -------------------------------------------------------------------------------


def test_perception_matches_the_reference_example_exactly():
    """simspark-protocol.md 3.8, without hear and See: the robot standing with all joints at 0."""
    model = nao_model(0)
    fmt = PerceptionFormatter(model)
    joints = dict.fromkeys(model.joint_names, 0.0)
    foot = ((0.0, -0.01, -0.01), (0.0, 0.0, 22.6))
    text = (format_time(104.36) + format_gs("(sl 0) (sr 0) (t 0.00) (pm BeforeKickOff))", 1, "left")
            + fmt.body((0.0, 0.0, 0.0), (0.0, 0.0, 9.81), joints, {"rf": foot, "lf": foot}))
    expected = (
        "(time (now 104.36))(GS (unum 1) (team left) (sl 0) (sr 0) (t 0.00) (pm BeforeKickOff))"
        "(GYR (n torso) (rt 0.00 0.00 0.00))(ACC (n torso) (a 0.00 0.00 9.81))"
        "(HJ (n hj1) (ax 0.00))(HJ (n hj2) (ax 0.00))"
        "(HJ (n raj1) (ax 0.00))(HJ (n raj2) (ax 0.00))(HJ (n raj3) (ax 0.00))(HJ (n raj4) (ax 0.00))"
        "(HJ (n laj1) (ax 0.00))(HJ (n laj2) (ax 0.00))(HJ (n laj3) (ax 0.00))(HJ (n laj4) (ax 0.00))"
        "(HJ (n rlj1) (ax 0.00))(HJ (n rlj2) (ax 0.00))(HJ (n rlj3) (ax 0.00))(HJ (n rlj4) (ax 0.00))"
        "(HJ (n rlj5) (ax 0.00))"
        "(FRP (n rf) (c 0.00 -0.01 -0.01) (f 0.00 0.00 22.60))(HJ (n rlj6) (ax 0.00))"
        "(HJ (n llj1) (ax 0.00))(HJ (n llj2) (ax 0.00))(HJ (n llj3) (ax 0.00))(HJ (n llj4) (ax 0.00))"
        "(HJ (n llj5) (ax 0.00))"
        "(FRP (n lf) (c 0.00 -0.01 -0.01) (f 0.00 0.00 22.60))(HJ (n llj6) (ax 0.00))"
    )
    assert text == expected


def test_vision_slot_feet_in_contact_and_number_format():
    model = nao_model(4)
    fmt = PerceptionFormatter(model)
    joints = {name: -0.001 * i for i, name in enumerate(model.joint_names)}
    joints["rlj7"] = math.nan
    body = fmt.body((1.005, -2.5, 3.14159), (0.0, 0.0, 9.81), joints, {"lf1": ((0, 0, 0), (1, 2, 3))},
                    vision="(See X)")
    assert body.index("(HJ (n hj2)") < body.index("(See X)") < body.index("(HJ (n raj1)")
    assert "(FRP (n lf1)" in body and "(FRP (n rf)" not in body and "(FRP (n lf)" not in body
    assert body.index("(FRP (n lf1)") < body.index("(HJ (n llj7)")
    assert "(HJ (n rlj7) (ax nan))" in body and "(HJ (n hj2) (ax -0.00))" in body
    for value in (1.005, -2.5, 3.14159):
        assert fmt2(value) in body


def test_gs_and_ground_truth_text():
    assert format_gs("(sl 0) (sr 0) (t 0.00) (pm PlayOn))") == "(GS (sl 0) (sr 0) (t 0.00) (pm PlayOn))"
    gt = GroundTruth((1, 2, 0.3849), (0, 0, -0.70711, 0.70711), (0.1, 0, 0), (1, 2, 0.3), (1, 2.055, 0.01),
                     (1, 1.945, 0.01))
    assert format_ground_truth(gt) == ("(GT (pos 1.000 2.000 0.385) (rot 0.000 0.000 -0.707 0.707) "
                                       "(vel 0.100 0.000 0.000) (com 1.000 2.000 0.300) (lf 1.000 2.055 0.010) "
                                       "(rf 1.000 1.945 0.010))")
