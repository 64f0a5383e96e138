"""Trainer commands read on the monitor port, parsed into typed command objects.

SimSpark's syntax (reference section 5.2, ``trainercommandparser.cpp``); every
position is in the global field frame, team names are ``Left``/``Right``/``None``
(gaitforge also accepts them in any letter case):

==================  =========================================================================
command             syntax
==================  =========================================================================
agent               ``(agent (unum 3) (team Left) (pos x y z))``, ``(move x y z yaw)``,
                    ``(battery 50)``, ``(temperature 40)``; without unum and team: push the
                    selected players back (ClearSelectedPlayers)
ball                ``(ball (pos x y z))`` and/or ``(ball (vel vx vy vz))``
playMode            ``(playMode PlayOn)``
kickOff             ``(kickOff Left|Right|None)``
dropBall            ``(dropBall)``
select              ``(select (unum 3) (team Left))``, ``(select)`` (next), ``(select (unum -1))`` (clear)
kill                ``(kill (unum 3) (team Left))`` or ``(kill)`` (the selected player)
repos               ``(repos (unum 3) (team Left))`` or ``(repos)``
time                ``(time 123.4)``, >= 0
score               ``(score (left 1) (right 2))``, both, >= 0
reqfullstate        ``(reqfullstate)``
killsim             ``(killsim)``
getAck              ``(getAck)`` (accepted, does nothing, as in SimSpark)
==================  =========================================================================

gaitforge extension, for episode resets:
``(gfReset (unum 1) (team Left) (pos x y z) [(yaw deg)] [(pitch deg)] [(roll deg)] [(joints (rlj3 10) ...)])``
puts that robot into a clean start state within one cycle: the torso at ``pos``
(global frame, m) with model yaw ``yaw`` (degrees, 0 = facing +y, -90 =
facing +x, as in ``move``; default 0), then leaned by ``pitch`` (> 0 forward; 90 lies
face down, -90 face up) and ``roll`` (> 0 onto its right side) about the torso's own axes
(default 0; a leaned robot is raised until no part is below the ground), every joint at the listed angle in
degrees (perceptor or effector names; joints not listed go to 0), every body's
linear and angular velocity and every motor command zero.

gaitforge extension, for game logs (``--game-log``, server/game_log.py):
``(gfLogCut [(keep LABEL)] [(discard)])`` closes the current game log file and starts
the next one (first line a full state); ``keep`` renames the closed file to
``<base>-LABEL<suffix>`` in the log's directory (LABEL: 1..32 letters, digits, ``_``,
``-``), ``discard`` deletes it.

Unlike SimSpark, which logs and skips bad trainer input, :func:`parse_trainer_commands`
reports every dropped command with the reason; the other commands still run. Every number
goes through :mod:`server.bounds` here, where it enters: finite and physically bounded
(positions, ball speeds, angles, time, scores, battery, uniform numbers), so nothing absurd
reaches the world. Joint angles of ``gfReset`` are checked against the robot's own joint
ranges where the robot is known (:class:`server.monitor_port.MonitorPort`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from server import bounds
from server.game_log import check_label
from server.game_state import PLAY_MODES
from simwire import format_sexp, parse_sexp_tolerant
from simwire.sexp import SExp, finite_number
from simwire.text import clip

Vec3 = tuple[float, float, float]

_TEAMS = {"left": "left", "right": "right", "none": "none"}


@dataclass(frozen=True)
class PlayerRef:
    """A player named by uniform number and side (``"left"``/``"right"``/``"none"``)."""

    unum: int
    side: str


@dataclass(frozen=True)
class AgentCommand:
    """``agent``: ``player`` None means "the selected players" (only the push-back is done then)."""

    player: PlayerRef | None
    pos_m: Vec3 | None = None
    #: ``(x, y, z, model yaw deg)``.
    move: tuple[float, float, float, float] | None = None
    battery: float | None = None
    #: UP SimSpark's ``temperature`` option sets the battery (a bug kept for compatibility by the applier).
    temperature: float | None = None


@dataclass(frozen=True)
class BallCommand:
    pos_m: Vec3 | None = None
    vel_mps: Vec3 | None = None


@dataclass(frozen=True)
class PlayModeCommand:
    play_mode: str


@dataclass(frozen=True)
class KickOffCommand:
    side: str  # "left" | "right" | "none" (coin toss)


@dataclass(frozen=True)
class DropBallCommand:
    pass


@dataclass(frozen=True)
class SelectCommand:
    """``player`` set: select it; ``clear``: clear the selection; neither: select the next player."""

    player: PlayerRef | None = None
    clear: bool = False


@dataclass(frozen=True)
class KillCommand:
    player: PlayerRef | None = None  # None: the selected player


@dataclass(frozen=True)
class ReposCommand:
    player: PlayerRef | None = None  # None: the selected player


@dataclass(frozen=True)
class TimeCommand:
    game_time_s: float


@dataclass(frozen=True)
class ScoreCommand:
    left: int
    right: int


@dataclass(frozen=True)
class ReqFullStateCommand:
    pass


@dataclass(frozen=True)
class KillSimCommand:
    pass


@dataclass(frozen=True)
class GetAckCommand:
    pass


@dataclass(frozen=True)
class ResetRobotCommand:
    """gaitforge's ``gfReset``: a clean start state for one robot in one cycle."""

    player: PlayerRef
    pos_m: Vec3
    model_yaw_deg: float = 0.0
    #: Joint name (perceptor or effector) -> angle in degrees; unlisted joints go to 0.
    joint_deg: dict[str, float] = field(default_factory=dict)
    #: Lean after the yaw, deg: pitch > 0 forward (90: face down, -90: face up), roll > 0 to the right.
    pitch_deg: float = 0.0
    roll_deg: float = 0.0


@dataclass(frozen=True)
class LogCutCommand:
    """gaitforge's ``gfLogCut``: close the game log file, start the next; keep the closed one as ``keep`` or discard it."""

    keep: str | None = None
    discard: bool = False


TrainerCommand = (
    AgentCommand | BallCommand | PlayModeCommand | KickOffCommand | DropBallCommand | SelectCommand | KillCommand
    | ReposCommand | TimeCommand | ScoreCommand | ReqFullStateCommand | KillSimCommand | GetAckCommand
    | ResetRobotCommand | LogCutCommand
)


class TrainerCommandError(ValueError):
    """One trainer command that cannot be carried out; the message says why."""


def parse_trainer_commands(text: str) -> tuple[list[TrainerCommand], list[str]]:
    """Parse one monitor-port frame: ``(commands in order, error messages)``.

    Malformed S-expressions keep what parsed before the problem (SimSpark's
    tolerant parser); unknown command names and bad arguments are reported and
    skipped.
    """
    exprs, parse_error = parse_sexp_tolerant(text)
    commands: list[TrainerCommand] = []
    errors: list[str] = [] if parse_error is None else [f"badly formed trainer message: {parse_error}"]
    for expr in exprs:
        try:
            commands.append(parse_trainer_command(expr))
        except TrainerCommandError as exc:
            errors.append(f"{clip(format_sexp(expr))}: {exc}")
    return commands, errors


def parse_trainer_command(expr: SExp) -> TrainerCommand:
    """One parsed S-expression -> a command; raises :class:`TrainerCommandError`."""
    if not isinstance(expr, list) or not expr or not isinstance(expr[0], str):
        raise TrainerCommandError("a command is a list starting with its name")
    name, args = expr[0], expr[1:]
    parser = _PARSERS.get(name)
    if parser is None:
        raise TrainerCommandError(f"unknown trainer command {clip(name, 40)!r}")
    return parser(args)


# ----------------------------------------------------------------------------- argument helpers


def _options(args: list[SExp]) -> dict[str, list[SExp]]:
    """``((unum 3) (team Left))`` -> ``{"unum": ["3"], "team": ["Left"]}``; the last repeat wins."""
    out: dict[str, list[SExp]] = {}
    for a in args:
        if not isinstance(a, list) or not a or not isinstance(a[0], str):
            raise TrainerCommandError(f"expected an option list like (name value), got {clip(format_sexp(a))!r}")
        out[a[0]] = a[1:]
    return out


def _number(token: SExp, what: str) -> float:
    try:
        return finite_number(token)
    except ValueError as exc:
        raise TrainerCommandError(f"{what} {exc}") from None


def _bounded(check: Callable[..., float], token: SExp, what: str) -> float:
    """A number through one of :mod:`server.bounds`' checks (TrainerCommandError when out of range)."""
    try:
        return check(_number(token, what), what)
    except bounds.OutOfBounds as exc:
        raise TrainerCommandError(str(exc)) from None


def _vector(check: Callable[..., tuple[float, ...]], values: list[SExp], what: str) -> tuple[float, ...]:
    try:
        return check(_numbers(values, 3, what), what)
    except bounds.OutOfBounds as exc:
        raise TrainerCommandError(str(exc)) from None


def _numbers(values: list[SExp], n: int, what: str) -> tuple[float, ...]:
    if len(values) != n:
        raise TrainerCommandError(f"{what} needs {n} numbers, got {len(values)}")
    return tuple(_number(v, what) for v in values)


def _team(values: list[SExp]) -> str:
    if len(values) != 1 or not isinstance(values[0], str):
        raise TrainerCommandError("team needs one name: Left, Right or None")
    side = _TEAMS.get(values[0].lower())
    if side is None:
        raise TrainerCommandError(f"unknown team {clip(values[0])!r}; expected Left, Right or None")
    return side


def _player(opts: dict[str, list[SExp]], required: bool) -> PlayerRef | None:
    has_unum, has_team = "unum" in opts, "team" in opts
    if not has_unum and not has_team:
        if required:
            raise TrainerCommandError("needs (unum N) and (team Left|Right)")
        return None
    if not (has_unum and has_team):
        raise TrainerCommandError("needs both (unum N) and (team Left|Right)")
    unum_values = opts["unum"]
    if len(unum_values) != 1:
        raise TrainerCommandError("unum needs one integer")
    return PlayerRef(int(_bounded(bounds.unum, unum_values[0], "unum")), _team(opts["team"]))


def _no_args(name: str, args: list[SExp]) -> None:
    if args:
        raise TrainerCommandError(f"{name} takes no arguments")


def _single_atom(name: str, args: list[SExp]) -> str:
    if len(args) != 1 or not isinstance(args[0], str):
        raise TrainerCommandError(f"{name} needs exactly one value")
    return args[0]


# ----------------------------------------------------------------------------- commands


def _parse_agent(args: list[SExp]) -> AgentCommand:
    opts = _options(args)
    player = _player(opts, required=False)
    pos = _vector(bounds.position, opts["pos"], "pos") if "pos" in opts else None
    move = None
    if "move" in opts:
        values = opts["move"]
        if len(values) != 4:
            raise TrainerCommandError(f"move needs 4 numbers, got {len(values)}")
        move = (*_vector(bounds.position, values[:3], "move"), _bounded(bounds.angle_deg, values[3], "move yaw"))
    battery = (_bounded(bounds.battery, _single_atom("battery", opts["battery"]), "battery")
               if "battery" in opts else None)
    temp = (_bounded(bounds.battery, _single_atom("temperature", opts["temperature"]), "temperature")
            if "temperature" in opts else None)
    unknown = set(opts) - {"unum", "team", "pos", "move", "battery", "temperature"}
    if unknown:
        raise TrainerCommandError(f"unknown agent option(s) {clip(str(sorted(unknown)))}")
    return AgentCommand(player, pos, move, battery, temp)  # type: ignore[arg-type]


def _parse_ball(args: list[SExp]) -> BallCommand:
    opts = _options(args)
    unknown = set(opts) - {"pos", "vel"}
    if unknown:
        raise TrainerCommandError(f"unknown ball option(s) {clip(str(sorted(unknown)))}")
    if not opts:
        raise TrainerCommandError("ball needs (pos x y z) and/or (vel vx vy vz)")
    pos = _vector(bounds.position, opts["pos"], "ball pos") if "pos" in opts else None
    vel = _vector(bounds.ball_velocity, opts["vel"], "ball vel") if "vel" in opts else None
    return BallCommand(pos, vel)  # type: ignore[arg-type]


def _parse_play_mode(args: list[SExp]) -> PlayModeCommand:
    mode = _single_atom("playMode", args)
    if mode not in PLAY_MODES:
        raise TrainerCommandError(f"unknown play mode {clip(mode)!r}")
    return PlayModeCommand(mode)


def _parse_kick_off(args: list[SExp]) -> KickOffCommand:
    return KickOffCommand(_team([_single_atom("kickOff", args)]))


def _parse_drop_ball(args: list[SExp]) -> DropBallCommand:
    _no_args("dropBall", args)
    return DropBallCommand()


def _parse_select(args: list[SExp]) -> SelectCommand:
    opts = _options(args)
    if set(opts) == {"unum"} and len(opts["unum"]) == 1 and _number(opts["unum"][0], "unum") == -1:
        return SelectCommand(clear=True)
    return SelectCommand(_player(opts, required=False))


def _parse_kill(args: list[SExp]) -> KillCommand:
    return KillCommand(_player(_options(args), required=False))


def _parse_repos(args: list[SExp]) -> ReposCommand:
    return ReposCommand(_player(_options(args), required=False))


def _parse_time(args: list[SExp]) -> TimeCommand:
    return TimeCommand(_bounded(lambda v, _what: bounds.game_time_s(v), _single_atom("time", args), "time"))


def _parse_score(args: list[SExp]) -> ScoreCommand:
    opts = _options(args)
    if set(opts) != {"left", "right"}:
        raise TrainerCommandError("score needs both (left N) and (right N)")
    left = int(_bounded(bounds.score, _single_atom("left", opts["left"]), "left score"))
    right = int(_bounded(bounds.score, _single_atom("right", opts["right"]), "right score"))
    return ScoreCommand(left, right)


def _parse_reset(args: list[SExp]) -> ResetRobotCommand:
    opts = _options(args)
    unknown = set(opts) - {"unum", "team", "pos", "yaw", "pitch", "roll", "joints"}
    if unknown:
        raise TrainerCommandError(f"unknown gfReset option(s) {clip(str(sorted(unknown)))}")
    player = _player(opts, required=True)
    assert player is not None
    if "pos" not in opts:
        raise TrainerCommandError("gfReset needs (pos x y z)")
    pos = _vector(bounds.position, opts["pos"], "pos")
    yaw, pitch, roll = (_bounded(bounds.angle_deg, _single_atom(name, opts[name]), name) if name in opts else 0.0
                        for name in ("yaw", "pitch", "roll"))
    joints: dict[str, float] = {}
    for entry in opts.get("joints", []):
        if (not isinstance(entry, list) or len(entry) != 2 or not isinstance(entry[0], str)
                or not isinstance(entry[1], str)):
            raise TrainerCommandError(f"joints entries are (name degrees), got {clip(format_sexp(entry))!r}")
        joints[entry[0]] = _number(entry[1], f"joint {clip(entry[0], 20)}")
    return ResetRobotCommand(player, pos, yaw, joints, pitch, roll)  # type: ignore[arg-type]


def _parse_log_cut(args: list[SExp]) -> LogCutCommand:
    opts = _options(args)
    unknown = set(opts) - {"keep", "discard"}
    if unknown:
        raise TrainerCommandError(f"unknown gfLogCut option(s) {clip(str(sorted(unknown)))}")
    keep = None
    if "keep" in opts:
        keep = _single_atom("keep", opts["keep"])
        try:
            check_label(keep)
        except ValueError as exc:
            raise TrainerCommandError(str(exc)) from None
    if "discard" in opts and opts["discard"]:
        raise TrainerCommandError("(discard) takes no arguments")
    if keep is not None and "discard" in opts:
        raise TrainerCommandError("gfLogCut cannot both keep and discard the closed file")
    return LogCutCommand(keep, "discard" in opts)


def _simple(name: str, cls: Callable[[], TrainerCommand]) -> Callable[[list[SExp]], TrainerCommand]:
    """The parser of a command without arguments."""

    def parse(args: list[SExp]) -> TrainerCommand:
        _no_args(name, args)
        return cls()

    return parse


#: gaitforge's extension command names.
RESET_COMMAND = "gfReset"
LOG_CUT_COMMAND = "gfLogCut"

_PARSERS: dict[str, Callable[[list[SExp]], TrainerCommand]] = {
    "agent": _parse_agent,
    "ball": _parse_ball,
    "playMode": _parse_play_mode,
    "kickOff": _parse_kick_off,
    "dropBall": _parse_drop_ball,
    "select": _parse_select,
    "kill": _parse_kill,
    "repos": _parse_repos,
    "time": _parse_time,
    "score": _parse_score,
    "reqfullstate": _simple("reqfullstate", ReqFullStateCommand),
    "killsim": _simple("killsim", KillSimCommand),
    "getAck": _simple("getAck", GetAckCommand),
    RESET_COMMAND: _parse_reset,
    LOG_CUT_COMMAND: _parse_log_cut,
}
#: Every trainer command name this server knows.
TRAINER_COMMAND_NAMES = frozenset(_PARSERS)
