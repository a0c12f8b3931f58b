"""The handout's fallback env (2.1: "the continuous version of Lunar Lander"), end to end.

Needs the ``box2d`` extra (``pip install -e .[box2d]``; requirements.txt pins it, so ``make test`` has it).
A short TD3 run with small networks: the run folder must hold the episodes and the evaluations the
notebooks read, and the agent must have updated (the budget is past the warm-up).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
import torch

from hw4lib import TD3Config, TrainConfig, load_agent, load_run, train
from tests.helpers import require_module

ENV_ID = "LunarLanderContinuous-v3"
STEPS, WARM_UP, EVAL_EVERY, EVAL_EPISODES = 3000, 500, 1500, 2


@pytest.mark.slow
def test_td3_trains_and_evaluates_on_lunar_lander_continuous(tmp_path):
    require_module("Box2D")  # requirements.txt pins the box2d extra
    run_dir = tmp_path / "lunar"
    train(TD3Config(hidden_sizes=(32, 32), batch_size=32, learning_starts=WARM_UP),
          TrainConfig(env_id=ENV_ID, total_steps=STEPS, eval_every=EVAL_EVERY, eval_episodes=EVAL_EPISODES),
          run_dir, progress=False)

    config = json.loads((run_dir / "config.json").read_text())
    assert config["train"]["env_id"] == ENV_ID
    assert (config["env"]["obs_dim"], config["env"]["act_dim"]) == (8, 2)
    meta = json.loads((run_dir / "metadata.json").read_text())
    assert meta["status"] == "complete" and meta["step"] == STEPS

    run = load_run(run_dir)  # what the notebooks read
    ep = run.episodes
    assert len(ep["episode"]) >= 2 and ep["episode"].tolist() == list(range(1, len(ep["episode"]) + 1))
    assert np.all(np.diff(ep["step"]) == ep["length"][1:]) and ep["step"][0] == ep["length"][0]
    assert ep["step"][-1] <= STEPS and np.all((1 <= ep["length"]) & (ep["length"] <= 1000))
    assert np.all(np.isfinite(ep["return"]))

    ev = run.evaluations
    assert ev["step"].tolist() == [EVAL_EVERY, STEPS]
    assert all(len(r) == EVAL_EPISODES and np.all(np.isfinite(r)) for r in ev["returns"])
    assert np.allclose(ev["mean_return"], [np.mean(r) for r in ev["returns"]])

    # one update per env step after the warm-up; the trained actor acts inside the action box
    state = torch.load(run_dir / "checkpoint.pt", weights_only=True)
    assert state["agent"]["updates"] == STEPS - WARM_UP
    agent = load_agent(run_dir)
    action = agent.act(np.zeros(8, dtype=np.float32), explore=False)
    assert action.shape == (2,) and np.all(np.abs(action) <= 1.0)


@pytest.mark.slow
@pytest.mark.notebook
def test_td3_notebook_on_lunar_lander_trains_there_and_skips_the_video():
    """HW4_ENV is the notebooks' env parameter: Hopper's runs in results/ do not apply, so the notebook trains a
    smoke run into <HW4_BUILD>/notebook-runs/<env>/td3, shows its figures and tables, and says in one line that there
    is no video (MuJoCo envs only)."""
    require_module("Box2D")  # requirements.txt pins the box2d extra
    from tests.test_notebooks_hopper import NAMES, execute, markdown, outputs, text

    nb, _ = execute(NAMES["td3"], {"HW4_ENV": ENV_ID, "HW4_TRAIN_STEPS": "600", "HW4_TRAIN_SEEDS": None,
                                   "HW4_RESULTS": None})
    outs = outputs(nb)
    assert not [o for o in outs if o["output_type"] == "error"]
    out = text(nb)
    assert f"training TD3: 1 seed x 600 steps of {ENV_ID}" in out
    runs = Path(os.environ["HW4_BUILD"]) / "notebook-runs" / ENV_ID  # this test's own (conftest.own_build)
    assert f"| {runs / 'td3' / 'seed0'} | 0 | complete | 600/600 |" in markdown(nb)
    shown = text(nb, without="build-log")  # what the PDF shows; the build log says it again
    assert shown.count("no video") == 1 and f"no video: {ENV_ID} is not a MuJoCo env" in shown
    assert not [o for o in outs if "<video" in o.get("data", {}).get("text/html", "")]
    assert sum("image/png" in o.get("data", {}) for o in outs) >= 3  # training, evaluation, performance profile
    run = load_run(runs / "td3" / "seed0")
    assert run.train_config.env_id == ENV_ID and run.evaluations["step"].tolist() == [150, 300, 450, 600]
