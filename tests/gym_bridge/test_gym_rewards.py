"""Eq. 14-22 term by term against hand-computed values on constructed states (no simulation)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gym_bridge.rewards import (
    RewardConfig,
    RewardInputs,
    body_shaking,
    compute_reward,
    periodic_imitation,
    reference_heights_m,
    speed_tracking,
    stability,
)
from gym_bridge.state import foot_rows, has_fallen, reward_inputs
from nao.model import nao_model
from nao.spatial import heading_rad, tilt_deg

pytestmark = pytest.mark.fast

CFG = RewardConfig(force_scale_n=20.0)


def inputs(**changes: object) -> RewardInputs:
    base = {
        "ref_height_m": np.array([0.02, 0.0]), "foot_height_m": np.array([0.01, 0.0]),
        "foot_force_n": np.array([10.0, 30.0]), "foot_speed_mps": np.array([0.3, 0.1]),
        "foot_pos_m": np.array([[0.0, 0.05, 0.01], [0.0, -0.05, 0.01]]),
        "foot_cop_local_m": np.array([[0.01, 0.02, -0.01], [0.0, 0.0, -0.01]]),
        "model_yaw_rad": 0.0, "com_m": np.array([0.03, 0.0, 0.3]), "torso_vel_mps": np.array([0.3, 0.1, 0.0]),
        "heading_rad": 0.2, "target_heading_rad": 0.0, "command_vel_mps": np.array([0.4, 0.0]),
    }
    base.update(changes)
    return RewardInputs(**base)  # type: ignore[arg-type]


def test_r1_periodic_imitation() -> None:
    r1, parts = periodic_imitation(inputs(), CFG)
    # left foot swings (ref > 0): its force is penalised; right foot stands: its speed is penalised
    assert parts["imitation"] == pytest.approx(math.exp(-(0.01 ** 2) / 0.05 ** 2))
    assert parts["r_gro"] == pytest.approx(-1.0 * 10.0 / 20.0)
    assert parts["r_spe"] == pytest.approx(-1.0 * 0.1)
    assert r1 == pytest.approx(math.exp(-0.04) - 0.5 - 0.1)


def test_r1_force_scale_defaults_to_the_weight() -> None:
    _, parts = periodic_imitation(inputs(weight_n=40.0), RewardConfig())
    assert parts["r_gro"] == pytest.approx(-10.0 / 40.0)


def test_r2_zmp_distance_to_the_support_centre() -> None:
    r2, parts = stability(inputs(), CFG)
    zmp = (10.0 * np.array([0.01, 0.07]) + 30.0 * np.array([0.0, -0.05])) / 40.0
    assert parts["zmp_distance_m"] == pytest.approx(float(np.hypot(*zmp)))
    assert r2 == pytest.approx(-1.0 * float(np.hypot(*zmp)))
    # turned 90 deg, the foot-frame contact point turns with it: (0.01, 0.02) -> (-0.02, 0.01)
    _, turned = stability(inputs(model_yaw_rad=math.pi / 2), CFG)
    zmp = (10.0 * np.array([-0.02, 0.06]) + 30.0 * np.array([0.0, -0.05])) / 40.0
    assert turned["zmp_distance_m"] == pytest.approx(float(np.hypot(*zmp)))
    # one foot in the air: the support centre is the other foot's centre
    _, single = stability(inputs(foot_force_n=np.array([0.0, 30.0])), CFG)
    assert single["zmp_distance_m"] == pytest.approx(0.0, abs=1e-12)
    assert stability(inputs(foot_force_n=np.zeros(2)), CFG)[0] == 0.0


def test_r3_body_shaking_threshold() -> None:
    assert body_shaking(inputs(), CFG) == (0.0, {"p_shake_m": pytest.approx(0.03)})
    r3, parts = body_shaking(inputs(com_m=np.array([0.06, 0.0, 0.3])), CFG)
    assert r3 == -0.5 and parts["p_shake_m"] == pytest.approx(0.06)


def test_r4_speed_tracking() -> None:
    r4, parts = speed_tracking(inputs(), CFG)
    p_v = (0.1 ** 2 + 0.1 ** 2) / max(0.01, 0.5 * 0.16)
    p_o = math.sin(0.1) ** 2 / 0.1
    assert parts["p_v"] == pytest.approx(p_v) and parts["p_o"] == pytest.approx(p_o)
    assert r4 == pytest.approx(0.65 * math.exp(-p_v) + 0.25 * math.exp(-p_o))
    # standing command: the 0.1^2 floor keeps p_v finite
    _, still = speed_tracking(inputs(command_vel_mps=np.zeros(2), torso_vel_mps=np.array([0.1, 0.0, 0.0])), CFG)
    assert still["p_v"] == pytest.approx(1.0)


def test_r_total_is_eq_22_with_config_weights() -> None:
    inp = inputs()
    r, terms = compute_reward(inp, CFG)
    assert r == pytest.approx(0.6 * terms["R1"] + 0.2 * terms["R2"] + 1.0 * terms["R3"] + 0.5 * terms["R4"])
    r_w, _ = compute_reward(inp, RewardConfig(force_scale_n=20.0, w1=0.0, w2=0.0, w3=0.0, w4=1.0))
    assert r_w == pytest.approx(terms["R4"])


def test_reference_heights_follow_eq_11_12() -> None:
    cfg = RewardConfig(ref_h_m=0.04, ref_dh_m=0.02, ref_delta_rad=0.0)
    np.testing.assert_allclose(reference_heights_m(0.25, cfg), [0.02, 0.0])  # left at its peak
    np.testing.assert_allclose(reference_heights_m(0.75, cfg), [0.0, 0.02])


def _state(**changes: object) -> dict:
    s = {
        "torso_pos_m": np.array([0.0, 0.0, 0.34]), "torso_quat_xyzw": np.array([0.0, 0.0, -math.sqrt(0.5),
                                                                                  math.sqrt(0.5)]),
        "torso_vel_mps": np.array([0.3, 0.0, 0.0]), "com_m": np.array([0.0, 0.0, 0.3]),
        "left_foot_m": np.array([0.0, 0.055, 0.01]), "right_foot_m": np.array([0.0, -0.055, 0.03]),
        "left_foot_vel_mps": np.array([0.0, 0.0, 0.0]), "right_foot_vel_mps": np.array([0.3, 0.0, 0.4]),
        "frp_force_n": np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 22.0]]),  # frp order of type 0: rf, lf
        "frp_center_m": np.array([[0.0, 0.0, 0.0], [0.0, 0.01, -0.01]]),
    }
    s.update(changes)
    return s


def test_state_helpers() -> None:
    assert list(nao_model(0).frp_bodies) == ["rf", "lf"]
    s = _state()
    assert heading_rad(s["torso_quat_xyzw"]) == pytest.approx(0.0, abs=1e-9)  # model yaw -90: facing +x
    assert tilt_deg(s["torso_quat_xyzw"]) == pytest.approx(0.0, abs=1e-6)
    assert not has_fallen(s, 0.2, 60.0)
    assert has_fallen(_state(torso_pos_m=np.array([0.0, 0.0, 0.1])), 0.2, 60.0)
    lying = np.array([math.sin(math.pi / 4), 0.0, 0.0, math.cos(math.pi / 4)])  # 90 deg about x
    assert has_fallen(_state(torso_quat_xyzw=lying), 0.2, 60.0)
    feet = foot_rows(s, 0)
    np.testing.assert_allclose(feet["height_m"], [0.0, 0.02])
    np.testing.assert_allclose(feet["force_n"], [22.0, 0.0])
    np.testing.assert_allclose(feet["speed_mps"], [0.0, 0.5])
    inp = reward_inputs(s, robot_type=0, phase=0.25, cfg=RewardConfig(), target_heading_rad=0.0,
                        command_speed_mps=0.4)
    np.testing.assert_allclose(inp.command_vel_mps, [0.4, 0.0])
    assert inp.model_yaw_rad == pytest.approx(-math.pi / 2)
    assert inp.weight_n == pytest.approx(nao_model(0).total_mass_kg * 9.81)
