"""One tolerant parser for everything a SimSpark-compatible server sends to an agent.

:func:`parse_perception` turns one perception frame (the payload of one
length-prefixed message, see ``protocol.md``) into a typed :class:`Perception`.
It never raises on bad input: what it cannot read is left at its default
(``None``, NaN or absent from a dict) and described in ``Perception.errors``,
so an agent logs it and keeps going. Real servers send ``nan``, ``-0.00``,
extra fields (SPL's ``k``/``ti`` in ``GS``), predicates a client does not know
(``AgentState``), and truncated frames; all of these are handled.

Units are the wire's: seconds, degrees, deg/s, m/s^2, metres, newtons.
Vectors are ``numpy`` float arrays of shape ``(3,)`` unless stated otherwise.
The S-expression reader is :func:`simwire.parse_sexp_tolerant`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from simwire import format_sexp, parse_sexp_tolerant
from simwire.sexp import SExp

_NAN3 = (math.nan, math.nan, math.nan)


def _nan3() -> np.ndarray:
    return np.array(_NAN3)


@dataclass
class GameState:
    """The ``GS`` predicate. ``unum``/``team`` are set only in the first GS after init."""

    unum: int | None = None
    team: str | None = None  # "left" or "right"
    score_left: int | None = None
    score_right: int | None = None
    game_time_s: float | None = None
    play_mode: str | None = None
    #: Fields beyond SimSpark UP's (e.g. SPL's ``k`` and ``ti``), raw atoms/lists by name.
    extra: dict[str, list[SExp]] = field(default_factory=dict)


@dataclass
class FootPressure:
    """One ``FRP`` reading: only sent while that foot (or toe) touches something."""

    #: Force-weighted mean contact point in the foot body frame, relative to its centre, m, shape (3,).
    center_m: np.ndarray
    #: Sum of the contact forces in the foot body frame, N, shape (3,); z > 0 when standing on it.
    force_n: np.ndarray


@dataclass
class SeenPlayer:
    """A ``(P (team T) (id N) (part (pol d h v)) ...)`` entry of ``See``; may be the observer itself."""

    team: str | None
    unum: int | None
    #: Body part name (head, rlowerarm, llowerarm, rfoot, lfoot) -> polar (distance_m, h_deg, v_deg), shape (3,).
    parts_pol: dict[str, np.ndarray] = field(default_factory=dict)


@dataclass
class Vision:
    """The ``See`` predicate, in the head frame, as raw polar data (no localization here).

    Polar triples are ``(distance_m, horizontal_deg, vertical_deg)``; horizontal is
    positive to the left, vertical positive up.
    """

    #: Static objects by name: flags F1L..F2R, goal posts G1L..G2R, ball "B"; polar, shape (3,).
    objects_pol: dict[str, np.ndarray] = field(default_factory=dict)
    players: list[SeenPlayer] = field(default_factory=list)
    #: Field line segments, each polar endpoints of shape (2, 3); entries may hold NaN.
    lines_pol: list[np.ndarray] = field(default_factory=list)
    #: Training switches: head position in the team frame (m), head yaw (deg), ball position (m).
    mypos_m: np.ndarray | None = None
    myorien_deg: float | None = None
    ballpos_m: np.ndarray | None = None
    #: Entries of ``See`` this parser does not know, raw.
    unknown: list[SExp] = field(default_factory=list)

    @property
    def ball_pol(self) -> np.ndarray | None:
        return self.objects_pol.get("B")


@dataclass
class HeardMessage:
    """``(hear TEAM TIME self|DIR MSG)``; TEAM is missing on old (0.6.x) servers."""

    team: str | None
    game_time_s: float
    #: Direction of the speaker in degrees (listener's team frame), or None for "self".
    direction_deg: float | None
    message: str

    @property
    def is_self(self) -> bool:
        return self.direction_deg is None


@dataclass
class GroundTruth:
    """gaitforge's ``GT`` extension perceptor (server ``--ground-truth``), field frame.

    Every field may be missing from a given server build; missing ones are ``None``.
    See ``protocol.md`` for its exact form.
    """

    torso_pos_m: np.ndarray | None = None  # (3,)
    #: Torso orientation as a unit quaternion (qx, qy, qz, qw), shape (4,).
    torso_quat_xyzw: np.ndarray | None = None
    torso_vel_mps: np.ndarray | None = None  # (3,)
    com_m: np.ndarray | None = None  # (3,)
    left_foot_m: np.ndarray | None = None  # (3,)
    right_foot_m: np.ndarray | None = None  # (3,)
    #: Every sub-list by name as floats, including ones not given a typed field above.
    fields: dict[str, np.ndarray] = field(default_factory=dict)


@dataclass
class Perception:
    """Everything one server message told the agent.

    Absent perceptors keep their defaults: ``time_s`` None, ``gyro_dps``/``acc_mps2``
    NaN, ``vision`` None on non-vision cycles, feet missing from ``foot_pressure``
    while in the air.
    """

    time_s: float | None = None
    game_state: GameState | None = None
    gyro_dps: np.ndarray = field(default_factory=_nan3)  # torso frame, deg/s, (3,)
    acc_mps2: np.ndarray = field(default_factory=_nan3)  # torso frame, proper acceleration, m/s^2, (3,)
    #: HJ perceptor name (hj1, raj1, .., llj6[, llj7]) -> hinge angle, deg.
    joint_deg: dict[str, float] = field(default_factory=dict)
    #: UJ perceptor name -> (ax1_deg, ax2_deg); the Nao has none.
    universal_joint_deg: dict[str, tuple[float, float]] = field(default_factory=dict)
    #: FRP name (lf, rf, lf1, rf1) -> reading.
    foot_pressure: dict[str, FootPressure] = field(default_factory=dict)
    vision: Vision | None = None
    heard: list[HeardMessage] = field(default_factory=list)
    ground_truth: GroundTruth | None = None
    #: Top-level predicates this parser does not know (e.g. ``AgentState``), raw, by name.
    unknown: dict[str, list[list[SExp]]] = field(default_factory=dict)
    #: Human-readable descriptions of everything that could not be read.
    errors: list[str] = field(default_factory=list)

    def joint_array_deg(self, names: tuple[str, ...] | list[str]) -> np.ndarray:
        """Joint angles in the order of ``names``, deg, shape (len(names),); NaN where missing."""
        return np.array([self.joint_deg.get(n, math.nan) for n in names])

    def foot_force_n(self, name: str) -> float:
        """Vertical (foot-frame z) force on FRP ``name`` in N; 0 when it reported no contact."""
        fp = self.foot_pressure.get(name)
        return 0.0 if fp is None else float(fp.force_n[2])


class _Reader:
    """Number and field conversion that records problems instead of raising."""

    def __init__(self, errors: list[str]) -> None:
        self.errors = errors

    def number(self, atom: Any, where: str) -> float:
        """A float from an atom; NaN (and an error entry) if it is not a number. ``nan`` is legal."""
        if isinstance(atom, str):
            try:
                return float(atom)
            except ValueError:
                pass
        self.errors.append(f"{where}: not a number: {_short(atom)}")
        return math.nan

    def integer(self, atom: Any, where: str) -> int | None:
        if isinstance(atom, str):
            try:
                return int(atom)
            except ValueError:
                try:
                    value = float(atom)
                    if value.is_integer():
                        return int(value)
                except ValueError:
                    pass
        self.errors.append(f"{where}: not an integer: {_short(atom)}")
        return None

    def vector(self, args: list[SExp], size: int, where: str) -> np.ndarray | None:
        """``size`` floats from ``args``; None (and an error) if there are too few."""
        if len(args) < size:
            self.errors.append(f"{where}: expected {size} numbers, got {len(args)}")
            return None
        if len(args) > size:
            self.errors.append(f"{where}: {len(args) - size} extra values ignored")
        return np.array([self.number(a, where) for a in args[:size]])

    def atom(self, args: list[SExp], where: str) -> str | None:
        if args and isinstance(args[0], str):
            return args[0]
        self.errors.append(f"{where}: missing name")
        return None


def _short(expr: Any, limit: int = 60) -> str:
    text = format_sexp(expr) if isinstance(expr, (str, list)) else repr(expr)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _sublists(expr: list[SExp]) -> dict[str, list[SExp]]:
    """``(X (a 1) (b 2 3))`` -> ``{"a": ["1"], "b": ["2", "3"]}``; the first occurrence of a name wins."""
    out: dict[str, list[SExp]] = {}
    for item in expr[1:]:
        if isinstance(item, list) and item and isinstance(item[0], str) and item[0] not in out:
            out[item[0]] = item[1:]
    return out


def parse_perception(payload: bytes | str) -> Perception:
    """Parse one server message into a :class:`Perception`; never raises on bad content.

    ``payload`` is the frame without its length prefix. Non-ASCII bytes are
    replaced. Predicates before a syntax error are kept (SimSpark's semantics,
    see :func:`simwire.parse_sexp_tolerant`) and the error is recorded.
    """
    text = payload.decode("ascii", errors="replace") if isinstance(payload, (bytes, bytearray)) else payload
    perception = Perception()
    exprs, syntax_error = parse_sexp_tolerant(text)
    if syntax_error is not None:
        perception.errors.append(f"syntax: {syntax_error}")
    reader = _Reader(perception.errors)
    for expr in exprs:
        if not isinstance(expr, list) or not expr or not isinstance(expr[0], str):
            perception.errors.append(f"predicate without a name skipped: {_short(expr)}")
            continue
        handler = _HANDLERS.get(expr[0])
        if handler is None:
            perception.unknown.setdefault(expr[0], []).append(expr)
            continue
        try:
            handler(expr, perception, reader)
        except Exception as exc:  # a defensive net: one odd predicate must not lose the rest
            perception.errors.append(f"{expr[0]}: {type(exc).__name__}: {exc} in {_short(expr)}")
    return perception


def _parse_time(expr: list[SExp], p: Perception, r: _Reader) -> None:
    now = _sublists(expr).get("now")
    if now:
        p.time_s = r.number(now[0], "time.now")
    else:
        r.errors.append(f"time without now: {_short(expr)}")


def _parse_gs(expr: list[SExp], p: Perception, r: _Reader) -> None:
    gs = GameState()
    for name, args in _sublists(expr).items():
        if not args:
            r.errors.append(f"GS.{name}: no value")
            continue
        if name == "unum":
            gs.unum = r.integer(args[0], "GS.unum")
        elif name == "team":
            gs.team = args[0] if isinstance(args[0], str) else None
        elif name == "sl":
            gs.score_left = r.integer(args[0], "GS.sl")
        elif name == "sr":
            gs.score_right = r.integer(args[0], "GS.sr")
        elif name == "t":
            gs.game_time_s = r.number(args[0], "GS.t")
        elif name == "pm":
            gs.play_mode = args[0] if isinstance(args[0], str) else None
        else:
            gs.extra[name] = args
    p.game_state = gs


def _parse_imu(key: str, attr: str) -> Any:
    def parse(expr: list[SExp], p: Perception, r: _Reader) -> None:
        values = _sublists(expr).get(key)
        if values is None:
            r.errors.append(f"{expr[0]} without {key}: {_short(expr)}")
            return
        vec = r.vector(values, 3, f"{expr[0]}.{key}")
        if vec is not None:
            setattr(p, attr, vec)

    return parse


def _parse_hj(expr: list[SExp], p: Perception, r: _Reader) -> None:
    # Fast path for the exact SimSpark form (HJ (n name) (ax deg)): about 24 of these per message.
    if len(expr) == 3:
        n, ax = expr[1], expr[2]
        if (isinstance(n, list) and isinstance(ax, list) and len(n) == 2 and len(ax) == 2
                and n[0] == "n" and ax[0] == "ax" and isinstance(n[1], str) and isinstance(ax[1], str)):
            try:
                p.joint_deg[n[1]] = float(ax[1])
                return
            except ValueError:
                pass  # the general path below reports it
    fields = _sublists(expr)
    name = r.atom(fields.get("n", []), "HJ.n")
    ax_args = fields.get("ax")
    if name is None:
        return
    if not ax_args:
        r.errors.append(f"HJ {name} without ax")
        return
    p.joint_deg[name] = r.number(ax_args[0], f"HJ {name}")


def _parse_uj(expr: list[SExp], p: Perception, r: _Reader) -> None:
    fields = _sublists(expr)
    name = r.atom(fields.get("n", []), "UJ.n")
    ax1, ax2 = fields.get("ax1"), fields.get("ax2")
    if name is None:
        return
    if not ax1 or not ax2:
        r.errors.append(f"UJ {name} without ax1/ax2")
        return
    p.universal_joint_deg[name] = (r.number(ax1[0], f"UJ {name}"), r.number(ax2[0], f"UJ {name}"))


def _parse_frp(expr: list[SExp], p: Perception, r: _Reader) -> None:
    fields = _sublists(expr)
    name = r.atom(fields.get("n", []), "FRP.n")
    if name is None:
        return
    c = r.vector(fields.get("c", []), 3, f"FRP {name}.c")
    f = r.vector(fields.get("f", []), 3, f"FRP {name}.f")
    if c is not None and f is not None:
        p.foot_pressure[name] = FootPressure(center_m=c, force_n=f)


def _polar(item: SExp, r: _Reader, where: str) -> np.ndarray | None:
    """``(pol d h v)`` -> array (3,)."""
    if isinstance(item, list) and item and item[0] == "pol":
        return r.vector(item[1:], 3, where)
    r.errors.append(f"{where}: expected (pol d h v), got {_short(item)}")
    return None


def _parse_see(expr: list[SExp], p: Perception, r: _Reader) -> None:
    vision = Vision()
    for item in expr[1:]:
        if not isinstance(item, list) or not item or not isinstance(item[0], str):
            vision.unknown.append(item)
            continue
        name, args = item[0], item[1:]
        if name == "P":
            vision.players.append(_parse_player(item, r))
        elif name == "L":
            ends = [_polar(a, r, "See.L") for a in args if isinstance(a, list) and a and a[0] == "pol"]
            start, end = ends if len(ends) == 2 else (None, None)
            if start is not None and end is not None:
                vision.lines_pol.append(np.stack([start, end]))
            else:
                r.errors.append(f"See.L: expected two (pol ...) endpoints: {_short(item)}")
        elif name == "mypos":
            vision.mypos_m = r.vector(args, 3, "See.mypos")
        elif name == "myorien":
            vision.myorien_deg = r.number(args[0], "See.myorien") if args else None
        elif name == "ballpos":
            vision.ballpos_m = r.vector(args, 3, "See.ballpos")
        elif len(args) == 1 and isinstance(args[0], list) and args[0] and args[0][0] == "pol":
            pol = _polar(args[0], r, f"See.{name}")
            if pol is not None:
                vision.objects_pol[name] = pol
        else:
            vision.unknown.append(item)
    p.vision = vision


def _parse_player(item: list[SExp], r: _Reader) -> SeenPlayer:
    fields = _sublists(item)
    team_args = fields.get("team")
    id_args = fields.get("id")
    player = SeenPlayer(
        team=team_args[0] if team_args and isinstance(team_args[0], str) else None,
        unum=r.integer(id_args[0], "See.P.id") if id_args else None,
    )
    for part, args in fields.items():
        if part in ("team", "id"):
            continue
        if len(args) == 1:
            pol = _polar(args[0], r, f"See.P.{part}")
            if pol is not None:
                player.parts_pol[part] = pol
    return player


def _parse_hear(expr: list[SExp], p: Perception, r: _Reader) -> None:
    args = [a for a in expr[1:] if isinstance(a, str)]
    if len(args) != len(expr) - 1:
        r.errors.append(f"hear with nested lists: {_short(expr)}")
        return
    if len(args) >= 4:  # UP/SPL: TEAM TIME DIR MSG
        team, time_atom, direction, message = args[0], args[1], args[2], " ".join(args[3:])
    elif len(args) == 3:  # 0.6.x: TIME DIR MSG
        team, time_atom, direction, message = None, args[0], args[1], args[2]
    else:
        r.errors.append(f"hear: expected 3 or 4 fields: {_short(expr)}")
        return
    direction_deg = None if direction == "self" else r.number(direction, "hear.direction")
    p.heard.append(HeardMessage(team, r.number(time_atom, "hear.time"), direction_deg, message))


_GT_FIELDS = {
    "pos": ("torso_pos_m", 3),
    "rot": ("torso_quat_xyzw", 4),
    "vel": ("torso_vel_mps", 3),
    "com": ("com_m", 3),
    "lf": ("left_foot_m", 3),
    "rf": ("right_foot_m", 3),
}


def _parse_gt(expr: list[SExp], p: Perception, r: _Reader) -> None:
    gt = GroundTruth()
    for name, args in _sublists(expr).items():
        if any(not isinstance(a, str) for a in args):
            r.errors.append(f"GT.{name}: nested values skipped")
            continue
        values = np.array([r.number(a, f"GT.{name}") for a in args])
        gt.fields[name] = values
        typed = _GT_FIELDS.get(name)
        if typed is not None:
            attr, size = typed
            if values.shape == (size,):
                setattr(gt, attr, values)
            else:
                r.errors.append(f"GT.{name}: expected {size} numbers, got {values.size}")
    p.ground_truth = gt


_HANDLERS = {
    "time": _parse_time,
    "GS": _parse_gs,
    "GYR": _parse_imu("rt", "gyro_dps"),
    "ACC": _parse_imu("a", "acc_mps2"),
    "HJ": _parse_hj,
    "UJ": _parse_uj,
    "FRP": _parse_frp,
    "See": _parse_see,
    "hear": _parse_hear,
    "GT": _parse_gt,
}
