"""Records the legend labels of every figure that is drawn to an image (a notebook's inline output, a
``savefig``): ``install(log)`` appends one JSON line per figure to ``log``. Installed in-process by a test,
or in a notebook kernel by the IPython startup file that ``startup_dir`` writes (the kernel inherits
``IPYTHONDIR`` and ``HW4_LEGEND_LOG``)."""

from __future__ import annotations

import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def legends(figure) -> list[dict]:
    """Per legend (each Axes', then the figure's own): the title of what it belongs to and its labels."""
    found = [(ax.get_title(), legend) for ax in figure.axes if (legend := ax.get_legend()) is not None]
    found += [(figure.get_suptitle() or "figure", legend) for legend in figure.legends]
    return [{"title": title, "labels": [t.get_text() for t in legend.get_texts()]} for title, legend in found]


def wrap(draw, log: str | Path):
    """``FigureCanvasBase.print_figure`` that first appends the figure's legends to ``log``."""
    def print_figure(self, *args, **kwargs):
        with open(log, "a") as f:
            f.write(json.dumps(legends(self.figure)) + "\n")
        return draw(self, *args, **kwargs)

    return print_figure


def install(log: str | Path) -> None:
    """For the rest of this process (a notebook kernel's)."""
    from matplotlib.backend_bases import FigureCanvasBase

    FigureCanvasBase.print_figure = wrap(FigureCanvasBase.print_figure, log)


def startup_dir(folder: Path, log: Path) -> dict[str, str]:
    """An IPYTHONDIR whose startup file installs the probe; the environment a kernel needs for it."""
    startup = folder / "profile_default" / "startup"
    startup.mkdir(parents=True, exist_ok=True)
    (startup / "00-legend-probe.py").write_text(
        f"import os, sys\nsys.path.insert(0, {str(ROOT)!r})\n"
        "from tests.legend_probe import install\ninstall(os.environ['HW4_LEGEND_LOG'])\n")
    return {"IPYTHONDIR": str(folder), "HW4_LEGEND_LOG": str(log)}


def read(log: Path) -> list[list[dict]]:
    """One entry per figure drawn: its legends."""
    return [json.loads(line) for line in log.read_text().splitlines()] if log.exists() else []


def repeated(figures: list[list[dict]]) -> list[tuple[str, list[str]]]:
    """(axes title, labels) of each legend that shows a label more than once."""
    return [(legend["title"], legend["labels"]) for figure in figures for legend in figure
            if len(set(legend["labels"])) < len(legend["labels"])]


__all__ = ["install", "legends", "read", "repeated", "startup_dir", "wrap"]
