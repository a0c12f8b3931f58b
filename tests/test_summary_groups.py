"""`summary DIR` over any folder of run folders: loose runs grouped by algorithm, env and settings (the
README's `runs/td3-s0`, `runs/td3-s1`, `runs/ddpg-s0`), beside folders of seed runs; none dropped."""

import json
import shutil

import pytest

from hw4lib import analysis, grouping
from hw4lib.cli import main
from hw4lib.config import DDPGConfig, TD3Config, TrainConfig


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """Three tiny Pendulum runs, trained once: td3-s0, td3-s1 and ddpg-s0, as the README names them."""
    from hw4lib.training import train

    folder = tmp_path_factory.mktemp("trained")
    for name, cls, seed in (("td3-s0", TD3Config, 0), ("td3-s1", TD3Config, 1), ("ddpg-s0", DDPGConfig, 0)):
        train(cls(hidden_sizes=(8,), learning_starts=50, batch_size=32),
              TrainConfig(env_id="Pendulum-v1", total_steps=300, eval_every=100, eval_episodes=1, seed=seed),
              folder / name, progress=False)
    return folder


def copy(trained, name, to, **changes):
    """The trained run ``name`` copied to ``to``, its config's train and agent fields set to ``changes``."""
    shutil.copytree(trained / name, to)
    config = json.loads((to / "config.json").read_text())
    for key, value in changes.items():
        config["train" if key in config["train"] else "agent"][key] = value
    (to / "config.json").write_text(json.dumps(config))
    return to


def names(runs):
    return [run.run_dir.name for run in runs]


def held(groups):
    """name -> the folder names of its runs."""
    return {name: names(runs) for name, runs in groups.items()}


def test_the_readme_layout_makes_a_group_per_algorithm(trained, tmp_path, capsys):
    runs = tmp_path / "runs"
    for name in ("td3-s0", "td3-s1", "ddpg-s0"):
        copy(trained, name, runs / name)
    found = grouping.find_groups(runs)
    assert held(found.groups) == {"ddpg": ["ddpg-s0"], "td3": ["td3-s0", "td3-s1"]}
    assert [(g.name, g.folders, g.note) for g in found.by_settings] == [
        ("ddpg", ["ddpg-s0"], ""), ("td3", ["td3-s0", "td3-s1"], "")]
    groups, pairs = grouping.load_groups(runs)
    assert held(groups) == {"ddpg": ["ddpg-s0"], "td3": ["td3-s0", "td3-s1"]}
    assert pairs == []
    assert main(["summary", str(runs), "--versus", "td3:ddpg", "--figure", str(tmp_path / "f.png")]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"Run folders under {runs} grouped by algorithm, env and settings")
    assert "- td3 (td3, Pendulum-v1, 2 runs): td3-s0, td3-s1\n" in out
    assert "- ddpg (ddpg, Pendulum-v1, 1 run): ddpg-s0\n" in out
    assert "### td3 (2 seeds, at step " in out and "### ddpg (1 seed, at step " in out and "| td3 over ddpg |" in out


def test_a_folder_of_seed_runs_keeps_its_group_beside_loose_runs(trained, tmp_path, capsys):
    runs = tmp_path / "runs"
    copy(trained, "ddpg-s0", runs / "ddpg" / "seed0")  # as `train --seeds 0 1 --run-dir runs/ddpg` makes them
    copy(trained, "ddpg-s0", runs / "ddpg" / "seed1", seed=1)
    copy(trained, "td3-s0", runs / "td3-s0")
    copy(trained, "ddpg-s0", runs / "ddpg-s2", seed=2)  # the folder group's settings, but not in its folder
    found = grouping.find_groups(runs)
    assert held(found.groups) == {
        "ddpg": ["seed0", "seed1"], "ddpg-2": ["ddpg-s2"], "td3": ["td3-s0"]}
    assert [(g.name, g.note) for g in found.by_settings] == [
        ("ddpg-2", "the settings of ddpg (a folder of seed runs), not pooled with it"), ("td3", "")]
    assert main(["summary", str(runs), "--figure", str(tmp_path / "f.png")]) == 0
    out = capsys.readouterr().out
    assert "- ddpg-2 (ddpg, Pendulum-v1, 1 run): ddpg-s2; the settings of ddpg" in out
    assert "- ddpg " not in out  # the folder of seed runs is named after its folder, as before: no line
    assert "### ddpg (2 seeds, at step " in out and "### ddpg-2 (1 seed, at step " in out
    assert "### td3 (1 seed, at step " in out


def test_runs_of_other_settings_are_not_merged_but_a_longer_budget_is_the_same_settings(trained, tmp_path):
    from hw4lib.training import resume

    runs = tmp_path / "runs"
    copy(trained, "td3-s0", runs / "td3-s0")
    copy(trained, "td3-s1", runs / "td3-s1", actor_lr=3e-4)
    copy(trained, "td3-s0", runs / "td3-s2", seed=2, eval_every=150)
    copy(trained, "td3-s1", runs / "td3-s3", seed=3, torch_threads=2)  # how it ran, not what it learned
    resume(runs / "td3-s0", total_steps=400, progress=False)  # extended: still the same settings
    found = grouping.find_groups(runs)
    assert held(found.groups) == {
        "td3": ["td3-s0", "td3-s3"], "td3-2": ["td3-s1"], "td3-3": ["td3-s2"]}
    notes = {g.name: g.note for g in found.by_settings}
    assert notes == {"td3": "", "td3-2": "differs from td3 in actor_lr 0.001 -> 0.0003",
                     "td3-3": "differs from td3 in eval_every 100 -> 150"}


def test_a_seed_twice_in_one_settings_makes_a_second_group_not_a_dropped_run(trained, tmp_path, capsys):
    runs = tmp_path / "runs"
    for name in ("td3-s0", "td3-s1"):
        copy(trained, name, runs / name)
    copy(trained, "td3-s0", runs / "td3-s0-again")
    found = grouping.find_groups(runs)
    assert held(found.groups) == {
        "td3": ["td3-s0", "td3-s1"], "td3-s0-again": ["td3-s0-again"]}
    assert found.by_settings[1].note == "the settings of td3, whose seed 0 it repeats: a group of its own, not pooled"
    assert main(["summary", str(runs), "--figure", str(tmp_path / "f.png")]) == 0
    assert "- td3-s0-again (td3, Pendulum-v1, 1 run): td3-s0-again; the settings of td3" in capsys.readouterr().out


def test_seed_runs_lying_directly_under_the_root_are_named_after_it(trained, tmp_path, capsys):
    root = tmp_path / "ddpg"  # `summary runs/ddpg` after `train --seeds 0 1 --run-dir runs/ddpg`
    copy(trained, "ddpg-s0", root / "seed0")
    copy(trained, "ddpg-s0", root / "seed1", seed=1)
    copy(trained, "td3-s0", root / "seed0-td3")  # another algorithm, named by no seed alone: <algo>-<env>
    found = grouping.find_groups(root)
    assert held(found.groups) == {
        "ddpg": ["seed0", "seed1"], "seed0-td3": ["seed0-td3"]}
    copy(trained, "td3-s1", root / "seed1-td3")
    assert held(grouping.find_groups(root).groups) == {
        "ddpg": ["seed0", "seed1"], "td3-Pendulum-v1": ["seed0-td3", "seed1-td3"]}
    assert main(["summary", str(root), "--figure", str(tmp_path / "f.png")]) == 0
    out = capsys.readouterr().out
    for folder in ("seed0", "seed1", "seed0-td3", "seed1-td3"):
        assert f" {folder}" in out.split("###")[0], folder


def test_a_sweeps_own_folder_gives_its_seed_runs_to_its_grid_and_groups_none_twice():
    from pathlib import Path

    td3 = Path(__file__).resolve().parents[1] / "results" / "td3"  # seed0..9 lie directly under it, and its grid
    found = grouping.find_groups(td3)
    assert {name: len(runs) for name, runs in found.groups.items()} == {"td3": 10, "td3-online": 10}
    assert found.by_settings == []
