"""``make report RUNS=DIR`` on a folder that cannot make the handout's PDF: refused before anything trains or is
written, in one line naming what is missing and the command that makes it (runs of another env than Hopper and
Pendulum: MountainCarContinuous-v0, a few hundred steps each)."""

from __future__ import annotations

import os
import re
import shutil
import signal
from pathlib import Path

import pytest

from hw4lib import TD3Config, TrainConfig, analysis, load_run, notebook, protocol, tables, train
from hw4lib.cli import main
from hw4lib.runs import RunFolder
from hw4lib.training import TrainingStopped

ENV = "MountainCarContinuous-v0"
SMALL = ["--total-steps", "300", "--learning-starts", "100", "--eval-every", "300", "--eval-episodes", "1",
         "--hidden-sizes", "8", "8", "--batch-size", "8", "--no-progress", "--tensorboard", "off"]


@pytest.fixture(scope="module")
def td3_runs(tmp_path_factory) -> Path:
    """A student's folder as `make train` lays it out, with its TD3 runs only (DDPG not trained yet)."""
    root = tmp_path_factory.mktemp("own")
    for seed in (0, 1):
        assert main(["train", "--algo", "td3", "--env", ENV, "--seed", str(seed), *SMALL,
                     "--run-dir", str(root / "td3" / f"seed{seed}")]) == 0
    return root


def built(tmp_path: Path) -> list[Path]:
    """What a refused report left: its output folder, and any run the notebooks would have trained."""
    return [p for p in (tmp_path / "build", *notebook.build_folder().iterdir()) if p.exists()]


def refused(argv: list[str], capsys) -> str:
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


@pytest.mark.slow
def test_a_folder_with_one_algorithm_is_refused_before_anything_trains(td3_runs, tmp_path, capsys, monkeypatch):
    line = refused(["report", "--runs", str(td3_runs), "--out-dir", str(tmp_path / "build")], capsys)
    assert "TD3 runs but no DDPG runs" in line and str(td3_runs / "ddpg") in line, line
    command = (f"sweep sweeps/reported.toml --root {td3_runs.resolve()} --only ddpg --env {ENV} --total-steps 300 "
               "--seeds 0 1 --learning-starts 100 --eval-every 300 --eval-episodes 1")
    assert command in line, line
    assert not built(tmp_path)
    # the command it names makes the missing runs, and the folder then passes the check
    monkeypatch.chdir(protocol.ROOT)
    assert main([*command.split(), "--workers", "1", "--no-progress"]) == 0
    notebook.check_runs_folder(td3_runs.resolve())


def test_a_folder_of_two_envs_is_refused(td3_runs, tmp_path, capsys):
    mixed = tmp_path / "mixed"
    shutil.copytree(td3_runs / "td3", mixed / "td3")
    assert main(["train", "--algo", "ddpg", "--env", "Pendulum-v1", *SMALL, "--run-dir",
                 str(mixed / "ddpg" / "seed0")]) == 0
    line = refused(["report", "--runs", str(mixed), "--out-dir", str(tmp_path / "build")], capsys)
    assert "runs of 2 envs" in line and f"{ENV}: td3/seed0, td3/seed1" in line and "Pendulum-v1: ddpg/seed0" in line
    assert not built(tmp_path)


def test_a_folder_without_runs_is_refused(tmp_path, capsys):
    (tmp_path / "empty" / "td3").mkdir(parents=True)
    line = refused(["report", "--runs", str(tmp_path / "empty"), "--out-dir", str(tmp_path / "build")], capsys)
    assert "no runs there" in line and "make train RUNS=" in line, line
    assert not built(tmp_path)


# ---- a group whose runs differ: budgets, status, evaluation protocol --------------------------------------------
MIXED = ["--learning-starts", "500", "--hidden-sizes", "8", "8", "--batch-size", "8", "--no-progress",
         "--tensorboard", "off"]


def stop_at_episode_end_after(step: int):
    """A progress callback that sends the process Ctrl-C once training passes ``step``: the run stops at the end
    of that episode with a checkpoint, as a student's Ctrl-C stops it (status "stopped")."""
    def report(at: int, _: str) -> None:
        if at >= step and not report.sent:
            report.sent = True
            os.kill(os.getpid(), signal.SIGINT)
    report.sent = False
    return report


@pytest.fixture(scope="module")
def mixed_runs(tmp_path_factory) -> Path:
    """DDPG seed 0 (3,000 steps, evaluated every 1,000); TD3 seeds 0 and 1 (3,000 steps, every 600, one
    episode) and seed 2 (every 400, two episodes) stopped by Ctrl-C at the end of its second episode."""
    root = tmp_path_factory.mktemp("mixed")
    assert main(["train", "--algo", "ddpg", "--env", ENV, "--total-steps", "3000", "--eval-every", "1000",
                 "--eval-episodes", "1", *MIXED, "--run-dir", str(root / "ddpg" / "seed0")]) == 0
    for seed in (0, 1):
        assert main(["train", "--algo", "td3", "--env", ENV, "--seed", str(seed), "--total-steps", "3000",
                     "--eval-every", "600", "--eval-episodes", "1", *MIXED,
                     "--run-dir", str(root / "td3" / f"seed{seed}")]) == 0
    agent = TD3Config(learning_starts=500, hidden_sizes=(8, 8), batch_size=8)
    cfg = TrainConfig(env_id=ENV, seed=2, total_steps=3000, eval_every=400, eval_episodes=2)
    with pytest.raises(TrainingStopped):
        train(agent, cfg, root / "td3" / "seed2", progress=stop_at_episode_end_after(1000), tensorboard="off")
    assert RunFolder(root / "td3" / "seed2").metadata()["status"] == "stopped"
    return root


@pytest.fixture(scope="module")
def mixed_notebooks(mixed_runs) -> dict[str, str]:
    """Both Hopper notebooks executed on the folder, as `make report RUNS=DIR` executes them: every output's
    text (streams, Markdown, LaTeX tables)."""
    from tests.test_notebooks_hopper import NAMES, execute, outputs

    found = {}
    for algo, name in NAMES.items():
        nb, _ = execute(name, {"HW4_RESULTS": str(mixed_runs), "HW4_TRAIN_STEPS": None, "HW4_ENV": None})
        outs = outputs(nb)
        assert not [o for o in outs if o["output_type"] == "error"]
        found[algo] = "\n".join(o.get("text", "") + "".join(o.get("data", {}).get(kind, "") for kind in (
            "text/markdown", "text/latex")) for o in outs)
    return found


def test_every_run_of_a_mixed_group_is_in_its_table_with_its_budget_status_and_last_evaluation(mixed_runs,
                                                                                              mixed_notebooks):
    td3 = mixed_notebooks["td3"]
    # 2.3's per-seed table: seeds 0 and 1 at 3,000 steps, seed 2 at its end (1,998 steps of 3,000, stopped),
    # its last evaluation at 1,600, marked and left out of the mean
    row = re.search(r"^\| 2 \| [-\d.]+ at 1\.6k \|.*\| 2\.0k of 3k, stopped, [\d.]+ s \|$", td3, re.M)
    assert row, re.findall(r"^\| 2 \|.*$", td3, re.M)
    assert re.search(r"^\| 0 \| [-\d.]+ at 3k \|.*\| 3k, [\d.]+ s \|$", td3, re.M)
    assert "mean and std, of the 2 seeds that reached 3,000 steps, each as it stood there; short of it, at its " \
           "last evaluation and left out: seed 2." in td3
    assert "All seeds:" not in td3
    # the interval estimates say where they compare and which run they leave out
    assert "TD3, at 3,000 steps, leaves out seed 2 (1,998 steps)." in td3
    # 2.3's first sentence: each run's budget, and where the one not complete stands
    assert "Seeds 0-1 were trained to 3,000 steps. Seed 2 stopped at step 1,998 of its 3,000 (`resume` " \
           "continues it)." in td3
    assert load_run(mixed_runs / "td3" / "seed2").status == "stopped"


def test_every_sentence_of_a_mixed_folder_holds_for_every_run(mixed_runs, mixed_notebooks):
    ddpg = mixed_notebooks["ddpg"]
    # 2.1's evaluation protocol, per algorithm and, where TD3's runs differ, per run
    assert ("as often and for as many episodes as each run's config says: DDPG every 1,000 env steps for 1 "
            "episode; TD3 seeds 0-1 every 600 env steps for 1 episode, seed 2 every 400 env steps for 2 "
            "episodes.") in ddpg, ddpg
    assert "Every 1,000 env steps" not in ddpg and "Every 600 env steps" not in ddpg
    # whose runs: every run of both algorithms, from the folder they lie in
    assert (f"The runs shown are not the committed reference runs: 4 runs of DDPG and TD3 trained in "
            f"`{mixed_runs.resolve()}`") in ddpg
    assert "budget switch" not in ddpg and "HW4_TRAIN_STEPS" not in ddpg
    # the best TD3 run is the stopped one, and MountainCar is not filmed: no sentence about a video
    assert "TD3 seed 2, the best final evaluation" in mixed_notebooks["td3"]
    assert not any("the video shows" in text for text in mixed_notebooks.values())


HOPPER_FACTS = [r"(?<![\d.,])1,?500(?![\d])", r"(?<![\d.,])2,?500(?![\d])", "Hopper", "TD3 paper reports",
                "first eval ≥", "black diamonds"]


def test_no_hopper_fact_stands_beside_runs_of_another_env(mixed_runs, mixed_notebooks, capsys, tmp_path):
    for algo, text in mixed_notebooks.items():
        for fact in HOPPER_FACTS:
            assert not re.search(fact, text), (algo, fact, re.search(fact, text))
    # `summary DIR`: the same tables, by the same rules
    capsys.readouterr()
    assert main(["summary", str(mixed_runs), "--figure", str(tmp_path / "f.png")]) == 0
    out = capsys.readouterr().out
    assert "### td3 (3 seeds, at step 3,000)" in out and "| 2.0k of 3k, stopped," in out
    assert not any(re.search(fact, out) for fact in HOPPER_FACTS), out


def test_a_run_being_trained_reads_as_training_in_its_row(tmp_path):
    """A live process holds the run's lock: its row says 'training', with the budget it is training to."""
    seen = []

    def look(at: int, _: str) -> None:
        if at >= 1000 and not seen:
            seen.append(analysis.results_table([load_run(tmp_path / "run")], threshold=None).seeds[0])

    agent = TD3Config(learning_starts=500, hidden_sizes=(8, 8), batch_size=8)
    train(agent, TrainConfig(env_id=ENV, total_steps=2000, eval_every=500, eval_episodes=1), tmp_path / "run",
          progress=look, tensorboard="off")
    (row,) = seen
    assert (row["status"], row["budget"]) == ("running", 2000)
    table = str(tables.display_table(analysis.ResultsTable([row, {**row, "seed": 1, "status": "complete"}],
                                                           analysis.results_table([load_run(tmp_path / "run")],
                                                                                  threshold=None).summary)))
    assert re.search(r"^\| 0 \|.*\| [\d.]+k of 2k, training, ", table, re.M), table
    assert load_run(tmp_path / "run").status == "complete"
