"""RLlib PPO (new API stack, torch) on ``gaitforge/WalkControl-v0``, the env unchanged.

Each RLlib env runner (a Ray actor) builds its envs through gaitforge's public API,
``gym_bridge.make_env("gaitforge/WalkControl-v0", **env_config)``; the first ``reset`` of each
env starts that env's own server and agent worker on the runner's node (gaitforge's default),
and closing the env stops them. RLlib steps the envs through Gymnasium's ``SyncVectorEnv``
(``gym_env_vectorize_mode="sync"``, RLlib's default), i.e. one plain ``gym.Env`` per slot::

    .venv/bin/python examples/rllib_ppo.py                         # 2 env runners, 3 iterations
    .venv/bin/python examples/rllib_ppo.py --iterations 1 --train-batch-size 200 --out runs/rllib_ppo
    .venv/bin/python examples/rllib_ppo.py --address auto          # on a running Ray cluster

Prints one line per iteration (env steps sampled, episode return and length means, wall time)
and, at the end, the server/worker processes the envs started and how many of them are left
after ``algo.stop()`` and ``ray.shutdown()`` (exit status 1 if any).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

ENV_ID = "gaitforge/WalkControl-v0"
#: The name the env creator is registered under in RLlib's (Tune's) env registry.
RLLIB_ENV_NAME = "gaitforge-walk"


def make_gaitforge_env(env_config: dict[str, Any]) -> Any:
    """RLlib's env creator: one ``WalkControl-v0`` robot, ``env_config`` = its config's fields.

    ``env_config`` is RLlib's ``EnvContext`` (a dict, plus ``worker_index`` etc. as attributes):
    only its keys reach the env, as keyword overrides of :class:`gym_bridge.WalkControlConfig`.
    """
    import gym_bridge

    return gym_bridge.make_env(ENV_ID, **dict(env_config))


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--iterations", type=int, default=3, help="PPO training iterations (default %(default)s)")
    ap.add_argument("--env-runners", type=int, default=2, help="RLlib env runners, one robot each (default %(default)s)")
    ap.add_argument("--train-batch-size", type=int, default=400,
                    help="env steps sampled per iteration, all runners together (default %(default)s)")
    ap.add_argument("--seed", type=int, default=0, help="RLlib seed (default %(default)s)")
    ap.add_argument("--max-episode-steps", type=int, default=100,
                    help="the env's time limit, env steps of 20 ms (default %(default)s = 2 s)")
    ap.add_argument("--settle-s", type=float, default=0.2, help="standing time after each reset, s (default %(default)s)")
    ap.add_argument("--out", metavar="DIR", help="save the final checkpoint there (default: none)")
    ap.add_argument("--address", help="Ray cluster to join (e.g. auto); default: a private local Ray instance")
    ap.add_argument("--num-cpus", type=int, default=None,
                    help="CPUs of the private Ray instance (default: env runners + 1, the learner's)")
    return ap


def process_alive(pid: int) -> bool:
    """``pid`` runs (exists and is no zombie)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def runner_stack_pids(runner: Any) -> list[int]:
    """PIDs of the servers and workers the envs of one RLlib env runner started (empty if it has no env)."""
    env = getattr(runner, "env", None)
    if env is None:
        return []
    pids: list[int] = []
    for one in getattr(env.unwrapped, "envs", []):
        stack = one.unwrapped.local_stack
        if stack is not None:
            pids += stack.pids["servers"] + stack.pids["workers"]
    return pids


def iteration_line(i: int, result: dict[str, Any], wall_s: float) -> dict[str, Any]:
    """The numbers printed for one iteration (NaN where RLlib has none yet, e.g. no episode ended)."""
    from ray.rllib.utils.metrics import (
        ENV_RUNNER_RESULTS,
        EPISODE_LEN_MEAN,
        EPISODE_RETURN_MEAN,
        NUM_ENV_STEPS_SAMPLED,
        NUM_ENV_STEPS_SAMPLED_LIFETIME,
        NUM_EPISODES,
    )

    runners = result.get(ENV_RUNNER_RESULTS, {})

    def number(key: str) -> float:
        try:
            return float(runners.get(key, math.nan))  # numpy scalars in RLlib's results
        except (TypeError, ValueError):
            return math.nan

    def count(key: str) -> int:
        value = number(key)
        return int(value) if math.isfinite(value) else 0

    return {"iteration": i, "env_steps": count(NUM_ENV_STEPS_SAMPLED),
            "env_steps_lifetime": count(NUM_ENV_STEPS_SAMPLED_LIFETIME), "episodes": count(NUM_EPISODES),
            "episode_return_mean": round(number(EPISODE_RETURN_MEAN), 4),
            "episode_len_mean": round(number(EPISODE_LEN_MEAN), 2),
            "time_this_iter_s": round(float(result.get("time_this_iter_s", math.nan)), 2),
            "wall_s": round(wall_s, 2)}


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.iterations < 1 or args.env_runners < 1 or args.train_batch_size < 1:
        print("--iterations, --env-runners and --train-batch-size must be >= 1", file=sys.stderr)
        return 2
    import ray
    from ray import tune
    from ray.rllib.algorithms.ppo import PPOConfig

    start = time.monotonic()
    if args.address:
        ray.init(address=args.address)
    else:
        # address "local": a new instance even when another Ray cluster runs on this machine (plain
        # ray.init() would join that one); loopback only, no dashboard.
        ray.init(address="local", num_cpus=args.num_cpus or args.env_runners + 1, include_dashboard=False,
                 _node_ip_address="127.0.0.1")
    tune.register_env(RLLIB_ENV_NAME, make_gaitforge_env)
    env_config = {"max_episode_steps": args.max_episode_steps, "settle_s": args.settle_s}
    fragment = max(1, math.ceil(args.train_batch_size / args.env_runners))
    config = (
        PPOConfig()
        .api_stack(enable_rl_module_and_learner=True, enable_env_runner_and_connector_v2=True)
        .framework("torch")
        .environment(RLLIB_ENV_NAME, env_config=env_config)
        .env_runners(num_env_runners=args.env_runners, num_envs_per_env_runner=1, num_cpus_per_env_runner=1,
                     rollout_fragment_length=fragment, sample_timeout_s=300.0)
        .training(train_batch_size_per_learner=fragment * args.env_runners,
                  minibatch_size=min(128, fragment * args.env_runners), num_epochs=4, lr=3e-4)
        .rl_module(model_config={"fcnet_hiddens": [64, 64]})
        .debugging(seed=args.seed)
    )
    started: set[int] = set()
    algo = None
    try:
        algo = config.build_algo()
        print(f"PPO on {ENV_ID}: {args.env_runners} env runners, {fragment * args.env_runners} env steps per "
              f"iteration, env_config {env_config}", flush=True)
        for i in range(1, args.iterations + 1):
            t0 = time.monotonic()
            result = algo.train()
            print("iteration " + json.dumps(iteration_line(i, result, time.monotonic() - t0)), flush=True)
            for pids in algo.env_runner_group.foreach_env_runner(runner_stack_pids):
                started.update(pids)
        if args.out:
            path = algo.save_to_path(str(Path(args.out).resolve()))
            print(f"checkpoint -> {path}")
    finally:
        if algo is not None:
            algo.stop()
        ray.shutdown()
    deadline = time.monotonic() + 10.0  # SIGTERM'd children may take a moment to exit
    while any(process_alive(p) for p in started) and time.monotonic() < deadline:
        time.sleep(0.2)
    left = sorted(p for p in started if process_alive(p))
    print(f"gaitforge processes started by the envs: {len(started)}; left after shutdown: {len(left)} {left or ''}")
    print(f"total wall {time.monotonic() - start:.1f} s (pid {os.getpid()})")
    return 1 if left or not started else 0


if __name__ == "__main__":
    sys.exit(main())
