"""One episode of a policy, written once: the training loop's evaluation, the value-bias analysis and
the videos all roll out through ``run_episode``, so how an episode is stepped and its return summed
cannot differ between them. Nothing here trains or draws.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np
import torch

from .config import TrainConfig

Policy = Callable[[np.ndarray], np.ndarray]


@dataclass
class Episode:
    """What ``run_episode`` saw: the return summed step by step (as evaluations.csv holds it) and,
    when asked, s_t and a_t before each step and the frames."""

    episode_return: float
    rewards: np.ndarray                  # r_t, one per step
    terminated: bool                     # False: truncated (time limit) or cut at max_steps
    states: np.ndarray | None = None     # s_t, one per step (keep=True)
    actions: np.ndarray | None = None    # a_t = policy(s_t)
    frames: list[np.ndarray] = field(default_factory=list)  # env.render() before steps 0, k, 2k, ...

    @property
    def length(self) -> int:
        return len(self.rewards)


def run_episode(env, policy: Policy, seed: int | None = None, *, keep: bool = False, frame_every: int = 0,
                max_steps: int | None = None) -> Episode:
    """One episode of ``policy`` from ``env.reset(seed=seed)`` until it terminates or truncates (or
    ``max_steps``). ``frame_every = k > 0`` renders the state before every k-th step (the env must have
    a ``render_mode``), so a video of the frames at 1 / (k dt) frames/s plays in the episode's own time."""
    obs, _ = env.reset(seed=seed)
    total, rewards, states, actions, frames = 0.0, [], [], [], []
    terminated = truncated = False
    while not (terminated or truncated) and (max_steps is None or len(rewards) < max_steps):
        if frame_every and len(rewards) % frame_every == 0:
            frames.append(env.render())
        action = policy(obs)
        if keep:
            states.append(obs)
            actions.append(action)
        obs, reward, terminated, truncated, _ = env.step(action)
        total += float(reward)  # in step order: the sum evaluations.csv records
        rewards.append(float(reward))
    return Episode(total, np.array(rewards), bool(terminated), np.array(states) if keep else None,
                   np.array(actions) if keep else None, frames)


def evaluation_seeds(seed: int, episodes: int) -> list[int]:
    """Fixed start states for every evaluation of a run, apart from the training env's."""
    return [int(x) for x in np.random.SeedSequence([seed, 2024]).generate_state(episodes)]


def evaluate(agent, env, seeds: list[int]) -> np.ndarray:
    """Deterministic returns of μ(s; θ), one episode per seed, no exploration noise."""
    policy = deterministic(agent)
    return np.array([run_episode(env, policy, s).episode_return for s in seeds])


def deterministic(agent) -> Policy:
    """μ(s; θ) of a DDPG or TD3 agent, without exploration noise."""
    return lambda obs: agent.act(obs, explore=False)


def _flushing() -> bool:
    """Whether torch flushes subnormals now (it has no getter): 1e-39 is subnormal in float32."""
    return torch.tensor([1e-39]).mul(1.0).item() == 0.0


@contextlib.contextmanager
def numerics(cfg: TrainConfig) -> Iterator[None]:
    """torch's thread count and subnormal flushing set to the run's, and put back after. Both change float
    results, and long Hopper episodes are chaotic: a replay with other settings would not match evaluations.csv."""
    threads, flush = torch.get_num_threads(), _flushing()
    torch.set_num_threads(cfg.torch_threads)
    torch.set_flush_denormal(cfg.flush_denormals)
    try:
        yield
    finally:
        torch.set_num_threads(threads)
        torch.set_flush_denormal(flush)
