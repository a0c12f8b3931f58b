"""A student's own runs: trained with the reported groups' settings (``sweep sweeps/reported.toml`` with a
budget of their own, as ``make train`` runs it), then the PDF built from them (``report --runs``, as
``make report RUNS=DIR``). Every fact the Hopper sections state must be the shown runs' facts, never the
committed reference runs': checked here at two settings, Hopper-v5 on a small budget with a warm-up,
evaluation interval and seed count that are not the defaults, and a second env, Pendulum-v1 (which truncates
every episode: the notebooks say there is no critic bias to measure)."""

from __future__ import annotations

import datetime
import json
import re
import shutil
from pathlib import Path

import nbformat
import pytest

from hw4lib.cli import main
from hw4lib.report import NOTEBOOKS, build_report
from hw4lib.runs import cpu_model
from tests.test_notebooks_hopper import text as notebook_text
from tests.test_report import NEEDS_TEX, pdf_text

ROOT = Path(__file__).resolve().parents[1]
REPORTED = ROOT / "sweeps" / "reported.toml"
# (env, steps, seeds, warm-up, evaluate every, episodes per evaluation): none of them the defaults
SETTINGS = {"hopper": ("Hopper-v5", 1_200, (3, 5), 400, 300, 2),
            "pendulum": ("Pendulum-v1", 600, (1,), 300, 200, 2)}


def squeeze(text: str) -> str:
    """Text without spaces, line breaks and hyphens: a sentence found in a PDF however LaTeX broke it."""
    return re.sub(r"[\s\-‐]+", "", text)


def train_own(root: Path, env: str, steps: int, seeds: tuple[int, ...], warmup: int, every: int,
              episodes: int) -> None:
    args = ["sweep", str(REPORTED), "--root", str(root), "--env", env, "--total-steps", str(steps), "--seeds",
            *map(str, seeds), "--learning-starts", str(warmup), "--eval-every", str(every), "--eval-episodes",
            str(episodes), "--workers", "2", "--no-progress"]
    assert main(args) == 0


def sections(text: str) -> str:
    """The Hopper sections of the PDF's text: from 2.1 to the survey (the answers, not the appendix)."""
    body = text[text.index("Appendix", text.index("Contents")):]  # after the table of contents
    return body[body.index("2.1 Environment"):body.index("3 Survey")]


def check_pdf(text: str, root: Path, key: str) -> None:
    """Everything the PDF says about the runs is what their folders hold."""
    env, steps, seeds, warmup, every, episodes = SETTINGS[key]
    answers, flat = sections(text), squeeze(text)
    configs = {algo: [json.loads((root / algo / f"seed{s}" / "config.json").read_text()) for s in seeds]
               for algo in ("td3", "ddpg")}
    assert {c["train"]["total_steps"] for cs in configs.values() for c in cs} == {steps}
    seed_text = f"seed {seeds[0]}" if len(seeds) == 1 else f"seeds {seeds[0]} and {seeds[1]}"
    runs_text = "1 run" if len(seeds) == 1 else f"{len(seeds)} runs"
    for algo, name in (("td3", "TD3"), ("ddpg", "DDPG")):
        warm = {c["agent"]["learning_starts"] for c in configs[algo]}
        assert warm == {warmup}
        said = (f"{name}: {runs_text} ({seed_text}) of {steps:,} env steps on {env}, the first {warmup:,} of them "
                f"uniform-random warm-up")
        assert squeeze(said) in flat, said
    assert squeeze(f"Every run was trained to a budget of {steps:,} steps.") in flat
    # the section titles name the env
    for title in (f"2.1 Environment: {env}", f"2.2 DDPG on {env}", f"2.3 TD3 on {env}"):
        assert squeeze(title) in flat, title
    # the evaluation protocol is the runs'; no evaluation interval but theirs
    assert squeeze(f"Every {every:,} env steps the training loop runs the deterministic policy") in flat
    assert squeeze(f"for {episodes} episodes on a separate env") in flat
    intervals = set(re.findall(r"[Ee]very\s+([\d,]+)\s+env\s+steps", text))
    assert intervals == {f"{every:,}"}, intervals
    # whose runs these are: trained by this checkout, on the date and CPU their metadata records
    started = {json.loads((root / a / f"seed{s}" / "metadata.json").read_text())["started"][:10]
               for a in ("td3", "ddpg") for s in seeds}
    assert started == {datetime.date.today().isoformat()}
    assert squeeze(f"The runs shown are not the committed reference runs: {2 * len(seeds)} runs of DDPG and TD3 "
                   "trained in") in flat
    assert squeeze(f"started {started.pop()} on {cpu_model()}") in flat
    # none of the reference runs' facts, no passage about runs that are not there, no raw values
    for stale in ("400,000", "300,000 steps per seed", "extended to", "committed reference runs in", "no arm",
                  "no peer", "ablations without runs", "Which actor explores", "Against a peer", "Box(", "[]",
                  "Every 5,000", "for 10 episodes"):
        assert stale not in text, stale
    if env != "Hopper-v5":  # the TD3 paper's points and the handout's 1,500 mark are Hopper's
        for hopper in ("Hopper", "black diamonds", "2410", "end at or above", "1500 (the handout"):
            assert hopper not in answers, hopper
        for hopper in ("≥ 1500", "≥ 2500", "far too few for Hopper"):  # nor in the appendix's tables and notes
            assert hopper not in text, hopper
    else:  # Hopper, but not the paper's protocol (every 5,000 steps, 10 episodes): no paper points either
        assert "black diamonds" not in answers and "2410" not in answers


@NEEDS_TEX
@pytest.mark.slow
@pytest.mark.parametrize("key", list(SETTINGS))
def test_the_pdf_built_from_own_runs_states_their_facts_not_the_reference_runs(tmp_path, monkeypatch, notebook_01,
                                                                             key):
    root = tmp_path / "my-runs"
    train_own(root, *SETTINGS[key])
    out = tmp_path / "build"
    # Problem 1 reads no runs: its notebook as the session executed it (conftest); 02 and 03 run on these runs
    first = NOTEBOOKS[0]
    (out / "executed").mkdir(parents=True)
    shutil.copyfile(notebook_01[0] / "executed" / first, out / "executed" / first)
    monkeypatch.delenv("HW4_TRAIN_STEPS", raising=False)
    result = build_report(out, tmp_path / "report.toml", execute=False, runs=root, progress=False)
    text = pdf_text(result.pdf)
    check_pdf(text, root, key)
    if key == "pendulum":  # two evaluations after the warm-up: the numbers are shown, and said to be too short
        assert squeeze("fewer than three evaluations after the warm-up: too short to tell anything") in squeeze(text)
        for name in NOTEBOOKS[1:]:  # Pendulum truncates every episode at 200 steps: no return to set a bias against
            said = notebook_text(nbformat.read(out / "executed" / name, as_version=4))
            assert "no critic bias here: every episode of Pendulum-v1 measured was truncated" in said, name
    else:
        assert "too short to tell" not in text and "never updated" not in text


def test_own_runs_never_go_into_the_committed_results(capsys):
    """`make train RUNS=results/mine` (``sweep --root results/mine``) is refused before anything runs."""
    assert main(["sweep", str(REPORTED), "--root", str(ROOT / "results" / "mine"), "--total-steps", "20000"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "the committed reference runs' folder" in err, err
    assert not (ROOT / "results" / "mine").exists()


@pytest.mark.parametrize("argv, flags", [
    (["train", "--env", "Pendulum-v1", "--total-steps", "3000"], ("--total-steps 3,000", "--learning-starts 10,000")),
    (["train", "--env", "Pendulum-v1", "--total-steps", "500", "--learning-starts", "500", "--seeds", "0", "1"],
     ("--total-steps 500", "--learning-starts 500")),
    (["sweep", str(REPORTED), "--total-steps", "3000"], ("--total-steps 3,000", "--learning-starts 10,000")),
])
def test_a_budget_that_is_all_warm_up_is_one_line_exit_2_nothing_written(tmp_path, capsys, argv, flags):
    folder = tmp_path / "runs"
    assert main([*argv, "--run-dir" if argv[0] == "train" else "--root", str(folder)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and all(flag in err for flag in flags), err
    assert "no update would run" in err
    assert not folder.exists()


@pytest.mark.parametrize("environ, message", [
    ({"HW4_TRAIN_STEPS": "3000", "HW4_LEARNING_STARTS": "3000"}, "HW4_TRAIN_STEPS=3000 is not above "
                                                                 "HW4_LEARNING_STARTS=3000"),
    ({"HW4_TRAIN_STEPS": "many"}, "HW4_TRAIN_STEPS='many': expected an integer"),
])
def test_the_notebooks_budget_switch_refuses_a_budget_that_cannot_update(tmp_path, capsys, monkeypatch,
                                                                         environ, message):
    for name, value in environ.items():
        monkeypatch.setenv(name, value)
    out = tmp_path / "build"
    assert main(["report", "--out-dir", str(out)]) == 2  # before any notebook runs
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert not out.exists()


@pytest.mark.parametrize("steps, warmup", [(2_000, 400), (3_000, 600), (50_000, 10_000), (300_000, 10_000)])
def test_the_notebooks_budget_switch_scales_the_warm_up_so_any_budget_of_2000_steps_updates(monkeypatch, steps,
                                                                                             warmup):
    from hw4lib.notebook import own_budget

    monkeypatch.setenv("HW4_TRAIN_STEPS", str(steps))
    monkeypatch.delenv("HW4_LEARNING_STARTS", raising=False)
    budget = own_budget()
    assert (budget.steps, budget.learning_starts, budget.seeds) == (steps, warmup, 1)
    assert budget.steps - budget.learning_starts >= 1_600  # updates


def test_the_reported_groups_settings_are_those_of_the_committed_runs():
    """sweeps/reported.toml is the one source of the reported groups' settings: the committed runs in
    results/td3 and results/ddpg were trained with exactly its arms (seed and budget aside)."""
    from hw4lib.config import differences
    from hw4lib.grids import load_sweep
    from hw4lib.runs import load_runs

    grid = load_sweep(REPORTED)
    assert grid.arms[0].folder.parent == (ROOT / "runs").resolve()  # never results/
    for arm in grid.arms:
        runs = load_runs(ROOT / "results" / arm.name)
        assert len(runs) == 10
        for run in runs:
            assert differences(arm.agent_config, run.agent_config) == {}, run.run_dir
            train = differences(grid.train_config, run.train_config)
            assert set(train) <= {"seed", "total_steps"}, (run.run_dir, train)


def test_the_reported_file_states_every_setting_and_the_protocol_of_protocol_py():
    """sweeps/reported.toml leans on no library default: every setting of each arm and of the loop is written in
    it, and its env, budget and evaluation protocol are hw4lib/protocol.py's (which TrainConfig's defaults are)."""
    import tomllib
    from dataclasses import fields

    from hw4lib import protocol
    from hw4lib.config import AGENT_CONFIGS, TrainConfig

    data = tomllib.loads(REPORTED.read_text())
    assert (data["env"], data["total_steps"]) == (protocol.ENV_ID, protocol.TOTAL_STEPS)
    assert (data["train"]["eval_every"], data["train"]["eval_episodes"]) == (protocol.EVAL_EVERY,
                                                                              protocol.EVAL_EPISODES)
    train_fields = {f.name for f in fields(TrainConfig)} - {"env_id", "total_steps", "seed", "device"}
    assert set(data["train"]) == train_fields
    assert (TrainConfig().env_id, TrainConfig().total_steps, TrainConfig().eval_every,
            TrainConfig().eval_episodes) == (protocol.ENV_ID, protocol.TOTAL_STEPS, protocol.EVAL_EVERY,
                                             protocol.EVAL_EPISODES)
    for name, arm in data["arms"].items():
        settings = {f.name for f in fields(AGENT_CONFIGS[arm["algo"]]) if f.compare}  # the route aside
        assert set(arm["overrides"]) == settings, (name, settings ^ set(arm["overrides"]))

