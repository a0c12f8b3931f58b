"""What every benchmark records beside its numbers, written once: the machine (CPU model, family, the flags
that decide a route), the commit and the date, and the one writer of a result file under benchmarks/results/.

Imported by the scripts beside it (their own folder is on ``sys.path``); it puts the repository root there
too, so ``hw4lib`` imports from the work tree.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from hw4lib import machine  # noqa: E402  (after the root is on sys.path)

FLAGS = ("avx2", "avx512f", "avx512_bf16", "amx_bf16")  # what the products' speed and routes depend on


def cpu() -> dict[str, Any]:
    """The CPU model, its family, core count and the flags in FLAGS (hw4lib's one reader of /proc/cpuinfo)."""
    flags = machine.cpu_flags() or set()
    return {"model": machine.cpu_model(), "family": machine.cpu_info().get("cpu family"), "cores": os.cpu_count(),
            **{flag: flag in flags for flag in FLAGS}}


def git_commit() -> str | None:
    """The work tree's short commit, or None outside a git checkout."""
    commit = machine.git_commit()
    return None if commit == "unknown" else commit[:7]


def header(script: str) -> dict[str, Any]:
    """The fields every result file opens with: which benchmark, when, on which code and CPU."""
    return {"benchmark": f"benchmarks/{Path(script).name}", "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
            "git_commit": git_commit(), "cpu": cpu(), "python": platform.python_version(),
            "load_average": list(os.getloadavg())}


def write(path: Path, script: str, record: dict[str, Any]) -> Path:
    """``header(script)`` and ``record`` as indented JSON at ``path`` (its folder made); prints where."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({**header(script), **record}, indent=2, default=str) + "\n")
    shown = path.resolve().relative_to(ROOT) if path.resolve().is_relative_to(ROOT) else path
    print(f"\nwrote {shown}", flush=True)
    return path
