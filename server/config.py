"""Server settings, and where they come from.

Precedence, lowest first:

1. built-in defaults (SimSpark's: real time on, agent sync off);
2. the profile: ``rcssserver3d`` (chosen by ``--profile``, by the environment variable
   ``GAITFORGE_SERVER_PROFILE`` or by running the server under the program name
   ``rcssserver3d`` or ``simspark``) makes sync mode on, real time off and the sync timeout
   infinite (rcssserver3d's behaviour), as training tools expect;
3. a TOML config file (``--config FILE`` or ``GAITFORGE_SERVER_CONFIG``): keys are the
   :class:`ServerSettings` field names, plus an optional ``[physics]`` table;
4. environment variables (:data:`ENV_VARS`);
5. the command line (rcssserver3d's ``--agent-port P --server-port M`` included).

Physics numbers are not duplicated here: ``physics`` holds ``(name, text)`` overrides of
:class:`server.physics_settings.PhysicsSettings` fields, converted by :func:`physics_settings`.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import math
import os
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from server.limits import HANDSHAKE_TIMEOUT_S, MAX_FRAME_BYTES, PARTIAL_FRAME_TIMEOUT_S
from server.physics_settings import PHYSICS_PRESETS, PhysicsSettings, preset_settings

log = logging.getLogger(__name__)

PROFILES = ("default", "rcssserver3d")
#: Number formats of perceptions: rcssserver3d 0.7.x (2 decimals) and the SimSpark-SPL fork (3).
PERCEPTION_DECIMALS = (2, 3)
WORLD_MODES = ("shared", "per-agent")
PROFILE_ENV = "GAITFORGE_SERVER_PROFILE"
CONFIG_ENV = "GAITFORGE_SERVER_CONFIG"
#: Program names that select the rcssserver3d profile (a symlink named like this works).
RCSSSERVER3D_NAMES = ("rcssserver3d", "simspark")  # FC Portugal's gyms start their test server as simspark


class ConfigError(ValueError):
    """A setting has a bad value; the message names the setting and where it came from."""


@dataclass(frozen=True)
class ServerSettings:
    """Everything the server process needs to know. Units are in the names."""

    host: str = "127.0.0.1"
    #: TCP port for agents (0 = any free port; the ready line names the real one).
    agent_port: int = 3100
    #: TCP port for monitors / trainers (rcssserver3d's ``--server-port``).
    monitor_port: int = 3200
    #: Agent sync mode: a cycle waits for a ``(syn)`` from every agent that has synced once.
    sync: bool = False
    #: Pace cycles to the wall clock (20 ms each).
    real_time: bool = True
    #: Sync mode: disconnect an agent that leaves a perception unanswered this long, s (0 = wait forever).
    sync_timeout_s: float = 10.0
    #: Seed of the game-state RNG (beam noise) and of the worlds.
    seed: int = 0
    #: ``shared``: all robots in one world; ``per-agent``: every robot in a world of its own.
    world_mode: str = "shared"
    #: Send the gaitforge ``(GT ...)`` ground-truth perceptor and the See training fields
    #: mypos/myorien/ballpos (see protocol.md).
    ground_truth: bool = False
    #: SimSpark's training switches alone: mypos/myorien/ballpos inside See, no ``GT``
    #: (``ground_truth`` turns them on too). The rcssserver3d profile sets it.
    training_fields: bool = False
    #: SimSpark's vision noise (calibration offset + per-measure noise); off: exact geometry.
    vision_noise: bool = True
    #: Full opening of the vision cone, degrees, horizontally and vertically (SimSpark: 120; max 360).
    view_cone_deg: float = 120.0
    #: Decimals of every number in perceptions: 2 as rcssserver3d 0.7.x writes them, 3 as the SimSpark-SPL fork does.
    decimals: int = 2
    #: Add SimSpark's beam noise (x, y +-0.05 m, rot +-10 deg).
    beam_noise: bool = True
    #: Enforce SimSpark's per-team robot-type limits on init (max 7 per type, ...).
    robot_type_limits: bool = True
    #: Largest accepted frame payload on both ports, bytes; a longer one closes that connection
    #: (sized from real traffic: server/limits.py).
    max_frame_bytes: int = MAX_FRAME_BYTES
    #: An agent that has not sent a valid scene this long after connecting is dropped, s (0 = never).
    handshake_timeout_s: float = HANDSHAKE_TIMEOUT_S
    #: A not-yet-handshaken agent or a monitor that leaves a frame unfinished this long is dropped, s (0 = never).
    partial_frame_timeout_s: float = PARTIAL_FRAME_TIMEOUT_S
    #: Unsent bytes allowed to pile up for one client before it is disconnected as not reading.
    max_send_buffer_bytes: int = 4 << 20
    #: Write the monitor stream to this file (server/game_log.py, protocol.md "Game logs"); "" = off.
    game_log: str = ""
    #: Start a new game log file at every ``gfReset`` (one file per episode).
    game_log_per_episode: bool = False
    log_level: str = "INFO"
    profile: str = "default"
    #: Named PhysicsSettings to start from (server.physics_settings.PHYSICS_PRESETS); the rcssserver3d
    #: profile picks "simspark", SimSpark's contact slip.
    physics_preset: str = "gaitforge"
    #: Overrides of PhysicsSettings fields as ``(field name, value text)`` pairs, over the preset.
    physics: tuple[tuple[str, str], ...] = ()

    def __post_init__(self) -> None:
        for name in ("agent_port", "monitor_port"):
            port = getattr(self, name)
            if not 0 <= port <= 65535:
                raise ConfigError(f"{name} must be in 0..65535, got {port}")
        if not (math.isfinite(self.sync_timeout_s) and self.sync_timeout_s >= 0):
            raise ConfigError(f"sync_timeout_s must be a finite number >= 0, got {self.sync_timeout_s}")
        for name in ("handshake_timeout_s", "partial_frame_timeout_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(f"{name} must be a finite number >= 0, got {value}")
        if not (math.isfinite(self.view_cone_deg) and 0 < self.view_cone_deg <= 360):
            raise ConfigError(f"view_cone_deg must be in (0, 360], got {self.view_cone_deg}")
        if self.decimals not in PERCEPTION_DECIMALS:
            raise ConfigError(f"decimals must be one of {PERCEPTION_DECIMALS}, got {self.decimals}")
        if self.world_mode not in WORLD_MODES:
            raise ConfigError(f"world must be one of {WORLD_MODES}, got {self.world_mode!r}")
        if self.profile not in PROFILES:
            raise ConfigError(f"profile must be one of {PROFILES}, got {self.profile!r}")
        if self.physics_preset not in PHYSICS_PRESETS:
            raise ConfigError(f"physics_preset must be one of {tuple(PHYSICS_PRESETS)}, got {self.physics_preset!r}")
        if self.max_frame_bytes < 64:
            raise ConfigError(f"max_frame_bytes must be >= 64, got {self.max_frame_bytes}")
        if self.max_send_buffer_bytes < 4096:
            raise ConfigError(f"max_send_buffer_bytes must be >= 4096, got {self.max_send_buffer_bytes}")
        if self.game_log_per_episode and not self.game_log:
            raise ConfigError("game_log_per_episode needs a game log file (--game-log FILE)")
        if logging.getLevelName(self.log_level.upper()) not in (10, 20, 30, 40, 50):
            raise ConfigError(f"log_level must be DEBUG, INFO, WARNING, ERROR or CRITICAL, got {self.log_level!r}")


#: Defaults that a profile changes (applied over the built-in defaults).
PROFILE_DEFAULTS: dict[str, dict[str, Any]] = {
    "default": {},
    # What tools that launch rcssserver3d for training expect: sync, no real time and the
    # training switches (See with mypos/myorien/ballpos); no gaitforge extension predicates.
    # rcssserver3d waits for a silent agent for ever (FC Portugal's gyms leave their evaluation agent
    # idle for minutes), so the drop-in never drops one either.
    # Stock agents' skills were tuned on rcssserver3d's contacts, so the drop-in uses SimSpark's slip.
    "rcssserver3d": {"sync": True, "real_time": False, "training_fields": True, "sync_timeout_s": 0.0,
                     "physics_preset": "simspark"},
}

#: Environment variable -> settings field. The port/host names are shared with agent clients.
ENV_VARS: dict[str, str] = {
    "GAITFORGE_HOST": "host",
    "GAITFORGE_AGENT_PORT": "agent_port",
    "GAITFORGE_MONITOR_PORT": "monitor_port",
    "GAITFORGE_SERVER_SYNC": "sync",
    "GAITFORGE_SERVER_REAL_TIME": "real_time",
    "GAITFORGE_SERVER_SYNC_TIMEOUT": "sync_timeout_s",
    "GAITFORGE_SERVER_SEED": "seed",
    "GAITFORGE_SERVER_WORLD": "world_mode",
    "GAITFORGE_SERVER_GROUND_TRUTH": "ground_truth",
    "GAITFORGE_SERVER_TRAINING_FIELDS": "training_fields",
    "GAITFORGE_SERVER_VISION_NOISE": "vision_noise",
    "GAITFORGE_SERVER_VIEW_CONE": "view_cone_deg",
    "GAITFORGE_SERVER_DECIMALS": "decimals",
    "GAITFORGE_SERVER_BEAM_NOISE": "beam_noise",
    "GAITFORGE_SERVER_ROBOT_TYPE_LIMITS": "robot_type_limits",
    "GAITFORGE_SERVER_MAX_FRAME_BYTES": "max_frame_bytes",
    "GAITFORGE_SERVER_MAX_SEND_BUFFER_BYTES": "max_send_buffer_bytes",
    "GAITFORGE_SERVER_HANDSHAKE_TIMEOUT": "handshake_timeout_s",
    "GAITFORGE_SERVER_PARTIAL_FRAME_TIMEOUT": "partial_frame_timeout_s",
    "GAITFORGE_SERVER_GAME_LOG": "game_log",
    "GAITFORGE_SERVER_GAME_LOG_PER_EPISODE": "game_log_per_episode",
    "GAITFORGE_SERVER_LOG_LEVEL": "log_level",
    # Comma-separated NAME=VALUE overrides of PhysicsSettings, e.g. "substeps=8,solver_iterations=80".
    "GAITFORGE_SERVER_PHYSICS": "physics",
    "GAITFORGE_SERVER_PHYSICS_PRESET": "physics_preset",
}

_FIELD_TYPES: dict[str, Any] = {f.name: f.type for f in dataclasses.fields(ServerSettings)}
_TRUE = {"1", "true", "yes", "on"}
_FALSE = {"0", "false", "no", "off"}


def _convert(name: str, value: Any, source: str) -> Any:
    """Convert a value from a file, the environment or argv to the field's type."""
    kind = _FIELD_TYPES[name]
    try:
        if name == "physics":
            return _physics_pairs(value)
        if kind == "bool":
            if isinstance(value, bool):
                return value
            text = str(value).strip().lower()
            if text in _TRUE:
                return True
            if text in _FALSE:
                return False
            raise ValueError("expected true/false, 1/0, yes/no or on/off")
        if kind == "int":
            if isinstance(value, bool):
                raise ValueError("expected an integer")
            return int(value)
        if kind == "float":
            return float(value)
        return str(value)
    except ValueError as exc:
        raise ConfigError(f"bad value {value!r} for {name} from {source}: {exc}") from None


def _physics_pairs(value: Any) -> tuple[tuple[str, str], ...]:
    """``{"substeps": 8}``, ``"substeps=8,solver_iterations=80"`` or a list of ``NAME=VALUE``."""
    if isinstance(value, Mapping):
        items = [(str(k), str(v)) for k, v in value.items()]
    else:
        parts = value.split(",") if isinstance(value, str) else list(value)
        items = []
        for part in parts:
            if isinstance(part, tuple):
                items.append(part)
                continue
            part = part.strip()
            if not part:
                continue
            if "=" not in part:
                raise ValueError(f"expected NAME=VALUE, got {part!r}")
            key, _, text = part.partition("=")
            items.append((key.strip(), text.strip()))
    known = {f.name for f in dataclasses.fields(PhysicsSettings)}
    for key, _ in items:
        if key not in known:
            raise ValueError(f"unknown physics setting {key!r}; known: {', '.join(sorted(known))}")
    return tuple(items)


def physics_settings(settings: ServerSettings) -> PhysicsSettings:
    """Build the PhysicsSettings that ``settings.physics_preset`` and the ``settings.physics`` overrides ask for."""
    types = {f.name: f.type for f in dataclasses.fields(PhysicsSettings)}
    kwargs: dict[str, Any] = {}
    for key, text in settings.physics:
        kind = types[key]
        try:
            if kind == "bool":
                lowered = text.strip().lower()
                if lowered not in _TRUE | _FALSE:
                    raise ValueError("expected true/false")
                kwargs[key] = lowered in _TRUE
            elif kind == "int":
                kwargs[key] = int(text)
            elif kind == "float":
                kwargs[key] = float(text)
            else:
                kwargs[key] = text
        except ValueError as exc:
            raise ConfigError(f"bad physics setting {key}={text!r}: {exc}") from None
    try:
        return preset_settings(settings.physics_preset, **kwargs)
    except ValueError as exc:
        raise ConfigError(f"bad physics settings: {exc}") from None


def build_parser(prog: str = "gaitforge-server") -> argparse.ArgumentParser:
    """The command line. Every option defaults to None so that unset ones fall through."""
    p = argparse.ArgumentParser(
        prog=prog,
        description="gaitforge physics server: a pybullet Nao world speaking the SimSpark agent protocol.",
        epilog="Settings also come from a TOML file (--config) and GAITFORGE_* environment variables; "
        "see protocol.md. Under the name rcssserver3d the defaults are --sync --no-real-time.",
    )
    bo = argparse.BooleanOptionalAction
    p.add_argument("--config", metavar="FILE", help="TOML settings file (also $GAITFORGE_SERVER_CONFIG)")
    p.add_argument("--profile", choices=PROFILES, help="defaults to start from (also $GAITFORGE_SERVER_PROFILE)")
    p.add_argument("--host", help="address to bind (default 127.0.0.1)")
    p.add_argument("--agent-port", type=int, metavar="PORT", help="agent port (default 3100; 0 = any free port)")
    p.add_argument("--monitor-port", "--server-port", dest="monitor_port", type=int, metavar="PORT",
                   help="monitor/trainer port (default 3200; --server-port is rcssserver3d's name)")
    p.add_argument("--sync", action=bo, help="agent sync mode: each cycle waits for every synced agent's (syn)")
    p.add_argument("--real-time", action=bo, help="pace cycles to the wall clock (default on)")
    p.add_argument("--sync-timeout", dest="sync_timeout_s", type=float, metavar="SECONDS",
                   help="sync mode: disconnect an agent silent this long (default 10; 0 = never)")
    p.add_argument("--seed", type=int, help="seed for beam noise and the worlds (default 0)")
    p.add_argument("--world", dest="world_mode", choices=WORLD_MODES,
                   help="one world for all robots (shared, default) or one per agent")
    p.add_argument("--ground-truth", action=bo,
                   help="send the (GT ...) ground-truth perceptor and See's mypos/myorien/ballpos (default off)")
    p.add_argument("--training-fields", action=bo,
                   help="See's mypos/myorien/ballpos only, SimSpark's training switches (default off; "
                        "on in the rcssserver3d profile)")
    p.add_argument("--vision-noise", action=bo, help="SimSpark's vision noise (default on)")
    p.add_argument("--view-cone", dest="view_cone_deg", type=float, metavar="DEG",
                   help="full vision cone opening in degrees, up to 360 (default 120)")
    p.add_argument("--decimals", type=int, choices=PERCEPTION_DECIMALS,
                   help="decimals of the numbers in perceptions: 2 (default, rcssserver3d 0.7.x) or 3 (SimSpark-SPL)")
    p.add_argument("--beam-noise", action=bo, help="SimSpark's beam noise (default on)")
    p.add_argument("--robot-type-limits", action=bo, help="SimSpark's per-team robot-type limits (default on)")
    p.add_argument("--max-frame-bytes", type=int, metavar="N",
                   help="largest accepted frame payload, bytes, both ports (default 8192)")
    p.add_argument("--handshake-timeout", dest="handshake_timeout_s", type=float, metavar="SECONDS",
                   help="drop an agent without a valid scene this long after connecting (default 10, 0 = never)")
    p.add_argument("--partial-frame-timeout", dest="partial_frame_timeout_s", type=float, metavar="SECONDS",
                   help="drop a not-handshaken agent or a monitor stuck mid-frame this long (default 10, 0 = never)")
    p.add_argument("--max-send-buffer-bytes", type=int, metavar="N",
                   help="unsent bytes allowed per client before it is dropped as not reading (default 4 MiB)")
    p.add_argument("--physics-preset", choices=tuple(PHYSICS_PRESETS), metavar="NAME",
                   help="physics to start from: gaitforge (default: Coulomb friction) or simspark (SimSpark's "
                        "contact slip; the rcssserver3d profile's); see docs/physics.md")
    p.add_argument("--physics", action="append", metavar="NAME=VALUE",
                   help="override a PhysicsSettings field, e.g. --physics substeps=8 (repeatable)")
    p.add_argument("--substeps", type=int, metavar="N", help="shorthand for --physics substeps=N")
    p.add_argument("--solver-iterations", type=int, metavar="N", help="shorthand for --physics solver_iterations=N")
    p.add_argument("--game-log", metavar="FILE",
                   help="write the monitor stream to FILE, one message per line, 25 Hz of simulated time "
                        "(.gz/.bz2: compressed; default off; RoboViz's log mode replays it)")
    p.add_argument("--game-log-per-episode", action=bo,
                   help="start a new game log file (FILE's name plus -0001, -0002, ...) at every gfReset "
                        "(default off; a trainer can also cut with (gfLogCut))")
    p.add_argument("--log-level", help="DEBUG, INFO (default), WARNING, ERROR")
    # rcssserver3d accepts a script path; gaitforge has no Ruby scripts and ignores it.
    p.add_argument("--script-path", help=argparse.SUPPRESS)
    return p


def load_settings(argv: Sequence[str] | None = None, env: Mapping[str, str] | None = None,
                  prog: str | None = None) -> ServerSettings:
    """Merge defaults, profile, config file, environment and ``argv`` into ServerSettings.

    ``prog`` is the program name the server was started under (``sys.argv[0]``).
    Raises :class:`ConfigError` (argparse itself exits with code 2 on a malformed command line).
    """
    env = os.environ if env is None else env
    prog_name = Path(prog).name if prog else "gaitforge-server"
    if prog_name == "__main__.py":
        prog_name = "python -m server"
    args = build_parser(prog_name).parse_args(argv)

    file_values: dict[str, Any] = {}
    config_path = args.config or env.get(CONFIG_ENV)
    if config_path:
        file_values = _read_config_file(Path(config_path))

    profile = args.profile or env.get(PROFILE_ENV) or file_values.pop("profile", None)
    if profile is None:
        profile = "rcssserver3d" if prog_name in RCSSSERVER3D_NAMES else "default"
    file_values.pop("profile", None)
    if profile not in PROFILES:
        raise ConfigError(f"unknown profile {profile!r}; expected one of {PROFILES}")

    values: dict[str, Any] = {"profile": profile}
    values.update(PROFILE_DEFAULTS[profile])
    for key, value in file_values.items():
        values[key] = _convert(key, value, f"config file {config_path}")
    for var, key in ENV_VARS.items():
        if var in env and env[var] != "":
            value = _convert(key, env[var], f"environment variable {var}")
            # Physics overrides add up (file, then environment, then argv); the rest replaces.
            values[key] = tuple(values.get("physics", ())) + value if key == "physics" else value

    physics = list(values.get("physics", ()))
    for key in _FIELD_TYPES:
        if key in ("physics", "profile"):
            continue
        given = getattr(args, key, None)
        if given is not None:
            values[key] = given
    if args.physics:
        physics += _convert("physics", args.physics, "--physics")
    if args.substeps is not None:
        physics.append(("substeps", str(args.substeps)))
    if args.solver_iterations is not None:
        physics.append(("solver_iterations", str(args.solver_iterations)))
    values["physics"] = tuple(physics)
    if args.script_path:
        log.warning("--script-path %s ignored: gaitforge has no rcssserver3d scripts", args.script_path)
    settings = ServerSettings(**values)
    physics_settings(settings)  # validate physics overrides now, with a clear error
    return settings


def _read_config_file(path: Path) -> dict[str, Any]:
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"cannot read config file {path}: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {path} is not valid TOML: {exc}") from None
    aliases = {"world": "world_mode", "sync_timeout": "sync_timeout_s", "server_port": "monitor_port"}
    values: dict[str, Any] = {}
    for key, value in data.items():
        key = aliases.get(key.replace("-", "_"), key.replace("-", "_"))
        if key not in _FIELD_TYPES:
            raise ConfigError(f"config file {path}: unknown setting {key!r}")
        values[key] = value
    return values
