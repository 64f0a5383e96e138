"""NaoAgent's protocol behaviour against a scripted in-test server (no physics, no walk engine).

The scripted server answers each agent message with one perception, as a
SimSpark server does in sync mode, integrates the joint velocities it is sent
(rad/s over 20 ms), and records every message, so the handshake order and the
per-cycle reply can be checked exactly. Tests against the real gaitforge
server are in test_agent_server.py.
"""

from __future__ import annotations

import math
import socket
import threading

import pytest

from agent_client.agent import AgentConfig, NaoAgent, default_beam
from agent_client.connection import ServerDisconnected
from nao.model import nao_model
from simwire import encode_frame, parse_sexp, read_frame

pytestmark = pytest.mark.fast


class ScriptedServer:
    """Accepts one agent; replies to every message with one perception until ``cycles`` are done."""

    def __init__(self, cycles: int, init_ok: bool = True, garbage_every: int = 0,
                 acc_text=lambda k: "0.00 0.00 9.81") -> None:
        self.listener = socket.create_server(("127.0.0.1", 0))
        self.port = self.listener.getsockname()[1]
        self.cycles = cycles
        self.init_ok = init_ok
        self.garbage_every = garbage_every
        self.acc_text = acc_text
        self.received: list[list] = []
        self.joint_deg = dict.fromkeys(nao_model(0).joint_names, 0.0)
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _perception(self, k: int, gs_extra: str) -> str:
        hj = "".join(f"(HJ (n {n}) (ax {a:.2f}))" for n, a in self.joint_deg.items())
        text = (
            f"(time (now {k * 0.02:.2f}))(GS {gs_extra}(sl 0) (sr 0) (t 0.00) (pm BeforeKickOff))"
            f"(GYR (n torso) (rt 0.00 0.00 0.00))(ACC (n torso) (a {self.acc_text(k)})){hj}"
            "(FRP (n lf) (c 0.00 -0.01 -0.01) (f 0.00 0.00 22.60))"
        )
        if self.garbage_every and k % self.garbage_every == 0:
            text += "(HJ (n hj1) (ax zz))(Weird 1 2)(ACC (n torso) (a 1 2"  # odd but survivable
        return text

    def _serve(self) -> None:
        try:
            conn, _ = self.listener.accept()
            with conn:
                init_at = None
                for k in range(self.cycles):
                    exprs = parse_sexp(read_frame(conn).decode("ascii"))
                    self.received.append(exprs)
                    for e in exprs:
                        if e[0] == "init":
                            init_at = k
                        elif e[0] in ("he1", "he2") or e[0][1:3] in ("ae", "le"):
                            j = nao_model(0).joint(e[0]).perceptor
                            self.joint_deg[j] += math.degrees(float(e[1]) * 0.02)
                    gs = "(unum 4) (team left) " if self.init_ok and init_at is not None and k == init_at + 2 else ""
                    conn.sendall(encode_frame(self._perception(k, gs)))
        except ConnectionError:
            pass  # the agent hung up: a normal end of the script
        except BaseException as exc:
            self.error = exc
        finally:
            self.listener.close()


class ConstantTargetEngine:
    """Stand-in walk engine: every joint's target is ``target_deg``."""

    def __init__(self, target_deg: float) -> None:
        self.target_deg = target_deg
        self.resets = 0
        self.sensors = []

    def reset(self) -> None:
        self.resets += 1

    def step(self, command, sensors):
        self.sensors.append(sensors)
        return dict.fromkeys(nao_model(0).joint_names, self.target_deg)


def p_servo(targets_deg, measured_deg, robot_type=0):
    """P control on the angle error, rad/s, clamped to 2 rad/s."""
    model = nao_model(robot_type)
    return {
        j.effector: max(-2.0, min(2.0, 0.5 * math.radians(targets_deg[j.perceptor] - measured_deg[j.perceptor]) / 0.02))
        for j in model.joints
    }


def make_agent(port: int, engine: ConstantTargetEngine, **config) -> NaoAgent:
    cfg = AgentConfig(port=port, unum=4, team="Testers", recv_timeout_s=5.0, **config)
    return NaoAgent(
        cfg,
        engine=engine,
        servo=p_servo,
        make_command=lambda vx, vy, turn: (vx, vy, turn),
        make_sensors=lambda **kw: kw,
    )


def test_handshake_order_and_per_cycle_reply():
    server = ScriptedServer(cycles=20)
    engine = ConstantTargetEngine(10.0)
    agent = make_agent(server.port, engine)
    agent.connect()
    try:
        agent.handshake()
        agent.run(max_cycles=15)
    finally:
        agent.close()
    server.thread.join(5)
    assert server.error is None
    msgs = server.received
    assert msgs[0] == [["scene", "rsg/agent/nao/nao_hetero.rsg", "0"], ["syn"]]
    assert msgs[1] == [["init", ["unum", "4"], ["teamname", "Testers"]], ["syn"]]
    beam_index = next(i for i, m in enumerate(msgs) if m[0][0] == "beam")
    assert beam_index == 4  # GS unum/team comes in the 3rd perception after init (the reply to message 3)
    assert msgs[beam_index][0] == ["beam", "-3.0000", "3.0000", "0.0000"] and default_beam(4) == (-3.0, 3.0, 0.0)
    assert all(m[0] == ["syn"] for m in msgs[2:beam_index])
    assert (agent.unum, agent.side) == (4, "left")
    for m in msgs[beam_index:]:
        assert m[-1] == ["syn"]
        assert [e[0] for e in m if e[0] not in ("beam", "syn")] == list(nao_model(0).effector_names)
    # joints moved toward the engine's 10 deg target, and the engine saw the measured angles
    assert all(abs(a - 10.0) < 1.0 for a in server.joint_deg.values())
    assert engine.sensors[-1]["joint_deg"]["rlj3"] == pytest.approx(server.joint_deg["rlj3"], abs=2.0)
    assert engine.sensors[-1]["left_force_n"] == pytest.approx(22.6)
    assert engine.resets == 1
    assert agent.stats.cycles == 15


def test_explicit_beam_and_nao_rsg():
    server = ScriptedServer(cycles=6)
    agent = make_agent(server.port, ConstantTargetEngine(0.0), beam=(-7.0, -2.5, 45.0), use_nao_rsg=True)
    agent.connect()
    try:
        agent.handshake()
    finally:
        agent.close()
    server.thread.join(5)
    assert server.received[0][0] == ["scene", "rsg/agent/nao/nao.rsg"]
    assert server.received[4][0] == ["beam", "-7.0000", "-2.5000", "45.0000"]


def test_odd_perceptions_are_survived_and_counted():
    server = ScriptedServer(cycles=30, garbage_every=3)
    agent = make_agent(server.port, ConstantTargetEngine(5.0))
    agent.connect()
    try:
        agent.handshake()
        agent.run(max_cycles=20)
    finally:
        agent.close()
    server.thread.join(5)
    assert server.error is None
    assert agent.stats.cycles == 20
    assert agent.stats.bad_perceptions >= 6
    # the unparsable hj1 value never reached the engine as NaN
    assert all(math.isfinite(s["joint_deg"]["hj1"]) for s in agent.engine.sensors)


def test_refused_init_is_a_handshake_error():
    from agent_client.agent import HandshakeError

    server = ScriptedServer(cycles=40, init_ok=False)
    agent = make_agent(server.port, ConstantTargetEngine(0.0), init_timeout_cycles=10)
    agent.connect()
    try:
        with pytest.raises(HandshakeError, match="did not confirm"):
            agent.handshake()
    finally:
        agent.close()


def test_server_disconnect_raises_server_disconnected():
    server = ScriptedServer(cycles=8)
    agent = make_agent(server.port, ConstantTargetEngine(0.0))
    agent.connect()
    try:
        agent.handshake()
        with pytest.raises(ServerDisconnected, match="closed"):
            agent.run()
    finally:
        agent.close()
    assert agent.stats.cycles >= 3


def test_tilt_is_level_after_beam_and_ignores_acc_spikes():
    lean_rad = math.radians(20.0)
    lean = f"0.00 {-9.81 * math.sin(lean_rad):.2f} {9.81 * math.cos(lean_rad):.2f}"
    # every other reading is an impact spike of 3 g, which must not count as tilt
    server = ScriptedServer(cycles=120, acc_text=lambda k: "0.00 0.00 29.43" if k % 2 else lean)
    engine = ConstantTargetEngine(0.0)
    agent = make_agent(server.port, engine)
    agent.connect()
    try:
        agent.handshake()
        agent.run(max_cycles=100)
    finally:
        agent.close()
    pitches = [s["torso_pitch_rad"] for s in engine.sensors]
    from agent_client.agent import BEAM_LANDING_CYCLES

    # the first action is the one sent with the beam; then BEAM_LANDING_CYCLES - 1 more level ones
    assert pitches[:BEAM_LANDING_CYCLES] == [0.0] * BEAM_LANDING_CYCLES
    assert pitches[BEAM_LANDING_CYCLES] != 0.0
    assert pitches[-1] == pytest.approx(lean_rad, abs=0.01)
    assert all(abs(p) < lean_rad + 0.01 for p in pitches)  # the 3 g spikes never pushed it past the lean
