"""Error paths: bad input is one ``UsageError`` (exit 2, one line); any other exception is a bug and keeps
its traceback; ``resume`` takes every flag ``training.resume`` does."""

import inspect
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from hw4lib import cli, training
from hw4lib.cli import main

ROOT = Path(__file__).resolve().parents[1]
SMALL = ["--env", "Pendulum-v1", "--total-steps", "400", "--learning-starts", "200", "--hidden-sizes", "16", "16",
         "--eval-every", "200", "--eval-episodes", "1", "--no-progress"]
BUG = "operands could not be broadcast together with shapes (256,1) (256,)"


@pytest.mark.slow
def test_a_value_error_from_inside_training_keeps_its_traceback(tmp_path):
    # a real process, as a user runs it: a broadcasting bug in the update must not read as bad input
    code = textwrap.dedent(f"""
        import sys
        from hw4lib import agents, cli

        def update(self, batch):
            raise ValueError({BUG!r})

        agents.DDPG.update = update
        sys.exit(cli.main(sys.argv[1:]))
    """)
    out = subprocess.run([sys.executable, "-c", code, "train", *SMALL, "--run-dir", str(tmp_path / "run")],
                         capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert out.returncode == 1, (out.returncode, out.stderr)  # Python's own exit for an uncaught exception
    assert "Traceback (most recent call last):" in out.stderr and f"ValueError: {BUG}" in out.stderr, out.stderr
    assert "in update" in out.stderr and not out.stderr.startswith("error: "), out.stderr


def test_a_value_error_from_a_command_propagates_from_main(monkeypatch):
    def bug(args):
        raise ValueError(BUG)

    monkeypatch.setitem(cli.COMMANDS, "summary", bug)
    with pytest.raises(ValueError, match="operands could not be broadcast"):
        main(["summary", "results"])


def test_a_usage_error_is_one_line_and_exit_2(monkeypatch, capsys):
    from hw4lib.errors import UsageError

    def bad(args):
        raise UsageError("--thing must be positive, got -1")

    monkeypatch.setitem(cli.COMMANDS, "summary", bad)
    assert main(["summary", "results"]) == 2
    assert capsys.readouterr().err == "error: --thing must be positive, got -1\n"


def _validations():
    from hw4lib import render, report, runs, sweep
    from hw4lib.config import TD3Config, TrainConfig, agent_config_for, from_dict
    from hw4lib.envs import make_env

    cases = {
        "config field": lambda: TD3Config(gamma=1.5),
        "train field": lambda: TrainConfig(total_steps=0),
        "unknown algorithm": lambda: agent_config_for("sac"),
        "unknown config key": lambda: from_dict(TrainConfig, {"steps": 1}),
        "env id": lambda: make_env("NoSuchEnv-v9"),
        "discrete env": lambda: make_env("CartPole-v1"),
        "run folder": lambda: runs.RunFolder(Path("/nonexistent/run")).train_config(),
        "sweep seeds": lambda: sweep.one_arm(TD3Config(), TrainConfig(), [0, 0], "runs/x"),
        "sweep file": lambda: sweep.load_sweep(Path("/nonexistent/grid.toml")),
        "render backend": lambda: render.probe_backend("vulkan"),
        "report.toml": lambda: report.read_settings(_bad_settings()),
    }
    if not training.torch.cuda.is_available():
        cases["device"] = lambda: training.resolve_device("cuda")
    return cases


def _bad_settings() -> Path:
    import tempfile

    path = Path(tempfile.mkdtemp()) / "report.toml"
    path.write_text("[nope]\nx = 1\n")
    return path


@pytest.mark.parametrize("case", list(_validations()))
def test_every_validation_raises_the_one_usage_error(case):
    from hw4lib.errors import UsageError

    with pytest.raises(UsageError):
        _validations()[case]()


def test_run_folder_and_sweep_file_errors_are_usage_errors_and_still_value_errors():
    from hw4lib import runs, sweep
    from hw4lib.errors import UsageError

    for cls in (runs.RunFolderError, sweep.SweepFileError):
        assert issubclass(cls, UsageError)
    assert issubclass(UsageError, ValueError)  # `except ValueError` around library calls keeps working


def test_resume_has_a_flag_for_every_setting_training_resume_takes(capsys):
    with pytest.raises(SystemExit):
        main(["resume", "--help"])
    text = capsys.readouterr().out
    for name in inspect.signature(training.resume).parameters:
        if name not in ("run_dir", "progress"):  # progress is --no-progress
            assert "--" + name.replace("_", "-") in text, name


def test_flush_denormals_is_a_boolean_flag_of_train_and_resume_switches_it_for_the_rest_of_the_run(tmp_path):
    import json

    run_dir = tmp_path / "run"
    assert main(["train", *SMALL, "--flush-denormals", "false", "--run-dir", str(run_dir)]) == 0
    config = json.loads((run_dir / "config.json").read_text())["train"]
    assert config["flush_denormals"] is False and config["total_steps"] == 400
    assert main(["resume", str(run_dir), "--total-steps", "600", "--flush-denormals", "true", "--no-progress"]) == 0
    config = json.loads((run_dir / "config.json").read_text())["train"]
    assert config["flush_denormals"] is True and config["total_steps"] == 600 and (run_dir / "final.pt").exists()
    extended = json.loads((run_dir / "metadata.json").read_text())["extended"]
    assert extended[-1]["flush_denormals"] is True and extended[-1]["from_step"] == 400
    with pytest.raises(SystemExit) as exit_info:  # argparse's own refusal, one line like every other
        main(["resume", str(run_dir), "--flush-denormals", "maybe"])
    assert exit_info.value.code == 2


RUN = Path(__file__).resolve().parents[1] / "results" / "td3" / "seed0"  # committed: read, never written
BAD_VALUES = {  # verb's argv -> its one line
    "evaluate --episodes 0": ["evaluate", str(RUN), "--episodes", "0"],
    "evaluate --seed -1": ["evaluate", str(RUN), "--seed", "-1"],
    "render --episodes -2": ["render", str(RUN), "--episodes", "-2"],
    "render --seed -1": ["render", str(RUN), "--seed", "-1"],
    "render --width 0": ["render", str(RUN), "--width", "0"],
    "render --height -5": ["render", str(RUN), "--height", "-5"],
    "render --fps 0": ["render", str(RUN), "--fps", "0"],
    "sweep --workers 0": ["sweep", "sweeps/reported.toml", "--workers", "0"],
    "sweep --seeds -1": ["sweep", "sweeps/reported.toml", "--seeds", "-1"],
    "sweep --total-steps 0": ["sweep", "sweeps/reported.toml", "--total-steps", "0"],
    "sweep --eval-every 0": ["sweep", "sweeps/reported.toml", "--eval-every", "0"],
    "sweep --eval-episodes 0": ["sweep", "sweeps/reported.toml", "--eval-episodes", "0"],
    "sweep --learning-starts -1": ["sweep", "sweeps/reported.toml", "--learning-starts", "-1"],
}
MESSAGES = {
    "evaluate --episodes 0": "--episodes must be a positive integer, got 0",
    "evaluate --seed -1": "--seed must be an integer >= 0 (a start state's seed), got -1",
    "render --episodes -2": "--episodes must be a positive integer, got -2",
    "render --seed -1": "--seed must be an integer >= 0 (a start state's seed), got -1",
    "render --width 0": "--width must be positive, got 0",
    "render --height -5": "--height must be positive, got -5",
    "render --fps 0": "--fps must be positive, got 0.0",
    "sweep --workers 0": "workers must be a positive integer, got 0",
    "sweep --seeds -1": "'seeds' must hold integers >= 0, got [-1]",
    "sweep --total-steps 0": "total_steps must be a positive integer, got 0",
    "sweep --eval-every 0": "eval_every must be a positive integer, got 0",
    "sweep --eval-episodes 0": "eval_episodes must be a positive integer, got 0",
    "sweep --learning-starts -1": "learning_starts must be an integer >= 0, got -1",
}


@pytest.mark.parametrize("case", list(BAD_VALUES))
def test_a_bad_flag_value_of_evaluate_render_or_sweep_is_one_line_exit_2_nothing_written(case, tmp_path, capsys,
                                                                                       monkeypatch):
    from tests.helpers import folder_bytes

    monkeypatch.chdir(Path(__file__).resolve().parents[1])
    before = folder_bytes(RUN)
    argv = BAD_VALUES[case] + (["--out", str(tmp_path / "v.mp4")] if case.startswith("render") else []) + (
        ["--root", str(tmp_path / "root"), "--no-progress"] if case.startswith("sweep") else [])
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and MESSAGES[case] in err, err
    assert list(tmp_path.iterdir()) == [] and folder_bytes(RUN) == before
