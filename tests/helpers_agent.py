"""A tiny raw-socket SimSpark agent for tests: send predicates, read perceptions, parse them.

Uses the shared codec (simwire) and nothing else of gaitforge, so tests see the wire as any
other client would.
"""

from __future__ import annotations

import re
import socket
import time
from dataclasses import dataclass, field

from simwire import encode_frame, parse_sexp, read_frame

DEFAULT_TIMEOUT_S = 10.0


@dataclass
class Perception:
    """The parts of one perception that tests look at (numbers as floats, text kept)."""

    text: str
    time_s: float
    gs: dict[str, str]
    gyro_dps: tuple[float, ...] | None = None
    acc_mps2: tuple[float, ...] | None = None
    joint_deg: dict[str, float] = field(default_factory=dict)
    #: name -> (c (3,), f (3,))
    frp: dict[str, tuple[tuple[float, ...], tuple[float, ...]]] = field(default_factory=dict)
    #: The gaitforge GT extension, key -> numbers (only with --ground-truth).
    ground_truth: dict[str, tuple[float, ...]] | None = None
    #: Top-level predicate names in order.
    names: list[str] = field(default_factory=list)


def parse_perception(text: str) -> Perception:
    """Parse a perception text (raises simwire.SExpError if it is not well formed)."""
    exprs = parse_sexp(text)
    p = Perception(text=text, time_s=float("nan"), gs={})
    for e in exprs:
        name = e[0]
        p.names.append(name)
        if name == "time":
            p.time_s = float(e[1][1])
        elif name == "GS":
            p.gs = {sub[0]: sub[1] for sub in e[1:]}
        elif name == "GYR":
            p.gyro_dps = tuple(float(x) for x in e[2][1:])
        elif name == "ACC":
            p.acc_mps2 = tuple(float(x) for x in e[2][1:])
        elif name == "HJ":
            p.joint_deg[e[1][1]] = float(e[2][1])
        elif name == "FRP":
            p.frp[e[1][1]] = (tuple(float(x) for x in e[2][1:]), tuple(float(x) for x in e[3][1:]))
        elif name == "GT":
            p.ground_truth = {sub[0]: tuple(float(x) for x in sub[1:]) for sub in e[1:]}
    return p


class RawAgent:
    """A blocking TCP client speaking the SimSpark agent protocol."""

    def __init__(self, port: int, host: str = "127.0.0.1", timeout_s: float = DEFAULT_TIMEOUT_S) -> None:
        self.sock = socket.create_connection((host, port), timeout=timeout_s)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock.settimeout(timeout_s)

    def send(self, text: str) -> None:
        """Send ``text`` as one frame."""
        self.sock.sendall(encode_frame(text.encode("ascii")))

    def send_raw(self, data: bytes) -> None:
        self.sock.sendall(data)

    def recv_text(self, timeout_s: float | None = None) -> str:
        """Block for one frame and return its text (socket.timeout / ConnectionError otherwise)."""
        if timeout_s is not None:
            self.sock.settimeout(timeout_s)
        return read_frame(self.sock).decode("ascii")

    def recv(self, timeout_s: float | None = None) -> Perception:
        return parse_perception(self.recv_text(timeout_s))

    def exchange(self, text: str = "(syn)") -> Perception:
        """Send one message and read the one perception that answers it."""
        self.send(text)
        return self.recv()

    def nothing_arrives(self, wait_s: float = 0.3) -> bool:
        """True if no byte arrives within ``wait_s`` (the connection stays usable)."""
        self.sock.settimeout(wait_s)
        try:
            self.sock.recv(1, socket.MSG_PEEK)
        except TimeoutError:
            return True
        finally:
            self.sock.settimeout(DEFAULT_TIMEOUT_S)
        return False  # bytes or EOF arrived

    def handshake(self, robot_type: int | None = 0, team: str = "Test", unum: int = 0, syn: bool = True,
                  beam: tuple[float, float, float] | None = None) -> Perception:
        """scene + init (+ beam), as FCP-style agents do, one perception per message.

        Returns the first perception that carries ``(unum N)``.
        """
        scene = "(scene rsg/agent/nao/nao.rsg)" if robot_type is None else \
            f"(scene rsg/agent/nao/nao_hetero.rsg {robot_type})"
        tail = "(syn)" if syn else ""
        self.exchange(scene + tail)
        p = self.exchange(f"(init (unum {unum})(teamname {team}))" + tail)
        for _ in range(5):
            if "unum" in p.gs:
                break
            p = self.exchange(tail or "(syn)")
        if "unum" not in p.gs:
            raise AssertionError(f"no (unum ...) in GS after init: {p.text[:200]}")
        if beam is not None:
            p = self.exchange("(beam {:g} {:g} {:g})".format(*beam) + tail)
        return p

    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:
            pass

    def __enter__(self) -> RawAgent:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


#: Regexes for SimSpark's exact perceptor text (2-decimal fixed point, single spaces).
NUM = r"-?(?:\d+\.\d\d|nan)"
TIME_RE = re.compile(rf"^\(time \(now {NUM}\)\)")
GS_RE = re.compile(rf"\(GS (?:\(unum \d+\) \(team (?:left|right)\) )?\(sl \d+\) \(sr \d+\) \(t {NUM}\) \(pm \w+\)\)")
GYR_RE = re.compile(rf"\(GYR \(n torso\) \(rt {NUM} {NUM} {NUM}\)\)")
ACC_RE = re.compile(rf"\(ACC \(n torso\) \(a {NUM} {NUM} {NUM}\)\)")
HJ_RE = re.compile(rf"\(HJ \(n [a-z]+\d\) \(ax {NUM}\)\)")
FRP_RE = re.compile(rf"\(FRP \(n [lr]f1?\) \(c {NUM} {NUM} {NUM}\) \(f {NUM} {NUM} {NUM}\)\)")


def drive_until_answered(driver: RawAgent, other: RawAgent, text: str | bytes, max_cycles: int = 50,
                         wait_s: float = 0.2) -> tuple[Perception, Perception]:
    """Sync mode: ``other`` sends ``text`` while the synced ``driver`` keeps cycles going.

    Returns (driver's, other's) perception of the cycle in which ``other`` was answered.
    Use it when ``other`` must not (or cannot yet) be waited for, e.g. before its robot exists.
    ``bytes`` are sent as the frame payload unchanged.
    """
    if isinstance(text, bytes):
        other.send_raw(encode_frame(text))
    else:
        other.send(text)
    for _ in range(max_cycles):
        p_driver = driver.exchange("(syn)")
        try:
            return p_driver, other.recv(wait_s)
        except TimeoutError:
            continue
        finally:
            other.sock.settimeout(DEFAULT_TIMEOUT_S)
    raise AssertionError(f"no answer to {text!r} within {max_cycles} cycles")


def assert_disconnected(agent: RawAgent, timeout_s: float = 5.0) -> None:
    """Read (and discard) until the server closes the connection (socket.timeout if it does not)."""
    agent.sock.settimeout(timeout_s)
    while True:
        try:
            data = agent.sock.recv(1 << 16)
        except ConnectionResetError:
            return
        if not data:
            return


def wait_until(predicate, timeout_s: float = 5.0, interval_s: float = 0.02) -> bool:
    """Poll ``predicate()`` until true or the timeout passes; return its last value."""
    deadline = time.monotonic() + timeout_s
    while True:
        if predicate():
            return True
        if time.monotonic() > deadline:
            return False
        time.sleep(interval_s)
