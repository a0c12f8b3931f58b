"""Nothing lost: SIGKILL at any point, or Ctrl-C, then resume equals a run never stopped; damaged,
foreign and malicious checkpoints are refused clearly; a torn CSV row is never read; numerical faults
stop training."""

import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from hw4lib import DDPGConfig, TrainConfig, load_agent, resume, train
from hw4lib.runs import RunFolder, RunFolderError
from tests.helpers import assert_same_run, deterministic_rows, drive, folder_bytes, stop_group, trained_straight

KILLS = [
    ("episode-row", 1),       # before any checkpoint: resume starts over
    ("checkpoint-write", 2),  # halfway through writing the second checkpoint
    ("evaluation", 3),        # mid-episode, CSV rows after the last checkpoint must go
    ("episode-row", 6),       # just after a checkpoint
    ("checkpoint-write", 7),  # the final checkpoint
]


@pytest.mark.slow
@pytest.mark.parametrize("point, n", KILLS, ids=[f"{p}-{n}" for p, n in KILLS])
def test_sigkill_then_resume_equals_uninterrupted(tmp_path, straight, point, n):
    run_dir = tmp_path / "run"
    out = drive(run_dir, "train", point, n)
    assert out.returncode == -9, (out.returncode, out.stderr)  # really killed
    out = drive(run_dir, "resume")
    assert out.returncode == 0, out.stderr
    if n == 1:  # nothing to continue from: resume says so in one line
        assert out.stderr == f"{run_dir}: no checkpoint to continue from (stopped before its first one); " \
                             "starting over from step 0\n"
    assert_same_run(straight, run_dir)


DDPG_HOPPER = {"KILL_DRIVER_ALGO": "ddpg", "KILL_DRIVER_ENV": "Hopper-v5"}  # DDPG, and a MuJoCo env


@pytest.fixture(scope="module")
def straight_ddpg_hopper(tmp_path_factory):
    return trained_straight(tmp_path_factory, "straight-ddpg-hopper", DDPG_HOPPER)


@pytest.mark.parametrize("point, n", [("evaluation", 3), ("checkpoint-write", 2)],
                         ids=["evaluation-3", "checkpoint-write-2"])
@pytest.mark.slow
def test_sigkill_then_resume_equals_uninterrupted_for_ddpg_on_a_mujoco_env(tmp_path, straight_ddpg_hopper, point, n):
    """The kill-and-resume promise is the loop's and the checkpoint's, not TD3's or Pendulum's: DDPG on Hopper-v5
    (MuJoCo's simulator state restored by its seeded reset, episodes of every length) ends as the run never
    stopped, CSVs and final weights."""
    run_dir = tmp_path / "run"
    out = drive(run_dir, "train", point, n, env=DDPG_HOPPER)
    assert out.returncode == -9, (out.returncode, out.stderr)  # really killed
    assert json.loads((run_dir / "config.json").read_text())["algo"] == "ddpg"
    out = drive(run_dir, "resume", env=DDPG_HOPPER)
    assert out.returncode == 0, out.stderr
    assert_same_run(straight_ddpg_hopper, run_dir)


# checkpoints every 600 steps (episodes are 200): Ctrl-C at the evaluation of step 900, mid-episode 5,
# stops at its end, step 1000, which no periodic checkpoint (600, 1200) falls on
SPARSE = {"KILL_DRIVER_CHECKPOINT_EVERY": "600"}
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def straight_sparse(tmp_path_factory):
    return trained_straight(tmp_path_factory, "straight-sparse", SPARSE)


def cli_resume(run_dir):
    return subprocess.run([sys.executable, "-m", "hw4lib", "resume", str(run_dir), "--no-progress"], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)


@pytest.mark.slow
def test_ctrl_c_finishes_the_episode_checkpoints_and_resume_equals_uninterrupted(tmp_path, straight_sparse):
    run_dir = tmp_path / "run"
    out = drive(run_dir, "train", "sigint", 3, env=SPARSE)  # a real SIGINT at step 900
    assert out.returncode == 130, (out.returncode, out.stderr)
    assert out.stderr.splitlines() == [
        "Ctrl-C at step 900: finishing episode 5, then a checkpoint and stop (Ctrl-C again stops at once)",
        f"stopped at step 1000, the end of episode 5, with a checkpoint; continue with: python -m hw4lib resume "
        f"{run_dir}"]
    state = RunFolder(run_dir).load_checkpoint().state
    assert state.step == 1000 and state.last_checkpoint == 600  # the extra one; the schedule unmoved
    assert len(deterministic_rows(run_dir / "episodes.csv")) == 5
    assert json.loads((run_dir / "metadata.json").read_text())["status"] == "stopped"
    out = cli_resume(run_dir)
    assert out.returncode == 0 and out.stderr == "", out.stderr
    ran_on = json.loads((run_dir / "metadata.json").read_text())["ran_on"]
    assert [r["from_step"] for r in ran_on] == [0, 1000]  # from the episode end after the signal, not from 600
    assert_same_run(straight_sparse, run_dir)  # and an extra checkpoint changed no later number


@pytest.mark.slow
@pytest.mark.parametrize("n, saved, resumed", [(3, 600, 600), (1, None, 0)], ids=["after-a-checkpoint", "before-any"])
def test_a_second_ctrl_c_stops_at_once_and_says_what_resume_will_do(tmp_path, straight_sparse, n, saved, resumed):
    run_dir = tmp_path / "run"
    out = drive(run_dir, "train", "sigint-twice", n, env=SPARSE)  # at step 300 * n
    assert out.returncode == 130, (out.returncode, out.stderr)
    if saved is None:
        last = f"stopped at once at step {300 * n}; no checkpoint yet, so 'resume' starts over from step 0"
    else:
        last = f"stopped at once at step {300 * n}; the steps since the checkpoint at step {saved} are lost; " \
               f"continue with: python -m hw4lib resume {run_dir}"
    assert out.stderr.splitlines()[-1] == last, out.stderr
    out = cli_resume(run_dir)
    assert out.returncode == 0, out.stderr
    assert ("starting over from step 0" in out.stderr) == (saved is None)
    ran_on = json.loads((run_dir / "metadata.json").read_text())["ran_on"]
    assert ran_on[-1]["from_step"] == resumed
    assert_same_run(straight_sparse, run_dir)


@pytest.mark.slow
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
    good_previous = RunFolder(run_dir).load_checkpoint()  # sanity: loads
    data = (run_dir / "checkpoint.pt").read_bytes()
    (run_dir / "checkpoint.pt").write_bytes(data[: len(data) // 3])
    state = RunFolder(run_dir).load_checkpoint()
    assert state.state.step < good_previous.state.step  # the older one
    assert "warning: checkpoint.pt: " in capsys.readouterr().err  # and it says so
    (run_dir / "checkpoint.prev.pt").write_bytes(b"garbage")
    with pytest.raises(RunFolderError, match="no usable checkpoint .*checkpoint.pt: .*checkpoint.prev.pt: "):
        RunFolder(run_dir).load_checkpoint()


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
        load_agent(run_dir) if target == "final.pt" else RunFolder(run_dir).load_checkpoint()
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

    with pytest.raises(NumericalError, match="non-finite critic loss at step 350 "):
        small(tmp_path / "run")
    state = RunFolder(tmp_path / "run").load_checkpoint()
    assert 200 <= state.state.step < 350
    monkeypatch.setattr(agents.DDPG, "update", real_update)
    resume(tmp_path / "run", progress=False)  # the kept checkpoint is good


def _poison(what):
    """The actor loss reported as NaN, or a NaN written into the actor's or the critic's parameters."""
    def poison(agent, info):
        if what == "actor loss":
            info["actor_loss"] = math.nan
        else:
            with torch.no_grad():
                param = next(getattr(agent, what.split()[0]).parameters())
                param[(0,) * param.dim()] = math.nan  # any layout: the critic's are transposed views

    return poison


@pytest.mark.parametrize("what", ["actor loss", "actor parameter", "critic parameter"])
def test_guard_checks_actor_loss_and_parameters_after_every_update(tmp_path, monkeypatch, what):
    from hw4lib import agents
    from hw4lib.training import NumericalError

    real_update, calls, poison = agents.DDPG.update, [], _poison(what)

    def poisoned(self, batch):
        info = real_update(self, batch)
        calls.append(1)
        if len(calls) == 250:  # the 250th update, at env step 100 + 250; the critic loss stays finite
            poison(self, info)
        return info

    monkeypatch.setattr(agents.DDPG, "update", poisoned)
    with pytest.raises(NumericalError, match=f"non-finite {what} at step 350[ ,]"):
        small(tmp_path / "run")
    assert 200 <= RunFolder(tmp_path / "run").load_checkpoint().state.step < 350  # the last good one stays


def test_a_torn_last_csv_row_is_never_read(tmp_path):
    from hw4lib.files import read_csv
    from hw4lib.runs import load_run

    run_dir = tmp_path / "run"
    small(run_dir, total=600)
    whole = {name: read_csv(run_dir / name) for name in ("episodes.csv", "evaluations.csv")}
    # what a power loss during an append can leave: half a row, no newline (a SIGKILL cannot tear a small write)
    with open(run_dir / "episodes.csv", "a") as f:
        f.write("4,800,-12")
    with open(run_dir / "evaluations.csv", "a") as f:
        f.write("1200,-150.5,0.0,-15")
    for name, columns in whole.items():
        torn = read_csv(run_dir / name)
        assert torn.keys() == columns.keys()
        for key, values in columns.items():
            np.testing.assert_array_equal(np.asarray(torn[key], dtype=object), np.asarray(values, dtype=object))
    run = load_run(run_dir)
    assert run.episodes["step"].tolist() == [200, 400, 600] and run.evaluations["step"].tolist() == [600]
    resume(run_dir, total_steps=800, progress=False)  # the checkpoint's records replace the torn files
    assert load_run(run_dir).episodes["step"].tolist() == [200, 400, 600, 800]
    assert all(p.read_text().endswith("\n") for p in run_dir.glob("*.csv"))


def test_a_folder_being_trained_is_refused_to_a_second_trainer(tmp_path):

    run_dir = tmp_path / "run"
    small(run_dir)
    before = folder_bytes(run_dir)
    with RunFolder(run_dir).lock():  # another trainer holds the folder (a second open file: flock conflicts)
        with pytest.raises(RunFolderError, match="being trained by another process"):
            resume(run_dir, total_steps=TrainConfig().total_steps, progress=False)
        with pytest.raises(RunFolderError, match="being trained by another process"):
            train(DDPGConfig(hidden_sizes=(8,), batch_size=8, learning_starts=10),
                  TrainConfig(env_id="Pendulum-v1", total_steps=50),
                  run_dir, overwrite=True, progress=False)
    assert folder_bytes(run_dir) == before  # nothing replaced or extended
    resume(run_dir, progress=False)  # released: a finished run resumes to itself


def _locked(run_dir) -> bool:

    try:
        with RunFolder(run_dir).lock():
            return False
    except RunFolderError:
        return True


@pytest.mark.slow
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
        if sig == signal.SIGTERM:  # its runs stopped at their episode ends (tests/test_sigterm.py): 128 + 15
            assert proc.returncode == 143
    finally:  # whatever happened, nothing of the sweep outlives the test
        stop_group(proc)


def test_guard_tells_huge_finite_weights_from_non_finite_ones(tiny_td3):
    from hw4lib.training import NumericalError, _check_update

    info = {"critic_loss": 1.0, "q": 0.5, "actor_loss": -0.5}
    with torch.no_grad():
        next(tiny_td3.actor.parameters()).view(-1)[0] = 1e30  # finite, though its squared norm overflows
    _check_update(tiny_td3, info, 7, Path("run"))
    with torch.no_grad():
        next(tiny_td3.actor.parameters()).view(-1)[1] = -math.inf
    _check_update(tiny_td3, {"critic_loss": 1.0, "q": 0.5}, 8, Path("run"))  # the actor did not step here
    with pytest.raises(NumericalError, match="non-finite actor parameter at step 9, after its update"):
        _check_update(tiny_td3, info, 9, Path("run"))
