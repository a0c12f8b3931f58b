"""What the figures and tables say about themselves: each legend label once, a reference point only
beside the algorithm it belongs to, a mark where the number of seeds changes, "95% CI" only where five
runs or more stand behind it (the range over the runs below that), captions of at most two lines."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")  # a test process, not a notebook: no display

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from hw4lib import analysis, notebook, plotting, protocol, sentences, tables  # noqa: E402
from hw4lib.runs import load_runs, up_to  # noqa: E402
from tests import legend_probe  # noqa: E402

RESULTS = protocol.ROOT / "results"
CAPTION_CHARS = 176  # two lines of the PDF's \small caption at the text width


@pytest.fixture(autouse=True)
def _close():
    yield
    plt.close("all")


def _labels(ax) -> list[str]:
    return [t.get_text() for t in ax.get_legend().get_texts()]


@pytest.fixture(scope="module")
def td3():
    return load_runs(RESULTS / "td3")


@pytest.fixture(scope="module")
def ddpg():
    return load_runs(RESULTS / "ddpg")


# ---- legends ---------------------------------------------------------------------------
@pytest.mark.slow
def test_every_figure_the_notebooks_draw_shows_each_legend_label_once(executed_notebooks, legend_log):
    figures = legend_probe.read(legend_log[0])
    with_legend = [f for f in figures if f]
    assert len(with_legend) >= 6, f"the probe saw {len(figures)} figures, {len(with_legend)} with a legend"
    assert not legend_probe.repeated(figures)


def test_every_figure_summary_draws_shows_each_legend_label_once(summary_results):
    assert summary_results.code == 0
    figures = summary_results.legends
    assert len(figures) == 2 and all(figures)  # the curves and the performance profile
    assert not legend_probe.repeated(figures)


def test_td3_beside_ddpg_as_notebook_03_draws_it_names_each_label_once(td3, ddpg):
    _, ax = plt.subplots()
    plotting.plot_evaluations(td3, ax=ax, label="TD3", reference=True)
    plotting.plot_evaluations(ddpg, ax=ax, label="DDPG")
    labels = _labels(ax)
    assert len(labels) == len(set(labels)) == 5  # two groups x (mean, band) and the TD3 paper's points
    assert sum("TD3 paper" in label for label in labels) == 1


def test_the_td3_papers_points_go_beside_td3_only(td3, ddpg):
    ax = plotting.plot_evaluations(ddpg, label="DDPG", reference=True)
    assert not any("paper" in label for label in _labels(ax))
    assert not [line for line in ax.lines if line.get_gid() == "td3-paper-reference"]
    fig = plotting.compare_algorithms({"DDPG": ddpg, "TD3": td3})
    (legend,) = fig.legends  # the evaluation panel's, under both panels
    assert sum("TD3 paper" in t.get_text() for t in legend.get_texts()) == 1


def test_where_the_number_of_seeds_changes_the_curve_says_so(td3):
    ends = sorted({int(run.evaluations["step"][-1]) for run in td3})
    assert ends == [300_000, 400_000]  # seeds 0-4 extended to 400k, seeds 5-9 end at 300k
    ax = plotting.plot_evaluations(td3, label="TD3", reference=False)
    marks = [line for line in ax.lines if line.get_gid() == "seed-count-change"]
    assert [float(line.get_xdata()[0]) for line in marks] == [305_000.0]  # the first step with 5 seeds
    assert "TD3: mean of 10 seeds, 5 from 305k" in _labels(ax)
    # where 5 seeds remain the band is still a 95% CI; one seed alone: no band at all
    assert "TD3: 95% bootstrap CI over seeds" in _labels(ax)


def test_one_seed_is_one_seed_in_every_label(td3):
    ax = plotting.plot_evaluations(td3[:1], label="TD3", reference=False)
    assert _labels(ax) == ["TD3: mean of 1 seed"]  # and no band: one seed has no spread
    ax = plotting.plot_training_returns(td3[:1], label="TD3")
    assert "TD3: mean of 1 seed" in _labels(ax)
    ax = plotting.plot_performance_profile({"TD3": analysis.run_scores(td3[:1])[0]})
    assert "TD3: 1 run" in _labels(ax)


# ---- intervals: "95% CI" only with five runs or more ---------------------------------
def test_interval_table_says_range_under_five_runs_and_95_ci_from_five(td3):
    three, five = [up_to(r, 300_000) for r in td3[:3]], [up_to(r, 300_000) for r in td3[:5]]
    table = str(tables.interval_table(analysis.interval_estimates({"three": three, "five": five})))
    header = table.splitlines()[0]
    assert "95% CI" not in header, header  # it stands over the three-run row too
    rows = {line.split(" | ")[0].strip("| "): line for line in table.splitlines() if line.startswith("| ")}
    assert "| range |" in rows["three"] and "95% CI" not in rows["three"], rows["three"]
    assert "| 95% CI |" in rows["five"]
    finals = analysis.run_scores(three)[0]
    assert f"[{finals.min():.1f}, {finals.max():.1f}]" in rows["three"]  # the range is min and max


def test_probability_of_improvement_has_no_interval_under_five_runs_a_side(td3, ddpg):
    (few,) = analysis.improvements([("x", td3[:3], ddpg[:3], False)], 300_000)
    (enough,) = analysis.improvements([("y", td3, ddpg, False)], 300_000)
    assert few.probability["final eval"].kind == "" and np.isnan(few.probability["final eval"].low)
    assert enough.probability["final eval"].kind == analysis.CI
    table = str(tables.improvement_table([few, enough]))
    assert "| x | " in table and "95% CI" not in [line for line in table.splitlines() if line.startswith("| x")][0]


def test_the_evaluation_band_under_five_seeds_is_their_range(td3):
    three = [up_to(r, 300_000) for r in td3[:3]]
    summary = analysis.evaluation_summary(three)
    table = np.array([r.evaluations["mean_return"] for r in three])
    np.testing.assert_allclose(summary["low"], table.min(axis=0))
    np.testing.assert_allclose(summary["high"], table.max(axis=0))
    ax = plotting.plot_evaluations(three, label="TD3", reference=False)
    assert "TD3: range over seeds" in _labels(ax) and not any("CI" in label for label in _labels(ax))


def test_the_notebook_sentences_name_the_interval_they_give():
    assert sentences.interval_text(np.array([1.0, 2.0, 3.0])).endswith("[range 1.0, 3.0] over 3 seeds")
    assert "[95% CI " in sentences.interval_text(np.arange(10.0))
    assert "range of the mean" in sentences.spread(np.array([1.0, 2.0, 3.0]))
    assert "95% CI of the mean" in sentences.spread(np.arange(10.0))


def test_the_probability_sentence_says_which_side_its_interval_puts_ahead():
    def said(low, point, high, kind=analysis.CI):
        p = analysis.Estimate(point, low, high, kind)
        c = analysis.Improvement("ours over peer", ((300_000,), (300_000,)), (10, 10), {"last three": p}, None)
        return sentences.probability_text(c)

    assert said(0.28, 0.56, 0.82) == ("P(ours > peer) = 0.56 [95% CI 0.28, 0.82]: the interval holds 0.5, "
                                      "so these runs do not tell the two apart")
    assert said(0.00, 0.12, 0.35).endswith(": the interval lies below 0.5, so peer is ahead")
    assert said(0.61, 0.80, 0.95).endswith(": the interval lies above 0.5, so ours is ahead")
    nothing = float("nan")
    assert said(nothing, 0.75, nothing, kind="") == "P(ours > peer) = 0.75 (no interval under five runs a side)"


# ---- captions ---------------------------------------------------------------------------
def test_every_table_caption_is_at_most_two_lines(td3, ddpg):
    cut = [up_to(r, 300_000) for r in td3]
    s = analysis.summary({"TD3": cut, "DDPG": ddpg}, versus=[("TD3", "DDPG")], step=300_000)
    arm = analysis.ablation("arm", cut[:3], cut[:3])
    found = [*tables.summary_tables(s), tables.display_table(analysis.results_table(cut)),
             tables.hyperparameter_table(td3[0], meanings=False), tables.hyperparameter_table(td3[0]),
             tables.ablation_table(arm), tables.spread_table(analysis.evaluation_spread(cut), 10, 100_000),
             notebook.exploring_actor({"td3": td3, "ddpg": ddpg}, RESULTS), sentences.run_listing(td3)]
    long = []
    for table in found:
        caption = str(table).split("\n\n", 1)[1] if "\n\n" in str(table) else ""
        long += [(len(caption), caption)] if len(caption) > CAPTION_CHARS else []
    assert not long, long
