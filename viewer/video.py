"""``python -m viewer.video LOG [LOG2 ...] --out FILE.mp4``: game logs rendered to a video, headless.

Each log (protocol.md, "Game logs": one monitor message per line at 25 Hz of
simulated time) becomes one panel; several logs play side by side, in step, on
one shared clock (the log's own message count: ``k / 25`` s), a shorter log
holding its last frame. A panel shows what :class:`viewer.scene.SceneState`
reads from the log, drawn the way :func:`viewer.looks.look_for` says, from a
camera that follows the first robot of the log (its torso position smoothed
over ``CAMERA_SMOOTH_S``, cut at beams), with a caption: the panel's label, the
log's time and the distance the robot walked since it was last placed.

Rendering is software only (no display, no GPU): every drawable, and each
goal's white frame, is a visual-only body in the panel's own ``pybullet.DIRECT``
client, posed each frame from its world matrix and drawn by pybullet's
TinyRenderer. The ground (field,
stripes, lines, shadows, sky) is not a pybullet body: nothing in the scene is
below it, so it is drawn separately, as perspective warps of a mip-mapped field
texture built once from the log's field constants (the ground maps to the
screen by a homography), and laid under whatever pybullet drew. TinyRenderer's
cost grows with the screen area its triangles span: with a field plane and its
lines as bodies it drew a 480x540 panel at 7 frames/s, the robot alone at 62.

Encoding: ``.mp4`` is H.264 in yuv420p (every player opens it) through the
ffmpeg binary that the ``imageio-ffmpeg`` wheel ships; ``.gif`` is written by
Pillow (it keeps every frame in memory until the end: about width x height
bytes each, so keep GIFs short or small).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections import defaultdict
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from viewer.looks import look_for
from viewer.scene import SceneError, SceneState, iter_game_log

#: Messages per second of simulated time in a game log (every 2nd 20 ms cycle).
LOG_RATE_HZ = 25.0
MAX_PANELS = 4
DEFAULT_SIZE = (960, 540)
DEFAULT_FPS = 25.0
#: Standard deviation of the camera's smoothing of the followed torso position, s.
CAMERA_SMOOTH_S = 0.6
#: A torso that moves farther than this between two frames was placed (beamed): the camera cuts and
#: the walked distance restarts there, m.
JUMP_M = 0.5
#: Height the camera looks at, m (about the Nao's hip; fixed so the horizon stays still).
CAMERA_TARGET_Z_M = 0.28
#: A stretch between two jumps shorter than this (s) is not followed: the camera waits where the robot goes next.
_MIN_STRETCH_S = 0.5
CAMERA_FOV_DEG = 40.0
#: Camera placements: (azimuth from the field's +x, deg; distance to the target, m; elevation, deg).
VIEWS: dict[str, tuple[float, float, float]] = {
    "three-quarter": (-55.0, 2.6, 14.0),
    "side": (-90.0, 2.8, 10.0),
}
#: Direction toward the sun: high, behind the camera's left shoulder (three-quarter view), so shadows show.
LIGHT_DIR = np.array([-0.45, -0.9, 0.9]) / np.linalg.norm([-0.45, -0.9, 0.9])
#: Where unused pooled bodies wait: far below the ground, past the far clipping plane.
_HIDDEN_POS = (0.0, 0.0, -1000.0)
_NEAR_M, _FAR_M = 0.05, 80.0
#: Shadows are computed every this many pixels and scaled up (they are soft anyway).
_SHADOW_STEP_PX = 4
_SHADOW_DARKNESS = 0.5
#: Shadow discs closer than this (m) are shaded together (max darkness, one screen box).
_SHADOW_CLUSTER_M = 0.5
#: Haze: ground farther than _FOG_START_M fades toward the horizon colour over _FOG_RANGE_M.
_FOG_START_M, _FOG_RANGE_M = 25.0, 60.0

RGB = tuple[int, int, int]
_GRASS_A: RGB = (62, 140, 58)
_GRASS_B: RGB = (70, 152, 64)
_SURROUND: RGB = (48, 110, 48)
_LINE: RGB = (238, 238, 238)
_SKY_TOP = np.array([92.0, 146.0, 214.0])
_SKY_HORIZON = np.array([196.0, 214.0, 230.0])
#: Field constants above this (m) are not believed (SimSpark's defaults are used instead).
_MAX_FIELD_M = 1000.0
_MAX_TEXTURE_PX = 4096


class VideoError(ValueError):
    """Bad input for a video: a missing or unreadable log, an unknown output type, a bad size or label list."""


# --- the field ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FieldSpec:
    """The field's dimensions, m: the log header's constants where it has them, SimSpark's otherwise."""

    length_m: float
    width_m: float
    goal_width_m: float
    goal_depth_m: float
    goal_height_m: float
    center_radius_m: float
    penalty_length_m: float
    penalty_width_m: float
    line_width_m: float = 0.06
    goal_bar_m: float = 0.04

    @classmethod
    def from_constants(cls, constants: Mapping[str, float]) -> FieldSpec:
        """From ``GameInfo.constants`` (FieldLength, FieldWidth, GoalWidth, ...); penalty areas are SimSpark's."""
        from nao import field as fld

        def get(name: str, default: float) -> float:
            value = float(constants.get(name, default))
            return value if math.isfinite(value) and 0 < value <= _MAX_FIELD_M else default

        goal_width = get("GoalWidth", fld.GOAL_WIDTH_M)
        return cls(
            length_m=get("FieldLength", fld.FIELD_LENGTH_M), width_m=get("FieldWidth", fld.FIELD_WIDTH_M),
            goal_width_m=goal_width, goal_depth_m=get("GoalDepth", fld.GOAL_DEPTH_M),
            goal_height_m=get("GoalHeight", fld.GOAL_HEIGHT_M),
            center_radius_m=get("FreeKickDistance", fld.CENTER_CIRCLE_RADIUS_M),
            penalty_length_m=fld.PENALTY_LENGTH_M, penalty_width_m=fld.PENALTY_WIDTH_M - fld.GOAL_WIDTH_M + goal_width,
        )

    def goal_frame_boxes(self) -> list[tuple[tuple[float, float, float], tuple[float, float, float]]]:
        """The white bars of both goals as ``(centre m, full extents m)`` boxes."""
        half_l, gw2, gh, gd, bar = self.length_m / 2, self.goal_width_m / 2, self.goal_height_m, self.goal_depth_m, \
            self.goal_bar_m
        boxes = []
        for sign in (-1.0, 1.0):
            front, back = sign * (half_l + bar / 2), sign * (half_l + gd)
            for y in (gw2 + bar / 2, -gw2 - bar / 2):
                boxes.append(((front, y, gh / 2), (bar, bar, gh)))  # post
                boxes.append(((back, y, gh / 2), (bar, bar, gh)))  # back post
                boxes.append(((sign * (half_l + gd / 2), y, gh), (gd, bar, bar)))  # top side bar
            boxes.append(((front, 0.0, gh + bar / 2), (bar, 2 * gw2 + 2 * bar, bar)))  # crossbar
            boxes.append(((back, 0.0, gh), (bar, 2 * gw2, bar)))  # back top bar
        return boxes


class FieldTexture:
    """The ground as a mip-mapped texture (Pillow images): grass stripes and white lines.

    Level ``k`` has ``texel_m * 2**k`` metres per texel; texel (u, v) of level 0 covers field
    x = ``x0_m + u * texel_m``, y = ``y1_m - v * texel_m`` (rows run toward -y).
    """

    def __init__(self, spec: FieldSpec, texel_m: float = 0.01, margin_m: float = 3.0, levels: int = 8) -> None:
        from PIL import Image, ImageDraw

        # A large field gets coarser texels: level 0 stays within _MAX_TEXTURE_PX on a side.
        texel_m = max(texel_m, (max(spec.length_m, spec.width_m) + 2 * margin_m) / _MAX_TEXTURE_PX)
        self.texel_m = texel_m
        self.x0_m = -spec.length_m / 2 - margin_m
        self.y1_m = spec.width_m / 2 + margin_m
        w = int(round((spec.length_m + 2 * margin_m) / texel_m))
        h = int(round((spec.width_m + 2 * margin_m) / texel_m))
        img = Image.new("RGB", (w, h), _SURROUND)
        draw = ImageDraw.Draw(img)

        def px(x_m: float, y_m: float) -> tuple[float, float]:
            return (x_m - self.x0_m) / texel_m, (self.y1_m - y_m) / texel_m

        half_l, half_w = spec.length_m / 2, spec.width_m / 2
        # Mowing stripes across the length, 1/20 of the field each: they show the camera moving.
        n = 20
        for k in range(n):
            xa, xb = -half_l + k * spec.length_m / n, -half_l + (k + 1) * spec.length_m / n
            draw.rectangle([px(xa, half_w), px(xb, -half_w)], fill=_GRASS_A if k % 2 == 0 else _GRASS_B)
        lw = max(1, int(round(spec.line_width_m / texel_m)))

        def line(xa: float, ya: float, xb: float, yb: float) -> None:
            draw.line([px(xa, ya), px(xb, yb)], fill=_LINE, width=lw)

        line(-half_l, half_w, half_l, half_w)
        line(-half_l, -half_w, half_l, -half_w)
        line(-half_l, -half_w, -half_l, half_w)
        line(half_l, -half_w, half_l, half_w)
        line(0.0, -half_w, 0.0, half_w)
        pw2 = spec.penalty_width_m / 2
        for sign in (-1.0, 1.0):
            front = sign * (half_l - spec.penalty_length_m)
            line(front, -pw2, front, pw2)
            line(front, pw2, sign * half_l, pw2)
            line(front, -pw2, sign * half_l, -pw2)
        r = spec.center_radius_m
        draw.ellipse([px(-r, r), px(r, -r)], outline=_LINE, width=lw)
        spot = 0.06
        draw.ellipse([px(-spot, spot), px(spot, -spot)], fill=_LINE)
        self.levels: list[Any] = [img]
        while len(self.levels) < levels and min(self.levels[-1].size) >= 8:
            self.levels.append(self.levels[-1].reduce(2))


@lru_cache(maxsize=4)
def field_texture(spec: FieldSpec) -> FieldTexture:
    """One texture per field (panels of the same field share it: level 0 is about 28 MB)."""
    return FieldTexture(spec)


# --- camera ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Camera:
    """A pinhole camera: eye and target, m (world frame, z up); vertical field of view, deg."""

    eye_m: np.ndarray  # (3,)
    target_m: np.ndarray  # (3,)
    fov_deg: float = CAMERA_FOV_DEG

    def basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(forward, right, up) unit vectors, as OpenGL's lookAt with the world's z up."""
        forward = self.target_m - self.eye_m
        forward = forward / np.linalg.norm(forward)
        right = np.cross(forward, (0.0, 0.0, 1.0))
        right = right / np.linalg.norm(right)
        return forward, right, np.cross(right, forward)

    def project(self, points_m: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates (N, 2) (x right, y down, pixel centres at +0.5) of world points (N, 3), m, and their
        depth along the view (N,), m (not > 0: behind the camera, coordinates meaningless)."""
        forward, right, up = self.basis()
        d = np.atleast_2d(np.asarray(points_m, dtype=float)) - self.eye_m
        depth = d @ forward
        tan_y = math.tan(math.radians(self.fov_deg) / 2)
        tan_x = tan_y * width / height
        safe = np.where(depth > 1e-9, depth, 1e-9)
        px = (d @ right / (safe * tan_x) + 1) * width / 2
        py = (1 - d @ up / (safe * tan_y)) * height / 2
        return np.stack([px, py], axis=1), depth


def camera_track(torso_m: np.ndarray, fps: float, view: str = "three-quarter",
                 smooth_s: float = CAMERA_SMOOTH_S) -> list[Camera]:
    """One camera per frame following ``torso_m`` (frames, 3), m; NaN rows (no robot) hold the nearest pose.

    The target is the torso's ground position smoothed with a centred Gaussian of ``smooth_s``
    (no lag, unlike a running filter), separately on each stretch between beams (jumps of more
    than ``JUMP_M``), at ``CAMERA_TARGET_Z_M``; the eye sits at the view's fixed offset from it.
    """
    azimuth_deg, distance_m, elevation_deg = VIEWS[view]
    n = len(torso_m)
    xy = np.asarray(torso_m, dtype=float)[:, :2].copy() if n else np.zeros((0, 2))
    known = np.all(np.isfinite(xy), axis=1)
    if not known.any():
        xy[:] = 0.0
    else:  # hold the nearest known position through gaps
        idx = np.where(known, np.arange(n), -1)
        idx = np.maximum.accumulate(idx)
        first = int(np.argmax(known))
        idx[idx < 0] = first
        xy = xy[idx]
    jumps = np.flatnonzero(np.linalg.norm(np.diff(xy, axis=0), axis=1) > JUMP_M) + 1
    # A robot shown briefly before its beam (a new robot's first frames): look where it is going.
    for a, b in reversed(list(zip(np.r_[0, jumps], jumps))):
        if (b - a) < _MIN_STRETCH_S * fps:
            xy[a:b] = xy[b]
    jumps = np.flatnonzero(np.linalg.norm(np.diff(xy, axis=0), axis=1) > JUMP_M) + 1
    sigma = max(smooth_s * fps, 1e-6)
    half = int(math.ceil(3 * sigma))
    kernel = np.exp(-0.5 * (np.arange(-half, half + 1) / sigma) ** 2)
    kernel /= kernel.sum()
    smooth = np.empty_like(xy)
    for a, b in zip(np.r_[0, jumps], np.r_[jumps, n]):
        seg = xy[a:b]
        padded = np.pad(seg, ((half, half), (0, 0)), mode="edge")
        smooth[a:b] = np.stack([np.convolve(padded[:, k], kernel, mode="valid") for k in range(2)], axis=1)
    az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
    offset = distance_m * np.array([math.cos(az) * math.cos(el), math.sin(az) * math.cos(el), math.sin(el)])
    cams = []
    for p in smooth:
        target = np.array([p[0], p[1], CAMERA_TARGET_Z_M])
        cams.append(Camera(target + offset, target))
    return cams


# --- one log as frames ----------------------------------------------------------------------------

#: A primitive to draw: (shape, size m, rgba) -- what a pooled pybullet body looks like.
LookKey = tuple[str, tuple[float, float, float], tuple[float, float, float, float]]


@dataclass
class Frame:
    """What one video frame of one log shows."""

    time_s: float  # since the log's first message
    parts: list[tuple[LookKey, np.ndarray]]  # (look, (4, 4) world pose of the primitive's centre)
    torso_m: np.ndarray | None  # followed robot's torso position (3,), m


@dataclass
class LogTrack:
    """A log sampled at the video's frame rate: what the first pass learnt (camera path, distances).

    The frames themselves are read again, one at a time, by :meth:`frames` (a long log never
    sits in memory as poses).
    """

    path: Path
    label: str
    fps: float
    field: FieldSpec
    n_frames: int  # frames up to the last one with a robot (an emptied field at the end is dropped)
    torso_m: np.ndarray  # (n_frames, 3) followed torso, m; NaN rows without a robot
    walked_m: np.ndarray  # (n_frames,) horizontal distance from where the robot was last placed, m
    cameras: list[Camera]

    def frames(self) -> Iterator[Frame]:
        """The :attr:`n_frames` frames, in order."""
        for k, (time_s, scene) in enumerate(_sampled_scenes(self.path, self.fps)):
            if k >= self.n_frames:
                return
            parts, torso = _frame_parts(scene)
            yield Frame(time_s, parts, torso)


def _frame_parts(scene: SceneState) -> tuple[list[tuple[LookKey, np.ndarray]], np.ndarray | None]:
    robots = scene.robots()
    parts = []
    for d in scene.drawables():
        robot_type = robots[d.robot].robot_type if d.robot is not None and d.robot < len(robots) else None
        look = look_for(d, robot_type)
        if look is None or look.rgba[3] < 0.99:  # TinyRenderer draws no translucency: skip markers
            continue
        key: LookKey = (look.shape, (round(float(look.size_m[0]), 5), round(float(look.size_m[1]), 5),
                                     round(float(look.size_m[2]), 5)),
                        (float(look.rgba[0]), float(look.rgba[1]), float(look.rgba[2]), float(look.rgba[3])))
        parts.append((key, d.world @ look.offset))
    torso = np.asarray(robots[0].torso_pos_m, dtype=float) if robots else None
    return parts, torso


def _sampled_scenes(path: Path, fps: float) -> Iterator[tuple[float, SceneState]]:
    """(log time s, scene) once per ``1 / fps`` s of log time: after message ``round(k * 25 / fps)``.

    The same SceneState is yielded each time, updated in place; read what you need before the next.
    """
    scene = SceneState()
    step = LOG_RATE_HZ / fps
    k = 0
    try:
        for j, message in enumerate(iter_game_log(path)):
            try:
                scene.apply(message)
            except SceneError as exc:
                raise VideoError(f"{path}, line {j + 1}: not a game log line ({exc})") from None
            while int(round(k * step)) <= j:
                yield j / LOG_RATE_HZ, scene
                k += 1
    except (OSError, EOFError, UnicodeError) as exc:
        raise VideoError(f"{path}: cannot read ({exc})") from None


def read_log(path: str | Path, fps: float, label: str | None = None, view: str = "three-quarter") -> LogTrack:
    """First pass over a game log: the followed torso per frame, hence the camera and the walked distance."""
    p = Path(path)
    if not p.is_file():
        raise VideoError(f"{p}: no such game log")
    torso: list[tuple[float, float, float]] = []
    constants: dict[str, float] = {}
    for _time_s, scene in _sampled_scenes(p, fps):
        robots = scene.robots()
        torso.append(robots[0].torso_pos_m if robots else (math.nan, math.nan, math.nan))
        constants = scene.game.constants
    if not torso:
        raise VideoError(f"{p}: empty game log")
    track = np.array(torso, dtype=float)
    # The frames after the last robot left (an agent that disconnected at the end) show an empty field.
    with_robot = np.flatnonzero(np.all(np.isfinite(track), axis=1))
    n = int(with_robot[-1]) + 1 if with_robot.size else len(track)
    track = track[:n]
    return LogTrack(p, label if label is not None else p.name, fps, FieldSpec.from_constants(constants), n,
                    track, walked_distance_m(track), camera_track(track, fps, view))


def walked_distance_m(torso_m: np.ndarray) -> np.ndarray:
    """Per frame, the torso's horizontal distance from where it stood after its last placement (beam), m.

    ``torso_m`` is (frames, 3) with NaN rows where there is no robot (distance 0 there).
    """
    out = np.zeros(len(torso_m))
    start: np.ndarray | None = None
    prev: np.ndarray | None = None
    for k, pos in enumerate(np.asarray(torso_m, dtype=float)):
        if not np.all(np.isfinite(pos)):
            start = prev = None
            continue
        if start is None or prev is None or np.linalg.norm(pos[:2] - prev[:2]) > JUMP_M:
            start = pos
        out[k] = float(np.linalg.norm(pos[:2] - start[:2]))
        prev = pos
    return out


# --- drawing ----------------------------------------------------------------------------------------


def _quat_xyzw(rot: np.ndarray) -> tuple[float, float, float, float]:
    """The unit quaternion of a (3, 3) rotation matrix (Shepperd's method)."""
    m = rot
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = ((m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s)
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(max(1.0 + m[0, 0] - m[1, 1] - m[2, 2], 1e-12))
        q = (0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s)
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(max(1.0 + m[1, 1] - m[0, 0] - m[2, 2], 1e-12))
        q = ((m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s)
    else:
        s = 2.0 * math.sqrt(max(1.0 + m[2, 2] - m[0, 0] - m[1, 1], 1e-12))
        q = ((m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s)
    n = math.sqrt(sum(v * v for v in q))
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


class PanelRenderer:
    """Draws frames of one log: robots and goals by pybullet's TinyRenderer over a numpy-shaded ground."""

    def __init__(self, width: int, height: int, field: FieldSpec) -> None:
        import pybullet as p

        self._p = p
        self.width, self.height = width, height
        self._client = p.connect(p.DIRECT)
        self._shapes: dict[LookKey, int] = {}
        self._pool: dict[LookKey, list[int]] = defaultdict(list)
        self._shown: dict[LookKey, int] = defaultdict(int)
        white = (0.95, 0.95, 0.95, 1.0)
        for center, size in field.goal_frame_boxes():
            body = self._new_body(("box", size, white))
            p.resetBasePositionAndOrientation(body, center, (0, 0, 0, 1), physicsClientId=self._client)
        self._texture = field_texture(field)
        self._tan_y = math.tan(math.radians(CAMERA_FOV_DEG) / 2)
        self._tan_x = self._tan_y * width / height
        self._proj = p.computeProjectionMatrixFOV(CAMERA_FOV_DEG, width / height, _NEAR_M, _FAR_M)
        self._pixel_rad = 2 * self._tan_y / height
        rows_up = 1 - 2 * (np.arange(height) + 0.5) / height  # > 0 above the image centre
        blend = np.clip(rows_up, 0, None)[:, None] / max(rows_up[0], 1e-6)
        self._sky = (_SKY_HORIZON + (_SKY_TOP - _SKY_HORIZON) * blend).astype(np.uint8)  # (height, 3)

    def close(self) -> None:
        try:
            self._p.disconnect(physicsClientId=self._client)
        except Exception:
            pass

    def _new_body(self, key: LookKey) -> int:
        p = self._p
        vis = self._shapes.get(key)
        if vis is None:
            shape, size, rgba = key
            kw: dict[str, Any] = {"rgbaColor": rgba, "specularColor": (0.15, 0.15, 0.15)}
            if shape == "box":
                vis = p.createVisualShape(p.GEOM_BOX, halfExtents=[s / 2 for s in size], physicsClientId=self._client,
                                          **kw)
            elif shape == "sphere":
                vis = p.createVisualShape(p.GEOM_SPHERE, radius=size[0], physicsClientId=self._client, **kw)
            elif shape in ("capsule", "cylinder"):
                geom = p.GEOM_CAPSULE if shape == "capsule" else p.GEOM_CYLINDER
                vis = p.createVisualShape(geom, radius=size[0], length=size[2], physicsClientId=self._client, **kw)
            else:
                raise VideoError(f"unknown look shape {shape!r}")
            self._shapes[key] = vis
        return p.createMultiBody(baseMass=0, baseCollisionShapeIndex=-1, baseVisualShapeIndex=vis,
                                 basePosition=_HIDDEN_POS, physicsClientId=self._client)

    def _pose_bodies(self, parts: Sequence[tuple[LookKey, np.ndarray]]) -> None:
        p = self._p
        by_key: dict[LookKey, list[np.ndarray]] = defaultdict(list)
        for key, pose in parts:
            by_key[key].append(pose)
        for key in set(by_key) | {k for k, n in self._shown.items() if n}:
            poses = by_key.get(key, [])
            pool = self._pool[key]
            while len(pool) < len(poses):
                pool.append(self._new_body(key))
            for body, pose in zip(pool, poses):
                p.resetBasePositionAndOrientation(body, pose[:3, 3].tolist(), _quat_xyzw(pose[:3, :3]),
                                                  physicsClientId=self._client)
            for body in pool[len(poses):self._shown[key]]:
                p.resetBasePositionAndOrientation(body, _HIDDEN_POS, (0, 0, 0, 1), physicsClientId=self._client)
            self._shown[key] = len(poses)

    def render(self, frame: Frame, camera: Camera) -> np.ndarray:
        """The frame as an (height, width, 3) uint8 RGB image."""
        p = self._p
        self._pose_bodies(frame.parts)
        view = p.computeViewMatrix(camera.eye_m.tolist(), camera.target_m.tolist(), [0, 0, 1])
        _w, _h, rgba, depth, _seg = p.getCameraImage(
            self.width, self.height, view, self._proj, renderer=p.ER_TINY_RENDERER,
            flags=p.ER_NO_SEGMENTATION_MASK, lightDirection=LIGHT_DIR.tolist(), lightColor=[1, 1, 1],
            lightAmbientCoeff=0.55, lightDiffuseCoeff=0.55, lightSpecularCoeff=0.15, shadow=0,
            physicsClientId=self._client)
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(self.height, self.width, 4)[..., :3]
        drawn = np.asarray(depth, dtype=np.float32).reshape(self.height, self.width) < 1.0
        image = self._ground(camera, frame.parts)
        image[drawn] = rgb[drawn]
        return image

    def _ground(self, camera: Camera, parts: Sequence[tuple[LookKey, np.ndarray]]) -> np.ndarray:
        """Sky and ground for every pixel, (height, width, 3) uint8, with blob shadows under the parts.

        The camera never rolls, so each pixel row sees the ground at one depth: rows are grouped
        into bands of one mip level and each band is one perspective warp of the texture
        (the ground plane maps to the screen by a homography), then fogged by its distance.
        """
        forward, right, up = camera.basis()
        eye = camera.eye_m
        w, h = self.width, self.height
        # The ray through pixel (x, y) (pixel units, x right, y down) is ray_x * x + ray_y * y + ray_0.
        ray_x = (2 * self._tan_x / w) * right
        ray_y = -(2 * self._tan_y / h) * up
        ray_0 = forward - self._tan_x * right + self._tan_y * up
        rows = np.arange(h) + 0.5
        centre = ray_0[None, :] + ray_x[None, :] * (w / 2) + ray_y[None, :] * rows[:, None]  # (h, 3)
        dz = centre[:, 2]
        ground_row = dz < -1e-6
        t = np.where(ground_row, eye[2] / np.where(ground_row, -dz, 1.0), np.inf)
        norm = np.linalg.norm(centre, axis=1)
        dist = t * norm
        ground_row &= dist < _FAR_M
        image = np.repeat(self._sky[:, None, :], w, axis=1)
        if ground_row.any():
            tex = self._texture
            # Pixel footprint on the ground: across (dist * pixel angle) and along the view (/ sin grazing);
            # their geometric mean picks the mip level (sharp near, no shimmer far).
            across = dist * self._pixel_rad
            along = across * norm / np.maximum(-dz, 1e-3)
            level = np.clip(np.round(np.log2(np.sqrt(across * along) / tex.texel_m)), 0,
                            len(tex.levels) - 1).astype(int)
            level[~ground_row] = -1
            starts = np.flatnonzero(np.diff(np.r_[-2, level]) != 0)
            for a, b in zip(starts, np.r_[starts[1:], h]):
                k = int(level[a])
                if k < 0:
                    continue
                band = self._warp(tex, k, eye, ray_x, ray_y, ray_0 + ray_y * a, b - a)
                fog = np.clip((dist[a:b] - _FOG_START_M) / _FOG_RANGE_M, 0.0, 0.75)
                if fog.max() > 0:  # far rows fade into the horizon's haze
                    fog = fog[:, None, None]
                    band = (band.astype(np.float32) * (1 - fog) + _SKY_HORIZON * fog).astype(np.uint8)
                image[a:b] = band
        self._shade_shadows(image, camera, ray_x, ray_y, ray_0, parts)
        return image

    def _warp(self, tex: FieldTexture, k: int, eye: np.ndarray, ray_x: np.ndarray, ray_y: np.ndarray,
              ray_0: np.ndarray, rows: int) -> np.ndarray:
        """``rows`` pixel rows of ground from texture level ``k``; ``ray_0`` is the band's first row's."""
        from PIL import Image

        # Ground point of ray R: (eye_xy * R_z - eye_z * R_xy) / R_z; texture u, v are affine in it.
        scale = 1.0 / (tex.texel_m * (1 << k))
        coef = []
        den = np.array([ray_x[2], ray_y[2], ray_0[2]])
        for axis in (0, 1):
            num = np.array([eye[axis] * r[2] - eye[2] * r[axis] for r in (ray_x, ray_y, ray_0)])
            coef.append((num - tex.x0_m * den) * scale if axis == 0 else (tex.y1_m * den - num) * scale)
        data = (*(coef[0] / den[2]), *(coef[1] / den[2]), den[0] / den[2], den[1] / den[2])
        band = tex.levels[k].transform((self.width, rows), Image.Transform.PERSPECTIVE, data, resample=Image.Resampling.BILINEAR,
                                       fillcolor=_SURROUND)
        return np.asarray(band)

    def _shade_shadows(self, image: np.ndarray, camera: Camera, ray_x: np.ndarray, ray_y: np.ndarray,
                       ray_0: np.ndarray, parts: Sequence[tuple[LookKey, np.ndarray]]) -> None:
        """Darken the ground under each part: a soft disc at its centre cast along ``LIGHT_DIR`` onto z = 0."""
        discs = []
        for (shape, size, _rgba), pose in parts:
            c = pose[:3, 3]
            if not -1.0 < c[2] < 3.0:
                continue
            radius = 0.5 * max(size) if shape == "box" else (size[0] if shape == "sphere" else size[0] + size[2] / 3)
            if radius < 0.015:
                continue
            s = c[2] / LIGHT_DIR[2]
            discs.append((c[0] - s * LIGHT_DIR[0], c[1] - s * LIGHT_DIR[1], radius * 1.1))
        for group in _clusters(np.array(discs).reshape(-1, 3), _SHADOW_CLUSTER_M):
            self._shade_disc_group(image, camera, ray_x, ray_y, ray_0, group)

    def _shade_disc_group(self, image: np.ndarray, camera: Camera, ray_x: np.ndarray, ray_y: np.ndarray,
                          ray_0: np.ndarray, d: np.ndarray) -> None:
        """Shadow discs (N, 3: ground x, y, radius, m) close together, in the one screen box around them."""
        from PIL import Image

        reach = 2 * float(d[:, 2].max())
        corners = np.array([[x, y, 0.0] for x in (d[:, 0].min() - reach, d[:, 0].max() + reach)
                            for y in (d[:, 1].min() - reach, d[:, 1].max() + reach)])
        box = self._screen_box(camera, corners)
        if box is None:
            return
        c0, c1, r0, r1 = box
        # Soft shadows: computed on a coarse grid, then scaled up smoothly.
        step = _SHADOW_STEP_PX
        xs = np.arange(c0, c1, step) + step / 2
        ys = np.arange(r0, r1, step) + step / 2
        rays = ray_0[None, None, :] + xs[None, :, None] * ray_x + ys[:, None, None] * ray_y
        dz = rays[..., 2]
        hit = dz < -1e-6
        t = np.where(hit, camera.eye_m[2] / np.where(hit, -dz, 1.0), 0.0)
        gx = camera.eye_m[0] + t * rays[..., 0]
        gy = camera.eye_m[1] + t * rays[..., 1]
        dark = np.zeros(gx.shape, dtype=np.float32)
        for cx, cy, r in d:
            q = ((gx - cx) ** 2 + (gy - cy) ** 2) / (r * r)
            np.maximum(dark, np.exp(-q * q), out=dark)
        dark[~hit] = 0.0
        if step > 1:
            dark = np.asarray(Image.fromarray(dark, mode="F").resize((c1 - c0, r1 - r0), Image.Resampling.BILINEAR))
        rr, cc = np.nonzero(dark > 0.01)
        shade = 1.0 - _SHADOW_DARKNESS * dark[rr, cc]
        rr += r0
        cc += c0
        image[rr, cc] = (image[rr, cc] * shade[:, None]).astype(np.uint8)

    def _screen_box(self, camera: Camera, points_m: np.ndarray) -> tuple[int, int, int, int] | None:
        """Pixel bounds (col0, col1, row0, row1) of world points (N, 3), clipped; None if off screen."""
        pix, depth = camera.project(points_m, self.width, self.height)
        if np.all(depth <= _NEAR_M):
            return None  # behind the camera
        if np.any(depth <= _NEAR_M):
            return 0, self.width, 0, self.height
        c0, c1 = max(0, int(pix[:, 0].min())), min(self.width, int(math.ceil(pix[:, 0].max())))
        r0, r1 = max(0, int(pix[:, 1].min())), min(self.height, int(math.ceil(pix[:, 1].max())))
        if c0 >= c1 or r0 >= r1:
            return None
        return c0, c1, r0, r1


def _clusters(points: np.ndarray, link_m: float) -> list[np.ndarray]:
    """Rows of ``points`` (N, >= 2; x, y first) grouped so that each row lies within ``link_m`` of another in
    its group (single linkage, greedy): one group per robot, one for the ball."""
    groups: list[list[int]] = []
    for k, p in enumerate(points):
        near = [g for g in groups if np.min(np.hypot(*(points[g, :2] - p[:2]).T)) <= link_m]
        merged = [k] + [i for g in near for i in g]
        groups = [g for g in groups if g not in near] + [merged]
    return [points[sorted(g)] for g in groups]


def draw_caption(image: np.ndarray, lines: Sequence[str], font_px: int) -> np.ndarray:
    """``lines`` in white on a darkened band at the panel's top left; returns the image (uint8 RGB)."""
    from PIL import Image, ImageDraw, ImageFont

    font = ImageFont.load_default(size=font_px)
    pad = max(3, font_px // 3)
    widths = [font.getbbox(s)[2] for s in lines]
    band_h = pad + len(lines) * (font_px + pad)
    band_w = min(image.shape[1], max(widths) + 2 * pad)
    image[:band_h, :band_w] = (image[:band_h, :band_w] * 0.4).astype(np.uint8)
    pil = Image.fromarray(image)
    draw = ImageDraw.Draw(pil)
    for k, text in enumerate(lines):
        draw.text((pad, pad + k * (font_px + pad)), text, fill=(255, 255, 255), font=font)
    return np.asarray(pil)


# --- encoding -------------------------------------------------------------------------------------


class _Mp4Writer:
    """H.264, yuv420p, through the ffmpeg binary of the imageio-ffmpeg wheel."""

    def __init__(self, path: Path, size: tuple[int, int], fps: float) -> None:
        import imageio_ffmpeg

        self._gen = imageio_ffmpeg.write_frames(
            str(path), size, fps=fps, codec="libx264", pix_fmt_in="rgb24", pix_fmt_out="yuv420p", quality=None,
            macro_block_size=2, output_params=["-crf", "23", "-preset", "veryfast", "-movflags", "+faststart"])
        self._gen.send(None)

    def add(self, frame: np.ndarray) -> None:
        self._gen.send(np.ascontiguousarray(frame))

    def close(self) -> None:
        self._gen.close()


class _GifWriter:
    """An animated GIF by Pillow (adaptive palette per frame; loops forever)."""

    def __init__(self, path: Path, size: tuple[int, int], fps: float) -> None:
        self._path, self._fps = path, fps
        self._frames: list[Any] = []

    def add(self, frame: np.ndarray) -> None:
        from PIL import Image

        self._frames.append(Image.fromarray(frame).quantize(colors=128, method=Image.Quantize.FASTOCTREE))

    def close(self) -> None:
        if self._frames:
            # GIF delays are in 10 ms steps.
            self._frames[0].save(self._path, save_all=True, append_images=self._frames[1:], loop=0,
                                 duration=max(20, int(round(100 / self._fps)) * 10), optimize=False)
        self._frames.clear()


WRITERS: dict[str, Callable[[Path, tuple[int, int], float], Any]] = {".mp4": _Mp4Writer, ".gif": _GifWriter}


# --- the video ------------------------------------------------------------------------------------


@dataclass
class VideoStats:
    """What :func:`render_video` wrote and how long it took (wall-clock seconds)."""

    path: Path
    frames: int
    fps: float
    size: tuple[int, int]
    duration_s: float
    scan_s: float  # the first pass over the logs
    render_s: float
    total_s: float
    bytes: int

    @property
    def frames_per_s(self) -> float:
        """Frames rendered and encoded per wall-clock second (after the first pass over the logs)."""
        return self.frames / self.render_s if self.render_s > 0 else math.inf

    def summary(self) -> str:
        return (f"wrote {self.path}: {self.frames} frames, {self.size[0]}x{self.size[1]} at {self.fps:g} fps "
                f"({self.duration_s:.1f} s), {self.bytes / 1e6:.2f} MB; logs scanned in {self.scan_s:.1f} s, "
                f"rendered {self.render_s:.1f} s ({self.frames_per_s:.1f} frames/s)")


def parse_size(text: str) -> tuple[int, int]:
    """``"960x540"`` -> (960, 540); both even (yuv420p) and at least 64."""
    try:
        w_text, h_text = text.lower().split("x")
        w, h = int(w_text), int(h_text)
    except ValueError:
        raise VideoError(f"size must be WIDTHxHEIGHT, e.g. 960x540, got {text!r}") from None
    if w < 64 or h < 64 or w > 3840 or h > 2160 or w % 2 or h % 2:
        raise VideoError(f"size {w}x{h}: width and height must be even numbers from 64x64 to 3840x2160")
    return w, h


def _panel_widths(width: int, panels: int) -> list[int]:
    base = (width // panels) & ~1
    return [base] * (panels - 1) + [width - base * (panels - 1)]


def render_video(logs: Sequence[str | Path], out: str | Path, *, labels: Sequence[str] | None = None,
                 fps: float = DEFAULT_FPS, size: tuple[int, int] = DEFAULT_SIZE, view: str = "three-quarter",
                 progress: Callable[[int, int], None] | None = None) -> VideoStats:
    """Render ``logs`` side by side (one panel each, in step) into ``out`` (``.mp4`` or ``.gif``).

    ``size`` is the whole frame's (width, height) in pixels; ``fps`` at most 25 (the log rate; a
    lower rate skips messages). ``labels``: one caption per log (default: the file names).
    Raises :class:`VideoError` for bad input; a partly written file is removed.
    """
    t0 = time.perf_counter()
    out_path = Path(out)
    writer_cls = WRITERS.get(out_path.suffix.lower())
    if writer_cls is None:
        raise VideoError(f"{out_path}: the output must end in {' or '.join(WRITERS)}")
    if not 1 <= len(logs) <= MAX_PANELS:
        raise VideoError(f"give 1 to {MAX_PANELS} game logs, got {len(logs)}")
    if labels is not None and len(labels) != len(logs):
        raise VideoError(f"{len(labels)} labels for {len(logs)} logs")
    if not (math.isfinite(fps) and 0.5 <= fps <= LOG_RATE_HZ):
        raise VideoError(f"fps must be between 0.5 and {LOG_RATE_HZ:g} (the log rate), got {fps:g}")
    if view not in VIEWS:
        raise VideoError(f"view must be one of {', '.join(VIEWS)}, got {view!r}")
    width, height = size
    widths = _panel_widths(width, len(logs))
    if min(widths) < 32:
        raise VideoError(f"{width} px is too narrow for {len(logs)} panels")
    tracks = [read_log(path, fps, labels[k] if labels else None, view) for k, path in enumerate(logs)]
    t_read = time.perf_counter()
    n_frames = max(t.n_frames for t in tracks)
    font_px = max(10, height // 24)
    renderers: list[PanelRenderer] = []
    writer: Any = None
    streams = [t.frames() for t in tracks]
    shown: list[Frame | None] = [None] * len(tracks)
    ok = False
    try:
        renderers = [PanelRenderer(w, height, t.field) for w, t in zip(widths, tracks)]
        out_path.parent.mkdir(parents=True, exist_ok=True)
        writer = writer_cls(out_path, (width, height), fps)
        for k in range(n_frames):
            panels = []
            for i, (track, renderer) in enumerate(zip(tracks, renderers)):
                if k < track.n_frames:  # a shorter log holds its last frame
                    shown[i] = next(streams[i], shown[i])  # (a log cut short since the first pass: hold too)
                frame = shown[i]
                if frame is None:
                    raise VideoError(f"{track.path}: the log changed while it was read")
                j = min(k, track.n_frames - 1)
                image = renderer.render(frame, track.cameras[j])
                ended = " (end)" if k >= track.n_frames else ""
                panels.append(draw_caption(image, [track.label, f"t {frame.time_s:.1f} s{ended}",
                                                   f"walked {track.walked_m[j]:.2f} m"], font_px))
            frame_rgb = np.concatenate(panels, axis=1) if len(panels) > 1 else panels[0]
            if len(panels) > 1:  # a thin dark seam between panels
                x = 0
                for w in widths[:-1]:
                    x += w
                    frame_rgb[:, x - 1:x + 1] = 20
            writer.add(frame_rgb)
            if progress is not None:
                progress(k + 1, n_frames)
        writer.close()
        ok = True
    finally:
        for r in renderers:
            r.close()
        if not ok:
            try:
                if writer is not None:
                    writer.close()
            except Exception:
                pass
            out_path.unlink(missing_ok=True)
    t_end = time.perf_counter()
    return VideoStats(out_path, n_frames, fps, (width, height), n_frames / fps, t_read - t0, t_end - t_read,
                      t_end - t0, out_path.stat().st_size)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m viewer.video", description=__doc__.split("\n\n")[0])
    ap.add_argument("logs", nargs="+", metavar="LOG", help=f"game log files (.gz/.bz2 too), 1 to {MAX_PANELS}")
    ap.add_argument("--out", required=True, metavar="FILE", help="output video: .mp4 (H.264) or .gif")
    ap.add_argument("--labels", nargs="+", metavar="LABEL", help="one caption per log (default: file names)")
    ap.add_argument("--fps", type=float, default=DEFAULT_FPS,
                    help=f"frames per second of log time, at most {LOG_RATE_HZ:g} (default %(default)g)")
    ap.add_argument("--size", default=f"{DEFAULT_SIZE[0]}x{DEFAULT_SIZE[1]}",
                    help="whole frame WIDTHxHEIGHT in pixels, panels side by side (default %(default)s)")
    ap.add_argument("--view", choices=tuple(VIEWS), default="three-quarter", help="camera (default %(default)s)")
    return ap


def _progress_printer(stream: Any) -> Callable[[int, int], None]:
    def show(done: int, total: int) -> None:
        if done == total or done % 50 == 0:
            print(f"\rframe {done}/{total}", end="\n" if done == total else "", file=stream, flush=True)
    return show


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        stats = render_video(args.logs, args.out, labels=args.labels, fps=args.fps, size=parse_size(args.size),
                             view=args.view, progress=_progress_printer(sys.stderr) if sys.stderr.isatty() else None)
    except VideoError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(stats.summary())
    return 0


def read_video_frames(path: str | Path) -> Iterator[np.ndarray]:
    """Frames (height, width, 3) uint8 of a video file, read back through imageio-ffmpeg (tests, checks)."""
    import imageio_ffmpeg

    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    w, h = meta["size"]
    for raw in reader:
        yield np.frombuffer(raw, dtype=np.uint8).reshape(h, w, 3)


if __name__ == "__main__":
    sys.exit(main())
