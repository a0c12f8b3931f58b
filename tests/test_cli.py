"""The command line: a real run, and bad input refused in one line with nothing written."""

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from hw4lib import cli, load_run, machine, render, report, sweep, training
from hw4lib.config import TD3Config
from hw4lib.cli import main
from tests.helpers import folder_bytes

ROOT = Path(__file__).resolve().parents[1]
SMALL = ["--env", "Pendulum-v1", "--total-steps", "400", "--learning-starts", "200", "--hidden-sizes", "16", "16",
         "--eval-every", "200", "--eval-episodes", "1", "--no-progress"]


def files_under(path):
    return sorted(p.relative_to(path) for p in Path(path).rglob("*"))


@pytest.mark.slow
def test_train_then_evaluate_through_python_dash_m(tmp_path):
    run_dir = tmp_path / "smoke"
    out = subprocess.run([sys.executable, "-m", "hw4lib", "train", "--algo", "ddpg", *SMALL, "--run-dir", str(run_dir)],
                         capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "final evaluation" in out.stdout
    assert (run_dir / "final.pt").exists()
    out = subprocess.run([sys.executable, "-m", "hw4lib", "evaluate", str(run_dir), "--episodes", "1"],
                         capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "deterministic return over 1 episode(s)" in out.stdout
    # by default the run's own evaluation start states and threads: the logged final evaluation, exactly
    final = load_run(run_dir).evaluations["mean_return"][-1]
    assert f"episode(s): {final:.1f} ± 0.0" in out.stdout, (final, out.stdout)


def test_help_lists_every_config_field_with_its_default(capsys):
    from hw4lib.config import TD3Config, TrainConfig, field_help

    with pytest.raises(SystemExit):
        main(["train", "--help"])
    text = capsys.readouterr().out
    for cls in (TD3Config, TrainConfig):
        for name in field_help(cls):
            assert "--" + name.replace("_", "-") in text
    assert "(default: 0.99)" in text and "--env ENV_ID" in text


BAD_TRAIN = [
    (["--env", "NoSuchEnv-v9"], "NoSuchEnv"),
    (["--algo", "sac"], "invalid choice: 'sac'"),
    (["--env", "CartPole-v1"], "Discrete action space"),
    (["--env", "tests.fake_envs:Hw4Discrete-v0"], "Discrete action space"),
    (["--env", "tests.fake_envs:Hw4Unbounded-v0"], "unbounded action space"),
    (["--total-steps", "0"], "total_steps must be a positive integer, got 0"),
    (["--total-steps", "-5"], "total_steps must be a positive integer, got -5"),
    (["--gamma", "1.0"], "gamma must be in [0, 1), got 1.0"),
    (["--gamma", "-0.5"], "gamma must be in [0, 1), got -0.5"),
    (["--tau", "0"], "tau must be in (0, 1], got 0.0"),
    (["--tau", "1.5"], "tau must be in (0, 1], got 1.5"),
    (["--exploration-noise", "-0.1"], "exploration_noise must be a finite number >= 0, got -0.1"),
    (["--exploration-noise", "nan"], "exploration_noise must be a finite number >= 0, got nan"),
    (["--target-noise", "inf"], "target_noise must be a finite number >= 0, got inf"),
    (["--actor-lr", "-1"], "actor_lr must be a finite number > 0, got -1.0"),
    (["--critic-lr", "nan"], "critic_lr must be a finite number > 0, got nan"),
    (["--batch-size", "0"], "batch_size must be a positive integer, got 0"),
    (["--buffer-size", "-1"], "buffer_size must be a positive integer, got -1"),
    (["--hidden-sizes", "64", "0"], "each of hidden_sizes must be a positive integer, got 0"),
    (["--policy-delay", "0"], "policy_delay must be a positive integer, got 0"),
    (["--algo", "ddpg", "--policy-delay", "2"], "--policy-delay is a TD3 setting"),
    (["--batch-size", "x"], "invalid int value: 'x'"),
    (["--flush-denormals", "maybe"], "expected true or false, got 'maybe'"),
]


@pytest.mark.parametrize("args, message", BAD_TRAIN, ids=[" ".join(a) for a, _ in BAD_TRAIN])
def test_bad_train_input_one_line_exit_2_nothing_written(tmp_path, monkeypatch, capsys, args, message):
    monkeypatch.chdir(tmp_path)  # the default run folder would be created here
    with pytest.raises(SystemExit) as exit_info:
        raise SystemExit(main(["train", *args, "--no-progress"]))
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ") and message in err, err
    assert files_under(tmp_path) == []


def test_existing_run_refused_untouched_then_overwritten(tmp_path, capsys):
    run_dir = tmp_path / "run"
    assert main(["train", *SMALL, "--run-dir", str(run_dir)]) == 0
    before = folder_bytes(run_dir)
    assert main(["train", *SMALL, "--seed", "4", "--run-dir", str(run_dir)]) == 2
    err = capsys.readouterr().err
    assert "already holds a run" in err and err.count("\n") == 1
    assert folder_bytes(run_dir) == before
    assert main(["train", *SMALL, "--seed", "4", "--run-dir", str(run_dir), "--overwrite"]) == 0
    assert load_run(run_dir).train_config.seed == 4


def test_foreign_folder_is_never_used(tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("mine")
    for extra in ([], ["--overwrite"]):
        argv = ["train", *SMALL, "--run-dir", str(tmp_path), *extra]
        assert main(argv) == 2
        assert "holds no hw4lib run" in capsys.readouterr().err
    assert files_under(tmp_path) == [Path("notes.txt")]
    # a file where the run folder should be: refused, the file untouched
    assert main(["train", *SMALL, "--run-dir", str(tmp_path / "notes.txt"), "--overwrite"]) == 2
    assert "notes.txt exists and is not a folder" in capsys.readouterr().err
    assert (tmp_path / "notes.txt").read_text() == "mine"


@pytest.mark.parametrize("command", [["evaluate"], ["resume"], ["render", "--out", "x.mp4"]])
def test_missing_or_foreign_run_folder(tmp_path, monkeypatch, capsys, command):
    monkeypatch.chdir(tmp_path)
    assert main([command[0], str(tmp_path / "nope"), *command[1:]]) == 2
    assert "does not exist" in capsys.readouterr().err
    (tmp_path / "foreign").mkdir()
    (tmp_path / "foreign" / "config.json").write_text('{"something": "else"}')
    assert main([command[0], str(tmp_path / "foreign"), *command[1:]]) == 2
    err = capsys.readouterr().err
    assert "not an hw4lib run config" in err and err.count("\n") == 1
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["config.json", "foreign"]


@pytest.fixture(scope="module")
def two_seeds(tmp_path_factory) -> Path:
    """``train --seeds 0 1 --workers 2`` of SMALL, trained once: both sweep tests below start from this very
    command's output, each on its own copy (one local cluster's start-up and two trainings, not two of each)."""
    root = tmp_path_factory.mktemp("two-seeds") / "sweep"
    assert main(["train", *SMALL, "--seeds", "0", "1", "--workers", "2", "--run-dir", str(root)]) == 0
    return root


@pytest.mark.slow
def test_sweep_trains_each_seed_into_its_own_folder(two_seeds, tmp_path):
    root = tmp_path / "sweep"
    shutil.copytree(two_seeds, root)
    assert sorted(p.name for p in root.iterdir()) == ["seed0", "seed1"]
    runs = [load_run(root / f"seed{s}") for s in (0, 1)]
    assert [r.train_config.seed for r in runs] == [0, 1]
    assert all(r.metadata["status"] == "complete" for r in runs)
    # the same sweep again with --resume leaves finished seeds as they are
    before = (root / "seed0" / "episodes.csv").read_bytes()
    assert main(["train", *SMALL, "--seeds", "0", "1", "--resume", "--run-dir", str(root)]) == 0
    assert (root / "seed0" / "episodes.csv").read_bytes() == before


@pytest.mark.slow
def test_sweep_names_the_seed_it_could_not_train_in_one_line_and_trains_the_others(two_seeds, tmp_path, capsys):
    root = tmp_path / "sweep"
    shutil.copytree(two_seeds, root)
    capsys.readouterr()
    shutil.rmtree(root / "seed0")
    (root / "seed1" / "final.pt").unlink()  # seed 1 unfinished, with checkpoints nobody can read
    for name in ("checkpoint.pt", "checkpoint.prev.pt"):
        (root / "seed1" / name).write_bytes(b"not a checkpoint")
    assert main(["train", *SMALL, "--seeds", "0", "1", "--workers", "2", "--resume", "--run-dir", str(root)]) == 1
    err = capsys.readouterr().err.splitlines()  # --no-progress: a line as each run finishes, then the error
    assert err[0].startswith("td3 seed 0: complete") and len(err) == 2
    assert err[1].startswith("error: td3 seed 1: RunFolderError: no usable checkpoint in")
    assert (root / "seed0" / "final.pt").exists() and not (root / "seed1" / "final.pt").exists()


@pytest.mark.parametrize("cls", [render.RenderBackendError, training.NumericalError, sweep.SweepError,
                                 report.ReportBuildError], ids=lambda cls: cls.__name__)
def test_every_user_facing_error_is_one_line_and_exit_1_any_other_failure_keeps_its_traceback(cls, monkeypatch,
                                                                                              capsys):
    def fails(args):
        raise cls("what went wrong; what to do")

    monkeypatch.setitem(cli.COMMANDS, "summary", fails)
    assert main(["summary", "results"]) == 1
    assert capsys.readouterr().err == "error: what went wrong; what to do\n"

    def bug(args):
        raise RuntimeError("a bug")

    monkeypatch.setitem(cli.COMMANDS, "summary", bug)
    with pytest.raises(RuntimeError, match="a bug"):
        main(["summary", "results"])


def test_summary_prints_the_table_and_each_ablation_then_writes_the_figure(tmp_path, capsys):
    import json
    import shutil

    root = tmp_path / "results"
    assert main(["train", "--algo", "td3", *SMALL, "--run-dir", str(root / "td3" / "seed0")]) == 0
    arm = root / "ablations" / "td3-online" / "seed0"
    shutil.copytree(root / "td3" / "seed0", arm)
    config = json.loads((arm / "config.json").read_text())
    config["agent"]["behavior_actor"] = "online"
    (arm / "config.json").write_text(json.dumps(config))
    capsys.readouterr()
    figure = tmp_path / "figures" / "f.png"

    assert main(["summary", str(root), "--figure", str(figure)]) == 0
    out = capsys.readouterr().out
    assert "### td3 (1 seed, at step " in out and "| seed | final eval return, at step |" in out
    assert "Ablation td3-online" not in out  # no grid says what the arm is paired with
    grid = ('env = "Pendulum-v1"\ntotal_steps = 400\nseeds = [0]\nroot = "../.."\n[arms.td3]\nalgo = "td3"\n'
            '[arms.td3-online]\nalgo = "td3"\nfolder = "ablations/td3-online"\n'
            'overrides = { behavior_actor = "online" }\n')
    (arm.parent / "sweep-grid.toml").write_text(grid)  # the pairing, said as a sweep says it
    assert main(["summary", str(root), "--figure", str(figure)]) == 0
    out = capsys.readouterr().out
    assert "Ablation td3-online: mean of the last three deterministic evaluations up to step 400" in out
    assert "| mean ± std |" in out and out.count("| +0.0 |") == 2  # the same files on both sides: seed, mean
    assert figure.stat().st_size > 0 and sorted(p.name for p in root.iterdir()) == ["ablations", "td3"]
    assert main(["summary", str(root), "--at-step", "200", "--figure", str(figure)]) == 0
    out = capsys.readouterr().out
    assert "### td3 (1 seed, at step 200)" in out
    assert re.search(r"^\| 0 \| -?[0-9.]+ at 0\.2k \|", out, re.M)  # the cut run's last evaluation: step 200
    assert "Ablation td3-online: mean of the last three deterministic evaluations up to step 200," in out
    assert main(["summary", str(root), "--at-step", "500", "--figure", str(figure)]) == 0  # past the arm's end
    assert "Ablation" not in capsys.readouterr().out
    assert main(["summary", str(root), "--at-step", "100"]) == 2  # before any evaluation: one line, no traceback
    assert capsys.readouterr().err == (f"error: --at-step 100 is before the first evaluation of {root / 'td3' / 'seed0'}"
                                       " (step 200)\n")
    assert main(["summary", str(root), "--at-step", "0"]) == 2
    assert "--at-step must be a positive number" in capsys.readouterr().err
    assert main(["summary", str(tmp_path / "empty")]) == 2
    assert capsys.readouterr().err.startswith("error: no run folders under")


@pytest.mark.parametrize("flags, dtype, warned", [
    ({"avx512f", "avx2"}, "bfloat16", True),     # AVX-512 without bf16 units: about 4x slower
    ({"avx512f", "avx512_bf16"}, "bfloat16", False),
    ({"avx512f", "amx_bf16", "amx_tile"}, "bfloat16", False),
    ({"avx2"}, "float32", False),                # float32 is never slowed
    (None, "bfloat16", False),                   # no /proc/cpuinfo: nothing known, nothing said
], ids=["no-bf16-units", "avx512-bf16", "amx", "float32", "unknown"])
def test_bfloat16_is_warned_of_only_on_a_cpu_without_bf16_units(monkeypatch, flags, dtype, warned):
    monkeypatch.setattr(machine, "cpu_flags", lambda: flags)
    line = machine.bf16_warning(TD3Config(update_dtype=dtype), torch.device("cpu"))
    assert (line is not None) == warned, line
    if warned:
        assert line.startswith("warning: update_dtype=bfloat16 on a CPU without bfloat16 matrix units")
        assert "about 4x slower" in line and "amx_bf16 or avx512_bf16" in line


def test_train_says_the_bfloat16_warning_once_on_such_a_cpu(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(machine, "cpu_flags", lambda: {"avx512f", "avx2"})
    assert main(["train", *SMALL, "--update-dtype", "bfloat16", "--run-dir", str(tmp_path / "run")]) == 0
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if "bfloat16" in line]
    assert lines == [machine.bf16_warning(TD3Config(update_dtype="bfloat16"), torch.device("cpu"))], err


def test_cpu_flags_are_read_from_proc_cpuinfo():
    flags = machine.cpu_flags()
    if not Path("/proc/cpuinfo").exists():
        assert flags is None
    else:
        assert flags and ("fpu" in flags or "fp" in flags)  # x86 and ARM both list these
