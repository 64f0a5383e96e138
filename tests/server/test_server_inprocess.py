"""SimServer in a thread over a scripted fake world: exact cycle order and server-side guards.

The fake world integrates joint velocities exactly and records teleports, so these tests pin
down the server's own logic independent of the physics.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Iterator
from types import SimpleNamespace

import numpy as np
import pytest
from helpers_agent import RawAgent, drive_until_answered, wait_until

from nao.model import nao_model
from server.app import SimServer
from server.config import load_settings

pytestmark = pytest.mark.fast


class FakeWorld:
    """World API stand-in: angle += velocity * 20 ms per step, both feet always in contact."""

    def __init__(self, seed: int = 0) -> None:
        self.robots: dict[int, dict] = {}
        self.teleports: list[tuple[int, tuple, float]] = []
        self.fail_sense: set[int] = set()
        self.steps = 0

    def add_robot(self, robot_type, torso_pos_m=(0, 0, 0), model_yaw_deg=0.0) -> int:
        rid = len(self.robots)
        model = nao_model(robot_type)
        self.robots[rid] = {"model": model, "deg": dict.fromkeys(model.joint_names, 0.0),
                            "v": {j.effector: 0.0 for j in model.joints}}
        return rid

    def remove_robot(self, rid) -> None:
        del self.robots[rid]

    def set_joint_velocities(self, rid, commands) -> None:
        for effector, velocity_rps in commands:
            self.robots[rid]["v"][effector] = velocity_rps

    def teleport(self, rid, torso_pos_m, model_yaw_deg) -> None:
        self.teleports.append((rid, tuple(torso_pos_m), model_yaw_deg))

    def step(self) -> None:
        self.steps += 1
        for r in self.robots.values():
            for j in r["model"].joints:
                r["deg"][j.perceptor] += 57.29577951308232 * r["v"][j.effector] * 0.02

    def sense(self, rid):
        if rid in self.fail_sense:
            raise RuntimeError("sensor exploded")
        r = self.robots[rid]
        foot = ((0.0, 0.0, -0.01), (0.0, 0.0, 22.6))
        return SimpleNamespace(gyro_dps=(0, 0, 0), acc_mps2=(0, 0, 9.81), joint_deg=dict(r["deg"]),
                               frp=dict.fromkeys(r["model"].frp_bodies, foot))

    # Poses for vision, hearing and the monitor (issue #3): every body at one fixed spot, ball at the centre.
    def body_pose(self, rid, body_name):
        return (-5.0 + rid, 0.0, 0.5), (0.0, 0.0, 0.0, 1.0)

    def body_positions(self, robot_id, names):
        return np.array([self.body_pose(robot_id, n)[0] for n in names], dtype=float)

    def torso_pose(self, rid):
        return self.body_pose(rid, "torso")

    def ball_state(self):
        return (0.0, 0.0, 0.042), (0.0, 0.0, 0.0)

    def close(self) -> None:
        pass


@pytest.fixture
def inproc() -> Iterator[tuple[SimServer, FakeWorld]]:
    worlds: list[FakeWorld] = []

    def factory(seed: int) -> FakeWorld:
        worlds.append(FakeWorld(seed))
        return worlds[-1]

    settings = load_settings(["--sync", "--no-real-time", "--no-beam-noise", "--agent-port", "0",
                              "--monitor-port", "0"], env={})
    server = SimServer(settings, world_factory=factory)
    server.bind()
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield server, worlds[0]
    finally:
        server.request_stop()
        thread.join(10)
        assert not thread.is_alive()


def test_reply_to_perception_k_acts_in_step_k_plus_2(inproc):
    server, _ = inproc
    with RawAgent(server.address()[1]) as a:
        a.handshake(0, team="Exact")
        a.exchange("(syn)")
        texts = []
        p = a.exchange("(he1 0.5)(syn)")
        texts.append(p.text)
        for _ in range(3):
            texts.append(a.exchange("(syn)").text)
    hj1 = [t.split("(HJ (n hj1) (ax ")[1].split(")")[0] for t in texts]
    assert hj1 == ["0.00", "0.57", "1.15", "1.72"]


def test_init_and_beam_teleports_in_team_frame(inproc):
    server, world = inproc
    with RawAgent(server.address()[1]) as a, RawAgent(server.address()[1]) as b:
        a.handshake(0, team="L", beam=(-3.0, 2.0, 45.0))
        drive_until_answered(a, b, "(scene rsg/agent/nao/nao.rsg)")
        drive_until_answered(a, b, "(init (unum 4)(teamname R))")
        drive_until_answered(a, b, "(beam -3 2 45)")
        drive_until_answered(a, b, "(beam 5 20 0)")  # clamped to own half and the field, then flipped
    # b's answer is sent just before the step that runs its beam: the server thread may still be on it.
    assert wait_until(lambda: len(world.teleports) >= 5, 5.0)
    assert world.teleports[0] == (0, (-14.2, 9.2, 0.4), -90.0)
    assert world.teleports[1] == (0, (-3.0, 2.0, 0.4), -45.0)
    assert world.teleports[2] == (1, (14.2, 9.2, 0.4), 90.0)
    assert world.teleports[3] == (1, (3.0, -2.0, 0.4), 135.0)
    assert world.teleports[4] == (1, (-0.0, -10.0, 0.4), 90.0)


def test_unum_announcement_waits_for_a_perception_that_is_sent(inproc):
    """A non-synced agent's perceptions that are never sent must not swallow its one GS unum."""
    server, _ = inproc
    with RawAgent(server.address()[1]) as a, RawAgent(server.address()[1]) as b:
        a.handshake(0, team="Drv")
        drive_until_answered(a, b, "(scene rsg/agent/nao/nao.rsg)")
        drive_until_answered(a, b, "(init (teamname Drv))")
        for _ in range(5):  # cycles in which b's perceptions are built but not sent
            a.exchange("(syn)")
        _, p = drive_until_answered(a, b, "(say hi)")
        assert p.gs.get("unum") == "2"
        _, p = drive_until_answered(a, b, "(say hi)")
        assert "unum" not in p.gs


def test_internal_error_drops_only_that_agent(inproc, caplog):
    server, world = inproc
    with RawAgent(server.address()[1]) as a, RawAgent(server.address()[1]) as b:
        a.handshake(0, team="Ok")
        drive_until_answered(a, b, "(scene rsg/agent/nao/nao.rsg)(syn)")
        world.fail_sense.add(1)
        with caplog.at_level(logging.ERROR, logger="server"):
            b.send("(syn)")  # b is synced: its next perception fails to build
            for _ in range(3):
                a.exchange("(syn)")
        assert any("internal error" in r.getMessage() for r in caplog.records)
        assert 1 not in world.robots
        times = [a.exchange("(syn)").time_s for _ in range(3)]
        assert times[2] > times[0]


def test_answer_timing_counts_steps_on_old_commands():
    """AnswerTiming: counting starts at the first message; a step with no new message since the last one is stale."""
    from server.agent_session import AnswerTiming

    t = AnswerTiming()
    t.step()  # before any message: not counted
    assert (t.steps, t.stale_steps) == (0, 0)
    for fresh in (True, False, True, True, False, False):
        t.fresh = fresh or t.fresh
        t.step()
    assert (t.steps, t.stale_steps) == (6, 3)


def test_lockstep_agent_never_steps_on_old_commands(inproc, caplog):
    """In sync mode every step follows the agent's answer: the disconnect log says 0 stale steps."""
    server, _ = inproc
    caplog.set_level(logging.INFO, logger="server")
    with RawAgent(server.address()[1]) as a:
        a.handshake(0, team="Sync")
        for _ in range(20):
            a.exchange("(he1 0.1)(syn)")
    assert wait_until(lambda: any("physics steps ran on old commands" in r.getMessage() for r in caplog.records), 5.0)
    line = next(r.getMessage() for r in caplog.records if "physics steps ran on old commands" in r.getMessage())
    assert ": 0 of its robot's " in line, line
