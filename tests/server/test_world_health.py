"""The world health check over real sockets: a world poisoned behind the input checks' back is repaired.

Input validation keeps ``(ball (vel 1e160 0 0))`` out (tests/test_hardening.py), so here the poison
comes from inside: a real World whose next step first sets the ball to 1e160 m/s (what a solver
explosion would do), run by an in-process SimServer in a thread. Without the check every robot of
that world falls through the floor for good (z = -4.5 m after 50 cycles) and percepts carry NaN.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Iterator

import pytest
from helpers_agent import RawAgent

from server.app import SimServer
from server.config import load_settings
from server.world import World


class PoisonableWorld(World):
    """A real World that breaks itself at the start of the next step when told to (in the server thread)."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.poison: str | None = None

    def step(self) -> None:
        poison, self.poison = self.poison, None
        if poison == "ball":
            self.set_ball(vel_mps=(1e160, 0.0, 0.0))
        elif poison == "robot-below-floor":
            rid = self.robot_ids[0]
            self.teleport(rid, (0.0, 0.0, -5.0), 0.0)
        super().step()


@pytest.fixture(params=["shared", "per-agent"])
def inproc(request: pytest.FixtureRequest, caplog: pytest.LogCaptureFixture) -> Iterator[tuple[SimServer, list]]:
    worlds: list[PoisonableWorld] = []

    def factory(seed: int) -> PoisonableWorld:
        worlds.append(PoisonableWorld(seed=seed))
        return worlds[-1]

    settings = load_settings(["--sync", "--no-real-time", "--no-beam-noise", "--ground-truth", "--agent-port", "0",
                              "--monitor-port", "0", "--world", request.param], env={})
    server = SimServer(settings, world_factory=factory)
    server.bind()
    caplog.set_level(logging.WARNING, logger="server")
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield server, worlds
    finally:
        server.request_stop()
        thread.join(10)
        assert not thread.is_alive()


def torso_z(agent: RawAgent, cycles: int) -> tuple[float, list[str]]:
    texts = [agent.exchange("(syn)").text for _ in range(cycles)]
    p = agent.exchange("(syn)")
    return p.ground_truth["pos"][2], texts + [p.text]


def test_a_nan_world_is_rebuilt_and_its_robots_stand_again(inproc, caplog):
    server, worlds = inproc
    with RawAgent(server.address()[1]) as a:
        a.handshake(0, team="Health", beam=(-3.0, 0.0, 0.0))
        z0, _ = torso_z(a, 20)
        poisoned = server.agents[next(iter(server.agents))].robot.world
        t_before = a.exchange("(syn)").time_s
        poisoned.poison = "ball"
        z, texts = torso_z(a, 60)
        assert "the world was rebuilt" in caplog.text and "ball position is (nan, nan, nan)" in caplog.text
        assert server.agents[next(iter(server.agents))].robot.world is not poisoned
        assert 0.25 < z < 0.6 and abs(z - z0) < 0.1
        assert not any("nan" in t for t in texts[2:]), "percepts still carry NaN after the repair"
        assert a.exchange("(syn)").time_s > t_before  # the clock went on
        assert "Traceback" not in caplog.text


def test_a_robot_below_the_floor_is_reset_at_its_last_healthy_spot(inproc, caplog):
    server, worlds = inproc
    with RawAgent(server.address()[1]) as a:
        a.handshake(0, team="Health", beam=(-3.0, 1.0, 0.0))
        torso_z(a, 20)
        world = server.agents[next(iter(server.agents))].robot.world
        world.poison = "robot-below-floor"
        z, _ = torso_z(a, 60)
        assert "robot reset at (-3.0" in caplog.text and "torso position" in caplog.text
        assert server.agents[next(iter(server.agents))].robot.world is world  # a robot problem: the world stays
        assert 0.25 < z < 0.6
        gt = a.exchange("(syn)").ground_truth["pos"]
        assert abs(gt[0] + 3.0) < 0.2 and abs(gt[1] - 1.0) < 0.2
