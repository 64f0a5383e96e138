"""Every algorithm end to end on the real gaitforge envs (servers + agent workers), tiny budgets.

Per algorithm: train twice with the same seed (identical metrics), train half the budget and
``--resume`` to the full one (the resumed run reaches the budget and keeps the first half's
rows), and reload the checkpoint into a fresh algorithm (same actions as the run that saved it).
The per-cycle task runs 20-step episodes with small networks; CMA-ES walks 0.5 s per candidate.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from experiments.config import load_config
from experiments.train import make_algorithm, train

REPO = Path(__file__).resolve().parents[2]
CLOCK_COLUMNS = {"time_s", "wall_s"}

PER_CYCLE = ["env.settings.max_episode_steps=20", "env.settings.settle_s=0.2", "train.checkpoint_every=0"]
CASES = {
    "ddpg": (["env.robots=1", "train.budget=60", "algo.ddpg.learning_starts=20", "algo.ddpg.batch_size=8",
              "algo.ddpg.hidden_sizes=[16, 16]", *PER_CYCLE]),
    "parallel_ddpg": (["env.robots=2", "train.budget=80", "algo.parallel_ddpg.learning_starts=20",
                       "algo.parallel_ddpg.batch_size=8", "algo.parallel_ddpg.hidden_sizes=[16, 16]", *PER_CYCLE]),
    "ppo": (["env.robots=2", "train.budget=80", "algo.ppo.n_steps=20", "algo.ppo.minibatch_size=20",
             "algo.ppo.update_epochs=2", "algo.ppo.hidden_sizes=[16, 16]", *PER_CYCLE]),
    "a3c": (["env.robots=2", "train.budget=80", "algo.a3c.n_steps=10", "algo.a3c.hidden_sizes=[16, 16]",
             "algo.a3c.deterministic=true", *PER_CYCLE]),
    "cmaes": (["env.robots=2", "train.budget=8", "algo.cmaes.popsize=4", "env.settings.walk_time_s=0.5",
               "env.settings.settle_s=0.2", "train.checkpoint_every=0"]),
}


def rows(run: Path) -> list[dict[str, str]]:
    with (run / "metrics.csv").open(newline="") as f:
        return [{k: v for k, v in r.items() if k not in CLOCK_COLUMNS} for r in csv.DictReader(f)]


@pytest.mark.parametrize("name", sorted(CASES))
def test_algorithm_on_the_real_env(tmp_path: Path, name: str) -> None:
    config = REPO / "configs" / f"{name}.toml"
    cfg = load_config(config, CASES[name])
    budget = cfg.train.budget
    a = train(cfg, tmp_path / "a", progress=False)
    train(cfg, tmp_path / "b", progress=False)
    assert a.step >= budget and rows(tmp_path / "a"), "no episode reported"
    assert rows(tmp_path / "a") == rows(tmp_path / "b"), "same seed and config gave different results"
    assert (tmp_path / "a" / "default_params.toml").is_file()  # the base walk / search start, kept
    if name == "cmaes":
        assert (tmp_path / "a" / "best_params.toml").is_file()

    half_cfg = load_config(config, [*CASES[name], f"train.budget={budget // 2}"])
    half = train(half_cfg, tmp_path / "c", progress=False)
    rest = train(cfg, tmp_path / "c", resume=True, progress=False)
    assert half.step >= budget // 2 and rest.step >= budget
    resumed = rows(tmp_path / "c")
    assert resumed[:1] == rows(tmp_path / "a")[:1]  # same start as the full run

    cls, algo_config, env = make_algorithm(cfg)
    try:
        saved = cls.load(tmp_path / "a" / "checkpoint.pt", env, algo_config)
        again = cls.load(tmp_path / "b" / "checkpoint.pt", env, algo_config)
        obs = np.full(observation_space(env).shape, 0.1, dtype=np.float32)
        assert np.array_equal(saved.predict(obs), again.predict(obs))
    finally:
        env.close()


def observation_space(env):
    """One robot's observation space of a single env, a vector env or an env factory."""
    if hasattr(env, "single_observation_space"):
        return env.single_observation_space
    if hasattr(env, "observation_space"):
        return env.observation_space
    return env(0).observation_space  # EnvFactory: closed with it


def test_evaluate_a_multi_robot_policy_run(tmp_path: Path) -> None:
    """A policy trained with 2 robots is evaluated on one robot, beside the zero-offset baseline."""
    from experiments.evaluate import evaluate_run

    cfg = load_config(REPO / "configs" / "parallel_ddpg.toml", CASES["parallel_ddpg"])
    train(cfg, tmp_path / "run", progress=False)
    rows, files = evaluate_run(tmp_path / "run", distance_m=0.2, trials=1, baseline=True, timeout_s=3.0)
    assert [r.label for r in rows] == ["parallel_ddpg (best episode)", "zero offsets (walk engine alone)"]
    for r in rows:
        t = r.extra["trials"][0]
        assert t["reached"] or t["fell"] or t["walked_s"] >= 3.0
        assert t["horizon_s"] == pytest.approx(20 * 0.02)  # the run's max_episode_steps, one cycle per step
    assert {p.name for p in files} >= {"hip_angle.png", "com_sway.png", "zmp.png"}
