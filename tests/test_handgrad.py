"""The hand-derived update (``update_path='manual'``, handgrad.py) against the autograd one it replaces by
default: the same gradients, the same parameters after 1,000 updates, the same checkpoints' layout."""

import dataclasses
import json

import pytest
import torch
import torch.nn.functional as F

from hw4lib import DDPGConfig, TD3Config, agents, cli, machine, make_agent
from hw4lib.buffer import Batch
from hw4lib.envs import EnvSpec
from hw4lib.machine import resolve_route
from hw4lib.networks import Actor, Critic

SPEC = EnvSpec("none", obs_dim=11, act_dim=3, action_low=(-1.0,) * 3, action_high=(1.0,) * 3)
CONFIGS = [DDPGConfig(hidden_sizes=(32, 24), batch_size=64, actor_lr=3e-4, critic_lr=3e-4),
           TD3Config(hidden_sizes=(32, 24), batch_size=64, actor_lr=3e-4, critic_lr=3e-4)]
# after 1,000 updates the two paths' parameters differ by float32 rounding grown through training, and by
# more once a ReLU whose input lies within rounding of 0 is on in one path and off in the other: measured
# 2026-12-21 (AMD EPYC), TD3 at most 3e-7 of a tensor's largest entry; DDPG 3e-7 until update 763, where one
# such unit flipped (2e-5), then 5e-4 at 1,000. A wrong gradient term is off by orders of magnitude more.
DRIFT = 2e-3


def batches(n, rows=64, seed=0):
    g = torch.Generator().manual_seed(seed)
    for _ in range(n):
        yield Batch(obs=torch.randn(rows, SPEC.obs_dim, generator=g),
                    action=torch.rand(rows, SPEC.act_dim, generator=g) * 2 - 1,
                    reward=torch.randn(rows, generator=g), next_obs=torch.randn(rows, SPEC.obs_dim, generator=g),
                    terminated=(torch.rand(rows, generator=g) < 0.1).float())


def pair(config, matmul="blas"):
    return (make_agent(SPEC, dataclasses.replace(config, update_path="autograd"), seed=5),
            make_agent(SPEC, dataclasses.replace(config, update_path="manual", matmul=matmul), seed=5))


NETS = ("actor", "critic", "actor_target", "critic_target")


@pytest.fixture
def one_thread():
    """Small products on one thread: two threads on a busy machine wait on each other at every kernel."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.mark.slow
@pytest.mark.parametrize("config", CONFIGS, ids=["ddpg", "td3"])
def test_the_two_paths_start_alike_and_agree_after_1000_updates(config, one_thread):
    reference, manual = pair(config)
    start = {net: {k: v.clone() for k, v in getattr(manual, net).state_dict().items()} for net in NETS}
    for net in NETS:
        ours = getattr(manual, net).state_dict().values()
        for (key, a), b in zip(getattr(reference, net).state_dict().items(), ours):
            assert torch.equal(a, b), (net, key)  # the same θ and φ drawn
    for i, batch in enumerate(batches(1000)):
        info_ref, info = reference.update(batch), manual.update(batch)
        assert info.keys() == info_ref.keys()
        if i < 3:  # before rounding has grown: the losses agree to float32 precision
            for key in info:
                assert info[key] == pytest.approx(info_ref[key], rel=1e-5, abs=1e-6), key
    assert reference.updates == manual.updates == 1000
    for net in NETS:
        ours = getattr(manual, net).state_dict().values()
        for (key, a), b in zip(getattr(reference, net).state_dict().items(), ours):
            assert (a - b).abs().max() <= DRIFT * a.abs().max(), (net, key)
            assert not torch.equal(b, start[net][key]), (net, key)  # and both really trained


@pytest.mark.parametrize("config", CONFIGS, ids=["ddpg", "td3"])
def test_onednns_products_give_the_reference_gradients_all_along_1000_updates(config, one_thread):
    """oneDNN sums in another order than MKL: Adam turns a gradient within rounding of 0 into a step of ±lr
    either way, so two runs drift apart by up to lr per update (0.06 after 240 updates, measured), and the
    1,000-update test above cannot hold them together. Held instead at every 50th state of the reference's own
    run (the manual path on torch's BLAS, held to autograd above): from that state, the same batch, its
    gradients equal the reference's to 1e-4 of each tensor's largest entry."""
    (_, reference), (_, onednn) = pair(config, "blas"), pair(config, "onednn")
    assert onednn.critic.onednn and onednn.actor_target.onednn and not reference.critic.onednn
    for i, batch in enumerate(batches(1000)):
        if i % 50 == 0:
            onednn.load_state_dict(reference.state_dict())
            onednn.critic_grads(batch)
            reference.critic_grads(batch)
            onednn.actor_grads(batch)
            reference.actor_grads(batch)
            for net in ("critic", "actor"):
                for a, b in zip(getattr(reference, net).parameters(), getattr(onednn, net).parameters()):
                    assert (a.grad - b.grad).abs().max() <= 1e-4 * a.grad.abs().max() + 1e-8, (i, net)
        reference.update(batch)


@pytest.mark.parametrize("matmul", ["blas", "onednn"])
@pytest.mark.parametrize("config", CONFIGS, ids=["ddpg", "td3"])
def test_one_step_gradients_equal_autograd_and_the_actor_step_leaves_the_critics_alone(config, matmul):
    reference, manual = pair(config, matmul)
    batch = next(batches(1))
    reference.critic_grads(batch)
    manual.critic_grads(batch)
    for a, b in zip(reference.critic.parameters(), manual.critic.parameters()):
        torch.testing.assert_close(b.grad, a.grad, rtol=1e-5, atol=1e-7)
    critic_grads = [p.grad.clone() for p in manual.critic.parameters()]
    reference.actor_grads(batch)
    manual.actor_grads(batch)
    for a, b in zip(reference.actor.parameters(), manual.actor.parameters()):
        torch.testing.assert_close(b.grad, a.grad, rtol=1e-5, atol=1e-7)
    assert all(torch.equal(p.grad, g) for p, g in zip(manual.critic.parameters(), critic_grads))
    assert all(p.grad is None for net in (manual.actor_target, manual.critic_target) for p in net.parameters())


def test_each_network_is_one_flat_tensor_to_adam_and_to_the_soft_update():
    agent = make_agent(SPEC, CONFIGS[1], seed=0)
    assert agent.config.update_path == "manual"  # the default for float32
    for opt, net in ((agent.actor_opt, agent.actor), (agent.critic_opt, agent.critic)):
        (flat,) = opt.param_groups[0]["params"]
        assert flat.numel() == sum(p.numel() for p in net.parameters())
        assert all(p.untyped_storage().data_ptr() == flat.untyped_storage().data_ptr() for p in net.parameters())
    for target, online in agent._soft_pairs:
        assert len(target) == len(online) == 1


def test_a_manual_agents_weights_load_into_the_reference_networks():
    """final.pt and checkpoints keep the reference layout: evaluate, render and older code read them."""
    agent = make_agent(SPEC, CONFIGS[1], seed=0)
    for batch in batches(3):
        agent.update(batch)
    actor, critic = Actor(11, 3, (32, 24)), Critic(11, 3, (32, 24), 2)
    actor.load_state_dict(agent.actor.state_dict())
    critic.load_state_dict(agent.critic.state_dict())
    batch = next(batches(1, seed=9))
    with torch.no_grad():
        torch.testing.assert_close(actor(batch.obs), agent.actor(batch.obs))
        torch.testing.assert_close(critic(batch.obs, batch.action), agent.critic(batch.obs, batch.action))
    clone = make_agent(SPEC, CONFIGS[1], seed=1)
    clone.load_state_dict(agent.state_dict())  # a checkpoint round trip restores the flat tensors' contents
    for a, b in zip(agent.critic_opt.param_groups[0]["params"], clone.critic_opt.param_groups[0]["params"]):
        assert torch.equal(a, b)


def test_the_path_is_asked_in_the_config_resolved_by_the_machine_and_refused_with_bfloat16():
    from hw4lib.config import UsageError, differences, from_dict, to_dict

    assert TD3Config().update_path == "auto" == to_dict(TD3Config())["update_path"]  # what was asked
    assert resolve_route(TD3Config()).update_path == "manual"
    assert resolve_route(TD3Config(update_dtype="bfloat16")).update_path == "autograd"
    assert from_dict(TD3Config, json.loads(json.dumps(to_dict(TD3Config())))) == TD3Config()
    assert TD3Config(update_path="autograd") == TD3Config()  # how, not what: not a setting of the run
    assert differences(TD3Config(update_path="autograd"), TD3Config(update_dtype="bfloat16")) == {
        "update_dtype": ("float32", "bfloat16")}
    with pytest.raises(UsageError, match="computes in float32"):
        TD3Config(update_path="manual", update_dtype="bfloat16")
    with pytest.raises(UsageError, match="update_path must be one of"):
        TD3Config(update_path="fast")


def test_the_products_route_is_resolved_by_the_machine_and_the_manual_paths_only(monkeypatch):
    from hw4lib.config import UsageError, from_dict, to_dict

    for pays, route in ((True, "onednn"), (False, "blas")):
        monkeypatch.setattr(machine, "onednn_pays", lambda: pays)
        assert TD3Config().matmul == "auto"  # the same config on every machine
        assert resolve_route(TD3Config()).matmul == route == make_agent(SPEC, TD3Config()).config.matmul
        assert resolve_route(TD3Config(), "cuda").matmul == "blas"  # oneDNN's kernels are CPU ones
        assert resolve_route(TD3Config(update_path="autograd")).matmul == "blas"
        assert resolve_route(TD3Config(update_dtype="bfloat16")).matmul == "blas"
        # narrow layers stay on BLAS (oneDNN's cost per product outweighs its kernels there); a named route holds
        assert resolve_route(TD3Config(hidden_sizes=(400, 127))).matmul == "blas"
        assert resolve_route(TD3Config(hidden_sizes=(128, 128))).matmul == route
        assert resolve_route(TD3Config(hidden_sizes=(16, 16), matmul="onednn")).matmul == "onednn"
    assert TD3Config(matmul="onednn") == TD3Config(matmul="blas")  # how, not what
    assert from_dict(TD3Config, to_dict(TD3Config(matmul="onednn"))).matmul == "onednn"
    assert resolve_route(TD3Config(update_path="autograd", matmul="onednn")).matmul == "blas"  # nn.Linear's
    with pytest.raises(UsageError, match="matmul must be one of"):
        TD3Config(matmul="mkl")
    monkeypatch.setattr(torch.backends.mkldnn, "is_available", lambda: False)
    with pytest.raises(UsageError, match="built without oneDNN"):
        make_agent(SPEC, TD3Config(matmul="onednn"))
    assert not make_agent(SPEC, TD3Config(matmul="blas")).critic.onednn


def huber_critic_loss(self, batch):
    """An edit a student might make: the critic's MSE replaced by a Huber loss (agents.py's critic_loss)."""
    y = self.td_target(batch)
    q = self.critic(batch.obs, batch.action)
    loss = F.huber_loss(q, y.expand_as(q), reduction="none").mean(dim=1).sum()
    return loss, {"critic_loss": loss.detach(), "q": q.detach().mean()}


def test_an_edited_critic_loss_stops_a_default_run_in_one_line_and_runs_on_the_autograd_path(tmp_path, monkeypatch,
                                                                                                   capsys):
    """What one reads is what runs: the edit either changes what a run computes, or the run refuses to start."""
    small = ["--env", "Pendulum-v1", "--total-steps", "300", "--learning-starts", "100", "--eval-every", "300",
             "--eval-episodes", "1", "--hidden-sizes", "16", "16", "--batch-size", "16", "--no-progress"]
    assert cli.main(["train", *small, "--run-dir", str(tmp_path / "as-written")]) == 0
    monkeypatch.setattr(agents.DDPG, "critic_loss", huber_critic_loss)
    capsys.readouterr()
    assert cli.main(["train", *small, "--run-dir", str(tmp_path / "edited")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "TD3.critic_loss" in err[0] and "--update-path autograd" in err[0], err
    assert not (tmp_path / "edited").exists() or not any((tmp_path / "edited").iterdir())  # nothing written
    assert cli.main(["train", *small, "--update-path", "autograd", "--run-dir", str(tmp_path / "huber")]) == 0
    monkeypatch.undo()
    assert cli.main(["train", *small, "--update-path", "autograd", "--run-dir", str(tmp_path / "mse")]) == 0
    huber, mse = ((tmp_path / name / "evaluations.csv").read_text() for name in ("huber", "mse"))
    assert huber != mse  # on one route, the edit alone changed what the run computed


def test_the_check_changes_nothing_of_the_agent():
    """Built with the check and without it, an agent's parameters, gradients buffers and generators agree."""
    checked = make_agent(SPEC, CONFIGS[1], seed=3)
    original = agents.check_hand_derived
    try:
        agents.check_hand_derived = lambda agent: None
        unchecked = make_agent(SPEC, CONFIGS[1], seed=3)
    finally:
        agents.check_hand_derived = original
    assert checked.rng.bit_generator.state == unchecked.rng.bit_generator.state
    assert torch.equal(checked.generator.get_state(), unchecked.generator.get_state())
    for net in ("actor", "critic"):
        for a, b in zip(getattr(checked, net).parameters(), getattr(unchecked, net).parameters()):
            assert torch.equal(a, b) and torch.equal(a.grad, b.grad)
    for batch in batches(4):
        assert checked.update(batch) == unchecked.update(batch)
