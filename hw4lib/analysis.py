"""Interval estimates over runs, as Agarwal et al. (2021) recommend for few-seed deep RL results.

With 3-5 seeds a mean ± std hides how little the runs pin down, and one seed that
fell at its last evaluation moves the mean a lot. "Deep RL at the Edge of the
Statistical Precipice" (the rliable library) reports instead: the interquartile mean
(IQM, robust to one outlying seed, less noisy than the median), 95% percentile
bootstrap confidence intervals over runs, the probability of improvement
P(X > Y) and performance profiles. The definitions below are rliable's, computed
with ``scipy.stats`` (one task, so the stratified bootstrap resamples runs).
Every bootstrap uses the fixed seed ``BOOTSTRAP_SEED``, so a table is the same
byte for byte on every call. With 3-5 runs the intervals are wide, and if anything
too narrow (a percentile bootstrap under-covers at so few runs): they show the
uncertainty, they do not remove it. Reads ``Run`` objects only (never the training loop).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike
from scipy import stats

from .plotting import Table, _tabular, final_returns, trained_so_far, up_to, window_mean
from .runs import Run

BOOTSTRAP_SEED = 0
BOOTSTRAP_RESAMPLES = 10_000
SCORE_NAMES = ("final eval", "last three")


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
    if not std > 0:
        return PairedT(d.size, float(d.mean()), std, float("nan"), float("nan"))
    result = stats.ttest_rel(arm, reference)
    return PairedT(d.size, float(d.mean()), std, float(result.statistic), float(result.pvalue))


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


def runs_at(runs: Sequence[Run], step: int) -> list[Run]:
    """The runs that reached ``step``, as they stood there: an estimate at a step leaves out a run
    still short of it (one seed at 30k would pull a 300k IQM down); ``n`` in the tables says how many."""
    return [up_to(run, step) for run in runs if trained_so_far(run)[0] >= step]


def _cut(runs: Sequence[Run], step: int | None) -> list[Run]:
    """``runs_at`` (None: the runs as they are), those without an evaluation left out."""
    return [run for run in (runs_at(runs, step) if step is not None else runs) if len(run.evaluations["step"])]


def run_scores(runs: Sequence[Run], step: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(final eval, last three) per run that reached ``step``, as it stood there (None: every run at
    its end): the last deterministic evaluation, and the mean of the last three
    (``plotting.window_mean``), which one lucky or unlucky evaluation moves less."""
    cut = _cut(runs, step)
    return final_returns(cut), np.array([window_mean(run, int(run.evaluations["step"][-1])) for run in cut])


def _steps(runs: Sequence[Run], step: int | None) -> str:
    last = sorted({int(run.evaluations["step"][-1]) for run in _cut(runs, step)})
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
    return _tabular(header, cells, caption=caption)


def improvement_table(comparisons: Sequence[tuple[str, Sequence[Run], Sequence[Run], bool]],
                      step: int | None = None) -> Table:
    """One row per (label, X runs, Y runs, paired): P(X > Y) with its 95% interval for both scores,
    and, for a paired comparison (an arm against its reference on the same seeds), the paired t
    of the last-three score, the project's fixed ablation comparison."""
    header = ["X over Y", "last eval step (X / Y)", "n (X / Y)"] + [f"P(X > Y), {s} [95% CI]" for s in SCORE_NAMES]
    header.append("paired X - Y, last three: mean ± std (t, p)")
    cells = []
    for label, x_runs, y_runs, paired in comparisons:
        x_runs, y_runs = _cut(x_runs, step), _cut(y_runs, step)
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
    return _tabular(header, cells, caption=caption)
