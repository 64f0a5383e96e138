"""The common algorithm interface and the small helpers every algorithm shares.

Every algorithm in this package sees only Gymnasium interfaces: a single ``gym.Env`` or a
``gym.vector.VectorEnv`` (A3C may also take an env factory, see ``algorithms/a3c.py``).

Shared pieces kept here so each algorithm file shows only its own math:

- ``Algorithm``: the abstract interface (learn / predict / progress / best / save / load) the
  runner uses, with the per-episode best-tracking and metrics report the policy algorithms share.
- ``Progress``: a learner's counters and results as the runner reads them; ``ProgressUnit``
  names what ``learn``'s budget counts (env steps, or episodes for CMA-ES).
- ``GaussianPolicyMixin``: predict / policy_state / load_policy_state of PPO and A3C.
- ``VecStepper``: drives a single or vector env with one uniform contract whatever the vector
  env's autoreset mode (NEXT_STEP, SAME_STEP or DISABLED): every call returns, per robot, the
  transition that really happened (with the true final observation at an episode end) and a
  ``valid`` mask that is False for the "reset steps" of NEXT_STEP mode, which are no transition.
- ``ActionScaler``: maps policy actions in [-1, 1] to the env's Box bounds and back.
- RNG / checkpoint helpers: numpy Generator and torch RNG states as weights_only-safe content.
"""

from __future__ import annotations

import abc
import copy
import dataclasses
import math
import os
import time
from collections.abc import Callable, Sequence
from typing import Any, ClassVar, Literal

import gymnasium as gym
import numpy as np
import torch

from algorithms.networks import GaussianActorCritic, ObsNormalizer

Callback = Callable[[dict[str, Any]], bool | None]

#: What a learner is built on: one env or a vector env of N robots; a learner with ``wants_env_fn``
#: (A3C) also takes a factory ``env_fn(index) -> gym.Env`` or a list of envs, one per actor-learner.
EnvArg = gym.Env | gym.vector.VectorEnv | Callable[[int], gym.Env] | Sequence[gym.Env]

CHECKPOINT_FORMAT = 1

#: What ``learn(budget)`` counts: env steps (the RL learners), or episodes (CMA-ES, whose every
#: candidate evaluation is one one-step episode).
ProgressUnit = Literal["env_steps", "episodes"]


@dataclasses.dataclass(frozen=True)
class Progress:
    """Where a learner stands (:meth:`Algorithm.progress`): what the runner checkpoints, plots and prints.

    ``budget_used`` is in the learner's ``progress_unit``: the counter ``learn(budget)`` runs up to.
    """

    budget_used: int
    num_timesteps: int  # env steps taken, all robots
    num_episodes: int  # episodes finished, all robots
    #: The latest reported result: an episode's return (CMA-ES: its latest generation's best reward).
    #: NaN until this object reports one (it is not checkpointed).
    last_reward: float
    best_score: float  # the score of ``best()``; -inf before the first result


class Algorithm(abc.ABC):
    """Interface shared by every algorithm (the runner's contract).

    Subclasses set ``name`` (the registry key) and ``Config`` (a dataclass whose fields all have
    defaults), implement the abstract methods, count ``num_timesteps`` and ``num_episodes``, keep
    their best-so-far record in ``_best`` (with a float ``"score"``) and report each result through
    :meth:`_report`. The runner reads them only through :meth:`progress` and :meth:`best`.
    """

    name: ClassVar[str]
    Config: ClassVar[type]
    #: The unit of ``learn``'s budget and of the metrics' ``step`` (see :data:`ProgressUnit`).
    progress_unit: ClassVar[ProgressUnit] = "env_steps"
    #: True: the learner takes an env factory ``env_fn(index) -> gym.Env``, one robot per
    #: actor-learner (A3C), instead of one env; the runner builds ``num_workers`` robots then.
    wants_env_fn: ClassVar[bool] = False

    def __init__(self, env: EnvArg, config: Any, seed: int) -> None:
        self.env = env
        self.config = config
        self.seed = int(seed)
        #: Env steps taken so far, all robots (SB3's ``num_timesteps``); checkpointed.
        self.num_timesteps = 0
        #: Episodes finished so far, all robots; checkpointed.
        self.num_episodes = 0
        self._best: dict[str, Any] = {"score": -np.inf}
        self._last_reward = math.nan
        self.stopwatch = Stopwatch()  # training wall time, checkpointed

    @abc.abstractmethod
    def learn(self, budget: int, callback: Callback | None = None) -> None:
        """Train until the budget counter (``progress().budget_used``) reaches ``budget``.

        ``callback(metrics)`` runs after each episode (CMA-ES: each generation) with at least
        ``step`` (the budget counter), ``episodes``, ``reward`` and ``time_s``; returning ``False``
        stops early, after the current (vector) step: the other robots' episodes that ended in that
        same step are still reported. ``learn`` may be called again to continue (a loaded
        checkpoint resumes its counters; the env restarts at an episode boundary).
        """

    @abc.abstractmethod
    def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """Action for one observation ``(obs_dim,)`` -> ``(act_dim,)`` in env units.

        A batch ``(n, obs_dim)`` gives ``(n, act_dim)``.
        """

    def progress(self) -> Progress:
        """The counters and results so far (see :class:`Progress`)."""
        used = self.num_timesteps if self.progress_unit == "env_steps" else self.num_episodes
        return Progress(used, self.num_timesteps, self.num_episodes, self._last_reward, float(self._best["score"]))

    def best(self) -> dict[str, Any]:
        """The best policy / parameter vector found so far and its ``"score"`` (a copy of ``_best``).

        ``"kind"`` says what it holds: ``"policy"`` (``"policy"``: weights for
        :meth:`load_policy_state`) or ``"params"`` (``"params"``: the action vector, env units).
        """
        return dict(self._best)

    def policy_state(self) -> dict[str, Any]:
        """The weights ``predict`` needs, deep-copied (what ``best()["policy"]`` holds)."""
        raise NotImplementedError(f"{type(self).__name__} keeps no policy weights (its best() is a parameter vector)")

    def load_policy_state(self, policy: dict[str, Any]) -> None:
        """Put back weights from :meth:`policy_state` / ``best()["policy"]`` (for evaluation)."""
        raise NotImplementedError(f"{type(self).__name__} keeps no policy weights (its best() is a parameter vector)")

    @abc.abstractmethod
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to resume exactly (weights_only-safe content)."""

    @abc.abstractmethod
    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what ``state_dict`` returned."""

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write a checkpoint (``torch.save`` of tensors, arrays-as-tensors and plain values)."""
        payload = {
            "format": CHECKPOINT_FORMAT,
            "algorithm": self.name,
            "config": config_to_dict(self.config),
            "seed": self.seed,
            "state": self.state_dict(),
        }
        tmp_path = f"{os.fspath(path)}.tmp"
        torch.save(payload, tmp_path)
        os.replace(tmp_path, path)  # atomic: a crash mid-save keeps the previous checkpoint

    def _init_spaces_and_seed(self, obs_space: gym.Space[Any], act_space: gym.Space[Any]) -> None:
        """Check the observation Box; set ``obs_dim``, ``act_dim``, ``scaler``; seed torch and set ``rng``.

        Call it before building networks: their initialization draws from the seeded torch RNG.
        """
        obs_low, _ = box_bounds(obs_space, "observation space")
        self.scaler = ActionScaler(act_space)
        self.obs_dim = int(obs_low.shape[0])
        self.act_dim = int(self.scaler.low.shape[0])
        self.rng = seed_everything(self.seed)

    def _progress_state(self, **counters: int) -> dict[str, Any]:
        """The checkpoint entries of the counters (``steps``, ``episodes``, then the learner's own
        ``counters``), the training wall time and ``_best``."""
        return {
            "counters": {"steps": self.num_timesteps, "episodes": self.num_episodes, **counters},
            "elapsed_s": self.stopwatch.elapsed_s,
            "best": self._best,
        }

    def _load_progress_state(self, state: dict[str, Any]) -> dict[str, int]:
        """Restore what :meth:`_progress_state` wrote; returns the counters (for the learner's own)."""
        counters = state["counters"]
        self.num_timesteps = int(counters["steps"])
        self.num_episodes = int(counters["episodes"])
        self.stopwatch = Stopwatch(state["elapsed_s"])
        self._best = dict(state["best"])
        return counters

    def _report(self, metrics: dict[str, Any], callback: Callback | None) -> bool:
        """Note ``metrics["reward"]`` as the latest result and pass ``metrics`` on; False when the callback says stop."""
        self._last_reward = float(metrics["reward"])
        return not (callback is not None and callback(metrics) is False)

    def _record_episode(
        self,
        ep_return: float,
        ep_len: int,
        robot: int,
        callback: Callback | None,
        extra: dict[str, Any],
    ) -> bool:
        """Count a finished episode, keep the policy if it is the best, report it.

        For policy algorithms (``_best`` from :func:`empty_best`, :meth:`policy_state`). The metrics
        are the common ones then ``extra`` (in its order). Returns False when the callback says stop.
        """
        self.num_episodes += 1
        if ep_return > self._best["score"]:
            self._best = {
                "score": ep_return, "step": self.num_timesteps, "episode": self.num_episodes, "kind": "policy",
                "policy": self.policy_state(),
            }
        metrics = {
            "step": self.num_timesteps,
            "episodes": self.num_episodes,
            "reward": ep_return,
            "episode_length": ep_len,
            "reward_per_step": ep_return / max(ep_len, 1),
            "robot": robot,
            **extra,
        }
        return self._report(metrics, callback)

    @classmethod
    def load(
        cls,
        path: str | os.PathLike[str],
        env: EnvArg,
        config: Any | None = None,
    ) -> Algorithm:
        """Rebuild an algorithm from ``save``'s checkpoint; ``config=None`` uses the saved one."""
        payload = torch.load(os.fspath(path), weights_only=True, map_location="cpu")
        if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
            raise ValueError(f"{path}: not a gaitforge algorithm checkpoint")
        if payload["algorithm"] != cls.name:
            raise ValueError(
                f"{path}: checkpoint is for {payload['algorithm']!r}, not {cls.name!r}"
            )
        if config is None:
            config = config_from_dict(cls.Config, payload["config"])
        algo = cls(env, config, payload["seed"])
        algo.load_state_dict(payload["state"])
        return algo


# ----------------------------------------------------------------------------- configs


def config_to_dict(config: Any) -> dict[str, Any]:
    """Dataclass -> plain dict (tuples become lists)."""
    return dataclasses.asdict(config)


def require_positive(config: Any, names: tuple[str, ...]) -> None:
    """Raise a clear ValueError naming the first of the ``names`` fields of ``config`` that is not > 0."""
    for name in names:
        if int(getattr(config, name)) <= 0:
            raise ValueError(f"{name} must be positive, got {getattr(config, name)}")


def config_from_dict(config_cls: type, values: dict[str, Any]) -> Any:
    """Build ``config_cls`` from a dict; unknown keys raise a clear error.

    List values for tuple-typed defaults are turned back into tuples.
    """
    fields = {f.name: f for f in dataclasses.fields(config_cls)}
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise ValueError(f"{config_cls.__qualname__}: unknown field(s) {unknown}; known: {sorted(fields)}")
    defaults = config_cls()
    kwargs = {}
    for key, value in values.items():
        if isinstance(getattr(defaults, key), tuple) and isinstance(value, list):
            value = tuple(value)
        kwargs[key] = value
    return config_cls(**kwargs)


# ----------------------------------------------------------------------------- spaces


def box_bounds(space: gym.Space, what: str) -> tuple[np.ndarray, np.ndarray]:
    """Finite (low, high) float64 arrays of a 1-D Box, else a clear error."""
    if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
        raise TypeError(f"{what} must be a 1-D gymnasium Box, got {space!r}")
    low = np.asarray(space.low, dtype=np.float64)
    high = np.asarray(space.high, dtype=np.float64)
    return low, high


class ActionScaler:
    """Maps normalized actions in [-1, 1]^d to the env Box [low, high]^d and back."""

    def __init__(self, action_space: gym.Space) -> None:
        low, high = box_bounds(action_space, "action space")
        if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
            raise ValueError(f"action space needs finite bounds, got {action_space!r}")
        self.low = low
        self.high = high
        self.dtype = action_space.dtype

    def to_env(self, action_norm: np.ndarray) -> np.ndarray:
        """``(..., d)`` in [-1, 1] -> ``(..., d)`` in env units, clipped to the bounds."""
        a = np.clip(action_norm, -1.0, 1.0)
        return (self.low + 0.5 * (a + 1.0) * (self.high - self.low)).astype(self.dtype)

    def to_norm(self, action_env: np.ndarray) -> np.ndarray:
        """``(..., d)`` in env units -> ``(..., d)`` in [-1, 1]."""
        a = 2.0 * (np.asarray(action_env, dtype=np.float64) - self.low) / (self.high - self.low) - 1.0
        return np.clip(a, -1.0, 1.0)


def env_spaces(env: gym.Env | gym.vector.VectorEnv) -> tuple[gym.Space, gym.Space, int]:
    """(single observation space, single action space, number of robots) of any env."""
    if isinstance(env, gym.vector.VectorEnv):
        return env.single_observation_space, env.single_action_space, int(env.num_envs)
    return env.observation_space, env.action_space, 1


# ----------------------------------------------------------------------------- stepping


@dataclasses.dataclass
class StepResult:
    """One vector step, per robot (all arrays have leading dim ``num_envs``).

    ``obs`` is where the action was taken, ``next_obs`` the true successor (the final observation
    when the episode ended), ``valid`` False where no transition happened (NEXT_STEP reset step).
    """

    obs: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    valid: np.ndarray

    @property
    def done(self) -> np.ndarray:
        return np.logical_and(self.valid, np.logical_or(self.terminated, self.truncated))


def check_finite(obs: np.ndarray, reward: np.ndarray) -> None:
    """Raise a clear error before a NaN/inf from the env reaches replay or the networks."""
    if not np.all(np.isfinite(reward)):
        raise FloatingPointError(f"env returned a non-finite reward {reward!r}")
    if not np.all(np.isfinite(obs)):
        raise FloatingPointError(f"env returned a non-finite observation {obs!r}")


class VecStepper:
    """Steps a single env or a vector env with one contract (see the module docstring).

    ``obs`` always holds the observation each robot acts on next, shape ``(num_envs, obs_dim)``.
    The first ``reset`` seeds the env with ``seed`` (a vector env seeds robot i with seed + i).
    """

    def __init__(self, env: gym.Env | gym.vector.VectorEnv) -> None:
        self.env = env
        self.is_vector = isinstance(env, gym.vector.VectorEnv)
        self.num_envs = 1
        self.autoreset_mode: gym.vector.AutoresetMode | None = None
        if isinstance(env, gym.vector.VectorEnv):
            self.num_envs = int(env.num_envs)
            mode = env.metadata.get("autoreset_mode", gym.vector.AutoresetMode.NEXT_STEP)
            self.autoreset_mode = gym.vector.AutoresetMode(mode)
        #: ``(num_envs, obs_dim)``: what each robot acts on next; None before the first ``reset``.
        self.obs: np.ndarray | None = None
        # NEXT_STEP: robots whose next step() call is a reset, not a transition
        self._pending_reset = np.zeros(self.num_envs, dtype=bool)

    def reset(self, seed: int | None = None) -> np.ndarray:
        obs, _ = self.env.reset(seed=seed)
        self.obs = np.asarray(obs, dtype=np.float32).reshape(self.num_envs, -1)
        self._pending_reset[:] = False
        return self.obs

    def current_obs(self) -> np.ndarray:
        """``obs`` ``(num_envs, obs_dim)``; a clear error before the first ``reset``."""
        if self.obs is None:
            raise RuntimeError("VecStepper: no observation before reset")
        return self.obs

    def step(self, action: np.ndarray) -> StepResult:
        """Apply ``action`` ``(num_envs, act_dim)`` in env units."""
        obs_before = self.current_obs().copy()
        if not np.all(np.isfinite(action)):
            raise FloatingPointError(f"non-finite action {action!r}: the policy has diverged")
        n = self.num_envs
        if not self.is_vector:
            o, r, term, trunc, _ = self.env.step(action[0])
            next_obs = np.asarray(o, dtype=np.float32).reshape(1, -1)
            reward = np.array([r], dtype=np.float64)
            terminated = np.array([bool(term)])
            truncated = np.array([bool(trunc)])
            valid = np.ones(1, dtype=bool)
            check_finite(next_obs, reward)
            self.obs = next_obs
            if term or trunc:
                o2, _ = self.env.reset()
                self.obs = np.asarray(o2, dtype=np.float32).reshape(1, -1)
            return StepResult(obs_before, action, reward, next_obs, terminated, truncated, valid)

        o, r, term, trunc, info = self.env.step(action)
        obs_after = np.asarray(o, dtype=np.float32).reshape(n, -1)
        reward = np.asarray(r, dtype=np.float64).reshape(n)
        terminated = np.asarray(term, dtype=bool).reshape(n)
        truncated = np.asarray(trunc, dtype=bool).reshape(n)
        check_finite(obs_after, reward)
        done = terminated | truncated
        next_obs = obs_after.copy()
        valid = np.ones(n, dtype=bool)
        mode = self.autoreset_mode
        if mode == gym.vector.AutoresetMode.NEXT_STEP:
            valid = ~self._pending_reset
            self._pending_reset = done & valid
            self.obs = obs_after
        elif mode == gym.vector.AutoresetMode.SAME_STEP:
            if done.any():
                final_obs = info["final_obs"]
                for i in np.flatnonzero(done):
                    next_obs[i] = np.asarray(final_obs[i], dtype=np.float32).reshape(-1)
            self.obs = obs_after
        else:  # DISABLED: we reset the finished robots ourselves
            self.obs = obs_after
            if done.any():
                o2, _ = self.env.reset(options={"reset_mask": done})
                self.obs = np.asarray(o2, dtype=np.float32).reshape(n, -1)
        terminated = terminated & valid
        truncated = truncated & valid
        reward = np.where(valid, reward, 0.0)
        return StepResult(obs_before, action, reward, next_obs, terminated, truncated, valid)


# ----------------------------------------------------------------------------- RNG + checkpoints


def algo_rng(seed: int, stream: int) -> np.random.Generator:
    """A numpy Generator for one of the algorithm's own random streams.

    Keyed by (seed, stream) so it never replays the env's stream: gymnasium seeds an env with
    ``default_rng(seed)``, and an algorithm drawing from the same stream would, e.g., draw its
    random actions equal to the env's random goals.
    """
    return np.random.default_rng([int(seed), 0x6A17F0, int(stream)])


def seed_everything(seed: int) -> np.random.Generator:
    """Seed torch (global; network initialization) and return the algorithm's main Generator."""
    torch.manual_seed(seed)
    return algo_rng(seed, 0)


def rng_state(rng: np.random.Generator) -> dict[str, Any]:
    return dict(rng.bit_generator.state)


def set_rng_state(rng: np.random.Generator, state: dict[str, Any]) -> None:
    rng.bit_generator.state = state


def array_to_tensor(a: np.ndarray) -> torch.Tensor:
    """numpy -> torch tensor for a checkpoint (a copy, so the saved value is frozen)."""
    return torch.from_numpy(np.ascontiguousarray(a).copy())


def tensor_to_array(t: torch.Tensor) -> np.ndarray:
    return t.detach().cpu().numpy().copy()


class Stopwatch:
    """Accumulated training wall time in seconds, kept across checkpoints."""

    def __init__(self, elapsed_s: float = 0.0) -> None:
        self.elapsed_before_s = float(elapsed_s)
        self._started: float | None = None

    def start(self) -> None:
        self._started = time.monotonic()

    def stop(self) -> None:
        if self._started is not None:
            self.elapsed_before_s += time.monotonic() - self._started
            self._started = None

    @property
    def elapsed_s(self) -> float:
        running = time.monotonic() - self._started if self._started is not None else 0.0
        return self.elapsed_before_s + running


def limit_torch_threads() -> None:
    """One intra-op thread: the machine has 2 cores shared with the simulator and workers."""
    if torch.get_num_threads() != 1:
        torch.set_num_threads(1)


# ----------------------------------------------------------------------------- policy algorithms


def empty_best() -> dict[str, Any]:
    """The ``_best`` record of a policy algorithm before its first episode."""
    return {"score": -np.inf, "step": 0, "episode": 0, "kind": "policy", "policy": None}


class GaussianPolicyMixin:
    """``predict`` and (de)serialization for a ``GaussianActorCritic`` behind an ``ObsNormalizer``.

    For algorithms with ``model``, ``optimizer``, ``obs_norm``, ``obs_dim``, ``scaler``
    (``ActionScaler``), ``rng`` (the main numpy Generator) and ``torch_gen`` (a ``torch.Generator``
    for sampled actions), i.e. PPO and A3C.
    """

    model: GaussianActorCritic
    optimizer: torch.optim.Optimizer
    obs_norm: ObsNormalizer
    obs_dim: int
    scaler: ActionScaler
    rng: np.random.Generator
    torch_gen: torch.Generator

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float32)
        single = obs.ndim == 1
        with torch.no_grad():
            obs_t = torch.as_tensor(self.obs_norm.normalize(obs.reshape(-1, self.obs_dim)))
            action_norm = (self.model.mu(obs_t) if deterministic else self.model.sample(obs_t, self.torch_gen)).numpy()
        action = self.scaler.to_env(action_norm)
        return action[0] if single else action

    def policy_state(self) -> dict[str, Any]:
        return copy.deepcopy({"model": self.model.state_dict(), "obs_norm": self.obs_norm.state_dict()})

    def load_policy_state(self, policy: dict[str, Any]) -> None:
        self.model.load_state_dict(policy["model"])
        self.obs_norm.load_state_dict(policy["obs_norm"])

    def _learner_state(self) -> dict[str, Any]:
        """The checkpoint entries of the model, optimizer, statistics and RNGs (the algorithm adds its counters)."""
        return {
            "model": self.model.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "obs_norm": self.obs_norm.state_dict(),
            "rng": rng_state(self.rng),
            "torch_gen": self.torch_gen.get_state(),
        }

    def _load_learner_state(self, state: dict[str, Any]) -> None:
        """Restore what ``_learner_state`` wrote."""
        self.model.load_state_dict(state["model"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.obs_norm.load_state_dict(state["obs_norm"])
        set_rng_state(self.rng, state["rng"])
        self.torch_gen.set_state(state["torch_gen"])
