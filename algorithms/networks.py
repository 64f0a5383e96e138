"""MLP actor / critic networks (torch, CPU) and their input normalization.

Paper section 6: three hidden layers of 300 units each. Actions are normalized to [-1, 1]
(``algorithms.base.ActionScaler`` maps them to the env's bounds); observations optionally go
through a running ``ObsNormalizer``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch import nn


def mlp(in_dim: int, out_dim: int, hidden_sizes: Sequence[int], activation: type[nn.Module] = nn.ReLU) -> nn.Sequential:
    """``in_dim`` -> hidden layers (each followed by ``activation``) -> linear ``out_dim``."""
    layers: list[nn.Module] = []
    last = in_dim
    for width in hidden_sizes:
        layers += [nn.Linear(last, int(width)), activation()]
        last = int(width)
    layers.append(nn.Linear(last, out_dim))
    return nn.Sequential(*layers)


def output_layer(net: nn.Sequential) -> nn.Linear:
    """The last (linear) layer of an :func:`mlp`, for its own initialization."""
    last = net[-1]
    if not isinstance(last, nn.Linear):
        raise TypeError(f"the last layer is a {type(last).__name__}, not nn.Linear")
    return last


def init_small_output(net: nn.Sequential, bound: float = 3e-3) -> None:
    """Output weights and bias uniform in [-bound, bound] (DDPG paper, Lillicrap et al.): start near zero."""
    last = output_layer(net)
    nn.init.uniform_(last.weight, -bound, bound)
    nn.init.uniform_(last.bias, -bound, bound)


class DeterministicActor(nn.Module):
    """mu(s): ``(B, obs_dim)`` -> ``(B, act_dim)`` in [-1, 1] (tanh output)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden_sizes: Sequence[int]) -> None:
        super().__init__()
        self.net = mlp(obs_dim, act_dim, hidden_sizes)
        init_small_output(self.net)  # start near the action-space centre

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.net(obs))


class QCritic(nn.Module):
    """Q(s, a): ``(B, obs_dim)``, ``(B, act_dim)`` -> ``(B,)``."""

    def __init__(self, obs_dim: int, act_dim: int, hidden_sizes: Sequence[int]) -> None:
        super().__init__()
        self.net = mlp(obs_dim + act_dim, 1, hidden_sizes)
        init_small_output(self.net)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([obs, action], dim=-1)).squeeze(-1)


class GaussianActorCritic(nn.Module):
    """Stochastic policy N(mu(s), exp(log_std)) over normalized actions, plus a value head V(s).

    Used by PPO and A3C. ``mu`` is unbounded (the env-side scaler clips to [-1, 1]);
    ``log_std`` is a state-independent parameter ``(act_dim,)``.
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden_sizes: Sequence[int], init_log_std: float = -0.5) -> None:
        super().__init__()
        self.mu = mlp(obs_dim, act_dim, hidden_sizes, activation=nn.Tanh)
        self.value = mlp(obs_dim, 1, hidden_sizes, activation=nn.Tanh)
        self.log_std = nn.Parameter(torch.full((act_dim,), float(init_log_std)))
        for net, gain in ((self.mu, 0.01), (self.value, 1.0)):  # CleanRL's: a near-zero initial mean action
            last = output_layer(net)
            nn.init.orthogonal_(last.weight, gain=gain)
            nn.init.zeros_(last.bias)

    def dist(self, obs: torch.Tensor) -> torch.distributions.Normal:
        """Action distribution for ``(B, obs_dim)``: a Normal with batch shape ``(B, act_dim)``."""
        return torch.distributions.Normal(self.mu(obs), self.log_std.exp().expand(obs.shape[0], -1))

    def sample(self, obs: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
        """An action ``(B, act_dim)`` drawn with the caller's own ``generator`` (reproducible
        whatever else uses torch's global RNG)."""
        mu = self.mu(obs)
        return mu + self.log_std.exp() * torch.randn(mu.shape, generator=generator)

    def v(self, obs: torch.Tensor) -> torch.Tensor:
        """``(B, obs_dim)`` -> ``(B,)``."""
        return self.value(obs).squeeze(-1)


def soft_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """Polyak averaging, paper eq. (9): theta' <- tau * theta + (1 - tau) * theta'."""
    with torch.no_grad():
        for t, s in zip(target.parameters(), source.parameters()):
            t.mul_(1.0 - tau).add_(s, alpha=tau)


class ObsNormalizer:
    """Running mean / variance of observations; ``normalize`` maps to ~zero mean, unit variance.

    The per-cycle task mixes units (rad, rad/s, m/s^2, N), so raw inputs differ by orders of
    magnitude. Statistics are updated from collected observations only (never in ``predict``)
    and saved with the checkpoint. Disabled, it passes observations through unchanged.
    """

    def __init__(self, obs_dim: int, enabled: bool = True, clip: float = 10.0, eps: float = 1e-8) -> None:
        self.enabled = bool(enabled)
        self.clip = float(clip)
        self.eps = float(eps)
        self.mean = np.zeros(obs_dim)
        self.var = np.ones(obs_dim)
        self.count = 0.0

    def update(self, obs: np.ndarray) -> None:
        """Fold a batch ``(n, obs_dim)`` into the statistics (parallel Welford / Chan et al.)."""
        if not self.enabled:
            return
        x = np.asarray(obs, dtype=np.float64).reshape(-1, self.mean.shape[0])
        n = x.shape[0]
        if n == 0:
            return
        batch_mean, batch_var = x.mean(axis=0), x.var(axis=0)
        total = self.count + n
        delta = batch_mean - self.mean
        # new arrays rather than in-place: a concurrent reader (an A3C learner) sees each array
        # whole, old or new, at worst one step stale
        self.mean = self.mean + delta * n / total
        m2 = self.var * self.count + batch_var * n + delta**2 * self.count * n / total
        self.var = m2 / total
        self.count = total

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        """``(..., obs_dim)`` -> same shape, float32."""
        obs = np.asarray(obs, dtype=np.float32)
        if not self.enabled or self.count == 0:
            return obs
        z = (obs - self.mean) / np.sqrt(self.var + self.eps)
        return np.clip(z, -self.clip, self.clip).astype(np.float32)

    def state_dict(self) -> dict[str, Any]:
        return {"mean": self.mean.tolist(), "var": self.var.tolist(), "count": float(self.count)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.mean = np.asarray(state["mean"], dtype=np.float64)
        self.var = np.asarray(state["var"], dtype=np.float64)
        self.count = float(state["count"])
