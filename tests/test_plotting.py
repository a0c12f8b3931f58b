"""hw4lib.plotting on real run folders: tiny TD3 runs on Pendulum-v1, made once per module."""

from __future__ import annotations

import csv
import json
import dataclasses
import shutil
from dataclasses import replace
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # a test process, not a notebook: no display

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from hw4lib import TD3Config, TrainConfig, load_run, train  # noqa: E402
from hw4lib import analysis, grouping, plotting, protocol, sentences, tables  # noqa: E402
from hw4lib import runs as run_folders  # noqa: E402
from hw4lib.errors import UsageError  # noqa: E402
from hw4lib.grids import load_sweep  # noqa: E402
from tests.helpers import assert_latex_compiles  # noqa: E402

SEEDS = (3, 10)  # "seed10" sorts before "seed3" by name: load_runs must sort by seed


@pytest.fixture(scope="module")
def run_root(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("runs") / "td3"
    agent = TD3Config(hidden_sizes=(16, 16), learning_starts=100, batch_size=32, buffer_size=1000,
                      behavior_actor="target")  # as the reference runs in results/td3
    for seed in SEEDS:
        cfg = TrainConfig(env_id="Pendulum-v1", total_steps=400, seed=seed, eval_every=100, eval_episodes=2)
        train(agent, cfg, root / f"seed{seed}", progress=False)
    return root


@pytest.fixture(scope="module")
def runs(run_root):
    return run_folders.load_runs(run_root)


@pytest.fixture(autouse=True)
def _no_show(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("figure functions must not call plt.show()")

    monkeypatch.setattr(plt, "show", refuse)
    yield
    plt.close("all")


def read_rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def with_evaluations(run, **columns):
    """A copy of ``run`` with some evaluation columns replaced."""
    return dataclasses.replace(run, evaluations={**run.evaluations, **columns})


def test_load_runs_sorted_by_seed_and_empty_for_missing_root(run_root, runs, tmp_path) -> None:
    assert [r.train_config.seed for r in runs] == list(SEEDS)
    assert [r.run_dir.name for r in runs] == [f"seed{s}" for s in SEEDS]
    assert run_folders.load_runs(tmp_path / "nothing") == []
    assert [r.run_dir for r in run_folders.load_runs(run_root / "seed3")] == [run_root / "seed3"]


def test_bootstrap_band_contains_mean_and_shrinks_with_more_seeds(runs) -> None:
    two = analysis.evaluation_summary(runs, seed=1)
    six = analysis.evaluation_summary(list(runs) * 3, seed=1)
    for summary in (two, six):
        assert np.all(summary["low"] <= summary["mean"]) and np.all(summary["mean"] <= summary["high"])
    np.testing.assert_allclose(two["mean"], six["mean"])
    differ = np.abs(runs[0].evaluations["mean_return"] - runs[1].evaluations["mean_return"]) > 1e-6
    assert differ.any()
    width2, width6 = two["high"] - two["low"], six["high"] - six["low"]
    assert np.all(width6[differ] < width2[differ])

    identical = analysis.evaluation_summary([runs[0]] * 4)
    np.testing.assert_allclose(identical["low"], identical["high"])
    np.testing.assert_allclose(identical["mean"], runs[0].evaluations["mean_return"])

    mean, low, high = analysis.bootstrap_band(np.array([[1.0], [2.0], [3.0], [10.0]]), seed=0)
    assert low[0] < mean[0] == 4.0 < high[0]


def test_evaluation_band_is_drawn_and_a_shorter_run_uses_the_seeds_it_has(runs) -> None:
    ax = plotting.plot_evaluations(runs, label="TD3")
    summary = analysis.evaluation_summary(runs)  # same default seed: same band
    (mean_line,) = [line for line in ax.lines if line.get_gid() == "evaluation-mean"]
    np.testing.assert_allclose(mean_line.get_xdata(), [100, 200, 300, 400])
    np.testing.assert_allclose(mean_line.get_ydata(), np.mean([r.evaluations["mean_return"] for r in runs], axis=0))
    vertices = np.vstack([p.vertices for p in ax.collections[0].get_paths()])
    for step, low, high in zip(summary["step"], summary["low"], summary["high"]):
        ys = vertices[np.isclose(vertices[:, 0], step), 1]
        assert np.isclose(ys, low).any() and np.isclose(ys, high).any()

    short = with_evaluations(runs[1], **{k: v[:2] for k, v in runs[1].evaluations.items()})
    partial = analysis.evaluation_summary([runs[0], short])
    np.testing.assert_array_equal(partial["seeds"], [2, 2, 1, 1])
    np.testing.assert_allclose(partial["mean"][2:], runs[0].evaluations["mean_return"][2:])
    np.testing.assert_allclose(partial["low"][2:], partial["high"][2:])  # one seed: no spread to show


def test_two_algorithms_on_one_axis_and_reference_points(runs) -> None:
    # the TD3 paper's points stand beside Hopper runs evaluated as the paper did (every 5,000 steps, 10 episodes)
    ax = plotting.plot_evaluations(runs, label="TD3")
    assert not [line for line in ax.lines if line.get_gid() == "td3-paper-reference"]  # Pendulum: none
    runs = [as_hopper(run) for run in runs]
    ax = plotting.plot_evaluations(runs[:1], label="DDPG")
    plotting.plot_evaluations(runs[1:], ax=ax, label="TD3")
    means = [line for line in ax.lines if line.get_gid() == "evaluation-mean"]
    assert len(means) == 2 and means[0].get_color() != means[1].get_color()
    labels = ax.get_legend_handles_labels()[1]
    assert any(label.startswith("DDPG") for label in labels) and any(label.startswith("TD3") for label in labels)
    # 400 steps: every reference point lies beyond the x range, and the legend says so
    assert any("beyond this x range" in label for label in labels)

    # the same data on a 1000x longer step axis reaches 400k steps: the 100k, 200k, 300k points show
    longer = [with_evaluations(r, step=r.evaluations["step"] * 1000) for r in runs]
    ax = plotting.plot_evaluations(longer, label="TD3")
    plotting.plot_evaluations(longer, ax=ax, label="again")  # redrawn once, not twice
    refs = [line for line in ax.lines if line.get_gid() == "td3-paper-reference"]
    assert len(refs) == 1
    np.testing.assert_allclose(refs[0].get_xdata(), [100_000, 200_000, 300_000])
    np.testing.assert_allclose(refs[0].get_ydata(), [659, 2441, 2410])
    assert any("TD3 paper" in label and "Fujimoto" in label for label in ax.get_legend_handles_labels()[1])

    fig = plotting.compare_algorithms({"DDPG": runs[:1], "TD3": runs[1:]})
    assert isinstance(fig, matplotlib.figure.Figure) and len(fig.axes) == 2


def as_hopper(run):
    """``run`` as if it were of Hopper-v5 under the TD3 paper's evaluation protocol (its curves unchanged)."""
    return replace(run, train_config=replace(run.train_config, env_id="Hopper-v5", eval_every=5_000, eval_episodes=10))


def test_training_plot_has_a_thin_line_per_seed_and_the_mean(runs, run_root) -> None:
    ax = plotting.plot_training_returns(runs, smooth=1)
    assert ax.get_xlabel() == "episode"
    assert ax.get_ylabel() == "episodic return (training, with exploration noise)"
    (mean_line,) = [line for line in ax.lines if line.get_gid() == "mean"]
    seed_lines = {line.get_gid(): line for line in ax.lines if line.get_gid() != "mean"}
    assert sorted(seed_lines) == sorted(f"seed-{s}" for s in SEEDS)
    for seed in SEEDS:
        rows = read_rows(run_root / f"seed{seed}" / "episodes.csv")
        line = seed_lines[f"seed-{seed}"]
        np.testing.assert_allclose(line.get_xdata(), [float(r["episode"]) for r in rows])
        np.testing.assert_allclose(line.get_ydata(), [float(r["return"]) for r in rows])
        assert line.get_linewidth() < mean_line.get_linewidth()
    returns = [np.array([float(r["return"]) for r in read_rows(run_root / f"seed{s}" / "episodes.csv")]) for s in SEEDS]
    np.testing.assert_allclose(mean_line.get_ydata(), np.mean(returns, axis=0))
    assert any("mean" in label for label in ax.get_legend_handles_labels()[1])
    assert "reach" in ax.get_legend().get_title().get_text()

    # seeds that finish different numbers of episodes: each index averages the seeds that reach it
    shorter = dataclasses.replace(runs[1], episodes={k: v[:1] for k, v in runs[1].episodes.items()})
    ax = plotting.plot_training_returns([runs[0], shorter], smooth=1)
    (mean_line,) = [line for line in ax.lines if line.get_gid() == "mean"]
    np.testing.assert_allclose(mean_line.get_xdata(), np.arange(1, len(returns[0]) + 1))
    np.testing.assert_allclose(mean_line.get_ydata(), [(returns[0][0] + returns[1][0]) / 2, *returns[0][1:]])

    smoothed = analysis.moving_average(np.array([1.0, 3.0, 5.0, 7.0]), 2)
    np.testing.assert_allclose(smoothed, [1.0, 2.0, 4.0, 6.0])


def test_results_table_numbers_are_the_csv_values(runs, run_root) -> None:
    reached = analysis.results_table(runs, threshold=-1e6)  # below every return
    missed = analysis.results_table(runs, threshold=1.0)    # Pendulum's returns are <= 0
    assert len(reached.seeds) == len(missed.seeds) == len(SEEDS)
    for k, seed in enumerate(SEEDS):
        folder = run_root / f"seed{seed}"
        evaluations = read_rows(folder / "evaluations.csv")
        episodes = read_rows(folder / "episodes.csv")
        metadata = load_run(folder).metadata
        row = reached.seeds[k]
        assert row["seed"] == seed
        assert row["final_step"] == int(evaluations[-1]["step"]) == 400
        assert row["final_return"] == pytest.approx(float(evaluations[-1]["mean_return"]))
        assert row["final_return"] == pytest.approx(np.mean([float(x) for x in evaluations[-1]["returns"].split(";")]),
                                                    abs=1e-3)
        assert row["training_return"] == pytest.approx(np.mean([float(r["return"]) for r in episodes[-10:]]))
        assert row["reached"] and row["steps_to_threshold"] == int(evaluations[0]["step"])
        assert row["time_to_threshold"] == pytest.approx(float(evaluations[0]["wall_time"]))
        assert row["total_steps"] == metadata["step"] == 400
        assert row["wall_time"] == pytest.approx(max(metadata["wall_time"], float(evaluations[-1]["wall_time"]),
                                                     float(episodes[-1]["wall_time"])))
        assert row["status"] == "complete"
        assert not missed.seeds[k]["reached"] and missed.seeds[k]["steps_to_threshold"] is None
        assert missed.seeds[k]["time_to_threshold"] is None
    finals = [r["final_return"] for r in reached.seeds]
    summary = reached.summary
    assert summary["seed"] == "mean ± std" and summary["reached"] == "2/2"
    assert summary["final_return"] == pytest.approx((np.mean(finals), np.std(finals, ddof=1)))
    assert missed.summary["reached"] == "0/2" and missed.summary["steps_to_threshold"] is None

    markdown = str(tables.display_table(missed))
    lines = markdown.splitlines()
    assert lines[0].startswith("| seed |") and "≥ 1:" in lines[0] and set(lines[1]) <= set("|-")
    assert lines[2 + len(SEEDS) + 2] == ""  # header, seeds, mean and std rows, then the caption
    assert lines[2].startswith("| 3 |") and lines[3].startswith("| 10 |")
    assert "not reached" in lines[2] and "not reached (0/2)" in lines[4] and lines[5].startswith("| ± std |")
    assert f"| {missed.seeds[0]['final_return']:.1f} |" in lines[2]  # one last-evaluation step: in the caption
    assert "All seeds: 400 steps, last evaluation at 400." in markdown
    first = tables.display_table(reached).splitlines()[2].split(" | ")[4]
    assert first.startswith("0.1k, ")  # steps to threshold: the first evaluation's, 100


def test_markdown_and_latex_reprs(runs, tmp_path) -> None:
    table = tables.display_table(analysis.results_table(runs, threshold=-1e6))
    assert table._repr_markdown_().startswith("| seed |")
    latex = table._repr_latex_()
    assert r"\begin{tabular}" in latex and r"\end{tabular}" in latex and r"$\pm$" in latex
    assert latex.count(r" \\") == 1 + len(SEEDS) + 2  # header, seeds, mean and std
    assert "~at~" in latex and r"$\pm$~std" in latex  # a value and its step on one line

    hyper = tables.hyperparameter_table(runs[0])
    assert isinstance(hyper, str) and hyper == hyper._repr_markdown_()
    for field, symbol in (("gamma", "γ"), ("tau", "τ"), ("actor_lr", "λ"), ("critic_lr", "η"),
                          ("exploration_noise", "σ"), ("buffer_size", "N"), ("batch_size", "M"),
                          ("noise_clip", "c"), ("target_noise", "σ'"), ("policy_delay", "n")):
        (line,) = [line for line in hyper.splitlines() if line.startswith(f"| `{field}` |")]
        assert line.split("|")[2].strip() == symbol
    assert "| **learning_starts** | deviation | 100 |" in hyper
    assert "| **behavior_actor** | deviation | target |" in hyper
    hyper_latex = hyper._repr_latex_()
    assert r"\texttt{actor\_lr} & $\lambda$ & 0.001" in hyper_latex and r"$\sigma'$" in hyper_latex

    assert_latex_compiles(tmp_path, latex, hyper_latex, monofont="DejaVu Sans Mono")


def test_up_to_and_window_mean_cut_the_run_at_a_step(runs) -> None:
    run = runs[0]
    cut = int(run.evaluations["step"][1])  # keep the first two evaluations
    early = run_folders.up_to(run, cut)
    assert early.evaluations["step"].tolist() == run.evaluations["step"][:2].tolist()
    assert len(early.evaluations["returns"]) == 2
    assert early.episodes["step"].max() <= cut
    assert len(early.episodes["step"]) == int((run.episodes["step"] <= cut).sum())
    expected = float(np.mean(run.evaluations["mean_return"][:2]))
    assert analysis.window_mean(run, cut, evaluations=3) == pytest.approx(expected)
    assert analysis.window_mean(run, cut, evaluations=1) == pytest.approx(run.evaluations["mean_return"][1])
    with pytest.raises(ValueError, match="no evaluation at or before step 0"):
        analysis.window_mean(run, 0)
    # the steps and wall time trained are those of the cut run, not of metadata.json's whole run
    steps, wall = run_folders.trained_so_far(early)
    assert steps == cut < run_folders.trained_so_far(run).steps
    kept = (early.episodes["wall_time"][-1], early.evaluations["wall_time"][-1])  # rows up to the cut
    assert wall == pytest.approx(max(map(float, kept))) and wall < run_folders.trained_so_far(run).wall_time
    row = analysis.results_table([early]).seeds[0]
    assert (row["final_step"], row["total_steps"]) == (cut, cut)
    assert run_folders.up_to(run, 10**9).metadata == run.metadata  # past the end: the run as it is


def test_config_difference_names_only_the_changed_fields(runs) -> None:
    run = runs[0]
    arm = dataclasses.replace(run, agent_config=dataclasses.replace(run.agent_config, behavior_actor="online",
                                                                    learning_starts=0))
    assert analysis.differences(run.agent_config, run.agent_config) == {}
    assert analysis.differences(run.agent_config, arm.agent_config) == {"behavior_actor": ("target", "online"),
                                                    "learning_starts": (run.agent_config.learning_starts, 0)}


def test_ablations_pair_the_shared_seeds_at_the_arms_budget(run_root, runs, tmp_path) -> None:
    # one arm: seed 3 of the reference with behavior_actor changed and every evaluation 10 higher, plus a
    # seed the reference lacks (left out); its metadata and CSVs end at step 200 (the arm's budget)
    arm_dir = tmp_path / "ablations" / "td3-online"
    for seed, source in ((3, run_root / "seed3"), (99, run_root / "seed10")):
        shutil.copytree(source, arm_dir / f"seed{seed}")
        config_path = arm_dir / f"seed{seed}" / "config.json"
        config = json.loads(config_path.read_text())
        config["agent"]["behavior_actor"] = "online"
        config["train"]["seed"] = seed
        config_path.write_text(json.dumps(config))
        for name in ("evaluations.csv", "episodes.csv"):
            rows = [r for r in read_rows(arm_dir / f"seed{seed}" / name) if int(r["step"]) <= 200]
            for r in rows if name == "evaluations.csv" else []:
                r["mean_return"] = str(float(r["mean_return"]) + 10.0)
            with open(arm_dir / f"seed{seed}" / name, "w", newline="") as f:
                writer = csv.DictWriter(f, fieldnames=list(rows[0]))
                writer.writeheader()
                writer.writerows(rows)
        metadata_path = arm_dir / f"seed{seed}" / "metadata.json"
        metadata_path.write_text(json.dumps({**json.loads(metadata_path.read_text()), "step": 200}))
    (tmp_path / "ablations" / "not-a-run").mkdir()
    shutil.copytree(arm_dir / "seed3", arm_dir / "seed10")  # a seed that has just started: no evaluation yet
    (arm_dir / "seed10" / "evaluations.csv").write_text("step,mean_return,std_return,returns,wall_time\n")
    config = json.loads((arm_dir / "seed10" / "config.json").read_text())
    (arm_dir / "seed10" / "config.json").write_text(json.dumps({**config, "train": {**config["train"], "seed": 10}}))

    arm_dirs = [tmp_path / "ablations" / "td3-online"]  # as grids.pairings names them
    (ablation,) = grouping.ablations(runs, arm_dirs)
    assert ablation.name == "td3-online" and ablation.seeds == [3]
    assert ablation.changed == {"behavior_actor": ("target", "online")}
    assert ablation.budget_steps == 200
    assert ablation.reference[0].evaluations["step"].max() == 200  # the reference is cut at the arm's budget
    reference, arm = ablation.scores()
    expected = np.mean(runs[0].evaluations["mean_return"][runs[0].evaluations["step"] <= 200][-3:])
    assert reference[0] == pytest.approx(expected) and arm[0] == pytest.approx(expected + 10.0)
    table = tables.ablation_table(ablation)
    assert "| seed | reference | behavior_actor=online | arm - reference |" in table
    assert f"| 3 | {reference[0]:.1f} | {arm[0]:.1f} | +10.0 |" in table
    assert f"| mean ± std | {reference[0]:.1f} | {arm[0]:.1f} | +10.0 |" in table  # one seed: no std
    assert "up to step 200, per seed" in table and r"behavior\_actor=online" in table.latex
    assert plotting.plot_ablation(ablation).get_title() == "TD3 ablation td3-online: first 200 steps"
    assert grouping.ablations(runs, [tmp_path / "missing"]) == []

    # at a chosen step: both sides cut there, and only the seeds of both that have reached it
    (at_100,) = grouping.ablations(runs, arm_dirs, at_step=100)
    assert at_100.budget_steps == 100 and at_100.seeds == [3]
    assert at_100.reference[0].evaluations["step"].max() == at_100.arm[0].evaluations["step"].max() == 100
    assert grouping.ablations(runs, arm_dirs, at_step=300) == []  # the arm stopped at 200
    short_reference = [run_folders.up_to(run, 150) for run in runs]
    assert grouping.ablations(short_reference, arm_dirs, at_step=200) == []
    assert grouping.ablations(short_reference, arm_dirs, at_step=100)[0].seeds == [3]


def test_evaluation_spread_counts_the_evaluations_of_the_last_steps(runs) -> None:
    # evaluations at 100, 200, 300, 400; the last 250 steps hold those at 200, 300 and 400
    a = with_evaluations(runs[0], mean_return=np.array([5.0, 1.0, 2.0, 6.0]))
    b = with_evaluations(runs[1], mean_return=np.array([9.0, 9.0, 9.0, 3.0]))
    assert a.evaluations["step"].tolist() == [100, 200, 300, 400]
    table = tables.spread_table(analysis.evaluation_spread([a, b], last_steps=250, threshold=5.0), 1, last_steps=250)
    lines = str(table).splitlines()
    assert lines[2] == "| 3 | 150–400 | 3 | 3.0 | 2.6 | 1.0 | 6.0 | 1/3 |"  # std of 1, 2, 6 is sqrt(7)
    assert lines[3] == "| 10 | 150–400 | 3 | 7.0 | 3.5 | 3.0 | 9.0 | 2/3 |"
    assert lines[4] == "| all seeds |  | 6 | 5.0 | 3.5 | 1.0 | 9.0 | 3/6 |"  # sqrt(62 / 5)
    assert r"\hline" in table.latex and r"$\geq$ 5" in table.latex


def test_notebook_load_or_train_loads_the_runs_of_its_env_and_says_when_they_are_of_another(
        run_root, monkeypatch, capsys) -> None:
    from hw4lib import notebook

    shown = []
    monkeypatch.setattr("IPython.display.display", shown.append)
    monkeypatch.setenv("HW4_RESULTS", str(run_root.parent))
    monkeypatch.delenv("HW4_TRAIN_STEPS", raising=False)
    found = notebook.load_or_train("td3", "Pendulum-v1", other="ddpg")
    assert [run.train_config.seed for run in found.runs] == list(SEEDS) and found.source == run_root.parent
    assert found.others == []
    out = capsys.readouterr().out
    assert "loaded 2 runs" in out and "nothing is trained here" in out and "DDPG runs for the comparisons: 0" in out
    assert not shown
    table = sentences.run_listing(found.runs)
    assert "| seed3 | 3 | complete | 400/400 |" in str(table).replace(f"{run_root}/", "")

    # runs of another env are not used, and nothing trains unless HW4_TRAIN_STEPS asks: one line says how
    trained = []
    monkeypatch.setattr("hw4lib.training.train", lambda agent, cfg, folder, **kw: trained.append((agent, cfg, folder)))
    with pytest.raises(UsageError) as refused:
        notebook.load_or_train("td3", "Hopper-v5")
    assert str(refused.value) == (f"{run_root.parent}/td3 holds runs of Pendulum-v1, not Hopper-v5, and "
                                  "HW4_TRAIN_STEPS is unset: make them with `make train RUNS=runs` and show them with "
                                  "`make report RUNS=runs`, or set HW4_TRAIN_STEPS=<steps> to train some here")
    assert not trained
    # with it, the notebook trains that budget (the training is stubbed) and says why
    monkeypatch.setenv("HW4_TRAIN_STEPS", "20000")
    monkeypatch.setattr(notebook, "load_run", lambda folder: next(r for r in found.runs))  # the stub wrote none
    notebook.load_or_train("td3", "Hopper-v5")
    out = capsys.readouterr().out
    assert "training TD3: 1 seed x 20,000 steps of Hopper-v5 (4,000 of warm-up)" in out
    ((agent, cfg, folder),) = trained
    # sweeps/reported.toml's TD3, whatever the library's default, warming up for a fifth of the 20,000 steps
    reported = next(arm for arm in load_sweep(protocol.REPORTED).arms if arm.name == "td3").agent_config
    assert agent == replace(reported, learning_starts=4_000) and agent.behavior_actor == "target"
    assert (cfg.env_id, cfg.total_steps, cfg.seed, cfg.eval_every) == ("Hopper-v5", 20_000, 0, 5000)
    assert folder.parts[-3:] == ("notebook-runs", "td3", "seed0")


def test_shown_path_is_relative_to_the_checkout_inside_it_and_unchanged_outside(tmp_path) -> None:
    from hw4lib import notebook

    assert notebook.shown_path(protocol.ROOT / "results" / "td3") == "results/td3"
    assert notebook.shown_path(tmp_path) == str(tmp_path)
