"""Experience replay: a uniform ring buffer and the paper's two-pool heterogeneous replay.

Paper section 4.1 / Algorithm 1, lines 10-14: every transition is saved in the *experience
screening unit* and copied to the *common pool*; at the end of an episode its reward per step
``R_es`` is computed and, if it beats the historical best (the *criterion*), the whole episode is
also deposited in the *excellent pool*. Both pools have fixed sizes (oldest entries are dropped).
Each update samples its mini-batch from the excellent pool with probability ``alpha``, else from
the common pool.

Arrays: ``obs``/``next_obs`` float32 ``(n, obs_dim)``, ``action`` float32 ``(n, act_dim)``
(normalized to [-1, 1]), ``reward`` float32 ``(n,)``, ``terminated`` float32 ``(n,)`` (1.0 when
the episode really ended, so the target does not bootstrap; truncation is not termination).

:class:`Replay` is the interface the DDPG-family learners use; both buffers have it.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Protocol

import numpy as np
import torch

from algorithms.base import array_to_tensor, tensor_to_array

FIELDS = ("obs", "action", "reward", "next_obs", "terminated")


@dataclasses.dataclass
class Batch:
    """A sampled mini-batch (see the module docstring for shapes) and which pool it came from."""

    obs: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray
    source: str  # "uniform", "common" or "excellent"


class Replay(Protocol):
    """What a DDPG-family learner needs of its replay (``UniformReplay``, ``HeterogeneousReplay``)."""

    def __len__(self) -> int:
        """Transitions that can be sampled."""
        ...

    def add(
        self,
        obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        next_obs: np.ndarray,
        terminated: np.ndarray,
        env_indices: np.ndarray | None = None,
    ) -> None:
        """Store one transition per row (leading dim ``n``); ``env_indices`` (n,): the robot of each row."""
        ...

    def end_episode(self, env_index: int) -> bool:
        """Robot ``env_index``'s episode ended; True when it was kept as excellent."""
        ...

    def discard_open_episodes(self) -> None:
        """Forget episodes still running (the env was reset, e.g. on resume)."""
        ...

    def sample(self, batch_size: int, rng: np.random.Generator) -> Batch:
        """``batch_size`` transitions drawn with ``rng``."""
        ...

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to resume, as tensors and plain values (for ``torch.save``)."""
        ...

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`'s contents into a buffer built with the same sizes."""
        ...


class UniformReplay:
    """Fixed-capacity FIFO ring buffer with uniform sampling (with replacement)."""

    def __init__(self, capacity: int, obs_dim: int, act_dim: int) -> None:
        if capacity <= 0:
            raise ValueError(f"replay capacity must be positive, got {capacity}")
        self.capacity = int(capacity)
        self.obs_dim = int(obs_dim)
        self.act_dim = int(act_dim)
        self.obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.action = np.zeros((capacity, act_dim), dtype=np.float32)
        self.reward = np.zeros(capacity, dtype=np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.terminated = np.zeros(capacity, dtype=np.float32)
        self.pos = 0  # next slot to write
        self.size = 0
        self.total_added = 0

    def __len__(self) -> int:
        return self.size

    def add(
        self,
        obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        next_obs: np.ndarray,
        terminated: np.ndarray,
        env_indices: np.ndarray | None = None,
    ) -> None:
        """Append ``n`` transitions (leading dim ``n``; a single one may omit it).

        ``env_indices`` is accepted for interface parity with ``HeterogeneousReplay`` and ignored.
        """
        obs = np.asarray(obs, dtype=np.float32).reshape(-1, self.obs_dim)
        n = obs.shape[0]
        action = np.asarray(action, dtype=np.float32).reshape(n, self.act_dim)
        reward = np.asarray(reward, dtype=np.float32).reshape(n)
        next_obs = np.asarray(next_obs, dtype=np.float32).reshape(n, self.obs_dim)
        terminated = np.asarray(terminated, dtype=np.float32).reshape(n)
        if n > self.capacity:  # only the newest `capacity` survive anyway
            obs, action, reward, next_obs, terminated = (
                x[-self.capacity :] for x in (obs, action, reward, next_obs, terminated)
            )
            self.total_added += n - self.capacity
            n = self.capacity
        idx = (self.pos + np.arange(n)) % self.capacity
        self.obs[idx] = obs
        self.action[idx] = action
        self.reward[idx] = reward
        self.next_obs[idx] = next_obs
        self.terminated[idx] = terminated
        self.pos = int((self.pos + n) % self.capacity)
        self.size = int(min(self.size + n, self.capacity))
        self.total_added += n

    def end_episode(self, env_index: int) -> bool:
        """No screening in plain uniform replay: nothing to route (interface parity)."""
        return False

    def discard_open_episodes(self) -> None:
        """Interface parity with ``HeterogeneousReplay``: nothing is held back."""

    def sample(self, batch_size: int, rng: np.random.Generator, source: str = "uniform") -> Batch:
        if self.size == 0:
            raise RuntimeError("cannot sample from an empty replay buffer")
        idx = rng.integers(0, self.size, size=batch_size)
        return Batch(
            self.obs[idx], self.action[idx], self.reward[idx], self.next_obs[idx],
            self.terminated[idx], source,
        )

    def state_dict(self) -> dict[str, Any]:
        n = self.size
        return {
            "capacity": self.capacity,
            "pos": self.pos,
            "size": n,
            "total_added": self.total_added,
            **{f: array_to_tensor(getattr(self, f)[:n]) for f in FIELDS},
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if int(state["capacity"]) != self.capacity:
            raise ValueError(f"replay capacity mismatch: checkpoint {state['capacity']}, config {self.capacity}")
        n = int(state["size"])
        for f in FIELDS:
            getattr(self, f)[:n] = tensor_to_array(state[f])
        self.pos = int(state["pos"])
        self.size = n
        self.total_added = int(state["total_added"])


class ExcellenceCriterion:
    """Decides at episode end whether an episode is "excellent".

    The score is the episode's reward per step ``R_es = return / length``. Modes:

    - ``"best_so_far"`` (the paper): excellent iff ``R_es`` is greater than the best seen so far
      (plus ``margin``); the first episode always qualifies.
    - ``"top_quantile"``: excellent iff ``R_es`` is at least the ``quantile`` of the last
      ``window`` episodes' scores (less strict: keeps filling the pool as learning plateaus).
    """

    MODES = ("best_so_far", "top_quantile")

    def __init__(
        self, mode: str = "best_so_far", margin: float = 0.0, quantile: float = 0.9, window: int = 100
    ) -> None:
        if mode not in self.MODES:
            raise ValueError(f"excellence criterion must be one of {self.MODES}, got {mode!r}")
        if not 0.0 <= quantile <= 1.0:
            raise ValueError(f"quantile must be in [0, 1], got {quantile}")
        self.mode = mode
        self.margin = float(margin)
        self.quantile = float(quantile)
        self.window = int(window)
        self.best_score = -np.inf
        self.recent: list[float] = []

    def __call__(self, score: float) -> bool:
        if self.mode == "best_so_far":
            excellent = score > self.best_score + self.margin
        else:
            excellent = not self.recent or score >= float(np.quantile(self.recent, self.quantile))
        self.best_score = max(self.best_score, score)
        self.recent = (self.recent + [float(score)])[-self.window :]
        return bool(excellent)

    def state_dict(self) -> dict[str, Any]:
        return {"best_score": float(self.best_score), "recent": list(self.recent)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.best_score = float(state["best_score"])
        self.recent = [float(x) for x in state["recent"]]


class HeterogeneousReplay:
    """The common + excellent pools with the screening unit in front (Algorithm 1, lines 10-14).

    ``add`` takes one vector step (one transition per robot); ``end_episode(i)`` closes robot
    ``i``'s episode in the screening unit and routes it. ``sample`` picks the pool.
    """

    def __init__(
        self,
        common_capacity: int,
        excellent_capacity: int,
        obs_dim: int,
        act_dim: int,
        num_envs: int,
        alpha: float,
        criterion: ExcellenceCriterion,
    ) -> None:
        if not 0.0 <= alpha <= 1.0:
            raise ValueError(f"alpha must be in [0, 1], got {alpha}")
        self.common = UniformReplay(common_capacity, obs_dim, act_dim)
        self.excellent = UniformReplay(excellent_capacity, obs_dim, act_dim)
        self.alpha = float(alpha)
        self.criterion = criterion
        self.num_envs = int(num_envs)
        # screening unit: the running episode of each robot, as lists of per-step arrays
        self._episodes: list[dict[str, list[np.ndarray]]] = [self._empty_episode() for _ in range(num_envs)]
        self.excellent_episodes = 0
        self.sampled = {"common": 0, "excellent": 0}

    @staticmethod
    def _empty_episode() -> dict[str, list[np.ndarray]]:
        return {f: [] for f in FIELDS}

    def __len__(self) -> int:
        return len(self.common)

    def add(
        self,
        obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        next_obs: np.ndarray,
        terminated: np.ndarray,
        env_indices: np.ndarray | None = None,
    ) -> None:
        """Add one transition per robot in ``env_indices`` (default: all ``num_envs``).

        Arrays have leading dim ``len(env_indices)``.
        """
        if env_indices is None:
            env_indices = np.arange(self.num_envs)
        self.common.add(obs, action, reward, next_obs, terminated)
        for row, i in enumerate(np.asarray(env_indices).reshape(-1)):
            ep = self._episodes[int(i)]
            for f, x in zip(FIELDS, (obs, action, reward, next_obs, terminated)):
                ep[f].append(np.asarray(x[row], dtype=np.float32).copy())

    def end_episode(self, env_index: int) -> bool:
        """Close robot ``env_index``'s episode; returns True when it went to the excellent pool."""
        ep = self._episodes[env_index]
        self._episodes[env_index] = self._empty_episode()
        length = len(ep["reward"])
        if length == 0:
            return False
        score = float(np.sum(ep["reward"])) / length  # R_es: reward per step
        if not self.criterion(score):
            return False
        self.excellent.add(*(np.stack(ep[f]) for f in FIELDS))
        self.excellent_episodes += 1
        return True

    def sample(self, batch_size: int, rng: np.random.Generator) -> Batch:
        """A mini-batch from the excellent pool with probability alpha (if it holds anything)."""
        use_excellent = rng.random() < self.alpha and len(self.excellent) > 0
        source = "excellent" if use_excellent else "common"
        self.sampled[source] += 1
        pool = self.excellent if use_excellent else self.common
        return pool.sample(batch_size, rng, source)

    def state_dict(self) -> dict[str, Any]:
        episodes = []
        for ep in self._episodes:
            episodes.append({
                "length": len(ep["reward"]),
                **{f: array_to_tensor(np.stack(ep[f])) if ep[f] else torch.zeros(0) for f in FIELDS},
            })
        return {
            "common": self.common.state_dict(),
            "excellent": self.excellent.state_dict(),
            "criterion": self.criterion.state_dict(),
            "episodes": episodes,
            "excellent_episodes": self.excellent_episodes,
            "sampled": dict(self.sampled),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.common.load_state_dict(state["common"])
        self.excellent.load_state_dict(state["excellent"])
        self.criterion.load_state_dict(state["criterion"])
        if len(state["episodes"]) != self.num_envs:
            raise ValueError(f"checkpoint has {len(state['episodes'])} robots, env has {self.num_envs}")
        self._episodes = []
        for ep in state["episodes"]:
            n = int(ep["length"])
            self._episodes.append({f: list(tensor_to_array(ep[f])) if n else [] for f in FIELDS})
        self.excellent_episodes = int(state["excellent_episodes"])
        self.sampled = {k: int(v) for k, v in state["sampled"].items()}

    def discard_open_episodes(self) -> None:
        """Forget the screening unit's unfinished episodes (after an env reset on resume)."""
        self._episodes = [self._empty_episode() for _ in range(self.num_envs)]
