"""FC Portugal's client patterns, written with raw sockets, against gaitforge in the rcssserver3d profile.

FC Portugal's ``communication/Server_Comm.py`` (FCPCodebase) is what ``Run_Full_Team.py`` and
FCP's gyms run; :class:`FcpComm` repeats its socket code line by line (no FCP code is needed):

- joining: ``(scene ...)``, then a non-blocking receive loop in which every agent already in
  the process sends ``(syn)`` and receives, until the new agent's reply came; ``(init ...)``, the
  same loop; then 3 rounds of "the new agent and everyone else send ``(syn)``, everyone else
  receives, the new agent receives", after which it must know its team side;
- ``receive()`` reads one message and then every further one already waiting (FCP logs each
  extra one as a lost packet);
- ``send()`` sends its actions and ``(syn)`` only if no message is waiting; if one is, it logs
  "Received a new packet while thinking!" and sends nothing that cycle.

rcssserver3d in sync mode waits for every agent's ``(syn)`` for ever and sends one message per
``(syn)``; the tests check gaitforge does the same with these clients. Each socket has a timeout
(FCP's has none), so a deadlock fails the test with a message instead of hanging it.
"""

from __future__ import annotations

import re
import select
import socket
import time

import pytest

#: FCP's robot type per uniform number (agent/Agent.py).
FCP_TYPES = (0, 1, 1, 1, 2, 3, 3, 3, 4, 4, 4)
#: A client waiting longer than this for a message counts as deadlocked, s.
DEADLOCK_S = 15.0
TIME_RE = re.compile(rb"\(time \(now ([-0-9.]+)\)\)")
SIDE_RE = re.compile(rb"\(team (left|right)\)")
CYCLE_S = 0.02


class FcpComm:
    """FCP's Server_Comm: the same reads, writes and order, recording what arrives.

    ``times`` holds the ``(time (now T))`` of every message received; ``receive_counts`` the
    number of messages each ``receive()`` call took in; ``skipped_sends`` how often ``send()``
    found a message waiting and sent nothing.
    """

    def __init__(self, port: int, unum: int, robot_type: int, team: str, others: list[FcpComm],
                 join: bool = True) -> None:
        self.unum = unum
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=DEADLOCK_S)
        self.times: list[float] = []
        self.receive_counts: list[int] = []
        self.skipped_sends = 0
        self.side: str | None = None
        if not join:
            return
        self.send_immediate(b"(scene rsg/agent/nao/nao_hetero.rsg %d)" % robot_type)
        self._receive_async(others)
        self.send_immediate(b"(init (unum %d) (teamname %s))" % (unum, team.encode()))
        self._receive_async(others)
        for _ in range(3):  # FCP: "Repeat to guarantee that team side information is received"
            self.send_immediate(b"(syn)")
            for p in others:
                p.send_immediate(b"(syn)")
            for p in others:
                p.receive()
            self.receive()
        assert self.side is not None, f"agent {unum}: no team side after joining (FCP exits here)"

    def _receive_async(self, others: list[FcpComm]) -> None:
        if not others:
            self.receive()
            return
        self.sock.setblocking(False)
        deadline = time.monotonic() + DEADLOCK_S
        while True:
            try:
                self.receive()
                break
            except BlockingIOError:
                pass
            for p in others:
                p.send_immediate(b"(syn)")
            for p in others:
                p.receive()
            assert time.monotonic() < deadline, f"agent {self.unum} not answered while joining: deadlock"
        self.sock.settimeout(DEADLOCK_S)

    def _read_one(self) -> bytes:
        head = self.sock.recv(4)  # non-blocking while joining: BlockingIOError when nothing is there
        if len(head) != 4:
            raise ConnectionResetError(f"agent {self.unum}: socket closed by the server")
        size = int.from_bytes(head, "big")
        self.sock.settimeout(DEADLOCK_S)  # FCP: MSG_WAITALL for the body
        body = self.sock.recv(size, socket.MSG_WAITALL)
        if len(body) != size:
            raise ConnectionResetError(f"agent {self.unum}: socket closed by the server")
        return body

    def receive(self) -> None:
        """One message, then all that are already waiting (FCP's receive)."""
        n = 0
        while True:
            try:
                msg = self._read_one()
            except TimeoutError:
                raise AssertionError(f"agent {self.unum}: no message for {DEADLOCK_S} s: deadlock") from None
            n += 1
            m = TIME_RE.search(msg)
            assert m, f"agent {self.unum}: message without (time ...): {msg[:120]!r}"
            self.times.append(float(m.group(1)))
            side = SIDE_RE.search(msg)
            if side:
                self.side = side.group(1).decode()
            if not self.waiting():
                break
        self.receive_counts.append(n)

    def waiting(self) -> bool:
        return bool(select.select([self.sock], [], [], 0.0)[0])

    def send_immediate(self, msg: bytes) -> None:
        self.sock.sendall(len(msg).to_bytes(4, "big") + msg)

    def send(self, actions: bytes = b"") -> None:
        """FCP's send: actions + (syn), unless a message arrived while thinking."""
        if not self.waiting():
            self.send_immediate(actions + b"(syn)")
        else:
            self.skipped_sends += 1

    def close(self) -> None:
        self.sock.close()


#: A cycle's joint commands: head and arm hinges (every robot type has them) at 0 rad/s.
STILL = b"".join(b"(%s 0.0)" % j for j in (b"he1", b"he2", b"lae1", b"rae1", b"lae2", b"rae2"))


def _main_loop_cycles(agents: list[FcpComm], cycles: int) -> None:
    """Run_Full_Team's loop: every agent thinks and sends, then every agent receives."""
    for _ in range(cycles):
        for a in agents:
            a.send(STILL)
        for a in agents:
            a.receive()


def _assert_one_message_per_cycle(agents: list[FcpComm], cycles: int) -> None:
    for a in agents:
        assert a.skipped_sends == 0, f"agent {a.unum}: a message arrived while thinking {a.skipped_sends} times"
        assert a.receive_counts[-cycles:] == [1] * cycles, \
            f"agent {a.unum}: messages per cycle {a.receive_counts[-cycles:]} (FCP: lost packets)"
        steps = [round((t1 - t0) / CYCLE_S, 6) for t0, t1 in zip(a.times[-cycles - 1:], a.times[-cycles:])]
        assert steps == [1.0] * cycles, f"agent {a.unum}: clock steps (cycles) {steps}"
    last = {a.times[-1] for a in agents}
    assert len(last) == 1, f"agents disagree on the time: {sorted(last)}"


@pytest.fixture
def rcss_server(server_factory):
    """gaitforge in the rcssserver3d profile (sync, no real time, no sync timeout), no beam noise."""
    return server_factory("--profile", "rcssserver3d", "--no-beam-noise")


def test_full_team_joins_one_by_one_in_one_process(rcss_server):
    """Run_Full_Team.py: 11 agents joined in one process exactly like Server_Comm, then its main loop."""
    agents: list[FcpComm] = []
    try:
        for unum in range(1, 12):
            agents.append(FcpComm(rcss_server.agent_port, unum, FCP_TYPES[unum - 1], "FCPortugal", list(agents)))
        assert {a.side for a in agents} == {"left"}
        cycles = 30
        _main_loop_cycles(agents, cycles)
        _assert_one_message_per_cycle(agents, cycles)
        assert agents[0].times[-1] > agents[0].times[0]
    finally:
        for a in agents:
            a.close()
    assert "disconnected: no (syn)" not in rcss_server.log_text()


def test_skipped_syn_after_a_message_arrived_while_thinking(rcss_server):
    """Server_Comm.send sends nothing when a message arrived while it thought; then it catches up.

    B sends ``(scene)`` and ``(init)`` back to back before its first ``(syn)``: each is answered
    by one message (before its first (syn) an agent is answered message by message), the second
    one arriving while B thinks about the first. B skips that send, receives the second message
    next time (exactly that one: nothing unasked), then syncs like FCP, and from then on both get
    one message per cycle.
    """
    a = FcpComm(rcss_server.agent_port, 1, 0, "FCPortugal", [])
    b = FcpComm(rcss_server.agent_port, 2, 1, "FCPortugal", [], join=False)
    try:
        b.send_immediate(b"(scene rsg/agent/nao/nao_hetero.rsg 1)")
        b.send_immediate(b"(init (unum 2) (teamname FCPortugal))")
        got = 0
        for _ in range(50):  # A's cycles until B's first reply; B's socket is only peeked at
            a.send_immediate(b"(syn)")
            a.receive()
            if select.select([b.sock], [], [], 0.2)[0]:
                got = 1
                break
        assert got, "B's (scene) was never answered"
        b.receive_counts.clear()
        b.receive()  # the first reply only: the second is sent one cycle later
        assert b.receive_counts == [1]
        a.send_immediate(b"(syn)")
        a.receive()  # that cycle answers B's (init) while B "thinks"
        deadline = time.monotonic() + 5
        while not b.waiting() and time.monotonic() < deadline:
            time.sleep(0.01)
        b.send()
        assert b.skipped_sends == 1, "B's (init) was not answered while it thought"
        b.skipped_sends = 0
        for _ in range(3):  # B owes nothing more: A's cycles go on and B gets nothing unasked
            a.send_immediate(b"(syn)")
            a.receive()
        b.receive()
        assert b.receive_counts[-1] == 1, f"B got {b.receive_counts[-1]} messages for its 2 (unasked ones)"
        assert not b.waiting()
        assert len(b.times) == 2
        for _ in range(3):  # B syncs, as FCP's join does
            b.send_immediate(b"(syn)")
            a.send_immediate(b"(syn)")
            a.receive()
            b.receive()
        assert b.side == "left"
        cycles = 20
        _main_loop_cycles([a, b], cycles)
        _assert_one_message_per_cycle([a, b], cycles)
    finally:
        a.close()
        b.close()


def test_stalled_client_is_waited_for_and_answered(rcss_server):
    """An agent that stalls 15 s (an RL update, a debugger) is waited for, like rcssserver3d does.

    The profile has no sync timeout: the server holds the clock, sends nothing meanwhile, and
    answers the late (syn) with the next cycle.
    """
    agents: list[FcpComm] = []
    try:
        for unum in (1, 2):
            agents.append(FcpComm(rcss_server.agent_port, unum, FCP_TYPES[unum - 1], "FCPortugal", list(agents)))
        _main_loop_cycles(agents, 5)
        first, stalled = agents
        first.send(STILL)
        t_before = first.times[-1]
        time.sleep(15.0)  # the stall; the other agent waits in its receive
        assert not first.waiting(), "the clock ran on without the stalled agent"
        stalled.send(STILL)
        for a in agents:
            a.receive()
        assert first.times[-1] == pytest.approx(t_before + CYCLE_S)
        _main_loop_cycles(agents, 5)
        _assert_one_message_per_cycle(agents, 5)
    finally:
        for a in agents:
            a.close()
    assert "disconnected" not in rcss_server.log_text()
