"""The single-file submission .py: generated from hw4lib, readable, runnable without hw4lib."""

import ast
import base64
import re
import subprocess
import sys

import pytest

from hw4lib.bundle import bundle_source, module_order, write_bundle

BASE64_RUN = re.compile(r"[A-Za-z0-9+/=]{200,}")  # what an embedded blob looks like, wherever it sits

HIDE_HW4LIB = ("import runpy, sys; sys.modules['hw4lib'] = None; "  # `import hw4lib` now fails
               "sys.argv = sys.argv[1:]; runpy.run_path(sys.argv[0], run_name='__main__')")


def test_modules_come_after_what_they_import():
    order = module_order()
    assert order.index("config") < order.index("agents") < order.index("training")
    assert order.index("buffer") < order.index("agents") and order.index("runs") < order.index("training")
    assert "report" not in order and "bundle" not in order


def test_bundle_has_no_package_imports_and_parses():
    source = bundle_source()
    tree = ast.parse(source)
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            assert node.level == 0 and not (node.module or "").startswith("hw4lib"), ast.unparse(node)
        if isinstance(node, ast.Import):
            assert all(not a.name.startswith("hw4lib") for a in node.names)
    assert source.count("from __future__ import annotations") == 1
    assert BASE64_RUN.search(source) is None  # no embedded blob anywhere: the modules' bodies, not the header
    assert max(len(line) for line in source.splitlines()) <= 120


def test_a_module_embedding_a_blob_is_refused(tmp_path):
    package = tmp_path / "pkg"
    package.mkdir()
    (package / "config.py").write_text('GAMMA = 0.99\n')
    blob = base64.b64encode(bytes(range(256)) * 2).decode()  # 684 characters, as a pickled model would be
    (package / "weights.py").write_text(f'"""Weights."""\n\nfrom .config import GAMMA\n\nWEIGHTS = "{blob}"\n')
    with pytest.raises(RuntimeError, match="hw4lib/weights.py line 5 holds a 684-character base64-like run"):
        bundle_source(package)
    (package / "weights.py").write_text(f'WEIGHTS = "{blob[:199]}"\n')  # shorter runs (hashes, ids) are fine
    assert "WEIGHTS" in bundle_source(package)


def test_bundle_trains_and_evaluates_with_hw4lib_hidden(tmp_path):
    script = write_bundle(tmp_path / "hw4_submission.py")
    probe = subprocess.run([sys.executable, "-c", "import sys; sys.modules['hw4lib'] = None; import hw4lib"],
                           capture_output=True, text=True)
    assert probe.returncode != 0  # the hiding works
    out = subprocess.run([sys.executable, "-c", HIDE_HW4LIB, str(script), "--algo", "td3", "--total-steps", "2000",
                          "--no-progress"], capture_output=True, text=True, cwd=tmp_path, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    run_dir = tmp_path / "runs" / "td3-Hopper-v5-seed0"
    assert (run_dir / "final.pt").exists() and "final evaluation" in out.stdout
    out = subprocess.run([sys.executable, "-c", HIDE_HW4LIB, str(script), "evaluate", str(run_dir), "--episodes", "2"],
                         capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "deterministic return over 2 episode(s)" in out.stdout
