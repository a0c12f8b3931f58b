"""Numbers from runs: interval estimates over runs, the tables' scores, arms against their references, and
the one ``summary`` of a results tree's groups. It takes arrays and loaded runs (``runs.Run``), returns
numbers, arrays and dataclasses, and opens no file: ``groups`` finds and names the run folders of a tree,
``tables`` formats what comes out, ``plotting`` draws it, and measurements that run a trained policy again
live in ``rollout``.

Few seeds are reported as Agarwal et al. (2021, "Deep RL at the Edge of the Statistical Precipice", the
rliable library) recommend: the interquartile mean (IQM), 95% percentile bootstrap intervals over runs,
the probability of improvement P(X > Y) and performance profiles, with rliable's definitions computed by
``scipy.stats``. Every bootstrap has a fixed seed, so a table is the same on every call. With 5-10 runs
the intervals are wide, and if anything too narrow (a percentile bootstrap under-covers at so few runs);
with fewer than five the tables and bands give the range over the runs instead (``estimate``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from .config import differences
from .protocol import GOAL, SPREAD_LAST_STEPS, SPREAD_THRESHOLD
from .runs import Run, trained_so_far, up_to

BOOTSTRAP_SEED = 0
BOOTSTRAP_RESAMPLES = 10_000  # an interval over runs: the tables' and the comparisons'
BAND_RESAMPLES = 2_000        # a band around a curve: one interval per evaluation step, hundreds per figure
# The registered rule for the exploring actor (results/README.md): switch to the online actor only if the paired
# t over RULE_PAIRS seed pairs is at least the two-sided 95% critical value of Student's t with RULE_PAIRS - 1
# degrees of freedom, t_{0.975, 9} = 2.262, registered to two decimals.
RULE_PAIRS = 10


def _stats():
    """scipy.stats, imported on first use: it takes 0.4 s, which every CLI verb would pay at start otherwise
    (training, resume and render compute no statistics)."""
    from scipy import stats

    return stats


def critical_t(pairs: int, confidence: float = 0.95) -> float:
    """The two-sided critical value of the paired t over ``pairs`` seed pairs: Student's t at (1 + confidence) / 2
    with ``pairs - 1`` degrees of freedom (4.30, 2.78 and 2.26 for 3, 5 and 10 pairs at 95%)."""
    return float(_stats().t.ppf((1 + confidence) / 2, pairs - 1))


RULE_T = 2.26  # round(critical_t(RULE_PAIRS), 2), written out: scipy.stats is imported on first use (_stats)
SCORE_NAMES = ("final eval", "last three")
# Under five runs a 95% percentile bootstrap interval is about [min, max] and covers far less than 95%,
# so the tables and bands show the range over the runs there, named as such.
MIN_RUNS_FOR_CI = 5
CI, RANGE = "95% CI", "range"


def require_runs(runs: Sequence[Run]) -> None:
    if not runs:
        raise ValueError("no runs: load_runs found no run folder (train first, e.g. `make train`)")


# ---- interval estimates over runs -------------------------------------------
def iqm(x: ArrayLike, axis: int | None = None) -> float | np.ndarray:
    """Interquartile mean: the mean of the middle 50% of runs (``trim_mean`` cuts a quarter,
    rounded down, from each end: 2 of 10 runs, 1 of 5), robust to one outlying seed."""
    return _stats().trim_mean(np.asarray(x, dtype=float), 0.25, axis=axis)


def bootstrap_ci(x: ArrayLike | tuple[ArrayLike, ...], statistic: Callable[..., np.ndarray] = iqm, *,
                 confidence: float = 0.95, n_resamples: int = BOOTSTRAP_RESAMPLES,
                 seed: int | np.random.Generator = BOOTSTRAP_SEED) -> tuple[Any, Any]:
    """Percentile bootstrap interval of ``statistic(x, axis=-1)`` over runs (rliable's interval), the one
    bootstrap of the library. ``x``: one sample, or a tuple of samples each resampled within itself
    (``statistic(x, y, axis=-1)``). Fewer than two runs in a sample give (nan, nan): one run says nothing
    about the spread. The bounds are arrays when ``statistic`` returns one."""
    samples = tuple(np.asarray(s, dtype=float) for s in (x if isinstance(x, tuple) else (x,)))
    if min(s.size for s in samples) < 2:
        return float("nan"), float("nan")
    ci = _stats().bootstrap(samples, statistic, paired=False, method="percentile", confidence_level=confidence,
                         n_resamples=n_resamples, rng=seed, vectorized=True).confidence_interval
    low, high = np.asarray(ci.low), np.asarray(ci.high)
    return (float(low), float(high)) if low.ndim == 0 else (low, high)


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
    low, high = bootstrap_ci((x, y), _improvement, confidence=confidence, n_resamples=n_resamples, seed=seed)
    return float(_improvement(x, y)), low, high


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
    t, p = _stats().ttest_rel(arm, reference) if std > 0 else (np.nan, np.nan)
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
    low, high = bootstrap_ci(scores, profile, confidence=confidence, n_resamples=n_resamples, seed=seed)
    return fraction, low, high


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


def bootstrap_band(values: np.ndarray, *, confidence: float = 0.95, n_resamples: int = BAND_RESAMPLES,
                   seed: int = BOOTSTRAP_SEED) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and percentile bootstrap band (``bootstrap_ci`` of the mean) over seeds, point by point.

    ``values`` is (seeds, points), NaN where a seed has no value; each point resamples the seeds
    it has. Returns (mean, low, high), each (points,); one seed gives a band of zero width."""
    values = np.atleast_2d(np.asarray(values, dtype=float))
    mean, low, high = (np.full(values.shape[1], np.nan) for _ in range(3))
    for j, column in enumerate(values.T):
        column = column[~np.isnan(column)]
        if len(column) == 0:
            continue
        mean[j] = low[j] = high[j] = column.mean()
        if len(column) > 1:
            lo, hi = bootstrap_ci(column, np.mean, confidence=confidence, n_resamples=n_resamples, seed=seed + j)
            # rounding in the resampled means must not put the mean outside its band
            low[j], high[j] = min(lo, mean[j]), max(hi, mean[j])
    return mean, low, high


def evaluation_summary(runs: Sequence[Run], *, confidence: float = 0.95, n_resamples: int = BAND_RESAMPLES,
                       seed: int = BOOTSTRAP_SEED) -> dict[str, np.ndarray]:
    """Per evaluation step: mean over seeds of ``mean_return``, its band, and how many seeds have that
    step (a run still going, or one not extended, has fewer steps than the others). The band is the
    bootstrap interval where at least ``MIN_RUNS_FOR_CI`` seeds have the step, else their range."""
    steps = np.unique(np.concatenate([np.asarray(r.evaluations["step"], dtype=float) for r in runs]
                                     or [np.array([])]))
    table = np.full((len(runs), len(steps)), np.nan)
    for k, run in enumerate(runs):
        index = np.searchsorted(steps, run.evaluations["step"])
        table[k, index] = run.evaluations["mean_return"]
    mean, low, high = bootstrap_band(table, confidence=confidence, n_resamples=n_resamples, seed=seed)
    seeds = np.sum(~np.isnan(table), axis=0)
    few = (seeds > 0) & (seeds < MIN_RUNS_FOR_CI)
    with np.errstate(invalid="ignore"):
        low[few], high[few] = np.nanmin(table[:, few], axis=0), np.nanmax(table[:, few], axis=0)
    return {"step": steps, "mean": mean, "low": low, "high": high, "seeds": seeds}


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


def reached(run: Run, step: int | None) -> bool:
    """Whether ``run`` has trained to env step ``step`` (None: any run has)."""
    return step is None or trained_so_far(run).steps >= step


def group_step(runs: Sequence[Run], step: int | None = None) -> int:
    """The step a group is shown at: ``step``, else the steps its longest run trained."""
    return step or max(trained_so_far(run).steps for run in runs)


def runs_at(runs: Sequence[Run], step: int | None) -> list[Run]:
    """The runs that reached ``step``, as they stood there (None: the runs as they are), those without an
    evaluation left out: an estimate at a step leaves out a run still short of it (one seed at 30k would
    pull a 300k IQM down); ``n`` in the tables says how many."""
    cut = runs if step is None else [up_to(run, step) for run in runs if reached(run, step)]
    return [run for run in cut if len(run.evaluations["step"])]


def run_scores(runs: Sequence[Run], step: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(final eval, last three) per run that reached ``step``, as it stood there (None: every run at its end):
    the last deterministic evaluation, and the mean of the last three (``window_mean``)."""
    cut = runs_at(runs, step)
    return final_returns(cut), np.array([window_mean(run, int(run.evaluations["step"][-1])) for run in cut])


@dataclass(frozen=True)
class ResultsTable:
    """``results_table``'s rows: one per seed, and one of the mean and sample std over the seeds."""

    seeds: list[dict[str, Any]]
    summary: dict[str, Any]   # ``seed`` = "mean ± std", (mean, std) pairs, ``reached`` = "k/n"


def results_table(runs: Sequence[Run], threshold: float | None = GOAL, *, step: int | None = None,
                  last_episodes: int = 10) -> ResultsTable:
    """One row per run, and a row of mean and sample std over them (``seed`` = "mean ± std", (mean, std)
    pairs, the threshold columns over the seeds that reached it, ``reached`` = "k/n").

    ``step``: every run that reached it as it stood there (``up_to``), every other one at its end with
    ``short`` True, in its row but left out of the mean and std (which then compare one step, as the
    interval estimates do). Each row keeps its run's ``budget`` (``total_steps`` of its config) and
    ``status`` (complete, running or stopped: ``Run.status``).

    Per seed: ``final_step``/``final_return``, the last evaluation (mean of its deterministic episodes);
    ``best_return``/``best_step``, the highest; ``training_return``, the mean of the last ``last_episodes``
    training episodes; ``steps_to_threshold``/``time_to_threshold``, the step and wall time of the first
    evaluation at or above ``threshold`` (None: not reached, or no ``threshold``: an env without a reference
    return); ``total_steps`` and ``wall_time`` trained."""
    require_runs(runs)
    rows: list[dict[str, Any]] = []
    for run in runs:
        short = not reached(run, step)
        run = up_to(run, step) if step is not None and not short else run
        ev, returns = run.evaluations, np.asarray(run.episodes["return"], dtype=float)
        means = np.asarray(ev["mean_return"], dtype=float)
        above = np.flatnonzero(means >= threshold) if threshold is not None else np.array([], dtype=int)
        best = int(np.argmax(means)) if len(means) else None
        total_steps, wall = trained_so_far(run)
        rows.append({"seed": run.train_config.seed, "algo": run.algo, "threshold": threshold,
                     "final_step": int(ev["step"][-1]) if len(means) else None,
                     "final_return": float(means[-1]) if len(means) else None,
                     "best_return": float(means[best]) if best is not None else None,
                     "best_step": int(ev["step"][best]) if best is not None else None,
                     "training_return": float(returns[-last_episodes:].mean()) if len(returns) else None,
                     "reached": bool(len(above)),
                     "steps_to_threshold": int(ev["step"][above[0]]) if len(above) else None,
                     "time_to_threshold": float(ev["wall_time"][above[0]]) if len(above) else None,
                     "total_steps": total_steps, "wall_time": wall, "budget": run.train_config.total_steps,
                     "status": run.status, "short": short})
    counted = [r for r in rows if not r["short"]]
    summary: dict[str, Any] = {"seed": "mean ± std", "algo": rows[0]["algo"], "threshold": threshold,
                               "reached": f"{sum(r['reached'] for r in counted)}/{len(counted)}", "status": "",
                               "step": step, "short": len(rows) - len(counted)}
    for key in ("final_step", "final_return", "best_return", "best_step", "training_return", "steps_to_threshold",
                "time_to_threshold", "total_steps", "wall_time"):
        values = np.array([r[key] for r in counted if r[key] is not None], dtype=float)
        summary[key] = _mean_std(values) if len(values) else None
    return ResultsTable(rows, summary)


@dataclass(frozen=True)
class Spread:
    """The deterministic evaluations of one seed's last env steps (or of all seeds pooled: ``seed`` None)."""

    seed: int | None
    first_step: int | None       # the window's steps (None for the pooled row)
    last_step: int | None
    values: np.ndarray           # the evaluations' mean returns
    threshold: float | None      # None: no reference return for the env

    @property
    def reached(self) -> int:
        return 0 if self.threshold is None else int((self.values >= self.threshold).sum())


def evaluation_spread(runs: Sequence[Run], last_steps: int = SPREAD_LAST_STEPS,
                      threshold: float | None = SPREAD_THRESHOLD) -> list[Spread]:
    """Per seed: the deterministic evaluations of the run's last ``last_steps`` env steps, then all seeds
    pooled (with more than one run). A final evaluation is one draw from this spread."""
    require_runs(runs)
    rows = []
    for run in runs:
        ev, end = run.evaluations, trained_so_far(run).steps
        values = np.asarray(ev["mean_return"], dtype=float)[np.asarray(ev["step"]) > end - last_steps]
        rows.append(Spread(run.train_config.seed, max(end - last_steps, 0), end, values, threshold))
    if len(runs) > 1:
        rows.append(Spread(None, None, None, np.concatenate([r.values for r in rows]), threshold))
    return rows


# ---- arms: an arm against its reference runs, paired by seed ---------------------
@dataclass(frozen=True)
class Ablation:
    """One arm against its reference runs, on the seeds both have, both cut at the arm's budget, compared
    as fixed in advance: per seed, the mean of the last three evaluations up to ``budget_steps``."""

    name: str                                  # the arm's name (its folder's)
    changed: dict[str, tuple[Any, Any]]        # agent-config field -> (reference value, arm value)
    budget_steps: int
    reference: list[Run]                       # seed order, cut at budget_steps
    arm: list[Run]
    reference_name: str = "reference"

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

    def paired(self) -> PairedT:
        reference, arm = self.scores()
        return paired_t(arm, reference)


def ablation(name: str, arm_runs: Sequence[Run], reference: Sequence[Run], at_step: int | None = None,
             reference_name: str = "reference") -> Ablation | None:
    """``arm_runs`` against ``reference`` at the steps all the arm's seeds have reached, or at ``at_step`` on
    the seeds of both that reached it. Seeds without a reference run or an evaluation yet are left out, so
    the comparison stays paired; None when no seed is left."""
    by_seed = {run.train_config.seed: run for run in reference if reached(run, at_step)}
    arm = [run for run in arm_runs if run.train_config.seed in by_seed and len(run.evaluations["step"])
           and reached(run, at_step)]
    if not arm:
        return None
    budget = at_step if at_step is not None else min(trained_so_far(run).steps for run in arm)
    reference_config = by_seed[arm[0].train_config.seed].agent_config
    return Ablation(name, differences(reference_config, arm[0].agent_config), budget,
                    [up_to(by_seed[run.train_config.seed], budget) for run in arm], [up_to(run, budget) for run in arm],
                    reference_name)


# ---- interval estimates and improvements -------------------------------------------
@dataclass(frozen=True)
class Estimate:
    """A point estimate with its interval: ``kind`` is ``CI`` (the 95% percentile bootstrap interval, at
    least ``MIN_RUNS_FOR_CI`` runs), ``RANGE`` (min and max over the runs, fewer of them) or "" (none:
    nan bounds)."""

    point: float
    low: float
    high: float
    kind: str = ""


NOTHING = Estimate(float("nan"), float("nan"), float("nan"))


def estimate(values: ArrayLike, statistic: Callable[..., Any] = iqm) -> Estimate:
    """``statistic`` of the runs' scores with the interval their number supports (``Estimate``)."""
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        return NOTHING
    point = float(statistic(values))
    if values.size >= MIN_RUNS_FOR_CI:
        return Estimate(point, *bootstrap_ci(values, statistic), kind=CI)
    if values.size > 1:
        return Estimate(point, float(values.min()), float(values.max()), kind=RANGE)
    return Estimate(point, float("nan"), float("nan"))


@dataclass(frozen=True)
class GroupEstimates:
    """IQM and mean, each with its interval, of both scores of one group's runs that reached the step."""

    name: str
    last_steps: tuple[int, ...]                   # the distinct steps of the runs' last evaluations
    n: int
    scores: dict[str, dict[str, Estimate]]        # SCORE_NAMES -> {"IQM", "mean"} -> estimate
    step: int | None = None                       # where they compare (None: each run at its end)
    left_out: tuple[tuple[int, int], ...] = ()    # (seed, steps trained) of each run short of ``step``


def _last_steps(runs: Sequence[Run]) -> tuple[int, ...]:
    return tuple(sorted({int(run.evaluations["step"][-1]) for run in runs}))


def interval_estimates(groups: Mapping[str, Sequence[Run]], step: int | None = None) -> list[GroupEstimates]:
    """Per group of the runs that reached ``step`` (None: every run at its end): how many, and the IQM and
    mean of the final evaluation and the last-three score, each with its interval (``estimate``)."""
    found = []
    for name, runs in groups.items():
        cut = runs_at(runs, step)
        scores = run_scores(cut)
        short = tuple((run.train_config.seed, trained_so_far(run).steps) for run in runs if not reached(run, step))
        found.append(GroupEstimates(name, _last_steps(cut), len(scores[0]), {
            score: {label: estimate(values, stat) for label, stat in (("IQM", iqm), ("mean", np.mean))}
            for score, values in zip(SCORE_NAMES, scores)}, step, short))
    return found


@dataclass(frozen=True)
class Improvement:
    """P(X > Y) of both scores with its interval, and, for an arm against its reference on the same seeds,
    the paired t of the last-three score (the project's fixed ablation comparison)."""

    label: str
    last_steps: tuple[tuple[int, ...], tuple[int, ...]]   # (X, Y)
    n: tuple[int, int]
    probability: dict[str, Estimate]                        # SCORE_NAMES -> P(X > Y)
    paired: PairedT | None


def _improvement_estimate(x: np.ndarray, y: np.ndarray) -> Estimate:
    """P(X > Y) with its bootstrap interval when both sides have ``MIN_RUNS_FOR_CI`` runs, else the point
    alone (a range of P over so few runs says nothing)."""
    if not (len(x) and len(y)):
        return NOTHING
    if min(len(x), len(y)) < MIN_RUNS_FOR_CI:
        return Estimate(float(_improvement(x, y)), float("nan"), float("nan"))
    return Estimate(*probability_of_improvement(x, y), kind=CI)


def improvements(comparisons: Sequence[tuple[str, Sequence[Run], Sequence[Run], bool]],
                 step: int | None = None) -> list[Improvement]:
    """One per (label, X runs, Y runs, paired), each side's runs that reached ``step``."""
    found = []
    for label, x_runs, y_runs, paired in comparisons:
        x_runs, y_runs = runs_at(x_runs, step), runs_at(y_runs, step)
        x, y = run_scores(x_runs), run_scores(y_runs)
        probability = {score: _improvement_estimate(a, b) for score, a, b in zip(SCORE_NAMES, x, y)}
        t = None
        if paired:
            if [r.train_config.seed for r in x_runs] != [r.train_config.seed for r in y_runs]:
                raise ValueError(f"{label}: a paired comparison needs the same seeds (that reached the step)")
            t = paired_t(x[1], y[1])
        found.append(Improvement(label, (_last_steps(x_runs), _last_steps(y_runs)), (len(x[0]), len(y[0])),
                                 probability, t))
    return found


# ---- the summary of a results tree's groups -------------------------------------------
@dataclass(frozen=True)
class Summary:
    """What ``python -m hw4lib summary`` prints and the notebooks show: every group and arm's interval
    estimates at one step, the comparisons asked for, and each arm against its reference by seed."""

    step: int | None                  # where the estimates are taken (None: each run at its end)
    groups: dict[str, list[Run]]      # every group and arm, as loaded
    estimates: list[GroupEstimates]
    comparisons: list[Improvement]
    ablations: list[Ablation]


def summary(groups: Mapping[str, Sequence[Run]], pairs: Sequence[tuple[str, str]] = (),
            versus: Sequence[tuple[str, str]] = (), step: int | None = None) -> Summary:
    """``groups``: name -> runs (arms included). ``pairs``: (arm, reference) names, compared seed by seed;
    ``versus``: (X, Y) names compared as P(X > Y) over runs. ``step``: every estimate at this env step, the
    runs short of it left out (None: the groups at the steps their longest run reached, each arm at the
    steps all its seeds reached)."""
    groups = {name: list(runs) for name, runs in groups.items() if runs}
    paired = [(arm, ref) for arm, ref in pairs if arm in groups and ref in groups]
    arms = [a for a in (ablation(arm, groups[arm], groups[ref], step, ref) for arm, ref in paired) if a]

    pair_names = {arm for arm, _ in paired}  # an arm with no seed to compare yet is left out, as are empty groups
    estimates = [g for name, runs in groups.items() if name not in pair_names
                 for g in interval_estimates({name: runs}, group_step(runs, step)) if g.n]
    estimates += interval_estimates({a.name: a.arm for a in arms})  # each cut at the steps all its seeds reached
    shown = {g.name for g in estimates}
    asked = [(x, y) for x, y in versus if x in shown and y in shown]
    common = min((group_step(groups[n], step) for pair in asked for n in pair), default=None)  # one for both sides
    comparisons = improvements([(f"{x} over {y}", runs_at(groups[x], common), runs_at(groups[y], common), False)
                                for x, y in asked])
    comparisons += improvements([(f"{a.name} over {a.reference_name}", a.arm, a.reference, True) for a in arms])
    return Summary(step, groups, estimates, comparisons, arms)
