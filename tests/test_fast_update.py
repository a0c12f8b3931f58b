"""Both update paths (autograd: stacked critics, baddbmm, in-place ReLU, fused Adam; manual: the
hand-derived backward of handgrad.py over flat parameters) compute handout Eqs. 4-6 exactly as a plain
transcription with one ``nn.Linear`` MLP per critic and the textbook Adam does, to float32 tolerance.

The reference below is written to be obviously correct, not fast: separate
networks, the equations line by line, ``torch.optim.Adam`` with its defaults.
It gets the agent's weights, the same batch and the same smoothing noise (drawn
from a copy of the agent's generator), then both take one full update.
"""

import dataclasses

import pytest
import torch
from torch import nn

from hw4lib import DDPGConfig, TD3Config, make_agent
from hw4lib.buffer import Batch
from hw4lib.envs import EnvSpec

SPEC = EnvSpec("none", obs_dim=11, act_dim=3, action_low=(-1.0,) * 3, action_high=(1.0,) * 3)
HIDDEN = (32, 24)
TOL = dict(rtol=1e-5, atol=1e-6)


def plain_mlp(sizes, output_activation=None):
    layers = []
    for i, (fan_in, fan_out) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(fan_in, fan_out))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    if output_activation is not None:
        layers.append(output_activation)
    return nn.Sequential(*layers)


def linears(net):
    return [m for m in net if isinstance(m, nn.Linear)]


def critic_mlps_from(critic):
    """K separate MLPs holding the stacked critic's weights: layer i of critic k is W_i[k]ᵀ, b_i[k]."""
    sizes = [critic.weights[0].shape[1]] + [w.shape[2] for w in critic.weights]
    mlps = []
    for k in range(critic.num_critics):
        net = plain_mlp(sizes)
        with torch.no_grad():
            for lin, w, b in zip(linears(net), critic.weights, critic.biases):
                lin.weight.copy_(w[k].T)
                lin.bias.copy_(b[k, 0])
        mlps.append(net)
    return mlps


def actor_mlp_from(actor):
    net = plain_mlp([SPEC.obs_dim, *HIDDEN, SPEC.act_dim], nn.Tanh())
    net.load_state_dict({k.removeprefix("net."): v for k, v in actor.state_dict().items()})
    return net


def q(net, obs, action):
    return net(torch.cat([obs, action], dim=-1)).squeeze(-1)  # (M,)


class Reference:
    """Algorithm 1 / 2 transcribed: Eq. 4 (or 5) target, critic MSE, Eq. 6 actor step, soft updates."""

    def __init__(self, agent, twin):
        self.cfg, self.twin = agent.config, twin
        self.actor, self.actor_target = actor_mlp_from(agent.actor), actor_mlp_from(agent.actor_target)
        self.critics, self.critic_targets = critic_mlps_from(agent.critic), critic_mlps_from(agent.critic_target)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=self.cfg.actor_lr)
        self.critic_opt = torch.optim.Adam([p for c in self.critics for p in c.parameters()], lr=self.cfg.critic_lr)

    def update(self, batch, noise, actor_step):
        cfg = self.cfg
        with torch.no_grad():
            next_action = self.actor_target(batch.next_obs)
            if self.twin:  # target policy smoothing
                eps = (noise * cfg.target_noise).clamp(-cfg.noise_clip, cfg.noise_clip)
                next_action = (next_action + eps).clamp(-1.0, 1.0)
            target_qs = [q(c, batch.next_obs, next_action) for c in self.critic_targets]
            target_q = torch.minimum(*target_qs) if self.twin else target_qs[0]  # Eq. 5 / Eq. 4
            y = batch.reward + cfg.gamma * (1.0 - batch.terminated) * target_q
        critic_loss = sum(((q(c, batch.obs, batch.action) - y) ** 2).mean() for c in self.critics)
        self.critic_opt.zero_grad()
        critic_loss.backward()
        self.critic_opt.step()
        out = {"critic_loss": critic_loss.detach()}
        if actor_step:
            actor_loss = -q(self.critics[0], batch.obs, self.actor(batch.obs)).mean()  # Eq. 6, φ1 only
            self.actor_opt.zero_grad()
            for c in self.critics:
                c.requires_grad_(False)
            actor_loss.backward()
            for c in self.critics:
                c.requires_grad_(True)
            self.actor_opt.step()
            with torch.no_grad():
                pairs = [(self.actor_target, self.actor)] + list(zip(self.critic_targets, self.critics))
                for target, online in pairs:
                    for pt, po in zip(target.parameters(), online.parameters()):
                        pt.copy_(cfg.tau * po + (1.0 - cfg.tau) * pt)
            out["actor_loss"] = actor_loss.detach()
        return out


def make_batch(seed, rows=64):
    g = torch.Generator().manual_seed(seed)
    return Batch(obs=torch.randn(rows, SPEC.obs_dim, generator=g),
                 action=torch.rand(rows, SPEC.act_dim, generator=g) * 2 - 1,
                 reward=torch.randn(rows, generator=g),
                 next_obs=torch.randn(rows, SPEC.obs_dim, generator=g),
                 terminated=(torch.rand(rows, generator=g) < 0.2).float())


def perturbed_agent(config):
    """An agent whose targets differ from its online nets, so the soft update is visible."""
    agent = make_agent(SPEC, config, seed=3)
    g = torch.Generator().manual_seed(7)
    with torch.no_grad():
        for p in list(agent.actor_target.parameters()) + list(agent.critic_target.parameters()):
            p.add_(0.05 * torch.randn(p.shape, generator=g))
    return agent


def assert_same_state(agent, ref):
    for name, net, mlp in (("actor", agent.actor, ref.actor), ("actor_target", agent.actor_target, ref.actor_target)):
        for (key, p), p_ref in zip(net.state_dict().items(), mlp.state_dict().values()):
            torch.testing.assert_close(p, p_ref, **TOL, msg=f"{name} {key}")
    for name, critic, mlps in (("critic", agent.critic, ref.critics),
                               ("critic_target", agent.critic_target, ref.critic_targets)):
        for k, mlp in enumerate(mlps):
            for i, lin in enumerate(linears(mlp)):
                torch.testing.assert_close(critic.weights[i][k], lin.weight.T, **TOL, msg=f"{name}[{k}] W{i}")
                torch.testing.assert_close(critic.biases[i][k, 0], lin.bias, **TOL, msg=f"{name}[{k}] b{i}")


def assert_same_grads(agent, ref, actor_step):
    for k, mlp in enumerate(ref.critics):
        for i, lin in enumerate(linears(mlp)):
            torch.testing.assert_close(agent.critic.weights[i].grad[k], lin.weight.grad.T, **TOL)
            torch.testing.assert_close(agent.critic.biases[i].grad[k, 0], lin.bias.grad, **TOL)
    if actor_step:
        for p, p_ref in zip(agent.actor.parameters(), ref.actor.parameters()):
            torch.testing.assert_close(p.grad, p_ref.grad, **TOL)


@pytest.mark.parametrize("path", ["manual", "autograd"])
@pytest.mark.parametrize("config", [
    DDPGConfig(hidden_sizes=HIDDEN, actor_lr=3e-4, critic_lr=1e-3, tau=0.1, gamma=0.9),
    TD3Config(hidden_sizes=HIDDEN, actor_lr=3e-4, critic_lr=1e-3, tau=0.1, gamma=0.9, policy_delay=2),
], ids=["ddpg", "td3"])
def test_fast_update_matches_plain_transcription(config, path):
    agent = perturbed_agent(dataclasses.replace(config, update_path=path))
    twin = agent.num_critics == 2
    ref = Reference(agent, twin)
    assert_same_state(agent, ref)
    steps = []
    for step in range(1, 5):  # TD3 with n = 2: critic-only, actor step, critic-only, actor step
        batch = make_batch(step)
        noise = torch.randn(batch.action.shape, generator=torch.Generator().set_state(agent.generator.get_state()))
        actor_step = agent.updates % getattr(config, "policy_delay", 1) == getattr(config, "policy_delay", 1) - 1
        info = agent.update(batch)
        ref_info = ref.update(batch, noise, actor_step)
        assert ("actor_loss" in info) == actor_step
        assert set(info) >= set(ref_info) and all(isinstance(v, float) for v in info.values())
        for key, value in ref_info.items():
            assert info[key] == pytest.approx(float(value), rel=1e-5, abs=1e-6), key
        assert_same_grads(agent, ref, actor_step)
        assert_same_state(agent, ref)
        steps.append(actor_step)
    assert steps == ([False, True] * 2 if twin else [True] * 4)


def test_critic_slice_gives_the_same_first_critic():
    agent = make_agent(SPEC, TD3Config(hidden_sizes=HIDDEN), seed=0)
    b = make_batch(0)
    torch.testing.assert_close(agent.critic(b.obs, b.action, critics=slice(0, 1))[0], agent.critic(b.obs, b.action)[0])



def flat_grads(params):
    return torch.cat([p.grad.reshape(-1) for p in params])


@pytest.mark.parametrize("config", [
    DDPGConfig(hidden_sizes=HIDDEN, tau=0.1, gamma=0.9),
    TD3Config(hidden_sizes=HIDDEN, tau=0.1, gamma=0.9, policy_delay=1),  # n = 1: the actor steps too
], ids=["ddpg", "td3"])
def test_bfloat16_update_is_the_float32_update_to_bfloat16_precision(config):
    fp32, bf16 = perturbed_agent(config), perturbed_agent(dataclasses.replace(config, update_dtype="bfloat16",
                                                                               update_path="auto"))
    batch = make_batch(0)
    info32, info16 = fp32.update(batch), bf16.update(batch)  # same weights, batch and smoothing noise
    for key in ("critic_loss", "actor_loss", "q"):
        assert info16[key] == pytest.approx(info32[key], rel=3e-2, abs=1e-3), key
    assert info16["critic_loss"] != info32["critic_loss"]  # bfloat16 products really ran
    for net in ("critic", "actor"):
        g32, g16 = (flat_grads(getattr(agent, net).parameters()) for agent in (fp32, bf16))
        assert torch.nn.functional.cosine_similarity(g32, g16, dim=0) > 0.99, net
    for module in (bf16.actor, bf16.critic, bf16.actor_target, bf16.critic_target):
        assert all(p.dtype == torch.float32 for p in module.parameters())  # only the products were bf16


def test_bfloat16_actor_still_learns_where_tanh_saturates():
    # pre-activation 5 on every output: tanh(5) = 0.99991 in float32 but exactly 1 in bfloat16, whose
    # gradient 1 - μ² is 0; the actor's tanh must stay float32 or such an actor never moves again
    agent = make_agent(SPEC, TD3Config(hidden_sizes=HIDDEN, update_dtype="bfloat16", policy_delay=1), seed=0)
    last = linears(agent.actor.net)[-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.fill_(5.0)
    agent.update(make_batch(0))
    assert last.bias.grad is not None and last.bias.grad.abs().min() > 0


def test_critic_output_layer_is_float32_under_autocast():
    agent = make_agent(SPEC, TD3Config(hidden_sizes=HIDDEN, update_path="autograd"), seed=0)  # bfloat16's path
    b = make_batch(0)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        q, mu = agent.critic(b.obs, b.action), agent.actor(b.obs)
    assert q.dtype == torch.float32 and mu.dtype == torch.float32
