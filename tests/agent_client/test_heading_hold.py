"""agent_client.heading_hold: capture and re-capture (fast), steering a veering kinematic robot (fast), the CLI
flag, and over localhost: the CLI's agent on (1, 0, 0) walks straight with the hold and veers without it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agent_client.__main__ import _child_args, agent_config, build_parser, join_signed_values
from agent_client.agent import AgentConfig, NaoAgent
from agent_client.heading_hold import HeadingHold
from agent_client.local_server import LocalServer
from agent_client.position import TorsoPose
from bench import command_walk
from nao.model import CYCLE_S


def pose(x: float, y: float, heading_deg: float) -> TorsoPose:
    return TorsoPose(np.array([x, y, 0.33]), 2.0, heading_deg)


@pytest.mark.fast
def test_captures_heading_and_line_at_the_first_steered_cycle():
    hold = HeadingHold()
    assert hold.turn(None, 1.0, 0.0, 0.0) == 0.0 and hold.course is None  # no pose yet: nothing held
    hold.turn(pose(1.0, 2.0, 30.0), 1.0, 0.0, 0.0)
    assert hold.course is not None
    assert math.degrees(hold.course.heading_rad) == pytest.approx(30.0)
    assert hold.course.origin_xy_m == (1.0, 2.0) and hold.course.line and not hold.course.backwards
    hold.turn(pose(1.5, 2.0, 20.0), 1.0, 0.0, 0.0)  # the same command: the course stays
    assert math.degrees(hold.course.heading_rad) == pytest.approx(30.0)


@pytest.mark.fast
def test_turns_back_to_the_held_heading_and_line():
    hold = HeadingHold()
    hold.turn(pose(0.0, 0.0, 0.0), 1.0, 0.0, 0.0)
    assert hold.turn(pose(0.1, 0.0, -10.0), 1.0, 0.0, 0.0) > 0.0  # turned right: turn left
    assert hold.turn(pose(0.2, 0.0, 10.0), 1.0, 0.0, 0.0) < 0.0
    hold = HeadingHold()
    hold.turn(pose(0.0, 0.0, 0.0), 1.0, 0.0, 0.0)
    assert hold.turn(pose(0.5, 0.4, 0.0), 1.0, 0.0, 0.0) < 0.0  # left of the line, heading right: turn right
    hold = HeadingHold()
    hold.turn(pose(0.0, 0.0, 0.0), -1.0, 0.0, 0.0)
    # Walking backwards (along -x), left of the travel direction is -y: the travel direction turns from 180
    # toward 90 deg (back to +y), so the robot turns right.
    assert hold.turn(pose(-0.5, -0.4, 0.0), -1.0, 0.0, 0.0) < 0.0
    assert hold.turn(pose(-0.5, 0.4, 0.0), -1.0, 0.0, 0.0) > 0.0


@pytest.mark.fast
def test_the_gyro_turn_before_the_first_pose_is_taken_off_the_captured_heading():
    hold = HeadingHold()
    for _ in range(10):  # landing from a beam: no pose, while the first steps yaw the robot 10 deg/s left
        assert hold.turn(None, 1.0, 0.0, 0.0, gyro_z_dps=10.0) == 0.0
    hold.turn(pose(0.05, 0.0, 32.0), 1.0, 0.0, 0.0, gyro_z_dps=10.0)
    assert math.degrees(hold.course.heading_rad) == pytest.approx(30.0)  # 32 - 10 cycles x 0.02 s x 10 deg/s
    hold.recapture()
    hold.turn(pose(0.05, 0.0, 32.0), 1.0, 0.0, 0.0, gyro_z_dps=10.0)
    assert math.degrees(hold.course.heading_rad) == pytest.approx(32.0)


@pytest.mark.fast
@pytest.mark.parametrize(("command", "reason"), [((1.0, 0.0, 0.2), "turn"), ((0.0, 0.0, 0.0), "stand")])
def test_a_turn_or_stand_command_passes_unchanged_and_recaptures_after(command, reason):
    hold = HeadingHold()
    hold.turn(pose(0.0, 0.0, 0.0), 1.0, 0.0, 0.0)
    assert hold.turn(pose(0.2, 0.0, 40.0), *command) == command[2], reason
    assert hold.course is None
    hold.turn(pose(0.3, 0.1, 40.0), 1.0, 0.0, 0.0)
    assert hold.course is not None and math.degrees(hold.course.heading_rad) == pytest.approx(40.0)
    assert hold.course.origin_xy_m == (0.3, 0.1)


@pytest.mark.fast
def test_command_change_no_pose_and_recapture_capture_anew():
    hold = HeadingHold()
    hold.turn(pose(0.0, 0.0, 0.0), 1.0, 0.0, 0.0)
    hold.turn(pose(1.0, 0.0, 15.0), 0.5, 0.0, 0.0)  # another translation command
    assert math.degrees(hold.course.heading_rad) == pytest.approx(15.0) and hold.course.origin_xy_m == (1.0, 0.0)
    hold.turn(pose(1.0, 0.0, 15.0), 0.5, 0.5, 0.0)  # with a sideways part: the heading only
    assert not hold.course.line
    assert hold.turn(None, 0.5, 0.5, 0.0) == 0.0 and math.degrees(hold.course.heading_rad) == pytest.approx(15.0)
    hold.recapture()  # the agent's call after a beam or a get-up
    assert hold.course is None
    hold.turn(pose(2.0, 1.0, -90.0), 0.5, 0.5, 0.0)
    assert math.degrees(hold.course.heading_rad) == pytest.approx(-90.0)


@pytest.mark.fast
@pytest.mark.parametrize("vx", [1.0, -0.6])
def test_steers_a_veering_robot_onto_its_start_line(vx):
    """A kinematic robot that veers left (a turn bias) through a first-order turn lag, 20 s: forward and backwards."""
    x = y = heading = rate = 0.0
    speed_mps, dps_per_turn, bias, lag_s = 0.8 * vx, 33.0, 0.05, 0.7
    hold = HeadingHold()
    for _ in range(round(20.0 / CYCLE_S)):
        turn = hold.turn(pose(x, y, math.degrees(heading)), vx, 0.0, 0.0)
        rate += (math.radians(dps_per_turn) * (turn + bias) - rate) * CYCLE_S / lag_s
        heading += rate * CYCLE_S
        x += speed_mps * math.cos(heading) * CYCLE_S
        y += speed_mps * math.sin(heading) * CYCLE_S
    assert abs(x) > 0.95 * abs(speed_mps) * 20.0
    # A proportional hold: the bias needs a standing turn of -0.05, which the line term gives 0.1 m off the line.
    assert abs(y) < 0.15
    assert abs(math.degrees(heading)) < 3.0


@pytest.mark.fast
def test_agent_wires_the_hold_only_when_asked_and_recaptures_after_a_beam():
    assert NaoAgent(AgentConfig()).heading_hold is None  # the library default: callers that steer get no hold
    agent = NaoAgent(AgentConfig(command=(1.0, 0.0, 0.0), heading_hold=True))
    assert agent.heading_hold is not None and agent.pose_source is not None
    agent.heading_hold.turn(pose(0.0, 0.0, 0.0), 1.0, 0.0, 0.0)
    agent.after_teleport()
    assert agent.heading_hold.course is None


@pytest.mark.fast
def test_cli_turns_the_hold_on_except_with_the_flag_or_a_target():
    parse = build_parser().parse_args
    assert agent_config(parse(["--command", "1,0,0"])).heading_hold
    assert not agent_config(parse(["--command", "1,0,0", "--no-heading-hold"])).heading_hold
    assert not agent_config(parse(join_signed_values(["--target", "-2,1"]))).heading_hold
    assert "--no-heading-hold" in _child_args(parse(["--count", "2", "--no-heading-hold"]), 1, 0)


def test_localhost_forward_command_walks_straight_with_the_hold_and_veers_without():
    """bench/command_walk.py's walk, 10 s: the CLI's agent, ground truth measuring against the start line."""
    with LocalServer(sync=True, real_time=False, seed=1, extra_args=["--ground-truth", "--no-beam-noise"]) as srv:
        on = command_walk.walk(srv.host, srv.agent_port, 0, True, distance_m=100.0, seconds=10.0)
        off = command_walk.walk(srv.host, srv.agent_port, 0, False, distance_m=100.0, seconds=10.0)
    assert on["falls"] == off["falls"] == 0
    assert on["covered_m"] > 6.0 and off["covered_m"] > 6.0
    assert on["lateral_max_m"] < 0.25 and abs(on["heading_end_deg"]) < 6.0
    assert abs(off["lateral_end_m"]) > 0.5 and abs(off["lateral_end_m"]) > 3.0 * on["lateral_max_m"]
