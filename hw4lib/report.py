"""Build the submission (handout "Rules"): one PDF with the proofs and figures, one .py with all code.

``build_report`` executes every notebook headless, top to bottom, into
``build/executed/``, and joins them into one document: the answers first, in
handout order (Problem 1: the proofs and the checks in brief; 2.1 the environment;
2.2 DDPG; 2.3 TD3; 3 Survey; the collaboration and language-model statements
from ``report.toml``), then the appendix: every notebook cell tagged ``appendix``
(the numerical checks in full, run listings, code listings, full configs,
overestimation measurements, spread tables, ablations), in notebook order. nbconvert's
LaTeX exporter and xelatex typeset it. Cells tagged ``build-log`` (rendering
backends, timings) keep their outputs in the executed notebooks and in
``build/hw4_report.log``, never in the PDF. ``webpage.write_webpage`` writes the same
combined notebook as ``build/hw4_report.html``, its videos playing, offline. ``bundle.write_bundle``
writes the single-file code.
"""

from __future__ import annotations

import copy
import datetime
import os
import re
import shutil
import subprocess
import sys
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from . import webpage
from .bundle import write_bundle
from .document import BUILD_LOG_TAG, FRONT_LATEX, TEMPLATES, ReportBuildError, cell_filters
from .errors import UsageError
from .notebook import check_runs_folder, own_budget, results_folder
from .protocol import ROOT

NOTEBOOKS = ("01_monotonic_improvement.ipynb", "02_ddpg_hopper.ipynb", "03_td3_hopper.ipynb")
SUBPROBLEMS = ("1a", "1b", "1c", "2.2", "2.3")
SECTION_OF_NOTEBOOK = {NOTEBOOKS[0]: ("1a", "1b", "1c"), NOTEBOOKS[1]: ("2.2",), NOTEBOOKS[2]: ("2.3",)}
TEX_PACKAGES = {"xelatex": "texlive-xetex", "pandoc": "pandoc"}


@dataclass(frozen=True)
class StudentSettings:
    """What only the student can write (``report.toml``); empty means 'not filled in yet'."""

    name: str = ""
    title: str = "Homework 4: Monotonic Policy Improvement, DDPG and TD3"
    course: str = "6501 Reinforcement Learning (Spring 2024)"
    collaboration: dict[str, str] = field(default_factory=dict)
    llm_use: str = ""
    survey: str = ""


def placeholder(what: str) -> str:
    return f"**[TO FILL IN — report.toml: {what}]**"


def read_settings(path: str | Path) -> StudentSettings:
    """Parse ``report.toml``; a malformed file or field is a one-line ``UsageError`` naming it."""
    path = Path(path)
    if not path.exists():
        return StudentSettings()
    try:
        data = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise UsageError(f"{path}: not valid TOML ({exc})") from None
    allowed = {"student": {"name", "title", "course"}, "collaboration": set(SUBPROBLEMS),
               "llm": {"use"}, "survey": {"answer"}}
    for section, values in data.items():
        if section not in allowed:
            raise UsageError(f"{path}: unknown section [{section}]; allowed: {', '.join(allowed)}")
        if not isinstance(values, dict):
            raise UsageError(f"{path}: {section} must be a [{section}] table")
        for key, value in values.items():
            if key not in allowed[section]:
                names = ", ".join(sorted(allowed[section]))
                raise UsageError(f"{path}: unknown field {section}.{key}; allowed: {names}")
            if not isinstance(value, str):
                raise UsageError(f"{path}: {section}.{key} must be text in quotes, got {value!r}")
    student = data.get("student", {})
    defaults = StudentSettings()
    return StudentSettings(name=student.get("name", "").strip(), title=student.get("title", defaults.title).strip(),
                           course=student.get("course", defaults.course).strip(),
                           collaboration={k: v.strip() for k, v in data.get("collaboration", {}).items()},
                           llm_use=data.get("llm", {}).get("use", "").strip(),
                           survey=data.get("survey", {}).get("answer", "").strip())


def _label(key: str) -> str:
    return f"{key[0]}({key[1]})" if key[0] == "1" else key


def collaboration_markdown(settings: StudentSettings, keys: tuple[str, ...]) -> str:
    lines = ["**Collaboration.**", ""]
    for key in keys:
        text = settings.collaboration.get(key, "") or placeholder(f'collaboration."{key}"')
        lines.append(f"- {_label(key)}: {text}")
    return "\n".join(lines)


def statements_markdown(settings: StudentSettings) -> str:
    """The handout's two statements in one section: collaboration per sub-problem, use of language models."""
    rows = [f"- {_label(key)}: {settings.collaboration.get(key, '') or placeholder(f'collaboration.{key}')}"
            for key in SUBPROBLEMS]
    return "\n".join(["# Collaboration and use of language models", "", "**Collaboration, per sub-problem.**",
                      "", *rows, "", "**Use of language models.**", "",
                      settings.llm_use or placeholder("llm.use")])


APPENDIX_TAG = "appendix"
# where each notebook's collaboration note goes: under its section's heading
SECTION_HEADING = {NOTEBOOKS[0]: "# Problem 1", NOTEBOOKS[1]: "# 2.2", NOTEBOOKS[2]: "# 2.3"}
APPENDIX_INTRO = (
    "# Appendix\n\n"
    "What the answers rest on: the numerical checks of Problem 1 in full; for DDPG and TD3 the run folders, "
    "the code of each algorithm's lines, the full configs, the critics' overestimation and the spread of late "
    "evaluations, and, where such runs lie beside them, the ablations that chose the defaults and the peer.")



def _tags(cell) -> set[str]:
    return set(cell.get("metadata", {}).get("tags", []))


def _markdown(cell) -> str:
    """A cell's markdown: its source, or for a code cell that writes its text from the runs (a heading naming
    the env, say) the first markdown it displayed; '' for neither."""
    if cell.cell_type == "markdown":
        return cell.source
    shown = [o["data"]["text/markdown"] for o in cell.get("outputs", []) if "text/markdown" in o.get("data", {})]
    return shown[0].lstrip() if cell.cell_type == "code" and shown else ""


def combine(notebooks: dict[str, object], settings: StudentSettings):
    """One notebook: the answers in handout order, each section with its collaboration note, the survey
    and the statements; then the appendix, every cell tagged ``appendix``, in notebook order."""
    import nbformat
    from nbformat.v4 import new_markdown_cell, new_notebook, new_raw_cell

    combined = new_notebook()
    combined.metadata = copy.deepcopy(next(iter(notebooks.values())).metadata)
    combined.metadata.pop("hw4lib", None)  # the build log of one notebook, not of the report
    combined.metadata.update(title=f"{settings.title}", date=datetime.date.today().strftime("%B %d, %Y"),
                             authors=[{"name": settings.name or "[TO FILL IN — report.toml: student.name]"}],
                             hw4_course=settings.course, hw4_front_latex=FRONT_LATEX)
    appendix = []
    for name, nb in notebooks.items():
        cells = [c for c in nb.cells if APPENDIX_TAG not in _tags(c)]
        appendix += [c for c in nb.cells if APPENDIX_TAG in _tags(c)]
        # the collaboration note goes right under the section's heading
        heading = SECTION_HEADING.get(name, "#")
        at = next((i for i, c in enumerate(cells) if _markdown(c).startswith(heading)),
                  next((i for i, c in enumerate(cells) if _markdown(c)), 0))
        cells.insert(at + 1, new_markdown_cell(collaboration_markdown(settings, SECTION_OF_NOTEBOOK.get(name, ()))))
        combined.cells.extend(cells)
    combined.cells.append(new_markdown_cell("# 3 Survey\n\n" + (settings.survey or placeholder("survey.answer"))))
    combined.cells.append(new_markdown_cell(statements_markdown(settings)))
    if appendix:
        combined.cells.append(new_raw_cell(r"\clearpage\phantomsection\label{hw4-appendix}",
                                           metadata={"raw_mimetype": "text/latex"}))
        combined.cells.append(new_markdown_cell(APPENDIX_INTRO))
        combined.cells.extend(appendix)
    nbformat.validate(combined)
    return combined


def build_log(nb) -> list[str]:
    """The text outputs of a notebook's ``build-log`` cells (backends, timings): the build log's, not the PDF's."""
    lines = []
    for cell in nb.cells:
        if cell.cell_type == "code" and BUILD_LOG_TAG in _tags(cell):
            for output in cell.get("outputs", []):
                text = output.get("text", "") or output.get("data", {}).get("text/plain", "")
                lines += [line for line in text.splitlines() if line.strip()]
    return lines


# ---- executing notebooks --------------------------------------------------------
def execute_notebook(source: Path, target: Path, timeout: int = 1800, environ: dict[str, str] | None = None):
    """Run a notebook top to bottom in a fresh kernel, with the notebooks folder as cwd and ``environ`` set
    in the kernel's environment (the kernel inherits this process's)."""
    import nbformat
    from nbclient import NotebookClient

    nb = nbformat.read(source, as_version=4)
    saved = {name: os.environ.get(name) for name in ("MPLBACKEND", *(environ or {}))}
    os.environ.pop("MPLBACKEND", None)  # the kernel must keep the inline backend, or figures vanish
    os.environ.update(environ or {})
    try:
        NotebookClient(nb, timeout=timeout, kernel_name="python3",
                       resources={"metadata": {"path": str(source.parent)}}).execute()
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value
    target.parent.mkdir(parents=True, exist_ok=True)
    nbformat.write(nb, target)
    return nb


# ---- typesetting ----------------------------------------------------------------
def missing_tex_tools() -> list[str]:
    return [f"{tool} (Debian package {pkg})" for tool, pkg in TEX_PACKAGES.items() if shutil.which(tool) is None]


def require_tex_tools() -> None:
    missing = missing_tex_tools()
    if missing:
        raise ReportBuildError(f"cannot build the PDF: missing {', '.join(missing)}; "
                               "install with: sudo make system-deps")


def notebook_to_latex(nb, show_code: bool) -> tuple[str, dict]:
    from nbconvert import LatexExporter

    exporter = LatexExporter(template_name="hw4report", extra_template_basedirs=[str(TEMPLATES)])
    exporter.exclude_input = not show_code
    exporter.exclude_input_prompt = exporter.exclude_output_prompt = True
    exporter.register_preprocessor(cell_filters(), enabled=True)
    return exporter.from_notebook_node(nb, resources={"metadata": {"name": "hw4_report"}})


def typeset(tex: str, resources: dict, out_pdf: Path) -> dict:
    """xelatex twice (for the table of contents); returns the log's warnings that matter."""
    require_tex_tools()
    work = out_pdf.parent / "latex"
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    (work / "hw4_report.tex").write_text(tex)
    for name, data in resources.get("outputs", {}).items():
        (work / name).write_bytes(data)
    for _ in range(2):
        proc = subprocess.run(["xelatex", "-interaction=nonstopmode", "-halt-on-error", "hw4_report.tex"],
                              cwd=work, capture_output=True, text=True, errors="replace", timeout=600)
        if proc.returncode != 0:
            tail = "\n".join(proc.stdout.splitlines()[-25:])
            raise ReportBuildError(f"xelatex failed (full log: {work / 'hw4_report.log'}):\n{tail}")
    log = (work / "hw4_report.log").read_text(errors="replace")
    shutil.copyfile(work / "hw4_report.pdf", out_pdf)
    widths = [float(w) for w in re.findall(r"Overfull \\hbox \(([0-9.]+)pt too wide\)", log)]
    return {"missing_characters": sorted(set(re.findall(r"Missing character: There is no (.+?) in font", log))),
            "overfull_boxes": log.count("Overfull \\hbox"), "widest_overfull_pt": max(widths, default=0.0)}


@dataclass
class ReportResult:
    pdf: Path
    code: Path
    seconds: float
    missing_characters: list[str]
    overfull_boxes: int
    widest_overfull_pt: float = 0.0
    html: Path | None = None


def write_html(nb, out_html: Path, show_code: bool) -> tuple[Path | None, str]:
    """The web page of the same combined notebook (``hw4lib.webpage``), and its line for the build log. Without
    MathJax here (``libjs-mathjax``) no page, and the line says why: the PDF is the submission, the page is not."""
    why = webpage.missing_mathjax()
    if why:
        out_html.unlink(missing_ok=True)  # never leave a page of an earlier build beside this PDF
        shutil.rmtree(out_html.with_name(f"{out_html.stem}_files"), ignore_errors=True)
        return None, f"{out_html.name}: not written: {why}"
    page = webpage.write_webpage(nb, out_html, show_code=show_code)
    return page.html, (f"{out_html.name}: {len(page.videos)} video(s) in {page.files.name}/videos, MathJax "
                       f"({page.mathjax_files} files) in {page.files.name}/mathjax; opens from disk, no network")


def build_report(out_dir: str | Path = ROOT / "build", settings_path: str | Path = ROOT / "report.toml", *,
                 show_code: bool = False, execute: bool = True, notebooks_dir: Path = ROOT / "notebooks",
                 progress: bool = True, runs: str | Path | None = None) -> ReportResult:
    """Execute the notebooks (or reuse ``build/executed`` with ``execute=False``), write the PDF, the web page and
    the .py.
    ``runs``: the folder of run folders the Hopper sections show (``HW4_RESULTS``; default ``results/``)."""
    import nbformat

    started = time.perf_counter()
    out_dir = Path(out_dir)
    settings = read_settings(settings_path)  # a bad report.toml stops before any work
    budget = own_budget()  # a bad HW4_TRAIN_STEPS, or one that is all warm-up, is one line here, not a failed cell
    if runs is not None:
        runs = Path(runs).resolve()  # the kernels run in notebooks/
    if budget is None:  # with HW4_TRAIN_STEPS the notebooks train their own runs and read none
        check_runs_folder(runs or results_folder(), os.environ.get("HW4_ENV", "").strip() or None)
    require_tex_tools()
    executed, log = {}, []
    for name in NOTEBOOKS:
        source, target = Path(notebooks_dir) / name, out_dir / "executed" / name
        if execute or not target.exists():
            if progress:
                print(f"executing {name} ...", file=sys.stderr, flush=True)
            t0 = time.perf_counter()
            nb = execute_notebook(source, target, environ={"HW4_BUILD": str(out_dir.resolve()),
                                                           **({} if runs is None else {"HW4_RESULTS": str(runs)})})
            seconds = time.perf_counter() - t0
            nb.metadata["hw4lib"] = {"executed": datetime.datetime.now().isoformat(timespec="seconds"),
                                     "execution_seconds": round(seconds, 1), "build_log": build_log(nb)}
            nbformat.write(nb, target)
            executed[name] = nb
            if progress:
                print(f"  done in {seconds:.0f} s", file=sys.stderr, flush=True)
        else:
            executed[name] = nbformat.read(target, as_version=4)
        meta = executed[name].metadata.get("hw4lib", {})
        log.append(f"{name}: executed {meta.get('executed', '?')} in {meta.get('execution_seconds', '?')} s")
        log += [f"  {line}" for line in build_log(executed[name])]
    combined = combine(executed, settings)
    tex, resources = notebook_to_latex(combined, show_code)
    pdf = out_dir / "hw4_report.pdf"
    if progress:
        print("typesetting the PDF ...", file=sys.stderr, flush=True)
    checks = typeset(tex, resources, pdf)
    html, html_line = write_html(combined, out_dir / "hw4_report.html", show_code)
    code = write_bundle(out_dir / "hw4_submission.py")
    seconds = time.perf_counter() - started
    log.append(f"{pdf.name}: {checks['overfull_boxes']} overfull box(es), the widest "
               f"{checks['widest_overfull_pt']} pt; "
               f"missing characters: {', '.join(checks['missing_characters']) or 'none'}; built in {seconds:.0f} s")
    log.append(html_line)
    (out_dir / "hw4_report.log").write_text("\n".join(log) + "\n")
    if progress:
        print("\n".join(log), file=sys.stderr, flush=True)
    return ReportResult(pdf=pdf, code=code, seconds=seconds, html=html, **checks)
