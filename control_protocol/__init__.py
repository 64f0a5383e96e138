"""The trainer <-> agent-worker control protocol: pyzmq REQ/REP with msgpack bodies.

- :mod:`control_protocol.codec`: msgpack with numpy arrays as typed binary (dtype whitelist,
  shape, bounded size); never pickle.
- :mod:`control_protocol.schema`: request / reply envelopes, method names, error kinds and
  the exceptions a trainer sees.
- :mod:`control_protocol.client`: :class:`ControlClient`, the REQ side (timeouts, dead-worker
  detection, socket reset after a timeout), also usable split into ``send`` / ``receive`` so
  a trainer can drive N workers concurrently.
- :mod:`control_protocol.types`: the results as TypedDicts (:class:`ConnectInfo`,
  :class:`WorkerState`, :class:`StepResult`, :class:`RewardIngredients`), every key with its
  unit and shape.

The REP side (the worker) lives in :mod:`agent_client.control`. The protocol is documented in
``protocol.md`` ("Control protocol").
"""

from control_protocol.client import ControlClient
from control_protocol.codec import DEFAULT_MAX_MESSAGE_BYTES, CodecError, decode, encode
from control_protocol.schema import (
    METHODS,
    PROTOCOL_VERSION,
    ControlError,
    ErrorKind,
    RemoteError,
    WorkerDied,
    WorkerTimeout,
)
from control_protocol.types import ConnectInfo, RewardIngredients, StepResult, WorkerState

__all__ = [
    "DEFAULT_MAX_MESSAGE_BYTES",
    "METHODS",
    "PROTOCOL_VERSION",
    "CodecError",
    "ConnectInfo",
    "ControlClient",
    "ControlError",
    "ErrorKind",
    "RemoteError",
    "RewardIngredients",
    "StepResult",
    "WorkerDied",
    "WorkerState",
    "WorkerTimeout",
    "decode",
    "encode",
]
