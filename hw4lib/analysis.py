"""Numbers from run folders: interval estimates over runs, the tables' scores, the ablation pairing, and the
measurements that run a trained policy again (through ``rollout``). ``plotting`` and ``tables`` only show them.

Few seeds are reported as Agarwal et al. (2021, "Deep RL at the Edge of the Statistical Precipice", the
rliable library) recommend: the interquartile mean (IQM), 95% percentile bootstrap intervals over runs,
the probability of improvement P(X > Y) and performance profiles, with rliable's definitions computed by
``scipy.stats``. Every bootstrap has a fixed seed, so a table is the same on every call. With 3-10 runs
the intervals are wide, and if anything too narrow (a percentile bootstrap under-covers at so few runs).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike
from scipy import stats

from .config import differences
from .envs import make_env
from .rollout import deterministic, evaluation_seeds, numerics, run_episode
from .runs import Run, load_agent, load_runs, trained_so_far, up_to
from .tables import Table, make_table

BOOTSTRAP_SEED = 0
BOOTSTRAP_RESAMPLES = 10_000
SCORE_NAMES = ("final eval", "last three")


def _require(runs: Sequence[Run]) -> None:
    if not runs:
        raise ValueError("no runs: load_runs found no run folder (train first, e.g. `make train`)")


# ---- interval estimates over runs -------------------------------------------
def iqm(x: ArrayLike, axis: int | None = None) -> float | np.ndarray:
    """Interquartile mean: the mean of the middle 50% of runs (``trim_mean`` cuts a quarter,
    rounded down, from each end: 2 of 10 runs, 1 of 5), robust to one outlying seed."""
    return stats.trim_mean(np.asarray(x, dtype=float), 0.25, axis=axis)


def bootstrap_ci(x: ArrayLike, statistic: Callable[..., np.ndarray] = iqm, *, confidence: float = 0.95,
                 n_resamples: int = BOOTSTRAP_RESAMPLES, seed: int = BOOTSTRAP_SEED) -> tuple[float, float]:
    """Percentile bootstrap interval of ``statistic(x, axis=-1)`` over runs (rliable's interval).
    Fewer than two runs give (nan, nan): one run says nothing about the spread."""
    x = np.asarray(x, dtype=float)
    if x.size < 2:
        return float("nan"), float("nan")
    ci = stats.bootstrap((x,), statistic, method="percentile", confidence_level=confidence,
                         n_resamples=n_resamples, rng=seed, vectorized=True).confidence_interval
    return float(ci.low), float(ci.high)


def _improvement(x: np.ndarray, y: np.ndarray, axis: int = -1) -> np.ndarray:
    x, y = np.moveaxis(x, axis, -1)[..., :, None], np.moveaxis(y, axis, -1)[..., None, :]
    return np.mean((x > y) + 0.5 * (x == y), axis=(-2, -1))


def probability_of_improvement(x: ArrayLike, y: ArrayLike, *, confidence: float = 0.95,
                               n_resamples: int = BOOTSTRAP_RESAMPLES,
                               seed: int = BOOTSTRAP_SEED) -> tuple[float, float, float]:
    """P(X > Y) (rliable): over all pairs of a run of X and a run of Y, the share where X scores
    higher, ties counting half (the Mann-Whitney U over n m), with a percentile bootstrap interval
    that resamples X and Y each within itself. Returns (estimate, low, high); nan bounds when a
    side has fewer than two runs. Unlike a mean difference, no single large return dominates it."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    estimate = float(_improvement(x, y))
    if min(x.size, y.size) < 2:
        return estimate, float("nan"), float("nan")
    ci = stats.bootstrap((x, y), _improvement, paired=False, method="percentile", confidence_level=confidence,
                         n_resamples=n_resamples, rng=seed, vectorized=True).confidence_interval
    return estimate, float(ci.low), float(ci.high)


class PairedT(NamedTuple):
    """Seed-paired differences arm - reference: n, mean, sample std, t and two-sided p (n - 1 d.o.f.)."""

    n: int
    mean: float
    std: float
    t: float
    p: float


def paired_t(arm: ArrayLike, reference: ArrayLike) -> PairedT:
    """``scipy.stats.ttest_rel`` of an arm against its reference on the same seeds (same order):
    pairing removes the seed-to-seed spread the two share. t and p are nan with no spread."""
    arm, reference = np.asarray(arm, dtype=float), np.asarray(reference, dtype=float)
    d = arm - reference
    std = float(d.std(ddof=1)) if d.size > 1 else float("nan")
    t, p = stats.ttest_rel(arm, reference) if std > 0 else (np.nan, np.nan)
    return PairedT(d.size, float(d.mean()), std, float(t), float(p))


def performance_profile(scores: ArrayLike, taus: ArrayLike, *, confidence: float = 0.95,
                        n_resamples: int = BOOTSTRAP_RESAMPLES,
                        seed: int = BOOTSTRAP_SEED) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each return tau, the fraction of runs scoring above tau, and a percentile bootstrap band
    (runs resampled): the whole distribution of runs, not one summary number. (fraction, low, high)."""
    scores, taus = np.asarray(scores, dtype=float), np.asarray(taus, dtype=float)

    def profile(s: np.ndarray, axis: int = -1) -> np.ndarray:  # (taus, ...) as scipy wants
        above = np.moveaxis(s, axis, -1)[..., None, :] > taus[:, None]
        return np.moveaxis(above.mean(axis=-1), -1, 0)

    fraction = profile(scores)
    if scores.size < 2:
        return fraction, np.full_like(taus, np.nan), np.full_like(taus, np.nan)
    ci = stats.bootstrap((scores,), profile, method="percentile", confidence_level=confidence,
                         n_resamples=n_resamples, rng=seed, vectorized=True).confidence_interval
    return fraction, np.asarray(ci.low), np.asarray(ci.high)


def _mean_std(values: np.ndarray) -> tuple[float, float]:
    """Mean and sample standard deviation over seeds (0 for a single seed)."""
    return float(values.mean()), float(values.std(ddof=1)) if len(values) > 1 else 0.0


# ---- curves over seeds (for plotting) --------------------------------------
def mean_over_seeds(series: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Element-wise mean of 1-d arrays of different lengths, and how many arrays
    reach each index: index i averages only the arrays longer than i."""
    length = max((len(s) for s in series), default=0)
    table = np.full((len(series), length), np.nan)
    for k, s in enumerate(series):
        table[k, : len(s)] = s
    count = np.sum(~np.isnan(table), axis=0)
    with np.errstate(invalid="ignore"):
        mean = np.nansum(table, axis=0) / np.maximum(count, 1)
    return mean, count


def moving_average(values: np.ndarray, window: int) -> np.ndarray:
    """Trailing mean over the last ``window`` values (fewer at the start)."""
    values = np.asarray(values, dtype=float)
    if window <= 1 or len(values) == 0:
        return values.copy()
    cumsum = np.concatenate([[0.0], np.cumsum(values)])
    idx = np.arange(1, len(values) + 1)
    lo = np.maximum(idx - window, 0)
    return (cumsum[idx] - cumsum[lo]) / (idx - lo)


def bootstrap_band(values: np.ndarray, *, confidence: float = 0.95, n_boot: int = 2000,
                   rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and percentile bootstrap band (``scipy.stats.bootstrap``) over seeds, point by point.

    ``values`` is (seeds, points), NaN where a seed has no value; each point resamples the seeds
    it has, all points drawing from one generator. Returns (mean, low, high), each (points,);
    one seed gives a band of zero width."""
    values = np.atleast_2d(np.asarray(values, dtype=float))
    rng = rng if rng is not None else np.random.default_rng(0)
    mean, low, high = (np.full(values.shape[1], np.nan) for _ in range(3))
    for j, column in enumerate(values.T):
        column = column[~np.isnan(column)]
        if len(column) == 0:
            continue
        mean[j] = low[j] = high[j] = column.mean()
        if len(column) > 1:
            ci = stats.bootstrap((column,), np.mean, n_resamples=n_boot, confidence_level=confidence,
                                 method="percentile", rng=rng).confidence_interval
            # rounding in the resampled means must not put the mean outside its band
            low[j], high[j] = min(ci.low, mean[j]), max(ci.high, mean[j])
    return mean, low, high


def evaluation_summary(runs: Sequence[Run], *, confidence: float = 0.95, n_boot: int = 2000,
                       rng: np.random.Generator | None = None) -> dict[str, np.ndarray]:
    """Per evaluation step: mean over seeds of ``mean_return``, its bootstrap band, and
    how many seeds have that step (a run still going has fewer steps than the others)."""
    steps = np.unique(np.concatenate([np.asarray(r.evaluations["step"], dtype=float) for r in runs]
                                     or [np.array([])]))
    table = np.full((len(runs), len(steps)), np.nan)
    for k, run in enumerate(runs):
        index = np.searchsorted(steps, run.evaluations["step"])
        table[k, index] = run.evaluations["mean_return"]
    mean, low, high = bootstrap_band(table, confidence=confidence, n_boot=n_boot, rng=rng)
    return {"step": steps, "mean": mean, "low": low, "high": high, "seeds": np.sum(~np.isnan(table), axis=0)}


# ---- scores per run ---------------------------------------------------------
def final_returns(runs: Sequence[Run]) -> np.ndarray:
    """The last evaluation's mean return of each run that has one (for goal checks in notebooks)."""
    return np.array([r.evaluations["mean_return"][-1] for r in runs if len(r.evaluations["step"])], dtype=float)


def window_mean(run: Run, last_step: int, evaluations: int = 3) -> float:
    """Mean deterministic return of the last ``evaluations`` evaluations at or before ``last_step``:
    one number per seed that a single lucky or unlucky evaluation moves less."""
    ev = up_to(run, last_step).evaluations["mean_return"]
    if len(ev) == 0:
        raise ValueError(f"{run.run_dir} has no evaluation at or before step {last_step}")
    return float(np.mean(ev[-evaluations:]))


def runs_at(runs: Sequence[Run], step: int | None) -> list[Run]:
    """The runs that reached ``step``, as they stood there (None: the runs as they are), those without an
    evaluation left out: an estimate at a step leaves out a run still short of it (one seed at 30k would
    pull a 300k IQM down); ``n`` in the tables says how many."""
    cut = runs if step is None else [up_to(run, step) for run in runs if trained_so_far(run)[0] >= step]
    return [run for run in cut if len(run.evaluations["step"])]


def run_scores(runs: Sequence[Run], step: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(final eval, last three) per run that reached ``step``, as it stood there (None: every run at its end):
    the last deterministic evaluation, and the mean of the last three (``window_mean``)."""
    cut = runs_at(runs, step)
    return final_returns(cut), np.array([window_mean(run, int(run.evaluations["step"][-1])) for run in cut])


def results_table(runs: Sequence[Run], threshold: float = 1500.0, *, last_episodes: int = 10) -> list[dict[str, Any]]:
    """One row per seed, then a row of mean and sample std over seeds (``seed`` = "mean ± std", (mean, std)
    pairs, the threshold columns over the seeds that reached it, ``reached`` = "k/n").

    Per seed: ``final_step``/``final_return``, the last evaluation (mean of its deterministic episodes);
    ``best_return``/``best_step``, the highest; ``training_return``, the mean of the last ``last_episodes``
    training episodes; ``steps_to_threshold``/``time_to_threshold``, the step and wall time of the first
    evaluation at or above ``threshold`` (None: not reached); ``total_steps`` and ``wall_time`` trained."""
    _require(runs)
    rows: list[dict[str, Any]] = []
    for run in runs:
        ev, returns = run.evaluations, np.asarray(run.episodes["return"], dtype=float)
        means = np.asarray(ev["mean_return"], dtype=float)
        reached, best = np.flatnonzero(means >= threshold), int(np.argmax(means)) if len(means) else None
        total_steps, wall = trained_so_far(run)
        rows.append({"seed": run.train_config.seed, "algo": run.algo, "threshold": threshold,
                     "final_step": int(ev["step"][-1]) if len(means) else None,
                     "final_return": float(means[-1]) if len(means) else None,
                     "best_return": float(means[best]) if best is not None else None,
                     "best_step": int(ev["step"][best]) if best is not None else None,
                     "training_return": float(returns[-last_episodes:].mean()) if len(returns) else None,
                     "reached": bool(len(reached)),
                     "steps_to_threshold": int(ev["step"][reached[0]]) if len(reached) else None,
                     "time_to_threshold": float(ev["wall_time"][reached[0]]) if len(reached) else None,
                     "total_steps": total_steps, "wall_time": wall, "status": run.metadata.get("status", "unknown")})
    summary: dict[str, Any] = {"seed": "mean ± std", "algo": rows[0]["algo"], "threshold": threshold,
                               "reached": f"{sum(r['reached'] for r in rows)}/{len(rows)}", "status": ""}
    for key in ("final_step", "final_return", "best_return", "best_step", "training_return", "steps_to_threshold",
                "time_to_threshold", "total_steps", "wall_time"):
        values = np.array([r[key] for r in rows if r[key] is not None], dtype=float)
        summary[key] = _mean_std(values) if len(values) else None
    return rows + [summary]


def value_estimates(agent, env, seed: int, gamma: float, margin: int = 500) -> tuple[np.ndarray, np.ndarray]:
    """Along one deterministic episode from ``env.reset(seed=seed)``: each critic's estimate
    Q(s_t, μ(s_t; θ); φ_l), shape (K, n), and the discounted return actually obtained from s_t, shape (n,).

    The gap is the critics' estimation bias (the TD3 paper's Fig. 1). After a truncation the last
    ``margin`` states are dropped, since the critic rightly counts rewards past the time limit.
    """
    episode = run_episode(env, deterministic(agent), seed, keep=True)
    returns, future = np.zeros(episode.length), 0.0
    for t in reversed(range(episode.length)):  # G_t = r_t + γ G_{t+1}, G_T = 0 at a terminal state
        future = episode.rewards[t] + gamma * future
        returns[t] = future
    keep = episode.length if episode.terminated else max(episode.length - margin, 0)
    return agent.q_values(episode.states[:keep], episode.actions[:keep]).reshape(-1, keep), returns[:keep]


def value_bias_table(runs: Sequence[Run], episodes: int = 3, margin: int = 500) -> Table:
    """Per seed: the trained critics' estimate Q(s, μ(s)) against the discounted return the policy
    really obtains from s, averaged over the states of ``episodes`` deterministic episodes (from the
    run's first evaluation start states, under the run's numerics, so they are its evaluation's
    episodes). Positive bias: the critic overestimates (the TD3 paper's Fig. 1)."""
    _require(runs)
    header = ["seed", "step", "states", "critic estimate", "actual return", "bias", "bias / actual"]
    cells = []
    for run in runs:
        cfg, agent, step = run.train_config, load_agent(run.run_dir), f"{trained_so_far(run)[0]:,}"
        env = make_env(cfg.env_id)
        try:
            with numerics(cfg):
                pairs = [value_estimates(agent, env, s, run.agent_config.gamma, margin)
                         for s in evaluation_seeds(cfg.seed, cfg.eval_episodes)[:episodes]]
        finally:
            env.close()
        q = np.concatenate([q for q, _ in pairs], axis=1)
        actual = np.concatenate([g for _, g in pairs])
        if actual.size == 0:
            cells.append([str(cfg.seed), step, "0", "–", "–", "–", "–"])
            continue
        estimate = q.mean(axis=1)  # one per critic
        bias = estimate - actual.mean()
        cells.append([str(cfg.seed), step, f"{actual.size:,}",
                      " / ".join(f"{e:.1f}" for e in estimate), f"{actual.mean():.1f}",
                      " / ".join(f"{b:+.1f}" for b in bias), " / ".join(f"{b / actual.mean():+.0%}" for b in bias)])
    caption = (f"Mean over the states of {episodes} deterministic episodes per seed (after a time-limit truncation "
               f"the last {margin} states are left out). Critic estimate: Q(s, μ(s)), one value per critic; "
               "actual return: the discounted return that followed each state.")
    return make_table(header, cells, caption=caption)


def evaluation_spread(runs: Sequence[Run], last_steps: int = 100_000, threshold: float = 2500.0) -> Table:
    """Per seed: the deterministic evaluations of the run's last ``last_steps`` env steps (count, mean, std,
    min, max, how many reached ``threshold``). A final evaluation is one draw from this spread."""
    _require(runs)
    header = ["seed", "steps", "evaluations", "mean", "std", "min", "max", f"≥ {threshold:g}"]
    cells, pooled = [], []

    def row(name: str, steps: str, values: np.ndarray) -> list[str]:
        if values.size == 0:
            return [name, steps, "0", "–", "–", "–", "–", "–"]
        mean, std = _mean_std(values)
        return [name, steps, str(values.size), f"{mean:.1f}", f"{std:.1f}", f"{values.min():.1f}",
                f"{values.max():.1f}", f"{int((values >= threshold).sum())}/{values.size}"]

    for run in runs:
        ev, end = run.evaluations, trained_so_far(run)[0]
        values = np.asarray(ev["mean_return"], dtype=float)[np.asarray(ev["step"]) > end - last_steps]
        pooled.append(values)
        cells.append(row(str(run.train_config.seed), f"{max(end - last_steps, 0):,}–{end:,}", values))
    if len(runs) > 1:
        cells.append(row("all seeds", "", np.concatenate(pooled)))
    caption = (f"Deterministic evaluations ({runs[0].train_config.eval_episodes} episodes each) in the last "
               f"{last_steps:,} env steps of each run; std over those evaluations.")
    return make_table(header, cells, caption=caption)


# ---- ablations: an arm against the reference runs, paired by seed --------------
@dataclass(frozen=True)
class Ablation:
    """One arm against the reference runs, on the seeds both have, both cut at the arm's budget, compared
    as fixed in advance: per seed, the mean of the last three evaluations up to ``budget_steps``."""

    name: str                                  # the arm's folder name
    changed: dict[str, tuple[Any, Any]]        # agent-config field -> (reference value, arm value)
    budget_steps: int
    reference: list[Run]                       # seed order, cut at budget_steps
    arm: list[Run]

    @property
    def label(self) -> str:
        return ", ".join(f"{k}={new}" for k, (_, new) in self.changed.items()) or "no config change"

    @property
    def seeds(self) -> list[int]:
        return [run.train_config.seed for run in self.arm]

    def scores(self) -> tuple[np.ndarray, np.ndarray]:
        """(reference, arm): one last-3-evaluation mean per seed."""
        return tuple(np.array([window_mean(run, self.budget_steps) for run in group])
                     for group in (self.reference, self.arm))

    def table(self) -> Table:
        """Per seed: each side's score and the seed-paired difference; then mean ± std over seeds."""
        reference, arm = self.scores()
        paired = arm - reference

        def spread(values: np.ndarray, sign: str = "") -> str:
            mean, std = _mean_std(values)
            return f"{mean:{sign}.1f}" + (f" ± {std:.1f}" if len(values) > 1 else "")

        header = ["seed", "reference", self.label, "arm - reference"]
        cells = [[str(seed), f"{r:.1f}", f"{a:.1f}", f"{d:+.1f}"]
                 for seed, r, a, d in zip(self.seeds, reference, arm, paired)]
        difference, t = spread(paired, "+"), paired_t(arm, reference).t
        if np.isfinite(t):
            difference += f" (t = {t:.2f})"
        cells.append(["mean ± std", spread(reference), spread(arm), difference])
        caption = (f"Ablation {self.name}: mean of the last three deterministic evaluations up to step "
                   f"{self.budget_steps:,}, per seed; std over seeds; t: paired t statistic of the differences.")
        return make_table(header, cells, caption=caption)


def ablations(reference: Sequence[Run], root: str | Path | Sequence[Path], at_step: int | None = None
              ) -> list[Ablation]:
    """Every arm under ``root`` (one folder of seed runs each; or the arm folders themselves, as a sweep grid
    names them) of the reference runs' algorithm, at the steps all its seeds have reached, or at ``at_step``
    on the seeds of arm and reference that reached it (arms without one left out). Seeds without a
    reference run or an evaluation yet are left out, so the comparison stays paired."""
    _require(reference)

    def reached(run: Run) -> bool:
        return at_step is None or trained_so_far(run)[0] >= at_step

    by_seed = {run.train_config.seed: run for run in reference if reached(run)}
    if isinstance(root, (str, Path)):
        root = Path(root)
        arm_dirs = sorted(p for p in root.iterdir() if p.is_dir()) if root.is_dir() else []
    else:
        arm_dirs = [Path(p) for p in root]
    found = []
    for arm_dir in arm_dirs:
        arm = [run for run in load_runs(arm_dir)
               if run.algo == reference[0].algo and run.train_config.seed in by_seed
               and len(run.evaluations["step"]) and reached(run)]
        if not arm:
            continue
        budget = at_step if at_step is not None else min(trained_so_far(run)[0] for run in arm)
        found.append(Ablation(arm_dir.name, differences(reference[0].agent_config, arm[0].agent_config), budget,
                              [up_to(by_seed[run.train_config.seed], budget) for run in arm],
                              [up_to(run, budget) for run in arm]))
    return found


# ---- tables of interval estimates ----------------------------------------------
def _steps(runs: Sequence[Run], step: int | None) -> str:
    last = sorted({int(run.evaluations["step"][-1]) for run in runs_at(runs, step)})
    return "–" if not last else f"{last[0]:,}" if len(last) == 1 else f"{last[0]:,}–{last[-1]:,}"


def _interval(point: float, low: float, high: float, digits: int = 1) -> str:
    bounds = f" [{low:.{digits}f}, {high:.{digits}f}]" if np.isfinite(low) else ""
    return f"{point:.{digits}f}{bounds}"


def interval_table(groups: Mapping[str, Sequence[Run]], step: int | None = None) -> Table:
    """Per group of the runs that reached ``step`` (None: every run at its end): how many, and IQM and
    mean with their 95% percentile bootstrap intervals, of the final evaluation and the last-three score."""
    header = ["runs", "last eval step", "n"] + [f"{score}: {stat} [95% CI]" for score in SCORE_NAMES
                                                 for stat in ("IQM", "mean")]
    cells = []
    for name, runs in groups.items():
        row = [name, _steps(runs, step)]
        scores = run_scores(runs, step)
        row.append(str(len(scores[0])))
        for values in scores:
            for stat in (iqm, np.mean):
                row.append(_interval(float(stat(values)), *bootstrap_ci(values, stat)) if len(values) else "–")
        cells.append(row)
    caption = ("IQM: interquartile mean over runs (scipy.stats.trim_mean, 25% cut from each end, rounded down: "
               "1 of 5 runs, none of 3, so there IQM = mean); [95% CI]: "
               f"percentile bootstrap over runs, {BOOTSTRAP_RESAMPLES:,} resamples, seed {BOOTSTRAP_SEED} "
               "(Agarwal et al. 2021); none for a single run. Final eval: the last deterministic evaluation; "
               "last three: the mean of the last three.")
    return make_table(header, cells, caption=caption)


def improvement_table(comparisons: Sequence[tuple[str, Sequence[Run], Sequence[Run], bool]],
                      step: int | None = None) -> Table:
    """One row per (label, X runs, Y runs, paired): P(X > Y) with its 95% interval for both scores,
    and, for a paired comparison (an arm against its reference on the same seeds), the paired t
    of the last-three score, the project's fixed ablation comparison."""
    header = ["X over Y", "last eval step (X / Y)", "n (X / Y)"] + [f"P(X > Y), {s} [95% CI]" for s in SCORE_NAMES]
    header.append("paired X - Y, last three: mean ± std (t, p)")
    cells = []
    for label, x_runs, y_runs, paired in comparisons:
        x_runs, y_runs = runs_at(x_runs, step), runs_at(y_runs, step)
        x, y = run_scores(x_runs), run_scores(y_runs)
        row = [label, f"{_steps(x_runs, None)} / {_steps(y_runs, None)}", f"{len(x[0])} / {len(y[0])}"]
        row += [_interval(*probability_of_improvement(a, b), digits=2) if len(a) and len(b) else "–"
                for a, b in zip(x, y)]
        if paired:
            if [r.train_config.seed for r in x_runs] != [r.train_config.seed for r in y_runs]:
                raise ValueError(f"{label}: a paired comparison needs the same seeds (that reached the step)")
            t = paired_t(x[1], y[1])
            row.append(f"{t.mean:+.1f} ± {t.std:.1f} (t = {t.t:.2f}, p = {t.p:.2f})" if np.isfinite(t.t)
                       else f"{t.mean:+.1f} ({t.n} seed{'s' if t.n > 1 else ''}, no t)")
        else:
            row.append("–")
        cells.append(row)
    caption = ("P(X > Y): over all pairs of an X run and a Y run, the share where X scores higher (ties "
               "half; Agarwal et al. 2021), [95% CI]: percentile bootstrap resampling X and Y each within itself. "
               "Paired: seed by seed, scipy.stats.ttest_rel, n - 1 degrees of freedom.")
    return make_table(header, cells, caption=caption)
