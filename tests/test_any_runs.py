"""``make report RUNS=DIR`` on a folder that cannot make the handout's PDF: refused before anything trains or is
written, in one line naming what is missing and the command that makes it (runs of another env than Hopper and
Pendulum: MountainCarContinuous-v0, a few hundred steps each)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from hw4lib import notebook, protocol
from hw4lib.cli import main

ENV = "MountainCarContinuous-v0"
SMALL = ["--total-steps", "300", "--learning-starts", "100", "--eval-every", "300", "--eval-episodes", "1",
         "--hidden-sizes", "8", "8", "--batch-size", "8", "--no-progress", "--tensorboard", "off"]
NOTEBOOK_RUNS = protocol.ROOT / "build" / "notebook-runs"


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
    return [p for p in (tmp_path / "build", NOTEBOOK_RUNS / ENV) if p.exists()]


def refused(argv: list[str], capsys) -> str:
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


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
