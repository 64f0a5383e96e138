"""Servo law, tilt estimate, and the paper's sinusoidal foot-height reference (eq. 11-13)."""

import math

import numpy as np
import pytest

from nao.model import MAX_JOINT_SPEED_RPS
from walk_engine import TiltEstimator, servo_velocities
from walk_engine.foot_height import (
    gait_progress,
    imitation_reward,
    periodic_penalty,
    raised_cosine_fraction,
    sine_reference_height,
    sine_reference_heights,
)

pytestmark = pytest.mark.fast


def test_servo_is_p_on_the_degree_error_keyed_by_effector():
    v = servo_velocities({"rlj3": 12.0, "hj1": -4.0}, {"rlj3": 10.0, "hj1": 0.0})
    assert v == {"rle3": pytest.approx(0.3), "he1": pytest.approx(-0.6)}


def test_servo_clamps_to_the_joint_speed_of_the_type():
    v = servo_velocities({"rlj3": 90.0, "rlj5": 70.0, "rlj6": -20.0}, {"rlj3": 0.0, "rlj5": 0.0, "rlj6": 20.0})
    assert v["rle3"] == pytest.approx(MAX_JOINT_SPEED_RPS)
    v2 = servo_velocities({"rlj5": 70.0, "rlj6": -20.0}, {"rlj5": 0.0, "rlj6": 20.0}, robot_type=2)
    assert v2["rle5"] == pytest.approx(8.80667)
    assert v2["rle6"] == pytest.approx(-3.47234)


def test_servo_clips_targets_to_limits_and_predicts():
    # knee max is 1 deg: a target of 50 drives only toward 1
    assert servo_velocities({"llj4": 50.0}, {"llj4": 0.0})["lle4"] == pytest.approx(0.15)
    # a pending command of 1 rad/s moves the joint 1.146 deg in 20 ms before this one acts
    v = servo_velocities({"llj3": 10.0}, {"llj3": 0.0}, pending_rps={"lle3": 1.0})
    assert v["lle3"] == pytest.approx(0.15 * (10.0 - math.degrees(1.0) * 0.02))
    v = servo_velocities({"llj3": 10.0}, {"llj3": 0.0}, d_gain=0.01, prev_error_deg={"llj3": 12.0})
    assert v["lle3"] == pytest.approx(1.5 - 0.02)
    with pytest.raises(KeyError):
        servo_velocities({"llj3": 1.0}, {})
    with pytest.raises(KeyError):
        servo_velocities({"nope": 1.0}, {"nope": 0.0})


def test_sine_reference_values():
    # h = 0.1, dh = 0.02: peak lift h - dh at the quarter period, the other foot down
    assert sine_reference_height(0.25, "left", 0.1, 0.02) == pytest.approx(0.08)
    assert sine_reference_height(0.25, "right", 0.1, 0.02) == 0.0
    assert sine_reference_height(0.75, "right", 0.1, 0.02) == pytest.approx(0.08)
    # lifts only while h sin > dh: sin(2 pi x) = 0.2 at x = asin(0.2) / 2 pi
    x0 = math.asin(0.2) / (2 * math.pi)
    assert sine_reference_height(x0 - 1e-6, "left", 0.1, 0.02) == 0.0
    assert sine_reference_height(x0 + 1e-3, "left", 0.1, 0.02) > 0.0
    # delta shifts the phase
    assert sine_reference_height(0.0, "left", 0.1, 0.0, math.pi / 2) == pytest.approx(0.1)
    t = np.linspace(0.0, 1.0, 9)
    arr = sine_reference_heights(t, 0.5, 0.1, 0.02)
    assert arr.shape == (9, 2)
    for ti, (hl, hr) in zip(t, arr):
        assert hl == pytest.approx(sine_reference_height(ti / 0.5, "left", 0.1, 0.02))
        assert hr == pytest.approx(sine_reference_height(ti / 0.5, "right", 0.1, 0.02))


def test_periodic_terms():
    assert gait_progress(0.25, "left") == pytest.approx(1.0)
    assert gait_progress(0.25, "right") == pytest.approx(-1.0)
    assert periodic_penalty(-0.5, 2.0, a=1.0, b=0.25) == pytest.approx(1.0)
    assert imitation_reward(np.array([0.05, 0.0]), np.array([0.05, 0.0])) == 1.0
    assert imitation_reward(np.array([0.05, 0.0]), np.array([0.0, 0.0])) == pytest.approx(math.exp(-1.0))


def test_raised_cosine():
    assert raised_cosine_fraction(0.5, 0.2, 0.6) == pytest.approx(1.0)
    assert raised_cosine_fraction(0.1, 0.2, 0.6) == 0.0
    assert raised_cosine_fraction(0.9, 0.2, 0.6) == 0.0
    # UT's optimised sets: lift-off before the phase starts, foot up at the boundary
    assert raised_cosine_fraction(0.0, -0.02, 1.12) > 0.0


def test_tilt_estimator_conventions():
    g = 9.81
    est = TiltEstimator()
    # leaning forward by 0.2 rad: gravity's reaction points back in the torso frame
    acc = np.array([0.0, -g * math.sin(0.2), g * math.cos(0.2)])
    roll, pitch = est.update(np.zeros(3), acc)
    assert pitch == pytest.approx(0.2) and roll == pytest.approx(0.0)
    est = TiltEstimator()
    acc = np.array([-g * math.sin(0.1), 0.0, g * math.cos(0.1)])  # leaning right
    assert est.update(np.zeros(3), acc)[0] == pytest.approx(0.1)
    # a gyro rate about -x (pitching forward) raises the pitch before the accelerometer catches up
    est = TiltEstimator()
    est.update(np.zeros(3), np.array([0.0, 0.0, g]))
    _, pitch = est.update(np.array([-50.0, 0.0, 0.0]), np.array([0.0, 0.0, g]))
    assert pitch > 0.0
