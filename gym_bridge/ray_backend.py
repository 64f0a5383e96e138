"""Robots as Ray actors: backend ``"ray"`` of the vector env (needs ``pip install -e '.[ray]'``).

Each robot is one :class:`RobotStackActor`: on whichever node Ray places it (by its
``cpus_per_robot`` CPU resource), the actor starts that robot's server and agent worker
(:class:`~gym_bridge.launch.LocalStack` of one robot) and reports the worker's control address.
The env then talks to the worker directly over the control protocol (pyzmq, as with the
local backend: the step data never goes through Ray, so a step costs what it costs locally).
No host:port list is kept by hand: Ray knows the nodes.

The servers bind 127.0.0.1 on their node. The worker's control endpoint binds 127.0.0.1 too
when this module started a private Ray instance (no cluster address given: every actor is on
this machine), and otherwise the node's Ray address (``ray.util.get_node_ip_address()``), the
address the cluster's nodes already reach each other on.

A robot is alive while its actor answers and reports its processes running; a dead robot's
actor is killed and a new one placed (:meth:`RayRobots.replace`).
"""

from __future__ import annotations

import logging
import math
import os
import threading
import time
from typing import Any

from control_protocol import ControlClient
from gym_bridge.config import RobotConfig
from gym_bridge.launch import LaunchError, LocalStack
from gym_bridge.robots import robot_types
from gym_bridge.task import World

log = logging.getLogger("gym_bridge.ray_backend")

#: How often a waiting env asks a silent robot's actor whether its processes still run, s.
_PROBE_EVERY_S = 0.5


def _ray() -> Any:
    try:
        import ray
    except ImportError:
        raise ImportError("the Ray backend needs Ray: pip install -e '.[ray]'") from None
    return ray


class RobotStackActor:
    """One robot's server and agent worker, on the node Ray placed this actor on."""

    def __init__(self, robot_type: int, seed: int, reset_mode: str, server_args: tuple[str, ...],
                 control_host: str | None) -> None:
        ray = _ray()
        self._stack = LocalStack(1, robot_types=robot_type, seed=seed, reset_mode=reset_mode, server_args=server_args,
                                 control_host=control_host or ray.util.get_node_ip_address())

    def endpoint(self) -> str:
        """The worker's control address (``tcp://node-ip:port``)."""
        return self._stack.endpoints[0].address

    def alive(self) -> bool:
        """The robot's worker and server both run."""
        return self._stack.alive(0)

    def pids(self) -> dict[str, list[int]]:
        """Process ids of the robot's server and worker (on the actor's node)."""
        return self._stack.pids

    def close(self) -> None:
        self._stack.close()


class _ActorProbe:
    """``is_alive`` for a control client: False once the actor is gone or reports its processes dead.

    It never blocks: it asks the actor at most every ``_PROBE_EVERY_S`` and reads the answer later.
    """

    def __init__(self, actor: Any) -> None:
        self._actor = actor
        self._ref: Any = None
        self._asked_at = 0.0

    def __call__(self) -> bool:
        ray = _ray()
        if self._ref is None:
            if time.monotonic() - self._asked_at >= _PROBE_EVERY_S:
                self._ref, self._asked_at = self._actor.alive.remote(), time.monotonic()
            return True
        ready, _ = ray.wait([self._ref], timeout=0)
        if not ready:
            return True
        ref, self._ref = self._ref, None
        try:
            return bool(ray.get(ref))
        except ray.exceptions.RayError:
            return False


class RayWorld:
    """One robot's :class:`~gym_bridge.task.World`: a control client to its actor's worker; closing it ends the actor."""

    def __init__(self, actor: Any, address: str, timeout_s: float, session: _RaySession) -> None:
        self.actor = actor
        self.address = address
        self._session = session
        self._client = ControlClient(address, timeout_s=timeout_s, is_alive=_ActorProbe(actor))
        self.name = f"{address} (Ray actor)"

    @property
    def timeout_s(self) -> float:
        return self._client.timeout_s

    @timeout_s.setter
    def timeout_s(self, value: float) -> None:
        self._client.timeout_s = value

    def send(self, method: str, params: dict[str, Any] | None = None) -> None:
        self._client.send(method, params)

    def receive(self, timeout_s: float | None = None) -> Any:
        return self._client.receive(timeout_s)

    def call(self, method: str, params: dict[str, Any] | None = None, timeout_s: float | None = None) -> Any:
        return self._client.call(method, params, timeout_s)

    def pids(self, timeout_s: float = 10.0) -> dict[str, list[int]]:
        """The robot's server and worker process ids (on its node)."""
        ray = _ray()
        result: dict[str, list[int]] = ray.get(self.actor.pids.remote(), timeout=timeout_s)
        return result

    def close(self) -> None:
        if self.actor is None:
            return
        self._client.close()
        ray = _ray()
        try:
            ray.get(self.actor.close.remote(), timeout=10.0)
        except ray.exceptions.RayError:
            pass  # the actor is already gone: its processes died with it (die_with_parent)
        ray.kill(self.actor, no_restart=True)
        self.actor = None
        self._session.release()


class _RaySession:
    """The process's connection to Ray, counted: the last world closed disconnects what this module connected."""

    _lock = threading.Lock()
    _users = 0
    _connected_here = False
    #: This module started a private instance on this machine (so every actor runs here).
    private = False

    @classmethod
    def acquire(cls, address: str | None) -> _RaySession:
        ray = _ray()
        with cls._lock:
            if not ray.is_initialized():
                if address:
                    ray.init(address=address, logging_level=logging.WARNING)
                else:
                    # A new private instance on this machine, no dashboard ("local": never join a
                    # cluster that `ray start` left running here). Ray runs its workers at nice 15
                    # by default; the robots are this run's workload, so they keep the trainer's priority.
                    ray.init(address="local", num_cpus=os.cpu_count(), include_dashboard=False,
                             logging_level=logging.WARNING, _system_config={"worker_niceness": 0})
                cls._connected_here = True
                cls.private = not address
            cls._users += 1
        return cls()

    def release(self) -> None:
        ray = _ray()
        with self._lock:
            type(self)._users -= 1
            if self._users == 0 and self._connected_here:
                ray.shutdown()
                type(self)._connected_here = type(self).private = False


class RayRobots:
    """``num_robots`` robots as Ray actors (the vector env's backend ``"ray"``; see the module docstring).

    ``address``: a running cluster (``"auto"``, ``"ray://head:10001"``, ``"10.0.0.5:6379"``); None
    or "": start a private Ray instance on this machine (its CPUs as resources), or use the one
    this process already initialised. ``cpus_per_robot``: the CPU resource each robot's actor
    holds, so Ray places as many robots on a node as its CPUs allow. ``start_timeout_s``:
    longest wait for every actor to be placed and its processes to start.
    """

    replaceable = True

    def __init__(self, config: RobotConfig, num_robots: int, *, address: str | None = None,
                 cpus_per_robot: float = 0.5, start_timeout_s: float = 120.0) -> None:
        if not (cpus_per_robot > 0 and math.isfinite(cpus_per_robot)):
            raise ValueError(f"cpus_per_robot must be > 0, got {cpus_per_robot}")
        self.config = config
        self.address = address or None
        self.cpus_per_robot = cpus_per_robot
        self.start_timeout_s = start_timeout_s
        self._types = robot_types(config, num_robots)
        self.worlds: list[World] = []
        try:
            self.worlds = list(self._start(list(range(num_robots))))
        except BaseException:
            self.close()
            raise

    def _start(self, indexes: list[int]) -> list[RayWorld]:
        ray = _ray()
        cfg = self.config
        sessions = [_RaySession.acquire(self.address) for _ in indexes]
        remote = ray.remote(RobotStackActor).options(num_cpus=self.cpus_per_robot, max_restarts=0)
        control_host = "127.0.0.1" if _RaySession.private else None
        actors = [remote.remote(self._types[i], cfg.server_seed + i, cfg.reset_mode, tuple(cfg.server_args),
                                control_host) for i in indexes]

        def abandon() -> None:
            for actor, session in zip(actors, sessions):
                ray.kill(actor, no_restart=True)
                session.release()

        try:
            addresses = ray.get([a.endpoint.remote() for a in actors], timeout=self.start_timeout_s)
        except ray.exceptions.GetTimeoutError:
            abandon()
            raise LaunchError(
                f"Ray did not place and start {len(indexes)} robot(s) within {self.start_timeout_s:g} s; each asks "
                f"for {self.cpus_per_robot:g} CPU and the cluster has {ray.cluster_resources().get('CPU', 0):g} "
                f"({ray.available_resources().get('CPU', 0):g} free): lower env.cpus_per_robot or add nodes") from None
        except ray.exceptions.RayError as exc:
            abandon()
            raise LaunchError(f"a robot's Ray actor failed to start its server and worker: {exc}") from None
        return [RayWorld(a, addr, cfg.request_timeout_s, s) for a, addr, s in zip(actors, addresses, sessions)]

    def replace(self, index: int) -> World:
        old = self.worlds[index]
        old.close()
        self.worlds[index] = self._start([index])[0]
        log.warning("robot %d: new Ray actor, worker at %s", index, self.worlds[index].name)
        return self.worlds[index]

    def close(self) -> None:
        for world in self.worlds:
            world.close()
        self.worlds = []
