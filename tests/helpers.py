"""What several test files share, written once: the environment patched
for a block, a process group ended by its PID, the command lines of a loopback Dask cluster, the kill
driver's runs, two runs checked to be the same run, and a LaTeX document compiled with xelatex."""

from __future__ import annotations

import csv
import os
import shutil
import signal
import subprocess
import sys
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path


# ---- the environment ---------------------------------------------------------------
def _set_environ(values: Mapping[str, str | None]) -> None:
    for key, value in values.items():
        if value is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = value


@contextmanager
def environment(values: Mapping[str, str | None]) -> Iterator[None]:
    """``os.environ`` with ``values`` set (None: unset) inside the block, as it was again after it."""
    saved = {key: os.environ.get(key) for key in values}
    _set_environ(values)
    try:
        yield
    finally:
        _set_environ(saved)


# ---- processes ---------------------------------------------------------------------
def stop_group(proc: subprocess.Popen, timeout: float = 30) -> None:
    """SIGKILL the process group ``proc`` leads (started with ``start_new_session=True``), then reap ``proc``."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait(timeout=timeout)


def dask_scheduler_command(dask: Path, scheduler_file: Path, host: str = "127.0.0.1", port: int = 0) -> list[str]:
    """``dask scheduler`` on ``port`` of ``host`` (0: a free one), its address written to ``scheduler_file``.

    ``--host`` binds the scheduler alone: its HTTP server (health checks; it starts even with
    ``--no-dashboard``) listens on ``--dashboard-address``, by default ``:8787``, every interface."""
    return [str(dask), "scheduler", "--host", host, "--port", str(port), "--no-dashboard", "--dashboard-address",
            f"{host}:0", "--scheduler-file", str(scheduler_file)]


def dask_worker_command(dask: Path, address: str, name: str, host: str = "127.0.0.1") -> list[str]:
    """A single-threaded ``dask worker`` (and its nanny) named ``name``, every listener on ``host``.

    ``--host`` binds the nanny and the worker; the worker's HTTP server listens on
    ``--dashboard-address``, by default ``:0``, every interface, ``--no-dashboard`` or not."""
    return [str(dask), "worker", address, "--host", host, "--nthreads", "1", "--no-dashboard",
            "--dashboard-address", f"{host}:0", "--name", name]


# ---- runs ----------------------------------------------------------------------------
KILL_DRIVER = Path(__file__).with_name("kill_driver.py")


def drive(run_dir: Path, mode: str, *kill, env: Mapping[str, str] | None = None,
          timeout: float = 300) -> subprocess.CompletedProcess:
    """``tests/kill_driver.py RUN_DIR train|resume [KILL_POINT N]`` in a process of its own, ``env`` added."""
    return subprocess.run([sys.executable, str(KILL_DRIVER), str(run_dir), mode, *map(str, kill)],
                          capture_output=True, text=True, timeout=timeout, env={**os.environ, **(env or {})})


def trained_straight(tmp_path_factory, name: str, env: Mapping[str, str] | None = None) -> Path:
    """A run of the driver trained without a stop: the reference a stopped and resumed run must equal."""
    run_dir = tmp_path_factory.mktemp(name) / "run"
    out = drive(run_dir, "train", env=env)
    assert out.returncode == 0, out.stderr
    return run_dir


def deterministic_rows(path: Path) -> list[dict[str, str]]:
    """A run CSV without its wall-clock column."""
    with open(path, newline="") as f:
        return [{k: v for k, v in r.items() if k != "wall_time"} for r in csv.DictReader(f)]


def folder_bytes(folder: Path) -> dict[Path, bytes]:
    """Every file under ``folder`` (its subfolders' too: a run's events/) by its path inside it, with its bytes."""
    return {p.relative_to(folder): p.read_bytes() for p in sorted(Path(folder).rglob("*")) if p.is_file()}


def final_weights(run_dir: Path) -> dict:
    import torch

    return torch.load(run_dir / "final.pt", weights_only=True)


def assert_same_run(a: Path, b: Path) -> None:
    """The two run folders hold the same run: the same CSVs (but wall time) and the same final weights."""
    import torch

    for name in ("episodes.csv", "evaluations.csv"):
        assert deterministic_rows(a / name) == deterministic_rows(b / name), name
    wa, wb = final_weights(a), final_weights(b)
    for part in ("actor", "critic"):
        assert all(torch.equal(wa[part][k], wb[part][k]) for k in wa[part]), part


# ---- notebooks ------------------------------------------------------------------------
def execute_notebook(name: str, out_dir: Path, environ: Mapping[str, str | None], timeout: int = 1800) -> tuple:
    """notebooks/``name`` executed headless (``hw4lib.report.execute_notebook``, as the report runs it) into
    ``out_dir``/executed, with ``environ`` set for its kernel (None: unset): (notebook, seconds)."""
    import time

    from hw4lib.report import execute_notebook as execute

    start = time.perf_counter()
    with environment(environ):
        nb = execute(Path(__file__).resolve().parents[1] / "notebooks" / name, out_dir / "executed" / name, timeout)
    return nb, time.perf_counter() - start


# ---- what CI installs ------------------------------------------------------------------
def unavailable(reason: str, installed: str) -> None:
    """Skip a test this machine cannot run, except under CI (``CI`` set): CI installs ``installed`` itself
    (`make system-deps`, requirements.txt), so there a missing one is a broken install and must fail, not hide
    in a skip."""
    import pytest

    if os.environ.get("CI"):
        pytest.fail(f"{reason} (CI is set, and CI installs {installed}: a failure there)")
    pytest.skip(reason)


def require_tools(*tools: str, installed: str = "make system-deps") -> None:
    """The commands a test needs, through the one guard (``unavailable``): skipped here, failed under CI."""
    missing = [tool for tool in tools if shutil.which(tool) is None]
    if missing:
        unavailable(f"{', '.join(missing)} not installed", installed)


def require_module(name: str, installed: str = "requirements.txt") -> None:
    """A Python module a test needs, through the one guard (``unavailable``): skipped here, failed under CI."""
    import importlib

    try:
        importlib.import_module(name)
    except ImportError as err:
        unavailable(f"{name} cannot be imported ({err})", installed)


# ---- LaTeX ---------------------------------------------------------------------------
def skip_without_xelatex() -> None:
    """The test needs xelatex (``require_tools``: skipped here, failed under CI)."""
    require_tools("xelatex")


def assert_latex_compiles(folder: Path, *bodies: str, monofont: str | None = None) -> None:
    """``bodies`` in one article (fontspec, adjustbox, DejaVu Serif) compile with xelatex in ``folder``,
    every character found in the fonts; skips the test where xelatex is not installed."""
    skip_without_xelatex()
    fonts = [r"\setmainfont{DejaVu Serif}"] + ([rf"\setmonofont{{{monofont}}}"] if monofont else [])
    document = "\n".join([r"\documentclass{article}", r"\usepackage{fontspec}", r"\usepackage{adjustbox}", *fonts,
                          r"\begin{document}", *bodies, r"\end{document}"])
    (folder / "tables.tex").write_text(document)
    proc = subprocess.run(["xelatex", "-interaction=nonstopmode", "-halt-on-error", "tables.tex"], cwd=folder,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout[-2000:]
    assert "Missing character" not in (folder / "tables.log").read_text()
