"""Live curves: training writes its scalars as TensorBoard events into the run folder's events/, each equal to the
CSVs' value at its step, none twice after a kill and a resume; switched off, none; asked for without the package,
refused in one line. TensorBoard's own reader reads them back (EventAccumulator, as `tensorboard --logdir` does)."""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest

from hw4lib import DDPGConfig, TrainConfig, train
from hw4lib.cli import main
from hw4lib.runs import RunFolder, load_run
from tests import helpers
from tests.helpers import assert_same_run, drive

TAGS = {"train/episode_return", "train/episode_length", "time/steps_per_second", "eval/mean_return",
        "eval/std_return", "update/critic_loss", "update/actor_loss", "update/mean_q"}
LEARNING_STARTS = 150  # tests/kill_driver.py's run: TD3, Pendulum-v1, 1400 steps, evaluations every 300


def event_reader():
    """TensorBoard's EventAccumulator; the test skips without the package, except under CI, which installs it."""
    try:
        from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    except ImportError:
        helpers.unavailable("tensorboard is not installed (pip install -e '.[tensorboard]')",
                            "it with requirements.txt")
    return EventAccumulator


def scalars(run_dir) -> dict[str, list[tuple[int, float]]]:
    """Every scalar of the run's events as TensorBoard shows it: (step, value) by tag, purges applied, none dropped."""
    reader = event_reader()(str(RunFolder(run_dir).events_dir()), size_guidance={"scalars": 0})
    reader.Reload()
    return {tag: [(e.step, e.value) for e in reader.Scalars(tag)] for tag in reader.Tags()["scalars"]}


def f32(values) -> list[float]:
    """What an event holds of a CSV value: TensorBoard's scalars are float32."""
    return [float(np.float32(v)) for v in values]


@pytest.mark.slow
def test_killed_after_its_first_checkpoint_and_resumed_every_scalar_equals_the_csvs_at_its_step_and_none_is_twice(
        tmp_path):
    event_reader()
    # checkpoints every 600 steps: SIGKILL halfway through writing the second, at step 1200; resume goes on from 600
    run_dir, env = tmp_path / "run", {"KILL_DRIVER_CHECKPOINT_EVERY": "600"}
    out = drive(run_dir, "train", "checkpoint-write", 2, env=env)  # the default switch: on, tensorboard installed
    assert out.returncode == -9, (out.returncode, out.stderr)  # really killed
    before = scalars(run_dir)  # the killed stretch's events past its checkpoint are on disk, to be purged
    assert before["train/episode_return"][-1][0] == 1200 and before["eval/mean_return"][-1][0] == 1200
    out = drive(run_dir, "resume", env=env)
    assert out.returncode == 0, out.stderr
    assert len(RunFolder(run_dir).event_files()) == 2  # one per stretch
    events, run = scalars(run_dir), load_run(run_dir)
    assert set(events) == TAGS
    for tag, points in events.items():
        steps = [step for step, _ in points]
        assert len(set(steps)) == len(steps), f"{tag}: a step twice: {steps}"
        assert steps == sorted(steps), tag
    episodes, evaluations = run.episodes, run.evaluations
    assert events["train/episode_return"] == list(zip(episodes["step"], f32(episodes["return"])))
    assert events["train/episode_length"] == list(zip(episodes["step"], f32(episodes["length"])))
    steps, walls = np.concatenate([[0], episodes["step"]]), np.concatenate([[0.0], episodes["wall_time"]])
    rates = [float(steps[i] - steps[i - 1]) / float(walls[i] - walls[i - 1]) for i in range(1, len(steps))]
    assert events["time/steps_per_second"] == list(zip(episodes["step"], f32(rates)))
    assert events["eval/mean_return"] == list(zip(evaluations["step"], f32(evaluations["mean_return"])))
    assert events["eval/std_return"] == list(zip(evaluations["step"], f32(evaluations["std_return"])))
    assert evaluations["step"][-1] == 1400 and len(evaluations["step"]) == 5
    # the losses and Q are in no CSV: one mean per training episode with updates, at its episodes.csv step
    updated = [int(s) for s in episodes["step"] if s > LEARNING_STARTS]
    for tag in ("update/critic_loss", "update/actor_loss", "update/mean_q"):
        assert [step for step, _ in events[tag]] == updated, tag
        assert all(math.isfinite(value) for _, value in events[tag]), tag


SMALL = ["--env", "Pendulum-v1", "--total-steps", "400", "--learning-starts", "200", "--hidden-sizes", "16",
         "--eval-every", "200", "--eval-episodes", "1", "--no-progress"]


def test_switched_off_no_event_file_is_written_and_on_the_numbers_are_the_same(tmp_path):
    off, on = tmp_path / "off", tmp_path / "on"
    assert main(["train", *SMALL, "--tensorboard", "off", "--run-dir", str(off)]) == 0
    assert main(["resume", str(off), "--total-steps", "600", "--tensorboard", "off", "--no-progress"]) == 0
    assert not RunFolder(off).events_dir().exists()
    event_reader()
    assert main(["train", *SMALL, "--tensorboard", "on", "--run-dir", str(on)]) == 0
    assert main(["resume", str(on), "--total-steps", "600", "--no-progress"]) == 0  # the default: auto, so on
    assert len(RunFolder(on).event_files()) == 2
    assert_same_run(off, on)  # writing events changes no number of the run
    assert main(["train", *SMALL, "--tensorboard", "on", "--run-dir", str(on), "--overwrite"]) == 0
    assert len(RunFolder(on).event_files()) == 1  # the run replaced, its curves too


def test_on_without_the_package_is_refused_in_one_line_and_auto_writes_none(tmp_path, monkeypatch, capsys):
    for name in ("tensorboard", "torch.utils.tensorboard"):  # as if not installed: importing them fails
        monkeypatch.setitem(sys.modules, name, None)
    refused = "error: --tensorboard on, but the tensorboard package is not installed here"
    run_dir = tmp_path / "run"
    for argv in (["train", *SMALL, "--run-dir", str(run_dir)], ["train", *SMALL, "--seeds", "0", "1", "--run-dir",
                                                                 str(run_dir)]):
        assert main([*argv, "--tensorboard", "on"]) == 2
        err = capsys.readouterr().err
        assert err.startswith(refused) and err.count("\n") == 1, err
        assert not run_dir.exists()  # nothing written
    assert main(["train", *SMALL, "--run-dir", str(run_dir)]) == 0  # auto: trains, without events
    assert not RunFolder(run_dir).events_dir().exists()
    before = {p.name: p.read_bytes() for p in run_dir.iterdir()}
    assert main(["resume", str(run_dir), "--total-steps", "600", "--tensorboard", "on", "--no-progress"]) == 2
    assert capsys.readouterr().err.startswith(refused)
    assert {p.name: p.read_bytes() for p in run_dir.iterdir()} == before
    with pytest.raises(ValueError, match="--tensorboard on, but the tensorboard package is not installed"):
        train(DDPGConfig(hidden_sizes=(8,), batch_size=8, learning_starts=10),
              TrainConfig(env_id="Pendulum-v1", total_steps=50), tmp_path / "python", tensorboard="on")
    assert not (tmp_path / "python").exists()
