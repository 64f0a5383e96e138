"""Where a vector env's robots live, and how a failed one is replaced: the robot pools.

A :class:`RobotPool` holds one :class:`~gym_bridge.task.World` per robot (in robot order)
and can :meth:`~RobotPool.replace` robot ``i`` by a fresh one after its worker died, hung or
lost its server. :class:`~gym_bridge.vector.GaitforgeVectorEnv` then cuts that robot's episode
short and goes on (see its docstring). The pools:

- :class:`LocalRobots` (backend ``"local"``, the default): servers and workers started here
  (:class:`~gym_bridge.launch.LocalStack`); a replacement is a new server and worker.
- :class:`AttachedRobots`: workers someone else runs (``tcp://host:port``); a replacement is a
  fresh connection to the same address, which helps once whoever runs it restarted it.
- :class:`GivenWorlds`: worlds handed in (e.g. in-process fakes); they cannot be replaced.
- :class:`gym_bridge.ray_backend.RayRobots` (backend ``"ray"``): one Ray actor per robot,
  placed on a Ray cluster's nodes by CPU; a replacement is a new actor.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Protocol

from control_protocol import ControlClient
from gym_bridge.config import RobotConfig
from gym_bridge.launch import LocalStack
from gym_bridge.task import World

#: The pools :func:`gym_bridge.make_vector_env` builds by name.
BACKENDS = ("local", "ray")


class RobotPool(Protocol):
    """One world per robot, in robot order, and a way to replace a failed robot."""

    #: ``worlds[i]`` drives robot ``i``.
    worlds: list[World]

    @property
    def replaceable(self) -> bool:
        """Whether :meth:`replace` can give a new robot (False: a failure ends the run)."""
        ...

    def replace(self, index: int) -> World:
        """Retire robot ``index``'s world and give a fresh one in its place (also in :attr:`worlds`)."""
        ...

    def close(self) -> None:
        """Close every world and stop whatever the pool started."""
        ...


def robot_types(config: RobotConfig, num_robots: int) -> list[int]:
    """The robot type of each robot (one type for all, today)."""
    return [config.robot_type] * num_robots


class LocalRobots:
    """``num_robots`` servers and workers on this machine (``config.robots_per_server`` robots a server).

    Robot ``i`` is first in the shared :attr:`stack`; a replacement gets a stack of its own
    (one server, one worker, server seed ``server_seed + i``), so the other robots are untouched.
    """

    replaceable = True

    def __init__(self, config: RobotConfig, num_robots: int) -> None:
        self.config = config
        self.stack = LocalStack(num_robots, robot_types=robot_types(config, num_robots), seed=config.server_seed,
                                reset_mode=config.reset_mode, server_args=config.server_args,
                                robots_per_server=config.robots_per_server)
        self._replacements: dict[int, LocalStack] = {}
        self.worlds: list[World] = [self._client(ep.address, ep.is_alive) for ep in self.stack.endpoints]

    def _client(self, address: str, is_alive: Callable[[], bool] | None) -> ControlClient:
        return ControlClient(address, timeout_s=self.config.request_timeout_s, is_alive=is_alive)

    def replace(self, index: int) -> World:
        self.worlds[index].close()
        if index in self._replacements:
            self._replacements.pop(index).close()
        else:
            self.stack.retire(index)
        cfg = self.config
        stack = LocalStack(1, robot_types=cfg.robot_type, seed=cfg.server_seed + index, reset_mode=cfg.reset_mode,
                           server_args=cfg.server_args)
        self._replacements[index] = stack
        endpoint = stack.endpoints[0]
        self.worlds[index] = self._client(endpoint.address, endpoint.is_alive)
        return self.worlds[index]

    def close(self) -> None:
        for world in self.worlds:
            world.close()
        self.worlds = []
        for stack in self._replacements.values():
            stack.close()
        self._replacements = {}
        self.stack.close()


class AttachedRobots:
    """Workers already running at ``addresses`` (one per robot); nothing is started or stopped here."""

    replaceable = True

    def __init__(self, config: RobotConfig, addresses: Sequence[str]) -> None:
        self.config = config
        self.addresses = list(addresses)
        self.worlds: list[World] = [ControlClient(a, timeout_s=config.request_timeout_s) for a in self.addresses]

    def replace(self, index: int) -> World:
        self.worlds[index].close()
        self.worlds[index] = ControlClient(self.addresses[index], timeout_s=self.config.request_timeout_s)
        return self.worlds[index]

    def close(self) -> None:
        for world in self.worlds:
            world.close()
        self.worlds = []


class GivenWorlds:
    """Worlds handed in by the caller (e.g. in-process fakes): driven as they are, never replaced."""

    replaceable = False

    def __init__(self, worlds: Sequence[World]) -> None:
        self.worlds: list[World] = list(worlds)

    def replace(self, index: int) -> World:
        raise RuntimeError("worlds handed to the env cannot be replaced")

    def close(self) -> None:
        for world in self.worlds:
            world.close()
        self.worlds = []
