"""Tables for the notebooks and the PDF, in one place: a ``Table`` is markdown in Jupyter and a LaTeX
``tabular`` that fits the text width in the PDF (nbconvert's LaTeX exporter prefers ``text/latex``).
Everything here formats numbers it is given; computing them is ``analysis``'s job.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import fields
from typing import Any

import numpy as np

from .analysis import CI, MIN_RUNS_FOR_CI, RANGE, SCORE_NAMES, Ablation, Estimate, GroupEstimates, Improvement, \
    ResultsTable, \
    Spread, Summary
from .config import field_help
from .protocol import VALUE_BIAS_EPISODES, VALUE_BIAS_MARGIN
from .rollout import ValueBias
from .runs import Run


class Table(str):
    """Markdown text that Jupyter shows as a table and nbconvert's LaTeX/PDF
    exporter as a LaTeX ``tabular`` (it prefers ``text/latex`` to markdown)."""

    latex: str

    def __new__(cls, markdown: str, latex: str) -> Table:
        table = super().__new__(cls, markdown)
        table.latex = latex
        return table

    def _repr_markdown_(self) -> str:
        return str(self)

    def _repr_latex_(self) -> str:
        return self.latex

    def _repr_pretty_(self, printer: Any, cycle: bool) -> None:
        printer.text(str(self))


_LATEX_ESCAPES = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
                  "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}",
                  "±": r"$\pm$", "≥": r"$\geq$", "≤": r"$\leq$", "\u00a0": "~"}
_NBSP = "\u00a0"  # a space the PDF's tables do not wrap at (LaTeX's ~)


def _latex_escape(text: str) -> str:
    return "".join(_LATEX_ESCAPES.get(ch, ch) for ch in text)


def _markdown_escape(text: str) -> str:
    return text.replace("|", r"\|").replace(_NBSP, " ")


# The PDF's tables: \small in the report's condensed table font (hw4lib/templates; plain \small elsewhere),
# each column at most as wide as its share of the text width, longer cells wrapped at spaces in a \parbox,
# so a table keeps a readable font instead of being shrunk to the margins. Widths are estimated from the
# characters (TABLE_EM_PER_CHAR em each) against TABLE_WIDTH_EM, the text width at \small with a margin;
# adjustbox (loaded by nbconvert's template) still shrinks a table whose estimate was short.
TABLE_WIDTH_EM = 46.0
TABLE_EM_PER_CHAR = 0.56
_TABLE_COLSEP_EM = 1.2  # \tabcolsep on both sides of a column, at \small


def _column_caps(columns: Sequence[Sequence[str]], width_em: float) -> list[float]:
    """Width in em per column of plain-text cells: the natural widths, the widest cut down (never below a
    column's longest word; ``_NBSP`` joins words) until the columns and their separators fit ``width_em``."""
    natural = [max(len(cell) for cell in cells) * TABLE_EM_PER_CHAR for cells in columns]
    floor = [max((len(w) for cell in cells for w in cell.split(" ")), default=1) * TABLE_EM_PER_CHAR
             for cells in columns]
    caps = list(natural)
    room = width_em - _TABLE_COLSEP_EM * len(caps)
    while sum(caps) > room:
        shrinkable = [j for j, c in enumerate(caps) if c > floor[j] + 1e-9]
        if not shrinkable:
            break
        widest = max(caps[j] for j in shrinkable)
        top = [j for j in shrinkable if caps[j] >= widest - 1e-9]
        others = [caps[j] for j in shrinkable if caps[j] < widest - 1e-9]
        # lower the widest columns together, to the next width or just far enough to fit
        target = max(max(others, default=0.0), widest - (sum(caps) - room) / len(top))
        for j in top:
            caps[j] = max(floor[j], target)
    return caps


def _wrap(text: str, latex: str, cap_em: float) -> str:
    """The LaTeX of cell ``text`` in a ragged paragraph ``cap_em`` wide when it is wider."""
    fits = len(text) * TABLE_EM_PER_CHAR <= cap_em + 1e-9
    return latex if fits else r"\parbox[t]{" + f"{cap_em:.1f}em" + r"}{\raggedright " + latex + r"\strut}"


def make_table(header: Sequence[Any], rows: Sequence[Sequence[Any]], *, caption: str = "",
               widths: Sequence[float] | None = None, latex_cells: Sequence[Sequence[str]] | None = None,
               colspec: str | None = None, float_: bool = False) -> Table:
    """A notebook table from text cells: markdown in Jupyter, in the PDF a tabular of the escaped cells that
    fits the text width as above (``widths``: each column's share of it). ``colspec``, ``latex_cells``: the
    column types and LaTeX cells as given, for a caller that sets its own widths; ``float_``: a LaTeX float
    that may move to the next page top, so a long table leaves no gap."""
    header, cells = [str(h) for h in header], [[str(c) for c in row] for row in rows]
    lines = ["| " + " | ".join(_markdown_escape(h) for h in header) + " |",
             "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(_markdown_escape(c) for c in row) + " |" for row in cells]
    markdown = "\n".join(lines) + (f"\n\n{caption}" if caption else "")
    latex_header = [_latex_escape(h) for h in header]
    latex_cells = [list(row) for row in (latex_cells or [[_latex_escape(c) for c in row] for row in cells])]
    if colspec is None:
        colspec = "l" * len(header)
        caps = (_column_caps(list(zip(header, *cells)), TABLE_WIDTH_EM) if widths is None else
                [w * (TABLE_WIDTH_EM - _TABLE_COLSEP_EM * len(header)) for w in widths])
        latex_header = [_wrap(h, tex, cap) for h, tex, cap in zip(header, latex_header, caps)]
        latex_cells = [[_wrap(c, tex, cap) for c, tex, cap in zip(row, latex_row, caps)]
                       for row, latex_row in zip(cells, latex_cells)]
    body = [r"\begin{table}[!htbp]" if float_ else "", r"\begin{center}",
            r"{\small\ifdefined\hwtablefont\hwtablefont\fi",
            r"\begin{adjustbox}{max width=\linewidth}",
            r"\begin{tabular}{" + colspec + "}", r"\hline",
            " & ".join(latex_header) + r" \\", r"\hline"]
    body += [" & ".join(row) + r" \\" for row in latex_cells]
    body += [r"\hline", r"\end{tabular}", r"\end{adjustbox}}", r"\end{center}"]
    if caption:
        body.append(r"{\small\noindent " + _latex_escape(caption) + r"\par}")
    if float_:
        body.append(r"\end{table}")
    return Table(markdown, "\n".join(line for line in body if line))


def count(n: int, noun: str) -> str:
    """"1 seed", "3 seeds": a number with its noun."""
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def _seconds(value: float) -> str:
    return f"{value:.0f} s" if value < 120 else f"{value / 60:.1f} min" if value < 7200 else f"{value / 3600:.2f} h"


def _steps_short(value: float) -> str:
    """An env step count in thousands: 235k, or 74.2k when not a whole thousand."""
    if float(value).is_integer() and int(value) % 1000 == 0:
        return f"{int(value) // 1000:,}k" if value else "0"
    return f"{value / 1000:,.1f}k"


def display_table(table: ResultsTable) -> Table:
    """``analysis.results_table`` rows as six columns that fit the PDF's text width: each value beside its
    step, a step column that is the same for every seed moved into the caption, and two last rows: the
    mean and the sample std over seeds (the threshold column: over the seeds that reached it)."""
    seeds, s = table.seeds, table.summary
    same_final = len(seeds) > 1 and len({r["final_step"] for r in seeds}) == 1
    same_total = len(seeds) > 1 and len({r["total_steps"] for r in seeds}) == 1 and all(
        r["status"] == "complete" for r in seeds)  # else each row says how far it got, of what budget
    one = "{:.1f}".format
    final = [("final_return", one)] + ([] if same_final else [("final_step", _steps_short)])
    trained = ([] if same_total else [("total_steps", _trained)]) + [("wall_time", _seconds)]
    best = [("best_return", one), ("best_step", _steps_short)]

    def cell(row: Mapping[str, Any], *columns: tuple[str, Any], sep: str, pm: str = "", missing: str = "–") -> str:
        values = [row[key] for key, _ in columns]
        return missing if None in values else sep.join((pm + unit(v)).replace(" ", _NBSP)
                                                       for v, (_, unit) in zip(values, columns))

    # the summary as two rows: the means, then the stds ("±" before each) and over how many seeds; a value
    # and its step stay on one line in the PDF (non-breaking spaces), the std row may break after a comma
    mean, std = ({k: v[i] if isinstance(v, tuple) else v for k, v in s.items()} for i in (0, 1))
    cells = []
    glued = (f"{_NBSP}at{_NBSP}", f",{_NBSP}", "")
    for r, name, (at, comma, pm) in [(_with_status(r), str(r["seed"]), glued) for r in seeds] + [
            (mean, "mean", glued), (std, f"±{_NBSP}std", (", ", ", ", "± "))]:
        first = cell(r, ("steps_to_threshold", _steps_short), ("time_to_threshold", _seconds), sep=comma, pm=pm,
                     missing="not reached")
        if r is std:
            first = "" if s["steps_to_threshold"] is None else f"{first} ({s['reached']}{_NBSP}reached)"
        elif r is mean and s["steps_to_threshold"] is None:
            first += f" ({s['reached']})"
        cells.append([name, cell(r, *final, sep=at, pm=pm), cell(r, *best, sep=at, pm=pm),
                      cell(r, ("training_return", one), sep=comma, pm=pm), first, cell(r, *trained, sep=comma, pm=pm)])
        if s["threshold"] is None:  # no reference return for this env: no column
            del cells[-1][4]
    same = ", ".join(x for x in (f"{seeds[0]['total_steps']:,} steps" if same_total else "",
                                 f"last evaluation at {seeds[0]['final_step']:,}" if same_final else "") if x)
    threshold = s["threshold"]
    short = [r for r in seeds if r["short"]]
    caption = ((f"All seeds: {same}. " if same else "")
               + "Best: the highest evaluation; train return: with exploration noise; k: 1,000 steps; last two "
               "rows: mean and std" + (f", of the {count(len(seeds) - len(short), 'seed')} that reached "
                                       f"{s['step']:,} steps, each as it stood there; short of it, at "
                                       f"{'its' if len(short) == 1 else 'their'} last evaluation and left out: "
                                       f"{seeds_text([r['seed'] for r in short])}" if short else "") + ".")
    header = ["seed", "final eval return" if same_final else "final eval return, at step",
              "best eval return, at step", "train return (last 10)"]
    header += [] if threshold is None else [f"first eval ≥ {threshold:g}: step, time"]
    header += ["wall time" if same_total else "trained: steps, wall time"]
    return make_table(header, cells, caption=caption)


def _trained(value: Any) -> str:
    """The steps trained, and for a run not complete its budget and status: '2.5k of 4k, stopped'."""
    if isinstance(value, tuple):
        steps, budget, status = value
        return f"{_steps_short(steps)} of {_steps_short(budget)}, {_STATUS_SHOWN[status]}"
    return _steps_short(value)


_STATUS_SHOWN = {"running": "training", "stopped": "stopped"}


def _with_status(row: Mapping[str, Any]) -> Mapping[str, Any]:
    """A run's row with, where it is not complete, its steps trained joined to its budget and status."""
    if row["status"] == "complete":
        return row
    return {**row, "total_steps": (row["total_steps"], row["budget"], row["status"])}


_SYMBOLS = {  # field -> (markdown math, LaTeX math): the handout's names (Algorithms 1 and 2)
    "gamma": ("γ", r"$\gamma$"), "tau": ("τ", r"$\tau$"), "actor_lr": ("λ", r"$\lambda$"),
    "critic_lr": ("η", r"$\eta$"), "exploration_noise": ("σ", r"$\sigma$"), "buffer_size": ("N", "$N$"),
    "batch_size": ("M", "$M$"), "noise_clip": ("c", "$c$"), "target_noise": ("σ'", r"$\sigma'$"),
    "policy_delay": ("n", "$n$"),
}
_DEVIATIONS = ("learning_starts", "behavior_actor")


def _value(value: Any) -> str:
    if isinstance(value, tuple):
        return "(" + ", ".join(str(v) for v in value) + ")"
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, int) and not isinstance(value, bool):
        return f"{value:,}"
    return str(value)


def hyperparameter_table(run: Run, *, meanings: bool = True) -> Table:
    """The run's agent config and training budget, the handout's symbol beside each field, the two
    deviations from the handout (``learning_starts``, ``behavior_actor``) marked. ``meanings=False``: no
    meaning column, the rows in two halves side by side (a quarter of the height, for the answers)."""
    config, train = run.agent_config, run.train_config
    cells, latex_cells = [], []
    rows = [(f.name, getattr(config, f.name), field_help(type(config))[f.name][1]) for f in fields(config)]
    rows += [(name, getattr(train, name), field_help(type(train))[name][1])
             for name in ("env_id", "total_steps", "eval_every", "eval_episodes")]
    for name, value, meaning in rows:
        symbol_md, symbol_tex = _SYMBOLS.get(name, ("", ""))
        if name in _DEVIATIONS:
            meaning = meaning.removeprefix("deviation: ").removeprefix("deviation switch: ")
            cells.append([f"**{name}**", "deviation", _value(value), meaning])
            latex_cells.append([r"\textbf{" + _latex_escape(name) + "}", "deviation"])
        else:
            cells.append([f"`{name}`", symbol_md, _value(value), meaning])
            latex_cells.append([r"\texttt{" + _latex_escape(name) + "}", symbol_tex])
        latex_cells[-1] += [_latex_escape(_value(value)), _latex_escape(meaning)]
    caption = (f"{run.algo.upper()} config of {run.run_dir.name} (seed {train.seed}); in bold the two deviations "
               "from the handout: learning_starts (uniform-random warm-up) and behavior_actor (which actor explores).")
    if meanings:  # a paragraph column for the long meanings
        return make_table(["field", "symbol", "value", "meaning"], cells, latex_cells=latex_cells, caption=caption,
                          colspec=r"lllp{0.5\linewidth}", float_=True)
    half = (len(cells) + 1) // 2
    pad = [["", "", ""]] * (2 * half - len(cells))

    def halves(table: list[list[str]]) -> list[list[str]]:
        rows = [row[:3] for row in table] + pad
        return [left + right for left, right in zip(rows[:half], rows[half:])]

    return make_table(["field", "symbol", "value"] * 2, halves(cells), latex_cells=halves(latex_cells),
                      caption=caption, colspec="lll|lll")


# ---- the analysis's numbers as tables ------------------------------------------------
def _steps_span(steps: tuple[int, ...]) -> str:
    return "–" if not steps else f"{steps[0]:,}" if len(steps) == 1 else f"{steps[0]:,}–{steps[-1]:,}"


def _interval(e: Estimate, digits: int = 1) -> str:
    if not np.isfinite(e.point):
        return "–"
    bounds = f" [{e.low:.{digits}f}, {e.high:.{digits}f}]" if e.kind else ""
    return f"{e.point:.{digits}f}{bounds}"


def _kind(estimates: Sequence[Estimate]) -> str:
    """What a row's brackets hold: the interval of its estimates (one kind per row: one n per row)."""
    return next((e.kind for e in estimates if e.kind), "–")


def _spread_text(values: np.ndarray, sign: str = "") -> str:
    values = np.asarray(values, dtype=float)
    std = f" ± {values.std(ddof=1):.1f}" if len(values) > 1 else ""
    return f"{values.mean():{sign}.1f}{std}"


def interval_table(estimates: Sequence[GroupEstimates]) -> Table:
    """``analysis.interval_estimates``: per group, n, and IQM and mean [interval] of both scores."""
    header = ["runs", "last eval step", "n", "[interval]"] + [f"{score}: {stat}" for score in SCORE_NAMES
                                                               for stat in ("IQM", "mean")]
    cells = []
    for g in estimates:
        values = [g.scores[score][stat] for score in SCORE_NAMES for stat in ("IQM", "mean")]
        cells.append([g.name, _steps_span(g.last_steps), str(g.n), _kind(values)] + [_interval(e) for e in values])
    caption = (f"IQM: interquartile mean. [{CI}]: percentile bootstrap over runs ({MIN_RUNS_FOR_CI} or more); "
               f"[{RANGE}]: min and max (fewer). Final eval: the last evaluation; last three: their mean.")
    for g in estimates:  # the runs each row leaves out, by name: n alone does not say which
        if g.left_out:
            caption += (f" {g.name}, at {g.step:,} steps, leaves out "
                        + listing([f"seed {seed} ({steps:,} steps)" for seed, steps in g.left_out]) + ".")
    return make_table(header, cells, caption=caption)


def improvement_table(found: Sequence[Improvement]) -> Table:
    """``analysis.improvements``: P(X > Y) [interval] of both scores, and the paired t where paired."""
    header = ["X over Y", "last eval step (X / Y)", "n (X / Y)", "[interval]"]
    header += [f"P(X > Y), {s}" for s in SCORE_NAMES] + ["paired X - Y, last three: mean ± std (t, p)"]
    cells = []
    for c in found:
        values = [c.probability[s] for s in SCORE_NAMES]
        row = [c.label, " / ".join(_steps_span(s) for s in c.last_steps), f"{c.n[0]} / {c.n[1]}", _kind(values)]
        row += [_interval(e, digits=2) for e in values]
        t = c.paired
        if t is None:
            row.append("–")
        else:
            row.append(f"{t.mean:+.1f} ± {t.std:.1f} (t = {t.t:.2f}, p = {t.p:.2f})" if np.isfinite(t.t)
                       else f"{t.mean:+.1f} ({count(t.n, 'seed')}, no t)")
        cells.append(row)
    caption = (f"P(X > Y): the share of (X run, Y run) pairs where X scores higher, ties half; [{CI}] with "
               f"{MIN_RUNS_FOR_CI} runs or more on each side, none with fewer. Paired: seed by seed.")
    return make_table(header, cells, caption=caption)


def ablation_table(ablation: Ablation) -> Table:
    """Per seed: each side's score and the seed-paired difference; then mean ± std over seeds."""
    reference, arm = ablation.scores()
    paired = arm - reference
    header = ["seed", ablation.reference_name, ablation.label, "arm - reference"]
    cells = [[str(seed), f"{r:.1f}", f"{a:.1f}", f"{d:+.1f}"]
             for seed, r, a, d in zip(ablation.seeds, reference, arm, paired)]
    difference, t = _spread_text(paired, "+"), ablation.paired().t
    if np.isfinite(t):
        difference += f" (t = {t:.2f})"
    cells.append(["mean ± std", _spread_text(reference), _spread_text(arm), difference])
    caption = (f"Ablation {ablation.name}: mean of the last three deterministic evaluations up to step "
               f"{ablation.budget_steps:,}, per seed; std over seeds; t: paired t statistic of the differences.")
    return make_table(header, cells, caption=caption)


def spread_table(rows: Sequence[Spread], eval_episodes: int | Sequence[int], last_steps: int) -> Table:
    """``analysis.evaluation_spread``: count, mean, std, min, max and how many reached the threshold.
    ``eval_episodes``: the episodes of one evaluation, or each run's (``TrainConfig.eval_episodes``)."""
    episodes = sorted({eval_episodes} if isinstance(eval_episodes, int) else set(eval_episodes))
    threshold = rows[0].threshold
    header = ["seed", "steps", "evaluations", "mean", "std", "min", "max"]
    header += [] if threshold is None else [f"≥ {threshold:g}"]  # None: no reference return for this env
    cells = []
    for r in rows:
        name = "all seeds" if r.seed is None else str(r.seed)
        steps = "" if r.seed is None else f"{r.first_step:,}–{r.last_step:,}"
        if r.values.size == 0:
            cells.append([name, steps, "0", "–", "–", "–", "–", "–"][:len(header)])
            continue
        std = r.values.std(ddof=1) if r.values.size > 1 else 0.0
        cells.append([name, steps, str(r.values.size), f"{r.values.mean():.1f}", f"{std:.1f}",
                      f"{r.values.min():.1f}", f"{r.values.max():.1f}", f"{r.reached}/{r.values.size}"][:len(header)])
    caption = (f"Deterministic evaluations ({listing([str(n) for n in episodes]).replace(' and ', ' or ')} "
               f"episodes each) in the last {last_steps:,} env steps "
               "of each run; std over those evaluations.")
    return make_table(header, cells, caption=caption)


def value_bias_table(rows: Sequence[ValueBias], episodes: int = VALUE_BIAS_EPISODES,
                     margin: int = VALUE_BIAS_MARGIN) -> Table:
    """``rollout.value_bias``: per seed, the critics' estimate against the return obtained, and the bias."""
    header = ["seed", "step", "states", "critic estimate", "actual return", "bias", "bias / actual"]
    cells = []
    for r in rows:
        if r.states == 0:
            cells.append([str(r.seed), f"{r.step:,}", "0", "–", "–", "–", "–"])
            continue
        cells.append([str(r.seed), f"{r.step:,}", f"{r.states:,}", " / ".join(f"{e:.1f}" for e in r.estimate),
                      f"{r.actual:.1f}", " / ".join(f"{b:+.1f}" for b in r.bias),
                      " / ".join(f"{b / r.actual:+.0%}" for b in r.bias)])
    caption = (f"Mean over the states of {episodes} deterministic episodes per seed (after a time-limit truncation "
               f"the last {margin} states are left out). Critic estimate: Q(s, μ(s)), one value per critic; "
               "actual return: the discounted return that followed each state.")
    return make_table(header, cells, caption=caption)


def summary_tables(s: Summary) -> list[Table]:
    """``analysis.summary`` as tables: each arm against its reference, the interval estimates, the
    probabilities of improvement (where there are comparisons)."""
    found = [ablation_table(a) for a in s.ablations]
    found.append(interval_table(s.estimates))
    if s.comparisons:
        found.append(improvement_table(s.comparisons))
    return found


def seeds_text(seeds: list[int]) -> str:
    """'seed 3', 'seeds 0-9', 'seeds 1, 4 and 7'."""
    seeds = sorted(seeds)
    if len(seeds) == 1:
        return f"seed {seeds[0]}"
    if seeds == list(range(seeds[0], seeds[-1] + 1)):
        return f"seeds {seeds[0]}-{seeds[-1]}"
    return "seeds " + listing([str(seed) for seed in seeds])


def listing(items: Sequence[str]) -> str:
    """'a', 'a and b', 'a, b and c'."""
    return " and ".join(items) if len(items) < 3 else ", ".join(items[:-1]) + f" and {items[-1]}"
