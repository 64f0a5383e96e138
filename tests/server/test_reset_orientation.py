"""gfReset's (pitch deg) / (roll deg): a robot put down lying on its front, back or side."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nao.spatial import lean_matrix, quat_xyzw_to_matrix, rot_z
from server.trainer_commands import ResetRobotCommand, TrainerCommandError, parse_trainer_command, parse_trainer_commands
from server.world import World
from simwire import parse_sexp_tolerant

pytestmark = pytest.mark.fast

ARMS_DOWN = {"raj1": -90.0, "laj1": -90.0}


def test_parse_pitch_and_roll():
    (cmd,), errors = parse_trainer_commands("(gfReset (unum 1) (team Left) (pos 1 2 0.1) (yaw 30) (pitch 90) (roll -5))")
    assert not errors
    assert isinstance(cmd, ResetRobotCommand)
    assert (cmd.model_yaw_deg, cmd.pitch_deg, cmd.roll_deg) == (30.0, 90.0, -5.0)
    (plain,), _ = parse_trainer_commands("(gfReset (unum 1) (team Left) (pos 1 2 0.4))")
    assert isinstance(plain, ResetRobotCommand) and (plain.pitch_deg, plain.roll_deg) == (0.0, 0.0)


@pytest.mark.parametrize("text", ["(gfReset (unum 1) (team Left) (pos 0 0 0.1) (pitch nan))",
                                  "(gfReset (unum 1) (team Left) (pos 0 0 0.1) (pitch 1 2))",
                                  "(gfReset (unum 1) (team Left) (pos 0 0 0.1) (roll 1e9))"])
def test_bad_pitch_or_roll_is_refused(text):
    (expr,), _ = parse_sexp_tolerant(text)
    with pytest.raises(TrainerCommandError):
        parse_trainer_command(expr)


@pytest.mark.parametrize("robot_type", [0, 3])
@pytest.mark.parametrize(("pitch", "roll", "acc_axis", "acc_sign"),
                         [(90.0, 0.0, 1, -1), (-90.0, 0.0, 1, 1), (0.0, 90.0, 0, -1), (0.0, -90.0, 0, 1)])
def test_lying_robot_rests_on_the_ground(robot_type, pitch, roll, acc_axis, acc_sign):
    """Orientation = yaw, then the lean; raised to touch the ground, never into it; stays lying."""
    with World() as w:
        rid = w.add_robot(robot_type, (0.0, 0.0, 0.4), 0.0)
        w.reset_robot(rid, (1.0, 2.0, 0.0), 30.0, ARMS_DOWN, pitch_deg=pitch, roll_deg=roll)
        pos, quat = w.torso_pose(rid)
        want = rot_z(math.radians(30.0)) @ lean_matrix(math.radians(pitch), math.radians(roll))
        np.testing.assert_allclose(quat_xyzw_to_matrix(quat), want, atol=1e-6)
        assert pos[:2] == pytest.approx((1.0, 2.0))
        assert 0.03 < pos[2] < 0.16  # a 0.1 m thick torso lying flat (on a side: the shoulder under it)
        acc = w.sense(rid).acc_mps2  # at rest: gravity along the torso axis that points up
        assert acc[acc_axis] == pytest.approx(acc_sign * 9.81, abs=1e-6)
        z0 = pos[2]
        for _ in range(50):
            w.step()
        pos, quat = w.torso_pose(rid)
        assert -0.04 < pos[2] - z0 < 0.005  # no jump out of the ground; at most a settle onto its curves
        assert quat_xyzw_to_matrix(quat)[:, 2] @ np.array([0.0, 0.0, 1.0]) < 0.3  # still lying


def test_upright_reset_keeps_its_height():
    """Only a leaned robot is raised: an upright reset is exactly as before (the gym's resets)."""
    with World() as w:
        rid = w.add_robot(1, (0.0, 0.0, 0.4), 0.0)
        w.reset_robot(rid, (0.0, 0.0, 0.385), 0.0)  # type 1's feet start a little in the ground
        assert w.torso_pose(rid)[0][2] == pytest.approx(0.385)
