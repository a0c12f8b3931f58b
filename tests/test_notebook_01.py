"""Execute notebooks/01_monotonic_improvement.ipynb headless: every claimed check asserts."""

from __future__ import annotations

from pathlib import Path

NOTEBOOK = Path(__file__).resolve().parents[1] / "notebooks" / "01_monotonic_improvement.ipynb"


def test_notebook_01_executes_with_figures_and_proofs(executed_notebooks) -> None:
    _, notebooks = executed_notebooks  # executed once per session in conftest; a failing check raises there
    nb, _ = notebooks[NOTEBOOK.name]
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.output_type == "error"]
    n_png = sum("image/png" in o.get("data", {}) for o in outputs)
    assert n_png >= 3, f"expected at least 3 figures, got {n_png}"
    markdown = "".join(o["data"]["text/markdown"] for o in outputs if "text/markdown" in o.get("data", {}))
    for part in ("1(a)", "1(b)", "1(c)"):
        assert f"Problem {part}" in markdown, f"the proofs output lacks Problem {part}"
