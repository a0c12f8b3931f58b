"""The reference PDF held to its runs: every headline number that 2.2 and 2.3 print from the committed runs in
results/, and the README's result tables, against statistics this file computes from the run folders' CSVs
itself (the csv module, numpy and scipy: none of hw4lib's loading, cutting or tables).

The notebooks are the ones the session executed on results/ (conftest's ``reference_notebooks``, the cells the
PDF is made of). A printed number agrees with its statistic when it is that statistic rounded as printed (to
its last digit, a "k" read as thousands, "min" and "h" as wall time)."""

from __future__ import annotations

import csv
import functools
import json
import re
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from tests.test_notebooks_hopper import markdown

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results"
STEP = 300_000            # where 2.2 and 2.3 compare (the ten-seed protocol's budget)
GOAL = 1500               # the handout's mark (2.3)
RESAMPLES, SEED = 10_000, 0  # the percentile bootstrap the tables state: 10,000 resamples, seed 0
GROUPS = {"td3": RESULTS / "td3", "ddpg": RESULTS / "ddpg", "td3-online": RESULTS / "ablations" / "td3-online",
          "ddpg-online": RESULTS / "ablations" / "ddpg-online", "sb3-td3": RESULTS / "peers" / "sb3-td3"}


# ---- the statistics, from the CSVs ---------------------------------------------------------
def _rows(path: Path) -> list[dict[str, float]]:
    with open(path, newline="") as f:
        return [{k: float(v) for k, v in row.items() if k != "returns"} | {"returns": row.get("returns", "")}
                for row in csv.DictReader(f)]


def seed_folders(group: str) -> list[Path]:
    return sorted((p for p in GROUPS[group].glob("seed*") if (p / "evaluations.csv").exists()),
                  key=lambda p: int(p.name[4:]))


@functools.cache  # every table and sentence reads the same rows: each run's CSVs are read once per step
def per_seed(folder: Path, step: int | None = STEP) -> dict[str, float | None]:
    """One run's row of the results table, as it stood at ``step`` (None: at its end)."""
    evaluations, episodes = _rows(folder / "evaluations.csv"), _rows(folder / "episodes.csv")
    metadata = json.loads((folder / "metadata.json").read_text())
    longer = step is not None and max(metadata["step"], evaluations[-1]["step"], episodes[-1]["step"]) > step
    if step is not None:
        evaluations = [r for r in evaluations if r["step"] <= step]
        episodes = [r for r in episodes if r["step"] <= step]
    means = [r["mean_return"] for r in evaluations]
    best = int(np.argmax(means))
    above = [r for r in evaluations if r["mean_return"] >= GOAL]
    walls = [evaluations[-1]["wall_time"], episodes[-1]["wall_time"]] + ([] if longer else [metadata["wall_time"]])
    return {"final": means[-1], "final_step": evaluations[-1]["step"], "best": means[best],
            "best_step": evaluations[best]["step"], "train": float(np.mean([r["return"] for r in episodes[-10:]])),
            "goal_step": above[0]["step"] if above else None, "goal_time": above[0]["wall_time"] if above else None,
            "wall": max(walls), "last_three": float(np.mean(means[-3:])),
            "first_episode": float(evaluations[-1]["returns"].split(";")[0])}


def column(group: str, key: str, step: int | None = STEP) -> np.ndarray:
    return np.array([per_seed(folder, step)[key] for folder in seed_folders(group)], dtype=float)


def iqm(x: np.ndarray, axis: int = -1) -> np.ndarray:
    return stats.trim_mean(x, 0.25, axis=axis)


def interval(samples: tuple[np.ndarray, ...], statistic) -> tuple[float, float]:
    ci = stats.bootstrap(samples, statistic, paired=False, method="percentile", confidence_level=0.95,
                         n_resamples=RESAMPLES, rng=SEED, vectorized=True).confidence_interval
    return float(ci.low), float(ci.high)


def with_interval(x: np.ndarray, statistic) -> tuple[float, float, float]:
    return (float(statistic(x)), *interval((x,), statistic))


def p_improvement(x: np.ndarray, y: np.ndarray, axis: int = -1) -> np.ndarray:
    """P(X > Y), ties half, over every (x, y) pair."""
    x, y = np.moveaxis(x, axis, -1)[..., :, None], np.moveaxis(y, axis, -1)[..., None, :]
    return np.mean((x > y) + 0.5 * (x == y), axis=(-2, -1))


def improvement(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    return (float(p_improvement(x, y)), *interval((x, y), p_improvement))


def estimates(group: str) -> list[tuple[float, float, float]]:
    """The interval table's four cells: final eval IQM, mean; last three IQM, mean."""
    final, three = column(group, "final"), column(group, "last_three")
    return [with_interval(final, iqm), with_interval(final, np.mean), with_interval(three, iqm),
            with_interval(three, np.mean)]


# ---- the printed numbers -----------------------------------------------------------------------
NUMBER = re.compile(r"([+\-–]?\d[\d,]*(?:\.\d+)?)(?:\s*(k|min|h)\b)?")


def agrees(printed: str, value: float) -> bool:
    """``printed`` (one number, with its unit) is ``value`` rounded as printed."""
    match = NUMBER.fullmatch(printed.strip())
    assert match, f"not one number: {printed!r}"
    digits, unit = match.group(1).replace(",", "").replace("–", "-"), match.group(2)
    scale = {"k": 1000.0, "min": 60.0, "h": 3600.0, None: 1.0}[unit]
    decimals = len(digits.split(".")[1]) if "." in digits else 0
    return abs(float(digits) * scale - value) <= (0.5 * 10 ** -decimals + 1e-9) * scale


def numbers(cell: str) -> list[str]:
    """The numbers of a table cell or a sentence, each with its unit."""
    return [m.group(0) for m in NUMBER.finditer(cell)]


def check(cell: str, *values: float | None, where: str) -> None:
    """The numbers of ``cell`` are ``values``, in order (None: a number that is not checked)."""
    found = numbers(cell)
    assert len(found) == len(values), f"{where}: {cell!r} holds {found}, expected {len(values)} numbers"
    for printed, value in zip(found, values):
        assert value is None or agrees(printed, value), f"{where}: printed {printed!r}, the runs give {value:.4f}"


def table(text: str, header: str) -> dict[str, list[str]]:
    """The markdown table whose header row starts with ``header``: its rows' cells by their first cell."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(f"| {header}"))
    rows = {}
    for line in lines[start + 2:]:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        rows[cells[0]] = cells[1:]
    return rows


def tables(text: str, header: str) -> list[dict[str, list[str]]]:
    """Every markdown table of ``text`` whose header row starts with ``header``, in order."""
    parts = text.split(f"\n| {header}")
    return [table(f"| {header}" + part, header) for part in parts[1:]]


def check_estimates(row: list[str], group: str, where: str) -> None:
    assert row[:-4] == [f"{STEP:,}", str(len(seed_folders(group))), "95% CI"], where
    for cell, (point, low, high) in zip(row[-4:], estimates(group)):
        check(cell, point, low, high, where=f"{where}: {cell}")


def check_improvement(row: list[str], x: str, y: str, where: str) -> None:
    final, three = row[-3:-1]
    check(final, *improvement(column(x, "final"), column(y, "final")), where=f"{where}, final eval")
    check(three, *improvement(column(x, "last_three"), column(y, "last_three")), where=f"{where}, last three")


def paired(arm: str, reference: str) -> tuple[float, float, float]:
    """Seed-paired last-three differences arm - reference at STEP: mean, std, t."""
    a, b = column(arm, "last_three"), column(reference, "last_three")
    d = a - b
    return float(d.mean()), float(d.std(ddof=1)), float(stats.ttest_rel(a, b).statistic)


# ---- 2.2 and 2.3 -------------------------------------------------------------------------------
def check_per_seed_table(rows: dict[str, list[str]], group: str) -> None:
    seeds = [per_seed(folder) for folder in seed_folders(group)]
    assert list(rows) == [str(s) for s in range(len(seeds))] + ["mean", "± std"], list(rows)
    for s, values in enumerate(seeds):
        final, best, train, goal, wall = rows[str(s)]
        where = f"{group} seed {s}"
        check(final, values["final"], where=where)
        check(best, values["best"], values["best_step"], where=where)
        check(train, values["train"], where=where)
        check(goal, values["goal_step"], values["goal_time"], where=where)
        check(wall, values["wall"], where=where)
    for row, pick in (("mean", np.mean), ("± std", lambda v: np.std(v, ddof=1))):
        final, best, train, goal, wall = rows[row]
        where = f"{group} {row}"
        value = {key: float(pick([v[key] for v in seeds])) for key in ("final", "best", "best_step", "train", "wall")}
        check(final, value["final"], where=where)
        check(best, value["best"], value["best_step"], where=where)
        check(train, value["train"], where=where)
        reached = [v for v in seeds if v["goal_step"] is not None]
        goal_values = [float(pick([v[k] for v in reached])) for k in ("goal_step", "goal_time")]
        check(goal, *goal_values, *([len(reached), len(seeds)] if row == "± std" else []), where=where)
        check(wall, value["wall"], where=where)


def check_prose(text: str, group: str, name: str) -> None:
    final = column(group, "final")
    mean_ci = interval((final,), np.mean)
    sentence = next(line for line in text.splitlines() if line.startswith(f"At {STEP:,} steps {name}'s final"))
    head = sentence[:sentence.index(" over ")]
    point, low, high = with_interval(final, iqm)
    check(head[len(f"At {STEP:,} steps {name}'s final evaluation is"):], final.mean(), final.std(ddof=1), 95,
          *mean_ci, point, 95, low, high, where=f"{name}'s results sentence")
    ends = int((final >= GOAL).sum())
    assert f"over {len(final)} seeds. {ends} of {len(final)} seeds end at or above" in sentence, sentence


def test_every_headline_number_of_2_2_is_what_results_ddpg_gives(reference_notebooks):
    text = markdown(reference_notebooks["02_ddpg_hopper.ipynb"])
    check_per_seed_table(table(text, "seed | final eval return"), "ddpg")
    check_estimates(table(text, "runs | last eval step")["DDPG"], "ddpg", "2.2's interval table")
    check_prose(text, "ddpg", "DDPG")
    best = column("ddpg", "best")
    passed = int(sum(per_seed(f)["goal_step"] is not None for f in seed_folders("ddpg")))
    sentence = next(line for line in text.splitlines() if line.startswith(f"At {STEP:,} steps DDPG's final"))
    assert f", and {passed} passed {GOAL} at some evaluation" in sentence, sentence
    tail = sentence[sentence.index("(best evaluation per seed: ") + 27:]
    tail = tail[:tail.index("])")]
    check(tail, best.mean(), best.std(ddof=1), 95, *interval((best,), np.mean), where="DDPG's best-evaluation clause")
    check_video_line(text, "ddpg", "DDPG")


def check_video_line(text: str, group: str, name: str) -> None:
    """The filmed seed: the best final evaluation at the runs' end, and its first evaluation episode."""
    ends = [per_seed(folder, None) for folder in seed_folders(group)]
    best = int(np.argmax([v["final"] for v in ends]))
    line = next(line for line in text.splitlines() if line.startswith(f"{name} seed "))
    assert line.startswith(f"{name} seed {best}, the best final evaluation: "), line
    check(line[len(f"{name} seed {best}"):], ends[best]["final"], ends[best]["final_step"],
          ends[best]["first_episode"], where=f"{name}'s video line")


def test_every_headline_number_of_2_3_is_what_results_td3_ablations_and_peers_give(reference_notebooks):
    text = markdown(reference_notebooks["03_td3_hopper.ipynb"])
    check_per_seed_table(table(text, "seed | final eval return"), "td3")
    results, peer = tables(text, "runs | last eval step")[:2]
    check_estimates(results["TD3"], "td3", "2.3's interval table")
    check_estimates(results["DDPG"], "ddpg", "2.3's interval table")
    check_improvement(table(text, "X over Y")["TD3 over DDPG"], "td3", "ddpg", "P(TD3 > DDPG)")
    check_prose(text, "td3", "TD3")
    sentence = next(line for line in text.splitlines() if line.startswith(f"At {STEP:,} steps TD3's final"))
    assert f"(lowest {column('td3', 'final').min():.1f})" in sentence, sentence
    clause = sentence[sentence.index("with probability"):]
    clause = clause[:clause.index("]")]
    point, low, high = improvement(column("td3", "final"), column("ddpg", "final"))
    check(clause, point, 95, low, high, where="P(TD3 > DDPG) clause")
    # which actor explores: the paired look at 300,000 steps
    actors = table(text, "algorithm | pairs")
    for row, (arm, reference) in (("TD3", ("td3-online", "td3")), ("DDPG", ("ddpg-online", "ddpg"))):
        mean, std, t = paired(arm, reference)
        pairs, difference, printed_t = actors[row][:3]
        assert pairs == str(len(seed_folders(arm))), row
        check(difference, mean, std, where=f"{row}'s online - target")
        check(printed_t, t, where=f"{row}'s paired t")
    # against the peer
    for row, group in (("TD3, target actor", "td3"), ("TD3, online actor", "td3-online"), ("SB3 TD3", "sb3-td3")):
        check_estimates(peer[row], group, f"the peer table's {row}")
    versus = tables(text, "X over Y")[1]
    check_improvement(versus["TD3, target actor over SB3 TD3"], "td3", "sb3-td3", "P(target > SB3)")
    check_improvement(versus["TD3, online actor over SB3 TD3"], "td3-online", "sb3-td3", "P(online > SB3)")
    check_video_line(text, "td3", "TD3")


# ---- the README ----------------------------------------------------------------------------
README_GROUPS = {"results/td3": "td3", "ablations/td3-online": "td3-online", "results/ddpg": "ddpg",
                 "results/peers/sb3-td3": "sb3-td3"}


def readme_group(label: str) -> str:
    return README_GROUPS[re.search(r"`([^`]+)`", label).group(1)]


def test_the_readmes_result_tables_and_paired_looks_are_what_results_gives():
    readme = (ROOT / "README.md").read_text()
    results = table(readme, "runs | n | final eval: IQM | final eval: mean")
    assert len(results) == 3
    for label, row in results.items():
        group = readme_group(label)
        assert row[0] == str(len(seed_folders(group))), label
        for cell, (point, low, high) in zip(row[1:], estimates(group)):
            check(cell, point, low, high, where=f"README: {label}")
    peer = table(readme, "runs | n | final eval: IQM | last three: IQM")
    assert len(peer) == 3
    for label, row in peer.items():
        group = readme_group(label)
        final_iqm, _, three_iqm, _ = estimates(group)
        check(row[1], *final_iqm, where=f"README: {label}")
        check(row[2], *three_iqm, where=f"README: {label}")
        if group != "sb3-td3":
            check(row[3], *improvement(column(group, "last_three"), column("sb3-td3", "last_three")),
                  where=f"README: P({label} > SB3)")
    flat = " ".join(readme.split())
    for arm, reference, words in (("td3-online", "td3", "handout's target actor by "),
                                  ("ddpg-online", "ddpg", "scored ")):
        said = re.search(re.escape(words) + r"(\S+ ± \S+)(?: against it)? \(t = (\S+?)[;)]", flat)
        assert said, f"README: no paired look of {arm} after {words!r}"
        check(" ".join(said.groups()), *paired(arm, reference), where=f"README: {arm} - {reference}")


@pytest.mark.parametrize("group", list(GROUPS))
def test_every_group_has_ten_seeds_trained_to_the_step_the_tables_compare(group):
    folders = seed_folders(group)
    assert [f.name for f in folders] == [f"seed{s}" for s in range(10)]
    assert all(per_seed(f, None)["final_step"] >= STEP for f in folders)
