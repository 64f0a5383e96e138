"""What a SimSpark monitor (RoboViz, rcssmonitor3d) receives on the monitor port.

Each message is ``(<game predicates>)`` followed by either a full scene
``(RSG 0 1)(<nodes>)`` or a partial update ``(RDS 0 1)(<nodes>)`` (reference
section 5.1). Nodes:

- full: ``(nd TRF (SLT m0 .. m15) <children>)`` with the node's local 4x4
  matrix column-major (translation at m12..m14), ``(nd StaticMesh (setVisible 1)
  [(setTransparent)] (load <mesh>) (sSc sx sy sz)(resetMaterials ..))``,
  ``(nd SMN (setVisible 1) (load StdUnitBox) (sSc ..) (sMat <material>))`` and
  ``(nd Light (setDiffuse ..) (setAmbient ..) (setSpecular ..))``;
- partial: the same walk, ``(nd)`` / ``(nd (SLT ..))`` for a transform whose
  matrix moved more than 0.005 in any element since it was last sent to this
  client, ``(nd StaticMesh)`` / ``(nd SMN)`` plus `` (setVisible 0|1)`` when the
  visibility toggled, ``(nd)`` for a light.

Scene layout (SimSpark's soccer.rsg order): two lights, the field and skybox
meshes, both goals (mesh plus the post, back-wall, top-bar and goal-flag
transforms), four border walls, the corner flags, 21 line transforms, the ball,
then one subtree per robot. A robot is an identity transform holding one
transform per body, in ``nao_model(type).bodies`` order, each carrying its world
pose and SimSpark's appearance: ``models/naobody<type>.obj`` (under a fixed
mesh-rotation transform) with the selection-marker cylinder on the torso,
``StdCapsule`` neck, ``models/naohead.obj``, ``models/<r|l>upperarm<type>.obj``,
``models/<r|l>lowerarm.obj``, ``models/<r|l>thigh.obj``,
``models/<r|l>shank<type>.obj``, ``models/<r|l>foot.obj`` (the toe of type 4
reuses the foot mesh scaled as naolegtoe.rsg does) and ``StdUnitSphere`` joints.
The mesh names and scales follow the RSG files; each mesh's material list is the
``usemtl`` set of SimSpark's OBJ file, sorted by name as SimSpark's importer lists
it, with the team (``matLeft``/``matRight``; ``matTeam`` before init) and
``matNum<unum>`` (``matNum`` before init) put in as the init effector does: e.g.
``naobody0.obj`` -> ``matNum3 matLeft matType0 naowhite`` (:func:`mesh_materials`).

Differences from SimSpark: the diff baseline for partial updates is kept per
client (SimSpark keeps one global baseline, so a monitor connecting resets it
for all); the ball has no rotation (the physics reports no ball orientation).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from functools import cache, lru_cache

import numpy as np

from nao import field as fld
from nao.model import BEAM_TORSO_HEIGHT_M, NaoModel, nao_model
from server.game_state import PLAY_MODES

#: A transform element must change by more than this to be resent in a partial update.
PARTIAL_UPDATE_THRESHOLD = 0.005

#: SimSpark sends the monitor data every 2nd cycle.
MONITOR_INTERVAL_CYCLES = 2


def fmt_g(value: float) -> str:
    """C++ default stream formatting (6 significant digits), as SimSpark writes monitor numbers."""
    if value == 0.0:
        return "-0" if math.copysign(1.0, value) < 0 else "0"
    return f"{value:g}"


def _fmt_matrix(m16: Iterable[float]) -> str:
    return "(SLT " + " ".join(fmt_g(float(v)) for v in m16) + ")"


def matrix_sexp(matrix4: np.ndarray) -> str:
    """``(SLT m0 .. m15)`` of a ``(4, 4)`` homogeneous matrix, column-major."""
    return _fmt_matrix(np.asarray(matrix4, dtype=float).flatten(order="F"))


def _translation(x: float, y: float, z: float) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = (x, y, z)
    return m


def _rotation(cols: Sequence[Sequence[float]], pos: Sequence[float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    """A 4x4 matrix from its three rotation columns and a translation."""
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2] = cols
    m[:3, 3] = pos
    return m


#: SimSpark's (setLocalRotation -90 0 180) of the torso/head meshes and the (90 180 0) of the field
#: and skybox meshes: both map mesh x -> -x, y -> z, z -> y.
MESH_ROTATION = _rotation(((-1, 0, 0), (0, 0, 1), (0, 1, 0)))
#: (setLocalRotation 90 90 0) of the goal meshes, with goal.rsg's offset.
GOAL_MESH_TRANSFORM = _rotation(((0, 1, 0), (0, 0, 1), (1, 0, 0)),
                                (fld.GOAL_DEPTH_M / 2, 0.0, -fld.GOAL_HEIGHT_M / 2))


# ----------------------------------------------------------------------------- game predicates


@dataclass(frozen=True)
class MonitorGameState:
    """The game values a monitor header carries."""

    game_time_s: float = 0.0
    team_left: str | None = None
    team_right: str | None = None
    half: int = 1
    score_left: int = 0
    score_right: int = 0
    play_mode: str = "BeforeKickOff"

    @property
    def play_mode_index(self) -> int:
        try:
            return PLAY_MODES.index(self.play_mode)
        except ValueError:
            raise ValueError(f"unknown play mode {self.play_mode!r}") from None


def _constants_predicates() -> str:
    values = (
        ("FieldLength", fld.FIELD_LENGTH_M), ("FieldWidth", fld.FIELD_WIDTH_M), ("FieldHeight", fld.FIELD_HEIGHT_M),
        ("GoalWidth", fld.GOAL_WIDTH_M), ("GoalDepth", fld.GOAL_DEPTH_M), ("GoalHeight", fld.GOAL_HEIGHT_M),
        ("BorderSize", fld.BORDER_SIZE_M), ("FreeKickDistance", fld.FREE_KICK_DISTANCE_M),
        ("WaitBeforeKickOff", 30), ("AgentRadius", BEAM_TORSO_HEIGHT_M), ("BallRadius", fld.BALL_RADIUS_M),
        ("BallMass", fld.BALL_MASS_KG), ("RuleGoalPauseTime", 3), ("RuleKickInPauseTime", 1),
        ("RuleHalfTime", 300), ("PassModeMinOppBallDist", 1), ("PassModeDuration", 4),
    )
    return "".join(f"({name} {fmt_g(float(v))})" for name, v in values) + "(play_modes " + " ".join(PLAY_MODES) + ")"


@dataclass
class _HeaderSent:
    """Which game values this client has already been told."""

    team_left: str | None = None
    team_right: str | None = None
    half: int | None = None
    score_left: int | None = None
    score_right: int | None = None
    play_mode: int | None = None

    def reset(self) -> None:
        self.team_left = self.team_right = None
        self.half = self.score_left = self.score_right = self.play_mode = None


def _game_predicates(game: MonitorGameState, sent: _HeaderSent, full: bool) -> str:
    """``(time ..)`` always; team names once; half/scores/play mode when changed (all on a full state)."""
    if full:
        sent.reset()
    out = [f"(time {fmt_g(game.game_time_s)})"]
    if game.team_left is not None and game.team_left != sent.team_left:
        out.append(f"(team_left {game.team_left})")
        sent.team_left = game.team_left
    if game.team_right is not None and game.team_right != sent.team_right:
        out.append(f"(team_right {game.team_right})")
        sent.team_right = game.team_right
    for name in ("half", "score_left", "score_right"):
        value = getattr(game, name)
        if getattr(sent, name) != value:
            out.append(f"({name} {value:d})")
            setattr(sent, name, value)
    pm = game.play_mode_index
    if sent.play_mode != pm:
        out.append(f"(play_mode {pm:d})")
        sent.play_mode = pm
    return "".join(out)


# ----------------------------------------------------------------------------- static scene


def _light(pos: tuple[float, float, float], ambient: str) -> str:
    return (f"(nd TRF {matrix_sexp(_translation(*pos))}(nd Light (setDiffuse 1 1 1 1) "
            f"(setAmbient {ambient}) (setSpecular 0.1 0.1 0.1 1)))")


def _mesh(load: str, scale: Sequence[float], materials: Sequence[str], transparent: bool = False,
          visible: bool = True) -> str:
    vis = "(setVisible 1)" if visible else "(setVisible 0)"
    trans = " (setTransparent)" if transparent else ""
    return (f"(nd StaticMesh {vis}{trans} (load {load}) (sSc {' '.join(fmt_g(s) for s in scale)})"
            f"(resetMaterials {' '.join(materials)}))")


def _smn(load: str, scale: Sequence[float], material: str, visible: bool = True, transparent: bool = False) -> str:
    vis = "(setVisible 1)" if visible else "(setVisible 0)"
    trans = " (setTransparent)" if transparent else ""
    return f"(nd SMN {vis}{trans} (load {load}) (sSc {' '.join(fmt_g(s) for s in scale)}) (sMat {material}))"


def _trf(matrix: np.ndarray, children: str = "") -> str:
    return f"(nd TRF {matrix_sexp(matrix)}{children})"


def _goal(side: str) -> str:
    sign = -1.0 if side == "left" else 1.0
    root = _translation(sign * (fld.HALF_LENGTH_M + fld.GOAL_DEPTH_M / 2), 0.0, fld.GOAL_HEIGHT_M / 2)
    if side == "right":
        root[:3, :3] = np.diag([-1.0, -1.0, 1.0])  # (setLocalRotation 0 0 180)
    bar = fld.GOAL_BAR_DIAMETER_M
    half_w, half_d, half_h = fld.GOAL_WIDTH_M / 2, fld.GOAL_DEPTH_M / 2, fld.GOAL_HEIGHT_M / 2
    scale = (fld.GOAL_WIDTH_M + 2 * bar, fld.GOAL_HEIGHT_M + 2 * bar, fld.GOAL_DEPTH_M + 2 * bar)
    materials = ("grey_naogoalnet.png", "yellow") if side == "left" else ("grey_naogoalnet.png", "sky-blue", "white")
    children = _trf(GOAL_MESH_TRANSFORM, _mesh(f"models/{side}goal.obj", scale, materials, transparent=True))
    for local in ((0.0, -(half_w + bar / 2), 0.0), (0.0, half_w + bar / 2, 0.0), (-(half_d - bar / 2), 0.0, 0.0),
                  (0.0, 0.0, half_h + bar / 2), (half_d, half_w, half_h), (half_d, -half_w, half_h)):
        children += _trf(_translation(*local))
    return _trf(root, children)


@lru_cache(maxsize=1)
def _static_scene() -> tuple[str, str]:
    """The full and the partial description of everything that never moves."""
    full = [
        _light((-10.0, 10.0, 10.0), "0.8 0.8 0.8 1"),
        _light((10.0, -10.0, 10.0), "0 0 0 1"),
        _trf(MESH_ROTATION, _mesh("models/naosoccerfield.obj",
                                  (fld.FIELD_LENGTH_M / 12, 1.0, fld.FIELD_WIDTH_M / 8), ("None_rcs-naofield.png",))),
        _trf(MESH_ROTATION, _mesh("models/skybox.obj", (10.0, 10.0, 10.0),
                                  tuple(f"Material_skyrender_000{k}.tif" for k in range(1, 7)))),
        _goal("left"),
        _goal("right"),
    ]
    full += [_trf(_translation(*w.center_m), _smn("StdUnitBox", w.size_m, "matGrey")) for w in fld.BORDER_WALLS]
    full += [_trf(_translation(*f.pos_m)) for f in fld.FLAGS]
    full += [_trf(np.eye(4)) for _ in fld.FIELD_LINES]
    partial = [
        "(nd(nd))", "(nd(nd))",
        "(nd(nd StaticMesh))", "(nd(nd StaticMesh))",
        "(nd(nd(nd StaticMesh))" + "(nd)" * 6 + ")",
        "(nd(nd(nd StaticMesh))" + "(nd)" * 6 + ")",
    ]
    partial += ["(nd(nd SMN))"] * len(fld.BORDER_WALLS)
    partial += ["(nd)"] * (len(fld.FLAGS) + len(fld.FIELD_LINES))
    return "".join(full), "".join(partial)


# ----------------------------------------------------------------------------- robots


@dataclass(frozen=True)
class MonitorRobot:
    """One robot as the monitor draws it.

    ``body_pos_m`` ``(n, 3)`` and ``body_quat_xyzw`` ``(n, 4)`` are the world poses of
    every body in ``nao_model(robot_type).bodies`` order.
    """

    #: Stable identity (e.g. ``(world index, robot id)``); a new key is a structural change.
    key: object
    robot_type: int
    team_side: str  # "left" | "right" | "none"
    unum: int
    body_pos_m: np.ndarray
    body_quat_xyzw: np.ndarray
    selected: bool = False


@dataclass(frozen=True)
class MonitorSnapshot:
    """Everything one monitor message describes."""

    game: MonitorGameState
    ball_pos_m: Sequence[float]
    robots: tuple[MonitorRobot, ...] = ()


#: SimSpark's total foot length (naolegtoe.rsg ``$TotalFootLength``), m: the foot mesh's length at scale 0.08.
TOTAL_FOOT_LENGTH_M = 0.16
#: Robot types whose body, upper-arm and shank meshes carry a ``matType<t>`` material (SimSpark's
#: ``models/naobody<t>.obj`` etc.; the type-4 meshes have none).
TYPE_MATERIAL_TYPES = (0, 1, 2, 3)


def _obj_materials(part: str, robot_type: int, limb: str) -> tuple[str, ...]:
    """The ``usemtl`` names of one SimSpark mesh (rcssserver3d/data/models/*.obj), before the init renames.

    ``part`` is a body name without its ``r``/``l`` prefix ``limb`` (``torso`` for ``naobody<t>.obj``).
    """
    typed = (f"matType{robot_type}",) if robot_type in TYPE_MATERIAL_TYPES else ()
    if part == "torso":
        return ("matTeam", "naowhite", "matNum") + typed
    if part == "head":
        return ("naowhite", "naoblack", "naogrey", "matTeam")
    if part in ("upperarm", "shank"):
        return ("matTeam", "naowhite") + typed
    if part == "thigh" and limb == "r":
        return ("naowhite", "matNum", "matTeam")
    if part in ("lowerarm", "thigh", "foot", "toe"):  # the toe reuses the foot mesh
        return ("matTeam", "naowhite")
    raise ValueError(f"no SimSpark mesh materials for {part!r}")


def mesh_materials(part: str, robot_type: int, limb: str, team_side: str, unum: int) -> tuple[str, ...]:
    """A mesh's ``resetMaterials`` list as SimSpark sends it.

    SimSpark's OBJ importer keys faces by material name (a ``std::map``), so a mesh lists its
    materials sorted by name; the init effector then renames ``matTeam`` to ``matLeft`` /
    ``matRight`` and ``matNum`` to ``matNum<unum>`` in place (staticmeshiniteffector.cpp). Before
    init (``team_side`` ``"none"``) the names stay ``matTeam`` / ``matNum``.
    """
    rename = {}
    if team_side in ("left", "right"):
        rename = {"matTeam": "matLeft" if team_side == "left" else "matRight", "matNum": f"matNum{unum}"}
    return tuple(rename.get(m, m) for m in sorted(_obj_materials(part, robot_type, limb)))


@dataclass(frozen=True)
class _BodyLook:
    """How one body is drawn: its leaf node text (full), its partial text, and an optional mesh transform."""

    full: str
    partial: str
    mesh_matrix: np.ndarray | None = None


def _body_looks(model: NaoModel, side: str, unum: int) -> tuple[_BodyLook, ...]:
    t = model.robot_type
    looks: list[_BodyLook] = []
    sizes = {b.name: b.size_m for b in model.bodies}
    for body in model.bodies:
        name = body.name
        s = name[0]  # "r"/"l" for limbs
        part = name if name in ("torso", "head", "neck") else name[1:]
        if name == "torso":
            look = _BodyLook(_mesh(f"models/naobody{t}.obj", (0.1, 0.1, 0.1), mesh_materials(part, t, s, side, unum)),
                             "(nd StaticMesh)", MESH_ROTATION)
        elif name == "head":
            look = _BodyLook(_mesh("models/naohead.obj", (0.1, 0.1, 0.1), mesh_materials(part, t, s, side, unum)),
                             "(nd StaticMesh)", MESH_ROTATION)
        elif name == "neck":
            r, length = body.size_m
            look = _BodyLook(_smn(f"StdCapsule {fmt_g(r)} {fmt_g(length)}", (1, 1, 1), "matDarkGrey"), "(nd SMN)")
        elif body.shape == "sphere":
            mat = "matRed" if name.endswith("ankle") else "matYellow"
            look = _BodyLook(_smn("StdUnitSphere", (body.size_m[0],) * 3, mat), "(nd SMN)")
        else:
            sx = body.size_m[0]
            scale: tuple[float, ...] = (sx, sx, sx)
            if part in ("upperarm", "shank"):
                mesh = f"models/{s}{part}{t}.obj"
            elif part in ("lowerarm", "thigh"):
                mesh = f"models/{s}{part}.obj"
            elif part in ("foot", "toe"):
                mesh = f"models/{s}foot.obj"
                if model.has_toes:  # naolegtoe.rsg: foot and toe are the full-length foot mesh, scaled
                    foot_y, foot_z = sizes[f"{s}foot"][1:]
                    if part == "foot":
                        scale = (sx, sx * foot_y / TOTAL_FOOT_LENGTH_M, sx)
                    else:  # (setScale $FootSizeX (* $FootSizeX (/ $ToeSizeY $FootSizeY)) (* $FootSizeX (/ $ToeSizeZ $FootSizeZ)))
                        scale = (sx, sx * body.size_m[1] / foot_y, sx * body.size_m[2] / foot_z)
            else:
                raise ValueError(f"no monitor appearance for body {name!r}")
            look = _BodyLook(_mesh(mesh, scale, mesh_materials(part, t, s, side, unum)), "(nd StaticMesh)")
        looks.append(look)
    return tuple(looks)


@cache
def _robot_template(robot_type: int, side: str, unum: int) -> tuple[_BodyLook, ...]:
    return _body_looks(nao_model(robot_type), side, unum)


_SELECTION_MARKER_FULL = _smn("StdUnitCylinder 1 1", (0.2, 0.2, 0.02), "matSelect", visible=False, transparent=True)


def _selection_marker(selected: bool) -> str:
    if selected:
        return _SELECTION_MARKER_FULL.replace("(setVisible 0)", "(setVisible 1)", 1)
    return _SELECTION_MARKER_FULL


def body_matrices(pos_m: np.ndarray, quat_xyzw: np.ndarray) -> np.ndarray:
    """Column-major 4x4 matrices ``(n, 16)`` of ``n`` poses (positions ``(n, 3)``, quaternions ``(n, 4)``)."""
    p = np.asarray(pos_m, dtype=float).reshape(-1, 3)
    q = np.asarray(quat_xyzw, dtype=float).reshape(-1, 4)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    out = np.zeros((len(p), 16))
    # Column 0, 1, 2 of the rotation, then the translation column.
    out[:, 0] = 1 - 2 * (y * y + z * z)
    out[:, 1] = 2 * (x * y + z * w)
    out[:, 2] = 2 * (x * z - y * w)
    out[:, 4] = 2 * (x * y - z * w)
    out[:, 5] = 1 - 2 * (x * x + z * z)
    out[:, 6] = 2 * (y * z + x * w)
    out[:, 8] = 2 * (x * z + y * w)
    out[:, 9] = 2 * (y * z - x * w)
    out[:, 10] = 1 - 2 * (x * x + y * y)
    out[:, 12:15] = p
    out[:, 15] = 1.0
    return out


def _dynamic_matrices(snap: MonitorSnapshot) -> np.ndarray:
    """``(1 + sum of bodies, 16)``: the ball, then every robot body in order."""
    ball = np.zeros((1, 16))
    ball[0, [0, 5, 10, 15]] = 1.0
    ball[0, 12:15] = np.asarray(snap.ball_pos_m, dtype=float)
    parts = [ball] + [body_matrices(r.body_pos_m, r.body_quat_xyzw) for r in snap.robots]
    return np.vstack(parts)


_BALL_MESH = _mesh("models/soccerball.obj", (fld.BALL_RADIUS_M,) * 3, ("soccerball_rcs-soccerball.png",))
_IDENTITY_SLT = matrix_sexp(np.eye(4))


def _structure(snap: MonitorSnapshot) -> tuple[tuple[object, int, str, int], ...]:
    return tuple((r.key, r.robot_type, r.team_side, r.unum) for r in snap.robots)


# ----------------------------------------------------------------------------- per-client stream


class MonitorClientView:
    """Encoder state of one monitor connection: what it has been sent so far.

    :meth:`message` returns the next message for this client: a full state the
    first time, after :meth:`request_full_state` and whenever the set of robots
    (or a robot's team/unum) changed; a partial update otherwise.
    """

    def __init__(self) -> None:
        self._force_full = True
        self._structure: tuple = ()
        #: Dynamic transforms ``(n, 16)`` as this client last received them (its diff baseline).
        self._sent_matrices: np.ndarray | None = None
        self._sent_selected: tuple[bool, ...] = ()
        self._header = _HeaderSent()

    def request_full_state(self) -> None:
        self._force_full = True

    def message(self, snap: MonitorSnapshot) -> str:
        structure = _structure(snap)
        matrices = _dynamic_matrices(snap)
        full = self._force_full or structure != self._structure or self._sent_matrices is None
        header = _game_predicates(snap.game, self._header, full)
        if full:
            text = "(" + _constants_predicates() + header + ")(RSG 0 1)(" + self._full_scene(snap, matrices) + ")"
            self._force_full = False
            self._structure = structure
            self._sent_matrices = matrices.copy()
        else:
            text = "(" + header + ")(RDS 0 1)(" + self._partial_scene(snap, matrices) + ")"
        self._sent_selected = tuple(r.selected for r in snap.robots)
        return text

    def _full_scene(self, snap: MonitorSnapshot, matrices: np.ndarray) -> str:
        out = [_static_scene()[0], f"(nd TRF {_fmt_matrix(matrices[0])}{_BALL_MESH})"]
        row = 1
        for robot in snap.robots:
            looks = _robot_template(robot.robot_type, robot.team_side, robot.unum)
            nodes = []
            for k, look in enumerate(looks):
                leaf = look.full if look.mesh_matrix is None else _trf(look.mesh_matrix, look.full)
                if k == 0:
                    leaf += f"(nd TRF {_IDENTITY_SLT}{_selection_marker(robot.selected)})"
                nodes.append(f"(nd TRF {_fmt_matrix(matrices[row + k])}{leaf})")
            row += len(looks)
            out.append(f"(nd TRF {_IDENTITY_SLT}" + "".join(nodes) + ")")
        return "".join(out)

    def _partial_scene(self, snap: MonitorSnapshot, matrices: np.ndarray) -> str:
        assert self._sent_matrices is not None
        changed = np.any(np.abs(matrices - self._sent_matrices) > PARTIAL_UPDATE_THRESHOLD, axis=1)
        # Only what was resent becomes the new baseline; small drifts accumulate until they count.
        self._sent_matrices[changed] = matrices[changed]

        def trf(row: int) -> str:
            return f"(nd {_fmt_matrix(matrices[row])}" if changed[row] else "(nd"

        out = [_static_scene()[1], trf(0) + "(nd StaticMesh))"]
        row = 1
        for i, robot in enumerate(snap.robots):
            looks = _robot_template(robot.robot_type, robot.team_side, robot.unum)
            nodes = []
            for k, look in enumerate(looks):
                leaf = look.partial if look.mesh_matrix is None else f"(nd{look.partial})"
                if k == 0:
                    was = self._sent_selected[i] if i < len(self._sent_selected) else robot.selected
                    toggle = f" (setVisible {int(robot.selected)})" if was != robot.selected else ""
                    leaf += f"(nd(nd SMN{toggle}))"
                nodes.append(trf(row + k) + leaf + ")")
            row += len(looks)
            out.append("(nd" + "".join(nodes) + ")")
        return "".join(out)
