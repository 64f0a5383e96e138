"""Running task call sequences against workers: one at a time, or N concurrently.

A task describes a reset or a step as a generator that yields ``(method, params)``
control calls, receives each result, and finally returns its value
(:data:`gym_bridge.task.Calls`). :func:`run_one` drives one generator over one
:class:`~gym_bridge.task.World`; :func:`run_many` drives N generators over N worlds in
lockstep: every round it sends the next call of every unfinished generator, then
gathers every reply, so the workers (and their servers) compute concurrently.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, TypeVar

from control_protocol import ControlError, RemoteError, WorkerTimeout
from control_protocol.schema import ErrorKind
from gym_bridge.task import Call, Calls, World

T = TypeVar("T")


def run_one(world: World, calls: Calls[T]) -> T:
    """Drive one call sequence to its return value."""
    try:
        call = next(calls)
        while True:
            call = calls.send(world.call(*call))
    except StopIteration as stop:
        return stop.value


def run_many(worlds: Sequence[World], calls: Sequence[Calls[Any] | None], *,
             failures: dict[int, ControlError] | None = None) -> list[Any]:
    """Drive ``calls[i]`` over ``worlds[i]`` concurrently; ``None`` entries are skipped (result None).

    The first worker error is raised after every reply of that round was collected
    (so no REQ socket is left half-way), with its ``robot_index`` set and a note naming the worker.
    With ``failures`` given, a robot whose world failed (:func:`is_robot_failure`) is put there
    instead (index -> error, result None) and the others run to their end; any other error still raises.
    """
    results: list[Any] = [None] * len(worlds)
    pending: dict[int, Call] = {}
    for i, gen in enumerate(calls):
        if gen is None:
            continue
        try:
            pending[i] = next(gen)
        except StopIteration as stop:
            results[i] = stop.value
    while pending:
        sent: list[int] = []
        errors: dict[int, ControlError] = {}
        for i, (method, params) in pending.items():
            try:
                worlds[i].send(method, params)
                sent.append(i)
            except ControlError as exc:
                errors[i] = exc
        replies: dict[int, Any] = {}
        for i in sent:
            try:
                replies[i] = worlds[i].receive()
            except ControlError as exc:
                errors[i] = exc
        for index, failure in errors.items():
            failure.robot_index = index
            failure.add_note(f"(robot {index} of {len(worlds)}, worker {worlds[index].name})")
        for failure in errors.values():
            if failures is None or not is_robot_failure(failure):
                raise failure
        if failures is not None:
            failures.update(errors)
            for index in errors:
                gen = calls[index]
                assert gen is not None
                gen.close()
        next_pending: dict[int, Call] = {}
        for i, reply in replies.items():
            gen = calls[i]
            assert gen is not None
            try:
                next_pending[i] = gen.send(reply)
            except StopIteration as stop:
                results[i] = stop.value
        pending = next_pending
    return results


def is_robot_failure(error: ControlError) -> bool:
    """The robot itself is gone (its worker died, hangs, or lost its server), not the request at fault.

    Such a robot can be replaced and its episode cut short; a refused request (bad params, a
    method before Connect) is the caller's bug and replacing the robot would not help.
    """
    return isinstance(error, WorkerTimeout) or (isinstance(error, RemoteError) and error.kind == ErrorKind.SIM_ERROR)
