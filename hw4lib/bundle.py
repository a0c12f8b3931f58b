"""Generate the single-file submission .py from the library (handout rule: "all codes in a single .py file").

The file is an output, never edited by hand: modules are concatenated in
dependency order, their package-relative imports replaced by the names already
defined above, and ``python hw4_submission.py --algo td3 --total-steps 2000``
trains without ``hw4lib`` being importable.
"""

from __future__ import annotations

import ast
import re
import textwrap
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
# build tooling and package glue stay out; everything a student wrote for the homework goes in
EXCLUDED = {"__init__", "__main__", "bundle", "report"}
# the submission is code a grader reads: an embedded blob (base64 data, a pickled model) is refused
BLOB = re.compile(r"[A-Za-z0-9+/]{200,}={0,2}")

HEADER = '''#!/usr/bin/env python3
"""Homework 4: all code in one file (generated from hw4lib by `make report`; do not edit).

Sections, in dependency order:
{modules}.

    python hw4_submission.py --algo td3 --total-steps 2000        # train (the default command)
    python hw4_submission.py train --algo ddpg --env Hopper-v5 --total-steps 300000 --seed 0
    python hw4_submission.py evaluate runs/<run> --episodes 10
    python hw4_submission.py --help
"""

from __future__ import annotations

import sys
'''

FOOTER = '''

# ==== entry point ======================================================================
if __name__ == "__main__":
    _argv = sys.argv[1:]
    if not _argv or (_argv[0] not in COMMANDS and _argv[0] not in ("-h", "--help")):
        _argv = ["train", *_argv]  # `python hw4_submission.py --algo td3 ...` means train
    sys.exit(main(_argv))
'''


def _relative_imports(tree: ast.Module, module: str) -> list[ast.ImportFrom]:
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.level > 0 or (node.module or "").split(".")[0] == "hw4lib"):
            out.append(node)
    return out


def _target_module(node: ast.ImportFrom) -> str | None:
    name = node.module or ""
    if node.level == 0:
        name = name.removeprefix("hw4lib").lstrip(".")
    return name or None  # None: `from . import x` names modules


def module_order(package_dir: Path = PACKAGE_DIR) -> list[str]:
    """Library modules in an order where each comes after those it imports at module level."""
    sources = {p.stem: p.read_text() for p in sorted(package_dir.glob("*.py")) if p.stem not in EXCLUDED}
    deps: dict[str, set[str]] = {}
    for name, text in sources.items():
        tree = ast.parse(text)
        deps[name] = set()
        for node in tree.body:  # module level only: imports inside functions run later
            if isinstance(node, ast.ImportFrom) and node in _relative_imports(tree, name):
                target = _target_module(node)
                targets = [target] if target else [a.name for a in node.names]
                deps[name] |= {t for t in targets if t in sources}
    order: list[str] = []
    visiting: set[str] = set()

    def visit(name: str) -> None:
        if name in order:
            return
        if name in visiting:
            raise RuntimeError(f"import cycle through hw4lib.{name}")
        visiting.add(name)
        for dep in sorted(deps[name]):
            visit(dep)
        visiting.discard(name)
        order.append(name)

    for name in sorted(sources):
        visit(name)
    return order


def _top_level_names(tree: ast.Module) -> set[str]:
    names: set[str] = set()
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            for t in targets:
                names |= {n.id for n in ast.walk(t) if isinstance(n, ast.Name)}
    return names


def _rewrite(text: str, module: str, modules: set[str]) -> str:
    """Replace package imports by what they bind, keeping every other line as written."""
    tree = ast.parse(text)
    lines = text.splitlines()
    for node in sorted(_relative_imports(tree, module), key=lambda n: n.lineno, reverse=True):
        indent = re.match(r"\s*", lines[node.lineno - 1]).group(0)
        target = _target_module(node)
        binds = []
        for alias in node.names:
            if target is None and alias.name in modules:   # `from . import runs`: the bundle is that module
                binds.append(f"{alias.asname or alias.name} = sys.modules[__name__]")
            elif alias.asname and alias.asname != alias.name:
                binds.append(f"{alias.asname} = {alias.name}")
        names = ", ".join(a.name for a in node.names)
        replacement = [f"{indent}{b}" for b in binds] or [  # a long list of names wraps, as the source did
            f"{indent}# {line}" for line in textwrap.wrap(f"bundled: {names} defined in this file", 110 - len(indent))]
        comment = lines[node.lineno - 1].split("#", 1)[1].strip() if "#" in lines[node.lineno - 1] else ""
        if comment and binds:
            replacement[0] += f"  # {comment}"
        lines[node.lineno - 1:node.end_lineno] = replacement
    kept = [line for line in lines if line.strip() != "from __future__ import annotations"]
    return "\n".join(kept).strip("\n") + "\n"


def bundle_source(package_dir: Path = PACKAGE_DIR) -> str:
    """The text of the single-file submission."""
    order = module_order(package_dir)
    seen: dict[str, str] = {}
    parts = [HEADER.format(modules=textwrap.fill(", ".join(order), 88))]
    for name in order:
        text = (package_dir / f"{name}.py").read_text()
        for top in _top_level_names(ast.parse(text)):
            if top in seen and not top.startswith("__"):
                raise RuntimeError(f"hw4lib.{name} and hw4lib.{seen[top]} both define {top!r} at module level; "
                                   "rename one so the single-file bundle stays correct")
            seen[top] = name
        if blob := BLOB.search(text):
            line = text.count("\n", 0, blob.start()) + 1
            raise RuntimeError(f"hw4lib/{name}.py line {line} holds a {len(blob.group())}-character base64-like run; "
                               "the single-file submission must be readable code, not embedded data")
        parts.append(f"\n\n# ==== hw4lib/{name}.py {'=' * max(0, 70 - len(name))}\n")
        parts.append(_rewrite(text, name, set(order)))
    parts.append(FOOTER)
    source = "".join(parts)
    compile(source, "hw4_submission.py", "exec")  # a bundle that does not parse is never written
    return source


def write_bundle(out: str | Path, package_dir: Path = PACKAGE_DIR) -> Path:
    from .runs import atomic_write_bytes

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(out, bundle_source(package_dir).encode())
    return out
