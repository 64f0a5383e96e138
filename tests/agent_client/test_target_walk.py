"""agent_client.target_walk: the go-to-pose controller on a kinematic robot (fast), the --target option, and
agent_client.target_test over localhost (a sideways, a backwards and a back-left target)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agent_client.__main__ import build_parser, join_signed_values
from agent_client.position import TorsoPose
from agent_client.target_test import DEFAULT_CASES, TargetCase, TargetTestConfig, format_table, run_target_test, summarize
from agent_client.target_walk import (
    Phase,
    TargetPose,
    TargetWalkConfig,
    TargetWalkController,
    WalkCommandFractions,
)
from nao.model import CYCLE_S
from nao.spatial import normalize_deg

CFG = TargetWalkConfig()


class KinematicRobot:
    """Commands -> motion with the controller's own speed calibration (a perfect, slip-free walk)."""

    def __init__(self, x_m: float, y_m: float, heading_deg: float) -> None:
        self.x_m, self.y_m, self.heading_deg = x_m, y_m, heading_deg

    @property
    def pose(self) -> TorsoPose:
        return TorsoPose(np.array([self.x_m, self.y_m, 0.33]), 2.0, self.heading_deg)

    def step(self, cmd: WalkCommandFractions) -> None:
        h = math.radians(self.heading_deg)
        fwd = cmd.vx * (CFG.forward_mps_per_command if cmd.vx >= 0 else CFG.backward_mps_per_command)
        left = cmd.vy * CFG.side_mps_per_command
        self.x_m += (fwd * math.cos(h) - left * math.sin(h)) * CYCLE_S
        self.y_m += (fwd * math.sin(h) + left * math.cos(h)) * CYCLE_S
        self.heading_deg = normalize_deg(self.heading_deg + cmd.turn * CFG.turn_dps_per_command * CYCLE_S)


def drive(start: tuple[float, float, float], target: TargetPose, seconds: float = 60.0):
    robot = KinematicRobot(*start)
    ctl = TargetWalkController(target)
    commands = []
    for _ in range(round(seconds / CYCLE_S)):
        cmd = ctl.update(robot.pose)
        commands.append(cmd)
        robot.step(cmd)
        if ctl.arrived and commands[-1] == WalkCommandFractions():
            break
    return robot, ctl, commands


CASES = [
    ((0.0, 0.0, 0.0), TargetPose(3.0, 0.0, 0.0)),  # forward
    ((0.0, 0.0, 0.0), TargetPose(0.0, 1.0, 0.0)),  # pure sideways
    ((0.0, 0.0, 0.0), TargetPose(-1.5, 0.0, 0.0)),  # pure backwards
    ((0.0, 0.0, 0.0), TargetPose(0.0, 0.0, 120.0)),  # turn on the spot
    ((5.0, 5.0, 180.0), TargetPose(0.0, 3.0, -90.0)),  # far, behind, with a final heading
    ((0.0, 0.0, 30.0), TargetPose(-0.8, 0.6, None)),  # back-left, any heading
]


@pytest.mark.fast
@pytest.mark.parametrize(("start", "target"), CASES)
def test_reaches_target_within_tolerance(start, target):
    robot, ctl, _ = drive(start, target)
    assert ctl.arrived
    assert math.hypot(robot.x_m - target.x_m, robot.y_m - target.y_m) <= CFG.arrive_m
    if target.heading_deg is not None:
        assert abs(normalize_deg(robot.heading_deg - target.heading_deg)) <= CFG.arrive_deg


@pytest.mark.fast
@pytest.mark.parametrize(("start", "target"), CASES)
def test_commands_stay_inside_the_limits_and_ramp(start, target):
    _, _, commands = drive(start, target)
    last = WalkCommandFractions()
    for cmd in commands:
        assert -CFG.max_backward - 1e-9 <= cmd.vx <= CFG.max_forward + 1e-9
        assert abs(cmd.vy) <= CFG.max_side + 1e-9
        assert abs(cmd.turn) <= CFG.max_turn + 1e-9
        if max(abs(cmd.vx), abs(cmd.vy)) >= CFG.turning_on_spot_below:
            assert abs(cmd.turn) <= CFG.max_turn_while_walking + 1e-9
        if cmd.vx < 0:
            assert math.hypot(cmd.vx / CFG.max_backward, cmd.vy / CFG.max_side) <= 1.0 + 1e-9
        for a, b in ((cmd.vx, last.vx), (cmd.vy, last.vy)):
            assert abs(a - b) <= CFG.ramp_per_cycle + 1e-9
        assert cmd.turn - last.turn <= CFG.ramp_per_cycle + 1e-9 or abs(cmd.turn) <= CFG.max_turn_while_walking
        last = cmd


@pytest.mark.fast
def test_pure_sideways_and_backwards_translate_without_turning_round():
    for target in (TargetPose(0.0, 1.0, 0.0), TargetPose(-1.5, 0.0, 0.0)):
        robot = KinematicRobot(0.0, 0.0, 0.0)
        ctl = TargetWalkController(target)
        worst_deg = 0.0
        for _ in range(2000):
            robot.step(ctl.update(robot.pose))
            worst_deg = max(worst_deg, abs(robot.heading_deg))
        assert ctl.phase is Phase.AT_TARGET
        assert worst_deg < 2.0


@pytest.mark.fast
def test_far_target_walks_forward_after_facing_it():
    robot, ctl, commands = drive((0.0, 0.0, 0.0), TargetPose(0.0, 6.0, None))  # 90 deg to the left, far
    first_forward = next(i for i, c in enumerate(commands) if c.vx > 0.5)
    assert all(abs(c.vx) < CFG.turning_on_spot_below for c in commands[:20])  # turns on the spot first
    assert commands[first_forward].turn <= CFG.max_turn_while_walking
    assert ctl.arrived


@pytest.mark.fast
def test_at_target_hysteresis_holds_and_a_push_re_engages():
    ctl = TargetWalkController(TargetPose(0.0, 0.0, 0.0))
    pose = TorsoPose(np.array([0.0, 0.0, 0.33]), 2.0, 0.0)
    for _ in range(5):
        ctl.update(pose)
    assert ctl.arrived
    rng = np.random.default_rng(0)
    for _ in range(200):  # estimate noise inside the leave tolerances: stays put, stands
        noisy = TorsoPose(np.array([*rng.uniform(-0.09, 0.09, 2), 0.33]), 2.0, float(rng.uniform(-5, 5)))
        cmd = ctl.update(noisy)
        assert ctl.arrived
    assert cmd == WalkCommandFractions()
    ctl.update(TorsoPose(np.array([0.3, 0.0, 0.33]), 2.0, 0.0))  # pushed 0.3 m
    assert ctl.phase is Phase.NEAR


@pytest.mark.fast
def test_turn_on_the_spot_keeps_turning_toward_the_final_heading_while_the_torso_sways():
    """A target at the robot's own spot, heading 90 deg to the right: the few cm the torso sways with
    each step must not swing the wanted heading back toward the start (the blend weight over the
    robot's own few cm once jumped between 0 and 1, and the turn-on-the-spot case stalled for 50 s)."""
    ctl = TargetWalkController(TargetPose(0.0, 0.0, -60.0))
    rng = np.random.default_rng(1)
    ctl.update(TorsoPose(np.array([0.01, 0.0, 0.33]), 2.0, 30.0))  # came near here, facing 30 deg
    heading = -20.0  # 40 deg still to go
    for _ in range(100):
        sway = TorsoPose(np.array([*rng.uniform(-0.05, 0.05, 2), 0.33]), 2.0, heading)
        cmd = ctl.update(sway)
        heading -= 0.1  # turning right, slowly: the turn must keep pointing right
        assert cmd.turn <= 0.0, f"turned left at heading {heading:.1f}"


@pytest.mark.fast
def test_heading_rate_damps_the_turn():
    """Turning right fast toward a heading 10 deg away: the rate term brakes before the error closes."""
    damped = TargetWalkController(TargetPose(0.0, 0.0, -60.0))
    plain = TargetWalkController(TargetPose(0.0, 0.0, -60.0), TargetWalkConfig(heading_rate_gain_s=0.0))
    for ctl in (damped, plain):
        for k in range(30):  # heading -20 -> -50 deg at 50 deg/s
            ctl.update(TorsoPose(np.array([0.0, 0.0, 0.33]), 2.0, -20.0 - 50.0 * CYCLE_S * k))
    assert plain.command.turn < damped.command.turn <= 0.0


@pytest.mark.fast
def test_no_pose_ramps_down_to_standing():
    ctl = TargetWalkController(TargetPose(3.0, 0.0, 0.0))
    pose = TorsoPose(np.array([0.0, 0.0, 0.33]), 2.0, 0.0)
    for _ in range(100):
        ctl.update(pose)
    assert ctl.command.vx > 0.5
    steps = 0
    while ctl.update(None) != WalkCommandFractions():
        steps += 1
    assert steps >= int(0.5 / CFG.ramp_per_cycle)  # ramped, not cut


@pytest.mark.fast
def test_target_pose_rejects_non_finite_values():
    with pytest.raises(ValueError, match="finite"):
        TargetPose(math.nan, 0.0)
    with pytest.raises(ValueError, match="finite"):
        TargetPose(0.0, 0.0, math.inf)


@pytest.mark.fast
def test_agent_target_option_parses_and_rejects():
    args = build_parser().parse_args(join_signed_values(["--target", "-3.5,1", "--beam", "-5,0,0"]))
    assert args.target == (-3.5, 1.0)
    assert build_parser().parse_args(["--target=1,-2,90"]).target == (1.0, -2.0, 90.0)
    for bad in ("1", "1,2,3,4", "1,x", "1,nan"):
        with pytest.raises(SystemExit):
            build_parser().parse_args([f"--target={bad}"])


@pytest.mark.fast
def test_walking_to_a_target_uses_the_sets_target_mode():
    from agent_client.__main__ import agent_config
    from agent_client.agent import AgentConfig, NaoAgent

    parse = build_parser().parse_args
    assert agent_config(parse(join_signed_values(["--target", "-2,1"]))).walk_mode == "target"
    assert agent_config(parse(["--command", "1,0,0"])).walk_mode is None
    assert TargetTestConfig().walk_mode == "target"
    assert NaoAgent(AgentConfig(robot_type=1, walk_mode="target")).engine.mode == "target"


@pytest.mark.fast
def test_default_cases_cover_each_direction_on_the_field():
    names = {c.name for c in DEFAULT_CASES}
    assert len(DEFAULT_CASES) == 10
    assert {"forward", "sideways-left", "sideways-right", "backwards", "turn-left", "turn-right"} <= names
    for case in DEFAULT_CASES:
        assert -14.0 < case.start[0] <= 0.0 and abs(case.start[1]) < 9.0  # a beam reaches the own half only
        assert abs(case.target.x_m) < 14.0 and abs(case.target.y_m) < 9.0
    with pytest.raises(ValueError, match="beam's range"):
        TargetCase("other-half", (5.0, 5.0, 0.0), TargetPose(5.0, 5.0, 90.0))


def test_localhost_sideways_backwards_and_mixed_targets():
    cases = tuple(c for c in DEFAULT_CASES if c.name in ("sideways-left", "backwards", "back-left"))
    cfg = TargetTestConfig(cases=cases, seed=3, timeout_s=25.0)
    results = run_target_test(cfg)
    print(format_table(results, cfg))
    summary = summarize(results)
    assert summary["falls"] == 0
    for r in results:
        assert r.arrived, r
        assert r.position_error_m <= 0.2 and abs(r.heading_error_deg) <= 10.0, r
        assert r.estimate_error_m is not None and r.estimate_error_m < 0.15


def test_in_process_target_walk_for_tuning_arrives_and_scores():
    """bench/tune_walk.py's target walks (the go-to-pose controller on ground truth, for CMA-ES)."""
    from bench.tune_walk import TargetTrialResult, random_target_case, run_target_trial, target_cost
    from server.world import World
    from walk_engine import load_params

    a, b = np.random.default_rng(5), np.random.default_rng(5)
    assert random_target_case(a) == random_target_case(b)
    with World() as w:
        r = run_target_trial(load_params().for_type(0, "target"), 0, (0.0, 0.0, 90.0), (0.6, 0.3, 45.0), w,
                             seed=1, max_time_s=15.0)
    assert not r.fell and r.arrived, r
    assert r.position_error_m < 0.15 and r.heading_error_deg < 6.0
    assert target_cost(r, 15.0) == pytest.approx(0.02 * r.time_s)
    missed = TargetTrialResult(False, False, 15.0, 0.5, math.degrees(1.0))
    assert target_cost(missed, 15.0) == pytest.approx(0.3 + 1.0 + 1.0 + 1.0)
    assert target_cost(TargetTrialResult(True, False, 5.0, 1.0, 0.0), 15.0, fall_penalty=3.0) == pytest.approx(10.0)
