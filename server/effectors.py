"""Agent messages -> actions: SimSpark's effector predicates, with gaitforge's bad-input rules.

One frame's text becomes a :class:`ParsedMessage`: the actions in message order plus a list
of :class:`Problem` (one per bad predicate, each with a log text). A problem never stops
the other predicates of the frame. Differences from SimSpark (documented in protocol.md):
a non-numeric, NaN or infinite argument drops that predicate instead of becoming 0 / -max speed;
numbers go through :mod:`server.bounds` (beam x/y/rot, unum 0..11) and the team name through
:func:`simwire.text.check_name`; a message reads at most ``max_tokens`` tokens and
:data:`MAX_PREDICATES` predicates (honest ones have about 30), and stops at the
:data:`MAX_PROBLEMS` th bad predicate, so hostile text costs bounded work.
"""

from __future__ import annotations

import math
import re
from collections.abc import Collection
from dataclasses import dataclass, field
from functools import cache

from nao.model import ROBOT_TYPES, nao_model
from server import bounds
from server.hearing import say_message_error
from simwire import format_sexp, parse_sexp_tolerant
from simwire.text import check_name, clip

#: The scene files gaitforge builds (path suffix -> needs a robot-type argument).
SCENE_FILES = {"nao/nao.rsg": False, "nao/nao_hetero.rsg": True}
#: Predicates read from one message; the rest are dropped with one problem. A full Nao message is
#: 24 hinges + syn + say + beam.
MAX_PREDICATES = 64
#: Problems reported per message; the rest are counted in one more.
MAX_PROBLEMS = 8
#: A C-style decimal number (what atof reads fully), or nan/inf.
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|[+-]?(?:nan|inf|infinity)", re.IGNORECASE)


@dataclass(frozen=True)
class JointVelocity:
    """``(he1 0.5)``: target angular velocity of a hinge motor, rad/s (not yet clamped)."""

    effector: str
    velocity_rps: float


@dataclass(frozen=True)
class SceneRequest:
    rsg_path: str
    robot_type: int


@dataclass(frozen=True)
class InitRequest:
    #: 0 = next free number.
    unum: int
    team_name: str | None


@dataclass(frozen=True)
class BeamRequest:
    """Team-frame torso target: x, y in metres, rot in degrees (0 = facing the opponent goal)."""

    x_m: float
    y_m: float
    rot_deg: float


@dataclass(frozen=True)
class SayRequest:
    message: str


@dataclass(frozen=True)
class SynRequest:
    pass


@dataclass(frozen=True)
class PassRequest:
    pass


Action = JointVelocity | SceneRequest | InitRequest | BeamRequest | SayRequest | SynRequest | PassRequest


@dataclass(frozen=True)
class Problem:
    """A bad predicate. ``key`` groups repeats (for rate-limited logging); ``text`` is the log line."""

    key: str
    text: str


@dataclass
class ParsedMessage:
    actions: list[Action] = field(default_factory=list)
    problems: list[Problem] = field(default_factory=list)


@cache
def all_hinge_effectors() -> frozenset[str]:
    """Hinge effector names of every Nao type (he1 .. lle6, rle7/lle7)."""
    return frozenset(name for t in ROBOT_TYPES for name in nao_model(t).effector_names)


def parse_number(token: object) -> float:
    """An effector argument as a float; ValueError for anything atof would not read fully."""
    if not isinstance(token, str) or not _NUMBER.fullmatch(token):
        raise ValueError(f"not a number: {_show(token)}")
    return float(token)


def _show(expr: object, limit: int = 60) -> str:
    text = format_sexp(expr) if isinstance(expr, (str, list)) else repr(expr)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def parse_agent_message(text: str, hinge_effectors: Collection[str] | None = None,
                        max_tokens: int | None = None) -> ParsedMessage:
    """Turn one frame's text into actions and problems.

    ``hinge_effectors`` are the hinge names this agent's robot has; default: every Nao type's.
    ``max_tokens`` bounds the tokens read (None: all); the server passes its per-message limit.
    """
    hinges = all_hinge_effectors() if hinge_effectors is None else hinge_effectors
    fast = _parse_flat_message(text, hinges, max_tokens)
    return fast if fast is not None else _parse_any_message(text, hinges, max_tokens)


def _parse_any_message(text: str, hinges: Collection[str], max_tokens: int | None) -> ParsedMessage:
    """:func:`parse_agent_message` for any text: the general S-expression path, with every problem."""
    out = ParsedMessage()
    exprs, error = parse_sexp_tolerant(text, max_tokens=max_tokens)
    if error is not None:
        kept = f"; the {len(exprs)} complete predicate(s) before it are used" if exprs else ""
        out.problems.append(Problem("malformed", f"malformed S-expression ({error}){kept}"))
    if len(exprs) > MAX_PREDICATES:
        out.problems.append(Problem("too-many", f"{len(exprs)} predicates in one message: "
                                                f"only the first {MAX_PREDICATES} are used"))
        exprs = exprs[:MAX_PREDICATES]
    before = len(out.problems)
    for index, expr in enumerate(exprs):
        if len(out.problems) - before >= MAX_PROBLEMS:
            # Past the cap, stop reading: a flood of bad predicates must cost little to turn down.
            out.problems.append(Problem("more-problems", f"{MAX_PROBLEMS} bad predicates in one message: "
                                                         f"the {len(exprs) - index} after them were not read"))
            break
        if not isinstance(expr, list) or not expr or not isinstance(expr[0], str):
            out.problems.append(Problem("no-name", f"predicate without a name ignored: {_show(expr)}"))
            continue
        name, args = expr[0], expr[1:]
        try:
            if name in hinges:
                out.actions.append(_joint(name, args))
            elif name == "syn":
                out.actions.append(SynRequest())
            elif name == "scene":
                out.actions.append(_scene(args))
            elif name == "init":
                out.actions.append(_init(args))
            elif name == "beam":
                out.actions.append(_beam(args))
            elif name == "say":
                out.actions.append(_say(args))
            elif name == "pass":
                out.actions.append(PassRequest())
            else:
                # One log budget for all unknown names: a client could invent a new one per predicate.
                out.problems.append(Problem("unknown", f"unknown effector {clip(name, 40)!r} ignored"))
        except _BadPredicate as exc:
            out.problems.append(Problem(f"bad:{name}", f"bad ({name} ...) ignored: {exc}: {_show(expr)}"))
    return out


#: An agent's every-cycle message as its own code writes it: ``(name decimal)`` and ``(syn)``
#: predicates, one space inside, none between (flat two-atom lists to the general parser).
_DECIMAL = r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?"
_FLAT_MESSAGE = re.compile(rf"(?:\([^()\s]+ {_DECIMAL}\)|\(syn\))+")
_FLAT_PREDICATE = re.compile(r"\(([^()\s]+)(?: ([^()\s]+))?\)")


def _parse_flat_message(text: str, hinges: Collection[str], max_tokens: int | None) -> ParsedMessage | None:
    """The common case without the general parser: only hinge velocities and ``(syn)``.

    Returns None for anything else (another effector, nan or inf, other spacing, too many tokens
    or predicates): the general path then reads it and reports its problems. Where it returns a
    message, it is the one the general path would give.
    """
    if _FLAT_MESSAGE.fullmatch(text) is None:
        return None
    pairs = _FLAT_PREDICATE.findall(text)
    if len(pairs) > MAX_PREDICATES:
        return None
    actions: list[Action] = []
    syns = 0
    for name, value in pairs:
        if not value:  # (syn): the message pattern lets no other one-atom predicate through
            actions.append(SynRequest())
            syns += 1
        elif name in hinges:
            actions.append(JointVelocity(name, float(value)))
        else:
            return None
    # Tokens: "(", name, value, ")" per hinge and "(", "syn", ")" per syn.
    if max_tokens is not None and 4 * len(pairs) - syns > max_tokens:
        return None
    if not all(math.isfinite(a.velocity_rps) for a in actions if isinstance(a, JointVelocity)):
        return None  # a decimal too large for a float ("1e999")
    return ParsedMessage(actions)


class _BadPredicate(ValueError):
    pass


def _number_arg(args: list, index: int, what: str) -> float:
    if index >= len(args):
        raise _BadPredicate(f"missing {what}")
    try:
        value = parse_number(args[index])
    except ValueError as exc:
        raise _BadPredicate(f"{what}: {exc}") from None
    if not math.isfinite(value):
        raise _BadPredicate(f"{what} is {args[index]} (must be finite)")
    return value


def _joint(name: str, args: list) -> JointVelocity:
    return JointVelocity(name, _number_arg(args, 0, "velocity in rad/s"))


def _scene(args: list) -> SceneRequest:
    if not args or not isinstance(args[0], str):
        raise _BadPredicate("missing scene file")
    path = args[0]
    for suffix, needs_type in SCENE_FILES.items():
        if path == suffix or path.endswith("/" + suffix):
            if not needs_type:
                return SceneRequest(path, 0)
            value = _number_arg(args, 1, "robot type")
            if not value.is_integer() or int(value) not in ROBOT_TYPES:
                raise _BadPredicate(f"robot type {args[1]} is not one of {list(ROBOT_TYPES)}")
            return SceneRequest(path, int(value))
    raise _BadPredicate(f"unsupported scene file {path!r} (gaitforge builds {', '.join(SCENE_FILES)})")


def _init(args: list) -> InitRequest:
    unum = 0
    team: str | None = None
    for sub in args:
        if not isinstance(sub, list) or not sub or not isinstance(sub[0], str):
            continue
        if sub[0] == "unum":
            value = _number_arg(sub, 1, "unum")
            try:
                unum = bounds.unum(value, "unum (0 = server picks)", allow_zero=True)
            except bounds.OutOfBounds as exc:
                raise _BadPredicate(str(exc)) from None
        elif sub[0] == "teamname":
            if len(sub) < 2 or not isinstance(sub[1], str):
                raise _BadPredicate("teamname without a name")
            try:
                team = check_name(sub[1], "team name")
            except ValueError as exc:
                raise _BadPredicate(str(exc)) from None
    return InitRequest(unum, team)


def _beam(args: list) -> BeamRequest:
    x, y, rot = _number_arg(args, 0, "x"), _number_arg(args, 1, "y"), _number_arg(args, 2, "rot")
    try:
        # x, y are clamped to the own half later (as in SimSpark); absurd ones are refused here.
        return BeamRequest(bounds.number(x, "beam x", -bounds.MAX_POSITION_XY_M, bounds.MAX_POSITION_XY_M, "m"),
                           bounds.number(y, "beam y", -bounds.MAX_POSITION_XY_M, bounds.MAX_POSITION_XY_M, "m"),
                           bounds.angle_deg(rot, "beam rot"))
    except bounds.OutOfBounds as exc:
        raise _BadPredicate(str(exc)) from None


def _say(args: list) -> SayRequest:
    if not args or not isinstance(args[0], str):
        raise _BadPredicate("missing message")
    message = args[0]
    error = say_message_error(message)
    if error is not None:
        raise _BadPredicate(error)
    return SayRequest(message)
