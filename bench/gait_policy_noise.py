"""How much action noise the walk tolerates (``gaitforge/GaitPolicy-v0`` or ``gaitforge/WalkControl-v0``),
and that action 0 is the base walk.

For each noise level, ``--seeds`` episodes of ``--steps`` env steps over a real local server and
worker, with actions drawn every step: ``gauss:S`` (normal, std S, clipped to [-1, 1], what
DDPG-style Gaussian exploration adds to a zero policy), ``ou:S`` (DDPG's Ornstein-Uhlenbeck
noise, ``x += -0.15 x + S N(0, 1)`` per step, stationary std S / sqrt(2 0.15 - 0.15^2) = 1.9 S, clipped), ``uniform`` (a
uniform random warm-up), or ``zero`` (the base walk). Printed: falls, the mean episode return and
length, and the forward distance (m, ground truth from the reset) of each episode (``F``: fell).

``--task gait_policy`` (default): env steps of 0.1 s, ``--scale`` is ``action_scale``; for ``zero``
it also walks WalkControl with zero offsets over the same cycles, which must match.
``--task walk_control``: env steps of one 20 ms cycle, ``--scale`` is ``action_scale_deg``.
``--set NAME=VALUE`` overrides a task setting (JSON value; ``reward.NAME`` for a reward field).

Examples::

    .venv/bin/python bench/gait_policy_noise.py                                  # zero, gauss 0.03 and 0.1
    .venv/bin/python bench/gait_policy_noise.py --noise uniform gauss:0.3 --scale 0.05 --seeds 10
    .venv/bin/python bench/gait_policy_noise.py --task walk_control --steps 500 \\
        --noise zero gauss:0.1 gauss:0.3 ou:0.2 uniform
"""

from __future__ import annotations

import argparse
import json
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np

import gym_bridge

OU_THETA = 0.15  # algorithms.ddpg.DDPGConfig.ou_theta


def _episode(env: gym_bridge.GaitforgeEnv, seed: int, steps: int,
             draw: Callable[[], np.ndarray]) -> tuple[bool, float, float, int]:
    """(fell, forward distance m, return, length) of one episode."""
    env.reset(seed=seed)
    start = env.GetState()["torso_pos_m"].copy()
    info: dict = {"fell": False}
    ret, length = 0.0, 0
    for _ in range(steps):
        _, reward, terminated, truncated, info = env.step(draw())
        ret += float(reward)
        length += 1
        if terminated or truncated:
            break
    return bool(info["fell"]), float(env.GetState()["torso_pos_m"][0] - start[0]), ret, length


def _sampler(noise: str, n: int, rng: np.random.Generator) -> Callable[[], np.ndarray]:
    """The action draw of a ``--noise`` value: zero, uniform, gauss:STD or ou:SIGMA."""
    if noise == "zero":
        return lambda: np.zeros(n, np.float32)
    if noise == "uniform":
        return lambda: rng.uniform(-1.0, 1.0, n).astype(np.float32)
    if noise.startswith("gauss:"):
        std = float(noise.split(":", 1)[1])
        return lambda: np.clip(rng.normal(0.0, std, n), -1.0, 1.0).astype(np.float32)
    if noise.startswith("ou:"):
        sigma = float(noise.split(":", 1)[1])
        state = np.zeros(n)

        def ou() -> np.ndarray:
            state[:] += -OU_THETA * state + sigma * rng.standard_normal(n)
            return np.clip(state, -1.0, 1.0).astype(np.float32)
        return ou
    raise ValueError(f"unknown noise {noise!r} (zero, uniform, gauss:STD or ou:SIGMA)")


def task_settings(pairs: list[str]) -> dict[str, Any]:
    """``NAME=VALUE`` pairs (JSON values; ``reward.NAME`` nests) -> env overrides."""
    out: dict[str, Any] = {}
    for pair in pairs:
        name, _, text = pair.partition("=")
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            value = text
        if name.startswith("reward."):
            out.setdefault("reward", {})[name.split(".", 1)[1]] = value
        else:
            out[name] = value
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", choices=("gait_policy", "walk_control"), default="gait_policy")
    parser.add_argument("--noise", nargs="+", default=["zero", "gauss:0.03", "gauss:0.1"],
                        help="zero, uniform, gauss:STD or ou:SIGMA (action units)")
    parser.add_argument("--scale", type=float, default=None,
                        help="GaitPolicyConfig.action_scale / WalkControlConfig.action_scale_deg (default: the task's)")
    parser.add_argument("--seeds", type=int, default=5, help="episodes per noise level (seeds 0..N-1)")
    parser.add_argument("--steps", type=int, default=None,
                        help="env steps per episode (default 100 x 0.1 s / 500 x 20 ms: 10 s)")
    parser.add_argument("--set", dest="settings", action="append", default=[], metavar="NAME=VALUE",
                        help="a task setting, e.g. command_speed_mps=0.85 or reward.spe_stance_coef=0")
    args = parser.parse_args(argv)
    warnings.filterwarnings("ignore", message=".*infinity.*")
    settings = task_settings(args.settings)
    env: gym_bridge.GaitforgeEnv
    if args.task == "gait_policy":
        steps = args.steps or 100
        scale = args.scale if args.scale is not None else gym_bridge.GaitPolicyConfig.action_scale
        env = gym_bridge.GaitPolicyEnv(action_scale=scale, max_episode_steps=steps, **settings)
    else:
        steps = args.steps or 500
        scale = args.scale if args.scale is not None else gym_bridge.WalkControlConfig.action_scale_deg
        env = gym_bridge.WalkControlEnv(action_scale_deg=scale, max_episode_steps=steps, **settings)
    n = env.action_space.shape[0]
    try:
        for noise in args.noise:
            try:
                draw = _sampler(noise, n, np.random.default_rng(0))
            except ValueError as exc:
                parser.error(str(exc))
            runs = [_episode(env, seed, steps, draw) for seed in range(args.seeds)]
            falls = sum(run[0] for run in runs)
            print(f"{noise:>12} scale {scale:g}: {falls}/{len(runs)} fell; "
                  f"return {np.mean([r[2] for r in runs]):.1f}, length {np.mean([r[3] for r in runs]):.0f}; "
                  "distances m " + " ".join(f"{d:.2f}{'F' if fell else ''}" for fell, d, _, _ in runs), flush=True)
            if noise == "zero" and args.task == "gait_policy":
                cycles = steps * env.task.config.cycles_per_step
                control = gym_bridge.WalkControlEnv(max_episode_steps=cycles)
                try:
                    base = [_episode(control, seed, cycles, lambda: np.zeros(8, np.float32))
                            for seed in range(args.seeds)]
                finally:
                    control.close()
                print(f"{'WalkControl 0':>12}: {sum(r[0] for r in base)}/{len(base)} fell; distances m "
                      + " ".join(f"{r[1]:.2f}" for r in base), flush=True)
    finally:
        env.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
