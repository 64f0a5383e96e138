"""server/senses.py: per-robot vision perceptors and per-world hearing, without a server."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest

from nao.model import nao_model
from nao.spatial import yaw_quat_xyzw
from server.config import ConfigError, load_settings
from server.senses import AgentSenses, vision_config

pytestmark = pytest.mark.fast


class StandingWorld:
    """Robots standing in the build pose at given torso positions, facing +x."""

    def __init__(self) -> None:
        self.torso: dict[int, np.ndarray] = {}

    def add(self, robot_id: int, pos: tuple[float, float, float]) -> None:
        self.torso[robot_id] = np.asarray(pos, dtype=float)

    def body_pose(self, robot_id: int, name: str):
        rel = np.asarray(nao_model(0).body(name).pos_m)
        rot = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # model yaw -90
        return self.torso[robot_id] + rot @ rel, np.asarray(yaw_quat_xyzw(-90.0))

    def body_positions(self, robot_id, names):
        return np.array([self.body_pose(robot_id, n)[0] for n in names], dtype=float)

    def torso_pose(self, robot_id: int):
        return self.body_pose(robot_id, "torso")

    def ball_state(self):
        return np.array([0.0, 0.0, 0.042]), np.zeros(3)


@dataclass
class Robot:
    world: Any
    robot_id: int


@dataclass
class Uniform:
    unum: int
    side: str = "left"
    team_name: str = "T"


@dataclass
class Agent:
    id: int
    robot: Robot | None
    uniform: Uniform | None


def setup(shared: bool) -> tuple[AgentSenses, list[Agent]]:
    senses = AgentSenses(vision_config(noise=False), seed=0)
    w1 = StandingWorld()
    w2 = w1 if shared else StandingWorld()
    w1.add(0, (-2.0, 0.0, 0.4))
    w2.add(1 if shared else 0, (-1.0, 0.0, 0.4))
    agents = [Agent(1, Robot(w1, 0), Uniform(1)), Agent(2, Robot(w2, 1 if shared else 0), Uniform(2))]
    for a in agents:
        senses.robot_created(a)
    return senses, agents


def peers(agents: list[Agent], a: Agent) -> list[Agent]:
    return [o for o in agents if o.robot is not None and a.robot is not None and o.robot.world is a.robot.world]


def test_shared_world_robots_see_and_hear_each_other() -> None:
    senses, (a, b) = setup(shared=True)
    see = senses.see_text(a, peers([a, b], a), cycle=0)
    assert "(P (team T) (id 2) (head (pol 1.00 " in see  # 1 m straight ahead
    assert senses.say(a, "hi", 1.5, peers([a, b], a)) is None
    assert senses.hear_text(b) == "(hear T 1.50 180.00 hi)"  # the speaker stands 1 m behind b, at -x
    assert senses.hear_text(a) == "(hear T 1.50 self hi)"


def test_separate_worlds_are_isolated() -> None:
    senses, (a, b) = setup(shared=False)
    see = senses.see_text(a, peers([a, b], a), cycle=0)
    assert "(id 2)" not in see and "(id 1)" in see  # only its own lower arms
    senses.say(a, "hi", 0.0, peers([a, b], a))
    assert senses.hear_text(b) == ""


def test_team_less_robots_are_invisible_and_cannot_speak() -> None:
    senses, (a, b) = setup(shared=True)
    b.uniform = None
    assert "(id 2)" not in senses.see_text(a, peers([a, b], a), cycle=0)
    assert "no team" in (senses.say(b, "hi", 0.0, peers([a, b], b)) or "")


def test_removed_robot_frees_its_world() -> None:
    senses, (a, b) = setup(shared=False)
    senses.robot_removed(b)
    assert b.robot is not None and b.robot.world not in senses._hubs  # a closed per-agent world is not kept alive
    assert senses.see_text(b, [], cycle=0) == ""


def test_vision_settings_from_the_command_line() -> None:
    s = load_settings(["--no-vision-noise", "--view-cone", "360", "--ground-truth"], env={})
    cfg = vision_config(s.vision_noise, s.view_cone_deg, s.ground_truth)
    assert not cfg.add_noise and cfg.half_h_deg == 180.0 and cfg.sense_my_pos and cfg.sense_ball_pos
    defaults = load_settings([], env={})
    assert defaults.vision_noise and defaults.view_cone_deg == 120.0 and not defaults.ground_truth
    assert load_settings([], env={"GAITFORGE_SERVER_VISION_NOISE": "0"}).vision_noise is False
    with pytest.raises(ConfigError, match="view_cone_deg"):
        load_settings(["--view-cone", "400"], env={})
