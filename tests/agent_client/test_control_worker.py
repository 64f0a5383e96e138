"""A real agent worker (``python -m agent_client --control``) on a real server: Table 1 calls, raw state,
bad params answered with errors while the worker keeps serving, Close with exit."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
import zmq
from conftest import free_port

from control_protocol import ControlClient, RemoteError
from control_protocol.codec import decode, encode
from control_protocol.schema import make_request
from control_protocol.types import ConnectInfo, RewardIngredients, StepResult, WorkerState
from gym_bridge.launch import LocalStack
from nao.model import nao_model


@pytest.fixture(scope="module")
def worker() -> Iterator[tuple[LocalStack, ControlClient]]:
    stack = LocalStack(1, reset_mode="reconnect")
    ep = stack.endpoints[0]
    client = ControlClient(ep.address, timeout_s=60, is_alive=ep.is_alive)
    try:
        yield stack, client
    finally:
        client.close()
        stack.close()


def test_calls_before_connect_say_so(worker: tuple[LocalStack, ControlClient]) -> None:
    _, client = worker
    assert client.call("Ping") == {"connected": False}
    with pytest.raises(RemoteError) as info:
        client.call("Step", {"cycles": 1})
    assert info.value.kind == "not_connected"


def test_connect_reset_step_state_reward(worker: tuple[LocalStack, ControlClient]) -> None:
    _, client = worker
    info = client.call("Connect", {"robot_type": 0})
    model = nao_model(0)
    assert info["joint_names"] == list(model.joint_names) and info["side"] == "left" and info["unum"] >= 1
    assert set(info) == ConnectInfo.__required_keys__
    state = client.call("Reset", {"beam": [-12.0, 0.0, 0.0], "command": [1.0, 0.0, 0.0], "settle_cycles": 20})
    assert set(state) == WorkerState.__required_keys__
    assert state["cycle"] == 0 and state["has_ground_truth"]
    assert abs(state["torso_pos_m"][0] + 12.0) < 0.1 and abs(state["torso_pos_m"][1]) < 0.1
    assert state["joint_deg"].shape == (len(model.joint_names),) and state["frp_force_n"].shape == (2, 3)
    assert state["frp_contact"].dtype == bool and state["frp_contact"].all()  # standing on both feet
    assert state["phase_vector"].shape == (2,)
    t0 = state["time_s"]
    state = client.call("Step", {"cycles": 25, "offsets_deg": np.zeros(8)})
    assert state["cycles_run"] == 25 and state["cycle"] == 25 and set(state) == StepResult.__required_keys__
    assert state["time_s"] == pytest.approx(t0 + 0.5, abs=1e-6)
    assert state["walking"]
    again = client.call("GetState")
    np.testing.assert_array_equal(again["joint_deg"], state["joint_deg"])
    raw = client.call("GetReward")
    assert raw["cycles"] == 25 and set(raw) == RewardIngredients.__required_keys__
    np.testing.assert_allclose(raw["progress_m"], raw["torso_now_m"] - raw["torso_start_m"])
    assert raw["progress_m"][0] > 0.0  # walked toward +x


def test_offsets_move_the_joints(worker: tuple[LocalStack, ControlClient]) -> None:
    _, client = worker
    client.call("Connect")
    joints = ["rle3", "rlj4", "rlj5", "rlj2", "llj2", "llj3", "llj4", "llj5"]  # effector names work too
    client.call("Reset", {"base": "bias", "settle_cycles": 30, "action_joints": joints})
    before = client.call("GetState")
    k = nao_model(0).joint_names.index("rlj3")
    offsets = np.zeros(8)
    offsets[0] = 20.0
    after = client.call("Step", {"cycles": 15, "offsets_deg": offsets})
    assert after["targets_deg"][k] == pytest.approx(before["targets_deg"][k] + 20.0, abs=1e-6)
    assert after["joint_deg"][k] > before["joint_deg"][k] + 5.0


@pytest.mark.parametrize("method, params, kind", [
    ("Step", {"offsets_deg": np.zeros(3)}, "bad_params"),
    ("Step", {"offsets_deg": [[1.0, 2.0], [3.0], 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]}, "bad_params"),  # ragged
    ("Step", {"offsets_deg": [{"a": 1}] * 8}, "bad_params"),
    ("Step", {"offsets_deg": np.array([np.nan] * 8)}, "bad_params"),
    ("Step", {"cycles": 0}, "bad_params"),
    ("Step", {"cycles": "ten"}, "bad_params"),
    ("Step", {"speed": 1}, "bad_params"),
    ("Step", {"walk_params": {"no_such_param": 1.0}}, "bad_params"),
    ("Step", {"walk_params": {"phase_length": 0.0}}, "bad_params"),
    ("Step", {"walk_params": [0.1, 0.2]}, "bad_params"),
    ("Reset", {"walk_params": {"no_such_param": 1.0}}, "bad_params"),
    ("Reset", {"walk_params": {"phase_length": -1.0}}, "bad_params"),
    ("Reset", {"beam": [0, "x", 0]}, "bad_params"),
    ("Reset", {"action_joints": ["rlj9"]}, "bad_params"),
    ("Reset", {"action_joints": ["rlj3", "rle3"]}, "bad_params"),
    ("Reset", {"base": "crawl"}, "bad_params"),
    ("Connect", {"robot_type": 7}, "bad_params"),
    ("Connect", {"team": "two words"}, "bad_params"),
    ("Connect", {"team": "T" * 33}, "bad_params"),
    ("Dance", {}, "bad_method"),
])
def test_bad_params_get_errors_and_the_worker_keeps_serving(worker: tuple[LocalStack, ControlClient], method: str,
                                                            params: dict, kind: str) -> None:
    _, client = worker
    if client.call("Ping") == {"connected": False}:
        client.call("Connect")
    with pytest.raises(RemoteError) as info:
        client.call(method, params)
    assert info.value.kind == kind
    assert client.call("GetState")["cycle"] >= 0  # still connected and serving


def test_trainer_reset_is_exact_whatever_happened_before(worker: tuple[LocalStack, ControlClient]) -> None:
    _, client = worker
    client.call("Connect")
    keys = ("joint_deg", "torso_pos_m", "torso_quat_xyzw", "gyro_dps", "acc_mps2", "frp_force_n", "com_m")

    def episode(noise: float) -> list[dict]:
        first = client.call("Reset", {"reset_mode": "trainer", "command": [1.0, 0.0, 0.0], "settle_cycles": 20})
        states = [first] + [client.call("Step", {"cycles": 1}) for _ in range(10)]
        rng = np.random.default_rng(1)
        for _ in range(20):  # a different history before the next reset
            client.call("Step", {"cycles": 2, "offsets_deg": noise * rng.standard_normal(8)})
        return states

    a, b = episode(0.0), episode(15.0)
    c = episode(0.0)
    for sa, sb, sc in zip(a, b, c):
        for key in keys:
            np.testing.assert_array_equal(sa[key], sb[key], err_msg=key)
            np.testing.assert_array_equal(sa[key], sc[key], err_msg=key)


def test_step_walk_params_take_over_at_the_next_walk_step(worker: tuple[LocalStack, ControlClient]) -> None:
    _, client = worker
    client.call("Connect")
    change = {"max_step_size_x": 40.0, "phase_length": 0.1}

    def episode(change_at: int | None = None, refused_first: bool = False) -> list[dict]:
        """30 one-cycle Steps walking; the one at ``change_at`` carries ``change``."""
        client.call("Reset", {"reset_mode": "trainer", "command": [1.0, 0.0, 0.0], "settle_cycles": 20})
        if refused_first:  # a refused Step changes nothing, not even its valid parts
            with pytest.raises(RemoteError) as info:
                client.call("Step", {"offsets_deg": np.full(8, 5.0), "walk_params": {"phase_length": -1.0}})
            assert info.value.kind == "bad_params"
        return [client.call("Step", {"cycles": 1, "walk_params": change} if k == change_at else {"cycles": 1})
                for k in range(30)]

    def half(state: dict) -> int:
        return int(2 * state["phase"])  # 0: left swing, 1: right swing

    same = episode()
    # Change in the second cycle of a walk step: that step still ends with the old set.
    start = next(k for k in range(15, 30) if half(same[k]) != half(same[k - 1]))
    changed = episode(change_at=start + 1)
    switch = next(k for k in range(start + 1, 30) if half(same[k]) != half(same[k - 1]))
    for k in range(switch):
        np.testing.assert_array_equal(changed[k]["targets_deg"], same[k]["targets_deg"], err_msg=f"cycle {k}")
        assert changed[k]["phase"] == same[k]["phase"]
    assert not np.array_equal(changed[switch + 1]["targets_deg"], same[switch + 1]["targets_deg"])
    # the new set's slower phase clock: fewer step switches in the same time
    switches = [sum(half(a) != half(b) for a, b in zip(ep[switch:], ep[switch + 1:])) for ep in (same, changed)]
    assert switches[1] < switches[0]
    for a, b in zip(episode(refused_first=True), same):
        np.testing.assert_array_equal(a["targets_deg"], b["targets_deg"])
        np.testing.assert_array_equal(a["joint_deg"], b["joint_deg"])


def test_a_failed_connect_keeps_the_settings_that_worked(worker: tuple[LocalStack, ControlClient]) -> None:
    _, client = worker
    client.call("Connect")
    with pytest.raises(RemoteError) as info:
        client.call("Connect", {"port": free_port()})  # nothing listens there
    assert info.value.kind == "sim_error"
    info_again = client.call("Connect")  # not the failed port: the server that worked before
    assert info_again["unum"] >= 1 and client.call("Ping") == {"connected": True}


@pytest.mark.parametrize("socket_type", [zmq.REQ, zmq.DEALER])
def test_a_multipart_request_gets_an_error_and_the_worker_keeps_serving(worker: tuple[LocalStack, ControlClient],
                                                                        socket_type: int) -> None:
    stack, client = worker
    body = encode(make_request(1, "Ping"))
    with zmq.Context.instance().socket(socket_type) as sock:
        sock.setsockopt(zmq.LINGER, 0)
        sock.setsockopt(zmq.RCVTIMEO, 10_000)
        sock.connect(stack.endpoints[0].address)
        # A DEALER adds REP's empty delimiter itself; the request then has two body frames either way.
        sock.send_multipart([body, body] if socket_type == zmq.REQ else [b"", body, body])
        frames = sock.recv_multipart()
    reply = decode(frames[-1])
    assert reply["ok"] is False and reply["error"]["kind"] == "bad_request"
    assert "one message frame, got 2" in reply["error"]["message"]
    assert stack.workers[0].alive() and "connected" in client.call("Ping")


def test_close_with_exit_ends_the_worker(worker: tuple[LocalStack, ControlClient]) -> None:
    stack, client = worker
    assert client.call("Close", {"exit": True}) == {"was_connected": True}
    proc = stack.workers[0].proc
    assert proc.wait(timeout=10) == 0
