"""hw4lib.rollout: the one episode runner, and numerics that are put back."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from hw4lib import TrainConfig
from hw4lib.envs import make_env
from hw4lib.rollout import _flushing, evaluate, numerics, run_episode


class Recorder:
    """A deterministic agent that counts its calls: act(obs, explore=False) only."""

    def __init__(self) -> None:
        self.calls = []

    def act(self, obs, explore=True):
        self.calls.append(explore)
        return np.array([0.25 * len(self.calls)], dtype=np.float32)


def test_an_episode_runs_to_its_truncation_and_keeps_what_it_is_asked_for():
    env = make_env("tests.fake_envs:Hw4Constant-v0")  # reward 1 per step, truncated after 5
    episode = run_episode(env, lambda obs: np.zeros(1, dtype=np.float32), seed=0, keep=True)
    assert (episode.episode_return, episode.length, episode.terminated) == (5.0, 5, False)
    assert episode.states.shape == (5, 2) and episode.actions.shape == (5, 1) and episode.frames == []
    assert run_episode(env, lambda obs: np.zeros(1), seed=0, max_steps=3).length == 3
    assert run_episode(env, lambda obs: np.zeros(1), seed=0).states is None  # kept only when asked


def test_evaluate_is_one_deterministic_episode_per_seed():
    env, agent = make_env("tests.fake_envs:Hw4Constant-v0"), Recorder()
    assert evaluate(agent, env, [1, 2, 3]).tolist() == [5.0, 5.0, 5.0]
    assert agent.calls == [False] * 15


@pytest.mark.parametrize("flush_before", [False, True])
def test_numerics_sets_the_runs_and_puts_the_callers_back(flush_before):
    threads = torch.get_num_threads()
    torch.set_flush_denormal(flush_before)
    try:
        with numerics(TrainConfig(torch_threads=1, flush_denormals=not flush_before)):
            assert torch.get_num_threads() == 1 and _flushing() is (not flush_before)
        assert torch.get_num_threads() == threads and _flushing() is flush_before
        with pytest.raises(RuntimeError), numerics(TrainConfig(torch_threads=1, flush_denormals=True)):
            raise RuntimeError("put back on an exception too")
        assert torch.get_num_threads() == threads and _flushing() is flush_before
    finally:
        torch.set_flush_denormal(False)
