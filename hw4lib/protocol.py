"""The protocol of the reported runs and the handout's facts, each stated once: the env and budget, how the
runs are evaluated, the goal line, the TD3 paper's reference points, and where the committed runs lie.

``TrainConfig``'s defaults are these, ``sweeps/reported.toml`` states them for ``make train`` (and every
other setting of the reported runs; tests/test_seams.py holds the file, these values and the committed runs
to one another), and the notebooks, tables and figures take them from here. The facts of Hopper apply only
beside runs of ``ENV_ID``.
"""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]  # the checkout (its results/, sweeps/, build/)
RESULTS = ROOT / "results"                  # the committed reference runs
REPORTED = ROOT / "sweeps" / "reported.toml"  # the reported groups' settings, declared once

ENV_ID = "Hopper-v5"     # the handout's env
TOTAL_STEPS = 300_000    # the TD3 paper's budget for Hopper, the one the results are reported at
EVAL_EVERY = 5_000       # a deterministic evaluation every this many env steps, as the TD3 paper
EVAL_EPISODES = 10       # of this many episodes each, as the TD3 paper

GOAL = 1500              # the handout (2.3): "final episodic return ... 1500 or higher"


def goal_for(env_id: str) -> float | None:
    """The return to reach beside runs of ``env_id``: the handout's ``GOAL`` for Hopper, none for another env."""
    return GOAL if env_id == ENV_ID else None


# the appendix's spread of late evaluations: how often a run's evaluations in its last SPREAD_LAST_STEPS steps
# reach SPREAD_THRESHOLD, a trained hopper's return (the TD3 paper's runs end near 2,400-3,400)
SPREAD_THRESHOLD = 2500.0
SPREAD_LAST_STEPS = 100_000
# the critics' bias: states within VALUE_BIAS_MARGIN steps of a time limit are left out, since the critic
# rightly counts rewards past it; measured over the first VALUE_BIAS_EPISODES evaluation episodes
VALUE_BIAS_MARGIN = 500
VALUE_BIAS_EPISODES = 3

TD3_PAPER_HOPPER: tuple[tuple[int, float, float | None], ...] = (
    (100_000, 659.0, 752.0),
    (200_000, 2441.0, 746.0),
    (300_000, 2410.0, 900.0),
    (500_000, 2933.0, None),
    (1_000_000, 3391.0, None),
)
"""(env steps, mean return, std or None): TD3 on Hopper in Fujimoto et al. (2018), 10 seeds, deterministic
evaluation every ``EVAL_EVERY`` steps of ``EVAL_EPISODES`` episodes."""
