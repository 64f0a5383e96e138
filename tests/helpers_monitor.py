"""A minimal raw monitor client model for tests: parses SimSpark monitor messages.

Independent of server/scene_encoder.py on purpose: it reads the wire text the way a
monitor such as RoboViz does (full ``RSG`` state builds a node tree, ``RDS``
partial updates are matched to it by position).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from simwire import parse_sexp


@dataclass
class Node:
    kind: str  # "TRF", "StaticMesh", "SMN", "Light"
    #: Local (4, 4) matrix of a TRF node.
    matrix: np.ndarray | None = None
    #: Option lists of a leaf, e.g. {"load": ["models/naobody0.obj"], "sSc": [...]}.
    options: dict[str, list] = field(default_factory=dict)
    children: list[Node] = field(default_factory=list)
    parent: Node | None = None

    def world_matrix(self) -> np.ndarray:
        m = np.eye(4)
        node: Node | None = self
        chain = []
        while node is not None:
            if node.matrix is not None:
                chain.append(node.matrix)
            node = node.parent
        for local in reversed(chain):
            m = m @ local
        return m


def _slt(values: list) -> np.ndarray:
    assert len(values) == 16, values
    return np.array([float(v) for v in values]).reshape(4, 4, order="F")


def _build(expr: list, parent: Node | None) -> Node:
    assert expr[0] == "nd", expr[:2]
    kind = expr[1]
    node = Node(kind, parent=parent)
    for item in expr[2:]:
        if isinstance(item, list) and item and item[0] == "nd":
            node.children.append(_build(item, node))
        elif isinstance(item, list) and item and item[0] == "SLT":
            node.matrix = _slt(item[1:])
        elif isinstance(item, list):
            node.options[item[0]] = item[1:]
    return node


def _update(node: Node, expr: list) -> None:
    assert expr[0] == "nd"
    children = [e for e in expr[1:] if isinstance(e, list) and e and e[0] == "nd"]
    for item in expr[1:]:
        if isinstance(item, list) and item and item[0] == "SLT":
            assert node.kind == "TRF"
            node.matrix = _slt(item[1:])
        elif isinstance(item, list) and item and item[0] == "setVisible":
            node.options["setVisible"] = item[1:]
    assert len(children) == len(node.children), "partial update does not match the scene structure"
    for child, sub in zip(node.children, children):
        _update(child, sub)


class MonitorModel:
    """The scene and header values a monitor has been told so far."""

    def __init__(self) -> None:
        self.roots: list[Node] = []
        self.header: dict[str, list] = {}
        self.full_states = 0
        self.partial_updates = 0

    def feed(self, text: str) -> None:
        exprs = parse_sexp(text)
        assert len(exprs) == 3, f"expected (header)(RSG|RDS 0 1)(nodes), got {len(exprs)} expressions"
        header, kind, nodes = exprs
        for pred in header:
            self.header[pred[0]] = pred[1:]
        if kind == ["RSG", "0", "1"]:
            self.roots = [_build(e, None) for e in nodes]
            self.full_states += 1
        elif kind == ["RDS", "0", "1"]:
            assert self.roots, "partial update before any full state"
            assert len(nodes) == len(self.roots), "partial update has a different number of top nodes"
            for root, e in zip(self.roots, nodes):
                _update(root, e)
            self.partial_updates += 1
        else:
            raise AssertionError(f"unexpected scene kind {kind}")

    def meshes(self, load_suffix: str) -> list[Node]:
        """Every StaticMesh/SMN node whose ``load`` name ends with ``load_suffix``."""
        out: list[Node] = []

        def walk(n: Node) -> None:
            load = n.options.get("load")
            if load and str(load[0]).endswith(load_suffix):
                out.append(n)
            for c in n.children:
                walk(c)

        for r in self.roots:
            walk(r)
        return out

    def body_position(self, mesh_suffix: str, index: int = 0) -> np.ndarray:
        """World position of the body transform that carries the ``index``-th mesh ``mesh_suffix``."""
        mesh = self.meshes(mesh_suffix)[index]
        assert mesh.parent is not None
        # A fixed mesh-rotation transform (no translation) may sit between body and mesh: same position.
        return mesh.parent.world_matrix()[:3, 3]


class MonitorClient:
    """A raw-socket monitor/trainer: reads frames into a :class:`MonitorModel`, sends trainer commands."""

    def __init__(self, host: str, port: int, timeout_s: float = 10.0, recv_buffer_bytes: int | None = None) -> None:
        import socket

        if recv_buffer_bytes is None:
            self.sock = socket.create_connection((host, port), timeout=timeout_s)
        else:  # a small kernel buffer makes a non-reading monitor back up quickly
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, recv_buffer_bytes)
            self.sock.settimeout(timeout_s)
            self.sock.connect((host, port))
        self.model = MonitorModel()
        self.messages: list[str] = []

    def send(self, text: str) -> None:
        from simwire import encode_frame

        self.sock.sendall(encode_frame(text))

    def command(self, text: str, timeout_s: float = 10.0) -> None:
        """Send trainer commands and wait until the server has carried them out.

        ``(reqfullstate)`` is appended: the server answers it at once, after the commands
        before it in the same frame, so the full state it sends back is the barrier.
        """
        fulls = self.model.full_states
        self.send(text + "(reqfullstate)")
        while self.model.full_states == fulls:
            self.read_one(timeout_s)

    def read_one(self, timeout_s: float = 10.0) -> str:
        """Block for the next monitor message and apply it to the model."""
        from simwire import read_frame

        self.sock.settimeout(timeout_s)
        text = read_frame(self.sock).decode("ascii")
        self.messages.append(text)
        self.model.feed(text)
        return text

    def drain(self, wait_s: float = 0.2, max_s: float = 5.0) -> int:
        """Read every message that arrives within ``wait_s`` of the previous one, for at most ``max_s``.

        Returns how many were read (a real-time server never falls silent: ``max_s`` ends it).
        """
        import time

        n = 0
        deadline = time.monotonic() + max_s
        while time.monotonic() < deadline:
            try:
                self.read_one(wait_s)
            except TimeoutError:
                return n
            n += 1
        return n

    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:
            pass

    def __enter__(self) -> MonitorClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def parse_see(text: str) -> dict | None:
    """The ``See`` of a perception as ``{"objects": {name: (d, h, v)}, "players": [...], "lines": [...], ...}``."""
    for expr in parse_sexp(text):
        if expr[0] != "See":
            continue
        out: dict = {"objects": {}, "players": [], "lines": []}
        for item in expr[1:]:
            name = item[0]
            if name == "P":
                player: dict = {"parts": {}}
                for sub in item[1:]:
                    if sub[0] == "team":
                        player["team"] = sub[1]
                    elif sub[0] == "id":
                        player["id"] = int(sub[1])
                    else:
                        player["parts"][sub[0]] = tuple(float(v) for v in sub[1][1:])
                out["players"].append(player)
            elif name == "L":
                out["lines"].append((tuple(float(v) for v in item[1][1:]), tuple(float(v) for v in item[2][1:])))
            elif name in ("mypos", "ballpos"):
                out[name] = tuple(float(v) for v in item[1:])
            elif name == "myorien":
                out[name] = float(item[1])
            else:
                out["objects"][name] = tuple(float(v) for v in item[1][1:])
        return out
    return None
