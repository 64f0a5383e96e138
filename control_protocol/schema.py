"""Request / reply envelopes of the control protocol, its methods, error kinds and exceptions.

Request (one msgpack map)::

    {"v": 1, "id": 7, "method": "Step", "params": {...}}

Reply::

    {"v": 1, "id": 7, "ok": true,  "result": {...}}
    {"v": 1, "id": 7, "ok": false, "error": {"kind": "bad_params", "message": "..."}}

``id`` is an integer chosen by the client and echoed (``None`` when the request was
too broken to read one). The methods are the paper's Table 1 (``Connect``, ``Reset``,
``Step``, ``GetState``, ``GetReward``) plus ``Close`` and ``Ping``; their params and
results are documented in protocol.md, the results' keys with units and shapes in
:mod:`control_protocol.types`.
"""

from __future__ import annotations

from enum import StrEnum
from typing import Any

PROTOCOL_VERSION = 1
#: The line a worker prints on stdout once its endpoint is bound, followed by its address
#: (launchers and tests wait for it).
READY_PREFIX = "gaitforge worker control listening:"
METHODS = ("Connect", "Reset", "Step", "GetState", "GetReward", "Close", "Ping")
#: The leg joints a Step's ``offsets_deg`` act on unless Connect names others (paper, section 4.3):
#: hip roll, hip pitch, knee and ankle pitch of each leg, perceptor names.
DEFAULT_ACTION_JOINTS = ("rlj2", "rlj3", "rlj4", "rlj5", "llj2", "llj3", "llj4", "llj5")


class ErrorKind(StrEnum):
    """Why a request failed (the ``kind`` of an error reply)."""

    #: Not msgpack, not a map, missing/odd envelope fields, too large.
    BAD_REQUEST = "bad_request"
    #: A method name not in :data:`METHODS`.
    BAD_METHOD = "bad_method"
    #: Params of the wrong type or out of range.
    BAD_PARAMS = "bad_params"
    #: The method needs a connected robot (call Connect first).
    NOT_CONNECTED = "not_connected"
    #: The simulation server refused, vanished or timed out.
    SIM_ERROR = "sim_error"
    #: A bug in the worker; it keeps serving.
    INTERNAL = "internal"


class ControlError(RuntimeError):
    """Base class of everything the control client raises."""

    #: Which robot of a vector env the failed worker drives (set by ``gym_bridge.driver.run_many``).
    robot_index: int | None = None


class RemoteError(ControlError):
    """The worker answered with an error reply."""

    def __init__(self, kind: str, message: str, method: str = "?", address: str = "?") -> None:
        super().__init__(f"{method} at {address} failed ({kind}): {message}")
        self.kind = kind
        self.remote_message = message
        self.method = method


class WorkerTimeout(ControlError):
    """The worker did not answer in time (it may be busy, hung or gone)."""


class WorkerDied(WorkerTimeout):
    """The worker process is known to have exited."""


class RequestError(ValueError):
    """A request that the worker cannot accept; carries the error kind for the reply."""

    def __init__(self, kind: ErrorKind, message: str) -> None:
        super().__init__(message)
        self.kind = kind


def make_request(request_id: int, method: str, params: dict[str, Any] | None = None) -> dict[str, Any]:
    return {"v": PROTOCOL_VERSION, "id": request_id, "method": method, "params": params or {}}


def ok_reply(request_id: int | None, result: Any) -> dict[str, Any]:
    return {"v": PROTOCOL_VERSION, "id": request_id, "ok": True, "result": result}


def error_reply(request_id: int | None, kind: ErrorKind | str, message: str) -> dict[str, Any]:
    return {"v": PROTOCOL_VERSION, "id": request_id, "ok": False,
            "error": {"kind": ErrorKind(kind).value, "message": str(message)[:2000]}}


def parse_request(obj: Any) -> tuple[int, str, dict[str, Any]]:
    """``(id, method, params)`` of a decoded request; :class:`RequestError` when malformed."""
    if not isinstance(obj, dict):
        raise RequestError(ErrorKind.BAD_REQUEST, f"a request is a msgpack map, got {type(obj).__name__}")
    if obj.get("v") != PROTOCOL_VERSION:
        raise RequestError(ErrorKind.BAD_REQUEST, f"protocol version must be {PROTOCOL_VERSION}, got {obj.get('v')!r}")
    request_id = obj.get("id")
    if not isinstance(request_id, int) or isinstance(request_id, bool):
        raise RequestError(ErrorKind.BAD_REQUEST, f"id must be an integer, got {request_id!r}")
    method = obj.get("method")
    if not isinstance(method, str):
        raise RequestError(ErrorKind.BAD_REQUEST, f"method must be a string, got {method!r}")
    if method not in METHODS:
        raise RequestError(ErrorKind.BAD_METHOD, f"unknown method {method[:60]!r}; known: {', '.join(METHODS)}")
    params = obj.get("params", {})
    if params is None:
        params = {}
    if not isinstance(params, dict):
        raise RequestError(ErrorKind.BAD_PARAMS, f"params must be a map, got {type(params).__name__}")
    unknown = set(obj) - {"v", "id", "method", "params"}
    if unknown:
        raise RequestError(ErrorKind.BAD_REQUEST, f"unknown envelope fields {sorted(map(str, unknown))}")
    return request_id, method, params


def request_id_of(obj: Any) -> int | None:
    """The id of a (possibly malformed) request, for echoing in an error reply."""
    if isinstance(obj, dict):
        rid = obj.get("id")
        if isinstance(rid, int) and not isinstance(rid, bool):
            return rid
    return None
