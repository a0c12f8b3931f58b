"""The layering the README describes, checked on the source: views draw, analysis computes, the training
loop trains, and the notebooks call the library instead of copying code between them."""

from __future__ import annotations

import ast
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
VIEWS = ("plotting", "tables", "render")  # they show; none may reach into the training loop


def imported_modules(path: Path) -> set[str]:
    """Every module a file imports, at module level or inside a function, relative imports resolved."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = ("hw4lib." if node.level else "") + (node.module or "")
            found.add(base.rstrip("."))
            found |= {f"{base.rstrip('.')}.{alias.name}" if base else alias.name for alias in node.names}
    return found


@pytest.mark.parametrize("module", VIEWS + ("analysis", "rollout"))
def test_no_view_and_no_analysis_imports_the_training_loop(module):
    imports = imported_modules(ROOT / "hw4lib" / f"{module}.py")
    assert not {m for m in imports if m.split(".")[:2] in (["hw4lib", "training"], ["hw4lib", "sweep"])}, imports


def test_the_check_sees_an_import_inside_a_function(tmp_path):
    source = tmp_path / "view.py"
    source.write_text("def f():\n    from .training import evaluate\n    return evaluate\n")
    assert "hw4lib.training" in imported_modules(source)


def test_plotting_draws_only():
    imports = imported_modules(ROOT / "hw4lib" / "plotting.py")
    assert not imports & {"hw4lib.rollout", "hw4lib.envs", "hw4lib.agents", "torch", "hw4lib.render"}, imports


def code_cells(name: str) -> list[list[str]]:
    cells = json.loads((ROOT / "notebooks" / name).read_text())["cells"]
    return [[line.rstrip() for line in "".join(c["source"]).splitlines() if line.strip()]
            for c in cells if c["cell_type"] == "code"]


def shared_runs(a: list[str], b: list[str]) -> int:
    """The longest run of consecutive non-blank lines the two cells have in common."""
    best = 0
    for i in range(len(a)):
        for j in range(len(b)):
            k = 0
            while i + k < len(a) and j + k < len(b) and a[i + k] == b[j + k]:
                k += 1
            best = max(best, k)
    return best


def test_the_hopper_notebooks_share_no_copied_code_longer_than_five_lines():
    ddpg, td3 = code_cells("02_ddpg_hopper.ipynb"), code_cells("03_td3_hopper.ipynb")
    copied = [(a[0], shared_runs(a, b)) for a in ddpg for b in td3 if shared_runs(a, b) > 5]
    assert not copied, copied


def test_no_notebook_reads_private_source():
    for path in (ROOT / "notebooks").glob("*.ipynb"):
        code = "\n".join("\n".join(cell) for cell in code_cells(path.name))
        assert "inspect.getsource" not in code and "training._" not in code, path.name
