"""Running task call sequences against workers: one at a time, or N concurrently.

A task describes a reset or a step as a generator that yields ``(method, params)``
control calls, receives each result, and finally returns its value. :func:`run_one`
drives one generator over one :class:`~control_protocol.ControlClient`;
:func:`run_many` drives N generators over N clients in lockstep: every round it
sends the next call of every unfinished generator, then gathers every reply, so
the workers (and their servers) compute concurrently.
"""

from __future__ import annotations

from collections.abc import Generator, Sequence
from typing import Any, TypeVar

from control_protocol import ControlClient, ControlError

T = TypeVar("T")
Call = tuple[str, dict[str, Any]]
Calls = Generator[Call, Any, T]


def run_one(client: ControlClient, calls: Calls[T]) -> T:
    """Drive one call sequence to its return value."""
    try:
        call = next(calls)
        while True:
            call = calls.send(client.call(*call))
    except StopIteration as stop:
        return stop.value


def run_many(clients: Sequence[ControlClient], calls: Sequence[Calls[Any] | None]) -> list[Any]:
    """Drive ``calls[i]`` over ``clients[i]`` concurrently; ``None`` entries are skipped (result None).

    The first worker error is raised after every reply of that round was collected
    (so no REQ socket is left half-way), naming the worker's index.
    """
    results: list[Any] = [None] * len(clients)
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
        error: tuple[int, ControlError] | None = None
        for i, (method, params) in pending.items():
            try:
                clients[i].send(method, params)
                sent.append(i)
            except ControlError as exc:
                error = error or (i, exc)
        replies: dict[int, Any] = {}
        for i in sent:
            try:
                replies[i] = clients[i].receive()
            except ControlError as exc:
                error = error or (i, exc)
        if error is not None:
            index, exc = error
            exc.robot_index = index  # type: ignore[attr-defined]
            exc.add_note(f"(robot {index} of {len(clients)}, worker {clients[index].name})")
            raise exc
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
