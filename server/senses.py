"""Vision and hearing for the server's agents: one vision perceptor per robot, one hearing hub per world.

The glue between the server loop (server/app.py) and the pure modules
server/vision.py and server/hearing.py. Robots only see and hear robots of
their own world, so with ``--world per-agent`` a robot sees nobody but itself
and hears only itself.

Each vision perceptor gets its own numpy Generator seeded from the server
seed and the agent's connection id, so the same seed, config and connection
order give the same noise.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any, Protocol

import numpy as np

from server.hearing import HearingHub
from server.vision import ROBOT_MARKERS, RobotMarkers, VisionConfig, VisionPerceptor

#: SimSpark's view cone, degrees (full opening, horizontal and vertical).
DEFAULT_VIEW_CONE_DEG = 120.0


class RobotLike(Protocol):
    """What this module reads of an agent's robot (:class:`server.agent_session.Robot`)."""

    @property
    def world(self) -> Any: ...
    @property
    def robot_id(self) -> int: ...


class UniformLike(Protocol):
    """What this module reads of an agent's uniform (:class:`server.game_state.Uniform`)."""

    @property
    def side(self) -> str: ...
    @property
    def team_name(self) -> str: ...
    @property
    def unum(self) -> int: ...


class AgentLike(Protocol):
    """What this module reads from a server-side agent session (:class:`server.agent_session.AgentSession`)."""

    @property
    def id(self) -> int: ...
    @property
    def robot(self) -> RobotLike | None: ...
    @property
    def uniform(self) -> UniformLike | None: ...


def _side(a: AgentLike) -> str:
    """The agent's team side, ``"none"`` before init (hearing and vision treat it as a team of its own)."""
    return a.uniform.side if a.uniform is not None else "none"


def vision_config(noise: bool = True, view_cone_deg: float = DEFAULT_VIEW_CONE_DEG,
                  training_fields: bool = False) -> VisionConfig:
    """The server's vision settings: ``training_fields`` turns on mypos/myorien/ballpos (``--ground-truth``)."""
    return VisionConfig(view_cone_h_deg=view_cone_deg, view_cone_v_deg=view_cone_deg, add_noise=noise,
                        sense_my_pos=training_fields, sense_my_orien=training_fields,
                        sense_ball_pos=training_fields)


class AgentSenses:
    """Vision perceptors and hearing hubs of one server."""

    def __init__(self, config: VisionConfig, seed: int, decimals: int = 2) -> None:
        self.config = config
        self.seed = int(seed)
        #: Decimals of the numbers in See and hear (server setting ``decimals``).
        self.decimals = decimals
        self._perceptors: dict[int, VisionPerceptor] = {}
        self._hubs: dict[Any, HearingHub] = {}  # world -> hub (keyed by the object: ids get reused)
        # Marker positions of every robot of a world, computed once per server cycle.
        self._marker_cache: dict[Any, tuple[int, list[RobotMarkers]]] = {}

    # -- robots come and go ------------------------------------------------------------------------

    def robot_created(self, a: AgentLike) -> None:
        """``a``'s robot was built (or rebuilt in a fresh world): it gets a vision perceptor and ears."""
        assert a.robot is not None
        rng = np.random.default_rng([self.seed % (1 << 63), a.id])  # SeedSequence wants entropy >= 0
        self._perceptors[a.id] = VisionPerceptor(self.config, rng)
        self._hub(a.robot.world).add_listener(a.id, _side(a))

    def uniform_granted(self, a: AgentLike) -> None:
        """``a`` got its team and number: it hears as a member of its team."""
        hub = self._hubs.get(a.robot.world) if a.robot is not None else None
        if hub is not None:
            hub.set_team(a.id, _side(a))

    def robot_removed(self, a: AgentLike) -> None:
        """``a``'s robot is about to leave its world (still ``a.robot.world``)."""
        self._perceptors.pop(a.id, None)
        if a.robot is None:
            return
        world = a.robot.world
        hub = self._hubs.get(world)
        if hub is not None:
            hub.remove_listener(a.id)
            if hub.empty:
                del self._hubs[world]  # do not keep a closed per-agent world alive
        self._marker_cache.pop(world, None)

    def _hub(self, world: Any) -> HearingHub:
        hub = self._hubs.get(world)
        if hub is None:
            hub = self._hubs[world] = HearingHub()
        return hub

    # -- vision ------------------------------------------------------------------------------------

    def see_text(self, a: AgentLike, world_agents: Iterable[AgentLike], cycle: int) -> str:
        """The ``(See ...)`` of agent ``a``; ``world_agents`` are all agents with a robot in its world."""
        perceptor = self._perceptors.get(a.id)
        if perceptor is None or a.robot is None:
            return ""
        world = a.robot.world
        head_pos, head_quat = world.body_pose(a.robot.robot_id, "head")
        ball_pos, _ = world.ball_state()
        robots = self._markers(world, world_agents, cycle)
        return perceptor.percept_sexp(head_pos, head_quat, _side(a), ball_pos, robots, self.decimals)

    def _markers(self, world: Any, world_agents: Iterable[AgentLike], cycle: int) -> list[RobotMarkers]:
        cached = self._marker_cache.get(world)
        if cached is not None and cached[0] == cycle:
            return cached[1]
        robots: list[RobotMarkers] = []
        for other in world_agents:
            if other.robot is None or other.uniform is None:
                continue  # team-less robots are never seen
            # One query for all marker bodies of the robot.
            xyz = [tuple(p) for p in world.body_positions(other.robot.robot_id, ROBOT_MARKERS).tolist()]
            parts = tuple(zip(ROBOT_MARKERS, xyz))
            robots.append(RobotMarkers(other.id, other.uniform.team_name, other.uniform.unum, parts))
        self._marker_cache[world] = (cycle, robots)
        return robots

    # -- hearing -----------------------------------------------------------------------------------

    def say(self, a: AgentLike, message: str, game_time_s: float, world_agents: Iterable[AgentLike]) -> str | None:
        """Broadcast ``(say message)`` of ``a`` in its world; returns why it was dropped, if it was."""
        if a.robot is None:
            return "say before the robot exists (send scene first)"
        world = a.robot.world
        positions = {o.id: world.torso_pose(o.robot.robot_id)[0] for o in world_agents if o.robot is not None}
        team_name = a.uniform.team_name if a.uniform is not None else None
        return self._hub(world).say(a.id, _side(a), team_name, positions[a.id], message, game_time_s, positions)

    def hear_text(self, a: AgentLike) -> str:
        """The ``(hear ...)`` predicates of ``a``'s next perception (also refills its capacity)."""
        hub = self._hubs.get(a.robot.world) if a.robot is not None else None
        if hub is None:
            return ""
        return "".join(m.sexp(self.decimals) for m in hub.collect(a.id))
