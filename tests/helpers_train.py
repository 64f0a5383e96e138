"""A toy algorithm for the runner tests: hill climbing on a linear policy (numpy only, fast, deterministic).

It implements the shared ``algorithms.base.Algorithm`` contract exactly like the real ones
(``num_timesteps`` / ``num_episodes``, ``_best``, a report after each episode, exact save/load), so the train/evaluate CLIs
can be tested on a stock Gymnasium env in seconds. Referenced from configs as
``algorithm = "helpers_train:HillClimb"`` (tests/ on PYTHONPATH).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from algorithms.base import ActionScaler, Algorithm, VecStepper, env_spaces, rng_state, set_rng_state


class HillClimb(Algorithm):
    """Perturb a linear policy W (act_dim x obs_dim) with noise; keep it when the episode return improves."""

    name = "toy_hill_climb"

    @dataclass
    class Config:
        noise_std: float = 0.3
        max_episode_steps: int = 50

    def __init__(self, env: Any, config: Any, seed: int) -> None:
        super().__init__(env, config, seed)
        obs_space, act_space, self.num_envs = env_spaces(env)
        self.scaler = ActionScaler(act_space)
        self.rng = np.random.default_rng(seed)
        self.best_weights = np.zeros((act_space.shape[0], obs_space.shape[0]))
        self.time_s = 0.0

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        return self.scaler.to_env(np.tanh(np.asarray(obs, dtype=float) @ self.best_weights.T))

    def learn(self, budget: int, callback=None) -> None:
        stepper = VecStepper(self.env)
        stepper.reset(seed=int(self.rng.integers(2**31)))
        while self.num_timesteps < budget:
            candidate = self.best_weights + self.config.noise_std * self.rng.standard_normal(self.best_weights.shape)
            total, n = 0.0, 0
            while n < self.config.max_episode_steps and self.num_timesteps < budget:
                act = self.scaler.to_env(np.tanh(stepper.current_obs() @ candidate.T))
                res = stepper.step(act)
                total += float(res.reward[0])
                n += 1
                self.num_timesteps += self.num_envs
                if res.done[0]:
                    break
            self.num_episodes += 1
            self.time_s += 0.001 * n
            if total > self._best["score"]:
                self.best_weights = candidate
                self._best = {"score": total, "weights": torch.from_numpy(candidate.copy())}
            metrics = {"step": self.num_timesteps, "episodes": self.num_episodes, "reward": total, "time_s": self.time_s}
            if not self._report(metrics, callback):
                return

    def state_dict(self) -> dict[str, Any]:
        return {"weights": torch.from_numpy(self.best_weights.copy()), "best_return": float(self._best["score"]),
                "steps": self.num_timesteps, "episodes": self.num_episodes, "time_s": self.time_s,
                "rng": rng_state(self.rng)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.best_weights = state["weights"].numpy().copy()
        self._best = {"score": float(state["best_return"]), "weights": state["weights"].clone()}
        self.num_timesteps, self.num_episodes = int(state["steps"]), int(state["episodes"])
        self.time_s = float(state["time_s"])
        set_rng_state(self.rng, state["rng"])


def make_params_run(folder: Any) -> Any:
    """A CMA-ES run folder over GaitParams-v0 whose best set is the default walk (for evaluate's CLI tests)."""
    import shutil
    from pathlib import Path

    from experiments.evaluate import default_params_path

    run = Path(folder)
    run.mkdir()
    (run / "config.toml").write_text('algorithm = "cmaes"\n[env]\nid = "gaitforge/GaitParams-v0"\n'
                                     '[train]\nbudget = 1\n')
    shutil.copy(default_params_path(), run / "best_params.toml")
    return run
