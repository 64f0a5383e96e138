"""The scene a SimSpark monitor stream describes, kept up to date message by message.

This is gaitforge's one reader of the monitor stream (the encoder is
``server/scene_encoder.py``; the format is in protocol.md): the browser viewer, the
video renderer and the tests all read monitor messages and game logs through
:class:`SceneState`. It reads what any SimSpark-style server sends
(rcssserver3d as well as gaitforge), so it assumes no more than the format:

- A message is ``(<game predicates>)`` then ``(RSG 0 1)(<nodes>)`` (a full
  scene that replaces the tree) or ``(RDS 0 1)(<nodes>)`` (a partial update that
  walks the same tree in the same order).
- A node is ``(nd TYPE ...)`` in a full scene and ``(nd ...)`` in a partial one.
  ``TRF`` nodes carry ``(SLT m0 .. m15)``, their local 4x4 matrix column-major;
  ``StaticMesh`` and ``SMN`` nodes are the drawable leaves (``(load ..)``,
  ``(sSc ..)``, ``(resetMaterials ..)`` / ``(sMat ..)``, ``(setVisible 0|1)``,
  ``(setTransparent)``). Other node types (lights, ...) only group children.

Robots are found by what they look like: a top-level subtree holding a
``models/naobody*.obj`` mesh. Its team is its ``matLeft``/``matRight``
material and its uniform number its ``matNum<k>`` material.
"""

from __future__ import annotations

import bz2
import gzip
import math
import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from simwire.sexp import SExp, SExpError, finite_number, parse_sexp

#: Drawable node types; every other node type only groups its children.
_DRAWABLE_TYPES = {"StaticMesh": "mesh", "SMN": "smn"}
_TORSO_MESH = re.compile(r"models/naobody(\d*)\.obj$")
_UNUM_MATERIAL = re.compile(r"matNum(\d+)$")
_TEAM_MATERIALS = {"matLeft": "left", "matRight": "right"}
#: Play mode names in SimSpark's order, used when a server sends no ``play_modes`` list.
DEFAULT_PLAY_MODES = (
    "BeforeKickOff", "KickOff_Left", "KickOff_Right", "PlayOn", "KickIn_Left", "KickIn_Right",
    "corner_kick_left", "corner_kick_right", "goal_kick_left", "goal_kick_right", "offside_left",
    "offside_right", "GameOver", "Goal_Left", "Goal_Right", "free_kick_left", "free_kick_right",
    "direct_free_kick_left", "direct_free_kick_right", "pass_left", "pass_right",
)


class SceneError(ValueError):
    """A monitor message that cannot be read, or that does not fit the current scene."""


@dataclass
class GameInfo:
    """The game values the message headers carried so far (headers send changes only)."""

    time_s: float = 0.0
    play_mode_index: int | None = None
    play_modes: tuple[str, ...] = DEFAULT_PLAY_MODES
    team_left: str | None = None
    team_right: str | None = None
    half: int | None = None
    score_left: int = 0
    score_right: int = 0
    #: Numeric constants of the full-state header: FieldLength, FieldWidth, GoalWidth, BallRadius, ... (SI units).
    constants: dict[str, float] = field(default_factory=dict)

    @property
    def play_mode(self) -> str | None:
        """The play mode's name, or ``None`` before any was sent."""
        if self.play_mode_index is None:
            return None
        if 0 <= self.play_mode_index < len(self.play_modes):
            return self.play_modes[self.play_mode_index]
        return f"mode{self.play_mode_index}"


@dataclass(frozen=True)
class Drawable:
    """One visible leaf of the scene graph, posed in the world.

    ``world`` is the ``(4, 4)`` world matrix (metres, column vectors, position
    at ``[:3, 3]``) of the leaf's frame; ``scale`` is the leaf's own ``sSc``,
    not folded into ``world``. ``load`` is the mesh or primitive with its
    arguments, e.g. ``"models/naobody0.obj"`` or ``"StdCapsule 0.015 0.08"``.
    ``robot`` indexes :meth:`SceneState.robots` (``None``: not part of a robot).
    """

    kind: str  # "mesh" | "smn"
    load: str
    scale: tuple[float, float, float]
    materials: tuple[str, ...]
    world: np.ndarray
    transparent: bool
    robot: int | None


@dataclass(frozen=True)
class RobotView:
    """One robot as the scene shows it."""

    index: int
    side: str  # "left" | "right" | "none"
    unum: int | None
    robot_type: int | None
    torso_pos_m: tuple[float, float, float]
    #: Where the robot faces (its body +y), degrees counter-clockwise from the field's +x: a beam angle.
    torso_yaw_deg: float
    #: Indices into :meth:`SceneState.drawables` of this robot's visible parts.
    drawables: tuple[int, ...]


class _Node:
    """One scene-graph node: its type, local matrix (TRF only), drawable fields and children."""

    __slots__ = ("type", "local", "load", "scale", "materials", "visible", "transparent", "children")

    def __init__(self, node_type: str) -> None:
        self.type = node_type
        self.local: np.ndarray | None = None
        self.load = ""
        self.scale = (1.0, 1.0, 1.0)
        self.materials: tuple[str, ...] = ()
        self.visible = True
        self.transparent = False
        self.children: list[_Node] = []


def _float(atom: SExp, what: str) -> float:
    try:
        return finite_number(atom)
    except ValueError as exc:
        raise SceneError(f"{what} {exc}") from None


def _matrix(expr: list[SExp]) -> np.ndarray:
    """``(SLT m0 .. m15)`` -> ``(4, 4)`` matrix (the 16 numbers are column-major)."""
    if len(expr) != 17:
        raise SceneError(f"SLT needs 16 numbers, got {len(expr) - 1}")
    values = [_float(v, "SLT") for v in expr[1:]]
    return np.array(values, dtype=float).reshape(4, 4, order="F")


def _atoms(expr: list[SExp], what: str) -> tuple[str, ...]:
    out = []
    for a in expr[1:]:
        if not isinstance(a, str):
            raise SceneError(f"{what}: expected names, got a list")
        out.append(a)
    return tuple(out)


def _apply_setting(node: _Node, expr: list[SExp]) -> None:
    """Apply one ``(name args..)`` of a node (full or partial)."""
    head = expr[0] if expr else None
    if head == "SLT":
        node.local = _matrix(expr)
    elif head == "load":
        node.load = " ".join(_atoms(expr, "load"))
    elif head == "sSc":
        if len(expr) != 4:
            raise SceneError(f"sSc needs 3 numbers, got {len(expr) - 1}")
        node.scale = (_float(expr[1], "sSc"), _float(expr[2], "sSc"), _float(expr[3], "sSc"))
    elif head in ("resetMaterials", "sMat"):
        node.materials = _atoms(expr, str(head))
    elif head == "setVisible":
        if len(expr) != 2:
            raise SceneError("setVisible needs one value")
        node.visible = _float(expr[1], "setVisible") != 0.0
    elif head == "setTransparent":
        node.transparent = True
    # Anything else (light colours, ...) does not change what is drawn.


def _build(expr: list[SExp]) -> _Node:
    """A node of a full scene: ``(nd TYPE settings.. children..)``."""
    if len(expr) < 2 or expr[0] != "nd" or not isinstance(expr[1], str):
        raise SceneError("a full scene node must be (nd TYPE ...)")
    node = _Node(expr[1])
    for item in expr[2:]:
        if not isinstance(item, list) or not item:
            continue
        if item[0] == "nd":
            node.children.append(_build(item))
        else:
            _apply_setting(node, item)
    return node


def _update(node: _Node, expr: list[SExp]) -> None:
    """Walk a partial-update node ``(nd [TYPE] settings.. children..)`` onto ``node``."""
    if not expr or expr[0] != "nd":
        raise SceneError("a partial scene node must be (nd ...)")
    k = 0
    for item in expr[1:]:
        if isinstance(item, str):
            continue  # the node type, repeated for drawables
        if not item:
            continue
        if item[0] == "nd":
            if k >= len(node.children):
                raise SceneError("partial update has more nodes than the scene; a full state is needed")
            _update(node.children[k], item)
            k += 1
        else:
            _apply_setting(node, item)


class SceneState:
    """The scene graph and game state of one monitor stream.

    Feed every message in order with :meth:`apply`. A partial update before the
    first full state raises :class:`SceneError` (a viewer joining late asks
    for, or waits for, a full state).
    """

    def __init__(self) -> None:
        self.game = GameInfo()
        self._roots: list[_Node] | None = None
        #: Incremented whenever a full state replaced the tree.
        self.structure_version = 0
        self._cache: tuple[list[Drawable], list[RobotView], tuple[float, float, float] | None] | None = None

    @property
    def has_scene(self) -> bool:
        return self._roots is not None

    def apply(self, message: str) -> None:
        """Read one monitor message (full ``RSG`` or partial ``RDS``)."""
        try:
            exprs = parse_sexp(message)
        except SExpError as e:
            raise SceneError(f"malformed monitor message: {e}") from None
        if not exprs:
            raise SceneError("empty monitor message")
        header, rest = exprs[0], exprs[1:]
        if rest and isinstance(rest[0], list) and rest[0][:1] in (["RSG"], ["RDS"]):
            kind = rest[0][0]
            nodes = rest[1] if len(rest) > 1 else []
        else:
            kind, nodes = None, []
        if kind == "RDS" and self._roots is None:
            raise SceneError("partial update (RDS) before any full state (RSG)")
        if not isinstance(nodes, list):
            raise SceneError("scene nodes must be a list")
        game = _copy_game(self.game)
        _read_header(game, header)
        if kind == "RSG":
            roots = [_build(n) for n in nodes if isinstance(n, list)]
            self._roots = roots
            self.structure_version += 1
        elif kind == "RDS":
            assert self._roots is not None
            parts = [n for n in nodes if isinstance(n, list)]
            if len(parts) > len(self._roots):
                raise SceneError("partial update has more nodes than the scene; a full state is needed")
            for node, expr in zip(self._roots, parts):
                _update(node, expr)
        self.game = game
        self._cache = None

    # ------------------------------------------------------------------ derived views

    def drawables(self) -> list[Drawable]:
        """Every visible drawable leaf, in scene order."""
        return self._views()[0]

    def robots(self) -> list[RobotView]:
        """Every robot, in scene order."""
        return self._views()[1]

    @property
    def ball_pos_m(self) -> tuple[float, float, float] | None:
        """Centre of the ``models/soccerball.obj`` mesh, or ``None`` if there is none."""
        return self._views()[2]

    def _views(self) -> tuple[list[Drawable], list[RobotView], tuple[float, float, float] | None]:
        if self._cache is None:
            self._cache = self._compute_views()
        return self._cache

    def _compute_views(self) -> tuple[list[Drawable], list[RobotView], tuple[float, float, float] | None]:
        drawables: list[Drawable] = []
        robots: list[RobotView] = []
        ball: tuple[float, float, float] | None = None
        for root in self._roots or []:
            leaves: list[tuple[_Node, np.ndarray]] = []
            _collect(root, np.eye(4), leaves)
            torso = next((x for x in leaves if _TORSO_MESH.search(x[0].load)), None)
            robot_index = len(robots) if torso is not None else None
            first = len(drawables)
            for node, world in leaves:
                if node.visible:
                    drawables.append(Drawable(_DRAWABLE_TYPES[node.type], node.load, node.scale, node.materials,
                                              world, node.transparent, robot_index))
                if node.load == "models/soccerball.obj":
                    ball = (float(world[0, 3]), float(world[1, 3]), float(world[2, 3]))
            if torso is not None:
                robots.append(_robot_view(len(robots), torso, [x[0] for x in leaves],
                                          tuple(range(first, len(drawables)))))
        return drawables, robots, ball


def _collect(node: _Node, parent_world: np.ndarray, out: list[tuple[_Node, np.ndarray]]) -> None:
    world = parent_world @ node.local if node.local is not None else parent_world
    if node.type in _DRAWABLE_TYPES:
        out.append((node, world))
    for child in node.children:
        _collect(child, world, out)


def _robot_view(index: int, torso: tuple[_Node, np.ndarray], nodes: list[_Node],
                drawable_ids: tuple[int, ...]) -> RobotView:
    mesh, world = torso
    match = _TORSO_MESH.search(mesh.load)
    robot_type = int(match.group(1)) if match and match.group(1) else None
    side, unum = "none", None
    for node in nodes:
        for mat in node.materials:
            side = _TEAM_MATERIALS.get(mat, side)
            m = _UNUM_MATERIAL.match(mat)
            if m:
                unum = int(m.group(1))
    # A Nao faces its body's +y (SimSpark's model frame). The torso mesh sits under
    # (setLocalRotation -90 0 180), which maps the body's y to the mesh's z.
    forward = world[:3, 2]
    yaw_deg = math.degrees(math.atan2(forward[1], forward[0]))
    pos = (float(world[0, 3]), float(world[1, 3]), float(world[2, 3]))
    return RobotView(index, side, unum, robot_type, pos, yaw_deg, drawable_ids)


def _copy_game(game: GameInfo) -> GameInfo:
    return GameInfo(game.time_s, game.play_mode_index, game.play_modes, game.team_left, game.team_right,
                    game.half, game.score_left, game.score_right, dict(game.constants))


def _read_header(game: GameInfo, header: SExp) -> None:
    """Apply the game predicates ``((time t)(team_left n)...)``; unknown ones are ignored."""
    if not isinstance(header, list):
        raise SceneError("a monitor message starts with its game predicates list")
    for item in header:
        if not isinstance(item, list) or len(item) < 2 or not isinstance(item[0], str):
            continue
        name, args = item[0], item[1:]
        if name == "play_modes":
            game.play_modes = _atoms(item, "play_modes")
            continue
        if len(args) != 1 or not isinstance(args[0], str):
            continue
        value = args[0]
        if name == "time":
            game.time_s = _float(value, "time")
        elif name == "team_left":
            game.team_left = value
        elif name == "team_right":
            game.team_right = value
        elif name in ("half", "score_left", "score_right", "play_mode"):
            number = int(_float(value, name))
            if name == "play_mode":
                game.play_mode_index = number
            else:
                setattr(game, name, number)
        else:
            try:
                game.constants[name] = _float(value, name)
            except SceneError:
                pass  # a named constant that is not a number is of no use to a viewer


def iter_game_log(path: str | Path) -> Iterator[str]:
    """The messages of a game log, one per line (``.gz`` / ``.bz2`` are decompressed); blank lines skipped."""
    p = Path(path)
    opener: Any
    if p.suffix == ".gz":
        opener = gzip.open
    elif p.suffix == ".bz2":
        opener = bz2.open
    else:
        opener = open
    with opener(p, "rt", encoding="ascii", errors="replace") as f:
        try:
            for line in f:
                line = line.strip()
                if line:
                    yield line
        except EOFError:
            # A compressed log of a server that was killed ends mid-stream: what came before is good.
            # The last line may be cut; SceneState.apply rejects it with a SceneError.
            return
