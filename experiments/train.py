"""``python -m experiments.train`` / ``gaitforge-train``: train one algorithm from a run config.

Examples::

    python -m experiments.train --config configs/parallel_ddpg.toml
    python -m experiments.train --config configs/cmaes.toml --set train.budget=60 --out runs/cma
    python -m experiments.train --out runs/cma --resume            # continue after a crash or Ctrl-C
    python -m experiments.train --out runs/cma --resume --set train.budget=120   # train further

The env is built from ``[env]`` (see :func:`build_env`): for ``gaitforge/...`` ids
the gym bridge starts the local servers and agent workers itself, or attaches to
``env.servers``/``env.workers`` when the config names them. The run folder
(:mod:`experiments.run_folder`) gets the resolved config, a metrics CSV, a
checkpoint every ``train.checkpoint_every`` steps and at the end, the best
result and a learning-curve PNG.

Checkpoints are taken at the algorithm's own stopping points: the callback
returns False when one is due, the trainer saves and calls ``learn`` again
(the budget counts from the algorithm's counter). Resuming loads the last
checkpoint and continues the same chunked loop, so an interrupted and resumed
run follows the uninterrupted one.

Ctrl-C (or SIGTERM) stops at the next episode/iteration end, saves a checkpoint
and exits with 130; a second Ctrl-C stops at once without saving (the last
checkpoint stays). Exit codes: 0 done, 1 training failed, 2 bad config or
arguments, 130 interrupted.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import json
import logging
import math
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from experiments.config import (
    ConfigError,
    RunConfig,
    apply_overrides,
    build_algo_config,
    load_config,
    resolved_document,
    validate,
)
from experiments.run_folder import RunFolder, RunFolderError, default_run_dir, plot_curves

log = logging.getLogger("experiments.train")

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130


# --- algorithm and env --------------------------------------------------------------------------


def algorithm_class(name: str) -> type:
    """The algorithm class for a registry ``name`` or a ``package.module:ClassName`` path."""
    if ":" in name:
        module_name, _, attr = name.partition(":")
        try:
            cls = getattr(importlib.import_module(module_name), attr)
        except (ImportError, AttributeError) as exc:
            raise ConfigError(f"algorithm {name!r}: cannot import it ({exc})") from None
        return cls
    from algorithms import registry

    try:
        return registry.get(name)
    except KeyError:
        raise ConfigError(f"algorithm: unknown algorithm {name!r}; known: {', '.join(registry.names())}") from None


def is_gaitforge_env(env_id: str) -> bool:
    return env_id.startswith("gaitforge/")


def wants_env_factory(cls: type) -> bool:
    """Algorithms (A3C) that build one env per actor-learner take a factory ``env_fn(index) -> gym.Env``."""
    return bool(getattr(cls, "wants_env_fn", False) or getattr(cls, "env_factory", False))


class EnvFactory:
    """``env_fn(index) -> gym.Env`` for algorithms with one env per learner; ``close()`` closes all it made."""

    def __init__(self, make_one: Callable[[int], Any]) -> None:
        self._make_one = make_one
        self.made: list[Any] = []

    def __call__(self, index: int) -> Any:
        env = self._make_one(index)
        self.made.append(env)
        return env

    def close(self) -> None:
        for env in self.made:
            close_env(env)
        self.made = []


def build_env(cfg: RunConfig, *, factory: bool = False, robots: int | None = None) -> Any:
    """The env of ``cfg.env``: a ``gym.Env`` for one robot, a ``VectorEnv`` for several, or a factory.

    ``gaitforge/...`` ids go through the gym bridge (:func:`gym_bridge_env`), which
    starts local servers and workers (or attaches to ``env.workers``) and stops what
    it started on ``close()``. Other ids are stock Gymnasium envs (``gym.make``;
    ``SyncVectorEnv`` for several robots).
    With ``factory`` the result is an :class:`EnvFactory` (one robot per env).
    """
    import gymnasium as gym

    n = cfg.env.robots if robots is None else robots
    settings = dict(cfg.env.settings)
    if is_gaitforge_env(cfg.env.id):
        return gym_bridge_env(cfg, n, settings, factory=factory)
    _check_env_id(cfg)
    if factory:
        return EnvFactory(lambda index: gym.make(cfg.env.id, **settings))
    if n == 1:
        return gym.make(cfg.env.id, **settings)
    return gym.vector.SyncVectorEnv([lambda: gym.make(cfg.env.id, **settings) for _ in range(n)])


def _check_env_id(cfg: RunConfig) -> None:
    import gymnasium as gym

    try:
        gym.spec(cfg.env.id)
    except gym.error.Error as exc:
        raise ConfigError(f"{cfg.source}: env.id: {exc}") from None


def gym_bridge_env(cfg: RunConfig, robots: int, settings: dict[str, Any], *, factory: bool) -> Any:
    """The gym bridge's env for ``cfg`` (the one place that knows its factory's arguments).

    ``env.workers`` (one ``tcp://host:port`` per robot) attaches to running agent
    workers and starts nothing; without it the bridge starts a server and a worker
    per robot on localhost.
    """
    import gymnasium as gym

    import gym_bridge  # registers the gaitforge/... ids

    workers = expand_worker_addresses(cfg.env.workers)
    if workers and len(workers) != robots:
        raise ConfigError(f"{cfg.source}: env.workers: {len(workers)} worker addresses ({', '.join(workers)}) "
                          f"for env.robots = {robots}; give one worker per robot")
    _check_env_id(cfg)

    def one(index: int) -> Any:
        extra = {"worker_address": workers[index]} if workers else {}
        # Settings go in as the task's config object: gym.make would take max_episode_steps for
        # its own TimeLimit wrapper instead of handing it to the task.
        _task_cls, config_cls = gym_bridge.TASKS[cfg.env.id]
        try:
            task_config = gym_bridge.with_overrides(None, config_cls, {**settings, **extra})
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{cfg.source}: env.settings: {exc}") from None
        return gym.make(cfg.env.id, config=task_config)

    if factory:
        return EnvFactory(one)
    if robots == 1:
        return one(0)
    make_vec = getattr(gym_bridge, "make_vector_env", None)
    if make_vec is not None:
        return make_vec(cfg.env.id, num_envs=robots, worker_addresses=workers or None, **settings)
    return gym.vector.SyncVectorEnv([lambda i=i: one(i) for i in range(robots)])


def expand_worker_addresses(addresses: Sequence[str]) -> list[str]:
    """Worker addresses with each ``dns+tcp://NAME:PORT`` replaced by ``tcp://IP:PORT`` for every IP of NAME.

    That form is for a scaled docker-compose service, whose name resolves to all its
    replicas; the IPs are sorted so the robot order is stable.
    """
    import socket

    out: list[str] = []
    for address in addresses:
        if not address.startswith("dns+tcp://"):
            out.append(address)
            continue
        host, sep, port = address[len("dns+tcp://"):].rpartition(":")
        if not sep or not port.isdigit():
            raise ConfigError(f"env.workers: {address!r}: expected dns+tcp://NAME:PORT")
        try:
            infos = socket.getaddrinfo(host, int(port), socket.AF_INET, socket.SOCK_STREAM)
        except OSError as exc:
            raise ConfigError(f"env.workers: cannot resolve {host!r}: {exc}") from None
        out += [f"tcp://{ip}:{port}" for ip in sorted({info[4][0] for info in infos},
                                                       key=lambda a: tuple(int(x) for x in a.split(".")))]
    return out


def gait_params_from_action(cfg: RunConfig, action: np.ndarray) -> Any:
    """The gait-parameter task's action (normalized vector) as a ``WalkParams`` set (base params included)."""
    from gym_bridge.config import with_overrides
    from gym_bridge.gait_params import GaitParamsConfig, GaitParamsTask
    from walk_engine import load_params

    task_cfg = with_overrides(None, GaitParamsConfig, dict(cfg.env.settings))
    task = GaitParamsTask(task_cfg)
    values = {**task_cfg.base_params, **task.denormalize(np.asarray(action, dtype=float).reshape(-1))}
    return load_params().replace(**values)


def make_algorithm(cfg: RunConfig) -> tuple[type, Any, Any]:
    """The algorithm class, its validated ``Config`` instance and its env (see :func:`build_env`).

    Algorithms that want one env per learner (A3C) get an :class:`EnvFactory`, and
    ``num_workers`` = ``env.robots`` unless ``[algo]`` sets it.
    """
    cls = algorithm_class(cfg.algorithm)
    factory = wants_env_factory(cls)
    overrides = dict(cfg.algo)
    field_names = {f.name for f in dataclasses.fields(cls.Config)}
    if factory and "num_workers" in field_names and "num_workers" not in overrides:
        overrides["num_workers"] = cfg.env.robots  # one learner per robot
    algo_config = build_algo_config(cls.Config, overrides, cfg.source, cfg.algorithm)
    env = build_env(cfg, factory=factory)
    if cfg.train.x0_from_env and "x0" in field_names and not getattr(algo_config, "x0", None):
        try:
            algo_config = dataclasses.replace(algo_config, x0=tuple(start_observation(env, cfg.train.seed)))
        except BaseException:
            close_env(env)
            raise
    return cls, algo_config, env


def start_observation(env: Any, seed: int) -> list[float]:
    """The env's first reset observation (robot 0 of a vector env), as floats."""
    obs, _info = env.reset(seed=seed)
    arr = np.asarray(obs, dtype=float)
    return (arr[0] if arr.ndim > 1 else arr).reshape(-1).tolist()


def close_env(env: Any) -> None:
    close = getattr(env, "close", None)
    if callable(close):
        try:
            close()
        except Exception as exc:
            log.warning("closing the env failed: %s", exc)


# --- the training loop --------------------------------------------------------------------------


@dataclass
class TrainResult:
    """What :func:`train` did. ``step`` is the algorithm's step counter at the end."""

    run_dir: Path
    step: int
    episodes: int
    interrupted: bool
    best_score: float | None
    wall_s: float


class _Interrupt:
    """SIGINT/SIGTERM: the first asks the loop to stop at the next callback; the second raises."""

    def __init__(self) -> None:
        self.requested = False
        self._old: dict[int, Any] = {}

    def __enter__(self) -> _Interrupt:
        if threading.current_thread() is threading.main_thread():  # signals only reach the main thread
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum: int, _frame: object) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        log.warning("%s: stopping at the next episode end and saving a checkpoint (again: stop now)",
                    signal.Signals(signum).name)

    def __exit__(self, *exc: object) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)


def best_summary(best: dict[str, Any]) -> dict[str, Any]:
    """The JSON-able part of ``Algorithm.best()``: scalars, and vectors of up to 256 numbers."""
    out: dict[str, Any] = {}
    for k, v in best.items():
        if isinstance(v, (bool, int, float, str)) or v is None:
            out[k] = v
        else:
            arr = _as_array(v)
            if arr is not None and arr.size <= 256:
                out[k] = arr.tolist()
    return out


def _as_array(v: Any) -> np.ndarray | None:
    try:
        if hasattr(v, "detach"):
            v = v.detach().cpu().numpy()
        arr = np.asarray(v)
    except (TypeError, ValueError):
        return None
    return arr if arr.dtype.kind in "fiu" else None


def best_score(best: dict[str, Any]) -> float | None:
    for key in ("score", "reward", "return", "fitness"):
        v = best.get(key)
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            return float(v)
    return None


def save_best(run: RunFolder, algo: Any, cfg: RunConfig, step: int) -> float | None:
    """Write best.pt / best.json (and best_params.toml on the gait-parameter task); returns its score."""
    import torch

    best = algo.best()
    if not best:
        return None
    torch.save(best, run.best_path)
    summary = best_summary(best)
    summary["step"] = step
    run.write_best_info(summary)
    params_file = write_best_params(run, cfg, best)
    if params_file is not None:
        log.info("best parameter set -> %s", params_file)
    return best_score(best)


def write_best_params(run: RunFolder, cfg: RunConfig, best: dict[str, Any]) -> Path | None:
    """Gait-parameter task: the best vector as a walk parameter file (best_params.toml)."""
    if best.get("kind") != "params" or not cfg.env.id.startswith("gaitforge/GaitParams"):
        return None
    vector = _as_array(best.get("params"))
    if vector is None:
        return None
    from walk_engine import save_params

    params = gait_params_from_action(cfg, vector).replace(
        name=f"{cfg.algorithm} best (score {best_score(best)}, step {best.get('step')})")
    save_params(params, run.best_params_path)
    return run.best_params_path


def train(cfg: RunConfig, run_dir: str | Path, *, resume: bool = False,
          progress: bool | None = None) -> TrainResult:
    """Train ``cfg`` into ``run_dir`` (resuming its checkpoint with ``resume``). See the module doc."""
    import torch

    run = RunFolder(run_dir).create()
    cls, algo_config, env = make_algorithm(cfg)
    start_wall = time.monotonic()
    try:
        torch.manual_seed(cfg.train.seed)
        info = run.checkpoint_info() if resume else None
        if resume and info is not None:
            algo = cls.load(run.checkpoint_path, env, algo_config)
            kept = run.truncate_metrics(info["step"])
            log.info("resumed %s from step %d (%d metrics rows kept)", run.path, info["step"], kept)
            step, episodes = int(info["step"]), int(info.get("episodes", 0))
            wall_before_s = float(info.get("wall_s", 0.0))
        else:
            if resume:
                log.warning("%s has no checkpoint yet: starting from scratch", run.path)
            if run.metrics_path.exists():
                run.metrics_path.unlink()
            algo = cls(env, algo_config, cfg.train.seed)
            step, episodes, wall_before_s = 0, 0, 0.0
        run.write_config(resolved_document(cfg, algo_config))
        if is_gaitforge_env(cfg.env.id) and not run.default_params_path.exists():
            snapshot_default_params(run)
        result = _learn_loop(cfg, run, algo, env, step, episodes, wall_before_s, start_wall,
                             cfg.train.progress if progress is None else progress)
    finally:
        close_env(env)
    write_curve(run, cfg)
    return result


def snapshot_default_params(run: RunFolder) -> None:
    """Keep the engine's default walk parameter file as it is now (it is the run's starting point or base walk)."""
    import shutil
    from importlib import resources

    shutil.copyfile(str(resources.files("walk_engine") / "params" / "default.toml"), run.default_params_path)


def _learn_loop(cfg: RunConfig, run: RunFolder, algo: Any, env: Any, step: int, episodes: int,
                wall_before_s: float, start_wall: float, progress: bool) -> TrainResult:
    from tqdm import tqdm

    budget, every = cfg.train.budget, cfg.train.checkpoint_every
    state = {"step": step, "episodes": episodes, "reward": math.nan, "why": None}
    bar = tqdm(total=budget, initial=min(step, budget), unit="step", disable=not progress, dynamic_ncols=True,
               desc=f"{cfg.algorithm} {cfg.env.id}", file=sys.stderr)
    best: float | None = None

    with _Interrupt() as interrupt:
        def callback(metrics: dict[str, Any]) -> bool:
            new_step = int(metrics.get("step", state["step"]))
            state["episodes"] = int(metrics.get("episodes", state["episodes"]))
            state["reward"] = float(metrics.get("reward", math.nan))
            row = dict(metrics)
            row["wall_s"] = wall_before_s + time.monotonic() - start_wall
            run.append_metrics(row)
            bar.update(max(0, min(new_step, budget) - bar.n))
            bar.set_postfix(reward=f"{state['reward']:.3g}", ep=state["episodes"])
            previous, state["step"] = state["step"], new_step
            if interrupt.requested:
                state["why"] = "interrupt"
                return False
            if every > 0 and new_step < budget and new_step // every > previous // every:
                state["why"] = "checkpoint"
                return False
            return True

        try:
            while True:
                state["why"] = None
                before = state["step"]
                try:
                    algo.learn(budget, callback)
                except Exception:
                    if not interrupt.requested:
                        raise
                    # A terminal Ctrl-C reaches the servers/workers too; the env then fails mid-step.
                    # That state is not a consistent checkpoint: keep the last one.
                    log.warning("the env failed after the interrupt; the last checkpoint (step %d) stays",
                                (run.checkpoint_info() or {}).get("step", 0))
                    state["why"] = "interrupt"
                    raise KeyboardInterrupt from None
                state["step"] = algorithm_step(algo, state["step"])
                checkpoint(run, algo, state, wall_before_s + time.monotonic() - start_wall)
                best = save_best(run, algo, cfg, state["step"])
                write_curve(run, cfg)
                if state["why"] != "checkpoint" or state["step"] == before:
                    break
        finally:
            bar.close()
    interrupted = state["why"] == "interrupt"
    return TrainResult(run.path, state["step"], state["episodes"], interrupted, best,
                       wall_before_s + time.monotonic() - start_wall)


def algorithm_step(algo: Any, fallback: int) -> int:
    """The algorithm's own step counter (steps or evaluations) when it exposes one, else ``fallback``.

    The last callback can be older than the counter (steps after the last episode end).
    """
    for name in ("steps", "evaluations", "num_steps"):
        v = getattr(algo, name, None)
        if isinstance(v, int) and not isinstance(v, bool):
            return v
    return fallback


def checkpoint(run: RunFolder, algo: Any, state: dict[str, Any], wall_s: float) -> None:
    info = {"step": state["step"], "episodes": state["episodes"], "wall_s": wall_s,
            "saved_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    run.save_checkpoint(algo.save, info)
    log.info("checkpoint at step %d -> %s", state["step"], run.checkpoint_path)


def write_curve(run: RunFolder, cfg: RunConfig) -> Path | None:
    rows = run.read_metrics()
    if not rows:
        return None
    steps = [r.get("step", math.nan) for r in rows]
    rewards = [r.get("reward", math.nan) for r in rows]
    x_label = "evaluations" if cfg.algorithm == "cmaes" else "env steps"
    return plot_curves([(cfg.algorithm, steps, rewards)], run.curve_path, x_label=x_label,
                       title=f"{cfg.algorithm} on {cfg.env.id} (seed {cfg.train.seed})")


# --- CLI -----------------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m experiments.train", description=__doc__.split("\n\n")[0],
                                 epilog="Exit codes: 0 done, 1 failed, 2 bad config, 130 interrupted.")
    ap.add_argument("--config", metavar="TOML", help="run config (configs/*.toml); with --resume: the run's own")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="override a config value, e.g. train.budget=1000 or algo.actor_lr=3e-4 (repeatable)")
    ap.add_argument("--out", metavar="DIR", help="run folder (default runs/<config>-<UTC time>)")
    ap.add_argument("--resume", action="store_true", help="continue the run folder --out from its checkpoint")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    ap.add_argument("-v", "--verbose", action="store_true")
    return ap


def resolve_cli_config(args: argparse.Namespace) -> tuple[RunConfig, Path]:
    """The config and run folder the arguments ask for (``--resume`` reads the run's own config)."""
    if args.resume:
        if not args.out:
            raise ConfigError("--resume needs --out RUN_DIR (the run folder to continue)")
        run = RunFolder(args.out)
        if args.config is None:
            doc = run.read_config_doc()
            source = str(run.config_path)
            return validate(apply_overrides(doc, args.overrides, source), source), run.path
        return load_config(args.config, args.overrides), run.path
    if args.config is None:
        raise ConfigError("--config TOML is required (e.g. configs/cmaes.toml)")
    cfg = load_config(args.config, args.overrides)
    return cfg, Path(args.out) if args.out else default_run_dir(args.config)


def main(argv: Sequence[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s", stream=sys.stderr)
    try:
        cfg, run_dir = resolve_cli_config(args)
        if (run_dir / "config.toml").exists() and not args.resume:
            raise ConfigError(f"{run_dir} already holds a run; use --resume to continue it or another --out")
        # Fail on a bad algorithm or [algo] key before anything is started or written.
        build_algo_config(algorithm_class(cfg.algorithm).Config, cfg.algo, cfg.source, cfg.algorithm)
    except (ConfigError, RunFolderError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    run_dir.mkdir(parents=True, exist_ok=True)
    handler = logging.FileHandler(run_dir / "train.log")
    handler.setFormatter(logging.Formatter("%(asctime)s %(name)s %(levelname)s %(message)s"))
    logging.getLogger().addHandler(handler)
    log.info("run folder %s: %s on %s, %d robot(s), budget %d, seed %d", run_dir, cfg.algorithm, cfg.env.id,
             cfg.env.robots, cfg.train.budget, cfg.train.seed)
    try:
        result = train(cfg, run_dir, resume=args.resume, progress=False if args.no_progress else None)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"stopped; resume from the last checkpoint with: python -m experiments.train --out {run_dir} "
              "--resume", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as exc:
        log.exception("training failed")
        print(f"training failed: {exc}\n(run folder {run_dir}; resume with --resume once fixed)", file=sys.stderr)
        return EXIT_FAILED
    finally:
        logging.getLogger().removeHandler(handler)
        handler.close()
    summary = {"run": str(result.run_dir), "step": result.step, "episodes": result.episodes,
               "best_score": result.best_score, "wall_s": round(result.wall_s, 1), "interrupted": result.interrupted}
    print(json.dumps(summary))
    if result.interrupted:
        print(f"interrupted at step {result.step}; continue with: python -m experiments.train --out {run_dir} "
              "--resume", file=sys.stderr)
        return EXIT_INTERRUPTED
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
