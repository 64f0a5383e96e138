"""nao.cop pinned: the centre of pressure of known FRP readings, and of a standing robot in the physics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from nao.cop import CONTACT_FORCE_N, centre_of_pressure_m, foot_pressure, frp_offset_in_foot_m
from nao.model import BEAM_TORSO_HEIGHT_M, nao_model
from nao.spatial import model_yaw_rad, rot_z
from server.world import PhysicsSettings, World

pytestmark = pytest.mark.fast


def test_frp_offsets_are_the_model_bodies() -> None:
    np.testing.assert_allclose(frp_offset_in_foot_m("lf"), 0.0)
    np.testing.assert_allclose(frp_offset_in_foot_m("rf"), 0.0)
    model = nao_model(4)
    toe = np.subtract(model.body("ltoe").pos_m, model.body("lfoot").pos_m)
    np.testing.assert_allclose(frp_offset_in_foot_m("lf1"), toe)
    np.testing.assert_allclose(frp_offset_in_foot_m("rf1"), [0.0, 0.08, -0.005], atol=1e-12)  # naolegtoe.rsg
    with pytest.raises(ValueError, match="unknown FRP name 'xf'"):
        frp_offset_in_foot_m("xf")


def test_foot_pressure_of_known_readings() -> None:
    cop, force = foot_pressure({"lf": ((0.01, 0.02, -0.01), (0.5, 0.0, 30.0))})
    np.testing.assert_allclose(cop, [[0.01, 0.02, -0.01], [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(force, [30.0, 0.0])
    # a toe (type 4) adds its force at its own place, 0.08 m in front of the foot centre
    cop, force = foot_pressure({"rf": ((0.0, 0.01, -0.01), (0.0, 0.0, 30.0)),
                                "rf1": ((0.0, 0.0, -0.005), (0.0, 0.0, 10.0))})
    np.testing.assert_allclose(cop[1], (30.0 * np.array([0.0, 0.01, -0.01]) + 10.0 * np.array([0.0, 0.08, -0.01])) / 40.0)
    np.testing.assert_allclose(force, [0.0, 40.0])
    # readings that do not press (tipped foot) or are not numbers weigh nothing
    cop, force = foot_pressure({"lf": ((0.01, 0.0, 0.0), (0.0, 0.0, -3.0)), "rf": ((math.nan, 0.0, 0.0), (0, 0, 20.0)),
                                "rf1": ((0.0, 0.0, 0.0), (0.0, 0.0, math.nan))})
    np.testing.assert_allclose(cop, 0.0)
    np.testing.assert_allclose(force, 0.0)


def test_centre_of_pressure_of_two_feet() -> None:
    pos = np.array([[0.0, 0.05, 0.01], [0.0, -0.05, 0.01]])
    local = np.array([[0.01, 0.02, -0.01], [0.0, 0.0, -0.01]])
    cop = centre_of_pressure_m(pos, local, np.array([10.0, 30.0]), 0.0)
    assert cop is not None
    np.testing.assert_allclose(cop, (10.0 * np.array([0.01, 0.07, 0.0]) + 30.0 * np.array([0.0, -0.05, 0.0])) / 40.0)
    # turned 90 deg, the foot-frame point turns with the robot: (0.01, 0.02) -> (-0.02, 0.01)
    cop = centre_of_pressure_m(pos, local, np.array([10.0, 30.0]), math.pi / 2)
    assert cop is not None
    np.testing.assert_allclose(cop[:2], (10.0 * np.array([-0.02, 0.06]) + 30.0 * np.array([0.0, -0.05])) / 40.0)
    # a foot below the contact force does not count (its NaN position neither); none: no centre
    nan_pos = np.array([[math.nan] * 3, [0.0, -0.05, 0.01]])
    cop = centre_of_pressure_m(nan_pos, local, np.array([CONTACT_FORCE_N, 30.0]), 0.0)
    assert cop is not None
    np.testing.assert_allclose(cop, [0.0, -0.05, 0.0])
    assert centre_of_pressure_m(pos, local, np.array([0.5, 0.0]), 0.0) is None


_reading = st.tuples(st.tuples(*[st.floats(-0.05, 0.05)] * 3), st.floats(1.5, 200.0))


@given(st.dictionaries(st.sampled_from(["lf", "rf", "lf1", "rf1"]), _reading, min_size=1), st.floats(-3.2, 3.2))
def test_two_steps_are_the_mean_over_all_readings(readings: dict, yaw_rad: float) -> None:
    """Per foot, then over the feet == the force-weighted mean over every FRP reading at once."""
    frp = {name: (c, (0.0, 0.0, fz)) for name, (c, fz) in readings.items()}
    feet = np.array([[0.3, 0.05, 0.01], [0.1, -0.05, 0.01]])
    local, force = foot_pressure(frp)
    cop = centre_of_pressure_m(feet, local, force, yaw_rad)
    assert cop is not None
    points = [feet["lr".index(n[0])] + rot_z(yaw_rad) @ (frp_offset_in_foot_m(n) + c) for n, (c, _) in readings.items()]
    weights = [fz for _, fz in readings.values()]
    np.testing.assert_allclose(cop, np.average(points, axis=0, weights=weights), atol=1e-12)


@pytest.mark.parametrize(("robot_type", "model_yaw_deg"), [(0, -90.0), (0, 30.0), (4, -90.0), (4, 30.0)])
def test_a_standing_robot_presses_below_its_centre_of_mass(robot_type: int, model_yaw_deg: float) -> None:
    """Static equilibrium: the centre of pressure is the CoM's ground projection. Type 4 stands on its
    toes too; a recipe that put the toe force at the foot centre misses by ~30 mm there."""
    with World(PhysicsSettings()) as w:
        rid = w.add_robot(robot_type, (0.5, -1.0, BEAM_TORSO_HEIGHT_M), model_yaw_deg)
        for _ in range(100):  # 2 s: settled and still
            w.step()
        sense = w.sense(rid)
        local, force = foot_pressure(sense.frp)
        feet = np.stack([w.body_pose(rid, "lfoot")[0], w.body_pose(rid, "rfoot")[0]])
        cop = centre_of_pressure_m(feet, local, force, model_yaw_rad(w.torso_pose(rid)[1]))
        com = w.center_of_mass(rid)
    assert set(sense.frp) >= ({"lf", "rf", "lf1", "rf1"} if robot_type == 4 else {"lf", "rf"})
    assert cop is not None
    assert float(np.hypot(*(cop[:2] - com[:2]))) < 0.001
