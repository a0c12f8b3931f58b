"""Execute the Hopper notebooks (02 DDPG, 03 TD3) headless on a smoke budget.

``HW4_TRAIN_STEPS=600`` makes each notebook train a tiny fresh run into
``build/notebook-runs/<algo>/`` instead of loading ``results/``, so the test
does not depend on what ``results/`` holds. A second pass points
``HW4_RESULTS`` at those runs and leaves ``HW4_TRAIN_STEPS`` unset: the
notebook must load them and train nothing.
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = ROOT / "notebooks"
NAMES = {"ddpg": "02_ddpg_hopper.ipynb", "td3": "03_td3_hopper.ipynb"}
SMOKE_STEPS = 600  # conftest.SMOKE_ENV


def execute(name: str, env: dict[str, str | None]) -> tuple[nbformat.NotebookNode, float]:
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    with pytest.MonkeyPatch.context() as mp:  # the kernel inherits this process's environment
        for key, value in env.items():
            if value is None:
                mp.delenv(key, raising=False)
            else:
                mp.setenv(key, value)
        mp.delenv("MPLBACKEND", raising=False)  # keep ipykernel's inline backend: figures become outputs
        start = time.perf_counter()
        NotebookClient(nb, timeout=600, kernel_name="python3",
                       resources={"metadata": {"path": str(NOTEBOOKS)}}).execute()
    return nb, time.perf_counter() - start


def outputs(nb: nbformat.NotebookNode) -> list[dict]:
    return [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]


def text(nb: nbformat.NotebookNode) -> str:
    return "".join(o.get("text", "") for o in outputs(nb) if o["output_type"] == "stream")


def check_executed(nb: nbformat.NotebookNode, algo: str, ablations: int = 0, intervals: int = 1) -> None:
    outs = outputs(nb)
    assert not [o for o in outs if o["output_type"] == "error"]
    pngs = [o for o in outs if "image/png" in o.get("data", {})]
    assert len(pngs) >= 3, f"expected two figures and a filmstrip, got {len(pngs)} PNG outputs"
    videos = [o for o in outs if "<video" in o.get("data", {}).get("text/html", "")]
    assert len(videos) == 1 and "image/png" in videos[0]["data"], "the video output must carry a PNG filmstrip too"
    latex = [o["data"]["text/latex"] for o in outs if "text/latex" in o.get("data", {})]
    # hyperparameters, results, critic bias, (TD3) the spread of late evaluations, one table per ablation arm,
    # then the interval estimates (TD3 beside DDPG runs: and the probability of improvement)
    spread = algo == "td3"
    assert len(latex) == 3 + spread + ablations + intervals and all(r"\begin{tabular}" in t for t in latex)
    assert r"final eval: IQM [95\% CI]" in latex[3 + spread + ablations]
    assert intervals == 1 or r"TD3 over DDPG" in latex[-1]
    assert "critic estimate" in latex[2] and "seeds whose final evaluation is below half of their best" in text(nb)
    assert not spread or "in the last 100,000 env steps of each run" in latex[3]
    assert "offscreen rendering backend:" in text(nb)


@pytest.fixture(scope="module")
def smoke(executed_notebooks) -> dict[str, tuple[nbformat.NotebookNode, float]]:
    """The session's smoke execution (conftest; DDPG runs before TD3, which compares with it)."""
    _, notebooks = executed_notebooks
    return {algo: notebooks[name] for algo, name in NAMES.items()}


@pytest.mark.slow
@pytest.mark.parametrize("algo", list(NAMES))
def test_notebook_trains_a_smoke_run_and_shows_figures_table_and_video(smoke, algo) -> None:
    nb, _ = smoke[algo]
    check_executed(nb, algo, intervals=2 if algo == "td3" else 1)  # TD3: DDPG's smoke run exists, so P(X > Y)
    out = text(nb)
    assert f"training {algo.upper()}: 1 seed(s) x {SMOKE_STEPS:,} steps" in out
    assert f"{SMOKE_STEPS}/{SMOKE_STEPS} steps" in out
    assert str(ROOT / "build" / "notebook-runs" / algo / "seed0") in out
    if algo == "td3":  # both smoke runs exist: the comparison figure is drawn
        assert "DDPG: 1 seed(s), final evaluation return" in out


@pytest.mark.slow
def test_td3_notebook_loads_results_without_training(smoke, tmp_path) -> None:
    results = tmp_path / "results"
    shutil.copytree(ROOT / "build" / "notebook-runs" / "td3", results / "td3")
    # an ablation arm: the smoke run's files under a config with one field changed (the notebook only
    # reads folders, so this checks that it finds the arm, names the change and pairs the seeds)
    arm = results / "ablations" / "td3-online"
    shutil.copytree(results / "td3", arm)
    config = json.loads((arm / "seed0" / "config.json").read_text())
    config["agent"]["behavior_actor"] = "online"
    (arm / "seed0" / "config.json").write_text(json.dumps(config))

    nb, _ = execute(NAMES["td3"], {"HW4_TRAIN_STEPS": None, "HW4_RESULTS": str(results)})
    check_executed(nb, "td3", ablations=1)
    out = text(nb)
    (table,) = [o["data"]["text/plain"] for o in outputs(nb) if "Ablation td3-online" in o.get("data", {}).get(
        "text/plain", "")]
    assert f"loaded 1 run(s) from {results / 'td3'}" in out
    assert "training TD3" not in out
    assert "| seed | reference (defaults) | behavior_actor=online | arm - reference |" in table
    assert table.count("| +0.0 |") == 2  # the same files in both arms: paired to zero (seed 0 and the mean)
    assert "ablations without runs here: learning_starts" in out and "hidden_sizes" in out
