"""The single-file submission .py: generated from hw4lib, readable, runnable without hw4lib."""

import ast
import subprocess
import sys

from hw4lib.bundle import bundle_source, module_order, write_bundle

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
    assert "base64" not in source.split("# ==== hw4lib/")[0]  # no embedded blobs in the header
    assert max(len(line) for line in source.splitlines()) <= 120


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
