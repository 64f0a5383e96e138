"""Parallel DDPG with heterogeneous experience replay (the paper's method, section 4.1).

What differs from DDPG (``algorithms/ddpg.py``, which holds the shared update math):

1. **Parallel robots.** The N robots of a vector env collect experience at the same time with
   the same (shared) networks; all their transitions feed the same replay.
2. **K actor-critic members and median-Q voting.** Each member j proposes ``a_j = mu_j(s)``
   and scores it. The executed action is the proposal whose score is the median of the K
   scores (paper: ``a = mu(s|theta^mu_j)`` with ``Q(s, a_j|theta^Q_j) = median_i Q(s, a_i|theta^Q_i)``).
   Choice made here, read off that formula: by default each proposal is scored by **its own
   member's critic** (``vote_q = "own"``); ``vote_q = "mean"`` scores every proposal by the mean of
   all K critics instead. For even K the lower median is taken. Exploration noise is added to
   the voted action. Every member is trained as a full DDPG learner on its own mini-batches
   drawn from the shared pools.
3. **Heterogeneous replay** (``algorithms/replay.py``): screening unit -> common pool, and the
   episodes whose reward per step beats the best so far also -> excellent pool; each
   mini-batch comes from the excellent pool with probability ``alpha``.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import torch

from algorithms.ddpg import DDPG, DDPGConfig
from algorithms.registry import register
from algorithms.replay import ExcellenceCriterion, HeterogeneousReplay


def median_q_vote(q_values: np.ndarray) -> np.ndarray:
    """Index of the median-scored proposal per robot.

    ``q_values``: ``(K, n)`` score of member k's proposal for robot i. Returns ``(n,)`` int
    indices in [0, K): the member whose score is the (lower, for even K) median. Ties are broken
    by member index (stable sort), so the vote is deterministic.
    """
    q_values = np.asarray(q_values)
    if q_values.ndim != 2 or q_values.shape[0] == 0:
        raise ValueError(f"q_values must have shape (K, n) with K >= 1, got {q_values.shape}")
    k = q_values.shape[0]
    order = np.argsort(q_values, axis=0, kind="stable")
    return order[(k - 1) // 2]


@dataclasses.dataclass
class ParallelDDPGConfig(DDPGConfig):
    """DDPG's hyperparameters plus the members, the vote and the two pools.

    The paper gives no values for K, alpha or the pool sizes; these defaults are ours.
    """

    num_members: int = 3  # K actor-critic members voting by median Q
    vote_q: str = "own"  # "own": member j's critic scores a_j; "mean": mean of all critics
    excellent_size: int = 20_000  # transitions in the excellent pool (buffer_size: common pool)
    alpha: float = 0.3  # probability a mini-batch comes from the excellent pool
    criterion: str = "best_so_far"  # or "top_quantile" (see replay.ExcellenceCriterion)
    criterion_margin: float = 0.0  # best_so_far: must beat the best by more than this
    criterion_quantile: float = 0.9  # top_quantile: the quantile to reach
    criterion_window: int = 100  # top_quantile: episodes the quantile looks back on

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.num_members < 1:
            raise ValueError(f"num_members must be >= 1, got {self.num_members}")
        if self.vote_q not in ("own", "mean"):
            raise ValueError(f"vote_q must be 'own' or 'mean', got {self.vote_q!r}")
        if self.excellent_size <= 0:
            raise ValueError(f"excellent_size must be positive, got {self.excellent_size}")
        if not 0.0 <= self.alpha <= 1.0:
            raise ValueError(f"alpha must be in [0, 1], got {self.alpha}")
        if self.criterion not in ExcellenceCriterion.MODES:
            raise ValueError(f"criterion must be one of {ExcellenceCriterion.MODES}, got {self.criterion!r}")


@register
class ParallelDDPG(DDPG):
    """Parallel DDPG (see the module docstring). Same public surface as ``DDPG``."""

    name = "parallel_ddpg"
    Config = ParallelDDPGConfig
    config: ParallelDDPGConfig
    replay: HeterogeneousReplay

    def num_members(self) -> int:
        return int(self.config.num_members)

    def _make_replay(self) -> HeterogeneousReplay:
        c = self.config
        criterion = ExcellenceCriterion(c.criterion, c.criterion_margin, c.criterion_quantile, c.criterion_window)
        return HeterogeneousReplay(
            c.buffer_size, c.excellent_size, self.obs_dim, self.act_dim, self.num_envs, c.alpha, criterion,
        )

    @torch.no_grad()
    def proposals_and_scores(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each member's proposal ``(K, n, act_dim)`` and its vote score ``(K, n)`` for raw
        observations ``(n, obs_dim)``."""
        s = torch.as_tensor(self.obs_norm.normalize(obs))
        proposals = torch.stack([m.actor(s) for m in self.members])  # (K, n, A)
        if self.config.vote_q == "own":
            scores = torch.stack([m.critic(s, proposals[j]) for j, m in enumerate(self.members)])
        else:  # mean over all critics of each proposal
            scores = torch.stack([
                torch.stack([m.critic(s, proposals[j]) for m in self.members]).mean(0)
                for j in range(len(self.members))
            ])
        return proposals.numpy(), scores.numpy()

    def _propose(self, obs: np.ndarray) -> np.ndarray:
        if len(self.members) == 1:
            return super()._propose(obs)
        proposals, scores = self.proposals_and_scores(obs)
        chosen = median_q_vote(scores)
        return proposals[chosen, np.arange(proposals.shape[1])]

    def _replay_metrics(self) -> dict[str, Any]:
        r = self.replay
        return {
            "replay_size": len(r.common),
            "excellent_size": len(r.excellent),
            "excellent_episodes": r.excellent_episodes,
            "excellent_batches": r.sampled["excellent"],
            "common_batches": r.sampled["common"],
        }
