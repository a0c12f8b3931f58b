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


# ---- the run folder has one owner: runs.py ------------------------------------
RUN_FILE_NAMES = ("config.json", "metadata.json", "checkpoint.pt", "checkpoint.prev.pt", "final.pt", "episodes.csv",
                  "evaluations.csv")
RUNS_PRIVATE = {"CONFIG", "METADATA", "EPISODES", "EVALUATIONS", "CHECKPOINT", "PREVIOUS_CHECKPOINT", "FINAL",
                "RUN_FILES", "EPISODE_COLUMNS", "EVALUATION_COLUMNS", "read_json", "write_json", "read_csv",
                "write_csv", "append_csv_row"}


def run_file_uses(path: Path) -> list[str]:
    """Where a module names a run file or uses runs.py's file names or the raw readers/writers (files.py) that
runs.py alone calls for run files (docstrings aside)."""
    tree = ast.parse(path.read_text())
    docstrings = {id(node.body[0].value) for node in ast.walk(tree)
                  if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))
                  and node.body and isinstance(node.body[0], ast.Expr)
                  and isinstance(node.body[0].value, ast.Constant)}
    runs_aliases = {"runs"}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level and node.module is None:
            runs_aliases |= {alias.asname or alias.name for alias in node.names if alias.name == "runs"}
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings:
            found += [f"{path.name}:{node.lineno} '{name}'" for name in RUN_FILE_NAMES if name in node.value]
        elif isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) \
                and node.value.id in runs_aliases and node.attr in RUNS_PRIVATE:
            found.append(f"{path.name}:{node.lineno} runs.{node.attr}")
        elif isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[-1] in ("runs", "files"):
            found += [f"{path.name}:{node.lineno} import {a.name}" for a in node.names if a.name in RUNS_PRIVATE]
    return found


def test_only_runs_py_names_or_parses_a_run_file():
    found = [use for path in sorted((ROOT / "hw4lib").glob("*.py")) if path.name not in ("runs.py", "files.py")
             for use in run_file_uses(path)]
    assert not found, f"{len(found)} places outside runs.py: {found}"


def test_the_run_file_check_sees_each_kind_of_use(tmp_path):
    source = tmp_path / "mod.py"
    source.write_text('"""Reads metadata.json (a docstring: allowed)."""\nfrom . import runs as r\n'
                      'from .runs import read_csv\n\ndef f(p):\n    x = p / "final.pt"\n    return r.METADATA, x\n')
    uses = sorted(u.split(" ", 1)[1] for u in run_file_uses(source))
    assert uses == ["'final.pt'", "import read_csv", "runs.METADATA"], uses


def test_the_per_step_loop_fits_on_one_screen_and_its_state_is_typed():
    tree = ast.parse((ROOT / "hw4lib" / "training.py").read_text())
    functions = {n.name: n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
    loops = [n for n in ast.walk(functions["_loop"]) if isinstance(n, (ast.While, ast.For))]
    assert len(loops) == 1, "one loop over env steps"
    assert loops[0].end_lineno - loops[0].lineno + 1 <= 60, loops[0].end_lineno - loops[0].lineno + 1
    assert all(arg.annotation is not None for arg in functions["_loop"].args.args)
    trainer = next(n for n in ast.walk(tree) if isinstance(n, ast.ClassDef) and n.name == "Trainer")
    fields = [n for n in trainer.body if isinstance(n, ast.AnnAssign)]
    assert len(fields) >= 10 and not [n for n in trainer.body if isinstance(n, ast.Assign)], "typed fields only"
    # the steps of Algorithms 1 and 2 are named where the loop takes them
    calls = {n.func.attr for n in ast.walk(loops[0]) if isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute)}
    assert {"act", "store", "update", "evaluate", "end_episode", "checkpoint"} <= calls, calls


def test_analysis_computes_and_imports_no_view():
    imports = imported_modules(ROOT / "hw4lib" / "analysis.py")
    assert not {m for m in imports if m.split(".")[:2] in (["hw4lib", "tables"], ["hw4lib", "plotting"],
                                                           ["hw4lib", "rollout"], ["hw4lib", "envs"])}, imports
    source = (ROOT / "hw4lib" / "analysis.py").read_text()
    assert source.count("_stats().bootstrap(") == 1 and source.count(".bootstrap(") == 1, "one bootstrap entry point"
    for name in ("TD3", "DDPG", "td3", "ddpg"):  # no algorithm written into the summary
        assert f'"{name}"' not in source, name


def test_analysis_opens_no_file_and_its_rule_is_the_t_quantile():
    """The numbers module takes loaded runs and arrays: finding, opening and naming run folders is grouping's
    and runs'. The registered rule's 2.26 is t at 0.975 for nine degrees of freedom, to two decimals."""
    from hw4lib import analysis

    tree = ast.parse((ROOT / "hw4lib" / "analysis.py").read_text())
    called = {n.func.attr if isinstance(n.func, ast.Attribute) else getattr(n.func, "id", "")
              for n in ast.walk(tree) if isinstance(n, ast.Call)}
    assert not called & {"open", "read_text", "iterdir", "glob", "rglob", "load_run", "load_runs", "RunFolder",
                         "read_csv", "read_json"}, called
    assert analysis.RULE_T == round(analysis.critical_t(analysis.RULE_PAIRS), 2) == 2.26


def module_imports(path: Path) -> tuple[set[str], list[str]]:
    """The hw4lib modules a module imports at its top level, and where it imports one inside a function."""
    tree = ast.parse(path.read_text())
    top = set()
    for node in tree.body:
        if isinstance(node, ast.ImportFrom) and node.level:
            top |= {node.module.split(".")[0]} if node.module else {a.name for a in node.names}
    inside = [f"{path.name}:{node.lineno}" for fn in ast.walk(tree) if isinstance(fn, (ast.FunctionDef,
                                                                                         ast.AsyncFunctionDef))
              for node in ast.walk(fn) if isinstance(node, ast.ImportFrom) and node.level]
    return top, inside


def test_no_hw4lib_import_inside_a_function_and_no_import_cycle():
    graph, inside = {}, []
    for path in sorted((ROOT / "hw4lib").glob("*.py")):
        graph[path.stem], found = module_imports(path)
        inside += found
    assert not inside, inside

    def reaches(start: str, seen: set[str]) -> set[str]:
        for dep in graph.get(start, ()):
            if dep not in seen:
                seen.add(dep)
                reaches(dep, seen)
        return seen

    assert not [m for m in graph if m in reaches(m, set())], "an import cycle"


def test_every_function_in_hw4lib_and_benchmarks_fits_on_one_screen():
    long = [f"{path.relative_to(ROOT)}:{fn.name} ({fn.end_lineno - fn.lineno + 1} lines)"
            for path in sorted([*(ROOT / "hw4lib").glob("*.py"), *(ROOT / "benchmarks").glob("*.py")])
            for fn in ast.walk(ast.parse(path.read_text()))
            if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)) and fn.end_lineno - fn.lineno + 1 > 60]
    assert not long, long


def test_no_notebook_code_cell_is_over_20_lines():
    long = [(path.name, i, n) for path in sorted((ROOT / "notebooks").glob("*.ipynb"))
            for i, cell in enumerate(json.loads(path.read_text())["cells"])
            if cell["cell_type"] == "code" and (n := len("".join(cell["source"]).splitlines())) > 20]
    assert not long, long

