"""Figures and tables for handout Section 2 (2.2 DDPG, 2.3 TD3) from run folders.

Everything here reads ``hw4lib.runs.Run`` objects (``load_run`` / ``load_runs``)
and nothing else, so a figure can be redrawn from ``results/`` at any time:

* ``plot_training_returns``: the handout's figure, the episodic return of the
  *training* episodes (with exploration noise) against the episode number,
  one thin line per seed and a smoothed mean over seeds in bold;
* ``plot_evaluations``: the deterministic evaluation return μ(s; θ) against env
  steps, the mean over seeds with a 95% bootstrap confidence band over seeds,
  and the TD3 paper's Hopper numbers (Fujimoto et al. 2018) for reference;
* ``compare_algorithms``: DDPG and TD3 on the same axes;
* ``plot_performance_profile``: the fraction of runs above each return (``analysis``);
* ``results_table`` / ``table_markdown`` / ``display_table``: final returns and
  the steps and wall time to a return threshold, per seed and mean ± std;
* ``hyperparameter_table``: a run's config with the handout's symbols;
* ``ablations`` / ``plot_ablation``: each arm under ``<results>/ablations/``
  against the reference runs, seed-paired, at the arm's budget.

Figure functions take an optional ``ax``, draw on it (or on a new figure) and
return the Axes (``compare_algorithms`` returns the Figure); none calls
``plt.show()``, so a notebook's inline backend shows each figure once.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter

from .config import differences, field_help
from .runs import CONFIG, Run, load_run

__all__ = [
    "TD3_PAPER_HOPPER",
    "Ablation",
    "ablations",
    "Listing",
    "Table",
    "bootstrap_band",
    "compare_algorithms",
    "display_table",
    "evaluation_spread",
    "evaluation_summary",
    "final_returns",
    "hyperparameter_table",
    "load_runs",
    "make_table",
    "mean_over_seeds",
    "moving_average",
    "plot_ablation",
    "plot_evaluations",
    "plot_performance_profile",
    "plot_training_returns",
    "results_table",
    "shown_path",
    "source_listing",
    "table_markdown",
    "trained_so_far",
    "up_to",
    "window_mean",
]

TD3_PAPER_HOPPER: tuple[tuple[int, float, float | None], ...] = (
    (100_000, 659.0, 752.0),
    (200_000, 2441.0, 746.0),
    (300_000, 2410.0, 900.0),
    (500_000, 2933.0, None),
    (1_000_000, 3391.0, None),
)
"""(env steps, mean return, std or None): TD3 on Hopper in Fujimoto et al. (2018),
10 seeds, deterministic evaluation. Plotted by ``plot_evaluations(reference=True)``."""

_REFERENCE_GID = "td3-paper-reference"
_EVAL_MEAN_GID = "evaluation-mean"


# ---- loading ---------------------------------------------------------------
def load_runs(root: str | Path) -> list[Run]:
    """Every run folder under ``root`` (``root`` itself if it is one), sorted by seed.

    A missing ``root`` gives an empty list, so ``if load_runs(...)`` asks
    whether results exist.
    """
    root = Path(root)
    if not root.is_dir():
        return []
    if (root / CONFIG).exists():
        folders = [root]
    else:  # results/<algo>/seed*; deeper layouts are searched when there is none at the top
        folders = [p for p in sorted(root.iterdir()) if (p / CONFIG).is_file()]
        folders = folders or sorted({p.parent for p in root.rglob(CONFIG)})
    runs = [load_run(folder) for folder in folders]
    return sorted(runs, key=lambda r: (r.train_config.seed, str(r.run_dir)))


def _algo_name(runs: Sequence[Run]) -> str:
    names = sorted({r.algo.upper() for r in runs})
    return "/".join(names) if names else "?"


def _require(runs: Sequence[Run]) -> None:
    if not runs:
        raise ValueError("no runs to plot: load_runs found no run folder (train first, e.g. `make train`)")


def _axes(ax: Axes | None, figsize: tuple[float, float] = (7.5, 4.8)) -> Axes:
    if ax is not None:
        return ax
    _, ax = plt.subplots(figsize=figsize, layout="constrained")
    return ax


# ---- statistics ------------------------------------------------------------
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
    """Mean and percentile bootstrap confidence band over seeds.

    ``values`` is (seeds, points), NaN where a seed has no value; each point
    resamples its available seeds with replacement ``n_boot`` times. Returns
    (mean, low, high), each (points,). One seed, or identical seeds, give a
    band of zero width.
    """
    values = np.atleast_2d(np.asarray(values, dtype=float))
    rng = rng if rng is not None else np.random.default_rng(0)
    alpha = (1.0 - confidence) / 2.0
    points = values.shape[1]
    mean, low, high = (np.full(points, np.nan) for _ in range(3))
    for j in range(points):
        column = values[:, j][~np.isnan(values[:, j])]
        if len(column) == 0:
            continue
        mean[j] = column.mean()
        resampled = column[rng.integers(0, len(column), size=(n_boot, len(column)))].mean(axis=1)
        low[j], high[j] = np.quantile(resampled, [alpha, 1.0 - alpha])
        # rounding in the resampled means must not put the mean outside its band
        low[j], high[j] = min(low[j], mean[j]), max(high[j], mean[j])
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


# ---- figures ---------------------------------------------------------------
def plot_training_returns(runs: Sequence[Run], ax: Axes | None = None, smooth: int = 20, *,
                          color: str | None = None, label: str | None = None, seeds: bool = True) -> Axes:
    """The handout's figure: training episodic return against episode number.

    Each seed is a thin line (``seeds=False`` leaves them out); the bold line
    is the mean over the seeds that reach each episode index (seeds finish
    different numbers of episodes in the same steps), then a trailing moving
    average over ``smooth`` episodes. Returns include exploration noise.
    """
    _require(runs)
    ax = _axes(ax)
    color = color or "C0"
    name = label or _algo_name(runs)
    if seeds:
        for k, run in enumerate(runs):
            ax.plot(run.episodes["episode"], run.episodes["return"], lw=0.6, alpha=0.35, color=color,
                    label=f"{name}: each seed" if k == 0 else "_nolegend_", gid=f"seed-{run.train_config.seed}")
    mean, count = mean_over_seeds([run.episodes["return"] for run in runs])
    episodes = np.arange(1, len(mean) + 1)
    window = f", {smooth}-episode moving average" if smooth > 1 else ""
    ax.plot(episodes, moving_average(mean, smooth), lw=2.2, color=color, gid="mean",
            label=f"{name}: mean of {len(runs)} seeds{window}")
    ax.set_xlabel("episode")
    ax.set_ylabel("episodic return (training, with exploration noise)")
    env = runs[0].train_config.env_id
    if not ax.get_title():
        ax.set_title(f"{name} on {env}: training episodes")
    ax.grid(alpha=0.3)
    ax.legend(fontsize="small", loc="upper left", title_fontsize="small",
              title="episode i: mean over the seeds that reach episode i")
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
                label=f"TD3 paper on Hopper: first point at {first:,} steps, beyond this x range")
        return
    steps = np.array([p[0] for p in points], dtype=float)
    means = np.array([p[1] for p in points])
    errors = np.array([p[2] if p[2] is not None else 0.0 for p in points])
    container = ax.errorbar(steps, means, yerr=errors, fmt="D", color="black", ms=6, capsize=4, lw=1.2, zorder=5,
                            label="TD3 paper on Hopper (Fujimoto et al. 2018): mean ± std of 10 seeds")
    container.hw4lib_reference = True
    container.lines[0].set_gid(_REFERENCE_GID)


def _steps_label(x: float, _pos: int | None = None) -> str:
    if abs(x) >= 1_000_000:
        return f"{x / 1e6:g}M"
    return f"{x / 1e3:g}k" if abs(x) >= 1000 else f"{x:g}"


def plot_evaluations(runs: Sequence[Run], ax: Axes | None = None, label: str | None = None,
                     reference: bool = True, *, color: str | None = None, confidence: float = 0.95,
                     n_boot: int = 2000, rng: np.random.Generator | None = None) -> Axes:
    """Deterministic evaluation return against env steps: mean over seeds and a
    ``confidence`` bootstrap band over seeds.

    Each step averages the seeds that have it (a shorter run drops out at
    its end). Call it again on the same ``ax`` for another algorithm: each call
    takes the next color. ``reference`` marks the TD3 paper's Hopper numbers
    within the x range.
    """
    _require(runs)
    ax = _axes(ax)
    rng = rng if rng is not None else np.random.default_rng(0)
    summary = evaluation_summary(runs, confidence=confidence, n_boot=n_boot, rng=rng)
    previous = [line for line in ax.lines if line.get_gid() == _EVAL_MEAN_GID]
    color = color or f"C{len(previous)}"
    name = label or _algo_name(runs)
    episodes = runs[0].train_config.eval_episodes
    some_missing = summary["seeds"].size and summary["seeds"].min() < len(runs)
    fewer = " (each step: the seeds evaluated there)" if some_missing else ""
    ax.plot(summary["step"], summary["mean"], color=color, lw=2.0, marker="o" if len(summary["step"]) < 3 else None,
            gid=_EVAL_MEAN_GID, label=f"{name}: mean of {len(runs)} seeds{fewer}")
    ax.fill_between(summary["step"], summary["low"], summary["high"], color=color, alpha=0.2, lw=0,
                    label=f"{name}: {confidence:.0%} bootstrap CI over seeds")
    if reference or any(line.get_gid() == _REFERENCE_GID for line in ax.lines):
        x_max = max(float(np.max(line.get_xdata())) for line in ax.lines if line.get_gid() == _EVAL_MEAN_GID
                    and len(line.get_xdata()))
        _draw_reference(ax, x_max)
    ax.set_xlabel("environment steps")
    ax.xaxis.set_major_formatter(FuncFormatter(_steps_label))
    ax.set_ylabel(f"evaluation return\n(deterministic μ(s; θ), mean of {episodes} episodes)")
    if not ax.get_title():
        ax.set_title(f"{name} on {runs[0].train_config.env_id}: deterministic evaluation")
    ax.grid(alpha=0.3)
    ax.legend(fontsize="small", loc="upper left")
    return ax


def compare_algorithms(groups: Mapping[str, Sequence[Run]], *, reference: bool = True, smooth: int = 20) -> Figure:
    """DDPG and TD3 (or any labelled groups of runs) side by side: deterministic
    evaluation against steps (left) and the smoothed training return against
    episodes (right), one color per group."""
    groups = {name: runs for name, runs in groups.items() if runs}
    if not groups:
        raise ValueError("no runs to compare")
    fig, (left, right) = plt.subplots(1, 2, figsize=(13.0, 5.0), layout="constrained")
    for i, (name, runs) in enumerate(groups.items()):
        plot_evaluations(runs, ax=left, label=name, reference=reference, color=f"C{i}")
        plot_training_returns(runs, ax=right, smooth=smooth, color=f"C{i}", label=name, seeds=False)
    names = " vs ".join(groups)
    left.set_title(f"{names}: deterministic evaluation")
    right.set_title(f"{names}: training episodes")
    return fig


def plot_performance_profile(groups: Mapping[str, Sequence[float] | np.ndarray], ax: Axes | None = None,
                             taus: np.ndarray | None = None, *, score: str = "final evaluation return") -> Axes:
    """Performance profile (Agarwal et al. 2021): for each return τ, the fraction of runs scoring above τ,
    with a 95% bootstrap band over runs (``analysis.performance_profile``); one curve per group of per-run
    scores (``analysis.run_scores``). It shows every run, not one summary: a curve above another at every
    τ dominates it."""
    from .analysis import performance_profile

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
        ax.plot(taus, fraction, color=f"C{i}", lw=2.0, drawstyle="steps-post", label=f"{name}: {len(s)} runs")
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


# ---- tables ----------------------------------------------------------------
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


class Listing(str):
    """Python source for a notebook: a fenced code block in Jupyter, in the PDF a listing in the report's
    monospace font at \\small that wraps a line longer than the text width at a space (never inside an
    identifier), the continuation indented under it."""

    def _repr_markdown_(self) -> str:
        return f"```python\n{self}\n```"

    def _repr_latex_(self) -> str:
        # plain Verbatim: no command characters, so the code needs no escaping
        return ("\\begin{Verbatim}[fontsize=\\small, breaklines=true, breakanywhere=false, breakautoindent=true]\n"
                + str(self) + "\n\\end{Verbatim}")

    def _repr_pretty_(self, printer: Any, cycle: bool) -> None:
        printer.text(str(self))


def source_listing(*functions: Any) -> Listing:
    """The source of ``functions`` (methods included), dedented, one blank line between them."""
    import inspect
    import textwrap

    return Listing("\n\n".join(textwrap.dedent(inspect.getsource(f)).rstrip() for f in functions))


def shown_path(path: str | Path, root: str | Path | None = None) -> str:
    """``path`` as a reader should see it: relative to the project checkout (``root``, default the folder
    above the package) when it lies inside it, else as given. The PDF and the executed notebooks never
    show where the project happens to be checked out."""
    root = Path(root) if root is not None else Path(__file__).resolve().parents[1]
    path = Path(path)
    try:
        return path.resolve().relative_to(root.resolve()).as_posix() or "."
    except ValueError:
        return str(path)


_LATEX_ESCAPES = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
                  "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}",
                  "±": r"$\pm$", "≥": r"$\geq$", "≤": r"$\leq$"}


def _latex_escape(text: str) -> str:
    return "".join(_LATEX_ESCAPES.get(ch, ch) for ch in text)


def _markdown_escape(text: str) -> str:
    return text.replace("|", r"\|")


# The PDF's tables: \small in the report's condensed table font (hw4lib/templates; plain \small elsewhere),
# each column at most as wide as its share of the text width, longer cells wrapped at spaces in a \parbox,
# so a table keeps a readable font instead of being shrunk to the margins. Widths are estimated from the
# characters (TABLE_EM_PER_CHAR em each) against TABLE_WIDTH_EM, the text width at \small with a margin;
# adjustbox (loaded by nbconvert's template) still shrinks a table whose estimate was short.
TABLE_WIDTH_EM = 46.0
TABLE_EM_PER_CHAR = 0.56
_TABLE_COLSEP_EM = 1.2  # \tabcolsep on both sides of a column, at \small


def _visible_lines(latex: str) -> list[str]:
    """What a LaTeX cell prints, line by line, roughly (for width estimates only)."""
    text = latex.replace(r"\shortstack[l]{", "").replace(r"\begin{tabular}[t]{@{}l@{}}", "")
    text = text.replace(r"\end{tabular}", "").replace(r"$\pm$", "±").replace(r"$\geq$", "≥")
    text = re.sub(r"\\(textbf|texttt|emph)\{", "", text)
    text = re.sub(r"\\([_%$#&{}])", r"\1", text).replace("{", "").replace("}", "")
    text = re.sub(r"\$([^$]*)\$", lambda m: re.sub(r"\\[a-zA-Z]+", "x", m.group(1)), text)
    return text.split(r"\\")


def _column_caps(columns: Sequence[Sequence[str]], width_em: float) -> list[float]:
    """Width in em per column: the natural widths, the widest cut down (never below a column's longest
    word) until the columns and their separators fit ``width_em``."""
    natural, floor = [], []
    for cells in columns:
        lines = [line for cell in cells for line in _visible_lines(cell)]
        natural.append(max((len(line) for line in lines), default=1) * TABLE_EM_PER_CHAR)
        # a stacked cell's lines do not wrap; any other cell wraps at its spaces
        rigid = [line for cell in cells if _rigid(cell) for line in _visible_lines(cell)]
        words = [word for cell in cells if not _rigid(cell) for line in _visible_lines(cell) for word in line.split()]
        floor.append(max((len(w) for w in rigid + words), default=1) * TABLE_EM_PER_CHAR)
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


def _rigid(cell: str) -> bool:
    return r"\shortstack" in cell or r"\begin{tabular}" in cell


def _wrap(cell: str, cap_em: float) -> str:
    if _rigid(cell) or max(len(line) for line in _visible_lines(cell)) * TABLE_EM_PER_CHAR <= cap_em + 1e-9:
        return cell
    return r"\parbox[t]{" + f"{cap_em:.1f}em" + r"}{\raggedright " + cell + r"\strut}"


def _tabular(header: Sequence[str], cells: Sequence[Sequence[str]], *, latex_header: Sequence[str] | None = None,
             latex_cells: Sequence[Sequence[str]] | None = None, caption: str = "", colspec: str | None = None,
             widths: Sequence[float] | None = None, float_: bool = False) -> Table:
    """A Table from already formatted cells; LaTeX cells default to escaped markdown cells. ``colspec``:
    the tabular's column types as given (no automatic wrapping), for a caller that sets its own widths;
    ``widths``: each column's share of the text width (cells wrap to it) instead of the automatic ones;
    ``float_``: a LaTeX float that may move to the next page top, so a long table leaves no gap."""
    lines = ["| " + " | ".join(_markdown_escape(h) for h in header) + " |",
             "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(_markdown_escape(c) for c in row) + " |" for row in cells]
    markdown = "\n".join(lines) + (f"\n\n{caption}" if caption else "")
    latex_header = list(latex_header or [_latex_escape(h) for h in header])
    latex_cells = [list(row) for row in (latex_cells or [[_latex_escape(c) for c in row] for row in cells])]
    if colspec is None:
        colspec = "l" * len(header)
        caps = (_column_caps(list(zip(latex_header, *latex_cells)), TABLE_WIDTH_EM) if widths is None else
                [w * (TABLE_WIDTH_EM - _TABLE_COLSEP_EM * len(header)) for w in widths])
        latex_header = [_wrap(h, cap) for h, cap in zip(latex_header, caps)]
        latex_cells = [[_wrap(c, cap) for c, cap in zip(row, caps)] for row in latex_cells]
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


def make_table(header: Sequence[str], rows: Sequence[Sequence[str]], *, caption: str = "",
               widths: Sequence[float] | None = None) -> Table:
    """A notebook table from text cells: markdown in Jupyter, in the PDF a tabular that fits the text width
    (``widths``: each column's share of it; default: from the cells)."""
    return _tabular([str(h) for h in header], [[str(c) for c in row] for row in rows], caption=caption,
                    widths=widths)


def trained_so_far(run: Run) -> tuple[int, float]:
    """Env steps and wall seconds trained so far: the largest of metadata.json and the
    CSVs' last rows (a live run's metadata lags until its next checkpoint)."""
    steps = [float(run.metadata.get("step", 0) or 0)]
    walls = [float(run.metadata.get("wall_time", 0.0) or 0.0)]
    for table in (run.episodes, run.evaluations):
        if len(table["step"]):
            steps.append(float(table["step"][-1]))
            walls.append(float(table["wall_time"][-1]))
    return int(max(steps)), max(walls)


def results_table(runs: Sequence[Run], threshold: float = 1500.0, *, last_episodes: int = 10) -> list[dict[str, Any]]:
    """One row per seed and a last row of mean and sample std over seeds.

    Per seed: ``final_step`` and ``final_return``, the last evaluation's
    ``mean_return`` (mean of its deterministic episodes); ``best_return`` and
    ``best_step``, the highest evaluation and where; ``training_return``,
    the mean of the last ``last_episodes`` training episodes;
    ``steps_to_threshold`` and ``time_to_threshold``, the step and
    evaluations.csv ``wall_time`` of the first evaluation with ``mean_return``
    ≥ ``threshold`` (None: not reached); ``total_steps`` and ``wall_time``
    trained; ``status`` from metadata.json. The last row has ``seed`` =
    "mean ± std" and (mean, std) pairs, over the seeds that reached the
    threshold for the two threshold columns, and ``reached`` = "k/n".
    """
    _require(runs)
    rows: list[dict[str, Any]] = []
    for run in runs:
        ev = run.evaluations
        has_eval = len(ev["step"]) > 0
        reached = np.flatnonzero(np.asarray(ev["mean_return"]) >= threshold) if has_eval else np.array([], int)
        total_steps, wall = trained_so_far(run)
        returns = np.asarray(run.episodes["return"], dtype=float)
        rows.append({
            "seed": run.train_config.seed,
            "algo": run.algo,
            "threshold": threshold,
            "final_step": int(ev["step"][-1]) if has_eval else None,
            "final_return": float(ev["mean_return"][-1]) if has_eval else None,
            "best_return": float(np.max(ev["mean_return"])) if has_eval else None,
            "best_step": int(ev["step"][int(np.argmax(ev["mean_return"]))]) if has_eval else None,
            "training_return": float(returns[-last_episodes:].mean()) if len(returns) else None,
            "reached": bool(len(reached)),
            "steps_to_threshold": int(ev["step"][reached[0]]) if len(reached) else None,
            "time_to_threshold": float(ev["wall_time"][reached[0]]) if len(reached) else None,
            "total_steps": total_steps,
            "wall_time": wall,
            "status": run.metadata.get("status", "unknown"),
        })

    def stats(key: str) -> tuple[float, float] | None:
        values = np.array([r[key] for r in rows if r[key] is not None], dtype=float)
        return _mean_std(values) if len(values) else None

    summary: dict[str, Any] = {"seed": "mean ± std", "algo": rows[0]["algo"], "threshold": threshold,
                               "reached": f"{sum(r['reached'] for r in rows)}/{len(rows)}", "status": ""}
    for key in ("final_step", "final_return", "best_return", "best_step", "training_return", "steps_to_threshold",
                "time_to_threshold", "total_steps", "wall_time"):
        summary[key] = stats(key)
    rows.append(summary)
    return rows


def _mean_std(values: np.ndarray) -> tuple[float, float]:
    """Mean and sample standard deviation over seeds (0 for a single seed)."""
    return float(values.mean()), float(values.std(ddof=1)) if len(values) > 1 else 0.0


def _seconds(value: float) -> str:
    if value < 120:
        return f"{value:.0f} s"
    if value < 2 * 3600:
        return f"{value / 60:.1f} min"
    return f"{value / 3600:.2f} h"


def _cell(value: Any, kind: str) -> str:
    if value is None:
        return "not reached" if kind in ("steps_to", "time_to") else "–"
    if isinstance(value, tuple):
        mean, std = value
        return f"{_cell(mean, kind)} ± {_cell(std, kind)}"
    if kind in ("steps", "steps_to"):
        return f"{value:,.0f}"
    if kind in ("time", "time_to"):
        return _seconds(value)
    return f"{value:.1f}"


_COLUMNS = (("seed", "seed", "text"), ("final_step", "last eval step", "steps"),
            ("final_return", "final eval return", "return"), ("best_return", "best eval return", "return"),
            ("best_step", "best at step", "steps"), ("training_return", "train return (last 10)", "return"),
            ("steps_to_threshold", "steps to ≥ {t:g}", "steps_to"),
            ("time_to_threshold", "time to ≥ {t:g}", "time_to"),
            ("total_steps", "steps", "steps"), ("wall_time", "wall time", "time"))


def _table_cells(rows: Sequence[Mapping[str, Any]]) -> tuple[list[str], list[list[str]]]:
    threshold = rows[0]["threshold"] if rows else 1500
    header = [title.format(t=threshold) for _, title, _ in _COLUMNS]
    cells = []
    for row in rows:
        line = []
        for key, _, kind in _COLUMNS:
            value = row.get(key)
            if key == "seed":
                line.append(str(value))
            elif key == "steps_to_threshold" and isinstance(row.get("reached"), str):  # summary row
                line.append(f"{_cell(value, kind)} ({row['reached']} reached)" if value else
                            f"not reached ({row['reached']})")
            else:
                line.append(_cell(value, kind))
        cells.append(line)
    return header, cells


def table_markdown(rows: Sequence[Mapping[str, Any]]) -> str:
    """``results_table`` rows as a markdown table."""
    header, cells = _table_cells(rows)
    return str(_tabular(header, cells))


def _steps_short(value: float) -> str:
    """An env step count for a table cell, in thousands: 235k, or 74.2k when not a whole thousand."""
    if float(value).is_integer() and int(value) % 1000 == 0:
        return f"{int(value) // 1000:,}k" if value else "0"
    return f"{value / 1000:,.1f}k"


def _stack(*lines: str) -> str:
    """LaTeX for text lines stacked in one cell, the first on the row's baseline (a nested tabular)."""
    lines = tuple(line for line in lines if line)
    if len(lines) == 1:
        return _latex_escape(lines[0])
    return r"\begin{tabular}[t]{@{}l@{}}" + r"\\".join(_latex_escape(line) for line in lines) + r"\end{tabular}"


def display_table(rows: Sequence[Mapping[str, Any]]) -> Table:
    """``results_table`` rows for a notebook: markdown in Jupyter (``table_markdown``'s ten columns), in the
    PDF six columns in the text's width: each value beside its step (final, best, first at the threshold,
    trained), a step column that is the same for every seed moved into the caption, and the summary row's
    cells on two lines."""
    header, cells = _table_cells(rows)
    markdown_table = _tabular(header, cells)
    seeds, summary = list(rows[:-1]), rows[-1]
    threshold = summary["threshold"]
    same_final = len({r["final_step"] for r in seeds}) == 1 and len(seeds) > 1
    same_total = len({r["total_steps"] for r in seeds}) == 1 and len(seeds) > 1

    def value(v: Any) -> str:
        return "–" if v is None else f"{v:.1f}"

    def at(v: Any, step: Any) -> str:
        return "–" if v is None else f"{v:.1f} at {_steps_short(step)}"

    latex_header = ["seed", "final eval return" if same_final else "final eval return, at step",
                    "best eval return, at step", "train return (last 10)",
                    f"first eval ≥ {threshold:g}: step, time",
                    "wall time" if same_total else "trained: steps, wall time"]
    latex_cells = []
    for r in seeds:
        first = ("not reached" if r["steps_to_threshold"] is None else
                 f"{_steps_short(r['steps_to_threshold'])}, {_seconds(r['time_to_threshold'])}")
        latex_cells.append([_latex_escape(str(r["seed"])),
                            _latex_escape(value(r["final_return"]) if same_final else at(r["final_return"],
                                                                                       r["final_step"])),
                            _latex_escape(at(r["best_return"], r["best_step"])),
                            _latex_escape(value(r["training_return"])), _latex_escape(first),
                            _latex_escape(_seconds(r["wall_time"]) if same_total else
                                          f"{_steps_short(r['total_steps'])}, {_seconds(r['wall_time'])}")])

    def mean_std(*pairs: tuple[Any, Any], suffix: str = "", sep: str = ", ") -> str:
        """One cell of the summary row: the means (unit per pair) over the stds, "±" before each std."""
        if any(p is None for p, _ in pairs):
            return _stack("–")
        means = sep.join(unit(p[0]) for p, unit in pairs)
        stds = ", ".join(f"± {unit(p[1])}" for p, unit in pairs)
        return _stack(means, stds, suffix)

    def one(v: float) -> str:
        return f"{v:.1f}"

    latex_cells.append([
        _stack("mean", "± std"),
        mean_std((summary["final_return"], one)) if same_final else
        mean_std((summary["final_return"], one), (summary["final_step"], _steps_short), sep=" at "),
        mean_std((summary["best_return"], one), (summary["best_step"], _steps_short), sep=" at "),
        mean_std((summary["training_return"], one)),
        mean_std((summary["steps_to_threshold"], _steps_short), (summary["time_to_threshold"], _seconds),
                 suffix=f"({summary['reached']} reached)") if summary["steps_to_threshold"] is not None
        else _stack(f"not reached ({summary['reached']})"),
        mean_std((summary["wall_time"], _seconds)) if same_total else
        mean_std((summary["total_steps"], _steps_short), (summary["wall_time"], _seconds))])
    same = [f"last evaluation at step {seeds[0]['final_step']:,}" if same_final else "",
            f"{seeds[0]['total_steps']:,} steps trained" if same_total else ""]
    same = "; ".join(x for x in same if x)
    caption = ((f"Every seed: {same}. " if same else "")
               + "Final eval return: mean of the deterministic episodes of the last evaluation; best: the highest "
               f"evaluation; train return: mean of the last 10 training episodes (with noise); first eval ≥ "
               f"{threshold:g}: its step and the wall time to it; k: thousand env steps. Last row: mean ± sample "
               "std over seeds (threshold column: over the seeds that reached it).")
    latex_header = [_latex_escape(h) for h in latex_header]
    latex = _tabular(latex_header, [], latex_header=latex_header, latex_cells=latex_cells, caption=caption).latex
    return Table(str(markdown_table) + f"\n\n{caption}", latex)


def value_bias_table(runs: Sequence[Run], episodes: int = 3, margin: int = 500) -> Table:
    """Per seed: the trained critics' estimate Q(s, μ(s)) against the discounted return the policy
    really obtains from s, averaged over the states of ``episodes`` deterministic episodes (from the
    run's first evaluation start states). Positive bias: the critic overestimates (the TD3 paper's
    Fig. 1). The run's own thread count and flushing are set, so the episodes are its evaluation's."""
    from .envs import make_env
    from .runs import load_agent
    from .training import evaluation_seeds, use_numerics, value_estimates

    _require(runs)
    header = ["seed", "step", "states", "critic estimate", "actual return", "bias", "bias / actual"]
    cells = []
    for run in runs:
        cfg, agent, step = run.train_config, load_agent(run.run_dir), f"{trained_so_far(run)[0]:,}"
        use_numerics(cfg)
        env = make_env(cfg.env_id)
        try:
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
    return _tabular(header, cells, caption=caption)


def evaluation_spread(runs: Sequence[Run], last_steps: int = 100_000, threshold: float = 2500.0) -> Table:
    """Per seed: the deterministic evaluations of the last ``last_steps`` env steps of the run, as
    count, mean, sample std, min, max and how many reached ``threshold``. A seed's final evaluation
    is one draw from this spread (Hopper policies fall and recover from one evaluation to the next),
    which is why a single final number moves so much from seed to seed."""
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
    return _tabular(header, cells, caption=caption)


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


def hyperparameter_table(run: Run) -> Table:
    """The run's agent config (and training budget) with the handout symbol beside each
    field; the two deviations from the handout (``learning_starts``, ``behavior_actor``)
    are marked. A ``str`` of markdown that also renders as LaTeX in the PDF."""
    config = run.agent_config
    helps = field_help(type(config))
    header = ["field", "symbol", "value", "meaning"]
    cells, latex_cells = [], []
    for f in fields(config):
        value = getattr(config, f.name)
        meaning = helps[f.name][1]
        deviation = f.name in _DEVIATIONS
        symbol_md, symbol_tex = _SYMBOLS.get(f.name, ("", ""))
        if deviation:
            meaning = meaning.removeprefix("deviation: ").removeprefix("deviation switch: ")
            cells.append([f"**{f.name}**", "deviation", _value(value), meaning])
            latex_cells.append([r"\textbf{" + _latex_escape(f.name) + "}", "deviation", _latex_escape(_value(value)),
                                _latex_escape(meaning)])
        else:
            cells.append([f"`{f.name}`", symbol_md, _value(value), meaning])
            latex_cells.append([r"\texttt{" + _latex_escape(f.name) + "}", symbol_tex,
                                _latex_escape(_value(value)), _latex_escape(meaning)])
    train = run.train_config
    for name in ("env_id", "total_steps", "eval_every", "eval_episodes"):
        meaning = field_help(type(train))[name][1]
        value = _value(getattr(train, name))
        cells.append([f"`{name}`", "", value, meaning])
        latex_cells.append([r"\texttt{" + _latex_escape(name) + "}", "", _latex_escape(value), _latex_escape(meaning)])
    caption = (f"{run.algo.upper()} config of {run.run_dir.name} (seed {train.seed}). "
               "Deviations from the handout: learning_starts (uniform-random warm-up without updates) "
               "and behavior_actor (which actor explores).")
    latex_header = ["field", "symbol", "value", "meaning"]
    # long help texts: a paragraph column for the meaning so the table fits the page
    return _tabular(header, cells, latex_header=latex_header, latex_cells=latex_cells, caption=caption,
                    colspec=r"lllp{0.5\linewidth}", float_=True)


def final_returns(runs: Sequence[Run]) -> np.ndarray:
    """The last evaluation's mean return of each run that has one (for goal checks in notebooks)."""
    return np.array([r.evaluations["mean_return"][-1] for r in runs if len(r.evaluations["step"])], dtype=float)


def up_to(run: Run, step: int) -> Run:
    """The run as it stood at env step ``step``: episodes and evaluations after it dropped.

    For comparing runs of different lengths at the same budget (an ablation arm
    trained for 100k steps against reference runs of 150k, or the 300k table of
    runs extended to 400k). The steps and wall time trained are the cut run's too."""
    from dataclasses import replace

    def keep(table: dict[str, Any], mask: np.ndarray) -> dict[str, Any]:
        return {k: [x for x, m in zip(v, mask) if m] if isinstance(v, list) else v[mask] for k, v in table.items()}

    episodes = keep(run.episodes, run.episodes["step"] <= step)
    evaluations = keep(run.evaluations, run.evaluations["step"] <= step)
    metadata = run.metadata
    if trained_so_far(run)[0] > step:  # metadata.json speaks of the whole run: let the kept rows tell
        metadata = {**metadata, "step": 0, "wall_time": 0.0}
    return replace(run, metadata=metadata, episodes=episodes, evaluations=evaluations)


def config_difference(reference: Run, arm: Run) -> dict[str, tuple[Any, Any]]:
    """Agent-config fields in which an ablation arm differs from the reference runs: name -> (reference, arm)."""
    return differences(reference.agent_config, arm.agent_config)


def window_mean(run: Run, last_step: int, evaluations: int = 3) -> float:
    """Mean deterministic return of the last ``evaluations`` evaluations at or before ``last_step``:
    one number per seed that a single lucky or unlucky evaluation moves less."""
    ev = up_to(run, last_step).evaluations["mean_return"]
    if len(ev) == 0:
        raise ValueError(f"{run.run_dir} has no evaluation at or before step {last_step}")
    return float(np.mean(ev[-evaluations:]))


# ---- ablations -------------------------------------------------------------
@dataclass(frozen=True)
class Ablation:
    """One arm against the reference runs, on the seeds both have, both cut at the arm's budget.

    The comparison is fixed in advance: per seed, the mean of the last three
    deterministic evaluations at or before ``budget_steps`` (``window_mean``);
    ``table`` shows it with the seed-paired differences.
    """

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

        header = ["seed", "reference (defaults)", self.label, "arm - reference"]
        cells = [[str(seed), f"{r:.1f}", f"{a:.1f}", f"{d:+.1f}"]
                 for seed, r, a, d in zip(self.seeds, reference, arm, paired)]
        difference = spread(paired, "+")
        mean, std = _mean_std(paired)
        if std > 0:  # paired t statistic, len(paired) - 1 degrees of freedom
            difference += f" (t = {mean / (std / np.sqrt(len(paired))):.2f})"
        cells.append(["mean ± std", spread(reference), spread(arm), difference])
        caption = (f"Ablation {self.name}: mean of the last three deterministic evaluations up to step "
                   f"{self.budget_steps:,}, per seed; std over seeds; t: paired t statistic of the differences.")
        return _tabular(header, cells, caption=caption)


def ablations(reference: Sequence[Run], root: str | Path | Sequence[Path], at_step: int | None = None
              ) -> list[Ablation]:
    """Every arm under ``root`` (one folder of seed runs each; or the arm folders themselves, as a sweep
    grid names them) of the reference runs' algorithm.

    Without ``at_step``, each arm is compared at the steps all its seeds have reached
    (an arm still training included). With ``at_step``, at that step, on the seeds of
    the arm and of the reference that have reached it; arms without one are left out.
    Seeds without a reference run, or without an evaluation yet, are left out, so the
    comparison stays paired.
    """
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
        found.append(Ablation(arm_dir.name, config_difference(reference[0], arm[0]), budget,
                              [up_to(by_seed[run.train_config.seed], budget) for run in arm],
                              [up_to(run, budget) for run in arm]))
    return found


def plot_ablation(ablation: Ablation, ax: Axes | None = None) -> Axes:
    """Both sides' deterministic evaluation curves (mean and 95% band over the shared seeds)."""
    ax = _axes(ax, figsize=(7.5, 4.5))
    plot_evaluations(ablation.reference, ax=ax, label="reference (defaults)", reference=False)
    plot_evaluations(ablation.arm, ax=ax, label=ablation.label, reference=False)
    ax.set_title(f"{_algo_name(ablation.arm)} ablation {ablation.name}: first {ablation.budget_steps:,} steps")
    return ax
