"""The JSON messages between the viewer bridge (``viewer/web.py``) and the page (``viewer/static``).

Bridge -> page, one JSON object per websocket text message, told apart by ``type``:

- ``hello``: ``{"type": "hello", "source": "live"|"log", "name": str, "duration_s": float|null,
  "frames": int|null}`` -- first message on every connection (``duration_s``/``frames`` for a log).
- ``status``: ``{"type": "status", "connected": bool, "detail": str}`` -- live only: whether the
  bridge is connected to the gaitforge server's monitor port.
- ``scene``: ``{"type": "scene", "scene": int, "field": {constant: value}, "parts": [part..]}`` with
  ``part = {"shape": "box"|"sphere"|"capsule"|"cylinder", "size": [3 floats, m], "rgba": [4 floats],
  "robot": int|null, "transparent": bool}`` (sizes as :class:`viewer.looks.Look` states them). Sent
  whenever what is drawn changes (robots join or leave, a full state replaced the tree) and first of
  all to a page that joins late. ``field`` holds the header's numeric constants (FieldLength, ...).
- ``frame``: ``{"type": "frame", "scene": int, "m": [12 floats per part], "robots": [robot..],
  "ball": [x, y, z]|null, "game": {...}, "replay": {...}?}``. ``m`` is each part's world matrix
  times its look offset, the top three rows column by column: ``m[12 * k + 3 * c + r]`` is row ``r``
  (0..2), column ``c`` (0..3) of part ``k``'s 4x4 matrix (column 3: position, metres), parts in the
  order of the scene's ``parts``. ``robot = {"index", "side", "unum",
  "type", "torso": [x, y, z], "yaw_deg"}``. ``game = {"time_s", "play_mode", "half", "score_left",
  "score_right", "team_left", "team_right"}``. Replay frames add ``replay = {"t_s", "duration_s",
  "index", "frames", "playing", "speed"}`` (``t_s``: seconds since the log's first line).
- ``error``: ``{"type": "error", "message": str}`` -- a page command was refused.

Page -> bridge: commands, a fixed whitelist parsed by :func:`parse_command`: ``{"cmd": "play"}``,
``{"cmd": "pause"}``, ``{"cmd": "seek", "t_s": float}``, ``{"cmd": "speed", "x": float}``. Nothing
else is accepted; a live stream refuses all of them.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from viewer.looks import look_for
from viewer.scene import SceneState

#: Decimals kept of matrix elements and positions (0.1 mm; rotations to 1e-4).
DECIMALS = 4
#: Largest command text the bridge reads from a page, bytes.
MAX_COMMAND_BYTES = 512
#: Allowed playback speeds, x real time.
MIN_SPEED, MAX_SPEED = 0.05, 32.0
#: Header constants a page needs to draw the field (SimSpark's names, metres).
FIELD_CONSTANTS = ("FieldLength", "FieldWidth", "GoalWidth", "GoalDepth", "GoalHeight", "BorderSize",
                   "FreeKickDistance", "BallRadius")


class CommandError(ValueError):
    """A page command that is not on the whitelist or has a bad argument."""


@dataclass(frozen=True)
class Command:
    """A page command: ``name`` in ``play|pause|seek|speed``; ``value`` seconds (seek) or x real time (speed)."""

    name: str
    value: float | None = None


def parse_command(text: str | bytes) -> Command:
    """Read one page command; raise :class:`CommandError` for anything off the whitelist."""
    if isinstance(text, bytes):
        raise CommandError("commands are JSON text messages")
    if len(text) > MAX_COMMAND_BYTES:
        raise CommandError(f"command longer than {MAX_COMMAND_BYTES} bytes")
    try:
        doc = json.loads(text)
    except ValueError:
        raise CommandError("command is not JSON") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("cmd"), str):
        raise CommandError('a command is an object {"cmd": ...}')
    name = doc["cmd"]
    if name in ("play", "pause"):
        return Command(name)
    if name == "seek":
        return Command(name, _number(doc.get("t_s"), "seek t_s", 0.0, 1e7))
    if name == "speed":
        return Command(name, _number(doc.get("x"), "speed x", MIN_SPEED, MAX_SPEED))
    raise CommandError(f"unknown command {name[:20]!r} (play, pause, seek, speed)")


def _number(value: Any, what: str, low: float, high: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise CommandError(f"{what} must be a finite number")
    if not low <= value <= high:
        raise CommandError(f"{what} must be in [{low:g}, {high:g}], got {value:g}")
    return float(value)


def error_message(text: str) -> str:
    return json.dumps({"type": "error", "message": text})


def status_message(connected: bool, detail: str) -> str:
    return json.dumps({"type": "status", "connected": connected, "detail": detail})


def hello_message(source: str, name: str, duration_s: float | None = None, frames: int | None = None) -> str:
    return json.dumps({"type": "hello", "source": source, "name": name, "duration_s": duration_s, "frames": frames})


@dataclass(frozen=True)
class SceneDesc:
    """What is drawn: one entry per part, and the field constants. Equal descs draw the same scene."""

    parts: tuple[tuple[str, tuple[float, ...], tuple[float, ...], int | None, bool], ...]
    field: tuple[tuple[str, float], ...]

    def to_json(self, scene_id: int) -> str:
        parts = [{"shape": shape, "size": list(size), "rgba": list(rgba), "robot": robot, "transparent": transparent}
                 for shape, size, rgba, robot, transparent in self.parts]
        return json.dumps({"type": "scene", "scene": scene_id, "field": dict(self.field), "parts": parts},
                          separators=(",", ":"))


@dataclass(frozen=True)
class FrameData:
    """One moment of the scene: ``matrices`` ``(parts, 12)`` float32 (see the module docstring), and the
    frame's other fields already as JSON text (``rest_json``: ``"robots":..,"ball":..,"game":..``), which
    keeps a replay's frames small (about 1.5 KB a robot)."""

    matrices: np.ndarray
    rest_json: str

    def to_json(self, scene_id: int, replay: dict[str, Any] | None = None) -> str:
        m = json.dumps(np.round(self.matrices.astype(np.float64), DECIMALS).ravel().tolist(), separators=(",", ":"))
        extra = "" if replay is None else ',"replay":' + json.dumps(replay, separators=(",", ":"))
        return f'{{"type":"frame","scene":{scene_id:d},"m":{m},{self.rest_json}{extra}}}'

    @property
    def robots(self) -> list[dict[str, Any]]:
        return json.loads("{" + self.rest_json + "}")["robots"]


def _r(value: float) -> float:
    return round(float(value), DECIMALS)


def encode_state(state: SceneState) -> tuple[SceneDesc, FrameData]:
    """The scene description and the frame of ``state`` as it is now (it must have a scene)."""
    robots = state.robots()
    types = [r.robot_type for r in robots]
    parts = []
    matrices = []
    for d in state.drawables():
        look = look_for(d, types[d.robot] if d.robot is not None else None)
        if look is None:
            continue
        parts.append((look.shape, tuple(_r(v) for v in look.size_m), tuple(_r(v) for v in look.rgba), d.robot,
                      bool(d.transparent or look.rgba[3] < 1.0)))
        matrices.append(d.world @ look.offset)
    if matrices:
        # Rows 0..2 of each 4x4, column by column: transpose, then keep 3 of every 4 values.
        packed = np.stack(matrices)[:, :3, :].transpose(0, 2, 1).reshape(len(matrices), 12).astype(np.float32)
    else:
        packed = np.zeros((0, 12), dtype=np.float32)
    constants = state.game.constants
    field = tuple((k, float(constants[k])) for k in FIELD_CONSTANTS if k in constants)
    game = state.game
    rest = {
        "robots": [{"index": r.index, "side": r.side, "unum": r.unum, "type": r.robot_type,
                    "torso": [_r(v) for v in r.torso_pos_m], "yaw_deg": round(r.torso_yaw_deg, 2)} for r in robots],
        "ball": [_r(v) for v in state.ball_pos_m] if state.ball_pos_m is not None else None,
        "game": {"time_s": _r(game.time_s), "play_mode": game.play_mode, "half": game.half,
                 "score_left": game.score_left, "score_right": game.score_right,
                 "team_left": game.team_left, "team_right": game.team_right},
    }
    return SceneDesc(tuple(parts), field), FrameData(packed, json.dumps(rest, separators=(",", ":"))[1:-1])
