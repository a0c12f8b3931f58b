"""The single-file submission .py: generated from hw4lib, readable, runnable without hw4lib."""

import ast
import base64
import json
import os
import re
import signal
import subprocess
import sys
import sysconfig
import time

import pytest

from hw4lib.bundle import bundle_source, module_order, write_bundle

BASE64_RUN = re.compile(r"[A-Za-z0-9+/=]{200,}")  # what an embedded blob looks like, wherever it sits


def test_modules_come_after_what_they_import():
    order = module_order()
    assert order.index("config") < order.index("agents") < order.index("training")
    assert order.index("buffer") < order.index("agents") and order.index("runs") < order.index("training")
    assert "report" not in order and "bundle" not in order


def test_bundle_has_no_package_imports_and_parses():
    source = bundle_source()
    tree = ast.parse(source)
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            assert node.level == 0 and not (node.module or "").startswith("hw4lib"), ast.unparse(node)
        if isinstance(node, ast.Import):
            assert all(not a.name.startswith("hw4lib") for a in node.names)
    assert source.count("from __future__ import annotations") == 1
    assert BASE64_RUN.search(source) is None  # no embedded blob anywhere: the modules' bodies, not the header
    assert max(len(line) for line in source.splitlines()) <= 120


def test_a_module_embedding_a_blob_is_refused(tmp_path):
    package = tmp_path / "pkg"
    package.mkdir()
    (package / "config.py").write_text('GAMMA = 0.99\n')
    blob = base64.b64encode(bytes(range(256)) * 2).decode()  # 684 characters, as a pickled model would be
    (package / "weights.py").write_text(f'"""Weights."""\n\nfrom .config import GAMMA\n\nWEIGHTS = "{blob}"\n')
    with pytest.raises(RuntimeError, match="hw4lib/weights.py line 5 holds a 684-character base64-like run"):
        bundle_source(package)
    (package / "weights.py").write_text(f'WEIGHTS = "{blob[:199]}"\n')  # shorter runs (hashes, ids) are fine
    assert "WEIGHTS" in bundle_source(package)


# ---- the file alone: every verb of its --help, its contents block -----------------------------------------
NAME = "hw4_submission.py"
PROG = f"python {NAME}"
# what the handout names, and the piece of the contents block it must sit on
HANDOUT_LABELS = {"ReplayBuffer": "replay buffer", "DDPG": "Algorithm 1", "DDPG.update": "Algorithm 1's update",
                  "DDPG.td_target": "Eq. 4", "TD3": "Algorithm 2", "TD3.target_action": "change 1",
                  "TD3.target_q": "Eq. 5", "TD3.actor_update_due": "change 3", "DDPG.actor_loss": "Eq. 6",
                  "_loop": "the loop"}
TINY = ["--learning-starts", "100", "--eval-every", "100", "--eval-episodes", "1", "--hidden-sizes", "16",
        "--batch-size", "32", "--checkpoint-every", "200", "--no-progress"]
TINY_SWEEP = """env = "Hopper-v5"
total_steps = 200
seeds = [0]
root = "sweep"

[train]
eval_every = 100
eval_episodes = 1

[arms.td3]
algo = "td3"
overrides = { hidden_sizes = [16], batch_size = 32, learning_starts = 100 }
"""


def alone_env() -> dict:
    """An environment where the third-party packages import but hw4lib cannot, in every process the file starts
    (with ``python -S``: no .pth file runs, so the editable install's finder is never installed; dask's worker
    processes inherit -S and PYTHONPATH)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON") and k != "MUJOCO_GL"}
    paths = dict.fromkeys(sysconfig.get_paths()[key] for key in ("purelib", "platlib"))
    return {**env, "PYTHONPATH": os.pathsep.join(paths)}


@pytest.fixture
def alone(tmp_path):
    """An empty folder holding only the written file, and ``run(*args)``: the file run there with hw4lib hidden
    (``background=True``: started, its output piped)."""
    folder = tmp_path / "grader"
    folder.mkdir()
    write_bundle(folder / NAME)

    def run(*args: str, background: bool = False) -> subprocess.CompletedProcess | subprocess.Popen:
        command = [sys.executable, "-S", NAME, *args]
        if background:
            # SIGINT as a terminal gives it, even where the suite runs in the background (`nohup make test &`),
            # whose children inherit SIGINT ignored
            return subprocess.Popen(command, cwd=folder, env=alone_env(), text=True, stdout=subprocess.PIPE,
                                    stderr=subprocess.PIPE,
                                    preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        return subprocess.run(command, cwd=folder, env=alone_env(), capture_output=True, text=True, timeout=300)

    probe = subprocess.run([sys.executable, "-S", "-c", "import hw4lib"], cwd=folder, env=alone_env(),
                           capture_output=True, text=True)
    assert probe.returncode != 0 and "No module named 'hw4lib'" in probe.stderr  # the hiding works
    return folder, run


def ok(out: subprocess.CompletedProcess) -> str:
    assert out.returncode == 0, out.stderr[-3000:]
    assert "python -m hw4lib" not in out.stdout + out.stderr
    return out.stdout


def listed_verbs(help_text: str) -> list[str]:
    return re.findall(r"^    ([a-z]+)\b", help_text, flags=re.MULTILINE)  # argparse's subcommand lines


@pytest.mark.slow
def test_every_verb_of_the_help_works_from_the_file_alone(alone):
    from hw4lib import render

    folder, run = alone
    help_text = ok(run("--help"))
    assert help_text.startswith(f"usage: {PROG} [-h] COMMAND ...")
    assert listed_verbs(help_text) == ["train", "sweep", "resume", "evaluate", "render", "summary"]  # no report

    # train, the default command (`python hw4_submission.py --env ...` means train), stopped by Ctrl-C after its
    # first episode: a checkpoint, and a hint that names the file; resume then takes it to its budget
    run_dir = "runs/td3-Pendulum-v1-seed0"
    records = folder / run_dir / "episodes.csv"
    proc = run("--env", "Pendulum-v1", "--total-steps", "1400", *TINY, background=True)
    deadline = time.monotonic() + 120
    while (not records.exists() or len(records.read_text().splitlines()) < 2) and proc.poll() is None:
        assert time.monotonic() < deadline, "train made no episode in 120 s"
        time.sleep(0.1)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err  # the documented status of a stop by Ctrl-C
    assert err.rstrip().endswith(f"with a checkpoint; continue with: {PROG} resume {run_dir}"), err
    assert json.loads((folder / run_dir / "metadata.json").read_text())["step"] < 1400
    assert f"{run_dir}: 1400 steps" in ok(run("resume", run_dir, "--no-progress"))
    assert (folder / run_dir / "final.pt").exists()

    assert "deterministic return over 2 episode(s)" in ok(run("evaluate", run_dir, "--episodes", "2"))

    (folder / "tiny.toml").write_text(TINY_SWEEP)  # sweep, Hopper for render's sake; summary of its folder
    assert "complete" in ok(run("sweep", "tiny.toml", "--workers", "1", "--no-progress"))
    summary = ok(run("summary", "sweep"))
    assert "### td3 (1 seed, at step " in summary and (folder / "build" / "summary" / "sweep.png").exists()

    out = run("render", "sweep/td3/seed0", "--out", "hopper.mp4", "--width", "64", "--height", "64")
    if out.returncode == 0 or os.environ.get("CI") or any(render.probe_backend(b) is None for b in render.BACKENDS):
        ok(out)  # CI installs the GL packages: there a backend that cannot render is a failure
        assert (folder / "hopper.mp4").stat().st_size > 0 and (folder / "hopper_filmstrip.png").exists()
    else:  # no GL on this machine: the verb still says why, in one line
        assert out.returncode == 1 and out.stderr.startswith("error: ") and out.stderr.count("\n") == 1, out.stderr


@pytest.mark.slow
def test_report_is_refused_by_a_file_that_names_itself_renamed(tmp_path):
    """`report` (the PDF needs the notebooks) is no verb of the file: one line naming the file, as it was saved."""
    script = write_bundle(tmp_path / "smith_hw4.py")
    out = subprocess.run([sys.executable, "-S", script.name, "report"], cwd=tmp_path, env=alone_env(),
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 2
    assert out.stderr == ("error: argument COMMAND: invalid choice: 'report' (choose from 'train', 'sweep', 'resume', "
                          "'evaluate', 'render', 'summary') (see python smith_hw4.py --help)\n")


def test_no_message_of_the_file_names_the_package():
    """Every string the file can print (not its docstrings) names the file, through PROG, never `python -m`."""
    tree = ast.parse(bundle_source())
    prose = {id(node.value) for node in ast.walk(tree) if isinstance(node, ast.Expr)
             and isinstance(node.value, ast.Constant) and isinstance(node.value.value, str)}
    printed = [node.value for node in ast.walk(tree) if isinstance(node, ast.Constant)
               and isinstance(node.value, str) and id(node) not in prose]
    assert [text for text in printed if "-m hw4lib" in text] == []


def test_the_contents_block_points_at_what_it_names(tmp_path):
    source = write_bundle(tmp_path / NAME).read_text()
    lines = source.splitlines()
    header = ast.get_docstring(ast.parse(source), clean=False)
    entries = re.findall(r"^ +(\d+)  (\S+)(.*)$", header, flags=re.MULTILINE)
    sections = [(int(n), name) for n, name, _ in entries if name.startswith("hw4lib/")]
    pieces = {name: (int(n), what) for n, name, what in entries if not name.startswith("hw4lib/")}
    assert [name for _, name in sections] == [f"hw4lib/{m}.py" for m in module_order()]  # every section, in order
    for n, name in sections:
        assert lines[n - 1].startswith(f"# ==== {name} ===="), (n, name, lines[n - 1])
    defined = {}  # line -> qualified name of every class, function and method
    for node in ast.parse(source).body:
        if isinstance(node, (ast.ClassDef, ast.FunctionDef)):
            defined[node.lineno] = node.name
            defined |= {item.lineno: f"{node.name}.{item.name}" for item in getattr(node, "body", [])
                        if isinstance(node, ast.ClassDef) and isinstance(item, ast.FunctionDef)}
    assert set(HANDOUT_LABELS) <= set(pieces)
    for name, (n, what) in pieces.items():
        assert defined.get(n) == name, (n, name, lines[n - 1])
        assert re.match(rf"\s*(def|class) {name.split('.')[-1]}\b", lines[n - 1])
        assert HANDOUT_LABELS.get(name, "") in what, (name, what)
    assert [n for n, _ in sections] == sorted(n for n, _ in sections)
