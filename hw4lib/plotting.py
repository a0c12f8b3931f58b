"""Figures for handout Section 2 (2.2 DDPG, 2.3 TD3), drawn from run folders and ``analysis`` results.

* ``plot_training_returns``: the handout's figure, the return of the *training* episodes (with
  exploration noise) against the episode number, one thin line per seed, a smoothed mean in bold;
* ``plot_evaluations``: the deterministic evaluation return μ(s; θ) against env steps, the mean over
  seeds with a 95% bootstrap band (the range under five seeds), a mark where the number of seeds
  changes, and beside TD3 runs the TD3 paper's Hopper numbers (Fujimoto et al. 2018);
* ``compare_algorithms``: DDPG and TD3 on the same axes;
* ``plot_performance_profile``: the fraction of runs above each return;
* ``plot_ablation``: an arm against the reference runs (``grouping.ablations``).

Each takes an optional ``ax``, draws on it (or on a new figure) and returns the Axes
(``compare_algorithms`` the Figure); none calls ``plt.show()``, so a notebook shows each figure once.
Nothing here computes a statistic or runs a policy.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np

from .analysis import BAND_RESAMPLES, MIN_RUNS_FOR_CI, Ablation, evaluation_summary, mean_over_seeds, moving_average, \
    performance_profile, require_runs
from .protocol import EVAL_EPISODES, EVAL_EVERY, TD3_PAPER_HOPPER
from .runs import Run

if TYPE_CHECKING:  # the annotations' types; matplotlib itself is imported on first use (_pyplot)
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure
from .tables import count

PAPER_PROTOCOL = {"eval_every": EVAL_EVERY, "eval_episodes": EVAL_EPISODES}  # how the TD3 paper evaluated


def paper_protocol(runs: Sequence[Run]) -> bool:
    """Whether the TD3 paper's Hopper points can stand beside ``runs``: Hopper, evaluated as the paper did."""
    return bool(runs) and all(run.train_config.env_id.startswith("Hopper-") and all(
        getattr(run.train_config, k) == v for k, v in PAPER_PROTOCOL.items()) for run in runs)


_REFERENCE_GID = "td3-paper-reference"
_EVAL_MEAN_GID = "evaluation-mean"


def _algo_name(runs: Sequence[Run]) -> str:
    names = sorted({r.algo.upper() for r in runs})
    return "/".join(names) if names else "?"


def _pyplot():
    """matplotlib.pyplot, imported on first use: it takes 0.25 s, which every CLI verb would pay at start
    otherwise (only ``summary --figure`` and the notebooks draw)."""
    import matplotlib.pyplot as plt

    return plt


def _axes(ax: Axes | None, figsize: tuple[float, float] = (7.5, 4.8)) -> Axes:
    if ax is not None:
        return ax
    _, ax = _pyplot().subplots(figsize=figsize, layout="constrained")
    return ax


def plot_training_returns(runs: Sequence[Run], ax: Axes | None = None, smooth: int = 20, *,
                          color: str | None = None, label: str | None = None, seeds: bool = True) -> Axes:
    """The handout's figure: training episodic return against episode number.

    Each seed is a thin line (``seeds=False`` leaves them out); the bold line
    is the mean over the seeds that reach each episode index (seeds finish
    different numbers of episodes in the same steps), then a trailing moving
    average over ``smooth`` episodes. Returns include exploration noise.
    """
    require_runs(runs)
    ax = _axes(ax)
    color = color or "C0"
    name = label or _algo_name(runs)
    if seeds:
        for k, run in enumerate(runs):
            ax.plot(run.episodes["episode"], run.episodes["return"], lw=0.6, alpha=0.35, color=color,
                    label=f"{name}: each seed" if k == 0 else "_nolegend_", gid=f"seed-{run.train_config.seed}")
    mean, reached = mean_over_seeds([run.episodes["return"] for run in runs])
    episodes = np.arange(1, len(mean) + 1)
    fewer = np.flatnonzero(reached < len(runs))  # past the episode count of the seed with the fewest episodes
    after = f" (fewer after episode {int(episodes[fewer[0]]) - 1:,})" if fewer.size and len(runs) > 1 else ""
    ax.plot(episodes, moving_average(mean, smooth), lw=2.2, color=color, gid="mean",
            label=f"{name}: mean of {count(len(runs), 'seed')}{after}")
    if after:
        ax.axvline(episodes[fewer[0]] - 1, color=color, ls=":", lw=1.0, gid="seed-count-change", label="_nolegend_")
    ax.set_xlabel("episode")
    ax.set_ylabel("episodic return (training, with exploration noise)")
    env = runs[0].train_config.env_id
    if not ax.get_title():
        ax.set_title(f"{name} on {env}: training episodes")
    ax.grid(alpha=0.3)
    window = f", then a {smooth}-episode moving average" if smooth > 1 else ""
    ax.legend(fontsize="small", loc="upper left", title_fontsize="small",
              title=f"episode i: the mean over the seeds that reach it{window}")
    return ax


def _draw_reference(ax: Axes, x_max: float) -> None:
    """(Re)draw the TD3 paper's points up to ``x_max``; a second call replaces the first's."""
    for container in [c for c in ax.containers if getattr(c, "hw4lib_reference", False)]:
        container.remove()
    for line in [line for line in ax.lines if line.get_gid() == _REFERENCE_GID]:
        line.remove()
    points = [p for p in TD3_PAPER_HOPPER if p[0] <= x_max]
    if not points:  # say so rather than leave the reader looking for it
        first = TD3_PAPER_HOPPER[0][0]
        ax.plot([], [], "D", color="black", gid=_REFERENCE_GID,
                label=f"TD3 paper's TD3 on Hopper: first point at {first:,} steps, beyond this x range")
        return
    steps = np.array([p[0] for p in points], dtype=float)
    means = np.array([p[1] for p in points])
    errors = np.array([p[2] if p[2] is not None else 0.0 for p in points])
    container = ax.errorbar(steps, means, yerr=errors, fmt="D", color="black", ms=6, capsize=4, lw=1.2, zorder=5,
                            label="TD3 paper's TD3 on Hopper (Fujimoto et al. 2018): mean ± std of 10 seeds")
    container.hw4lib_reference = True
    container.lines[0].set_gid(_REFERENCE_GID)


def _steps_label(x: float, _pos: int | None = None) -> str:
    if abs(x) >= 1_000_000:
        return f"{x / 1e6:g}M"
    return f"{x / 1e3:g}k" if abs(x) >= 1000 else f"{x:g}"


def _seed_counts(steps: np.ndarray, seeds: np.ndarray) -> list[tuple[float, int]]:
    """(first step, seeds) of each stretch of the curve with one number of seeds."""
    return [(float(steps[i]), int(seeds[i])) for i in range(len(seeds)) if i == 0 or seeds[i] != seeds[i - 1]]


def _band_label(seeds: np.ndarray, confidence: float) -> str:
    ci, few = bool((seeds >= MIN_RUNS_FOR_CI).any()), bool(((seeds > 1) & (seeds < MIN_RUNS_FOR_CI)).any())
    if ci and few:
        return f"{confidence:.0%} bootstrap CI over seeds (their range where under {MIN_RUNS_FOR_CI})"
    return f"{confidence:.0%} bootstrap CI over seeds" if ci else "range over seeds"


def _legend_below(ax: Axes) -> None:
    """Under the axes, in two columns: the curves rise into every corner of the plot."""
    ax.legend(fontsize="small", loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=2, frameon=False)


def plot_evaluations(runs: Sequence[Run], ax: Axes | None = None, label: str | None = None,
                     reference: bool = True, *, color: str | None = None, confidence: float = 0.95,
                     n_resamples: int = BAND_RESAMPLES, seed: int = 0) -> Axes:
    """Deterministic evaluation return against env steps: the mean over seeds and a band, the
    ``confidence`` bootstrap interval over seeds (their range where fewer than five have the step).

    Each step averages the seeds that have it (a shorter run drops out at its end); where the number
    of seeds changes, a dotted line marks it and the legend says how many. Call it again on the same
    ``ax`` for another group: each call takes the next color. ``reference`` marks the TD3 paper's
    Hopper numbers within the x range, beside TD3 runs of Hopper evaluated by the paper's protocol only
    (``paper_protocol``; the points are TD3's).
    """
    require_runs(runs)
    ax = _axes(ax)
    summary = evaluation_summary(runs, confidence=confidence, n_resamples=n_resamples, seed=seed)
    previous = [line for line in ax.lines if line.get_gid() == _EVAL_MEAN_GID]
    color = color or f"C{len(previous)}"
    name = label or _algo_name(runs)
    episodes = runs[0].train_config.eval_episodes
    counts = _seed_counts(summary["step"], summary["seeds"])
    seeds = count(len(runs), "seed") if len(counts) <= 1 else ", ".join(
        f"{n} from {_steps_label(step)}" if i else count(n, "seed") for i, (step, n) in enumerate(counts))
    ax.plot(summary["step"], summary["mean"], color=color, lw=2.0, marker="o" if len(summary["step"]) < 3 else None,
            gid=_EVAL_MEAN_GID, label=f"{name}: mean of {seeds}")
    if (summary["seeds"] > 1).any():  # one seed has no spread to band
        ax.fill_between(summary["step"], summary["low"], summary["high"], color=color, alpha=0.2, lw=0,
                        label=f"{name}: {_band_label(summary['seeds'], confidence)}")
    for step, _ in counts[1:]:  # where seeds drop out (runs that end earlier) or join
        ax.axvline(step, color=color, ls=":", lw=1.0, gid="seed-count-change", label="_nolegend_")
    if (reference and _algo_name(runs) == "TD3" and paper_protocol(runs)) or any(
            line.get_gid() == _REFERENCE_GID for line in ax.lines):
        x_max = max(float(np.max(line.get_xdata())) for line in ax.lines if line.get_gid() == _EVAL_MEAN_GID
                    and len(line.get_xdata()))
        _draw_reference(ax, x_max)
    ax.set_xlabel("environment steps")
    ax.xaxis.set_major_formatter(_pyplot().FuncFormatter(_steps_label))
    ax.set_ylabel(f"evaluation return\n(μ(s; θ), mean of {episodes} episodes)")
    if not ax.get_title():
        ax.set_title(f"{name} on {runs[0].train_config.env_id}: deterministic evaluation")
    ax.grid(alpha=0.3)
    _legend_below(ax)
    return ax


def compare_algorithms(groups: Mapping[str, Sequence[Run]], *, reference: bool = True, smooth: int = 20) -> Figure:
    """DDPG and TD3 (or any labelled groups of runs) side by side: deterministic
    evaluation against steps (left) and the smoothed training return against
    episodes (right), one color per group."""
    groups = {name: runs for name, runs in groups.items() if runs}
    if not groups:
        raise ValueError("no runs to compare")
    fig, (left, right) = _pyplot().subplots(1, 2, figsize=(13.0, 5.0), layout="constrained")
    for i, (name, runs) in enumerate(groups.items()):
        plot_evaluations(runs, ax=left, label=name, reference=reference, color=f"C{i}")
        plot_training_returns(runs, ax=right, smooth=smooth, color=f"C{i}", label=name, seeds=False)
    names = " vs ".join(groups)
    left.set_title(f"{names}: deterministic evaluation")
    right.set_title(f"{names}: training episodes")
    handles, labels = left.get_legend_handles_labels()  # wider than one panel: under both
    left.get_legend().remove()
    fig.legend(handles, labels, loc="outside lower center", ncol=3, fontsize="small", frameon=False)
    return fig


def plot_performance_profile(groups: Mapping[str, Sequence[float] | np.ndarray], ax: Axes | None = None,
                             taus: np.ndarray | None = None, *, score: str = "final evaluation return") -> Axes:
    """Performance profile (Agarwal et al. 2021): for each return τ, the fraction of runs scoring above τ,
    with a 95% bootstrap band over runs where a group has five or more (``analysis.performance_profile``);
    one curve per group of per-run
    scores (``analysis.run_scores``). It shows every run, not one summary: a curve above another at every
    τ dominates it."""
    values = {name: np.asarray(s, dtype=float) for name, s in groups.items() if len(s)}
    if not values:
        raise ValueError("no scores to plot")
    ax = _axes(ax, figsize=(7.5, 4.5))
    if taus is None:
        every = np.concatenate(list(values.values()))
        margin = 0.05 * (every.max() - every.min()) or 1.0
        taus = np.linspace(min(0.0, every.min()) - margin, every.max() + margin, 500)
    for i, (name, s) in enumerate(values.items()):
        fraction, low, high = performance_profile(s, taus)
        ax.plot(taus, fraction, color=f"C{i}", lw=2.0, drawstyle="steps-post", label=f"{name}: {count(len(s), 'run')}")
        if len(s) >= MIN_RUNS_FOR_CI:  # below that, no band: each run is a step of the curve
            ax.fill_between(taus, low, high, color=f"C{i}", alpha=0.2, lw=0, step="post",
                            label=f"{name}: 95% bootstrap CI over runs")
    ax.set_xlabel(f"τ: {score}")
    ax.set_ylabel("fraction of runs with score > τ")
    ax.set_ylim(-0.02, 1.02)
    if not ax.get_title():
        ax.set_title(f"{' vs '.join(values)}: performance profile")
    ax.grid(alpha=0.3)
    ax.legend(fontsize="small", loc="lower left")
    return ax


def plot_ablation(ablation: Ablation, ax: Axes | None = None) -> Axes:
    """Both sides' deterministic evaluation curves (mean and 95% band over the shared seeds)."""
    ax = _axes(ax, figsize=(7.5, 4.5))
    plot_evaluations(ablation.reference, ax=ax, label=ablation.reference_name, reference=False)
    plot_evaluations(ablation.arm, ax=ax, label=ablation.label, reference=False)
    ax.set_title(f"{_algo_name(ablation.arm)} ablation {ablation.name}: first {ablation.budget_steps:,} steps")
    return ax
