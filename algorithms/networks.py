"""MLP actor / critic networks (torch, CPU).

Paper section 6: three hidden layers of 300 units each. Actions are normalized to [-1, 1]
(``algorithms.base.ActionScaler`` maps them to the env's bounds).
"""

from __future__ import annotations

from collections.abc import Sequence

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


class DeterministicActor(nn.Module):
    """mu(s): ``(B, obs_dim)`` -> ``(B, act_dim)`` in [-1, 1] (tanh output)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden_sizes: Sequence[int]) -> None:
        super().__init__()
        self.net = mlp(obs_dim, act_dim, hidden_sizes)
        # small last layer (DDPG paper, Lillicrap et al.): start near the action-space centre
        last = self.net[-1]
        nn.init.uniform_(last.weight, -3e-3, 3e-3)
        nn.init.uniform_(last.bias, -3e-3, 3e-3)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.net(obs))


class QCritic(nn.Module):
    """Q(s, a): ``(B, obs_dim)``, ``(B, act_dim)`` -> ``(B,)``."""

    def __init__(self, obs_dim: int, act_dim: int, hidden_sizes: Sequence[int]) -> None:
        super().__init__()
        self.net = mlp(obs_dim + act_dim, 1, hidden_sizes)
        last = self.net[-1]
        nn.init.uniform_(last.weight, -3e-3, 3e-3)
        nn.init.uniform_(last.bias, -3e-3, 3e-3)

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
        nn.init.orthogonal_(self.mu[-1].weight, gain=0.01)
        nn.init.zeros_(self.mu[-1].bias)
        nn.init.orthogonal_(self.value[-1].weight, gain=1.0)
        nn.init.zeros_(self.value[-1].bias)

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
