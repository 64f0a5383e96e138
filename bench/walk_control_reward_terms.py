"""Eq. 22's terms per cycle of the zero-offset walk on ``gaitforge/WalkControl-v0``, and how the
eq. 11-12 reference's swing / stance (what eq. 15-16's indicators use) lines up with the walk's feet.

One 10 s episode (``--seed``) with zero offsets over a real local server and worker. Printed: the
mean (min, max) of every reward term and part; then, over cycles 50-500, each foot's vertical
force (x body weight) and speed (m/s) while the reference calls it swing and while it calls it stance.
``--set NAME=VALUE`` overrides a task setting as in ``bench/gait_policy_noise.py``.

Example::

    .venv/bin/python bench/walk_control_reward_terms.py
    .venv/bin/python bench/walk_control_reward_terms.py --set command_speed_mps=1.0 --set reward.spe_stance_coef=0
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np
from gait_policy_noise import task_settings  # bench/ is on sys.path when run as a script

import gym_bridge
from gym_bridge.state import reward_inputs

TERMS = ("R1", "imitation", "r_gro", "r_spe", "R2", "R3", "R4", "p_v", "p_o")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--set", dest="settings", action="append", default=[], metavar="NAME=VALUE")
    args = parser.parse_args(argv)
    warnings.filterwarnings("ignore", message=".*infinity.*")
    env = gym_bridge.WalkControlEnv(**task_settings(args.settings))
    cfg = env.task.config
    try:
        env.reset(seed=args.seed)
        rewards, terms, feet = [], [], []
        for _ in range(cfg.max_episode_steps):
            _, reward, terminated, truncated, info = env.step(np.zeros(8, np.float32))
            rewards.append(reward)
            terms.append([info[k] for k in TERMS])
            state = env.GetState()
            inp = reward_inputs(state, robot_type=cfg.robot_type, phase=env.task.phase(state), cfg=cfg.reward,
                                target_heading_rad=0.0, command_speed_mps=cfg.command_speed_mps)
            feet.append(np.r_[inp.ref_height_m, np.asarray(inp.foot_force_n) / inp.weight_n, inp.foot_speed_mps])
            if terminated or truncated:
                break
    finally:
        env.close()
    print(f"{len(rewards)} cycles, fell {info['fell']}: return {sum(rewards):.1f}, {np.mean(rewards):.3f} per cycle")
    t = np.array(terms)
    for i, name in enumerate(TERMS):
        print(f"  {name:>9}: mean {t[:, i].mean():7.3f}  (min {t[:, i].min():.3f}, max {t[:, i].max():.3f})")
    f = np.array(feet)[50:]
    swing = f[:, 0:2] > 0.0
    for label, mask in (("reference swing", swing), ("reference stance", ~swing)):
        print(f"  {label:>16}: {mask.mean():.0%} of foot-cycles; force {f[:, 2:4][mask].mean():.2f} x weight, "
              f"speed {f[:, 4:6][mask].mean():.2f} m/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
