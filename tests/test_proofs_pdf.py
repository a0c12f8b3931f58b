"""Build the standalone Problem 1 proofs PDF (proofs/build.py) and read it back."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BUILD = ROOT / "proofs" / "build.py"


@pytest.mark.needs("pandoc", "xelatex")  # Debian's pandoc and texlive-xetex: make system-deps
def test_proofs_pdf_builds_with_headings_and_no_raw_math(tmp_path: Path) -> None:
    out = tmp_path / "proofs.pdf"
    result = subprocess.run([sys.executable, str(BUILD), "--out", str(out)], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert out.stat().st_size > 10_000
    assert shutil.which("pdftotext"), "pdftotext is missing: apt-get install poppler-utils"
    text = subprocess.run(["pdftotext", str(out), "-"], capture_output=True, text=True, check=True).stdout
    for part in ("1(a)", "1(b)", "1(c)"):
        assert f"Problem {part}" in text
    assert "$" not in text, "raw $ left in the PDF: some math was not typeset"
    for leaked in ("\\operatorname", "\\begin", "\\frac", "\\pi"):
        assert leaked not in text, f"raw LaTeX {leaked!r} in the PDF"


def test_build_names_the_missing_debian_package(tmp_path: Path) -> None:
    env = {**os.environ, "PATH": str(tmp_path)}  # an empty folder: no pandoc, no xelatex
    result = subprocess.run(
        [sys.executable, str(BUILD), "--out", str(tmp_path / "x.pdf")], capture_output=True, text=True, env=env
    )
    assert result.returncode == 1
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "pandoc" in lines[0] and "texlive-xetex" in lines[0]
    assert not (tmp_path / "x.pdf").exists()
