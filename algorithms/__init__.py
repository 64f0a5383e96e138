"""gaitforge learning algorithms, swappable by name (``algorithms.registry.get(name)``).

Parallel DDPG with heterogeneous replay (the paper's method), DDPG, PPO, A3C and CMA-ES; all
consume only Gymnasium interfaces. Importing this package registers every algorithm.
"""

from algorithms.a3c import A3C, A3CConfig
from algorithms.base import Algorithm
from algorithms.cmaes import CMAES, CMAESConfig
from algorithms.ddpg import DDPG, DDPGConfig
from algorithms.parallel_ddpg import ParallelDDPG, ParallelDDPGConfig, median_q_vote
from algorithms.ppo import PPO, PPOConfig
from algorithms.registry import get, names, register

__all__ = [
    "A3C",
    "A3CConfig",
    "Algorithm",
    "CMAES",
    "CMAESConfig",
    "DDPG",
    "DDPGConfig",
    "ParallelDDPG",
    "ParallelDDPGConfig",
    "PPO",
    "PPOConfig",
    "get",
    "median_q_vote",
    "names",
    "register",
]
