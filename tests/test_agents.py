"""The update rules of handout Algorithms 1 and 2, on hand-made batches."""

import copy
import subprocess
import sys

import numpy as np
import pytest
import torch
from torch import nn

from hw4lib import DDPGConfig, TD3Config, agents, make_agent
from hw4lib.buffer import Batch
from hw4lib.envs import EnvSpec

SPEC = EnvSpec("none", obs_dim=3, act_dim=2, action_low=(-1.0, -2.0), action_high=(1.0, 2.0))


class FixedCritic(nn.Module):
    """A stand-in target critic that returns given Q values, shape (K, B)."""

    def __init__(self, values):
        super().__init__()
        self.values = torch.tensor(values, dtype=torch.float32)
        self.seen_actions = None

    def forward(self, obs, action, critics=slice(None)):
        self.seen_actions = action.clone()
        return self.values[critics]


class ZeroActor(nn.Module):
    def forward(self, obs):
        return torch.zeros(obs.shape[0], 2)


def batch(rows=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    return Batch(obs=torch.randn(rows, 3, generator=g), action=torch.rand(rows, 2, generator=g) * 2 - 1,
                 reward=torch.tensor([1.0, 2.0, 3.0])[:rows], next_obs=torch.randn(rows, 3, generator=g),
                 terminated=torch.tensor([0.0, 1.0, 0.0])[:rows])


def test_ddpg_target_eq4_terminal_rows_get_reward_only():
    agent = make_agent(SPEC, DDPGConfig(gamma=0.9, hidden_sizes=(8,)), seed=0)
    agent.critic_target = FixedCritic([[10.0, 20.0, 30.0]])
    y = agent.td_target(batch())
    torch.testing.assert_close(y, torch.tensor([1.0 + 0.9 * 10.0, 2.0, 3.0 + 0.9 * 30.0]))
    # a'_j = μ(s'_j; θ_tar) exactly: no smoothing noise in DDPG
    torch.testing.assert_close(agent.critic_target.seen_actions, agent.actor_target(batch().next_obs))


def test_td3_target_eq5_takes_min_of_two_target_critics():
    agent = make_agent(SPEC, TD3Config(gamma=0.5, hidden_sizes=(8,)), seed=0)
    agent.critic_target = FixedCritic([[5.0, 6.0, 7.0], [4.0, 8.0, 1.0]])
    y = agent.td_target(batch())
    torch.testing.assert_close(y, torch.tensor([1.0 + 0.5 * 4.0, 2.0, 3.0 + 0.5 * 1.0]))


def test_td3_target_noise_is_clipped_then_projected():
    agent = make_agent(SPEC, TD3Config(target_noise=10.0, noise_clip=0.3, hidden_sizes=(8,)), seed=0)
    agent.actor_target = ZeroActor()
    next_action = agent.target_action(torch.zeros(4000, 3))
    assert next_action.abs().max() <= 0.3 + 1e-7          # ε clipped to [-c, c]
    assert ((next_action.abs() - 0.3).abs() < 1e-6).float().mean() > 0.9  # σ' ≫ c: most noise hits the clip
    # projection onto [-1, 1] after adding noise to μ
    agent.actor_target = lambda obs: torch.full((obs.shape[0], 2), 0.95)
    assert agent.target_action(torch.zeros(4000, 3)).max() == 1.0


def test_td3_noise_off_means_deterministic_target():
    agent = make_agent(SPEC, TD3Config(target_noise=0.0, hidden_sizes=(8,)), seed=0)
    obs = torch.randn(5, 3)
    torch.testing.assert_close(agent.target_action(obs), agent.actor_target(obs))


def params(module):
    return [p.detach().clone() for p in module.parameters()]


def same(a, b):
    return all(torch.equal(x, y) for x, y in zip(a, b))


@pytest.mark.parametrize("config", [DDPGConfig(hidden_sizes=(8, 8), update_path="autograd"),
                                    TD3Config(hidden_sizes=(8, 8), policy_delay=1, update_path="autograd")])
def test_gradient_isolation_in_update(config):
    """Through ``agent.update`` itself: the critic's backward reaches φ only and the actor's θ only, no target
    gets a gradient, and φ's gradient is the critic loss's alone (the actor's backward adds nothing to it).
    The autograd path's hooks; the manual path's isolation: tests/test_handgrad.py."""
    agent = make_agent(SPEC, config, seed=1)
    twin = make_agent(SPEC, config, seed=1)  # the same θ, φ and smoothing noise: the critic loss on its own
    b = batch()
    arrived = []  # which network each gradient reached, in order
    for name, module in (("critic", agent.critic), ("actor", agent.actor)):
        for p in module.parameters():
            p.register_hook(lambda grad, name=name: arrived.append(name))
    actor0 = params(agent.actor)

    info = agent.update(b)
    assert "actor_loss" in info and not same(params(agent.actor), actor0)  # the actor stepped too
    n_critic, n_actor = len(list(agent.critic.parameters())), len(list(agent.actor.parameters()))
    assert arrived == ["critic"] * n_critic + ["actor"] * n_actor
    assert all(p.grad is None for p in [*agent.actor_target.parameters(), *agent.critic_target.parameters()])
    loss, _ = twin.critic_loss(b)
    loss.backward()
    for p, alone in zip(agent.critic.parameters(), twin.critic.parameters()):
        assert torch.equal(p.grad, alone.grad)


@pytest.mark.parametrize("config", [DDPGConfig(hidden_sizes=(8, 8), tau=0.1), TD3Config(hidden_sizes=(8, 8), tau=0.1)])
def test_targets_move_only_by_soft_update(config):
    agent = make_agent(SPEC, config, seed=2)
    for step in range(1, 7):
        actor_tar, critic_tar = params(agent.actor_target), params(agent.critic_target)
        due = (step % getattr(config, "policy_delay", 1)) == 0
        agent.update(batch(seed=step))
        if due:  # θ_tar ← τθ + (1-τ)θ_tar with the freshly updated θ (and the same for φ)
            for old, new, online in zip(actor_tar, agent.actor_target.parameters(), agent.actor.parameters()):
                torch.testing.assert_close(new, 0.1 * online + 0.9 * old)
            for old, new, online in zip(critic_tar, agent.critic_target.parameters(), agent.critic.parameters()):
                torch.testing.assert_close(new, 0.1 * online + 0.9 * old)
        else:
            assert same(params(agent.actor_target), actor_tar) and same(params(agent.critic_target), critic_tar)
    assert all(not p.requires_grad for p in agent.actor_target.parameters())
    assert all(not p.requires_grad for p in agent.critic_target.parameters())


def test_td3_updates_actor_and_targets_every_nth_critic_update():
    agent = make_agent(SPEC, TD3Config(hidden_sizes=(8,), policy_delay=3), seed=0)
    changed = []
    for step in range(1, 10):
        before = params(agent.actor), params(agent.actor_target), params(agent.critic)
        info = agent.update(batch(seed=step))
        after = params(agent.actor), params(agent.actor_target), params(agent.critic)
        assert not same(after[2], before[2])  # the critic learns every step
        changed.append((not same(after[0], before[0]), not same(after[1], before[1]), "actor_loss" in info))
    assert changed == [(s % 3 == 0,) * 3 for s in range(1, 10)]


def test_actor_loss_uses_first_critic_only():
    agent = make_agent(SPEC, TD3Config(hidden_sizes=(8,)), seed=0)
    b = batch()
    before, _ = agent.actor_loss(b)
    with torch.no_grad():  # changing φ2 must not change the actor's objective (Eq. 6 uses φ1)
        for w in list(agent.critic.weights) + list(agent.critic.biases):
            w[1].add_(1.0)
    after, _ = agent.actor_loss(b)
    assert torch.equal(before, after)
    expected = -agent.critic(b.obs, agent.actor(b.obs))[0].mean()
    torch.testing.assert_close(after, expected)


def test_twin_critics_are_independent_networks():
    agent = make_agent(SPEC, TD3Config(hidden_sizes=(8,)), seed=0)
    q = agent.critic(batch().obs, batch().action)
    assert q.shape == (2, 3) and not torch.equal(q[0], q[1])


def test_behavior_actor_switch_selects_which_actor_explores():
    obs = np.array([0.1, -0.2, 0.3])
    for choice, expected in (("target", "actor_target"), ("online", "actor")):
        agent = make_agent(SPEC, DDPGConfig(hidden_sizes=(8,), exploration_noise=0.0, behavior_actor=choice))
        with torch.no_grad():  # make the two actors differ
            for p in agent.actor.parameters():
                p.add_(0.5)
            want = getattr(agent, expected)(torch.as_tensor(obs, dtype=torch.float32)).numpy()
            online = agent.actor(torch.as_tensor(obs, dtype=torch.float32)).numpy()
        np.testing.assert_allclose(agent.act_unit(obs, explore=True), want, rtol=1e-6)
        # evaluation is always the online actor, deterministic
        np.testing.assert_allclose(agent.act_unit(obs, explore=False), online, rtol=1e-6)


def test_act_scales_per_dimension_and_clips():
    agent = make_agent(SPEC, DDPGConfig(hidden_sizes=(8,), exploration_noise=100.0))
    actions = np.stack([agent.act(np.zeros(3), explore=True) for _ in range(200)])
    assert actions.min(0).tolist() == [-1.0, -2.0] and actions.max(0).tolist() == [1.0, 2.0]
    q = agent.q_values(np.zeros(3), np.array([0.5, -1.0]))
    assert q.shape == (1,)


def test_state_dict_round_trip_gives_identical_updates():
    a = make_agent(SPEC, TD3Config(hidden_sizes=(8,)), seed=0)
    for s in range(3):
        a.update(batch(seed=s))
    b = make_agent(SPEC, TD3Config(hidden_sizes=(8,)), seed=5)
    b.load_state_dict(copy.deepcopy(a.state_dict()))
    for s in range(3, 8):
        assert a.update(batch(seed=s)) == b.update(batch(seed=s))
    assert same(params(a.actor), params(b.actor)) and same(params(a.critic_target), params(b.critic_target))


@pytest.mark.parametrize("update_path", ["manual", "autograd"])
def test_hw4libs_adam_updates_bit_for_bit_as_torchs(update_path):
    """agents.Adam (torch's, its torch.compile wrappers taken off) against torch.optim.Adam, through zero_grad,
    step and a state_dict round trip."""
    config = TD3Config(hidden_sizes=(8,), update_path=update_path)
    ours, theirs = make_agent(SPEC, config, seed=0), make_agent(SPEC, config, seed=0)
    for name in ("actor_opt", "critic_opt"):
        opt = getattr(theirs, name)
        setattr(theirs, name, torch.optim.Adam(opt.param_groups[0]["params"], lr=opt.defaults["lr"], fused=True))
    assert type(ours.actor_opt) is agents.Adam and type(theirs.actor_opt) is torch.optim.Adam
    for s in range(4):
        assert ours.update(batch(seed=s)) == theirs.update(batch(seed=s))
    again = make_agent(SPEC, config, seed=5)
    again.load_state_dict(copy.deepcopy(ours.state_dict()))
    assert str(ours.state_dict()["critic_opt"]) == str(theirs.state_dict()["critic_opt"])
    for s in range(4, 8):
        assert again.update(batch(seed=s)) == theirs.update(batch(seed=s))
    for net in ("actor", "critic", "actor_target", "critic_target"):
        assert same(params(getattr(again, net)), params(getattr(theirs, net))), net


@pytest.mark.slow
def test_a_training_process_never_imports_torch_dynamo(tmp_path):
    """torch's optimizer wrappers import torch._dynamo (about 1 s) on first use; a train and its resume (its
    checkpoints saved and loaded) start without it."""
    code = ("import sys; from hw4lib import TrainConfig, TD3Config, train, resume\n"
            f"train(TD3Config(hidden_sizes=(8,), batch_size=8, learning_starts=20, update_path='autograd'),"
            f" TrainConfig(env_id='Pendulum-v1', total_steps=60, eval_every=30, eval_episodes=1,"
            f" checkpoint_every=30), {str(tmp_path / 'run')!r}, progress=False)\n"
            f"resume({str(tmp_path / 'run')!r}, total_steps=90, progress=False)\n"
            "print(sorted(m for m in sys.modules if m.startswith('torch._dynamo')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "[]"
