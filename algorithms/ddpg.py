"""DDPG (Lillicrap et al. 2015), the single-agent baseline with uniform replay, and the shared
machinery Parallel DDPG builds on (``algorithms/parallel_ddpg.py``).

Per update (paper eqs. 5-9, Algorithm 1 lines 15-18), on a mini-batch (s, a, r, s', done):

    y      = r + gamma * (1 - terminated) * Q'(s', mu'(s'))        # target, eq. (6)
    L_Q    = mean((y - Q(s, a))^2)                                   # critic MSE, eq. (5)
    L_mu   = -mean(Q(s, mu(s)))                                      # deterministic PG, eq. (7)
           = -mean(Q(s, mu(s))) / mean|Q| + action_l2 * mean(|mu(s)|^2)  with action_l2 > 0
    theta' <- tau * theta + (1 - tau) * theta'                       # soft target update, eq. (9)

``action_l2`` (default 0: eq. 7 as it is) pulls the actor towards action 0 (for WalkControl: the
base walk) where the critic's slope does not tell it otherwise: with Adam the actor's weights move
at about the learning rate whatever the size of dQ/da, so an untrained critic's meaningless slope
alone drives an actor from mu ~ 0 to |mu| ~ 1 within ~75 updates (WalkControl, docs/results.md
section 4). Q is divided by its batch mean magnitude (no gradient through it; TD3+BC, Fujimoto & Gu
2021), so the pull keeps its weight while Q grows to ~r / (1 - gamma) and its slope errors with it.

Exploration: a = mu(s) + N (eq. 10), N an Ornstein-Uhlenbeck process re-initialized each
episode (Algorithm 1 line 5) or Gaussian noise, in normalized action units. The first
``learning_starts`` steps are warm-up, before any update: a ~ U(-1, 1) (CleanRL, SB3), or
a ~ N(0, warmup_std^2) for a task whose action 0 already works (WalkControl's base walk: full-scale
random offsets topple it within ~2 s, see configs/ddpg.toml). The actor's output layer starts
near zero (``networks.init_small_output``), so the untrained policy is mu(s) ~ 0. A single env or
a vector env (N robots sharing the networks) both work; every robot's transition goes to replay.
"""

from __future__ import annotations

import copy
import dataclasses
from typing import Any

import gymnasium as gym
import numpy as np
import torch
import torch.nn.functional as F

from algorithms.base import (
    Algorithm,
    Callback,
    VecStepper,
    algo_rng,
    empty_best,
    env_spaces,
    limit_torch_threads,
    require_positive,
    rng_state,
    set_rng_state,
)
from algorithms.networks import DeterministicActor, ObsNormalizer, QCritic, soft_update
from algorithms.registry import register
from algorithms.replay import Replay, UniformReplay


@dataclasses.dataclass
class DDPGConfig:
    """DDPG hyperparameters; network and learning defaults are the paper's (section 6)."""

    hidden_sizes: tuple[int, ...] = (300, 300, 300)
    actor_lr: float = 1e-4
    critic_lr: float = 1e-3
    gamma: float = 0.995
    tau: float = 0.01
    batch_size: int = 64
    buffer_size: int = 100_000  # transitions (the common pool in Parallel DDPG)
    learning_starts: int = 1_000  # env steps of warm-up actions (``warmup``) before the first update
    warmup: str = "uniform"  # warm-up actions: "uniform" in [-1, 1], or "gaussian": N(0, warmup_std^2), clipped
    warmup_std: float = 0.1  # "gaussian" warm-up, normalized action units
    train_every: int = 1  # vector steps between update rounds
    gradient_steps: int = 1  # updates per member per round (per member: 1 update per vector step)
    update_at: str = "step"  # "step": as due; "episode_end": the due updates when an episode ends
    noise: str = "ou"  # "ou", "gaussian" or "none"
    noise_std: float = 0.2  # in normalized action units ([-1, 1])
    ou_theta: float = 0.15
    max_grad_norm: float = 0.0  # 0 = no gradient clipping
    action_l2: float = 0.0  # weight of mean |mu(s)|^2 (normalized units) against Q / mean|Q| in the actor loss; 0 = eq. 7
    normalize_obs: bool = True  # running mean/std of observations (inputs mix rad, m/s^2, N)

    def __post_init__(self) -> None:
        if self.update_at not in ("step", "episode_end"):
            raise ValueError(f"update_at must be 'step' or 'episode_end', got {self.update_at!r}")
        if self.noise not in ("ou", "gaussian", "none"):
            raise ValueError(f"noise must be 'ou', 'gaussian' or 'none', got {self.noise!r}")
        if self.warmup not in ("uniform", "gaussian"):
            raise ValueError(f"warmup must be 'uniform' or 'gaussian', got {self.warmup!r}")
        for name in ("noise_std", "warmup_std", "action_l2"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        require_positive(self, ("batch_size", "buffer_size", "train_every", "gradient_steps"))
        if not 0.0 < self.tau <= 1.0:
            raise ValueError(f"tau must be in (0, 1], got {self.tau}")
        self.hidden_sizes = tuple(int(h) for h in self.hidden_sizes)


class Member:
    """One actor-critic pair with its target copies and optimizers."""

    def __init__(self, obs_dim: int, act_dim: int, config: DDPGConfig) -> None:
        self.actor = DeterministicActor(obs_dim, act_dim, config.hidden_sizes)
        self.critic = QCritic(obs_dim, act_dim, config.hidden_sizes)
        self.actor_target = copy.deepcopy(self.actor)  # Algorithm 1 line 2
        self.critic_target = copy.deepcopy(self.critic)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=config.actor_lr)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=config.critic_lr)

    def policy_state(self) -> dict[str, Any]:
        return {"actor": self.actor.state_dict(), "critic": self.critic.state_dict()}

    def state_dict(self) -> dict[str, Any]:
        return {
            **self.policy_state(),
            "actor_target": self.actor_target.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.actor_target.load_state_dict(state["actor_target"])
        self.critic_target.load_state_dict(state["critic_target"])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])


@register
class DDPG(Algorithm):
    """DDPG with uniform replay. ``env``: a gym.Env or gym.vector.VectorEnv with 1-D Box spaces.

    ``learn`` counts env steps over all robots; metrics after every finished episode.
    ``best()`` returns ``{"score", "step", "episode", "kind": "policy", "policy": state}`` where
    ``policy`` (the members' actor/critic weights at the best episode return) can be put back
    with ``load_policy_state``.
    """

    name = "ddpg"
    Config = DDPGConfig

    def __init__(self, env: gym.Env | gym.vector.VectorEnv, config: DDPGConfig | None = None, seed: int = 0) -> None:
        config = config if config is not None else self.Config()
        super().__init__(env, config, seed)
        limit_torch_threads()
        obs_space, act_space, self.num_envs = env_spaces(env)
        self._init_spaces_and_seed(obs_space, act_space)
        self._predict_rng = algo_rng(self.seed, 1)
        self.members = [Member(self.obs_dim, self.act_dim, config) for _ in range(self.num_members())]
        self.replay: Replay = self._make_replay()
        self.obs_norm = ObsNormalizer(self.obs_dim, config.normalize_obs)
        self.stepper = VecStepper(env)
        self.vec_steps = 0
        self.updates = 0
        self._updates_due = 0  # update rounds owed (paid at once with update_at="episode_end")
        self._best: dict[str, Any] = empty_best()
        self._last_losses = {"critic_loss": float("nan"), "actor_loss": float("nan")}
        self._ep_return = np.zeros(self.num_envs)
        self._ep_len = np.zeros(self.num_envs, dtype=np.int64)
        self._noise_state = np.zeros((self.num_envs, self.act_dim))

    # ------------------------------------------------------------------ hooks for Parallel DDPG

    def num_members(self) -> int:
        return 1

    def _make_replay(self) -> Replay:
        return UniformReplay(self.config.buffer_size, self.obs_dim, self.act_dim)

    @torch.no_grad()
    def _propose(self, obs: np.ndarray) -> np.ndarray:
        """Greedy normalized action ``(n, act_dim)`` for raw observations ``(n, obs_dim)``."""
        return self.members[0].actor(torch.as_tensor(self.obs_norm.normalize(obs))).numpy()

    # ------------------------------------------------------------------ exploration

    def _warmup_action(self) -> np.ndarray:
        """Warm-up action ``(num_envs, act_dim)`` in [-1, 1]: uniform, or N(0, warmup_std^2) clipped."""
        shape = (self.num_envs, self.act_dim)
        if self.config.warmup == "uniform":
            return self.rng.uniform(-1.0, 1.0, shape)
        return np.clip(self.config.warmup_std * self.rng.standard_normal(shape), -1.0, 1.0)

    def _noise(self) -> np.ndarray:
        """Exploration noise ``(num_envs, act_dim)`` for this step."""
        c = self.config
        if c.noise == "none":
            return np.zeros((self.num_envs, self.act_dim))
        white = self.rng.standard_normal((self.num_envs, self.act_dim))
        if c.noise == "gaussian":
            return c.noise_std * white
        # Ornstein-Uhlenbeck with dt = 1: dx = -theta x + sigma dW
        self._noise_state += -c.ou_theta * self._noise_state + c.noise_std * white
        return self._noise_state.copy()

    # ------------------------------------------------------------------ learning

    def _update(self, member: Member) -> None:
        c = self.config
        b = self.replay.sample(c.batch_size, self.rng)
        obs = torch.as_tensor(self.obs_norm.normalize(b.obs))  # replay keeps raw observations
        act = torch.as_tensor(b.action)
        rew = torch.as_tensor(b.reward)
        next_obs = torch.as_tensor(self.obs_norm.normalize(b.next_obs))
        term = torch.as_tensor(b.terminated)
        with torch.no_grad():
            target_q = rew + c.gamma * (1.0 - term) * member.critic_target(next_obs, member.actor_target(next_obs))
        critic_loss = F.mse_loss(member.critic(obs, act), target_q)
        member.critic_opt.zero_grad()
        critic_loss.backward()
        if c.max_grad_norm > 0:
            torch.nn.utils.clip_grad_norm_(member.critic.parameters(), c.max_grad_norm)
        member.critic_opt.step()

        mu = member.actor(obs)
        q = member.critic(obs, mu)
        if c.action_l2 > 0.0:  # Q over its batch scale (TD3+BC's): the pull to 0 keeps its weight as Q grows
            actor_loss = -(q / q.abs().mean().detach().clamp_min(1e-6)).mean() + c.action_l2 * mu.pow(2).sum(-1).mean()
        else:
            actor_loss = -q.mean()
        member.actor_opt.zero_grad()
        actor_loss.backward()
        if c.max_grad_norm > 0:
            torch.nn.utils.clip_grad_norm_(member.actor.parameters(), c.max_grad_norm)
        member.actor_opt.step()

        soft_update(member.critic_target, member.critic, c.tau)
        soft_update(member.actor_target, member.actor, c.tau)
        self.updates += 1
        self._last_losses = {"critic_loss": float(critic_loss.detach()), "actor_loss": float(actor_loss.detach())}

    def _start_episodes(self) -> None:
        """Reset the env: the first time with the run's seed, after a resume with a derived one."""
        self.stepper.reset(seed=self.seed + 1_000_003 * self.num_episodes)
        self.replay.discard_open_episodes()
        self._ep_return[:] = 0.0
        self._ep_len[:] = 0
        self._noise_state[:] = 0.0

    def learn(self, budget: int, callback: Callback | None = None) -> None:
        c = self.config
        if self.stepper.obs is None:
            self._start_episodes()
        self.stopwatch.start()
        try:
            while self.num_timesteps < budget:
                obs = self.stepper.current_obs()
                if self.num_timesteps < c.learning_starts:
                    action_norm = self._warmup_action()
                else:
                    action_norm = np.clip(self._propose(obs) + self._noise(), -1.0, 1.0)
                res = self.stepper.step(self.scaler.to_env(action_norm))
                valid = res.valid
                rows = np.flatnonzero(valid)
                self.obs_norm.update(res.obs[rows])
                self.replay.add(
                    res.obs[rows], action_norm[rows], res.reward[rows], res.next_obs[rows],
                    res.terminated[rows], env_indices=rows,
                )
                self.num_timesteps += int(rows.size)
                self.vec_steps += 1
                self._ep_return[rows] += res.reward[rows]
                self._ep_len[rows] += 1

                if self.num_timesteps >= c.learning_starts and self.vec_steps % c.train_every == 0:
                    self._updates_due += c.gradient_steps
                if self._updates_due and (c.update_at == "step" or res.done.any()):
                    # "episode_end" is Algorithm 1's schedule (update after each round); the
                    # number of updates is the same either way, only their timing differs
                    for _ in range(self._updates_due):
                        for member in self.members:
                            self._update(member)
                    self._updates_due = 0

                keep_going = True
                for i in np.flatnonzero(res.done):
                    keep_going &= self._finish_episode(int(i), callback)
                if not keep_going:
                    break
        finally:
            self.stopwatch.stop()

    def _finish_episode(self, i: int, callback: Callback | None) -> bool:
        """Route robot i's episode, track the best, report; False when the callback says stop."""
        excellent = self.replay.end_episode(i)
        ep_return, ep_len = float(self._ep_return[i]), int(self._ep_len[i])
        self._ep_return[i] = 0.0
        self._ep_len[i] = 0
        self._noise_state[i] = 0.0  # Algorithm 1 line 5: a fresh noise process per episode
        extra = {
            "excellent": bool(excellent),
            "updates": self.updates,
            "time_s": self.stopwatch.elapsed_s,
            **self._last_losses,
            **self._replay_metrics(),
        }
        return self._record_episode(ep_return, ep_len, i, callback, extra)

    def _replay_metrics(self) -> dict[str, Any]:
        return {"replay_size": len(self.replay)}

    # ------------------------------------------------------------------ inference

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float32)
        single = obs.ndim == 1
        batch = obs.reshape(-1, self.obs_dim)
        action_norm = self._propose(batch)
        if not deterministic:
            action_norm = action_norm + self.config.noise_std * self._predict_rng.standard_normal(action_norm.shape)
        action = self.scaler.to_env(action_norm)
        return action[0] if single else action

    def policy_state(self) -> dict[str, Any]:
        """The members' actor/critic weights and observation statistics (what ``predict`` needs), deep-copied."""
        members = [m.policy_state() for m in self.members]
        return copy.deepcopy({"members": members, "obs_norm": self.obs_norm.state_dict()})

    def load_policy_state(self, policy: dict[str, Any]) -> None:
        """Put back weights from ``policy_state`` / ``best()["policy"]`` (for evaluation)."""
        if len(policy["members"]) != len(self.members):
            raise ValueError(f"policy has {len(policy['members'])} members, algorithm {len(self.members)}")
        for m, s in zip(self.members, policy["members"]):
            m.actor.load_state_dict(s["actor"])
            m.critic.load_state_dict(s["critic"])
        self.obs_norm.load_state_dict(policy["obs_norm"])

    # ------------------------------------------------------------------ checkpoints

    def state_dict(self) -> dict[str, Any]:
        return {
            "members": [m.state_dict() for m in self.members],
            "replay": self.replay.state_dict(),
            "obs_norm": self.obs_norm.state_dict(),
            "rng": rng_state(self.rng),
            "predict_rng": rng_state(self._predict_rng),
            **self._progress_state(vec_steps=self.vec_steps, updates=self.updates, updates_due=self._updates_due),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if len(state["members"]) != len(self.members):
            raise ValueError(f"checkpoint has {len(state['members'])} members, config {len(self.members)}")
        for m, s in zip(self.members, state["members"]):
            m.load_state_dict(s)
        self.replay.load_state_dict(state["replay"])
        self.obs_norm.load_state_dict(state["obs_norm"])
        set_rng_state(self.rng, state["rng"])
        set_rng_state(self._predict_rng, state["predict_rng"])
        counters = self._load_progress_state(state)
        self.vec_steps = int(counters["vec_steps"])
        self.updates = int(counters["updates"])
        self._updates_due = int(counters["updates_due"])
        self.stepper.obs = None  # the env restarts at an episode boundary on the next learn()
