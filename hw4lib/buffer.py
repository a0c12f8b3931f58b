"""Replay buffer D of capacity N (handout Algorithms 1 and 2).

Stores (s, a, r, s', terminated). On truncation s' is the real final
observation and ``terminated`` is 0, so the target still bootstraps; only a
true terminal state gives y = r (Eqs. 4 and 5).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch


class Batch(NamedTuple):
    obs: torch.Tensor          # (M, obs_dim)
    action: torch.Tensor       # (M, act_dim), unit box
    reward: torch.Tensor       # (M,)
    next_obs: torch.Tensor     # (M, obs_dim)
    terminated: torch.Tensor   # (M,) 1.0 where s' is a terminal state


class ReplayBuffer:
    """Preallocated circular buffer in CPU memory; sampling uses its own generator, and a sampled
    batch goes to ``device`` (one small copy per update, instead of one per env step)."""

    def __init__(self, obs_dim: int, act_dim: int, capacity: int, seed: int = 0, device: str | torch.device = "cpu"):
        self.capacity = capacity
        self.device = torch.device(device)
        self.obs = torch.zeros(capacity, obs_dim)
        self.action = torch.zeros(capacity, act_dim)
        self.reward = torch.zeros(capacity)
        self.next_obs = torch.zeros(capacity, obs_dim)
        self.terminated = torch.zeros(capacity)
        self.pos = 0      # next slot to write
        self.size = 0     # filled slots
        self.generator = torch.Generator().manual_seed(seed)

    def __len__(self) -> int:
        return self.size

    def add(self, obs: np.ndarray, action: np.ndarray, reward: float, next_obs: np.ndarray, terminated: bool) -> None:
        i = self.pos
        self.obs[i] = torch.from_numpy(np.asarray(obs, dtype=np.float32))
        self.action[i] = torch.from_numpy(np.asarray(action, dtype=np.float32))
        self.reward[i] = float(reward)
        self.next_obs[i] = torch.from_numpy(np.asarray(next_obs, dtype=np.float32))
        self.terminated[i] = float(terminated)
        self.pos = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size: int) -> Batch:
        """M transitions drawn uniformly, with replacement, from the filled slots."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        idx = torch.randint(0, self.size, (batch_size,), generator=self.generator)
        batch = Batch(self.obs[idx], self.action[idx], self.reward[idx], self.next_obs[idx], self.terminated[idx])
        return batch if self.device.type == "cpu" else Batch(*(t.to(self.device) for t in batch))

    def state_dict(self) -> dict:
        n = self.size  # only the filled part: a checkpoint early in a run stays small
        return {"obs": self.obs[:n].clone(), "action": self.action[:n].clone(), "reward": self.reward[:n].clone(),
                "next_obs": self.next_obs[:n].clone(), "terminated": self.terminated[:n].clone(),
                "pos": self.pos, "size": self.size, "capacity": self.capacity,
                "generator": self.generator.get_state()}

    def load_state_dict(self, state: dict) -> None:
        if state["capacity"] != self.capacity:
            raise ValueError(f"buffer capacity mismatch: checkpoint {state['capacity']}, config {self.capacity}")
        n = state["size"]
        for name in ("obs", "action", "reward", "next_obs", "terminated"):
            getattr(self, name)[:n] = state[name]
        self.pos, self.size = state["pos"], n
        self.generator.set_state(state["generator"])
