"""How a viewer draws each scene-graph drawable: a primitive shape, its size and colour.

gaitforge ships no mesh files. A robot part is drawn as the shape the physics
simulates for it (the boxes, spheres and capsule of the one Nao description,
``nao.model``), sized by the mesh's ``sSc`` scale relative to the
scale SimSpark's RSG files give that mesh, so the same table reads a
gaitforge or an rcssserver3d stream. Field, goals and skybox meshes get no
look: viewers draw the field themselves from the header's field constants.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import cache

import numpy as np

from nao.model import ROBOT_TYPES, nao_model
from viewer.scene import Drawable

RGBA = tuple[float, float, float, float]

#: Team colours as RoboViz draws them: left blue, right red; grey before a team is set (matTeam / matNone).
TEAM_RGBA: dict[str, RGBA] = {
    "matLeft": (0.16, 0.38, 0.95, 1.0),
    "matRight": (0.90, 0.18, 0.15, 1.0),
    "matNone": (0.55, 0.55, 0.55, 1.0),
    "matTeam": (0.55, 0.55, 0.55, 1.0),  # SimSpark's team material before init
}
#: Colours of SimSpark's plain materials that robots and the ball use.
MATERIAL_RGBA: dict[str, RGBA] = {
    "matRed": (0.85, 0.15, 0.1, 1.0),
    "matYellow": (0.95, 0.8, 0.1, 1.0),
    "matDarkGrey": (0.25, 0.25, 0.25, 1.0),
    "matGrey": (0.6, 0.6, 0.6, 1.0),
    "matSelect": (1.0, 1.0, 1.0, 0.45),
    "naowhite": (0.93, 0.93, 0.93, 1.0),
}
BALL_RGBA: RGBA = (1.0, 0.55, 0.1, 1.0)
WHITE_RGBA: RGBA = MATERIAL_RGBA["naowhite"]


@dataclass(frozen=True)
class Look:
    """A drawable as a primitive.

    ``size_m``: a box's full extents ``(x, y, z)``; a sphere's ``(r, r, r)``;
    a capsule's or cylinder's ``(r, r, length)`` with its axis along local z
    (a capsule's length excludes its end caps). ``offset`` is a ``(4, 4)``
    local matrix applied after the drawable's world matrix.
    """

    shape: str  # "box" | "sphere" | "capsule" | "cylinder"
    size_m: tuple[float, float, float]
    offset: np.ndarray
    rgba: RGBA


#: Torso and head meshes sit under SimSpark's (setLocalRotation -90 0 180): mesh axes (x, y, z)
#: are the body's (-x, z, y), so a body box (lx, ly, lz) is (lx, lz, ly) in mesh axes.
_ROTATED_MESHES = ("naobody", "naohead")
#: Mesh file (without side prefix and type suffix) -> (body in the Nao description, colour source).
_MESH_BODIES = {
    "naobody": ("torso", "team"),
    "naohead": ("head", "white"),
    "upperarm": ("rupperarm", "team"),
    "lowerarm": ("rlowerarm", "white"),
    "thigh": ("rthigh", "team"),
    "shank": ("rshank", "team"),
    "foot": ("rfoot", "white"),
}
_MESH_NAME = re.compile(r"models/(?:[rl](?=upperarm|lowerarm|thigh|shank|foot))?"
                        r"(naobody|naohead|upperarm|lowerarm|thigh|shank|foot)(\d*)\.obj$")


def _nominal_scale(body_name: str, robot_type: int) -> float:
    """The uniform ``sSc`` SimSpark's RSG files give this body's mesh (server/scene_encoder.py writes the same)."""
    if body_name in ("torso", "head"):
        return 0.1
    return nao_model(robot_type).body(body_name).size_m[0]


@cache
def _unit_extent(mesh: str, robot_type: int) -> tuple[str, tuple[float, float, float]]:
    """``(shape, extent per unit of sSc)`` of a robot mesh, from the Nao description."""
    body_name, _ = _MESH_BODIES[mesh]
    body = nao_model(robot_type).body(body_name)
    nominal = _nominal_scale(body_name, robot_type)
    if body.shape == "sphere":
        r = body.size_m[0] / nominal
        return "sphere", (r, r, r)
    lx, ly, lz = (s / nominal for s in body.size_m)
    if mesh in _ROTATED_MESHES:
        return "box", (lx, lz, ly)
    return "box", (lx, ly, lz)


def _team_rgba(materials: tuple[str, ...]) -> RGBA:
    for m in materials:
        if m in TEAM_RGBA:
            return TEAM_RGBA[m]
    return TEAM_RGBA["matNone"]


def _mesh_look(d: Drawable, robot_type: int | None) -> Look | None:
    if d.load == "models/soccerball.obj":
        r = d.scale[0]
        return Look("sphere", (r, r, r), np.eye(4), BALL_RGBA)
    m = _MESH_NAME.search(d.load)
    if m is None:
        return None
    mesh, type_text = m.group(1), m.group(2)
    if type_text and int(type_text) in ROBOT_TYPES:
        robot_type = int(type_text)
    elif mesh == "foot":
        robot_type = 0  # one full-length foot mesh for all types; type 4's foot and toe rescale it
    shape, unit = _unit_extent(mesh, robot_type if robot_type in ROBOT_TYPES else 0)
    size = (unit[0] * d.scale[0], unit[1] * d.scale[1], unit[2] * d.scale[2])
    if shape == "sphere":
        size = (size[0], size[0], size[0])
    colour = _team_rgba(d.materials) if _MESH_BODIES[mesh][1] == "team" else WHITE_RGBA
    return Look(shape, size, np.eye(4), colour)


def _smn_look(d: Drawable) -> Look | None:
    parts = d.load.split()
    if not parts:
        return None
    name, args = parts[0], parts[1:]
    rgba = MATERIAL_RGBA.get(d.materials[0] if d.materials else "", MATERIAL_RGBA["matGrey"])
    sx, sy, sz = d.scale
    try:
        numbers = [float(a) for a in args]
    except ValueError:
        return None
    if name == "StdUnitSphere":
        return Look("sphere", (sx, sx, sx), np.eye(4), rgba)
    if name == "StdCapsule" and len(numbers) == 2:
        r, length = numbers
        return Look("capsule", (r * sx, r * sx, length * sz), np.eye(4), rgba)
    if name == "StdUnitCylinder":
        r, length = numbers if len(numbers) == 2 else (1.0, 1.0)
        return Look("cylinder", (r * sx, r * sx, length * sz), np.eye(4), rgba)
    return None


def look_for(d: Drawable, robot_type: int | None = None) -> Look | None:
    """The primitive to draw for ``d``; ``None`` for what a viewer draws itself (field, goals, walls, sky).

    ``robot_type`` is the type of the robot ``d`` belongs to (``RobotView.robot_type``); it sizes the
    meshes whose file name does not carry the type (thighs, lower arms, feet). Default: type 0.
    """
    if d.robot is None and d.load != "models/soccerball.obj":
        return None
    if d.kind == "mesh":
        return _mesh_look(d, robot_type)
    return _smn_look(d)
