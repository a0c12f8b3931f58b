"""SIGTERM (what `kill`, `timeout`, a batch scheduler or a shutdown sends) is a stop like Ctrl-C: in `train`,
`resume` and a sweep's runs it finishes the episode, writes a checkpoint, says "stopped" with the step and
exits 143; metadata.json and `sweep --status` agree afterwards, and `resume` ends equal to a run never
stopped. Also two small words: `resume` of a complete run says so, `render` says what its seed is."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import pytest

from hw4lib import DDPGConfig, TD3Config, TrainConfig, train
from hw4lib.cli import _render_line, main
from hw4lib.errors import PROG
from hw4lib.rollout import evaluation_seeds
from hw4lib.runs import RunFolder
from tests.helpers import assert_same_run, deterministic_rows, drive, folder_bytes, stop_group

ROOT = Path(__file__).resolve().parents[1]
# a few seconds of training; Pendulum's episodes are 200 steps: periodic checkpoints at 400, 800 and 1200, so
# a stop at 600 or 1000 writes one of its own
TINY = ["--env", "Pendulum-v1", "--total-steps", "1600", "--learning-starts", "200", "--eval-every", "400",
        "--eval-episodes", "1", "--hidden-sizes", "16", "--batch-size", "16", "--checkpoint-every", "400",
        "--no-progress"]
TINY_CONFIGS = (TD3Config(hidden_sizes=(16,), batch_size=16, learning_starts=200),
                TrainConfig(env_id="Pendulum-v1", total_steps=1600, eval_every=400, eval_episodes=1,
                            checkpoint_every=400))
SIGTERM_LINE = re.compile(r"SIGTERM at step (\d+): finishing episode (\d+), then a checkpoint and stop "
                          r"\(a second SIGTERM or a Ctrl-C stops at once\)")


def hw4lib(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hw4lib", *map(str, args)], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)


@contextmanager
def started(log: Path, *args: str):
    """``python -m hw4lib ARGS`` in its own process group, stdout and stderr to files (``log``.out, .err);
    the group is SIGKILLed by its PID when the block ends, whatever happened in it."""
    with open(log.with_suffix(".out"), "w") as out, open(log.with_suffix(".err"), "w") as err:
        proc = subprocess.Popen([sys.executable, "-m", "hw4lib", *map(str, args)], cwd=ROOT, stdout=out,
                                stderr=err, start_new_session=True)
    try:
        yield proc
    finally:
        stop_group(proc)


def metadata(run_dir: Path) -> dict:
    try:
        return json.loads((run_dir / "metadata.json").read_text())
    except FileNotFoundError:
        return {}


def wait_until(done, proc: subprocess.Popen, what: str, timeout: float = 120) -> None:
    deadline = time.monotonic() + timeout
    while not done():
        assert proc.poll() is None, f"exited ({proc.returncode}) before {what}"
        assert time.monotonic() < deadline, f"no {what} within {timeout} s"
        time.sleep(0.05)


def last_episode_end(run_dir: Path) -> int:
    rows = deterministic_rows(run_dir / "episodes.csv") if (run_dir / "episodes.csv").exists() else []
    return int(rows[-1]["step"]) if rows else 0


def sigterm_mid_run(proc: subprocess.Popen, run_dirs: list[Path], past: int | None = None,
                    group: bool = False) -> None:
    """SIGTERM to ``proc`` (``group``: to its whole process group, as a batch scheduler or a shutdown sends it)
    once every run of ``run_dirs`` trains past its first checkpoint (``past``: past an episode that ended after
    that step)."""
    def going() -> bool:
        return all(metadata(d).get("status") == "running" and (
            metadata(d)["step"] > 0 if past is None else last_episode_end(d) > past) for d in run_dirs)

    wait_until(going, proc, "a run past its checkpoint")
    if group:
        os.killpg(proc.pid, signal.SIGTERM)
    else:
        proc.send_signal(signal.SIGTERM)


def assert_stopped_at(run_dir: Path, step: int, episode: int) -> None:
    """Stopped with a checkpoint at ``step``: what metadata.json says, what `sweep --status` reads
    (``RunFolder.state``), the checkpoint and the CSVs all agree."""
    meta = metadata(run_dir)
    assert (meta["status"], meta["step"]) == ("stopped", step), meta
    state = RunFolder(run_dir).state()
    assert (state.status, state.step) == ("stopped", step), state
    assert RunFolder(run_dir).load_checkpoint().state.step == step
    rows = deterministic_rows(run_dir / "episodes.csv")
    assert (len(rows), int(rows[-1]["step"])) == (episode, step)


def stopped_by_sigterm(proc: subprocess.Popen, err: Path, run_dir: Path) -> int:
    """The process stopped on the SIGTERM it got as a single run stops on Ctrl-C; the step it stopped at."""
    assert proc.wait(timeout=120) == 143, err.read_text()
    lines = err.read_text().splitlines()
    assert len(lines) == 2, lines
    told = SIGTERM_LINE.fullmatch(lines[0])
    assert told, lines[0]
    at, episode = int(told.group(1)), int(told.group(2))
    step = 200 * episode  # the end of the episode it was in
    assert at <= step < 1600  # equal: the signal came in an episode's last step
    assert lines[1] == f"stopped at step {step}, the end of episode {episode}, with a checkpoint; continue with: " \
                       f"{PROG} resume {run_dir}"
    assert_stopped_at(run_dir, step, episode)
    return step


@pytest.fixture(scope="module")
def tiny_straight(tmp_path_factory) -> Path:
    """The run of TINY never stopped (trained here: a sweep's runs equal in-process ones, test_sweep.py)."""
    run_dir = tmp_path_factory.mktemp("straight") / "run"
    train(*TINY_CONFIGS, run_dir, progress=False)
    return run_dir


@pytest.mark.slow
def test_sigterm_to_train_and_to_resume_stops_with_a_checkpoint_and_resume_equals_the_straight_run(tmp_path,
                                                                                                   tiny_straight):
    run_dir = tmp_path / "run"
    with started(tmp_path / "train", "train", *TINY, "--run-dir", run_dir) as proc:
        sigterm_mid_run(proc, [run_dir])  # past the first checkpoint (400)
        first = stopped_by_sigterm(proc, tmp_path / "train.err", run_dir)
    assert json.loads((run_dir / "config.json").read_text()) == json.loads((tiny_straight / "config.json").read_text())
    with started(tmp_path / "resume", "resume", run_dir, "--no-progress") as proc:  # SIGTERM to resume too
        sigterm_mid_run(proc, [run_dir], past=first)  # an episode of the resumed stretch behind it
        second = stopped_by_sigterm(proc, tmp_path / "resume.err", run_dir)
    assert second > first
    out = hw4lib("resume", run_dir, "--no-progress")
    assert out.returncode == 0 and out.stderr == "", out.stderr  # from the stop's checkpoint, nothing to say
    assert [r["from_step"] for r in metadata(run_dir)["ran_on"]] == [0, first, second]
    assert_same_run(tiny_straight, run_dir)  # CSVs and final weights, bit for bit


@pytest.mark.slow
def test_a_second_sigterm_stops_at_once_and_says_what_resume_will_do(tmp_path):
    run_dir = tmp_path / "run"
    out = drive(run_dir, "train", "sigterm-twice", 1, timeout=120)  # two SIGTERMs at step 300, mid-episode 2
    assert out.returncode == 143, (out.returncode, out.stderr)
    assert out.stderr.splitlines() == [
        f"stopped at once at step 300; the steps since the checkpoint at step 200 are lost; continue with: "
        f"{PROG} resume {run_dir}"]
    assert RunFolder(run_dir).load_checkpoint().state.step == 200
    assert len(deterministic_rows(run_dir / "episodes.csv")) == 1


@pytest.mark.slow
@pytest.mark.parametrize("point, at, stop", [("sigterm-episode", 200, 200), ("sigterm-progress", 200, 400)])
def test_a_sigterm_at_an_episodes_end_is_told_and_the_checkpoint_says_stopped(tmp_path, point, at, stop):
    """The two moments a signal can fall between the loop's looks at it: in an episode's last step (the stop is
    at that episode's end, and still told), and inside a periodic checkpoint's writes (that checkpoint says
    "running": the stop is at the next episode end, with a checkpoint of its own that says "stopped")."""
    run_dir = tmp_path / "run"
    out = drive(run_dir, "train", point, 1, timeout=120)
    assert out.returncode == 143, (out.returncode, out.stderr)
    episode = stop // 200
    assert out.stderr.splitlines() == [
        f"SIGTERM at step {at}: finishing episode {episode}, then a checkpoint and stop (a second SIGTERM or a "
        f"Ctrl-C stops at once)",
        f"stopped at step {stop}, the end of episode {episode}, with a checkpoint; continue with: {PROG} resume "
        f"{run_dir}"]
    assert_stopped_at(run_dir, stop, episode)


SWEEP = """\
env = "Pendulum-v1"
total_steps = 1_000_000
seeds = [0, 1]
root = "out"

[train]
checkpoint_every = 200
eval_every = 400
eval_episodes = 1

[arms.td3]
algo = "td3"
overrides = { hidden_sizes = [16], batch_size = 16, learning_starts = 200 }
"""


@pytest.mark.slow
def test_sigterm_to_a_local_sweep_stops_each_run_with_a_checkpoint_and_status_agrees(tmp_path, capsys):
    grid = tmp_path / "grid.toml"
    grid.write_text(SWEEP)
    run_dirs = [tmp_path / "out" / "td3" / f"seed{s}" for s in (0, 1)]
    with started(tmp_path / "sweep", "sweep", grid, "--workers", "2", "--no-progress") as proc:
        # both runs past a checkpoint, training in the workers: SIGTERM to the driver and its workers alike
        sigterm_mid_run(proc, run_dirs, group=True)
        assert proc.wait(timeout=120) == 143, (tmp_path / "sweep.err").read_text()
    lines = (tmp_path / "sweep.err").read_text().splitlines()
    assert main(["sweep", str(grid), "--status"]) == 0
    table = capsys.readouterr().out.splitlines()[1:]
    assert len(table) == 2, table
    for seed, (run_dir, row) in enumerate(zip(run_dirs, table)):
        arm, paired, seed_col, state, step = row.split()[:5]
        step = int(step.replace(",", ""))
        assert (arm, int(seed_col), state) == ("td3", seed, "stopped"), row  # "stopped": no worker holds it
        assert step % 200 == 0 and step > 200  # at an episode end, after the checkpoint it was waited past
        assert_stopped_at(run_dir, step, step // 200)
        assert f"td3 seed {seed}: stopped at step {step:,} ({run_dir})" in lines
    assert lines[0] == "stopping: 2 run(s) finish their episode and write a checkpoint (Ctrl-C or SIGTERM again " \
                       "stops at once)", lines
    assert lines[-1] == "continue with the same command", lines


# ---- two small words ------------------------------------------------------------
@pytest.fixture(scope="module")
def complete_run(tmp_path_factory) -> Path:
    run_dir = tmp_path_factory.mktemp("complete") / "run"
    train(DDPGConfig(hidden_sizes=(8,), batch_size=8, learning_starts=100),
          TrainConfig(env_id="Pendulum-v1", total_steps=400, eval_every=200, eval_episodes=2, checkpoint_every=200),
          run_dir, progress=False)
    return run_dir


def test_resume_of_a_complete_run_says_so_in_one_line_and_how_to_extend_it(complete_run, tmp_path, capsys):
    before = folder_bytes(complete_run)
    for extra in ([], ["--total-steps", "400"]):
        assert main(["resume", str(complete_run), "--no-progress", *extra]) == 0
        captured = capsys.readouterr()
        assert captured.err == f"{complete_run} is complete: trained to its total_steps, 400 steps; nothing to " \
                               f"resume (to train it further: {PROG} resume {complete_run} --total-steps N, " \
                               f"N > 400)\n"
        assert captured.out.startswith(f"{complete_run}: 400 steps in ")  # the summary, as before
    assert folder_bytes(complete_run) == before
    committed = tmp_path / "committed"  # a committed run keeps no checkpoint: it cannot be extended
    shutil.copytree(complete_run, committed)
    for name in ("checkpoint.pt", "checkpoint.prev.pt"):
        (committed / name).unlink(missing_ok=True)
    assert main(["resume", str(committed), "--no-progress"]) == 0
    assert capsys.readouterr().err.endswith("nothing to resume (it keeps no checkpoint, so it cannot be extended)\n")


def test_render_says_what_its_seed_is(complete_run, monkeypatch, capsys):
    import hw4lib.render

    seeds = evaluation_seeds(RunFolder(complete_run).train_config().seed, 3)
    result = {"seed": seeds[0], "return": -1234.56, "length": 200, "frames": 40, "fps": 25.0, "seconds": 1.0,
              "video": "hopper.mp4", "filmstrip": "hopper_filmstrip.png", "backend": "egl"}
    assert _render_line(result, 0, None, 2) == (
        f"start-state seed {seeds[0]} (the seed of episode 1 of every evaluation of the run), return -1234.6, "
        "length 200, frames 40, fps 25.0, seconds 1.0, video hopper.mp4, filmstrip hopper_filmstrip.png, "
        "backend egl")
    assert _render_line({**result, "seed": seeds[2]}, 2, None, 2).startswith(
        f"start-state seed {seeds[2]} (entry 3 of the run's evaluation seeds; its evaluations use the first 2), ")
    assert _render_line({**result, "seed": 7}, 0, 7, 2).startswith("start-state seed 7 (--seed 7), return ")
    assert _render_line({**result, "seed": 8}, 1, 7, 2).startswith("start-state seed 8 (--seed 7 + 1), return ")
    # the CLI's lines, one per episode, with the run's own number of evaluation episodes (2 here); no GL needed
    filmed = [{**result, "seed": s} for s in seeds]
    monkeypatch.setattr(hw4lib.render, "render_run", lambda *args, **kwargs: filmed)
    assert main(["render", str(complete_run), "--episodes", "3"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split(", return")[0] for line in lines] == [
        f"start-state seed {seeds[0]} (the seed of episode 1 of every evaluation of the run)",
        f"start-state seed {seeds[1]} (the seed of episode 2 of every evaluation of the run)",
        f"start-state seed {seeds[2]} (entry 3 of the run's evaluation seeds; its evaluations use the first 2)"]
