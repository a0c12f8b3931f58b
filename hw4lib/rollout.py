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
from .envs import make_env
from .protocol import VALUE_BIAS_EPISODES, VALUE_BIAS_MARGIN
from .runs import load_agent, trained_so_far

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


# ---- measurements that run a trained policy again ------------------------------------
def value_estimates(agent, env, seed: int, gamma: float,
                    margin: int = VALUE_BIAS_MARGIN) -> tuple[np.ndarray, np.ndarray]:
    """Along one deterministic episode from ``env.reset(seed=seed)``: each critic's estimate
    Q(s_t, μ(s_t; θ); φ_l), shape (K, n), and the discounted return actually obtained from s_t, shape (n,).

    The gap is the critics' estimation bias (the TD3 paper's Fig. 1). After a truncation the last
    ``margin`` states are dropped, since the critic rightly counts rewards past the time limit; an episode
    truncated within ``margin`` steps leaves none (n = 0).
    """
    episode = run_episode(env, deterministic(agent), seed, keep=True)
    returns, future = np.zeros(episode.length), 0.0
    for t in reversed(range(episode.length)):  # G_t = r_t + γ G_{t+1}, G_T = 0 at a terminal state
        future = episode.rewards[t] + gamma * future
        returns[t] = future
    keep = episode.length if episode.terminated else max(episode.length - margin, 0)
    if keep == 0:
        return np.zeros((agent.num_critics, 0)), returns[:0]
    return agent.q_values(episode.states[:keep], episode.actions[:keep]).reshape(-1, keep), returns[:keep]


@dataclass(frozen=True)
class ValueBias:
    """One seed's critics against the returns its policy really obtains, over the states of a few episodes."""

    seed: int
    step: int                # env steps the run trained
    states: int              # states measured (0: every episode truncated within the margin)
    estimate: np.ndarray     # mean Q(s, μ(s)) per critic, shape (K,)
    actual: float            # mean discounted return that followed those states

    @property
    def bias(self) -> np.ndarray:
        return self.estimate - self.actual


def value_bias(runs, episodes: int = VALUE_BIAS_EPISODES, margin: int = VALUE_BIAS_MARGIN) -> list[ValueBias]:
    """Per run: the trained critics' mean estimate Q(s, μ(s)) against the mean discounted return from s,
    over the states of ``episodes`` deterministic episodes from the run's first evaluation start states,
    under the run's numerics (so they are its evaluation's episodes). Positive bias: overestimation."""
    found = []
    for run in runs:
        cfg, agent = run.train_config, load_agent(run.run_dir)
        env = make_env(cfg.env_id)
        try:
            with numerics(cfg):
                pairs = [value_estimates(agent, env, s, run.agent_config.gamma, margin)
                         for s in evaluation_seeds(cfg.seed, cfg.eval_episodes)[:episodes]]
        finally:
            env.close()
        q = np.concatenate([q for q, _ in pairs], axis=1)
        actual = np.concatenate([g for _, g in pairs])
        empty = actual.size == 0
        found.append(ValueBias(cfg.seed, trained_so_far(run).steps, int(actual.size),
                               np.full(q.shape[0], np.nan) if empty else q.mean(axis=1),
                               float("nan") if empty else float(actual.mean())))
    return found
