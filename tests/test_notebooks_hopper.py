"""Execute the Hopper notebooks (02 DDPG, 03 TD3) headless on a smoke budget.

``HW4_TRAIN_STEPS=600`` makes each notebook train a tiny fresh run into
``build/notebook-runs/<algo>/`` instead of loading ``results/``, so the test
does not depend on what ``results/`` holds. A second pass points
``HW4_RESULTS`` at those runs and leaves ``HW4_TRAIN_STEPS`` unset: the
notebook must load them and train nothing.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import nbformat
import pytest

from tests.conftest import SMOKE_SEEDS
from tests.helpers import execute_notebook

ROOT = Path(__file__).resolve().parents[1]
NAMES = {"ddpg": "02_ddpg_hopper.ipynb", "td3": "03_td3_hopper.ipynb"}
SMOKE_STEPS = 600  # conftest.SMOKE_ENV


def execute(name: str, env: dict[str, str | None]) -> tuple[nbformat.NotebookNode, float]:
    """``name`` executed with ``env`` for its kernel, into the build folder of the test (or fixture) running it."""
    return execute_notebook(name, Path(os.environ["HW4_BUILD"]), env, timeout=600)


def outputs(nb: nbformat.NotebookNode, tag: str | None = None, *, without: str | None = None) -> list[dict]:
    """The code cells' outputs; ``tag``: only cells with it; ``without``: only cells without it."""
    def keep(cell) -> bool:
        tags = set(cell.get("metadata", {}).get("tags", []))
        return (tag is None or tag in tags) and (without is None or without not in tags)

    return [o for c in nb.cells if c.cell_type == "code" and keep(c) for o in c.get("outputs", [])]


def text(nb: nbformat.NotebookNode, tag: str | None = None, *, without: str | None = None) -> str:
    return "".join(o.get("text", "") for o in outputs(nb, tag, without=without) if o["output_type"] == "stream")


def markdown(nb: nbformat.NotebookNode) -> str:
    return "\n".join(o["data"]["text/markdown"] for o in outputs(nb) if "text/markdown" in o.get("data", {}))


def tables(outs: list[dict]) -> list[str]:
    return [o["data"]["text/latex"] for o in outs if r"\begin{tabular}" in o.get("data", {}).get("text/latex", "")]


def check_executed(nb: nbformat.NotebookNode, algo: str, ablations: int = 0, intervals: int = 1,
                   exploring: bool = False) -> None:
    outs = outputs(nb)
    assert not [o for o in outs if o["output_type"] == "error"]
    pngs = [o for o in outs if "image/png" in o.get("data", {})]
    # the training returns, the evaluations and the filmstrip; TD3: the performance profile, one per ablation
    expected = 3 + (algo == "td3") * (1 + ablations)
    assert len(pngs) == expected, f"expected {expected} PNG outputs, got {len(pngs)}"
    videos = [o for o in outs if "<video" in o.get("data", {}).get("text/html", "")]
    assert len(videos) == 1 and "image/png" in videos[0]["data"], "the video output must carry a PNG filmstrip too"
    (listing,) = [latex for o in outs if r"\begin{Verbatim}" in (latex := o.get("data", {}).get("text/latex", ""))]
    assert "def td_target(self, batch: Batch)" in listing and "breakanywhere=false" in listing
    # the answers (cells not tagged appendix): the config, the results per seed, the interval estimates (TD3
    # beside DDPG runs: and P(TD3 > DDPG)); the appendix: the run listing, the full config, the critic bias,
    # (TD3) the spread of late evaluations and one table per ablation arm
    main, log = tables(outputs(nb, without="appendix")), tables(outputs(nb, "appendix"))
    assert r"\texttt{gamma} & $\gamma$" in main[0] and "meaning" not in main[0]
    assert "best eval return, at step" in main[1]
    assert [t for t in main if r"final eval: IQM" in t and r"[interval]" in t]
    assert len([t for t in main if "TD3 over DDPG" in t]) == (intervals == 2)
    assert exploring == any("online - target" in t for t in main)  # which actor explores: only beside its arm
    assert "run folder" in log[0] and [t for t in log if "meaning" in t]
    assert [t for t in log if "critic estimate" in t] and not [t for t in main if "critic estimate" in t]
    # the last 100,000 steps of each run, or all of a shorter one
    assert (algo == "td3") == any(f"in the last {SMOKE_STEPS:,} env steps of each run" in t for t in log)
    assert len([t for t in log if "Ablation " in t]) == ablations
    assert "seeds whose final evaluation is below half of their best" in text(nb, "appendix")
    # plumbing only in the build log (outputs the PDF leaves out), never a path of this checkout
    log_text = text(nb, "build-log")
    assert "offscreen rendering backend:" in log_text and "notebook executed in" in log_text
    assert "backend" not in text(nb, without="build-log") and " s with the " not in text(nb, without="build-log")
    assert str(ROOT) not in json.dumps(outs)


@pytest.fixture(scope="module")
def smoke(executed_notebooks) -> dict[str, tuple[nbformat.NotebookNode, float]]:
    """The session's smoke execution (conftest; DDPG runs before TD3, which compares with it)."""
    _, notebooks = executed_notebooks
    return {algo: notebooks[name] for algo, name in NAMES.items()}


@pytest.mark.slow
@pytest.mark.parametrize("algo", list(NAMES))
def test_notebook_trains_a_smoke_run_and_shows_figures_table_and_video(executed_notebooks, smoke, algo) -> None:
    nb, _ = smoke[algo]
    runs = executed_notebooks[0] / "notebook-runs"  # the session's build folder (HW4_BUILD)
    check_executed(nb, algo, intervals=2 if algo == "td3" else 1)  # TD3: DDPG's smoke run exists, so P(X > Y)
    out = text(nb)
    seeds = int(SMOKE_SEEDS.get(NAMES[algo], "1"))  # DDPG two (a sweep), TD3 one
    assert f"training {algo.upper()}: {seeds} seed{'s' * (seeds > 1)} x {SMOKE_STEPS:,} steps" in out
    for seed in range(seeds):  # every run folder, complete
        assert f"| {runs / algo / f'seed{seed}'} | {seed} | complete | {SMOKE_STEPS}/{SMOKE_STEPS} |" in markdown(nb)
    if algo == "td3":  # DDPG's smoke runs exist: they are drawn and compared beside TD3's
        assert f"DDPG runs for the comparisons: 2 in {runs / 'ddpg'}" in out


@pytest.mark.slow
def test_td3_notebook_loads_results_without_training(executed_notebooks, tmp_path) -> None:
    results = tmp_path / "results"
    shutil.copytree(executed_notebooks[0] / "notebook-runs" / "td3", results / "td3")
    # an ablation arm: the smoke run's files under a config with one field changed (the notebook only
    # reads folders, so this checks that it finds the arm, names the change and pairs the seeds)
    arm = results / "ablations" / "td3-online"
    shutil.copytree(results / "td3", arm)
    for folder, actor in ((results / "td3", "target"), (arm, "online")):  # as in results/: target, then online
        config = json.loads((folder / "seed0" / "config.json").read_text())
        config["agent"]["behavior_actor"] = actor
        (folder / "seed0" / "config.json").write_text(json.dumps(config))
    (arm / "sweep-smoke.toml").write_text(  # the pairing, said as a sweep says it (grids.pairings)
        'env = "Hopper-v5"\ntotal_steps = 600\nseeds = [0]\nroot = "../.."\n[arms.td3]\nalgo = "td3"\n'
        'overrides = { behavior_actor = "target" }\n[arms.td3-online]\nalgo = "td3"\n'
        'folder = "ablations/td3-online"\noverrides = { behavior_actor = "online" }\npaired_with = "td3"\n')

    nb, _ = execute(NAMES["td3"], {"HW4_TRAIN_STEPS": None, "HW4_RESULTS": str(results)})
    check_executed(nb, "td3", ablations=1)  # the arm is short of 300,000 steps: no exploring-actor rule to read
    out = text(nb)
    (table,) = [o["data"]["text/plain"] for o in outputs(nb) if "Ablation td3-online" in o.get("data", {}).get(
        "text/plain", "")]
    assert f"loaded 1 run from {results / 'td3'}" in out
    assert "training TD3" not in out
    assert "| seed | td3 | behavior_actor=online | arm - reference |" in table
    assert table.count("| +0.0 |") == 2  # the same files in both arms: paired to zero (seed 0 and the mean)
    assert "ablations without runs here: learning_starts" in out and "hidden_sizes" in out
