"""Tables for the notebooks and the PDF, in one place: a ``Table`` is markdown in Jupyter and a LaTeX
``tabular`` that fits the text width in the PDF (nbconvert's LaTeX exporter prefers ``text/latex``).
Everything here formats numbers it is given; computing them is ``analysis``'s job.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import fields
from typing import Any

from .config import field_help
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


def _seconds(value: float) -> str:
    return f"{value:.0f} s" if value < 120 else f"{value / 60:.1f} min" if value < 7200 else f"{value / 3600:.2f} h"


def _steps_short(value: float) -> str:
    """An env step count in thousands: 235k, or 74.2k when not a whole thousand."""
    if float(value).is_integer() and int(value) % 1000 == 0:
        return f"{int(value) // 1000:,}k" if value else "0"
    return f"{value / 1000:,.1f}k"


_FORMATS = {"steps": "{:,.0f}".format, "time": _seconds, "return": "{:.1f}".format}
_COLUMNS = (("final_step", "last eval step", "steps"), ("final_return", "final eval return", "return"),
            ("best_return", "best eval return", "return"), ("best_step", "best at step", "steps"),
            ("training_return", "train return (last 10)", "return"),
            ("steps_to_threshold", "steps to ≥ {t:g}", "steps"), ("time_to_threshold", "time to ≥ {t:g}", "time"),
            ("total_steps", "steps", "steps"), ("wall_time", "wall time", "time"))  # after "seed"


def _cell(value: Any, kind: str, missing: str = "–") -> str:
    if value is None:
        return missing
    if isinstance(value, tuple):  # (mean, std) of the summary row
        return f"{_FORMATS[kind](value[0])} ± {_FORMATS[kind](value[1])}"
    return _FORMATS[kind](value)


def table_markdown(rows: Sequence[Mapping[str, Any]]) -> Table:
    """``analysis.results_table`` rows as a ten-column table."""
    header = ["seed"] + [title.format(t=rows[0]["threshold"]) for _, title, _ in _COLUMNS]
    cells = []
    for row in rows:
        line = [str(row["seed"])] + [_cell(row.get(key), kind, "not reached" if key.endswith("_threshold") else "–")
                                     for key, _, kind in _COLUMNS]
        if isinstance(row.get("reached"), str):  # the summary row: over how many seeds the threshold columns are
            line[6] = (f"{line[6]} ({row['reached']} reached)" if row["steps_to_threshold"] else
                       f"not reached ({row['reached']})")
        cells.append(line)
    return _tabular(header, cells)


def _stack(*lines: str) -> str:
    """LaTeX for text lines stacked in one cell, the first on the row's baseline (a nested tabular)."""
    lines = tuple(line for line in lines if line)
    if len(lines) == 1:
        return _latex_escape(lines[0])
    return r"\begin{tabular}[t]{@{}l@{}}" + r"\\".join(_latex_escape(line) for line in lines) + r"\end{tabular}"


def display_table(rows: Sequence[Mapping[str, Any]]) -> Table:
    """``analysis.results_table`` rows for a notebook: in Jupyter ``table_markdown``'s ten columns; in the PDF
    six columns in the text's width: each value beside its step, a step column that is the same for every
    seed moved into the caption, and the summary row's cells on two lines."""
    seeds, summary = list(rows[:-1]), rows[-1]
    same_final = len(seeds) > 1 and len({r["final_step"] for r in seeds}) == 1
    same_total = len(seeds) > 1 and len({r["total_steps"] for r in seeds}) == 1
    one = "{:.1f}".format

    def at(value: Any, step: Any) -> str:
        return "–" if value is None else f"{value:.1f} at {_steps_short(step)}"

    def first(r: Mapping[str, Any]) -> str:
        steps = r["steps_to_threshold"]
        return "not reached" if steps is None else f"{_steps_short(steps)}, {_seconds(r['time_to_threshold'])}"

    latex_cells = [[_latex_escape(cell) for cell in (
        str(r["seed"]), _cell(r["final_return"], "return") if same_final else at(r["final_return"], r["final_step"]),
        at(r["best_return"], r["best_step"]), _cell(r["training_return"], "return"), first(r),
        _seconds(r["wall_time"]) if same_total else f"{_steps_short(r['total_steps'])}, {_seconds(r['wall_time'])}")]
        for r in seeds]

    def mean_std(*pairs: tuple[Any, Any], suffix: str = "", sep: str = ", ") -> str:
        """One cell of the summary row: the means (unit per pair) over the stds, "±" before each std."""
        if any(p is None for p, _ in pairs):
            return _stack("–")
        return _stack(sep.join(unit(p[0]) for p, unit in pairs), ", ".join(f"± {unit(p[1])}" for p, unit in pairs),
                      suffix)

    s = summary
    latex_cells.append([
        _stack("mean", "± std"),
        mean_std((s["final_return"], one)) if same_final else
        mean_std((s["final_return"], one), (s["final_step"], _steps_short), sep=" at "),
        mean_std((s["best_return"], one), (s["best_step"], _steps_short), sep=" at "),
        mean_std((s["training_return"], one)),
        mean_std((s["steps_to_threshold"], _steps_short), (s["time_to_threshold"], _seconds),
                 suffix=f"({s['reached']} reached)") if s["steps_to_threshold"] is not None
        else _stack(f"not reached ({s['reached']})"),
        mean_std((s["wall_time"], _seconds)) if same_total else
        mean_std((s["total_steps"], _steps_short), (s["wall_time"], _seconds))])
    same = "; ".join(x for x in (f"last evaluation at step {seeds[0]['final_step']:,}" if same_final else "",
                                 f"{seeds[0]['total_steps']:,} steps trained" if same_total else "") if x)
    threshold = s["threshold"]
    caption = ((f"Every seed: {same}. " if same else "")
               + "Final eval return: mean of the deterministic episodes of the last evaluation; best: the highest "
               f"evaluation; train return: mean of the last 10 training episodes (with noise); first eval ≥ "
               f"{threshold:g}: its step and the wall time to it; k: thousand env steps. Last row: mean ± sample "
               "std over seeds (threshold column: over the seeds that reached it).")
    latex_header = [_latex_escape(h) for h in (
        "seed", "final eval return" if same_final else "final eval return, at step", "best eval return, at step",
        "train return (last 10)", f"first eval ≥ {threshold:g}: step, time",
        "wall time" if same_total else "trained: steps, wall time")]
    latex = _tabular(latex_header, [], latex_header=latex_header, latex_cells=latex_cells, caption=caption).latex
    return Table(str(table_markdown(rows)) + f"\n\n{caption}", latex)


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
    """The run's agent config and training budget, the handout's symbol beside each field, the two
    deviations from the handout (``learning_starts``, ``behavior_actor``) marked."""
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
    caption = (f"{run.algo.upper()} config of {run.run_dir.name} (seed {train.seed}). "
               "Deviations from the handout: learning_starts (uniform-random warm-up without updates) "
               "and behavior_actor (which actor explores).")
    header = ["field", "symbol", "value", "meaning"]  # a paragraph column for the long meanings
    return _tabular(header, cells, latex_header=header, latex_cells=latex_cells, caption=caption,
                    colspec=r"lllp{0.5\linewidth}", float_=True)
