"""The seams between the rooms: where one module's output is another's input, each path a user takes.

Each test here failed on the code before the change it guards (the closing notes quote the failures)."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest
import torch

from hw4lib import TD3Config, TrainConfig, analysis, grouping, protocol, runs, train, training
from hw4lib.runs import RunFolder
from tests.conftest import SMOKE_ENV
from tests.helpers import assert_same_run, drive

SMALL = TD3Config(hidden_sizes=(16, 16), batch_size=16, learning_starts=150)
SHORT = TrainConfig(env_id="Pendulum-v1", total_steps=600, eval_every=300, eval_episodes=1, checkpoint_every=200)


@pytest.mark.slow
def test_a_run_killed_between_its_closing_checkpoint_and_its_metadata_is_closed_by_resume(tmp_path, straight):
    run_dir = tmp_path / "run"
    out = drive(run_dir, "train", "close", 1)
    assert out.returncode == -9, (out.returncode, out.stderr)  # killed with the final checkpoint saved
    assert runs.read_json(run_dir / runs.METADATA)["status"] == "running"
    assert not runs.RunFolder(run_dir).is_complete(1400)  # so a sweep would submit it again
    out = drive(run_dir, "resume")
    assert out.returncode == 0, out.stderr
    assert runs.read_json(run_dir / runs.METADATA)["status"] == "complete"
    assert runs.RunFolder(run_dir).is_complete(1400)
    assert_same_run(straight, run_dir)


@pytest.mark.slow
def test_a_sweep_closes_such_a_run_too(tmp_path):
    run_dir = tmp_path / "run"
    out = drive(run_dir, "train", "close", 1)
    assert out.returncode == -9, (out.returncode, out.stderr)
    from tests.kill_driver import AGENT, TRAIN

    run = training.run_to_budget(AGENT, TRAIN, run_dir)
    assert run.metadata["status"] == "complete" and runs.RunFolder(run_dir).is_complete(TRAIN.total_steps)


def test_the_progress_bar_closes_on_every_exception(tmp_path, monkeypatch):
    bars = []

    class Recorded(training.tqdm):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            bars.append(self)
            self.closed = False

        def close(self):
            self.closed = True
            super().close()

    def broken(*args):
        raise training.NumericalError("non-finite critic loss at step 151")

    monkeypatch.setattr(training, "tqdm", Recorded)
    monkeypatch.setattr(training, "_check_update", broken)
    with pytest.raises(training.NumericalError):
        train(SMALL, SHORT, tmp_path / "run", progress=True)
    assert bars and all(bar.closed for bar in bars)


def test_device_auto_is_resolved_before_it_is_compared(tmp_path, monkeypatch):
    run_dir = tmp_path / "run"
    train(SMALL, replace(SHORT, total_steps=200), run_dir, progress=False)
    config = json.loads((run_dir / runs.CONFIG).read_text())
    config["train"]["device"] = "auto"  # a run started with --device auto, on a machine with a card
    (run_dir / runs.CONFIG).write_text(json.dumps(config))
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    training.check_same_settings(run_dir, SMALL, replace(SHORT, total_steps=200, device="cuda"))  # the same card
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    training.check_same_settings(run_dir, SMALL, replace(SHORT, total_steps=200, device="cpu"))  # no card: the CPU
    with pytest.raises(training.UsageError, match="device='cpu' \\(asked 'cuda'\\)"):
        training.check_same_settings(run_dir, SMALL, replace(SHORT, total_steps=200, device="cuda"))


def test_a_run_folder_records_the_cpu_of_each_stretch(tmp_path):
    run = train(SMALL, replace(SHORT, total_steps=200), tmp_path / "run", progress=False)
    assert run.metadata["machine"]["cpu"] and run.metadata["ran_on"][0]["cpu"] == runs.cpu_model()
    assert RunFolder(tmp_path / "run").state().status == "complete"


def _rows_without_name(table) -> list[str]:
    return [line.split(" | ", 1)[1] for line in str(table).splitlines() if line.startswith("| ") and " | " in line]


@pytest.mark.slow
def test_the_cli_summary_and_the_notebook_give_the_same_numbers_on_the_committed_results(summary_results):
    from hw4lib import analysis, notebook, tables
    from hw4lib.runs import load_runs

    assert summary_results.code == 0
    printed = summary_results.out
    td3 = load_runs(protocol.ROOT / "results" / "td3")
    arms = notebook.arms(td3, protocol.ROOT / "results", at_step=300_000)  # notebook 03's appendix path
    assert [a.name for a in arms] == ["td3-256-256-lr3e-4", "td3-bf16", "td3-online"]
    result = analysis.summary({"TD3": td3, **{a.name: a.arm for a in arms}}, [(a.name, "TD3") for a in arms],
                              step=300_000)
    estimates = _rows_without_name(tables.interval_table(result.estimates))[1:]  # the header row differs
    improvements = _rows_without_name(tables.improvement_table(result.comparisons))[1:]
    assert len(estimates) == 4 and len(improvements) == 3
    cli_rows = {line.split(" | ", 1)[1] for line in printed.splitlines() if line.startswith("| ")}
    assert set(estimates) <= cli_rows and set(improvements) <= cli_rows
    assert "| td3 | 300,000 | 10 | 95% CI | 2012.6 [1306.7, 2770.3]" in printed  # the README's number


# ---- the notebooks' own training path --------------------------------------------------
def test_the_notebooks_train_several_seeds_when_asked(executed_notebooks):
    from tests.test_notebooks_hopper import text

    build, notebooks = executed_notebooks  # DDPG's smoke budget is two seeds (conftest.SMOKE_SEEDS)
    assert "training DDPG: 2 seeds x 600 steps" in text(notebooks["02_ddpg_hopper.ipynb"][0])
    assert all(RunFolder(build / "notebook-runs" / "ddpg" / f"seed{s}").is_complete(600) for s in (0, 1))


def test_the_notebook_trains_the_configuration_its_section_reports(executed_notebooks):
    from tests.test_notebooks_hopper import ROOT, text

    nb = executed_notebooks[1]["03_td3_hopper.ipynb"][0]
    fresh = RunFolder(executed_notebooks[0] / "notebook-runs" / "td3" / "seed0")
    reported = RunFolder(ROOT / "results" / "td3" / "seed0")
    # the handout's exploring actor, as results/td3; the warm-up a fifth of the smoke budget (notebook.own_budget)
    smoke = int(SMOKE_ENV["HW4_TRAIN_STEPS"])
    assert fresh.agent_config() == replace(reported.agent_config(), learning_starts=smoke // 5)

    def loop(folder):  # all but seed, steps and evaluation spacing
        return replace(folder.train_config(), seed=0, total_steps=1, eval_every=1)

    assert loop(fresh) == loop(reported)
    assert (f"training TD3: 1 seed x {smoke:,} steps of Hopper-v5 ({smoke // 5:,} of warm-up), evaluation every "
            f"{smoke // 4:,} steps, with the settings of sweeps/reported.toml") in text(nb)


def test_each_exploring_actor_default_is_the_one_its_registered_rule_chose():
    """The defaults of TD3Config and DDPGConfig against the committed ten pairs of each: a default changed
    without the measurement, or a reported run trained with another actor, shows here and in the report."""
    from hw4lib import notebook
    from hw4lib.runs import load_runs

    results = protocol.ROOT / "results"
    table = notebook.exploring_actor({algo: load_runs(results / algo) for algo in ("td3", "ddpg")}, results)
    cells = [[c.strip() for c in line.strip("|").split("|")] for line in str(table).splitlines()[2:]
             if line.startswith("| ")]
    rows = {row[0]: row for row in cells}
    for algo, row in rows.items():
        assert row[1] == str(analysis.RULE_PAIRS), row  # the rule has all its pairs: a verdict, not "waits"
        chosen = "online" if float(row[3]) >= analysis.RULE_T else "target"
        assert row[4].endswith(f"default '{chosen}'"), row
    assert rows["TD3"][4] == "t ≥ 2.26: switch to 'online'; default 'online'"  # the README's two sentences
    assert rows["DDPG"][4] == "t < 2.26: stay 'target'; default 'target'"
    assert rows["TD3"][5] == rows["DDPG"][5] == "'target'"  # both reported groups explore as the handout


# ---- a peer's run folders read like ours ------------------------------------------------


def _peer_folders():
    return sorted(p for p in (protocol.ROOT / "results" / "peers" / "sb3-td3").glob("seed*")
                  if RunFolder(p).started() and RunFolder(p).metadata().get("status") == "complete")


@pytest.mark.slow
def test_a_peer_folder_reads_through_summary_and_the_analysis_like_any_group(summary_results):
    """Stable-Baselines3's TD3 (benchmarks/peer_sb3_td3.py) wrote these; nothing here needs SB3."""
    assert len(_peer_folders()) == 10, "results/peers/sb3-td3 must hold the ten committed complete peer runs"
    from hw4lib import analysis, tables
    from hw4lib.envs import make_env
    from hw4lib.rollout import evaluate, evaluation_seeds, numerics

    groups, _ = grouping.load_groups(protocol.ROOT / "results")
    peer = groups["sb3-td3"]
    folder = RunFolder(_peer_folders()[0])
    config = folder.section("peer")  # as notebook 03 reads it
    assert config["library"] == "stable-baselines3" and config["version"] and config["differences"]
    assert config["arguments"]["policy_kwargs"] == {"net_arch": [400, 300]} and config["arguments"]["tau"] == 0.005
    (estimate,) = analysis.interval_estimates({"sb3-td3": peer}, step=300_000)  # runs still going: left out
    assert estimate.n == len(_peer_folders())
    assert summary_results.code == 0
    out = summary_results.out
    assert "### sb3-td3 (" in out and "| td3-online over sb3-td3 |" in out
    assert str(tables.interval_table([estimate])).count("| sb3-td3 |") == 1
    # its final.pt is SB3's actor in our layout: our episode runner gives back the recorded last evaluation
    run, cfg = runs.load_run(folder.path), folder.train_config()
    env = make_env(cfg.env_id)
    with numerics(cfg):
        returns = evaluate(runs.load_agent(folder.path), env, evaluation_seeds(cfg.seed, cfg.eval_episodes))
    env.close()
    assert returns.mean() == pytest.approx(run.evaluations["mean_return"][-1], rel=1e-3)
