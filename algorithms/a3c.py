"""A3C (Mnih et al. 2016): asynchronous actor-learners, each with its own robot (env), updating
one shared actor-critic.

Each learner repeatedly (1) copies the shared weights into its local model, (2) runs
``n_steps`` steps on its own env, (3) computes n-step returns and the loss

    R_t    = r_t + gamma * R_{t+1}   (R_T = V(s_T), 0 after a termination, V(s_final) after a truncation)
    A_t    = R_t - V(s_t)
    loss   = -mean(log pi(a_t|s_t) * A_t.detach()) + vf_coef * mean(A_t^2) - ent_coef * entropy

and (4) pushes its local gradients into the shared model and steps the shared optimizer.

Concurrency (documented choice): learners are Python **threads** in one process. Env stepping
(socket I/O to per-robot simulator worlds) and torch ops release the GIL, so no learner waits
for another's robot; only step (4), a few microseconds of parameter arithmetic, holds a lock so
the shared Adam state stays consistent. Threads rather than ``torch.multiprocessing`` keep the
envs (network clients) in the process that created them and the checkpoint simple.
Threaded runs are not bit-reproducible (update order depends on timing). ``deterministic=True``
runs the same learners round-robin in the calling thread (same math, fixed update order), which
is what the reproducibility test uses.

The env argument may be: a callable ``env_fn(i) -> gym.Env`` (``num_workers`` learners), a
``gym.vector.SyncVectorEnv`` (one learner per sub-env, stepped individually), a list of envs, or
a single ``gym.Env`` (one learner).
"""

from __future__ import annotations

import copy
import dataclasses
import threading
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from algorithms.base import (
    Algorithm,
    Callback,
    EnvArg,
    GaussianPolicyMixin,
    algo_rng,
    empty_best,
    limit_torch_threads,
    require_positive,
    rng_state,
    set_rng_state,
)
from algorithms.networks import GaussianActorCritic, ObsNormalizer
from algorithms.registry import register


@dataclasses.dataclass
class A3CConfig:
    """A3C hyperparameters (gamma and network size from the paper's section 6)."""

    hidden_sizes: tuple[int, ...] = (300, 300, 300)
    learning_rate: float = 1e-4
    n_steps: int = 20  # t_max: steps per learner between updates
    gamma: float = 0.995
    ent_coef: float = 1e-3
    vf_coef: float = 0.5
    max_grad_norm: float = 40.0
    init_log_std: float = -0.5
    normalize_obs: bool = True  # running mean/std of observations, shared by the learners
    num_workers: int = 2  # only used with an env factory; otherwise one learner per env given
    deterministic: bool = False  # True: round-robin learners in one thread (reproducible)

    def __post_init__(self) -> None:
        require_positive(self, ("n_steps", "num_workers"))
        self.hidden_sizes = tuple(int(h) for h in self.hidden_sizes)


def resolve_envs(env: EnvArg, num_workers: int) -> list[gym.Env]:
    """One single (non-vector) env per learner, from any accepted env argument."""
    if isinstance(env, gym.vector.SyncVectorEnv):
        return list(env.envs)
    if isinstance(env, gym.vector.VectorEnv):
        raise TypeError(
            "A3C needs a separate env per learner: pass an env factory env_fn(i) -> gym.Env, "
            f"a list of envs or a gym.vector.SyncVectorEnv, not {type(env).__name__}"
        )
    if isinstance(env, gym.Env):
        return [env]
    if isinstance(env, (list, tuple)):
        if not env or not all(isinstance(e, gym.Env) for e in env):
            raise TypeError("A3C env list must be a non-empty list of gym.Env")
        return list(env)
    if callable(env):
        return [env(i) for i in range(num_workers)]
    raise TypeError(f"A3C cannot use env argument of type {type(env).__name__}")


class Learner:
    """One actor-learner: its env, local model copy, own RNG and episode bookkeeping."""

    def __init__(self, index: int, env: gym.Env, model: GaussianActorCritic, seed: int) -> None:
        """``seed``: the run's seed; the robot's env is seeded with ``seed + 10_007 * (index + 1)``."""
        self.index = index
        self.env = env
        self.local = copy.deepcopy(model)
        self.rng = algo_rng(seed, 100 + index)  # this learner's exploration noise
        self.seed = seed + 10_007 * (index + 1)
        self.obs: np.ndarray | None = None
        self.ep_return = 0.0
        self.ep_len = 0

    def reset(self, seed: int | None) -> None:
        obs, _ = self.env.reset(seed=seed)
        self.obs = np.asarray(obs, dtype=np.float32).reshape(-1)
        self.ep_return = 0.0
        self.ep_len = 0

    def current_obs(self) -> np.ndarray:
        """``obs`` ``(obs_dim,)``, what the robot acts on next; a clear error before the first ``reset``."""
        if self.obs is None:
            raise RuntimeError(f"A3C learner {self.index}: no observation before reset")
        return self.obs


@register
class A3C(GaussianPolicyMixin, Algorithm):
    """A3C (see the module docstring for the env argument and the threading model)."""

    name = "a3c"
    Config = A3CConfig
    wants_env_fn = True  # the runner passes env_fn(i) -> gym.Env, one robot each

    def __init__(self, env: EnvArg, config: A3CConfig | None = None, seed: int = 0) -> None:
        config = config if config is not None else self.Config()
        super().__init__(env, config, seed)
        limit_torch_threads()
        envs = resolve_envs(env, config.num_workers)
        obs_space, act_space = envs[0].observation_space, envs[0].action_space
        self._init_spaces_and_seed(obs_space, act_space)
        self.torch_gen = torch.Generator().manual_seed(self.seed)  # predict(deterministic=False)
        self.model = GaussianActorCritic(self.obs_dim, self.act_dim, config.hidden_sizes, config.init_log_std)
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=config.learning_rate)
        self.obs_norm = ObsNormalizer(self.obs_dim, config.normalize_obs)
        self.learners = [Learner(i, e, self.model, self.seed) for i, e in enumerate(envs)]
        self.num_envs = len(self.learners)
        self._lock = threading.RLock()  # re-entrant: a callback may save() under it
        self._stop = threading.Event()
        self._error: BaseException | None = None
        self.updates = 0
        self._best: dict[str, Any] = empty_best()
        self._last_losses = {"policy_loss": float("nan"), "value_loss": float("nan")}

    # ------------------------------------------------------------------ one learner segment

    def _segment(self, learner: Learner, budget: int, callback: Callback | None) -> None:
        """Steps (1)-(4) of the module docstring for one learner."""
        c = self.config
        with self._lock:
            learner.local.load_state_dict(self.model.state_dict())
        local = learner.local
        obs_list: list[np.ndarray] = []
        raw_list: list[np.ndarray] = []
        act_list: list[np.ndarray] = []
        rew_list: list[float] = []
        cut = "none"  # how the segment's last step ended: none / terminated / truncated
        finished: list[tuple[float, int]] = []
        for _ in range(c.n_steps):
            raw_obs = learner.current_obs()
            obs = self.obs_norm.normalize(raw_obs)  # shared statistics, folded in under the lock
            with torch.no_grad():
                mu = local.mu(torch.as_tensor(obs).unsqueeze(0))[0].numpy()
                std = local.log_std.exp().numpy()
            action = mu + std * learner.rng.standard_normal(self.act_dim)  # own RNG: thread-safe
            next_obs, reward, terminated, truncated, _ = learner.env.step(self.scaler.to_env(action))
            next_obs = np.asarray(next_obs, dtype=np.float32).reshape(-1)
            obs_list.append(obs)
            raw_list.append(raw_obs)
            act_list.append(action.astype(np.float32))
            rew_list.append(float(reward))
            learner.ep_return += float(reward)
            learner.ep_len += 1
            learner.obs = next_obs
            if terminated or truncated:
                finished.append((learner.ep_return, learner.ep_len))
                cut = "terminated" if terminated else "truncated"
                learner.reset(seed=None)
                break

        obs_t = torch.as_tensor(np.stack(obs_list))
        act_t = torch.as_tensor(np.stack(act_list))
        with torch.no_grad():
            if cut == "terminated":
                bootstrap = 0.0
            else:
                # V of the segment's last successor state (n_steps >= 1: the loop ran)
                bootstrap = float(local.v(torch.as_tensor(self.obs_norm.normalize(next_obs)).unsqueeze(0))[0])
        returns = np.zeros(len(rew_list))
        running = bootstrap
        for t in reversed(range(len(rew_list))):
            running = rew_list[t] + c.gamma * running
            returns[t] = running
        dist = local.dist(obs_t)
        values = local.v(obs_t)
        adv = torch.as_tensor(returns, dtype=torch.float32) - values
        policy_loss = -(dist.log_prob(act_t).sum(-1) * adv.detach()).mean()
        value_loss = adv.pow(2).mean()
        entropy = dist.entropy().sum(-1).mean()
        loss = policy_loss + c.vf_coef * value_loss - c.ent_coef * entropy
        local.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(local.parameters(), c.max_grad_norm)

        with self._lock:  # (4): local gradients -> shared parameters
            for shared_p, local_p in zip(self.model.parameters(), local.parameters()):
                shared_p.grad = None if local_p.grad is None else local_p.grad.clone()
            self.optimizer.step()
            self.obs_norm.update(np.stack(raw_list))
            self.updates += 1
            self.num_timesteps += len(rew_list)
            self._last_losses = {"policy_loss": float(policy_loss.detach()), "value_loss": float(value_loss.detach())}
            for ep_return, ep_len in finished:
                if not self._finish_episode(learner.index, ep_return, ep_len, callback):
                    self._stop.set()
            if self.num_timesteps >= budget:
                self._stop.set()

    def _finish_episode(self, robot: int, ep_return: float, ep_len: int, callback: Callback | None) -> bool:
        extra = {"updates": self.updates, "time_s": self.stopwatch.elapsed_s, **self._last_losses}
        return self._record_episode(ep_return, ep_len, robot, callback, extra)

    # ------------------------------------------------------------------ learn

    def learn(self, budget: int, callback: Callback | None = None) -> None:
        self._stop.clear()
        self._error = None
        if self.num_timesteps >= budget:
            return
        for learner in self.learners:  # first start / resume: every robot at an episode start
            if learner.obs is None:
                learner.reset(seed=learner.seed + 1_000_003 * self.num_episodes)
        self.stopwatch.start()
        try:
            if self.config.deterministic:
                while not self._stop.is_set():
                    for learner in self.learners:
                        self._segment(learner, budget, callback)
                        if self._stop.is_set():
                            break
            else:
                self._run_threads(budget, callback)
        finally:
            self.stopwatch.stop()
        if self._error is not None:
            raise RuntimeError(f"an A3C learner failed: {self._error!r}") from self._error

    def _run_threads(self, budget: int, callback: Callback | None) -> None:
        def work(learner: Learner) -> None:
            limit_torch_threads()
            try:
                while not self._stop.is_set():
                    self._segment(learner, budget, callback)
            except BaseException as exc:  # surfaced in the calling thread
                self._error = exc
                self._stop.set()

        threads = [
            threading.Thread(target=work, args=(lr,), name=f"a3c-learner-{lr.index}", daemon=True)
            for lr in self.learners
        ]
        for th in threads:
            th.start()
        try:
            for th in threads:
                while th.is_alive():
                    th.join(timeout=0.2)  # short joins keep Ctrl-C deliverable
        finally:
            self._stop.set()
            for th in threads:
                th.join()

    # ------------------------------------------------------------------ inference + checkpoints

    def state_dict(self) -> dict[str, Any]:
        with self._lock:
            return {
                **self._learner_state(),
                "learner_rngs": [rng_state(lr.rng) for lr in self.learners],
                **self._progress_state(updates=self.updates),
            }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if len(state["learner_rngs"]) != len(self.learners):
            raise ValueError(f"checkpoint has {len(state['learner_rngs'])} learners, env gives {len(self.learners)}")
        self._load_learner_state(state)
        for lr, s in zip(self.learners, state["learner_rngs"]):
            set_rng_state(lr.rng, s)
            lr.obs = None  # each robot restarts at an episode boundary
        self.updates = int(self._load_progress_state(state)["updates"])
