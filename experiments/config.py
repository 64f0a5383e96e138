"""Run configurations: one TOML file per training run, ``--set a.b=v`` overrides, clear errors.

A run config names the algorithm, the environment and the training budget::

    algorithm = "parallel_ddpg"          # registry name (or "package.module:Class")

    [env]
    id = "gaitforge/WalkControl-v0"       # any registered Gymnasium id
    robots = 4                           # parallel robots (vector env when > 1)
    # backend = "ray"                    # robots as Ray actors on a Ray cluster (default "local")
    # address = "auto"                   # ... that cluster ("": a private local Ray instance)
    # servers = ["10.0.0.5:3100"]        # attach to running servers ...
    # workers = ["tcp://10.0.0.6:5600"]  # ... and agent workers (nothing is started then)
    [env.settings]                       # keyword arguments of the env
    episode_s = 10.0

    [train]
    budget = 21000                       # env steps (CMA-ES: evaluations)
    seed = 0
    checkpoint_every = 3000              # env steps between checkpoints (0: only at the end)

    [algo]                               # overrides for any algorithm (checked against its Config)
    gamma = 0.995
    [algo.parallel_ddpg]                 # overrides only when algorithm = "parallel_ddpg"
    actor_lr = 1e-4

Swapping the algorithm is editing the ``algorithm`` line: plain ``[algo]`` keys
are checked against the chosen algorithm's ``Config`` fields when it is built,
``[algo.NAME]`` tables apply only to algorithm NAME.

Overrides (:func:`apply_overrides`) are ``SECTION.KEY=VALUE`` strings. VALUE is
read as a TOML value (``3``, ``1e-4``, ``true``, ``"text"``, ``[1, 2]``); a
bare word that is no TOML value is taken as a string (``env.id=Pendulum-v1``).
A value must have the type of the key it replaces (an integer is accepted for
a float); keys the schema does not know are an error naming the key, except
under ``env.settings`` (the env's own keyword arguments, checked by the env).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


class ConfigError(ValueError):
    """A config file or override is broken; the message names the file and the key."""


#: The top-level keys and tables of a run config.
TOP_LEVEL_KEYS = ("algorithm", "env", "train", "algo")
ENV_KEYS = ("id", "robots", "backend", "address", "cpus_per_robot", "restart_failed", "servers", "workers", "settings")
#: Where the robots of a gaitforge env run (``env.backend``).
ENV_BACKENDS = ("local", "ray")
TRAIN_KEYS = ("budget", "seed", "checkpoint_every", "progress", "x0_from_env")


@dataclass(frozen=True)
class EnvConfig:
    """Which environment, how many robots, and where they run.

    ``servers``/``workers`` empty: the env factory starts local servers and
    workers itself. Non-empty: it attaches to those addresses and starts nothing
    (see docs/multi_host.md).
    """

    id: str
    robots: int = 1
    #: "local": servers and workers started on this machine (or attached, see ``workers``);
    #: "ray": one Ray actor per robot, placed on a Ray cluster's nodes (gym_bridge.ray_backend).
    backend: str = "local"
    #: Ray cluster address for backend "ray" ("auto", "ray://head:10001"); "": a private local instance.
    address: str = ""
    #: CPU resource each robot's Ray actor holds (Ray places robots on nodes by it).
    cpus_per_robot: float = 0.5
    #: Replace a robot whose worker died or hung and go on (its episode is cut short).
    restart_failed: bool = True
    servers: tuple[str, ...] = ()
    workers: tuple[str, ...] = ()
    settings: Mapping[str, Any] = field(default_factory=dict)

    @property
    def attached(self) -> bool:
        """True when the config points at running servers/workers (nothing to spawn)."""
        return bool(self.servers or self.workers)


@dataclass(frozen=True)
class TrainConfig:
    """The training loop's settings. ``budget``: env steps (CMA-ES: evaluations)."""

    budget: int
    seed: int = 0
    #: Env steps (CMA-ES: evaluations) between checkpoints; 0 checkpoints only at the end.
    checkpoint_every: int = 0
    #: Show the tqdm progress bar (stderr).
    progress: bool = True
    #: Parameter searches (an algorithm Config with an empty ``x0``, i.e. CMA-ES) start at the env's
    #: reset observation: on the gait-parameter task, the default walk parameters (normalized).
    x0_from_env: bool = False


@dataclass(frozen=True)
class RunConfig:
    """A whole run config, validated. ``raw`` is the resolved TOML document (what the run folder keeps)."""

    algorithm: str
    env: EnvConfig
    train: TrainConfig
    algo: Mapping[str, Any]
    raw: Mapping[str, Any]
    source: str = "<config>"


# --- reading -------------------------------------------------------------------------------------


def read_toml(path: str | Path) -> dict[str, Any]:
    """The TOML document at ``path``; a missing or malformed file is a :class:`ConfigError`."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read the config: {exc.strerror or exc}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from None


def load_config(path: str | Path, overrides: Sequence[str] = ()) -> RunConfig:
    """Read ``path``, apply ``--set`` ``overrides`` and validate (see the module doc)."""
    doc = read_toml(path)
    doc = apply_overrides(doc, overrides, source=str(path))
    return validate(doc, source=str(path))


def parse_value(text: str) -> Any:
    """A ``--set`` value: a TOML value when it reads as one, else the text itself (a string)."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_overrides(doc: Mapping[str, Any], overrides: Sequence[str], source: str = "<config>") -> dict[str, Any]:
    """A copy of ``doc`` with each ``DOTTED.KEY=VALUE`` of ``overrides`` set (type-checked against the old value)."""
    out = _deep_copy(doc)
    for item in overrides:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ConfigError(f"--set {item!r}: expected KEY=VALUE, e.g. train.budget=1000")
        parts = key.split(".")
        if any(not p for p in parts):
            raise ConfigError(f"--set {item!r}: empty part in key {key!r}")
        if parts[0] not in TOP_LEVEL_KEYS:
            raise ConfigError(f"--set {key}: unknown key {parts[0]!r}; known: {', '.join(TOP_LEVEL_KEYS)}")
        value = parse_value(text.strip())
        table = out
        for depth, part in enumerate(parts[:-1]):
            child = table.setdefault(part, {})
            if not isinstance(child, dict):
                raise ConfigError(f"--set {key}: {'.'.join(parts[:depth + 1])} is a value, not a table")
            table = child
        old = table.get(parts[-1])
        if old is not None:
            _check_same_type(key, old, value)
        table[parts[-1]] = value
    return out


def _check_same_type(key: str, old: Any, new: Any) -> None:
    """The override ``new`` must have the type of the value ``old`` it replaces (int is fine for float)."""
    if isinstance(old, dict):
        raise ConfigError(f"--set {key}: {key} is a table; set one of its keys ({', '.join(old) or 'none'})")
    if isinstance(old, bool) or isinstance(new, bool):
        ok = isinstance(old, bool) and isinstance(new, bool)
    elif isinstance(old, float):
        ok = isinstance(new, (int, float))
    else:
        ok = isinstance(new, type(old))
    if not ok:
        raise ConfigError(f"--set {key}: expected {_type_name(old)} like the config's {old!r}, "
                          f"got {_type_name(new)} {new!r}")


def _type_name(v: Any) -> str:
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string", list: "a list",
            dict: "a table"}.get(type(v), type(v).__name__)


def _deep_copy(doc: Mapping[str, Any]) -> dict[str, Any]:
    return {k: (_deep_copy(v) if isinstance(v, Mapping) else list(v) if isinstance(v, list) else v)
            for k, v in doc.items()}


# --- validation ----------------------------------------------------------------------------------


def _require(doc: Mapping[str, Any], key: str, kind: type | tuple[type, ...], where: str, source: str) -> Any:
    if key not in doc:
        raise ConfigError(f"{source}: {where}{key} is missing")
    return _typed(doc[key], kind, f"{where}{key}", source)


def _typed(value: Any, kind: type | tuple[type, ...], key: str, source: str) -> Any:
    kinds = kind if isinstance(kind, tuple) else (kind,)
    if isinstance(value, bool) and bool not in kinds:
        ok = False
    else:
        ok = isinstance(value, kinds)
    if not ok:
        want = " or ".join(_type_name(k()) if k in (bool, int, float, str, list, dict) else k.__name__
                           for k in kinds)
        raise ConfigError(f"{source}: {key}: expected {want}, got {_type_name(value)} {value!r}")
    return value


def _unknown(doc: Mapping[str, Any], known: Sequence[str], where: str, source: str) -> None:
    extra = [k for k in doc if k not in known]
    if extra:
        raise ConfigError(f"{source}: unknown key {where}{extra[0]}; known keys{' of ' + where[:-1] if where else ''}: "
                          f"{', '.join(known)}")


def _addresses(doc: Mapping[str, Any], key: str, source: str) -> tuple[str, ...]:
    values = _typed(doc.get(key, []), list, f"env.{key}", source)
    for i, v in enumerate(values):
        if not isinstance(v, str) or not v.strip():
            raise ConfigError(f"{source}: env.{key}[{i}]: expected an address string, got {v!r}")
    return tuple(values)


def validate(doc: Mapping[str, Any], source: str = "<config>") -> RunConfig:
    """Check the schema of a run config document and build a :class:`RunConfig`."""
    _unknown(doc, TOP_LEVEL_KEYS, "", source)
    algorithm = _require(doc, "algorithm", str, "", source).strip()
    if not algorithm:
        raise ConfigError(f"{source}: algorithm is empty")

    env_doc = _typed(doc.get("env"), dict, "env", source) if "env" in doc else None
    if env_doc is None:
        raise ConfigError(f"{source}: the [env] table is missing")
    _unknown(env_doc, ENV_KEYS, "env.", source)
    env_id = _require(env_doc, "id", str, "env.", source)
    robots = _typed(env_doc.get("robots", 1), int, "env.robots", source)
    if robots < 1:
        raise ConfigError(f"{source}: env.robots: expected an integer >= 1, got {robots}")
    settings = _typed(env_doc.get("settings", {}), dict, "env.settings", source)
    servers, workers = _addresses(env_doc, "servers", source), _addresses(env_doc, "workers", source)
    backend = _typed(env_doc.get("backend", "local"), str, "env.backend", source)
    if backend not in ENV_BACKENDS:
        raise ConfigError(f"{source}: env.backend: expected one of {', '.join(ENV_BACKENDS)}, got {backend!r}")
    address = _typed(env_doc.get("address", ""), str, "env.address", source)
    if address and backend != "ray":
        raise ConfigError(f"{source}: env.address is the Ray cluster's address; it needs env.backend = \"ray\"")
    cpus_per_robot = float(_typed(env_doc.get("cpus_per_robot", 0.5), (int, float), "env.cpus_per_robot", source))
    if not (cpus_per_robot > 0 and math.isfinite(cpus_per_robot)):
        raise ConfigError(f"{source}: env.cpus_per_robot: expected a number > 0, got {cpus_per_robot}")
    restart_failed = _typed(env_doc.get("restart_failed", True), bool, "env.restart_failed", source)
    if backend == "ray" and (servers or workers):
        raise ConfigError(f"{source}: env.backend = \"ray\" starts its own robots; env.servers and env.workers "
                          "are for attaching with the local backend")
    if workers and len(workers) != robots and not any(w.startswith("dns+") for w in workers):
        raise ConfigError(f"{source}: env.workers: {len(workers)} addresses for env.robots = {robots}; "
                          "give one worker per robot")

    train_doc = _typed(doc.get("train"), dict, "train", source) if "train" in doc else None
    if train_doc is None:
        raise ConfigError(f"{source}: the [train] table is missing")
    _unknown(train_doc, TRAIN_KEYS, "train.", source)
    budget = _require(train_doc, "budget", int, "train.", source)
    if budget < 1:
        raise ConfigError(f"{source}: train.budget: expected an integer >= 1, got {budget}")
    seed = _typed(train_doc.get("seed", 0), int, "train.seed", source)
    every = _typed(train_doc.get("checkpoint_every", 0), int, "train.checkpoint_every", source)
    if every < 0:
        raise ConfigError(f"{source}: train.checkpoint_every: expected an integer >= 0, got {every}")
    progress = _typed(train_doc.get("progress", True), bool, "train.progress", source)
    x0_from_env = _typed(train_doc.get("x0_from_env", False), bool, "train.x0_from_env", source)

    algo = _typed(doc.get("algo", {}), dict, "algo", source)
    return RunConfig(
        algorithm=algorithm,
        env=EnvConfig(id=env_id, robots=robots, backend=backend, address=address, cpus_per_robot=cpus_per_robot,
                      restart_failed=restart_failed, servers=servers, workers=workers, settings=dict(settings)),
        train=TrainConfig(budget=budget, seed=seed, checkpoint_every=every, progress=progress,
                          x0_from_env=x0_from_env),
        algo=dict(algo),
        raw=_deep_copy(doc),
        source=source,
    )


# --- the algorithm's hyperparameters -------------------------------------------------------------


def algo_overrides(algo: Mapping[str, Any], algorithm: str) -> dict[str, tuple[str, Any]]:
    """The ``[algo]`` overrides that apply to ``algorithm``: key -> (config key for messages, value).

    Plain keys apply to every algorithm; a sub-table ``[algo.NAME]`` applies only when
    ``algorithm`` is NAME (and wins over a plain key), so one config can carry tuned values for
    several algorithms and swapping the ``algorithm`` line stays a one-line edit.
    """
    out: dict[str, tuple[str, Any]] = {}
    for key, value in algo.items():
        if not isinstance(value, Mapping):
            out[key] = (f"algo.{key}", value)
    for key, value in dict(algo.get(algorithm, {})).items() if isinstance(algo.get(algorithm), Mapping) else ():
        out[key] = (f"algo.{algorithm}.{key}", value)
    return out


def build_algo_config(config_cls: type, overrides: Mapping[str, Any], source: str = "<config>",
                      algorithm: str | None = None) -> Any:
    """An instance of the algorithm's ``Config`` dataclass with ``[algo]`` ``overrides`` applied and type-checked.

    ``algorithm`` picks the ``[algo.NAME]`` sub-table (see :func:`algo_overrides`).
    Unknown keys and values of the wrong type are a :class:`ConfigError` naming ``algo.KEY``.
    """
    if not dataclasses.is_dataclass(config_cls):
        raise TypeError(f"{config_cls!r} is not a dataclass")
    fields = {f.name: f for f in dataclasses.fields(config_cls)}
    hints = typing.get_type_hints(config_cls)
    values: dict[str, Any] = {}
    for key, (where, value) in algo_overrides(overrides, algorithm or "").items():
        if key not in fields:
            raise ConfigError(f"{source}: unknown key {where} for {config_cls.__qualname__}; known: "
                              f"{', '.join(fields)}")
        values[key] = _coerce(value, hints.get(key, Any), where, source)
    try:
        return config_cls(**values)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{source}: [algo]: {exc}") from None


def _coerce(value: Any, hint: Any, key: str, source: str) -> Any:
    """``value`` checked against the annotation ``hint`` (int -> float, list -> tuple where annotated)."""
    origin = typing.get_origin(hint)
    if hint is Any or hint is object:
        return value
    if origin in (typing.Union, types.UnionType):
        errors = []
        for option in typing.get_args(hint):
            if option is type(None):
                continue
            try:
                return _coerce(value, option, key, source)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if errors else f"{source}: {key}: no value allowed")
    if origin is typing.Literal:
        if value in typing.get_args(hint):
            return value
        raise ConfigError(f"{source}: {key}: expected one of {typing.get_args(hint)}, got {value!r}")
    if hint is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
    elif hint is int or hint is bool or hint is str:
        if isinstance(value, hint) and not (hint is int and isinstance(value, bool)):
            return value
    elif origin in (tuple, list) or hint in (tuple, list):
        if isinstance(value, list):
            args = typing.get_args(hint)
            if args and args[-1] is not Ellipsis and len(args) != len(value):
                raise ConfigError(f"{source}: {key}: expected {len(args)} values, got {len(value)}")
            item_hints = [args[0]] * len(value) if len(args) in (1, 2) and (len(args) == 1 or args[-1] is Ellipsis) \
                else list(args) or [Any] * len(value)
            items = [_coerce(v, h, f"{key}[{i}]", source) for i, (v, h) in enumerate(zip(value, item_hints))]
            return tuple(items) if (origin or hint) is tuple else items
    elif isinstance(hint, type) and isinstance(value, hint):
        return value
    raise ConfigError(f"{source}: {key}: expected {getattr(hint, '__name__', str(hint))}, "
                      f"got {_type_name(value)} {value!r}")


# --- writing -------------------------------------------------------------------------------------


def dump_toml(doc: Mapping[str, Any]) -> str:
    """TOML text for ``doc`` (str/int/float/bool/list values and nested tables), readable by tomllib."""
    lines: list[str] = []
    _dump_table(doc, [], lines)
    return "\n".join(lines).lstrip("\n") + "\n"


def _dump_table(table: Mapping[str, Any], path: list[str], lines: list[str]) -> None:
    scalars = [(k, v) for k, v in table.items() if not isinstance(v, Mapping)]
    tables = [(k, v) for k, v in table.items() if isinstance(v, Mapping)]
    if path and (scalars or not tables):
        lines += ["", "[" + ".".join(_key(p) for p in path) + "]"]
    for k, v in scalars:
        lines.append(f"{_key(k)} = {_value(v)}")
    for k, v in tables:
        _dump_table(v, [*path, k], lines)


def _key(k: str) -> str:
    return k if k and all(c.isalnum() or c in "-_" for c in k) else _string(k)


def _string(s: str) -> str:
    escaped = s.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n").replace("\t", "\\t")
    return f'"{escaped}"'


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} {v!r} as TOML")


def resolved_document(cfg: RunConfig, algo_config: Any | None = None) -> dict[str, Any]:
    """The config as the run folder stores it: the raw document, with every hyperparameter spelled out."""
    doc = _deep_copy(cfg.raw)
    if dataclasses.is_dataclass(algo_config) and not isinstance(algo_config, type):  # an instance, not the class
        doc["algo"] = {k: (list(v) if isinstance(v, tuple) else v)
                       for k, v in dataclasses.asdict(algo_config).items() if v is not None}
    return doc
