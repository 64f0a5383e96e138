"""Kinematics of the SimSpark Nao: FK/IK round trip, CoM, consistency with the description."""

import math

import numpy as np
import pytest

from nao.model import ROBOT_TYPES, nao_model
from walk_engine.kinematics import kinematics, leg_ik, rotation_matrix

pytestmark = pytest.mark.fast

SIDES = ("left", "right")


def _random_leg_angles(leg, rng):
    """Angles within the joint limits, knee bent (away from the straight-leg singularity)."""
    q = np.array([rng.uniform(lo, hi) for lo, hi in leg.limits_rad])
    q[3] = rng.uniform(leg.limits_rad[3][0], math.radians(-5.0))
    return q


@pytest.mark.parametrize("robot_type", ROBOT_TYPES)
@pytest.mark.parametrize("side", SIDES)
def test_ik_inverts_fk_over_the_workspace(robot_type, side):
    kin = kinematics(robot_type)
    leg = leg_ik(robot_type, side)
    rng = np.random.default_rng(robot_type * 10 + len(side))
    for _ in range(300):
        q = _random_leg_angles(leg, rng)
        pos, rot = kin.foot_pose({n: math.degrees(a) for n, a in zip(leg.names, q)}, side)
        res = leg.solve(pos, rot, q[0])
        assert res.reachable
        np.testing.assert_allclose(res.angles_rad, q, atol=1e-9)


@pytest.mark.parametrize("robot_type", ROBOT_TYPES)
def test_fk_of_ik_reaches_level_foot_targets(robot_type):
    """Level feet below the hip at walking heights: FK(IK(target)) == target."""
    kin = kinematics(robot_type)
    for side in SIDES:
        leg = leg_ik(robot_type, side)
        for dx, dy, h in ((0.0, 0.0, 0.17), (0.04, -0.03, 0.15), (-0.05, 0.02, 0.19), (0.0, 0.0, 0.21)):
            target = leg.hip_m + np.array([dx, dy, -h])
            res = leg.solve(target, np.eye(3), 0.0)
            assert res.reachable
            deg = {n: math.degrees(a) for n, a in zip(leg.names, res.angles_rad)}
            pos, rot = kin.foot_pose(deg, side)
            np.testing.assert_allclose(pos, target, atol=1e-9)
            np.testing.assert_allclose(rot, np.eye(3), atol=1e-9)


def test_leg_lengths_come_from_the_model():
    # type 0: hip -> knee 120 mm (with a 5 mm forward offset), knee -> ankle 100 mm
    leg = leg_ik(0, "right")
    np.testing.assert_allclose(leg.thigh_m, (0.0, 0.005, -0.12), atol=1e-12)
    np.testing.assert_allclose(leg.shank_m, (0.0, 0.0, -0.1), atol=1e-12)
    assert leg_ik(1, "left").max_reach_m > leg_ik(0, "left").max_reach_m
    assert leg_ik(3, "left").hip_m[0] == pytest.approx(-0.072954143)


def test_unreachable_target_straightens_the_knee():
    leg = leg_ik(0, "left")
    res = leg.solve(leg.hip_m + np.array([0.0, 0.0, -0.5]), np.eye(3), 0.0)
    assert not res.reachable
    assert res.angles_rad[3] == pytest.approx(leg._knee_phi)  # the straight-leg angle


@pytest.mark.parametrize("robot_type", ROBOT_TYPES)
def test_com_in_build_pose_is_the_mass_weighted_mean(robot_type):
    model = nao_model(robot_type)
    expect = sum(np.asarray(b.pos_m) * b.mass_kg for b in model.bodies) / model.total_mass_kg
    np.testing.assert_allclose(kinematics(robot_type).com_m({}), expect, atol=1e-12)


def test_com_moves_with_the_arms():
    kin = kinematics(0)
    down = kin.com_m({"raj1": -90.0, "laj1": -90.0})
    up = kin.com_m({"raj1": 90.0, "laj1": 90.0})
    assert up[2] > down[2] + 0.02  # raising both arms lifts the CoM
    assert abs(up[0]) < 1e-12 and abs(down[0]) < 1e-12  # symmetric pose: on the mid-plane


def test_body_transforms_follow_the_joint_axes():
    """Rotating the knee moves the foot about the knee anchor, as the model's axis says."""
    kin = kinematics(0)
    m = nao_model(0)
    knee = m.joint("rlj4")
    poses = kin.body_transforms({"rlj4": -30.0})
    r, t = poses["rfoot"]
    foot = np.asarray(m.body("rfoot").pos_m)
    anchor = np.asarray(knee.anchor_m)
    expect = anchor + rotation_matrix(np.asarray(knee.axis), math.radians(-30.0)) @ (foot - anchor)
    np.testing.assert_allclose(r @ foot + t, expect, atol=1e-12)
    assert expect[1] < foot[1]  # knee bent backwards: the foot goes back


def test_lowest_sole_in_build_pose():
    com, sole = kinematics(0).com_and_lowest_sole_m({})
    assert sole == pytest.approx(nao_model(0).sole_z_m)


def _sole_normal(rot):
    return rot[:, 2]


@pytest.mark.parametrize("robot_type", ROBOT_TYPES)
@pytest.mark.parametrize("side", SIDES)
def test_ik_with_hip_yaw_pitch_keeps_the_sole_and_the_position(robot_type, side):
    """A turning step: the groin yaws the foot; FK(IK) must still reach the ankle point and the sole's tilt.

    Only the yaw is the chain's to choose (one DOF short of a full pose); it
    must not leak into roll or pitch. The request carries a yaw guess of 0 to
    1.5 x the first-order ``axis_z * groin`` (the engine's), off by degrees
    from the yaw the chain reaches. (Before the fix the IK took the asked yaw
    as given: soles tilted by up to 4 deg and ankle points moved 0.2 mm.)
    """
    kin = kinematics(robot_type)
    leg = leg_ik(robot_type, side)
    rng = np.random.default_rng(11 + robot_type)
    for _ in range(100):
        groin = rng.uniform(-1.2, 0.0)
        target = leg.hip_m + np.array([rng.uniform(-0.04, 0.04), rng.uniform(-0.06, 0.06), -rng.uniform(0.15, 0.19)])
        tilt = rotation_matrix(np.array([1.0, 0.0, 0.0]), rng.uniform(-0.1, 0.1)) @ rotation_matrix(
            np.array([0.0, 1.0, 0.0]), rng.uniform(-0.1, 0.1))
        yaw_guess = rotation_matrix(np.array([0.0, 0.0, 1.0]), leg.axis1[2] * groin * rng.uniform(0.0, 1.5))
        res = leg.solve(target, tilt @ yaw_guess, groin)
        assert res.reachable
        assert res.angles_rad[0] == groin
        pos, rot = kin.foot_pose({n: math.degrees(a) for n, a in zip(leg.names, res.angles_rad)}, side)
        np.testing.assert_allclose(pos, target, atol=1e-9)
        np.testing.assert_allclose(_sole_normal(rot), _sole_normal(tilt), atol=1e-9)


def test_opening_the_groin_turns_each_foot_outwards():
    """Hip yaw-pitch < 0 yaws the left foot counter-clockwise and the right foot clockwise (seen from above)."""
    kin = kinematics(0)
    for side, sign in (("left", 1.0), ("right", -1.0)):
        leg = leg_ik(0, side)
        res = leg.solve(leg.hip_m + np.array([0.0, 0.02, -0.17]), np.eye(3), -0.3)
        _, rot = kin.foot_pose({n: math.degrees(a) for n, a in zip(leg.names, res.angles_rad)}, side)
        yaw = math.atan2(rot[1, 0], rot[0, 0])
        assert sign * yaw == pytest.approx(0.3 * 0.7071, abs=0.02)  # first order: |axis_z| x groin
