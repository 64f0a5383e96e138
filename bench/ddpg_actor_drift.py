"""How far the DDPG actor's output is from action 0 (the base walk) on ``gaitforge/WalkControl-v0``.

Default: train DDPG from a run config (``--config``, ``--set`` overrides as ``experiments.train``'s)
through its warm-up, then print the actor's mean and max |mu| (normalized units; x ``action_scale_deg``
for degrees) on the first 500 replay observations (walk states) after every few updates, with the
critic's mean Q there and the lengths of the episodes that ended. ``--run RUN``: the same |mu| for a
finished run's last checkpoint, on its first 2,000 replay observations.

Examples::

    .venv/bin/python bench/ddpg_actor_drift.py --set algo.ddpg.action_l2=0    # eq. 7 alone: |mu| -> ~1 in ~75 updates
    .venv/bin/python bench/ddpg_actor_drift.py                                 # configs/ddpg.toml as it is
    .venv/bin/python bench/ddpg_actor_drift.py --run runs/i12-walkstart/ddpg-seed1
"""

from __future__ import annotations

import argparse
import warnings
from pathlib import Path

import numpy as np
import torch

from algorithms.ddpg import DDPG
from experiments.config import load_config
from experiments.train import make_algorithm


def _magnitude(algo: DDPG, obs: np.ndarray) -> tuple[float, float]:
    a = np.abs(algo._propose(obs))
    return float(a.mean()), float(a.max())


def _pool_obs(algo: DDPG, n: int) -> np.ndarray:
    pool = getattr(algo.replay, "common", algo.replay)  # Parallel DDPG: the common pool
    return np.asarray(pool.obs[:n]).copy()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="configs/ddpg.toml")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--steps", type=int, default=2000, help="env steps to train (warm-up included)")
    parser.add_argument("--run", type=Path, help="measure this run's last checkpoint instead")
    args = parser.parse_args(argv)
    warnings.filterwarnings("ignore", message=".*infinity.*")
    config = args.run / "config.toml" if args.run else args.config
    cls, algo_config, env = make_algorithm(load_config(config, args.overrides))
    try:
        if args.run:
            algo = cls.load(args.run / "checkpoint.pt", env, algo_config)
            mean, top = _magnitude(algo, _pool_obs(algo, 2000))
            print(f"{args.run}: |mu| mean {mean:.4f}, max {top:.3f} (normalized units)")
            return 0
        algo = cls(env, algo_config, 0)
        lengths: list[int] = []

        def note(metrics: dict) -> None:
            lengths.append(int(metrics["episode_length"]))
        algo.learn(algo_config.learning_starts, callback=note)
        probe = _pool_obs(algo, 500)
        mean, top = _magnitude(algo, probe)
        print(f"after the warm-up ({algo.updates} update): |mu| mean {mean:.4f} max {top:.3f}; episodes {lengths}")
        marks = [algo_config.learning_starts + k for k in (25, 50, 75, 100, 150, 200, 300, 500)]
        for upto in [m for m in marks if m < args.steps] + [args.steps]:
            lengths.clear()
            algo.learn(upto, callback=note)
            mean, top = _magnitude(algo, probe)
            with torch.no_grad():
                s = torch.as_tensor(algo.obs_norm.normalize(probe))
                q = float(algo.members[0].critic(s, algo.members[0].actor(s)).mean())
            print(f"step {upto}, {algo.updates} updates: |mu| mean {mean:.3f} max {top:.3f}; Q {q:.1f}; "
                  f"episodes ended {lengths}", flush=True)
    finally:
        env.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
