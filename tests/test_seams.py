"""The public seams between agent_client, gym_bridge and walk_engine: TiltEstimator.reset at an
angle, NaoAgent.after_teleport, launcher.die_with_parent, LocalServer.pid, the env time limit
through ``config=``, and WalkControl's pinned base walk (``walk_params``)."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from conftest import process_gone

import gym_bridge
from agent_client.agent import BEAM_LANDING_CYCLES, CYCLE_S, AgentConfig, NaoAgent
from agent_client.local_server import LocalServer
from agent_client.perception import Perception
from control_protocol import ControlClient
from gym_bridge.launch import LocalStack
from gym_bridge.walk_control import WalkControlConfig, WalkControlTask, walk_params_message
from walk_engine import WalkParams, load_params, save_params
from walk_engine.params import PARAM_SPECS
from walk_engine.tilt import TiltEstimator

G = 9.81
#: ACC of a torso pitched forward by 0.3 rad, m/s^2 (3,).
PITCHED_ACC = np.array([0.0, -G * math.sin(0.3), G * math.cos(0.3)])


# -- TiltEstimator.reset -------------------------------------------------------------------------

def test_tilt_reset_at_an_angle_starts_there_and_blends_from_it() -> None:
    est = TiltEstimator()
    est.update(np.zeros(3), PITCHED_ACC)
    est.reset(roll_rad=0.1, pitch_rad=-0.05)
    assert (est.roll_rad, est.pitch_rad) == (0.1, -0.05)
    roll, pitch = est.update(np.zeros(3), np.array([0.0, 0.0, G]))  # level reading: blended, not snapped
    assert roll == pytest.approx(est.alpha * 0.1) and pitch == pytest.approx(est.alpha * -0.05)
    est.reset(0.0, 0.0)
    _, pitch = est.update(np.zeros(3), PITCHED_ACC)
    assert pitch == pytest.approx((1.0 - est.alpha) * 0.3)


def test_tilt_reset_without_angles_waits_for_the_next_acc_reading() -> None:
    est = TiltEstimator()
    est.update(np.zeros(3), PITCHED_ACC)
    est.reset()
    assert est.update(np.zeros(3), np.full(3, math.nan)) == (0.0, 0.0)  # no usable ACC yet
    assert est.update(np.zeros(3), PITCHED_ACC)[1] == pytest.approx(0.3)  # snapped to it


def test_tilt_reset_refuses_non_finite_angles() -> None:
    with pytest.raises(ValueError, match="finite"):
        TiltEstimator().reset(roll_rad=math.nan)


# -- NaoAgent.after_teleport ---------------------------------------------------------------------

class _RecordingEngine:
    """Walk-engine stand-in: records the torso tilt it is told each cycle."""

    def __init__(self) -> None:
        self.tilts: list[tuple[float, float]] = []
        self.resets = 0

    def reset(self) -> None:
        self.resets += 1

    def step(self, _command: Any, sensors: dict[str, Any]) -> dict[str, float]:
        self.tilts.append((sensors["torso_roll_rad"], sensors["torso_pitch_rad"]))
        return {}


def _stand_in_agent() -> tuple[NaoAgent, _RecordingEngine]:
    engine = _RecordingEngine()
    agent = NaoAgent(AgentConfig(), engine=engine, servo=lambda *_a, **_k: {}, make_command=lambda *a: a,
                     make_sensors=lambda **kw: kw)
    return agent, engine


def test_after_teleport_holds_the_torso_level_then_trusts_the_filter_again() -> None:
    agent, engine = _stand_in_agent()
    tilted = Perception(gyro_dps=np.zeros(3), acc_mps2=PITCHED_ACC)
    agent.compute_velocities(tilted)
    assert engine.tilts[-1][1] == pytest.approx(0.3)
    agent.after_teleport()
    engine.tilts.clear()
    for _ in range(BEAM_LANDING_CYCLES + 1):
        agent.compute_velocities(tilted)
    assert engine.tilts[:BEAM_LANDING_CYCLES] == [(0.0, 0.0)] * BEAM_LANDING_CYCLES
    # The filter restarted at level (not at the 0.3 rad it had) and has been pulled toward 0.3 since.
    alpha = TiltEstimator(dt_s=CYCLE_S).alpha  # the agent's filter
    expected = 0.3 * (1.0 - alpha ** (BEAM_LANDING_CYCLES + 1))
    assert engine.tilts[-1][1] == pytest.approx(expected)
    assert engine.resets == 0  # the walk engine is the caller's


# -- launcher.die_with_parent and LocalServer.pid ------------------------------------------------

def test_die_with_parent_ends_the_child_when_its_parent_exits() -> None:
    parent = ("import subprocess, sys\nfrom agent_client.launcher import die_with_parent\n"
              "child = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)'], "
              "preexec_fn=die_with_parent)\nprint(child.pid, flush=True)\n")
    out = subprocess.run([sys.executable, "-c", parent], capture_output=True, text=True, timeout=60, check=True)
    child_pid = int(out.stdout.strip())
    try:
        deadline = time.monotonic() + 20.0
        while not process_gone(child_pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert process_gone(child_pid)
    finally:
        if not process_gone(child_pid):
            os.kill(child_pid, signal.SIGKILL)


def test_local_server_pid_names_the_server_process() -> None:
    server = LocalServer()
    assert server.pid is None
    try:
        server.start()
        pid = server.pid
        assert pid is not None and not process_gone(pid)
        assert Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")[1:3] == [b"-m", b"server"]
    finally:
        server.stop()
    assert server.pid == pid and process_gone(pid)


# -- the time limit through config= ---------------------------------------------------------------

def test_make_config_sets_the_task_time_limit_and_the_bare_keyword_does_not() -> None:
    env = gym.make(gym_bridge.WALK_CONTROL_ID, config=WalkControlConfig(base="bias", max_episode_steps=7))
    try:
        assert env.unwrapped.config.max_episode_steps == 7 and env.unwrapped.config.base == "bias"
    finally:
        env.close()
    env = gym.make(gym_bridge.WALK_CONTROL_ID, max_episode_steps=7)  # Gymnasium's TimeLimit only
    try:
        assert env.unwrapped.config.max_episode_steps == WalkControlConfig().max_episode_steps
        assert env.spec is not None and env.spec.max_episode_steps == 7
    finally:
        env.close()
    assert gym_bridge.WalkControlEnv(max_episode_steps=7).config.max_episode_steps == 7


# -- WalkControl's pinned base walk ---------------------------------------------------------------

def _first_reset(config: WalkControlConfig) -> dict[str, Any]:
    method, params = next(WalkControlTask(config).reset_calls(np.random.default_rng(0), None))
    assert method == "Reset"
    return params


def _as_params(message: dict[str, Any]) -> WalkParams:
    return WalkParams(**message)


def test_without_walk_params_the_worker_keeps_its_own_set() -> None:
    assert "walk_params" not in _first_reset(WalkControlConfig())


def test_walk_params_file_is_sent_complete_and_resolved_for_the_robot_type(tmp_path: Path) -> None:
    path = tmp_path / "pinned.toml"
    save_params(load_params(), path)  # a copy of today's default set, with its [walk.typeN] tables
    for robot_type in (0, 1):
        sent = _first_reset(WalkControlConfig(robot_type=robot_type, walk_params=str(path)))["walk_params"]
        assert set(sent) == {s.name for s in PARAM_SPECS} | {"swing_profile"}
        assert _as_params(sent) == load_params().for_type(robot_type)
    assert load_params().for_type(1).phase_length != load_params().phase_length  # type 1's own value was used


def test_walk_params_map_is_a_walk_table_over_the_builtin_defaults() -> None:
    cfg = WalkControlConfig(robot_type=1, walk_params={"step_height": 30.0, "type1": {"phase_length": 0.3}})
    sent = _first_reset(cfg)["walk_params"]
    assert _as_params(sent) == WalkParams(step_height=30.0, phase_length=0.3)
    assert sent == walk_params_message(cfg.pinned_walk_params())
    # gait_period_s unset: the clock phase (base "bias") follows the pinned phase_length
    bias = WalkControlTask(WalkControlConfig(base="bias", walk_params={"phase_length": 0.3}))
    assert bias.phase({"cycle": 15, "phase": 0.0}) == pytest.approx(0.5)  # 15 x 20 ms of a 0.6 s gait


@pytest.mark.parametrize("walk_params, message", [
    ({"no_such_param": 1.0}, "unknown walk parameters"),
    ({"phase_length": -1.0}, "phase_length"),
    ({"type1": 3.0}, "type1 must be a map"),
    ("/nonexistent/params.toml", "cannot read"),
    (42, "file path or a map"),
])
def test_bad_walk_params_fail_when_the_config_is_built(walk_params: Any, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        WalkControlConfig(walk_params=walk_params)


@pytest.fixture(scope="module")
def stack() -> Any:
    with LocalStack(1, reset_mode="trainer") as s:
        yield s


def test_worker_reset_walk_params_win_over_the_type_overrides(stack: LocalStack) -> None:
    # Type 1's default set overrides phase_length; a Reset's walk_params must still set it.
    ep = stack.endpoints[0]
    client = ControlClient(ep.address, timeout_s=60, is_alive=ep.is_alive)
    try:
        client.call("Connect", {"robot_type": 1})
        phases = []
        for phase_length in (0.2, 0.3):
            client.call("Reset", {"walk_params": {"phase_length": phase_length}, "command": [1.0, 0.0, 0.0],
                                  "settle_cycles": 5})
            phases.append(client.call("Step", {"cycles": 5})["phase"])
        assert phases[0] != phases[1]
        client.call("Close")
    finally:
        client.close()


def test_pinning_the_workers_own_set_changes_nothing_and_another_set_does(stack: LocalStack, tmp_path: Path) -> None:
    path = tmp_path / "pinned.toml"
    save_params(load_params(), path)
    runs = []
    for walk_params in (None, str(path), {}):  # {}: the built-in WalkParams defaults, another walk
        env = gym_bridge.WalkControlEnv(worker_address=stack.endpoints[0].address, settle_s=0.2,
                                        walk_params=walk_params)
        try:
            obs, _ = env.reset(seed=0)
            steps = [obs] + [env.step(np.full(8, 0.2, np.float32))[0] for _ in range(5)]
            runs.append(np.stack(steps))
        finally:
            env.close()
    np.testing.assert_array_equal(runs[0], runs[1])
    assert not np.array_equal(runs[0], runs[2])  # the pinned set does reach the worker


# -- NaoAgent servo: the parameter set's own settings ---------------------------------------------

def test_agent_servo_uses_the_parameter_sets_gain_like_the_tuning_bench(tmp_path) -> None:
    # bench/tune_walk.py tunes servo_gain / servo_prediction through WalkEngine.servo; an agent that
    # used the plain UT gain instead walked the 2026-12-17 default at half the tuned speed.
    from walk_engine import load_params, save_params

    params = load_params().replace(servo_gain=0.3, servo_prediction=0.0)
    path = tmp_path / "gain.toml"
    save_params(params, path)
    perception = Perception(gyro_dps=np.zeros(3), acc_mps2=np.array([0.0, 0.0, 9.81]))
    agent = NaoAgent(AgentConfig(params_path=str(path)))
    first = agent.compute_velocities(perception)
    overridden = NaoAgent(AgentConfig(params_path=str(path), servo_gain=0.15)).compute_velocities(perception)
    vmax = {j.effector: j.max_speed_rps for j in agent.model.joints}
    moving = [e for e, v in overridden.items() if 1e-6 < abs(v) < 0.45 * vmax[e]]  # unclamped at twice the gain
    assert moving, "the stand pose should move some joints from the build pose"
    for effector in moving:
        assert first[effector] == pytest.approx(2.0 * overridden[effector])


def test_worker_engine_drives_joints_with_its_sets_servo() -> None:
    # The gym workers' NaoAgent gets no servo of its own: ActionEngine.servo is the parameter set's
    # (WalkEngine.servo), so GaitParams-v0's start point walks exactly like the default walk.
    from agent_client.worker import ActionEngine
    from walk_engine import WalkCommand, load_params

    engine = ActionEngine(0, load_params().replace(servo_gain=0.3, servo_prediction=0.0))
    agent = NaoAgent(AgentConfig(), engine=engine, make_command=WalkCommand)
    perception = Perception(gyro_dps=np.zeros(3), acc_mps2=np.array([0.0, 0.0, 9.81]))
    velocities = agent.compute_velocities(perception)
    # The same targets through the plain servo at the set's gain (joints still at the build pose, 0):
    from walk_engine import servo_velocities

    by_hand = servo_velocities(engine.last_targets_deg, dict.fromkeys(agent.model.joint_names, 0.0), 0, gain=0.3)
    assert velocities == pytest.approx(by_hand)
    assert velocities != pytest.approx(servo_velocities(engine.last_targets_deg,
                                                        dict.fromkeys(agent.model.joint_names, 0.0), 0))
