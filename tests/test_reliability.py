"""Nothing lost: SIGKILL at any point then resume equals a run never stopped; damaged,
foreign and malicious checkpoints are refused clearly; numerical faults stop training."""

import csv
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from hw4lib import DDPGConfig, TrainConfig, load_agent, resume, train
from hw4lib.runs import RunFolderError, load_checkpoint

DRIVER = Path(__file__).with_name("kill_driver.py")


def drive(run_dir, mode, *kill):
    return subprocess.run([sys.executable, str(DRIVER), str(run_dir), mode, *map(str, kill)],
                          capture_output=True, text=True, timeout=300)


def deterministic_rows(path):
    with open(path, newline="") as f:
        return [{k: v for k, v in r.items() if k != "wall_time"} for r in csv.DictReader(f)]


def assert_same_run(a, b):
    for name in ("episodes.csv", "evaluations.csv"):
        assert deterministic_rows(a / name) == deterministic_rows(b / name), name
    wa, wb = (torch.load(d / "final.pt", weights_only=True) for d in (a, b))
    for part in ("actor", "critic"):
        assert all(torch.equal(wa[part][k], wb[part][k]) for k in wa[part]), part


@pytest.fixture(scope="module")
def straight(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("straight") / "run"
    out = drive(run_dir, "train")
    assert out.returncode == 0, out.stderr
    return run_dir


KILLS = [
    ("episode-row", 1),       # before any checkpoint: resume starts over
    ("checkpoint-write", 2),  # halfway through writing the second checkpoint
    ("evaluation", 3),        # mid-episode, CSV rows after the last checkpoint must go
    ("episode-row", 6),       # just after a checkpoint
    ("checkpoint-write", 7),  # the final checkpoint
]


@pytest.mark.parametrize("point, n", KILLS, ids=[f"{p}-{n}" for p, n in KILLS])
def test_sigkill_then_resume_equals_uninterrupted(tmp_path, straight, point, n):
    run_dir = tmp_path / "run"
    out = drive(run_dir, "train", point, n)
    assert out.returncode == -9, (out.returncode, out.stderr)  # really killed
    out = drive(run_dir, "resume")
    assert out.returncode == 0, out.stderr
    assert_same_run(straight, run_dir)


def test_killed_twice_still_equal(tmp_path, straight):
    run_dir = tmp_path / "run"
    assert drive(run_dir, "train", "evaluation", 2).returncode == -9
    assert drive(run_dir, "resume", "checkpoint-write", 2).returncode == -9
    assert drive(run_dir, "resume").returncode == 0
    assert_same_run(straight, run_dir)


def small(run_dir, total=600, **agent):
    return train(DDPGConfig(hidden_sizes=(16,), batch_size=16, learning_starts=100, **agent),
                 TrainConfig(env_id="Pendulum-v1", total_steps=total, eval_every=600, eval_episodes=1,
                             checkpoint_every=200), run_dir, progress=False)


def test_truncated_checkpoint_falls_back_to_previous(tmp_path, capsys):
    run_dir = tmp_path / "run"
    small(run_dir)
    good_previous = load_checkpoint(run_dir)  # sanity: loads
    data = (run_dir / "checkpoint.pt").read_bytes()
    (run_dir / "checkpoint.pt").write_bytes(data[: len(data) // 3])
    state = load_checkpoint(run_dir)
    assert state["state"]["step"] < good_previous["state"]["step"]  # the older one
    assert "warning: checkpoint.pt: " in capsys.readouterr().err  # and it says so
    (run_dir / "checkpoint.prev.pt").write_bytes(b"garbage")
    with pytest.raises(RunFolderError, match="no usable checkpoint .*checkpoint.pt: .*checkpoint.prev.pt: "):
        load_checkpoint(run_dir)


class Payload:
    """Unpickling this creates a file: what a malicious checkpoint would do."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (open, (self.marker, "w"))


@pytest.mark.parametrize("target", ["checkpoint.pt", "final.pt"])
def test_malicious_pickle_is_refused_and_never_runs(tmp_path, target):
    run_dir = tmp_path / "run"
    small(run_dir)
    marker = tmp_path / "pwned"
    torch.save({"agent": Payload(str(marker)), "actor": Payload(str(marker))}, run_dir / target)
    (run_dir / "checkpoint.prev.pt").unlink()
    with pytest.raises(RunFolderError):
        (load_agent if target == "final.pt" else load_checkpoint)(run_dir)
    assert not marker.exists()
    # and the plain-pickle route really would have run it: the test payload is live
    torch.load(run_dir / target, weights_only=False)
    assert marker.exists()


def test_non_finite_loss_stops_with_step_and_keeps_checkpoint(tmp_path, monkeypatch):
    from hw4lib import agents

    real_update, calls = agents.DDPG.update, []

    def poisoned(self, batch):
        info = real_update(self, batch)
        calls.append(1)
        if len(calls) == 250:  # the 250th update, at env step 100 + 250
            info["critic_loss"] = math.nan
        return info

    monkeypatch.setattr(agents.DDPG, "update", poisoned)
    from hw4lib.training import NumericalError

    with pytest.raises(NumericalError, match="non-finite critic loss or Q value at step 350"):
        small(tmp_path / "run")
    state = load_checkpoint(tmp_path / "run")
    assert 200 <= state["state"]["step"] < 350
    monkeypatch.setattr(agents.DDPG, "update", real_update)
    resume(tmp_path / "run", progress=False)  # the kept checkpoint is good


def test_resume_of_a_finished_run_changes_nothing(tmp_path):
    run_dir = tmp_path / "run"
    small(run_dir)
    before = {p.name: p.read_bytes() for p in run_dir.iterdir()}
    resume(run_dir, progress=False)
    assert {p.name: p.read_bytes() for p in run_dir.iterdir()} == before


def test_a_folder_being_trained_is_refused_to_a_second_trainer(tmp_path):
    from hw4lib.runs import one_trainer

    run_dir = tmp_path / "run"
    small(run_dir)
    before = {p.name: p.read_bytes() for p in run_dir.iterdir()}
    with one_trainer(run_dir):  # another trainer holds the folder (a second open file: flock conflicts)
        with pytest.raises(RunFolderError, match="being trained by another process"):
            resume(run_dir, total_steps=TrainConfig().total_steps, progress=False)
        with pytest.raises(RunFolderError, match="being trained by another process"):
            train(DDPGConfig(hidden_sizes=(8,), batch_size=8), TrainConfig(env_id="Pendulum-v1", total_steps=50),
                  run_dir, overwrite=True, progress=False)
    assert {p.name: p.read_bytes() for p in run_dir.iterdir()} == before  # nothing replaced or extended
    resume(run_dir, progress=False)  # released: a finished run resumes to itself


def _locked(run_dir) -> bool:
    from hw4lib.runs import one_trainer

    try:
        with one_trainer(run_dir):
            return False
    except RunFolderError:
        return True


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL], ids=["sigterm", "sigkill"])
def test_killing_a_sweep_stops_its_workers(tmp_path, sig):
    # SIGTERM: the parent stops its workers on the way out; SIGKILL: the orphaned workers notice and stop
    root = tmp_path / "sweep"
    cmd = [sys.executable, "-m", "hw4lib", "train", "--env", "Pendulum-v1", "--total-steps", "10000000",
           "--learning-starts", "100", "--hidden-sizes", "8", "--batch-size", "8", "--seeds", "0", "1",
           "--workers", "2", "--no-progress", "--run-dir", str(root)]
    log = tmp_path / "sweep.log"
    with open(log, "w") as out:  # a file, not a pipe: a pipe would stay open as long as a stray worker lives
        proc = subprocess.Popen(cmd, cwd=Path(__file__).resolve().parents[1], stdout=out, stderr=subprocess.STDOUT,
                                start_new_session=True)  # its own process group, for the clean-up below
    try:
        deadline = time.monotonic() + 120
        while not all((root / f"seed{s}" / "episodes.csv").exists() for s in (0, 1)):  # both workers training
            assert proc.poll() is None and time.monotonic() < deadline, log.read_text()
            time.sleep(0.2)
        assert _locked(root / "seed0") and _locked(root / "seed1")
        proc.send_signal(sig)
        proc.wait(timeout=60)
        deadline = time.monotonic() + 60
        while _locked(root / "seed0") or _locked(root / "seed1"):
            assert time.monotonic() < deadline, "a worker outlived its sweep"
            time.sleep(0.2)
        if sig == signal.SIGTERM:
            assert proc.returncode == 130
    finally:  # whatever happened, nothing of the sweep outlives the test
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait()
