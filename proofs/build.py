"""Build the standalone PDF of the Problem 1 proofs (handout Section 1).

    python proofs/build.py [--out build/proofs.pdf]

``proofs/problem1.md`` is the single source: the notebook
``notebooks/01_monotonic_improvement.ipynb`` renders the same file. The PDF goes
through pandoc and xelatex with DejaVu fonts (the default Latin Modern font has no
glyphs for Greek letters written outside math).
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from pathlib import Path

PROOFS_DIR = Path(__file__).resolve().parent
SOURCE = PROOFS_DIR / "problem1.md"
DEFAULT_OUT = PROOFS_DIR.parent / "build" / "proofs.pdf"

# Debian package that provides each tool, for the error message.
REQUIRED_TOOLS = {"pandoc": "pandoc", "xelatex": "texlive-xetex"}


def missing_tools() -> list[str]:
    """One line per missing tool, naming the Debian package to install."""
    return [
        f"{tool} not found: install it with `apt-get install -y --no-install-recommends {package}`"
        for tool, package in REQUIRED_TOOLS.items()
        if shutil.which(tool) is None
    ]


def build(out: Path = DEFAULT_OUT, source: Path = SOURCE) -> Path:
    """Render ``source`` to ``out`` with pandoc + xelatex; raise RuntimeError on failure."""
    problems = missing_tools()
    if problems:
        raise RuntimeError("; ".join(problems))
    out = out.resolve()
    out.parent.mkdir(parents=True, exist_ok=True)
    cmd = [
        "pandoc",
        str(source),
        "--from=markdown",
        "--pdf-engine=xelatex",
        "--metadata=title:HW4, Problem 1: Monotonic Policy Improvement (proofs)",
        # pandoc's template loads lmodern.sty unless a fontfamily is given; the Debian
        # packages in TOOLCHAIN.md do not ship it, and fontspec sets the DejaVu fonts anyway.
        "-V", "fontfamily=fontspec",
        "-V", "mainfont=DejaVu Serif",
        "-V", "sansfont=DejaVu Sans",
        "-V", "monofont=DejaVu Sans Mono",
        "-V", "geometry:margin=2.2cm",
        "-V", "fontsize=10pt",
        "-o", str(out),
    ]
    result = subprocess.run(cmd, capture_output=True, text=True, cwd=source.parent)
    if result.returncode != 0:
        raise RuntimeError(f"pandoc failed (exit {result.returncode}):\n{result.stderr.strip()}")
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output PDF (default: build/proofs.pdf)")
    args = parser.parse_args(argv)
    try:
        out = build(args.out)
    except RuntimeError as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
