"""hw4lib.analysis: IQM, bootstrap intervals, probability of improvement, paired t, performance profiles,
checked against hand computations, and the summary CLI's new tables on the committed results/."""

from __future__ import annotations

import csv
import itertools
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # a test process, not a notebook: no display

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from scipy import stats  # noqa: E402

from hw4lib import analysis, plotting, tables  # noqa: E402
from hw4lib import runs as run_folders  # noqa: E402
from tests.helpers import assert_latex_compiles, skip_without_xelatex  # noqa: E402

RESULTS = Path(__file__).resolve().parents[1] / "results"


def test_the_committed_reference_runs_are_in_the_checkout():
    """The tests below read them: committed data, so their absence is a failure, never a skip."""
    assert [len(run_folders.load_runs(RESULTS / algo)) for algo in ("ddpg", "td3")] == [10, 10]


def evaluations_up_to(run_dir: Path, step: int) -> list[float]:
    """mean_return of each evaluation at or before ``step``, read from the CSV without hw4lib."""
    with open(run_dir / "evaluations.csv", newline="") as f:
        return [float(row["mean_return"]) for row in csv.DictReader(f) if int(row["step"]) <= step]


def reached(run_dir: Path, step: int) -> bool:
    with open(run_dir / "evaluations.csv", newline="") as f:
        return any(int(row["step"]) >= step for row in csv.DictReader(f))


def test_iqm_of_ten_drops_two_from_each_end() -> None:
    x = np.array([5.0, -100.0, 7.0, 1.0, 9.0, 3.0, 1000.0, 2.0, 8.0, 4.0])  # outliers at both ends
    middle = np.sort(x)[2:8]
    assert len(middle) == 6 and analysis.iqm(x) == pytest.approx(middle.mean()) == pytest.approx(29 / 6)
    assert analysis.iqm(x) != pytest.approx(x.mean()) and analysis.iqm(x) != pytest.approx(np.sort(x)[1:9].mean())
    five = np.array([10.0, 0.0, 4.0, 2.0, 100.0])
    assert analysis.iqm(five) == pytest.approx(np.mean([2.0, 4.0, 10.0]))  # one of five from each end


def test_probability_of_improvement_identical_separated_and_brute_force() -> None:
    same = np.array([3.0, 1.0, 2.0, 2.0])
    estimate, low, high = analysis.probability_of_improvement(same, same)
    assert estimate == 0.5 and low <= 0.5 <= high
    low_side, high_side = np.array([1.0, 2.0, 3.0]), np.array([10.0, 20.0, 30.0, 40.0])
    assert analysis.probability_of_improvement(high_side, low_side) == (1.0, 1.0, 1.0)
    assert analysis.probability_of_improvement(low_side, high_side) == (0.0, 0.0, 0.0)

    rng = np.random.default_rng(7)
    for n, m in ((5, 5), (3, 7), (10, 4)):
        x, y = rng.integers(0, 6, n).astype(float), rng.integers(0, 6, m).astype(float)  # ties happen
        brute = 0.0
        for a, b in itertools.product(x, y):
            brute += 1.0 if a > b else 0.5 if a == b else 0.0
        brute /= n * m
        estimate, low, high = analysis.probability_of_improvement(x, y)
        assert estimate == pytest.approx(brute)
        assert estimate == pytest.approx(stats.mannwhitneyu(x, y).statistic / (n * m))  # the normalised U
        reverse, _, _ = analysis.probability_of_improvement(y, x)
        assert estimate + reverse == pytest.approx(1.0) and 0.0 <= low <= high <= 1.0


def test_bootstrap_interval_contains_the_estimate_and_is_reproducible() -> None:
    x = np.random.default_rng(3).normal(1000.0, 300.0, size=10)
    for statistic in (analysis.iqm, np.mean):
        low, high = analysis.bootstrap_ci(x, statistic)
        assert low < float(statistic(x)) < high and high - low > 1.0
        assert analysis.bootstrap_ci(x, statistic) == (low, high)  # the fixed seed: same numbers twice
        assert analysis.bootstrap_ci(x, statistic, seed=1) != (low, high)  # and the seed is what fixes them
    # percentile method: the 2.5% and 97.5% quantiles of the resampled statistic (here from numpy's own
    # resampling); on skewed data BCa, scipy's default, would move the upper bound by about half the width
    skewed = np.random.default_rng(3).lognormal(7.0, 1.0, size=10)
    means = skewed[np.random.default_rng(11).integers(0, 10, (100_000, 10))].mean(axis=1)
    expected = np.quantile(means, [0.025, 0.975])
    assert np.allclose(analysis.bootstrap_ci(skewed, np.mean), expected, atol=0.03 * np.ptp(expected))
    y = x[::-1] + 50.0
    assert analysis.probability_of_improvement(x, y) == analysis.probability_of_improvement(x, y)
    assert np.isnan(analysis.bootstrap_ci([5.0])).all()  # one run: no interval


def test_paired_t_matches_a_hand_computation() -> None:
    arm = np.array([2417.6, 3261.3, 2859.8, 3400.8, 2048.0])
    reference = np.array([2386.4, 2433.8, 2152.2, 1603.1, 2090.0])
    d = arm - reference
    t_hand = d.mean() / (d.std(ddof=1) / np.sqrt(len(d)))
    result = analysis.paired_t(arm, reference)
    assert result.n == 5 and result.mean == pytest.approx(d.mean()) and result.std == pytest.approx(d.std(ddof=1))
    assert result.t == pytest.approx(t_hand) and result.p == pytest.approx(2 * stats.t.sf(abs(t_hand), df=4))
    assert result.t == pytest.approx(2.00, abs=0.005)  # seeds 0-4's look at 300k (2.3's table of the looks)
    assert np.isnan(analysis.paired_t(reference + 10.0, reference).t)  # no spread: no t


def test_the_readme_s_online_actor_t_is_the_ten_pairs_of_the_committed_runs() -> None:
    """The README's rule result (TD3 online against target actor, ten seed pairs at 300,000 steps), computed from
    results/ as notebook 03 computes it, to the digits the README prints."""
    from hw4lib import notebook, protocol

    reference = run_folders.load_runs(RESULTS / "td3")
    (arm,) = [a for a in notebook.arms(reference, RESULTS, at_step=protocol.TOTAL_STEPS) if a.name == "td3-online"]
    t = arm.paired()
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    assert t.n == 10 and f"+{t.mean:.1f} ± {t.std:.1f} (t = {t.t:.2f})" in readme.replace("\n  ", " ")
    assert f"{t.t:.2f}" == "3.08"


def test_performance_profile_is_monotone_one_below_zero_at_the_maximum() -> None:
    scores = np.array([300.0, 1200.0, 2500.0, 2500.0, 3100.0])
    taus = np.linspace(0.0, 3500.0, 351)
    fraction, low, high = analysis.performance_profile(scores, taus)
    assert np.all(np.diff(fraction) <= 0) and np.all(fraction[taus < scores.min()] == 1.0)
    assert np.all(fraction[taus >= scores.max()] == 0.0)
    assert fraction[taus == 2500.0] == pytest.approx(0.2)  # strictly above: the two runs at 2500 do not count
    assert fraction[taus == 2000.0] == pytest.approx(0.6)
    assert np.all(low <= high) and np.all((low <= fraction) & (fraction <= high))
    assert np.any(high - low > 0.3)  # a real band over five runs
    assert np.isnan(analysis.performance_profile(scores[:1], taus)[1]).all()


def test_plot_performance_profile_draws_each_group_with_its_band_from_five_runs() -> None:
    groups = {"A": np.array([1.0, 2.0, 3.0]), "B": np.array([2.0, 4.0, 6.0, 8.0, 9.0]), "empty": np.array([])}
    ax = plotting.plot_performance_profile(groups)
    lines = [line for line in ax.lines if not line.get_label().startswith("_")]
    assert [line.get_label() for line in lines] == ["A: 3 runs", "B: 5 runs"]
    taus, fraction = lines[1].get_data()
    assert np.allclose(fraction, analysis.performance_profile(groups["B"], taus)[0])
    assert fraction[0] == 1.0 and fraction[-1] == 0.0
    assert [c.get_label() for c in ax.collections] == ["B: 95% bootstrap CI over runs"]  # none for three runs
    with pytest.raises(ValueError, match="no scores"):
        plotting.plot_performance_profile({"empty": []})
    plt.close("all")


def hand_iqm(values: np.ndarray) -> float:
    k = int(0.25 * len(values))  # runs cut from each end
    return float(np.sort(values)[k:len(values) - k].mean())


def row(markdown: str, name: str) -> list[str]:
    """The cells of the markdown table row that starts with ``name``."""
    (line,) = [line for line in markdown.splitlines() if line.startswith(f"| {name} |")]
    return [cell.strip() for cell in line.strip("|").split(" | ")]


def test_run_scores_and_interval_table_on_the_committed_runs() -> None:
    runs = run_folders.load_runs(RESULTS / "td3")
    final, last_three = analysis.run_scores(runs, 300_000)
    hand = [evaluations_up_to(run.run_dir, 300_000) for run in runs if reached(run.run_dir, 300_000)]
    assert np.allclose(final, [ev[-1] for ev in hand]) and np.allclose(last_three, [np.mean(ev[-3:]) for ev in hand])
    done = [run for run in runs if reached(run.run_dir, 400_000)]
    assert not np.allclose(final[:len(done)], analysis.run_scores(done)[0])  # they go on to 400k: the cut matters
    short = run_folders.up_to(runs[0], 100_000)  # a run still short of 300k is left out there, counted at 100k
    assert len(analysis.run_scores([*runs, short], 300_000)[0]) == len(hand)
    assert analysis.run_scores([*runs, short], 100_000)[0][-1] == evaluations_up_to(runs[0].run_dir, 100_000)[-1]
    table = tables.interval_table(analysis.interval_estimates({"TD3": runs}, step=300_000))
    low, high = analysis.bootstrap_ci(final)
    cells = row(table, "TD3")
    assert cells[2] == str(len(hand)) and cells[3] == "95% CI"
    assert cells[4] == f"{hand_iqm(final):.1f} [{low:.1f}, {high:.1f}]"
    assert cells[5].startswith(f"{final.mean():.1f} [") and cells[6].startswith(f"{hand_iqm(last_three):.1f} [")
    assert r"final eval: IQM" in table.latex
    ddpg = run_folders.load_runs(RESULTS / "ddpg")
    with pytest.raises(ValueError, match="same seeds"):
        analysis.improvements([("paired, wrong seeds", runs[:2], ddpg[1:3], True)], step=300_000)


def test_summary_prints_interval_and_improvement_tables_and_writes_the_profile(summary_results) -> None:
    assert summary_results.code == 0
    out = summary_results.out
    head, new = out.split("### Interval estimates over runs (at step 300,000; runs short of it left out)\n")
    assert "### td3 (" in head and "Ablation td3-online" in head  # the per-seed tables are still there, first
    scores = {}  # from the CSVs: final and last-three score at 300k of every seed folder with an evaluation by then
    for name, folder in (("td3", RESULTS / "td3"), ("ddpg", RESULTS / "ddpg"), ("online", RESULTS / "ablations" /
                                                                                 "td3-online")):
        evaluations = {p.name: evaluations_up_to(p, 300_000) for p in sorted(folder.glob("seed*"))}
        scores[name] = {seed: (ev[-1], np.mean(ev[-3:])) for seed, ev in evaluations.items()
                        if reached(folder / seed, 300_000)}  # a run still short of 300k is left out
    for name in ("td3", "ddpg"):
        finals = np.array([final for final, _ in scores[name].values()])
        assert row(new, name)[2] == str(len(finals)) and row(new, name)[4].startswith(f"{hand_iqm(finals):.1f} [")
    poi = np.mean([1.0 if a > b else 0.5 if a == b else 0.0
                   for a, _ in scores["td3"].values() for b, _ in scores["ddpg"].values()])
    assert row(new, "td3 over ddpg")[4].startswith(f"{poi:.2f} [")
    # the arm against the reference runs of the same seeds, those of both that reached 300k (an evaluation there)
    paired = [seed for seed in scores["online"] if seed in scores["td3"]]
    d = np.array([scores["online"][s][1] - scores["td3"][s][1] for s in paired])
    t = d.mean() / (d.std(ddof=1) / np.sqrt(len(d)))
    online = row(new, "td3-online over td3")
    assert online[2] == f"{len(d)} / {len(d)}" and online[6].startswith(f"{d.mean():+.1f} ± {d.std(ddof=1):.1f}")
    assert f"(t = {t:.2f}, p = " in online[6]
    assert "td3-learning-starts-0" not in new  # it stopped at 100k
    # the figures at the default path, relative to where it ran; nothing written into results/
    assert out.rstrip().endswith("figure: build/summary/results.png\nperformance profile: "
                                 "build/summary/results_profile.png")
    figures = summary_results.folder / "build" / "summary"
    assert (figures / "results.png").stat().st_size > 0 and (figures / "results_profile.png").stat().st_size > 0
    assert summary_results.status_after == summary_results.status_before


def test_tables_latex_compiles_without_missing_characters(tmp_path) -> None:
    skip_without_xelatex()  # before loading the runs
    td3, ddpg = run_folders.load_runs(RESULTS / "td3"), run_folders.load_runs(RESULTS / "ddpg")
    found = [tables.interval_table(analysis.interval_estimates({"DDPG": ddpg, "TD3": td3}, step=300_000)),
             tables.improvement_table(analysis.improvements([("TD3 over DDPG", td3, ddpg, False),
                                                             ("TD3 over itself", td3, td3, True)], step=300_000))]
    assert_latex_compiles(tmp_path, *(t.latex for t in found))
    n = len(analysis.run_scores(td3, 300_000)[0])
    assert f"| +0.0 ({n} seeds, no t) |" in found[1]  # identical runs: zero spread, no t statistic
