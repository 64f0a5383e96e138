"""PPO (Schulman et al. 2017): clipped surrogate objective, GAE, a vector env of N robots.

Each iteration collects ``n_steps`` vector steps from all robots with the current Gaussian
policy, then runs ``update_epochs`` passes of mini-batch SGD on

    ratio_t  = exp(log pi(a_t|s_t) - log pi_old(a_t|s_t))
    L_clip   = -mean(min(ratio_t * A_t, clip(ratio_t, 1 - eps, 1 + eps) * A_t))
    L_value  = 0.5 * mean((V(s_t) - R_t)^2)
    loss     = L_clip + vf_coef * L_value - ent_coef * entropy

with GAE advantages (lambda-returns):

    delta_t = r_t + gamma * V(s_{t+1}) * (1 - done_t) - V(s_t)
    A_t     = delta_t + gamma * lambda * (1 - done_t) * A_{t+1},      R_t = A_t + V(s_t)

A truncated (time-limit) episode is not a failure: its last reward gets ``gamma * V(s_final)``
added so the value is bootstrapped. Steps flagged invalid by ``VecStepper`` (NEXT_STEP reset
steps) carry no transition and are left out of the loss.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from algorithms.base import (
    Algorithm,
    Callback,
    GaussianPolicyMixin,
    VecStepper,
    empty_best,
    env_spaces,
    limit_torch_threads,
    require_positive,
)
from algorithms.networks import GaussianActorCritic, ObsNormalizer
from algorithms.registry import register


@dataclasses.dataclass
class PPOConfig:
    """PPO hyperparameters (CleanRL-style continuous-control defaults; gamma and the network
    size follow the paper's section 6 so the comparison uses the same discount and capacity)."""

    hidden_sizes: tuple[int, ...] = (300, 300, 300)
    learning_rate: float = 3e-4
    n_steps: int = 256  # vector steps per rollout (samples per iteration = n_steps * robots)
    gamma: float = 0.995
    gae_lambda: float = 0.95
    clip_coef: float = 0.2
    update_epochs: int = 10
    minibatch_size: int = 64
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    normalize_advantages: bool = True
    init_log_std: float = -0.5  # initial exploration std exp(-0.5) ~ 0.6 in normalized units
    normalize_obs: bool = True  # running mean/std of observations

    def __post_init__(self) -> None:
        require_positive(self, ("n_steps", "update_epochs", "minibatch_size"))
        if not 0.0 <= self.gae_lambda <= 1.0:
            raise ValueError(f"gae_lambda must be in [0, 1], got {self.gae_lambda}")
        self.hidden_sizes = tuple(int(h) for h in self.hidden_sizes)


def gae_advantages(
    rewards: np.ndarray,
    values: np.ndarray,
    dones: np.ndarray,
    valid: np.ndarray,
    last_values: np.ndarray,
    gamma: float,
    gae_lambda: float,
) -> tuple[np.ndarray, np.ndarray]:
    """GAE over a rollout of T vector steps and n robots.

    ``rewards``, ``values``, ``dones``, ``valid``: ``(T, n)``; ``last_values``: ``(n,)`` = V of
    the observation after the rollout. Returns ``(advantages, returns)``, both ``(T, n)``;
    invalid steps get advantage 0 and cut the recursion.
    """
    steps, n = rewards.shape
    adv = np.zeros((steps, n))
    last_gae = np.zeros(n)
    next_values = np.asarray(last_values, dtype=np.float64)
    for t in reversed(range(steps)):
        nonterminal = 1.0 - dones[t].astype(np.float64)
        delta = rewards[t] + gamma * next_values * nonterminal - values[t]
        last_gae = delta + gamma * gae_lambda * nonterminal * last_gae
        last_gae = np.where(valid[t], last_gae, 0.0)
        adv[t] = last_gae
        next_values = values[t]
    return adv, adv + values


@register
class PPO(GaussianPolicyMixin, Algorithm):
    """PPO on a gym.Env or gym.vector.VectorEnv with 1-D Box spaces (actions normalized to [-1, 1]).

    Metrics after each finished episode (``reward`` = its return); ``best()["policy"]`` is the
    model's state at the best episode return (``load_policy_state`` puts it back).
    """

    name = "ppo"
    Config = PPOConfig

    def __init__(self, env: gym.Env | gym.vector.VectorEnv, config: PPOConfig | None = None, seed: int = 0) -> None:
        config = config if config is not None else self.Config()
        super().__init__(env, config, seed)
        limit_torch_threads()
        obs_space, act_space, self.num_envs = env_spaces(env)
        self._init_spaces_and_seed(obs_space, act_space)
        self.torch_gen = torch.Generator().manual_seed(self.seed)  # action sampling
        self.model = GaussianActorCritic(self.obs_dim, self.act_dim, config.hidden_sizes, config.init_log_std)
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=config.learning_rate, eps=1e-5)
        self.obs_norm = ObsNormalizer(self.obs_dim, config.normalize_obs)
        self.stepper = VecStepper(env)
        self.iterations = 0
        self._best: dict[str, Any] = empty_best()
        self._last_losses = {"policy_loss": float("nan"), "value_loss": float("nan"), "approx_kl": float("nan")}
        self._ep_return = np.zeros(self.num_envs)
        self._ep_len = np.zeros(self.num_envs, dtype=np.int64)

    # ------------------------------------------------------------------ rollout + update

    def learn(self, budget: int, callback: Callback | None = None) -> None:
        if self.stepper.obs is None:
            self.stepper.reset(seed=self.seed + 1_000_003 * self.num_episodes)
            self._ep_return[:] = 0.0
            self._ep_len[:] = 0
        self.stopwatch.start()
        try:
            while self.num_timesteps < budget:
                keep_going = self._iteration(budget, callback)
                if not keep_going:
                    break
        finally:
            self.stopwatch.stop()

    def _iteration(self, budget: int, callback: Callback | None) -> bool:
        """One rollout (cut short by the budget or a stop) and one PPO update."""
        c = self.config
        n, T = self.num_envs, c.n_steps
        obs_buf = np.zeros((T, n, self.obs_dim), dtype=np.float32)
        act_buf = np.zeros((T, n, self.act_dim), dtype=np.float32)
        logp_buf = np.zeros((T, n))
        val_buf = np.zeros((T, n))
        rew_buf = np.zeros((T, n))
        done_buf = np.zeros((T, n), dtype=bool)
        valid_buf = np.zeros((T, n), dtype=bool)
        keep_going = True
        t_used = 0
        for t in range(T):
            raw_obs = self.stepper.current_obs()
            self.obs_norm.update(raw_obs)  # the rollout stores normalized observations
            obs = self.obs_norm.normalize(raw_obs)
            with torch.no_grad():
                obs_t = torch.as_tensor(obs)
                dist = self.model.dist(obs_t)
                action = self.model.sample(obs_t, self.torch_gen)
                logp = dist.log_prob(action).sum(-1)
                value = self.model.v(obs_t)
            res = self.stepper.step(self.scaler.to_env(action.numpy()))
            reward = res.reward.copy()
            if res.truncated.any():  # time limit: bootstrap from the final observation's value
                with torch.no_grad():
                    final_v = self.model.v(torch.as_tensor(self.obs_norm.normalize(res.next_obs))).numpy()
                reward = np.where(res.truncated & ~res.terminated, reward + c.gamma * final_v, reward)
            obs_buf[t], act_buf[t], logp_buf[t], val_buf[t] = obs, action.numpy(), logp.numpy(), value.numpy()
            rew_buf[t], done_buf[t], valid_buf[t] = reward, res.done, res.valid
            t_used = t + 1
            rows = np.flatnonzero(res.valid)
            self.num_timesteps += int(rows.size)
            self._ep_return[rows] += res.reward[rows]
            self._ep_len[rows] += 1
            for i in np.flatnonzero(res.done):
                keep_going &= self._finish_episode(int(i), callback)
            if not keep_going or self.num_timesteps >= budget:
                break

        with torch.no_grad():
            last_values = self.model.v(torch.as_tensor(self.obs_norm.normalize(self.stepper.current_obs()))).numpy()
        adv, ret = gae_advantages(
            rew_buf[:t_used], val_buf[:t_used], done_buf[:t_used], valid_buf[:t_used],
            last_values, c.gamma, c.gae_lambda,
        )
        mask = valid_buf[:t_used].reshape(-1)
        self._update(
            obs_buf[:t_used].reshape(-1, self.obs_dim)[mask],
            act_buf[:t_used].reshape(-1, self.act_dim)[mask],
            logp_buf[:t_used].reshape(-1)[mask],
            adv.reshape(-1)[mask],
            ret.reshape(-1)[mask],
        )
        self.iterations += 1
        return keep_going

    def _update(self, obs: np.ndarray, act: np.ndarray, old_logp: np.ndarray, adv: np.ndarray, ret: np.ndarray) -> None:
        """PPO epochs over ``m`` samples: obs ``(m, obs_dim)``, act ``(m, act_dim)``, others ``(m,)``."""
        c = self.config
        m = obs.shape[0]
        if m == 0:
            return
        obs_t, act_t = torch.as_tensor(obs), torch.as_tensor(act)
        old_logp_t = torch.as_tensor(old_logp, dtype=torch.float32)
        adv_t = torch.as_tensor(adv, dtype=torch.float32)
        ret_t = torch.as_tensor(ret, dtype=torch.float32)
        for _ in range(c.update_epochs):
            perm = self.rng.permutation(m)
            for start in range(0, m, c.minibatch_size):
                idx = torch.as_tensor(perm[start : start + c.minibatch_size])
                dist = self.model.dist(obs_t[idx])
                logp = dist.log_prob(act_t[idx]).sum(-1)
                log_ratio = logp - old_logp_t[idx]
                ratio = log_ratio.exp()
                mb_adv = adv_t[idx]
                if c.normalize_advantages and idx.numel() > 1:
                    mb_adv = (mb_adv - mb_adv.mean()) / (mb_adv.std() + 1e-8)
                policy_loss = torch.max(
                    -mb_adv * ratio, -mb_adv * torch.clamp(ratio, 1.0 - c.clip_coef, 1.0 + c.clip_coef)
                ).mean()
                value_loss = 0.5 * (self.model.v(obs_t[idx]) - ret_t[idx]).pow(2).mean()
                entropy = dist.entropy().sum(-1).mean()
                loss = policy_loss + c.vf_coef * value_loss - c.ent_coef * entropy
                self.optimizer.zero_grad()
                loss.backward()
                torch.nn.utils.clip_grad_norm_(self.model.parameters(), c.max_grad_norm)
                self.optimizer.step()
        with torch.no_grad():
            approx_kl = float(((ratio - 1.0) - log_ratio).mean())
        self._last_losses = {
            "policy_loss": float(policy_loss.detach()),
            "value_loss": float(value_loss.detach()),
            "approx_kl": approx_kl,
        }

    def _finish_episode(self, i: int, callback: Callback | None) -> bool:
        ep_return, ep_len = float(self._ep_return[i]), int(self._ep_len[i])
        self._ep_return[i] = 0.0
        self._ep_len[i] = 0
        extra = {"iterations": self.iterations, "time_s": self.stopwatch.elapsed_s, **self._last_losses}
        return self._record_episode(ep_return, ep_len, i, callback, extra)

    # ------------------------------------------------------------------ inference + checkpoints

    def state_dict(self) -> dict[str, Any]:
        return {
            **self._learner_state(),
            **self._progress_state(iterations=self.iterations),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self._load_learner_state(state)
        self.iterations = int(self._load_progress_state(state)["iterations"])
        self.stepper.obs = None
