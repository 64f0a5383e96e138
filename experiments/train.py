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

The trainer reads the learner only through the ``algorithms.Algorithm``
contract: ``progress()`` (the budget counter in the class's ``progress_unit``,
episodes, latest and best score), ``best()``, ``save``/``load`` and the class
attributes ``progress_unit`` and ``wants_env_fn``.

Ctrl-C (or SIGTERM) stops at the next episode/iteration end, saves a checkpoint
and exits with 130; a second Ctrl-C stops at once without saving (the last
checkpoint stays). Exit codes (:mod:`experiments.cli`): 0 done, 1 training
failed, 2 bad config or arguments, 130 interrupted.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import json
import logging
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from algorithms import Algorithm, ProgressUnit
from experiments.cli import (
    EXIT_INTERRUPTED,
    EXIT_OK,
    StopRequest,
    add_verbose_flag,
    log_to_file,
    run_command,
    setup_logging,
    usage_error,
)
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

#: The x axis of a learning curve for each ``Algorithm.progress_unit``.
PROGRESS_AXIS: dict[ProgressUnit, str] = {"env_steps": "env steps", "episodes": "episodes"}


# --- algorithm and env --------------------------------------------------------------------------


def algorithm_class(name: str) -> type[Algorithm]:
    """The algorithm class for a registry ``name`` or a ``package.module:ClassName`` path (an ``Algorithm``)."""
    if ":" in name:
        module_name, _, attr = name.partition(":")
        try:
            cls = getattr(importlib.import_module(module_name), attr)
        except (ImportError, AttributeError) as exc:
            raise ConfigError(f"algorithm {name!r}: cannot import it ({exc})") from None
        if not (isinstance(cls, type) and issubclass(cls, Algorithm)):
            raise ConfigError(f"algorithm {name!r}: not a subclass of algorithms.Algorithm")
        return cls
    from algorithms import registry

    try:
        return registry.get(name)
    except KeyError:
        raise ConfigError(f"algorithm: unknown algorithm {name!r}; known: {', '.join(registry.names())}") from None


def is_gaitforge_env(env_id: str) -> bool:
    return env_id.startswith("gaitforge/")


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
    workers and starts nothing; ``env.backend = "ray"`` places each robot as a Ray actor on
    the cluster at ``env.address``; otherwise the bridge starts a server and a worker per
    robot on localhost. Several robots make a vector env, which replaces a failed robot
    (``env.restart_failed``).
    """
    import gymnasium as gym

    import gym_bridge  # registers the gaitforge/... ids

    workers = expand_worker_addresses(cfg.env.workers)
    if workers and len(workers) != robots:
        raise ConfigError(f"{cfg.source}: env.workers: {len(workers)} worker addresses ({', '.join(workers)}) "
                          f"for env.robots = {robots}; give one worker per robot")
    _check_env_id(cfg)
    on_ray = cfg.env.backend == "ray"

    def task_config(index: int) -> Any:
        # Settings go in as the task's config object: gym.make would take max_episode_steps for
        # its own TimeLimit wrapper instead of handing it to the task.
        return gaitforge_task_config(cfg, {**settings, **({"worker_address": workers[index]} if workers else {})})

    def one(index: int) -> Any:
        config = task_config(index)
        if not on_ray:
            return gym.make(cfg.env.id, config=config)
        from gym_bridge.ray_backend import RayRobots

        world = RayRobots(config, 1, address=cfg.env.address, cpus_per_robot=cfg.env.cpus_per_robot).worlds[0]
        try:
            return gym.make(cfg.env.id, config=config, world=world)  # closing the env ends the robot's actor
        except BaseException:
            world.close()
            raise

    if factory:
        return EnvFactory(one)
    if robots == 1:
        return one(0)
    task_config(0)  # the settings' errors as ConfigError, before anything starts
    return gym_bridge.make_vector_env(cfg.env.id, num_envs=robots, worker_addresses=workers or None,
                                      backend=cfg.env.backend, ray_address=cfg.env.address or None,
                                      cpus_per_robot=cfg.env.cpus_per_robot, restart_failed=cfg.env.restart_failed,
                                      **settings)


def gaitforge_task_config(cfg: RunConfig, settings: dict[str, Any] | None = None) -> Any:
    """The gaitforge task's config dataclass from ``settings`` (default ``env.settings``); bad ones are a ConfigError."""
    import gym_bridge

    if cfg.env.id not in gym_bridge.TASKS:
        raise ConfigError(f"{cfg.source}: env.id: unknown gaitforge env {cfg.env.id!r}; known: {sorted(gym_bridge.TASKS)}")
    _task_cls, config_cls = gym_bridge.TASKS[cfg.env.id]
    try:
        return gym_bridge.with_overrides(None, config_cls, dict(cfg.env.settings) if settings is None else settings)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{cfg.source}: env.settings: {exc}") from None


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
        ips = {str(info[4][0]) for info in infos}  # AF_INET: (ip, port) pairs
        out += [f"tcp://{ip}:{port}" for ip in sorted(ips, key=lambda a: tuple(int(x) for x in a.split(".")))]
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


def make_algorithm(cfg: RunConfig) -> tuple[type[Algorithm], Any, Any]:
    """The algorithm class, its validated ``Config`` instance and its env (see :func:`build_env`).

    Algorithms that want one env per learner (A3C) get an :class:`EnvFactory`, and
    ``num_workers`` = ``env.robots`` unless ``[algo]`` sets it.
    """
    cls = algorithm_class(cfg.algorithm)
    factory = cls.wants_env_fn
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
    """What :func:`train` did: the learner's ``progress()`` at the end (``step``: its budget counter)."""

    run_dir: Path
    step: int
    episodes: int
    interrupted: bool
    best_score: float | None  # None: no chunk of training finished
    wall_s: float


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


def save_best(run: RunFolder, algo: Algorithm, cfg: RunConfig, step: int) -> float:
    """Write best.pt / best.json (and best_params.toml on the gait-parameter task); returns its score."""
    import torch

    best = algo.best()
    torch.save(best, run.best_path)
    summary = best_summary(best)
    summary["step"] = step
    run.write_best_info(summary)
    params_file = write_best_params(run, cfg, best)
    if params_file is not None:
        log.info("best parameter set -> %s", params_file)
    return float(best["score"])


def write_best_params(run: RunFolder, cfg: RunConfig, best: dict[str, Any]) -> Path | None:
    """Gait-parameter task: the best vector as a walk parameter file (best_params.toml)."""
    if best.get("kind") != "params" or not cfg.env.id.startswith("gaitforge/GaitParams"):
        return None
    vector = _as_array(best.get("params"))
    if vector is None:
        return None
    from walk_engine import save_params

    params = gait_params_from_action(cfg, vector).replace(
        name=f"{cfg.algorithm} best (score {float(best['score'])}, step {best.get('step')})")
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
            wall_before_s = float(info.get("wall_s", 0.0))
        else:
            if resume:
                log.warning("%s has no checkpoint yet: starting from scratch", run.path)
            if run.metrics_path.exists():
                run.metrics_path.unlink()
            algo = cls(env, algo_config, cfg.train.seed)
            wall_before_s = 0.0
        run.write_config(resolved_document(cfg, algo_config))
        if is_gaitforge_env(cfg.env.id) and not run.default_params_path.exists():
            snapshot_default_params(run)
        result = _learn_loop(cfg, run, algo, env, wall_before_s, start_wall,
                             cfg.train.progress if progress is None else progress)
    finally:
        close_env(env)
    write_curve(run, cfg, cls.progress_unit)
    return result


def snapshot_default_params(run: RunFolder) -> None:
    """Keep the engine's default walk parameter file as it is now (it is the run's starting point or base walk)."""
    import shutil
    from importlib import resources

    shutil.copyfile(str(resources.files("walk_engine") / "params" / "default.toml"), run.default_params_path)


@dataclass
class _LoopState:
    """The training loop's view of the learner between callbacks."""

    step: int  # the budget counter (Progress.budget_used)
    episodes: int
    reward: float = math.nan
    why: str | None = None  # why learn() returned: "checkpoint", "interrupt" or None (budget reached)


def _learn_loop(cfg: RunConfig, run: RunFolder, algo: Algorithm, env: Any, wall_before_s: float, start_wall: float,
                progress: bool) -> TrainResult:
    from tqdm import tqdm

    budget, every = cfg.train.budget, cfg.train.checkpoint_every
    at_start = algo.progress()
    state = _LoopState(at_start.budget_used, at_start.num_episodes)
    unit = PROGRESS_AXIS[algo.progress_unit].removesuffix("s")
    bar = tqdm(total=budget, initial=min(state.step, budget), unit=unit, disable=not progress, dynamic_ncols=True,
               desc=f"{cfg.algorithm} {cfg.env.id}", file=sys.stderr)
    best: float | None = None

    with StopRequest() as stop:
        def callback(metrics: dict[str, Any]) -> bool:
            now = algo.progress()
            state.episodes, state.reward = now.num_episodes, now.last_reward
            row = dict(metrics)
            row["wall_s"] = wall_before_s + time.monotonic() - start_wall
            failures = getattr(env, "robot_failures", None)
            if failures is not None:
                row["robot_failures"] = failures  # robots replaced so far (gym_bridge.vector)
            run.append_metrics(row)
            bar.update(max(0, min(now.budget_used, budget) - bar.n))
            bar.set_postfix(reward=f"{state.reward:.3g}", ep=state.episodes)
            previous, state.step = state.step, now.budget_used
            if stop.requested:
                state.why = "interrupt"
                return False
            if every > 0 and now.budget_used < budget and now.budget_used // every > previous // every:
                state.why = "checkpoint"
                return False
            return True

        try:
            while True:
                state.why = None
                before = state.step
                try:
                    algo.learn(budget, callback)
                except Exception:
                    if not stop.requested:
                        raise
                    # A terminal Ctrl-C reaches the servers/workers too; the env then fails mid-step.
                    # That state is not a consistent checkpoint: keep the last one.
                    log.warning("the env failed after the interrupt; the last checkpoint (step %d) stays",
                                (run.checkpoint_info() or {}).get("step", 0))
                    state.why = "interrupt"
                    raise KeyboardInterrupt from None
                # The counter can be ahead of the last callback (steps after the last episode end).
                now = algo.progress()
                state.step, state.episodes = now.budget_used, now.num_episodes
                checkpoint(run, algo, state, wall_before_s + time.monotonic() - start_wall)
                best = save_best(run, algo, cfg, state.step)
                write_curve(run, cfg, algo.progress_unit)
                if state.why != "checkpoint" or state.step == before:
                    break
        finally:
            bar.close()
    return TrainResult(run.path, state.step, state.episodes, state.why == "interrupt", best,
                       wall_before_s + time.monotonic() - start_wall)


def checkpoint(run: RunFolder, algo: Algorithm, state: _LoopState, wall_s: float) -> None:
    info = {"step": state.step, "episodes": state.episodes, "wall_s": wall_s,
            "saved_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    run.save_checkpoint(algo.save, info)
    log.info("checkpoint at step %d -> %s", state.step, run.checkpoint_path)


def write_curve(run: RunFolder, cfg: RunConfig, unit: ProgressUnit) -> Path | None:
    """learning_curve.png: the metrics' reward over their ``step`` (in the learner's ``unit``)."""
    rows = run.read_metrics()
    if not rows:
        return None
    steps = [r.get("step", math.nan) for r in rows]
    rewards = [r.get("reward", math.nan) for r in rows]
    return plot_curves([(cfg.algorithm, steps, rewards)], run.curve_path, x_label=PROGRESS_AXIS[unit],
                       title=f"{cfg.algorithm} on {cfg.env.id} (seed {cfg.train.seed})")


# --- CLI -----------------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m experiments.train", description=(__doc__ or "").split("\n\n")[0],
                                 epilog="Exit codes: 0 done, 1 failed, 2 bad config, 130 interrupted.")
    ap.add_argument("--config", metavar="TOML", help="run config (configs/*.toml); with --resume: the run's own")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="override a config value, e.g. train.budget=1000 or algo.actor_lr=3e-4 (repeatable)")
    ap.add_argument("--out", metavar="DIR", help="run folder (default runs/<config>-<UTC time>)")
    ap.add_argument("--resume", action="store_true", help="continue the run folder --out from its checkpoint")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_verbose_flag(ap)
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
    args = build_parser().parse_args(argv)
    setup_logging(args.verbose)
    try:
        cfg, run_dir = resolve_cli_config(args)
        if (run_dir / "config.toml").exists() and not args.resume:
            raise ConfigError(f"{run_dir} already holds a run; use --resume to continue it or another --out")
        # Fail on a bad algorithm or [algo] key before anything is started or written.
        build_algo_config(algorithm_class(cfg.algorithm).Config, cfg.algo, cfg.source, cfg.algorithm)
    except (ConfigError, RunFolderError) as exc:
        return usage_error(exc)
    run_dir.mkdir(parents=True, exist_ok=True)
    resume_hint = f"python -m experiments.train --out {run_dir} --resume"

    def work() -> int:
        log.info("run folder %s: %s on %s, %d robot(s), budget %d, seed %d", run_dir, cfg.algorithm, cfg.env.id,
                 cfg.env.robots, cfg.train.budget, cfg.train.seed)
        result = train(cfg, run_dir, resume=args.resume, progress=False if args.no_progress else None)
        summary = {"run": str(result.run_dir), "step": result.step, "episodes": result.episodes,
                   "best_score": result.best_score, "wall_s": round(result.wall_s, 1),
                   "interrupted": result.interrupted}
        print(json.dumps(summary))
        if result.interrupted:
            print(f"interrupted at step {result.step}; continue with: {resume_hint}", file=sys.stderr)
            return EXIT_INTERRUPTED
        return EXIT_OK

    with log_to_file(run_dir / "train.log"):
        return run_command(work, usage_errors=(ConfigError,),
                           interrupted=f"stopped; resume from the last checkpoint with: {resume_hint}",
                           failed="training failed", hint=f"(run folder {run_dir}; resume with --resume once fixed)")


if __name__ == "__main__":
    sys.exit(main())
