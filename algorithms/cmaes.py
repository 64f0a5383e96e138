"""CMA-ES (Hansen's ``cma`` package) on the episodic gait-parameter task.

The task is one env step per episode: the action is a gait parameter vector and the reward is
its score, so **one env step = one evaluation**. Each generation ``cma`` proposes ``popsize``
candidates; they are evaluated in parallel across the vector env's robots (a batch of N per
``reset`` + ``step``), and ``cma`` is told their fitness ``-reward`` (it minimizes).

The search runs in normalized coordinates x in [-1, 1]^d (``ActionScaler`` maps them to the
action Box), bounded by ``cma``'s boundary transform. The start point is ``x0`` (env units) when
given, else the env's reset observation when it has the action's shape (``start_from_obs``; the
``gaitforge/GaitParams-v0`` task observes the default walk's normalized parameters, so the search
starts from the default walk), else the Box centre; ``sigma0`` is the initial step size in
normalized units.

Checkpoints store no pickled ``cma`` object: they store every generation's candidates and
fitnesses, and ``load`` replays ask/tell on a fresh ``CMAEvolutionStrategy`` whose sampling
uses this class's own seeded numpy Generator, which rebuilds the exact state without any
re-evaluation (the replayed candidates are checked against the stored ones).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import cma
import gymnasium as gym
import numpy as np
import torch

from algorithms.base import (
    ActionScaler,
    Algorithm,
    Callback,
    Stopwatch,
    algo_rng,
    array_to_tensor,
    env_spaces,
    tensor_to_array,
)
from algorithms.registry import register


@dataclasses.dataclass
class CMAESConfig:
    """CMA-ES settings."""

    sigma0: float = 0.3  # initial step size, normalized units ([-1, 1] per parameter)
    popsize: int = 0  # 0 = cma's default 4 + floor(3 ln d)
    x0: tuple[float, ...] = ()  # start point in env (action) units; empty: see start_from_obs
    start_from_obs: bool = True  # empty x0: start at the reset observation if it fits, else the centre
    eval_repeats: int = 1  # evaluations averaged per candidate (noisy simulator)
    # The start point is one of the first generation's candidates, so the best found is never worse
    # than where the search began (a tuned walk whose every neighbour falls stays the best).
    evaluate_start: bool = True
    predict_uses: str = "best"  # "best": best evaluated candidate; "mean": the distribution mean

    def __post_init__(self) -> None:
        if self.sigma0 <= 0:
            raise ValueError(f"sigma0 must be positive, got {self.sigma0}")
        if self.popsize < 0 or self.popsize == 1:
            raise ValueError(f"popsize must be 0 (default) or >= 2, got {self.popsize}")
        if self.eval_repeats < 1:
            raise ValueError(f"eval_repeats must be >= 1, got {self.eval_repeats}")
        if self.predict_uses not in ("best", "mean"):
            raise ValueError(f"predict_uses must be 'best' or 'mean', got {self.predict_uses!r}")
        self.x0 = tuple(float(v) for v in self.x0)


@register
class CMAES(Algorithm):
    """CMA-ES over the action vector of a one-step episodic env (single or vector).

    ``learn(budget)``: evaluations (``progress_unit = "episodes"``: each evaluation is one
    one-step episode, so ``num_episodes == num_timesteps == evaluations``, the padding of a partial
    batch not counted); runs whole generations while the counter is below the budget (the last one
    may overshoot by up to ``popsize * eval_repeats - 1``).
    Metrics after each generation: ``reward`` = the generation's best, plus ``mean_reward``,
    ``best_reward`` (ever), ``sigma``, ``generation``. ``best()`` gives
    ``{"score", "params" (env units, list), "params_norm", "kind": "params", "step", "generation"}``.
    """

    name = "cmaes"
    Config = CMAESConfig
    progress_unit = "episodes"
    env: gym.Env | gym.vector.VectorEnv
    config: CMAESConfig

    def __init__(self, env: gym.Env | gym.vector.VectorEnv, config: CMAESConfig | None = None, seed: int = 0) -> None:
        config = config if config is not None else self.Config()
        super().__init__(env, config, seed)
        _, act_space, self.num_envs = env_spaces(env)
        self.scaler = ActionScaler(act_space)
        self.dim = int(self.scaler.low.shape[0])
        if self.dim < 2:
            raise ValueError("CMA-ES needs at least 2 parameters (the cma package rejects 1-D problems)")
        if config.x0:
            if len(config.x0) != self.dim:
                raise ValueError(f"x0 has {len(config.x0)} values, the action space has {self.dim}")
            self.x0_norm: np.ndarray | None = self.scaler.to_norm(np.asarray(config.x0))
        else:
            self.x0_norm = None if config.start_from_obs else np.zeros(self.dim)  # None: at the first reset
        self.is_vector = isinstance(env, gym.vector.VectorEnv)
        self.es: cma.CMAEvolutionStrategy | None = None  # built at the first learn (needs x0)
        self.popsize = int(config.popsize) if config.popsize else 4 + int(3 * np.log(self.dim))  # cma's default
        self.generations = 0
        self._history_x: list[np.ndarray] = []  # per generation (popsize, dim), normalized
        self._history_f: list[np.ndarray] = []  # per generation (popsize,), fitness = -reward
        self._best: dict[str, Any] = {
            "score": -np.inf, "params": None, "params_norm": None, "kind": "params", "step": 0, "generation": 0,
        }
        self._env_seeded = False

    def _ensure_es(self) -> cma.CMAEvolutionStrategy:
        """Build the strategy once the start point is known (maybe from the first reset)."""
        if self.es is None:
            if self.x0_norm is None:
                obs = np.asarray(self._reset(), dtype=np.float64)
                obs = obs[0] if self.is_vector else obs
                fits = obs.shape == (self.dim,) and np.all(obs >= self.scaler.low) and np.all(obs <= self.scaler.high)
                self.x0_norm = self.scaler.to_norm(obs) if fits else np.zeros(self.dim)
            self.es = self._new_es()
        return self.es

    def _new_es(self) -> cma.CMAEvolutionStrategy:
        self._sample_rng = algo_rng(self.seed, 2)
        opts: dict[str, Any] = {
            "bounds": [-1.0, 1.0],
            "seed": self.seed + 1,  # cma seeds numpy's global RNG with it; sampling uses randn below
            "randn": lambda *shape: self._sample_rng.standard_normal(shape),
            "verbose": -9,
            "verb_disp": 0,
            "verb_log": 0,
        }
        if self.config.popsize:
            opts["popsize"] = int(self.config.popsize)
        es = cma.CMAEvolutionStrategy(np.asarray(self.x0_norm).tolist(), float(self.config.sigma0), opts)
        if int(es.popsize) != self.popsize:
            raise RuntimeError(f"cma chose popsize {es.popsize}, expected {self.popsize}")
        if self.config.evaluate_start:
            es.inject([np.asarray(self.x0_norm, dtype=np.float64).tolist()], force=True)  # in the first ask
        return es

    # ------------------------------------------------------------------ evaluation

    def _reset(self) -> np.ndarray:
        """Reset the env (seeded the first time, and after a resume); returns the observation."""
        seed = None
        if not self._env_seeded:
            seed = self.seed + 1_000_003 * self.evaluations
            self._env_seeded = True
        obs, _ = self.env.reset(seed=seed)
        return np.asarray(obs)

    def evaluate(self, candidates_norm: np.ndarray) -> np.ndarray:
        """Rewards ``(m,)`` of ``(m, dim)`` normalized candidates, N robots at a time.

        Each evaluation is ``reset`` + one ``step``; a partial last batch is padded with the
        distribution mean (those extra evaluations are neither counted nor used).
        """
        m = candidates_norm.shape[0]
        rewards = np.zeros(m)
        n = self.num_envs
        for start in range(0, m, n):
            chunk = candidates_norm[start : start + n]
            k = chunk.shape[0]
            self._reset()
            if self.is_vector:
                if k < n:
                    pad = np.tile(self.mean_norm(), (n - k, 1))
                    chunk = np.vstack([chunk, pad])
                _, r, _, _, _ = self.env.step(self.scaler.to_env(chunk))
                rewards[start : start + k] = np.asarray(r, dtype=np.float64)[:k]
            else:
                _, r, _, _, _ = self.env.step(self.scaler.to_env(chunk[0]))
                rewards[start] = float(r)
            self.num_episodes += k
            self.num_timesteps += k
        if not np.all(np.isfinite(rewards)):
            raise FloatingPointError(f"env returned non-finite rewards {rewards!r}")
        return rewards

    # ------------------------------------------------------------------ learn

    def learn(self, budget: int, callback: Callback | None = None) -> None:
        reps = self.config.eval_repeats
        if self.evaluations >= budget:
            return
        self.stopwatch.start()
        try:
            es = self._ensure_es()
            while self.evaluations < budget:
                x = np.asarray(es.ask(), dtype=np.float64)  # (popsize, dim), normalized
                evaluations_before = self.evaluations
                try:
                    rewards = self.evaluate(np.repeat(x, reps, axis=0)).reshape(self.popsize, reps).mean(axis=1)
                except BaseException:
                    # an env failure or Ctrl-C mid-generation: the generation is not told, so it
                    # is not counted either (a checkpoint saved now stays consistent)
                    self.num_episodes = self.num_timesteps = evaluations_before
                    self._rewind_ask()
                    raise
                fitness = -rewards
                es.tell(list(x), fitness.tolist())
                self._history_x.append(x)
                self._history_f.append(fitness)
                self.generations += 1
                j = int(np.argmax(rewards))
                if rewards[j] > self._best["score"]:
                    self._best = {
                        "score": float(rewards[j]),
                        "params": self.scaler.to_env(x[j]).astype(np.float64).tolist(),
                        "params_norm": x[j].tolist(),
                        "kind": "params",
                        "step": self.evaluations,
                        "generation": self.generations,
                    }
                metrics = {
                    "step": self.evaluations,
                    "episodes": self.evaluations,
                    "reward": float(rewards[j]),
                    "mean_reward": float(rewards.mean()),
                    "best_reward": float(self._best["score"]),
                    "generation": self.generations,
                    "sigma": float(es.sigma),
                    "time_s": self.stopwatch.elapsed_s,
                }
                if not self._report(metrics, callback):
                    break
        finally:
            self.stopwatch.stop()

    def _rewind_ask(self) -> None:
        """Undo an untold ``ask``: rebuild the strategy from the history (exact, no evaluations)."""
        es = self._new_es()
        for x, f in zip(self._history_x, self._history_f):
            es.ask()
            es.tell(list(x), f.tolist())
        self.es = es

    # ------------------------------------------------------------------ inference + checkpoints

    @property
    def evaluations(self) -> int:
        """Candidate evaluations counted so far: ``num_episodes`` (one one-step episode each)."""
        return self.num_episodes

    def mean_norm(self) -> np.ndarray:
        """The distribution mean mapped into the bounds (cma's ``xfavorite``), normalized ``(dim,)``."""
        if self.es is None:
            return np.zeros(self.dim) if self.x0_norm is None else np.asarray(self.x0_norm, dtype=np.float64)
        return np.clip(np.asarray(self.es.result.xfavorite, dtype=np.float64), -1.0, 1.0)

    def mean_params(self) -> np.ndarray:
        """The distribution mean in env units ``(dim,)``."""
        return self.scaler.to_env(self.mean_norm())

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """The parameter vector (the obs is ignored on this one-step task); a batch is tiled."""
        if self.config.predict_uses == "best" and self._best["params"] is not None:
            params = np.asarray(self._best["params"], dtype=self.scaler.dtype)
        else:
            params = self.mean_params()
        obs = np.asarray(obs)
        if obs.ndim >= 2:
            return np.tile(params, (obs.shape[0], 1))
        return params

    def state_dict(self) -> dict[str, Any]:
        g = len(self._history_x)
        empty_x = torch.zeros((0, self.popsize, self.dim), dtype=torch.float64)
        empty_f = torch.zeros((0, self.popsize), dtype=torch.float64)
        return {
            "history_x": array_to_tensor(np.stack(self._history_x)) if g else empty_x,
            "history_f": array_to_tensor(np.stack(self._history_f)) if g else empty_f,
            "x0_norm": None if self.x0_norm is None else array_to_tensor(np.asarray(self.x0_norm, dtype=np.float64)),
            "counters": {"evaluations": self.evaluations, "generations": self.generations},
            "elapsed_s": self.stopwatch.elapsed_s,
            "best": self._best,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        xs = tensor_to_array(state["history_x"])
        fs = tensor_to_array(state["history_f"])
        if xs.ndim != 3 or xs.shape[1:] != (self.popsize, self.dim):
            raise ValueError(
                f"checkpoint generations have shape {xs.shape[1:]}, config gives {(self.popsize, self.dim)}"
            )
        self.x0_norm = None if state["x0_norm"] is None else tensor_to_array(state["x0_norm"])
        self.es = None
        if self.x0_norm is not None:  # else no generation ran yet: the strategy is built at the first learn
            es = self._new_es()
            for g in range(xs.shape[0]):  # replay: rebuilds cma's state exactly, no re-evaluation
                x = np.asarray(es.ask(), dtype=np.float64)
                if not np.allclose(x, xs[g], rtol=0.0, atol=1e-12):
                    raise ValueError(f"checkpoint replay diverged at generation {g} (different seed, x0 or sigma0?)")
                es.tell(list(xs[g]), fs[g].tolist())
            self.es = es
        elif xs.shape[0]:
            raise ValueError("checkpoint has generations but no start point")
        self._history_x = list(xs)
        self._history_f = list(fs)
        self.num_episodes = self.num_timesteps = int(state["counters"]["evaluations"])
        self.generations = int(state["counters"]["generations"])
        self.stopwatch = Stopwatch(state["elapsed_s"])
        self._best = dict(state["best"])
        self._env_seeded = False
