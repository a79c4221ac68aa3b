"""Replay memory: preallocated ring buffer of transitions, sampled uniformly into a `Batch`.

`terminated` (a crash: no future reward) and `truncated` (a time limit: the episode was cut,
the future still exists) are stored separately, so the update bootstraps through a time limit
and never through a crash.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import torch


class Batch(NamedTuple):
    """A minibatch of transitions as torch tensors (first dimension = batch)."""

    obs: torch.Tensor  # (B, obs_size) float32
    actions: torch.Tensor  # (B,) int64
    rewards: torch.Tensor  # (B,) float32
    next_obs: torch.Tensor  # (B, obs_size) float32
    terminated: torch.Tensor  # (B,) float32, 1.0 where the episode ended by a crash
    truncated: torch.Tensor  # (B,) float32, 1.0 where it was cut by a time limit
    expert: torch.Tensor | None = None  # (B,) float32, 1.0 for a demonstration (None: none)


def batch_from_arrays(
    obs: np.ndarray,
    actions: np.ndarray,
    rewards: np.ndarray,
    next_obs: np.ndarray,
    terminated: np.ndarray,
    truncated: np.ndarray,
) -> Batch:
    """A `Batch` from numpy arrays (used for online updates without replay)."""
    return Batch(
        obs=torch.as_tensor(np.asarray(obs, dtype=np.float32)),
        actions=torch.as_tensor(np.asarray(actions, dtype=np.int64)),
        rewards=torch.as_tensor(np.asarray(rewards, dtype=np.float32)),
        next_obs=torch.as_tensor(np.asarray(next_obs, dtype=np.float32)),
        terminated=torch.as_tensor(np.asarray(terminated, dtype=np.float32)),
        truncated=torch.as_tensor(np.asarray(truncated, dtype=np.float32)),
    )


class ReplayBuffer:
    """Fixed-capacity FIFO of transitions in preallocated numpy arrays (the paper: 3000)."""

    def __init__(self, capacity: int, obs_size: int, seed: int | None = None) -> None:
        if capacity < 1:
            raise ValueError(f"replay capacity must be >= 1, got {capacity}")
        self.capacity = int(capacity)
        self.obs_size = int(obs_size)
        self.obs = np.zeros((capacity, obs_size), dtype=np.float32)
        self.next_obs = np.zeros((capacity, obs_size), dtype=np.float32)
        self.actions = np.zeros(capacity, dtype=np.int64)
        self.rewards = np.zeros(capacity, dtype=np.float32)
        self.terminated = np.zeros(capacity, dtype=np.float32)
        self.truncated = np.zeros(capacity, dtype=np.float32)
        self.pos = 0  # next slot to write
        self.size = 0  # number of valid transitions
        self.rng = np.random.default_rng(seed)

    def __len__(self) -> int:
        return self.size

    def add(
        self,
        obs: np.ndarray,
        actions: np.ndarray | int,
        rewards: np.ndarray | float,
        next_obs: np.ndarray,
        terminated: np.ndarray | bool,
        truncated: np.ndarray | bool,
    ) -> None:
        """Append one transition, or a batch of N (arrays with a leading N dimension)."""
        obs = np.asarray(obs, dtype=np.float32).reshape(-1, self.obs_size)
        next_obs = np.asarray(next_obs, dtype=np.float32).reshape(-1, self.obs_size)
        n = obs.shape[0]
        if n > self.capacity:
            raise ValueError(f"cannot add {n} transitions to a buffer of {self.capacity}")
        idx = (self.pos + np.arange(n)) % self.capacity
        self.obs[idx] = obs
        self.next_obs[idx] = next_obs
        self.actions[idx] = np.asarray(actions).reshape(-1)
        self.rewards[idx] = np.asarray(rewards).reshape(-1)
        self.terminated[idx] = np.asarray(terminated).reshape(-1)
        self.truncated[idx] = np.asarray(truncated).reshape(-1)
        self.pos = int((self.pos + n) % self.capacity)
        self.size = min(self.size + n, self.capacity)

    def sample(self, batch_size: int) -> Batch:
        """`batch_size` transitions drawn uniformly with replacement from the valid ones."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        idx = self.rng.integers(0, self.size, size=batch_size)
        return Batch(
            obs=torch.from_numpy(self.obs[idx]),
            actions=torch.from_numpy(self.actions[idx]),
            rewards=torch.from_numpy(self.rewards[idx]),
            next_obs=torch.from_numpy(self.next_obs[idx]),
            terminated=torch.from_numpy(self.terminated[idx]),
            truncated=torch.from_numpy(self.truncated[idx]),
        )

    # -- checkpointing: plain tensors and numbers only (torch.load(weights_only=True)) --------

    def state_dict(self) -> dict[str, Any]:
        """Contents, write position and sampling RNG state, for exact resume."""
        n = self.size
        return {
            "capacity": self.capacity,
            "obs_size": self.obs_size,
            "pos": self.pos,
            "size": n,
            "obs": torch.from_numpy(self.obs[:n].copy()),
            "next_obs": torch.from_numpy(self.next_obs[:n].copy()),
            "actions": torch.from_numpy(self.actions[:n].copy()),
            "rewards": torch.from_numpy(self.rewards[:n].copy()),
            "terminated": torch.from_numpy(self.terminated[:n].copy()),
            "truncated": torch.from_numpy(self.truncated[:n].copy()),
            "rng": self.rng.bit_generator.state,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what `state_dict` saved; capacity and observation size must match."""
        if int(state["capacity"]) != self.capacity or int(state["obs_size"]) != self.obs_size:
            raise ValueError(
                f"replay buffer mismatch: saved capacity {state['capacity']} / obs "
                f"{state['obs_size']}, expected {self.capacity} / {self.obs_size}"
            )
        n = int(state["size"])
        for name in ("obs", "next_obs", "actions", "rewards", "terminated", "truncated"):
            getattr(self, name)[:n] = state[name].numpy()
        self.size = n
        self.pos = int(state["pos"])
        self.rng.bit_generator.state = state["rng"]
