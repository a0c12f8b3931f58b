"""Tiny envs for tests, reachable as ``gym.make("tests.fake_envs:Hw4Constant-v0")``."""

import gymnasium as gym
import numpy as np


class ConstantEnv(gym.Env):
    """Never terminates; reward 1 every step; the observation never changes.

    Under a time limit of T steps the truncated return is Σ_{t<T} γ^t, but the
    true value of the state is 1 / (1 - γ): only a learner that bootstraps
    through truncation finds it.
    """

    observation_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    action_space = gym.spaces.Box(-2.0, 2.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.array([0.5, -0.5], dtype=np.float32), {}

    def step(self, action):
        return np.array([0.5, -0.5], dtype=np.float32), 1.0, False, False, {}


class DiscreteEnv(ConstantEnv):
    action_space = gym.spaces.Discrete(2)


class UnboundedEnv(ConstantEnv):
    action_space = gym.spaces.Box(-np.inf, np.inf, (1,), np.float32)


gym.register("Hw4Constant-v0", entry_point=ConstantEnv, max_episode_steps=5)
gym.register("Hw4Discrete-v0", entry_point=DiscreteEnv, max_episode_steps=5)
gym.register("Hw4Unbounded-v0", entry_point=UnboundedEnv, max_episode_steps=5)
