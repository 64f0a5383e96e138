"""What a gaitforge task is, and the world it drives: the two seams of the Gymnasium envs.

A :class:`World` is one robot's agent worker as the env reaches it: control calls
(``Connect``, ``Reset``, ``Step``, ...) answered with the results of
:mod:`control_protocol.types`. :class:`~control_protocol.ControlClient` is the real one
(pyzmq to a worker process); any object with the same calls works, e.g. the tests'
in-process fake. A :class:`Task` owns the spaces, the calls of a reset and of a step, the
observation, the reward and the episode's end (its time limit included); it does no I/O:
it describes each reset or step as a generator of calls (:data:`Calls`) that
:mod:`gym_bridge.driver` runs over one world, or over N worlds concurrently.
"""

from __future__ import annotations

from collections.abc import Generator
from typing import Any, Protocol, TypeVar

import numpy as np
from gymnasium import spaces

from control_protocol.types import ConnectInfo
from gym_bridge.config import RobotConfig

T = TypeVar("T")
#: One control call: method name and params.
Call = tuple[str, dict[str, Any]]
#: A call sequence: yields calls, is sent each call's result, returns ``T``.
Calls = Generator[Call, Any, T]
#: What a reset returns: observation and info.
ResetReturn = tuple[np.ndarray, dict[str, Any]]
#: What a step returns: observation, reward, terminated, truncated, info (Gymnasium's order).
StepReturn = tuple[np.ndarray, float, bool, bool, dict[str, Any]]


class World(Protocol):
    """One robot's worker, reached by control calls (the surface of :class:`~control_protocol.ControlClient`).

    ``send`` + ``receive`` is one call split in two, so a driver can have N worlds compute at
    once; errors are :class:`~control_protocol.ControlError` subclasses.
    """

    #: Shown in errors (e.g. the worker's address).
    name: str

    def send(self, method: str, params: dict[str, Any] | None = None) -> None: ...

    def receive(self, timeout_s: float | None = None) -> Any: ...

    def call(self, method: str, params: dict[str, Any] | None = None, timeout_s: float | None = None) -> Any: ...

    def close(self) -> None: ...


class Task(Protocol):
    """One robot's task: spaces, the calls of a reset and a step, observation, reward, episode end.

    ``step_calls`` reports ``terminated`` when the task's episode really ended (a fall, the one
    walk of an episodic task) and ``truncated`` when its own time limit :attr:`max_episode_steps`
    cut it (see :class:`~gym_bridge.env.GaitforgeEnv`).
    """

    @property
    def config(self) -> RobotConfig: ...

    @property
    def observation_space(self) -> spaces.Space[Any]: ...

    @property
    def action_space(self) -> spaces.Space[Any]: ...

    @property
    def max_episode_steps(self) -> int | None:
        """Steps after which a step reports ``truncated``; None: episodes always end by themselves."""
        ...

    @property
    def last_reward(self) -> dict[str, Any]:
        """The last step's reward and its terms (empty after a reset)."""
        ...

    def connect_params(self) -> dict[str, Any]:
        """Params of the ``Connect`` call."""
        ...

    def on_connect(self, info: ConnectInfo) -> None:
        """Take in the world's ``Connect`` result (side, joint names, ...)."""
        ...

    def reset_calls(self, rng: np.random.Generator, options: dict[str, Any] | None) -> Calls[ResetReturn]:
        """A new episode (``rng``: the env's seeded generator, for start randomisation)."""
        ...

    def step_calls(self, action: np.ndarray) -> Calls[StepReturn]:
        """One env step with ``action`` (an element of :attr:`action_space`)."""
        ...


__all__ = ["Call", "Calls", "ResetReturn", "StepReturn", "Task", "World"]
