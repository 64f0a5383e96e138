"""How much action noise the walk tolerates in ``gaitforge/GaitPolicy-v0`` (and that action 0 is the base walk).

For each noise level, ``--seeds`` episodes of ``--steps`` env steps (0.1 s each) over a real
local server and worker, with actions drawn every step: ``gauss:S`` (normal, std S, clipped
to [-1, 1], what DDPG-style exploration adds to a zero policy), ``uniform`` (a uniform random
warm-up), or ``zero`` (the base walk). Printed: falls, and the forward distance (m, ground
truth from the reset) of each episode; for ``zero`` it also walks WalkControl with zero
offsets over the same cycles, which must match.

Examples::

    .venv/bin/python bench/gait_policy_noise.py                                  # zero, gauss 0.03 and 0.1
    .venv/bin/python bench/gait_policy_noise.py --noise uniform gauss:0.3 --scale 0.05 --seeds 10
"""

from __future__ import annotations

import argparse
import warnings
from collections.abc import Callable

import numpy as np

import gym_bridge


def _episode(env: gym_bridge.GaitforgeEnv, seed: int, steps: int,
             draw: Callable[[], np.ndarray]) -> tuple[bool, float]:
    env.reset(seed=seed)
    start = env.GetState()["torso_pos_m"].copy()
    info: dict = {"fell": False}
    for _ in range(steps):
        _, _, terminated, truncated, info = env.step(draw())
        if terminated or truncated:
            break
    return bool(info["fell"]), float(env.GetState()["torso_pos_m"][0] - start[0])


def _sampler(noise: str, n: int, rng: np.random.Generator) -> Callable[[], np.ndarray]:
    """The action draw of a ``--noise`` value: zero, uniform or gauss:STD."""
    if noise == "zero":
        return lambda: np.zeros(n, np.float32)
    if noise == "uniform":
        return lambda: rng.uniform(-1.0, 1.0, n).astype(np.float32)
    if noise.startswith("gauss:"):
        std = float(noise.split(":", 1)[1])
        return lambda: np.clip(rng.normal(0.0, std, n), -1.0, 1.0).astype(np.float32)
    raise ValueError(f"unknown noise {noise!r} (zero, uniform or gauss:STD)")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--noise", nargs="+", default=["zero", "gauss:0.03", "gauss:0.1"],
                        help="zero, uniform or gauss:STD (action units)")
    parser.add_argument("--scale", type=float, default=gym_bridge.GaitPolicyConfig.action_scale,
                        help="GaitPolicyConfig.action_scale")
    parser.add_argument("--seeds", type=int, default=5, help="episodes per noise level (seeds 0..N-1)")
    parser.add_argument("--steps", type=int, default=100, help="env steps per episode (0.1 s each)")
    args = parser.parse_args(argv)
    warnings.filterwarnings("ignore", message=".*infinity.*")
    env = gym_bridge.GaitPolicyEnv(action_scale=args.scale, max_episode_steps=args.steps)
    n = env.action_space.shape[0]
    try:
        for noise in args.noise:
            try:
                draw = _sampler(noise, n, np.random.default_rng(0))
            except ValueError as exc:
                parser.error(str(exc))
            runs = [_episode(env, seed, args.steps, draw) for seed in range(args.seeds)]
            falls = sum(fell for fell, _ in runs)
            print(f"{noise:>12} scale {args.scale:g}: {falls}/{len(runs)} fell; distances m "
                  + " ".join(f"{d:.2f}{'F' if fell else ''}" for fell, d in runs), flush=True)
            if noise == "zero":
                cycles = args.steps * env.task.config.cycles_per_step
                control = gym_bridge.WalkControlEnv(max_episode_steps=cycles)
                try:
                    base = [_episode(control, seed, cycles, lambda: np.zeros(8, np.float32))
                            for seed in range(args.seeds)]
                finally:
                    control.close()
                print(f"{'WalkControl 0':>12}: {sum(f for f, _ in base)}/{len(base)} fell; distances m "
                      + " ".join(f"{d:.2f}" for _, d in base), flush=True)
    finally:
        env.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
