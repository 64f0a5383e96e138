"""gaitforge learning algorithms, swappable by name (``algorithms.registry.get(name)``).

Parallel DDPG with heterogeneous replay (the paper's method), DDPG, PPO, A3C and CMA-ES; all
consume only Gymnasium interfaces. Importing this package registers every algorithm.

    import gymnasium as gym
    from algorithms import registry

    env = gym.vector.SyncVectorEnv([lambda: gym.make("Pendulum-v1")] * 2)
    cls = registry.get("parallel_ddpg")            # or "ddpg", "ppo", "a3c", "cmaes"
    algo = cls(env, cls.Config(num_members=3), seed=0)
    algo.learn(21_000, callback=lambda m: print(m["step"], m["reward"]))
    algo.save("run/checkpoint.pt")
    algo = cls.load("run/checkpoint.pt", env)      # resumes counters, replay, RNG streams
    action = algo.predict(obs)                      # (obs_dim,) -> (act_dim,), env units
    algo.progress()                                 # Progress(budget_used, num_timesteps, ..., best_score)

``cls.progress_unit`` says what the budget counts: env steps, or episodes for CMA-ES (one
evaluation = one one-step episode). A3C takes ``env_fn(i) -> gym.Env`` (one robot per learner;
``A3C.wants_env_fn``). The runner around them (configs, run folders, CLIs) is ``experiments/``.
"""

from algorithms.a3c import A3C, A3CConfig
from algorithms.base import Algorithm, Progress, ProgressUnit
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
    "Progress",
    "ProgressUnit",
    "get",
    "median_q_vote",
    "names",
    "register",
]
