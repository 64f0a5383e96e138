"""ControlEndpoint + ControlClient in one process: bad requests get error replies and serving goes on;
timeouts and dead workers raise clear errors instead of hanging."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator

import msgpack
import numpy as np
import pytest
import zmq

from agent_client.control import ControlEndpoint, SimError
from control_protocol import ControlClient, RemoteError, WorkerDied, WorkerTimeout
from control_protocol.codec import decode, encode
from control_protocol.schema import ErrorKind, RequestError


def handler(method: str, params: dict) -> object:
    if method == "Ping":
        return {"pong": True}
    if method == "Step":
        if "boom" in params:
            raise ZeroDivisionError("boom")
        if "sim" in params:
            raise SimError("server gone")
        if "bad" in params:
            raise RequestError(ErrorKind.BAD_PARAMS, "bad cycles")
        return {"twice": np.asarray(params["x"]) * 2}
    raise RequestError(ErrorKind.NOT_CONNECTED, "connect first")


@pytest.fixture
def endpoint() -> Iterator[ControlEndpoint]:
    ep = ControlEndpoint("tcp://127.0.0.1:0", handler)
    stop = threading.Event()
    thread = threading.Thread(target=ep.serve, args=(stop.is_set,), daemon=True)
    thread.start()
    try:
        yield ep
    finally:
        stop.set()
        thread.join(5)
        ep.close()


def raw_request(address: str, body: bytes) -> dict:
    sock = zmq.Context.instance().socket(zmq.REQ)
    sock.setsockopt(zmq.LINGER, 0)
    sock.connect(address)
    try:
        sock.send(body)
        assert sock.poll(5000), "no reply to a bad request"
        return decode(sock.recv())
    finally:
        sock.close()


def test_bound_to_a_free_local_port(endpoint: ControlEndpoint) -> None:
    assert endpoint.address.startswith("tcp://127.0.0.1:") and not endpoint.address.endswith(":0")


def test_results_with_arrays(endpoint: ControlEndpoint) -> None:
    with ControlClient(endpoint.address, timeout_s=5) as client:
        out = client.call("Step", {"x": np.arange(3, dtype=np.float32)})
    assert out["twice"].dtype == np.float32
    np.testing.assert_array_equal(out["twice"], [0, 2, 4])


@pytest.mark.parametrize("body, kind", [
    (b"\xc1garbage", "bad_request"),
    (msgpack.packb([1, 2, 3]), "bad_request"),
    (msgpack.packb({"v": 1, "method": "Ping"}), "bad_request"),
    (msgpack.packb({"v": 1, "id": 4, "method": "Fly", "params": {}}), "bad_method"),
    (msgpack.packb({"v": 1, "id": 5, "method": "Step", "params": "x"}), "bad_params"),
])
def test_malformed_requests_get_error_replies_and_serving_goes_on(endpoint: ControlEndpoint, body: bytes,
                                                                  kind: str) -> None:
    reply = raw_request(endpoint.address, body)
    assert reply["ok"] is False and reply["error"]["kind"] == kind and reply["error"]["message"]
    with ControlClient(endpoint.address, timeout_s=5) as client:
        assert client.call("Ping") == {"pong": True}


@pytest.mark.parametrize("params, kind", [({"boom": 1}, "internal"), ({"sim": 1}, "sim_error"),
                                          ({"bad": 1}, "bad_params")])
def test_handler_failures_become_remote_errors(endpoint: ControlEndpoint, params: dict, kind: str) -> None:
    with ControlClient(endpoint.address, timeout_s=5) as client:
        with pytest.raises(RemoteError) as info:
            client.call("Step", params)
        assert info.value.kind == kind
        assert client.call("Ping") == {"pong": True}  # the same client works on


def test_reply_id_is_echoed(endpoint: ControlEndpoint) -> None:
    reply = raw_request(endpoint.address, encode({"v": 1, "id": 77, "method": "Ping", "params": {}}))
    assert reply == {"v": 1, "id": 77, "ok": True, "result": {"pong": True}}


def test_silent_worker_times_out_and_the_client_recovers() -> None:
    ctx = zmq.Context.instance()
    silent = ctx.socket(zmq.REP)  # bound, never answers
    silent.setsockopt(zmq.LINGER, 0)
    port = silent.bind_to_random_port("tcp://127.0.0.1")
    client = ControlClient(f"tcp://127.0.0.1:{port}", timeout_s=0.5)
    try:
        start = time.monotonic()
        with pytest.raises(WorkerTimeout, match="did not answer within 0.5 s"):
            client.call("Ping")
        assert time.monotonic() - start < 5.0
        assert not client.pending
        silent.close()
        deadline = time.monotonic() + 5.0
        while True:  # the worker comes back on that port (zmq releases it asynchronously)
            try:
                ep = ControlEndpoint(f"tcp://127.0.0.1:{port}", handler)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.05)
        answered = threading.Event()
        thread = threading.Thread(target=ep.serve, args=(answered.is_set,), daemon=True)
        thread.start()
        # A request sent while zmq still holds the connection to the closed socket can be lost with it
        # (a CI run hit this once, on a loaded machine): recovering means that a later call gets through.
        for attempt in range(3):
            try:
                assert client.call("Ping", timeout_s=3) == {"pong": True}
                break
            except WorkerTimeout:
                if attempt == 2:
                    raise
        answered.set()
        thread.join(5)
        ep.close()
    finally:
        client.close()


def test_dead_worker_process_is_reported_at_once() -> None:
    client = ControlClient("tcp://127.0.0.1:9", timeout_s=60, is_alive=lambda: False)
    try:
        start = time.monotonic()
        with pytest.raises(WorkerDied, match="has exited"):
            client.call("Step")
        assert time.monotonic() - start < 5.0
    finally:
        client.close()
