"""Environment construction, seeding and the one action-scaling boundary.

The actor works in the unit box [-1, 1]^d; ``ActionScaler`` maps to the env's
bounds per dimension, once, on the way out (handout: Π_A clips each coordinate,
which in unit space is a clip to [-1, 1]).
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from .errors import UsageError


@dataclass(frozen=True)
class EnvSpec:
    """What an agent needs to know about an env, stored with every run."""

    env_id: str
    obs_dim: int
    act_dim: int
    action_low: tuple[float, ...]
    action_high: tuple[float, ...]


def is_mujoco(env_id: str) -> bool:
    """Whether ``env_id`` is registered as a MuJoCo env (the kind ``hw4lib.render`` films), without making it."""
    try:
        entry = gym.spec(env_id).entry_point
    except gym.error.Error:  # a `module:Env-v0` id is registered only when it is made
        return False
    return "mujoco" in (entry if isinstance(entry, str) else getattr(entry, "__module__", ""))


def make_env(env_id: str, **kwargs) -> gym.Env:
    """``gymnasium.make(env_id, **kwargs)`` with checks that the env suits DDPG/TD3.

    Raises ``UsageError`` with a one-line message for an unknown id, a discrete
    or unbounded action space, or a non-vector observation.
    """
    try:
        env = gym.make(env_id, **kwargs)
    except (gym.error.Error, ModuleNotFoundError, ImportError, AttributeError, ValueError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise UsageError(f"cannot make env {env_id!r}: {reason}") from None
    space = env.action_space
    if not isinstance(space, gym.spaces.Box):
        env.close()
        raise UsageError(f"env {env_id!r} has a {type(space).__name__} action space; "
                         "DDPG and TD3 need a continuous Box")
    if not (np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))):
        env.close()
        raise UsageError(f"env {env_id!r} has an unbounded action space; DDPG and TD3 need finite bounds")
    if not isinstance(env.observation_space, gym.spaces.Box) or len(env.observation_space.shape) != 1:
        env.close()
        raise UsageError(f"env {env_id!r} needs a flat Box observation space, got {env.observation_space}")
    return env


def env_spec(env: gym.Env, env_id: str) -> EnvSpec:
    space = env.action_space
    return EnvSpec(env_id=env_id, obs_dim=int(env.observation_space.shape[0]), act_dim=int(space.shape[0]),
                   action_low=tuple(float(x) for x in space.low), action_high=tuple(float(x) for x in space.high))


class ActionScaler:
    """Unit box [-1, 1]^d <-> the env's action box, per dimension."""

    def __init__(self, low: np.ndarray | tuple[float, ...], high: np.ndarray | tuple[float, ...]):
        self.low = np.asarray(low, dtype=np.float64)
        self.high = np.asarray(high, dtype=np.float64)

    def to_env(self, unit_action: np.ndarray) -> np.ndarray:
        unit_action = np.clip(unit_action, -1.0, 1.0)  # Π_A
        return (self.low + 0.5 * (unit_action + 1.0) * (self.high - self.low)).astype(np.float32)

    def to_unit(self, env_action: np.ndarray) -> np.ndarray:
        unit = 2.0 * (np.asarray(env_action, dtype=np.float64) - self.low) / (self.high - self.low) - 1.0
        return unit.astype(np.float32)
