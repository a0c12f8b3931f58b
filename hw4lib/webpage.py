"""The report as a web page: the PDF's document, with its Hopper videos playing in the page.

``write_webpage`` exports the notebook that ``report.combine`` makes (answers first, then the appendix; the
cells the PDF leaves out left out here too, by ``document.cell_filters``) with nbconvert's HTML exporter and
the ``hw4web`` template into ``build/hw4_report.html``, and beside it ``build/hw4_report_files/``:

- ``videos/``: each rollout video of the notebooks (``render.RolloutVideo`` embeds its mp4 as a data URI),
  written out as its mp4 and shown by a ``<video controls>`` with a relative ``src``;
- ``mathjax/``: the parts of MathJax 2.7 that the page loads (``MATHJAX_PARTS``), copied from Debian's
  ``libjs-mathjax``, so the math is typeset with no network.

Figures stay in the page as data URIs. Nothing is fetched from any other place: the page works opened from
disk (file://) and from a plain static server (``python -m http.server``); tests/test_html_report.py checks
both in headless Chromium.
"""

from __future__ import annotations

import base64
import copy
import html
import re
import shutil
from dataclasses import dataclass
from pathlib import Path

from .document import FRONT_LATEX, TEMPLATES, ReportBuildError, cell_filters

MATHJAX_DIR = Path("/usr/share/javascript/mathjax")
MATHJAX_PACKAGE = "libjs-mathjax"
MATHJAX_CONFIG = "TeX-AMS_CHTML"  # TeX input with the AMS extensions, CommonHTML output (web fonts)
# what a page with that config loads, checked in headless Chromium (tests/test_html_report.py fails on any
# request that finds no file): the loader, the config (it holds the TeX input), the element jax's operator
# tables, the CommonHTML output and its font data, the TeX woff fonts (for a browser without MathJax's fonts
# installed), and the extensions, which load on demand (TeX macros such as \boldsymbol, the right-click menu)
MATHJAX_PARTS = ("MathJax.js", f"config/{MATHJAX_CONFIG}.js", "jax/element/mml",
                 "jax/output/CommonHTML", "extensions", "fonts/HTML-CSS/TeX/woff")
VIDEO_SRC = re.compile(r'src="data:video/mp4;base64,([A-Za-z0-9+/=\s]+)"')
CAPTION = re.compile(r"<([\w.-]+\.mp4): ")  # render.RolloutVideo's text/plain names its mp4
HEADING = re.compile(r'<h([1-6]) id="([^"]*)">(.*?)<a class="anchor-link" href="#[^"]*">', re.S)


@dataclass
class WebPage:
    html: Path
    files: Path
    videos: list[Path]
    mathjax_files: int


def missing_mathjax(mathjax_dir: Path = MATHJAX_DIR) -> str | None:
    """Why the page's MathJax cannot be copied from ``mathjax_dir`` (None: it can)."""
    absent = [part for part in MATHJAX_PARTS if not (mathjax_dir / part).exists()]
    if absent:
        return (f"MathJax not found in {mathjax_dir} (missing {', '.join(absent)}; Debian package "
                f"{MATHJAX_PACKAGE}, installed by `sudo make system-deps`)")
    return None


def front_html() -> str:
    """The PDF's reading note, with a link to the appendix in place of its page number."""
    text, n = re.subn(r"from page~\\pageref\{hw4-appendix\} on", '<a href="#Appendix">at the end</a>', FRONT_LATEX)
    if n != 1 or "\\" in text:  # the note was reworded: say the gist rather than show LaTeX
        return 'The answers in the handout\'s order; the <a href="#Appendix">appendix</a> holds what they rest on.'
    return text.replace("~", " ")


def _videos_to_files(nb, folder: Path, prefix: str) -> list[Path]:
    """Write each output's data-URI mp4 to ``folder`` and point its ``<video>`` at the file (``prefix`` +
    name, relative to the page)."""
    written: list[Path] = []
    for cell in nb.cells:
        for output in cell.get("outputs", []) if cell.cell_type == "code" else []:
            data = output.get("data", {})
            if "data:video/mp4;base64," not in data.get("text/html", ""):
                continue
            match = CAPTION.search(data.get("text/plain", ""))
            name = match.group(1) if match else f"video{len(written) + 1}.mp4"
            if folder / name in written:
                name = f"{Path(name).stem}-{len(written) + 1}.mp4"

            def to_file(m: re.Match, name: str = name) -> str:
                folder.mkdir(parents=True, exist_ok=True)
                (folder / name).write_bytes(base64.b64decode("".join(m.group(1).split())))
                written.append(folder / name)
                return f'src="{html.escape(prefix + name)}"'

            shown = VIDEO_SRC.sub(to_file, data["text/html"])
            data["text/html"] = shown.replace("<video ", '<video preload="metadata" ', 1)  # its length, its frame
    return written


def _with_contents(page: str) -> str:
    """The contents under the title block, as on the PDF's first page (the level-1 and level-2 headings), each
    heading's id made unique first (two sections share "Results"), so that every entry leads to its own."""
    items: list[tuple[int, str, str]] = []
    seen: dict[str, int] = {}

    def unique(m: re.Match) -> str:
        level, anchor, text = int(m.group(1)), m.group(2), m.group(3)
        seen[anchor] = seen.get(anchor, 0) + 1
        if seen[anchor] > 1:
            anchor = f"{anchor}-{seen[anchor]}"
        if level <= 2:
            items.append((level, anchor, text.strip()))
        return f'<h{level} id="{anchor}">{text}<a class="anchor-link" href="#{anchor}">'

    page = HEADING.sub(unique, page)
    lines, depth = ['<nav class="hw4-contents"><p><b>Contents</b></p>', "<ul>"], 1
    for level, anchor, text in items:
        while depth < level:
            lines.append("<ul>")
            depth += 1
        while depth > level:
            lines.append("</ul>")
            depth -= 1
        lines.append(f'<li><a href="#{anchor}">{text}</a></li>')
    lines += ["</ul>"] * depth + ["</nav>"]
    return page.replace("<!-- hw4-contents -->", "\n".join(lines), 1)


def write_webpage(nb, out_html: str | Path, *, show_code: bool = False, mathjax_dir: Path = MATHJAX_DIR) -> WebPage:
    """Write ``nb`` (``report.combine``'s notebook) as ``out_html`` and its ``<stem>_files/`` folder."""
    from nbconvert import HTMLExporter

    out_html = Path(out_html)
    files = out_html.with_name(f"{out_html.stem}_files")
    why = missing_mathjax(mathjax_dir)
    if why:
        raise ReportBuildError(f"cannot write {out_html.name}: {why}")
    shutil.rmtree(files, ignore_errors=True)
    nb, _ = cell_filters().preprocess(copy.deepcopy(nb), {})  # first, so no video of a removed cell is written
    nb.metadata["hw4_front_html"] = front_html()
    videos = _videos_to_files(nb, files / "videos", f"{files.name}/videos/")
    exporter = HTMLExporter(template_name="hw4web", extra_template_basedirs=[str(TEMPLATES)])
    exporter.mathjax_url = f"{files.name}/mathjax/MathJax.js?config={MATHJAX_CONFIG}"
    exporter.exclude_input = not show_code
    exporter.exclude_input_prompt = exporter.exclude_output_prompt = True
    page, _ = exporter.from_notebook_node(nb, resources={"metadata": {"name": out_html.stem}})
    n_files = 0
    for part in MATHJAX_PARTS:
        source, target = mathjax_dir / part, files / "mathjax" / part
        if source.is_dir():
            shutil.copytree(source, target)
            n_files += sum(1 for p in target.rglob("*") if p.is_file())
        else:
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(source, target)
            n_files += 1
    out_html.parent.mkdir(parents=True, exist_ok=True)
    tmp = out_html.with_name(f".{out_html.name}.tmp")
    tmp.write_text(_with_contents(page), encoding="utf-8")
    tmp.replace(out_html)
    return WebPage(html=out_html, files=files, videos=videos, mathjax_files=n_files)
