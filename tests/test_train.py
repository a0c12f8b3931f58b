"""The training loop end to end: files, truncation, determinism, resume, learning."""

import csv
import json
from dataclasses import replace

import numpy as np
import pytest
import torch

from hw4lib import DDPGConfig, TD3Config, TrainConfig, load_agent, resume, train
import hw4lib.training as train_module
from hw4lib.runs import EPISODE_COLUMNS, EVALUATION_COLUMNS
from tests.helpers import assert_same_run, deterministic_rows, final_weights

TINY = dict(hidden_sizes=(32, 32), batch_size=32)


@pytest.mark.slow
def test_truncation_bootstraps_to_infinite_horizon_value(tmp_path):
    # never terminates, reward 1, truncated after 5 steps: Q(s0) must reach 1/(1-γ) = 10,
    # not the truncated sum 4.1 (nor 3.6, what treating truncation as terminal converges to)
    cfg = DDPGConfig(gamma=0.9, tau=0.05, hidden_sizes=(32, 32), batch_size=64, learning_starts=100,
                     actor_lr=1e-3, critic_lr=3e-3)
    train(cfg, TrainConfig(env_id="tests.fake_envs:Hw4Constant-v0", total_steps=3000, eval_every=3000,
                           eval_episodes=1), tmp_path / "run", progress=False)
    agent = load_agent(tmp_path / "run")
    q0 = agent.q_values(np.array([0.5, -0.5]), agent.act(np.array([0.5, -0.5])))[0]
    assert abs(q0 - 10.0) < 1.0, q0


def test_short_hopper_run_writes_every_file(tmp_path):
    run_dir = tmp_path / "hopper"
    run = train(TD3Config(learning_starts=200, **TINY),
                TrainConfig(env_id="Hopper-v5", total_steps=600, eval_every=300, eval_episodes=2,
                            checkpoint_every=200), run_dir, progress=False)
    for name in ("config.json", "metadata.json", "episodes.csv", "evaluations.csv", "checkpoint.pt", "final.pt"):
        assert (run_dir / name).is_file(), name
    with open(run_dir / "episodes.csv") as f:
        assert tuple(next(csv.reader(f))) == EPISODE_COLUMNS
    with open(run_dir / "evaluations.csv") as f:
        assert tuple(next(csv.reader(f))) == EVALUATION_COLUMNS
    config = json.loads((run_dir / "config.json").read_text())
    assert config["algo"] == "td3" and config["train"]["total_steps"] == 600 and config["env"]["obs_dim"] == 11
    meta = json.loads((run_dir / "metadata.json").read_text())
    assert meta["status"] == "complete" and meta["step"] == 600 and meta["seed"] == 0
    assert {"torch", "gymnasium", "mujoco", "numpy", "python"} <= set(meta["versions"])
    assert run.evaluations["step"].tolist() == [300, 600]
    assert all(len(r) == 2 for r in run.evaluations["returns"])
    ep = run.episodes
    assert ep["episode"].tolist() == list(range(1, len(ep["episode"]) + 1))
    assert np.all(np.diff(ep["step"]) == ep["length"][1:])  # each episode's length is the step gap
    assert ep["step"][0] == ep["length"][0]


def small_run(tmp_path, name, seed=0, total=900, algo=TD3Config, path="auto", matmul="auto", **kw):
    return train(algo(learning_starts=150, update_path=path, matmul=matmul, **TINY),
                 TrainConfig(env_id="Pendulum-v1", total_steps=total, seed=seed, eval_every=300, eval_episodes=2,
                             checkpoint_every=250), tmp_path / name, progress=False, **kw)


@pytest.mark.slow
def test_same_seed_same_run_different_seed_different_run(tmp_path):
    small_run(tmp_path, "a")
    small_run(tmp_path, "b")
    small_run(tmp_path, "c", seed=1)
    for name in ("episodes.csv", "evaluations.csv"):
        assert deterministic_rows(tmp_path / "a" / name) == deterministic_rows(tmp_path / "b" / name)
        assert deterministic_rows(tmp_path / "a" / name) != deterministic_rows(tmp_path / "c" / name)
    wa, wb = final_weights(tmp_path / "a"), final_weights(tmp_path / "b")
    assert all(torch.equal(wa["actor"][k], wb["actor"][k]) for k in wa["actor"])


# the manual path on each products' route, whichever one 'auto' takes on this CPU
@pytest.mark.slow
@pytest.mark.parametrize("path, matmul", [("manual", "blas"), ("manual", "onednn"), ("autograd", "auto")])
@pytest.mark.parametrize("algo", [DDPGConfig, TD3Config])
def test_resume_after_stop_equals_straight_run(tmp_path, monkeypatch, algo, path, matmul):
    small_run(tmp_path, "straight", algo=algo, path=path, matmul=matmul)

    real_evaluate, calls = train_module.evaluate, []

    def stop_at_second_evaluation(*args, **kwargs):  # a Ctrl-C after the first checkpoints
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real_evaluate(*args, **kwargs)

    monkeypatch.setattr(train_module, "evaluate", stop_at_second_evaluation)
    with pytest.raises(KeyboardInterrupt):
        small_run(tmp_path, "stopped", algo=algo, path=path, matmul=matmul)
    monkeypatch.setattr(train_module, "evaluate", real_evaluate)
    assert json.loads((tmp_path / "stopped" / "metadata.json").read_text())["status"] == "running"
    resume(tmp_path / "stopped", progress=False)

    assert_same_run(tmp_path / "straight", tmp_path / "stopped")


@pytest.mark.slow
def test_td3_learns_pendulum(tmp_path):
    # random play scores about -1200; a learned swing-up about -150 to -250. Seed 0 swung up by 7k steps with
    # the target actor exploring and by 9k with the online one (TD3's default); 12k leaves a margin for other CPUs
    run = train(TD3Config(hidden_sizes=(64, 64), learning_starts=1000, batch_size=128),
                TrainConfig(env_id="Pendulum-v1", total_steps=12_000, eval_every=1000, eval_episodes=5),
                tmp_path / "pendulum", progress=False)
    assert run.evaluations["mean_return"][0] < -900
    # the last three evaluations, as the ablations score runs: one evaluation alone can catch a dip (seed 0 on
    # oneDNN's products, 2026-12-23: -190, -189, then -527 at 12k)
    assert run.evaluations["mean_return"][-3:].mean() > -400, run.evaluations["mean_return"]


@pytest.fixture(scope="module")
def long_run(tmp_path_factory):
    return small_run(tmp_path_factory.mktemp("long"), "long", total=1500).run_dir


# Pendulum's episodes are 200 steps: 900 ends mid-episode (extended from the checkpoint before it), 600 at an
# episode end (extended from its closing checkpoint, whose env RNG is the one before the next episode's reset)
@pytest.mark.slow
@pytest.mark.parametrize("short, killed_at_once", [(900, False), (900, True), (600, False)])
def test_extending_a_finished_run_equals_a_longer_run(tmp_path, monkeypatch, long_run, short, killed_at_once):
    small_run(tmp_path, "short", total=short)
    assert (tmp_path / "short" / "final.pt").exists()
    if killed_at_once:  # stopped after the budget was rewritten, before any new checkpoint
        with monkeypatch.context() as patch:
            patch.setattr(train_module, "_loop", lambda *args: (_ for _ in ()).throw(KeyboardInterrupt))
            with pytest.raises(KeyboardInterrupt):
                resume(tmp_path / "short", total_steps=1500, progress=False)
        resume(tmp_path / "short", progress=False)  # the newest checkpoint is still the mid-episode one
    else:
        resume(tmp_path / "short", total_steps=1500, progress=False)

    assert_same_run(long_run, tmp_path / "short")
    assert json.loads((tmp_path / "short" / "config.json").read_text())["train"]["total_steps"] == 1500
    with pytest.raises(ValueError, match="extended, not shortened"):
        resume(tmp_path / "short", total_steps=short, progress=False)


def test_sweep_resume_refuses_other_settings(tmp_path):
    from hw4lib.training import check_same_settings

    run = small_run(tmp_path, "run", total=300)
    check_same_settings(run.run_dir, run.agent_config, replace(run.train_config, total_steps=600))  # budget may grow
    with pytest.raises(ValueError, match="batch_size=32 \\(asked 64\\)"):
        check_same_settings(run.run_dir, replace(run.agent_config, batch_size=64), run.train_config)


def test_runs_from_before_the_manual_update_continue_on_autograd_whatever_is_asked(tmp_path):
    from hw4lib.runs import RunFolder
    from hw4lib.training import check_same_settings

    run = small_run(tmp_path, "old", total=300, path="autograd")
    config_path = run.run_dir / "config.json"
    config = json.loads(config_path.read_text())
    assert config["agent"].pop("update_path") == "autograd"  # recorded as taken
    config_path.write_text(json.dumps(config))
    assert RunFolder(run.run_dir).agent_config().update_path == "autograd"  # no field: the path of its time
    # a sweep asking for the default path (manual) continues it on its own path: not a different setting
    check_same_settings(run.run_dir, replace(run.agent_config, update_path="manual"), run.train_config)
    resume(run.run_dir, total_steps=600, progress=False)
    assert load_agent(run.run_dir).config.update_path == "autograd"


def test_runs_from_before_flushing_read_as_unflushed_and_can_switch_it_on(tmp_path):
    from hw4lib.runs import RunFolder

    run = small_run(tmp_path, "old", total=600)  # ends at an episode end: extended from step 600 itself
    config_path = run.run_dir / "config.json"
    config = json.loads(config_path.read_text())
    assert config["train"].pop("flush_denormals") is True  # new runs flush by default
    config_path.write_text(json.dumps(config))
    assert RunFolder(run.run_dir).train_config().flush_denormals is False

    resume(run.run_dir, total_steps=900, flush_denormals=True, progress=False)
    assert RunFolder(run.run_dir).train_config().flush_denormals is True
    extended = json.loads((run.run_dir / "metadata.json").read_text())["extended"]
    assert [(e["total_steps"], e["flush_denormals"], e["from_step"]) for e in extended] == [(900, True, 600)]


def test_value_estimates_pair_each_state_with_its_discounted_return():
    from hw4lib.agents import make_agent
    from hw4lib.envs import env_spec, make_env
    from hw4lib.rollout import value_estimates

    env = make_env("tests.fake_envs:Hw4Constant-v0")  # reward 1 per step, truncated after 5 steps
    agent = make_agent(env_spec(env, "tests.fake_envs:Hw4Constant-v0"), DDPGConfig(**TINY), seed=0)
    gamma = 0.9
    q, returns = value_estimates(agent, env, seed=0, gamma=gamma, margin=2)  # truncated: last 2 states dropped
    np.testing.assert_allclose(returns, [(1 - gamma ** (5 - t)) / (1 - gamma) for t in range(3)], rtol=1e-12)
    obs = np.array([[0.5, -0.5]] * 3, dtype=np.float32)
    np.testing.assert_allclose(q, agent.q_values(obs, agent.act(obs[0], explore=False)[None].repeat(3, 0)), rtol=1e-6)
    assert q.shape == (1, 3)
    q, returns = value_estimates(agent, env, seed=0, gamma=gamma, margin=5)  # every state within the margin
    assert q.shape == (1, 0) and returns.shape == (0,)
