"""nao.spatial pinned: quaternion -> matrix against pybullet, heading/tilt of known rotations, team frames."""

from __future__ import annotations

import math

import numpy as np
import pybullet as pb
import pytest
from hypothesis import given
from hypothesis import strategies as st

from nao.spatial import (
    HEADING_OF_ZERO_YAW_RAD,
    heading_rad,
    lean_matrix,
    matrix_heading_rad,
    matrix_tilt_deg,
    model_yaw_rad,
    normalize_deg,
    pose_matrix4,
    quat_xyzw_to_matrix,
    rot_x,
    rot_y,
    rot_z,
    tilt_deg,
    to_team_frame,
    to_team_heading_deg,
    yaw_quat_xyzw,
)

pytestmark = pytest.mark.fast

_quat = st.tuples(*[st.floats(-1.0, 1.0) for _ in range(4)]).filter(lambda q: sum(v * v for v in q) > 1e-3)


@given(_quat)
def test_quat_to_matrix_is_pybullets(q: tuple[float, float, float, float]) -> None:
    n = math.sqrt(sum(v * v for v in q))
    expect = np.asarray(pb.getMatrixFromQuaternion([v / n for v in q])).reshape(3, 3)
    rot = quat_xyzw_to_matrix(q)  # normalises itself
    np.testing.assert_allclose(rot, expect, atol=1e-9)
    np.testing.assert_allclose(rot @ rot.T, np.eye(3), atol=1e-9)


def test_quat_to_matrix_refuses_a_non_rotation() -> None:
    for bad in ((0.0, 0.0, 0.0, 0.0), (math.nan, 0.0, 0.0, 1.0), (math.inf, 0.0, 0.0, 1.0)):
        with pytest.raises(ValueError, match="not a rotation quaternion"):
            quat_xyzw_to_matrix(bad)


def test_axis_rotations_are_right_handed() -> None:
    q = math.pi / 2
    np.testing.assert_allclose(rot_x(q) @ [0, 1, 0], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(rot_y(q) @ [0, 0, 1], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(rot_z(q) @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    # the yaw quaternion and rot_z are the same rotation
    np.testing.assert_allclose(quat_xyzw_to_matrix(yaw_quat_xyzw(37.0)), rot_z(math.radians(37.0)), atol=1e-12)


@pytest.mark.parametrize("yaw_deg", [-179.0, -90.0, -30.0, 0.0, 45.0, 90.0, 170.0])
def test_yaw_quaternion_to_heading_round_trip(yaw_deg: float) -> None:
    q = yaw_quat_xyzw(yaw_deg)
    # the build pose faces +y: model yaw -90 faces +x (heading 0)
    assert math.degrees(heading_rad(q)) == pytest.approx(normalize_deg(yaw_deg + 90.0), abs=1e-9)
    assert normalize_deg(math.degrees(model_yaw_rad(q))) == pytest.approx(normalize_deg(yaw_deg), abs=1e-9)
    assert model_yaw_rad(q) + HEADING_OF_ZERO_YAW_RAD == pytest.approx(heading_rad(q), abs=1e-12)
    assert tilt_deg(q) == pytest.approx(0.0, abs=1e-6)
    assert matrix_heading_rad(rot_z(math.radians(yaw_deg))) == pytest.approx(heading_rad(q), abs=1e-12)


def test_tilt_of_known_rotations() -> None:
    half = math.radians(30.0) / 2
    about_x = (math.sin(half), 0.0, 0.0, math.cos(half))
    assert tilt_deg(about_x) == pytest.approx(30.0)
    lying = (0.0, math.sin(math.pi / 4), 0.0, math.cos(math.pi / 4))  # 90 deg about y
    assert tilt_deg(lying) == pytest.approx(90.0)
    upside_down = (1.0, 0.0, 0.0, 0.0)
    assert tilt_deg(upside_down) == pytest.approx(180.0)
    # a yaw does not tilt; the tilt of a lean is acos(cos pitch cos roll)
    assert matrix_tilt_deg(rot_z(1.0) @ rot_x(0.3)) == pytest.approx(math.degrees(0.3))
    pitch, roll = 0.2, -0.15
    assert matrix_tilt_deg(lean_matrix(pitch, roll)) == pytest.approx(math.degrees(math.acos(math.cos(pitch) * math.cos(roll))))
    # a forward lean (pitch > 0) tips the robot's forward axis down
    assert (lean_matrix(0.3, 0.0) @ [0.0, 1.0, 0.0])[2] < 0.0


def test_heading_and_tilt_of_no_ground_truth_are_nan() -> None:
    nan_q = (math.nan, math.nan, math.nan, math.nan)
    assert math.isnan(heading_rad(nan_q)) and math.isnan(tilt_deg(nan_q)) and math.isnan(model_yaw_rad(nan_q))


def test_pose_matrix4() -> None:
    m = pose_matrix4((1.0, 2.0, 3.0), yaw_quat_xyzw(90.0))
    np.testing.assert_allclose(m @ [1.0, 0.0, 0.0, 1.0], [1.0, 3.0, 3.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(m[3], [0.0, 0.0, 0.0, 1.0])


def test_normalize_deg_range() -> None:
    assert normalize_deg(180.0) == 180.0
    assert normalize_deg(-180.0) == 180.0
    assert normalize_deg(540.0) == 180.0
    assert normalize_deg(-190.0) == pytest.approx(170.0)
    assert normalize_deg(725.0) == pytest.approx(5.0)


def test_team_frames_flip_the_right_team_and_back() -> None:
    v = np.array([1.0, -2.0, 0.3])
    np.testing.assert_allclose(to_team_frame(v, "right"), [-1.0, 2.0, 0.3])
    np.testing.assert_allclose(to_team_frame(to_team_frame(v, "right"), "right"), v)
    np.testing.assert_allclose(to_team_frame(v, "left"), v)
    assert to_team_frame(v, "left") is not v  # a copy
    assert to_team_heading_deg(30.0, "right") == pytest.approx(-150.0)
    assert to_team_heading_deg(0.0, "right") == 180.0
    assert to_team_heading_deg(to_team_heading_deg(-75.0, "right"), "right") == pytest.approx(-75.0)
    assert to_team_heading_deg(30.0, "left") == 30.0
    # the flip of a heading is the heading of the flipped forward vector
    h = math.radians(40.0)
    fwd = to_team_frame((math.cos(h), math.sin(h), 0.0), "right")
    assert math.degrees(math.atan2(fwd[1], fwd[0])) == pytest.approx(to_team_heading_deg(40.0, "right"))


def test_beam_model_yaw_offset_faces_each_team_toward_the_opponent_goal() -> None:
    from nao.spatial import HEADING_OF_ZERO_YAW_RAD, beam_model_yaw_offset_deg, to_team_heading_deg

    for side in ("left", "right"):
        for rot_deg in (0.0, 45.0, -120.0):
            model_yaw_deg = rot_deg + beam_model_yaw_offset_deg(side)
            field_heading_deg = model_yaw_deg + math.degrees(HEADING_OF_ZERO_YAW_RAD)
            # The beam's rot is the heading in the team's own frame.
            assert to_team_heading_deg(normalize_deg(field_heading_deg), side) == pytest.approx(normalize_deg(rot_deg))
    assert beam_model_yaw_offset_deg("left") == -90.0
    assert beam_model_yaw_offset_deg("right") == 90.0


def test_normalize_rad_wraps_into_minus_pi_to_pi() -> None:
    from nao.spatial import normalize_rad

    for a in (0.0, 3.0, -3.0, 7.0, -7.0, 100.0):
        w = normalize_rad(a)
        assert -math.pi <= w < math.pi
        assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-12)
        assert math.isclose(math.sin(w), math.sin(a), abs_tol=1e-12)
    assert normalize_rad(math.pi) == -math.pi
