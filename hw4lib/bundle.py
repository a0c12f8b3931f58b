"""Generate the single-file submission .py from the library (handout rule: "all codes in a single .py file").

The file is an output, never edited by hand: modules are concatenated in
dependency order, their package-relative imports replaced by the names already
defined above, and ``python hw4_submission.py --algo td3 --total-steps 5000
--learning-starts 1000`` trains without ``hw4lib`` being importable. Every verb its ``--help`` lists works
from the file alone (``report`` is left out: the PDF needs the notebooks), its
usage lines and hints name the file, and a contents block at its top gives the
line of each section and of each piece of the handout's algorithms.
"""

from __future__ import annotations

import ast
import re
import textwrap
from pathlib import Path

from .files import atomic_write_bytes

PACKAGE_DIR = Path(__file__).resolve().parent
# build tooling and package glue stay out; everything a student wrote for the homework goes in
EXCLUDED = {"__init__", "__main__", "bundle", "document", "report", "webpage"}
# the submission is code a grader reads: an embedded blob (base64 data, a pickled model) is refused
BLOB = re.compile(r"[A-Za-z0-9+/]{200,}={0,2}")
# the lines the single-file .py says otherwise, each found exactly once: its usage lines and hints name the
# file itself (whatever it was saved as), and it lists no `report` (hw4lib.cli reads STANDALONE)
STANDALONE_LINES = {"errors": {'PROG = "python -m hw4lib"': 'PROG = f"python {os.path.basename(__file__)}"',
                               "STANDALONE = False": "STANDALONE = True"}}
# the handout's pieces in the contents block: (class, function or Class.method of the bundle, what it is)
HANDOUT = (
    ("ReplayBuffer", "the replay buffer D of capacity N (Algorithms 1 and 2)"),
    ("DDPG", "Algorithm 1, DDPG: acting, the losses, the update; TD3 changes three of its methods"),
    ("DDPG.td_target", "Eq. 4: the target y_j (Eq. 5 for TD3, through target_action and target_q)"),
    ("DDPG.critic_loss", "the critics' loss: the mean squared error to y_j, summed over the critics"),
    ("DDPG.actor_loss", "Eq. 6: the actor's loss, -Q(s_j, μ(s_j; θ); φ1) averaged over the minibatch"),
    ("DDPG.update", "Algorithm 1's update: critic step, then (when due) actor step and soft target updates"),
    ("TD3", "Algorithm 2, TD3: DDPG with the three changes below"),
    ("TD3.target_action", "Algorithm 2's change 1, target policy smoothing: a'_j = Π(μ(s'_j; θ_tar) + ε_j)"),
    ("TD3.target_q", "Algorithm 2's change 2, double-Q: the smaller of the two target critics (Eq. 5)"),
    ("TD3.actor_update_due", "Algorithm 2's change 3, delayed actor update: when t mod n = 0"),
    ("_loop", "the loop of Algorithms 1 and 2: act, store, sample, update; one env step per iteration"),
)

HEADER = '''#!/usr/bin/env python3
"""Homework 4: all code in one file (generated from hw4lib by `make report`; do not edit).

Contents, by line of this file. The sections, hw4lib's modules in dependency order:
{sections}

The handout's pieces:
{pieces}

    python hw4_submission.py --algo td3 --total-steps 5000 --learning-starts 1000   # train (the default command)
    python hw4_submission.py train --algo ddpg --env Hopper-v5 --total-steps 300000 --seed 0
    python hw4_submission.py evaluate runs/<run> --episodes 10
    python hw4_submission.py --help                                                 # every command here
"""

from __future__ import annotations

import os
import sys

# one module by one name however the file is run: as a script, its classes and functions belong to
# `hw4_submission` (not __main__), so the sweep's worker processes, which load this file as their main
# script too, get them from pickle by name, one copy per process, not a copy of each per task
_SCRIPT = __name__ == "__main__"
if __name__ in ("__main__", "__mp_main__"):
    sys.modules["hw4_submission"] = sys.modules[__name__]
    __name__ = "hw4_submission"
'''

FOOTER = '''

# ==== entry point ======================================================================
if _SCRIPT:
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


def _section_marker(name: str) -> str:
    return f"# ==== hw4lib/{name}.py {'=' * max(0, 70 - len(name))}"


def _definitions(tree: ast.Module) -> dict[str, int]:
    """The line of each top-level class and function and of each method, as ``name`` or ``Class.method``."""
    lines = {}
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            lines[node.name] = node.lineno
        if isinstance(node, ast.ClassDef):
            lines |= {f"{node.name}.{item.name}": item.lineno for item in node.body
                      if isinstance(item, (ast.FunctionDef, ast.AsyncFunctionDef))}
    return lines


def _header(order: list[str], pieces: list[tuple[str, str]], body: str | None = None) -> str:
    """The file's docstring with its contents block, whose line numbers are those of the header and ``body``
    joined. Each entry is one line whatever its number, so the header with zeros (``body`` None) is as long
    as with the real numbers, which are read off that first assembly."""
    lines = [] if body is None else (_header(order, pieces) + body).splitlines()
    sections = {name: lines.index(_section_marker(name)) + 1 for name in order} if lines else {}
    defined = _definitions(ast.parse("\n".join(lines))) if lines else {}
    width = len(str(len(lines)))
    return HEADER.format(
        sections="\n".join(f"    {sections.get(name, 0):>{width}}  hw4lib/{name}.py" for name in order),
        pieces="\n".join(f"    {defined.get(name, 0):>{width}}  {name:<21} {what}" for name, what in pieces))


def _standalone(text: str, name: str) -> str:
    for old, new in STANDALONE_LINES.get(name, {}).items():
        if text.count(f"\n{old}\n") != 1:
            raise RuntimeError(f"hw4lib/{name}.py no longer has the line {old!r} once; the single-file .py "
                               "rewrites it (STANDALONE_LINES in hw4lib/bundle.py)")
        text = text.replace(f"\n{old}\n", f"\n{new}\n")
    return text


def bundle_source(package_dir: Path = PACKAGE_DIR) -> str:
    """The text of the single-file submission."""
    order = module_order(package_dir)
    seen: dict[str, str] = {}
    parts = []
    for name in order:
        text = _standalone((package_dir / f"{name}.py").read_text(), name)
        for top in _top_level_names(ast.parse(text)):
            if top in seen and not top.startswith("__"):
                raise RuntimeError(f"hw4lib.{name} and hw4lib.{seen[top]} both define {top!r} at module level; "
                                   "rename one so the single-file bundle stays correct")
            seen[top] = name
        if blob := BLOB.search(text):
            line = text.count("\n", 0, blob.start()) + 1
            raise RuntimeError(f"hw4lib/{name}.py line {line} holds a {len(blob.group())}-character base64-like run; "
                               "the single-file submission must be readable code, not embedded data")
        parts.append(f"\n\n{_section_marker(name)}\n")
        parts.append(_rewrite(text, name, set(order)))
    parts.append(FOOTER)
    body = "".join(parts)
    defined = _definitions(ast.parse(body))
    if package_dir == PACKAGE_DIR and (missing := [name for name, _ in HANDOUT if name not in defined]):
        raise RuntimeError(f"the contents block names {', '.join(missing)}, which hw4lib no longer defines; "
                           "update HANDOUT in hw4lib/bundle.py")
    source = _header(order, [(name, what) for name, what in HANDOUT if name in defined], body) + body
    compile(source, "hw4_submission.py", "exec")  # a bundle that does not parse is never written
    return source


def write_bundle(out: str | Path, package_dir: Path = PACKAGE_DIR) -> Path:
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(out, bundle_source(package_dir).encode())
    return out
