"""Sweeps: a declared grid of arms × seeds, trained on Dask, on one machine or many.

A sweep file (TOML, kept in ``sweeps/``) names the env, the budget, the seeds and
the arms; each arm is an algorithm plus config overrides and trains into
``<folder>/seed<S>`` with the usual run folder contract::

    env = "Hopper-v5"
    total_steps = 300_000
    seeds = [5, 6, 7, 8, 9]
    root = "../results"                 # relative to this file; the arms' folders go under it

    [train]                             # optional: TrainConfig fields for every run
    checkpoint_every = 20_000

    [arms.td3]                          # no overrides: the shipped defaults, the reference
    algo = "td3"

    [arms.td3-target]
    algo = "td3"
    folder = "ablations/td3-target"     # default: <root>/<arm name>
    overrides = { behavior_actor = "target" }
    paired_with = "td3"                 # default: the arm whose overrides are a part of this one's

One engine for every backend: ``local`` is a ``distributed.LocalCluster`` of single-
threaded worker processes on 127.0.0.1, ``dask`` a client of a running scheduler. A
run is one task, ``training.run_to_budget``, which starts, continues or leaves its
folder as it finds it, so a task re-run after its worker died resumes from the last
checkpoint, and the same command run again after the driver died picks up every
unfinished run. Progress is read from the run folders, never from the workers.
"""

from __future__ import annotations

import logging
import os
import re
import socket
import sys
import time
import tomllib
import uuid
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from . import runs
from .config import AGENT_CONFIGS, DDPGConfig, TrainConfig, agent_config_for
from .errors import UsageError, UserFacingError

SWEEP_BACKENDS = ("local", "dask")
GRID_PREFIX = "sweep-"           # <arm folder>/sweep-<file stem>.toml: the grid, kept with its results
CONNECT_TIMEOUT_S = 10           # an address where no scheduler answers is reported after this long
POLL_S = 2.0                     # how often the driver reads the run folders
_TOP_KEYS = {"env", "total_steps", "seeds", "root", "train", "arms"}
_ARM_KEYS = {"algo", "folder", "overrides", "paired_with"}
_SET_AT_TOP = {"env_id": "env", "total_steps": "total_steps", "seed": "seeds"}


class SweepFileError(UsageError):
    """A sweep that cannot start: a bad sweep file, settings that clash with a run, no scheduler."""


class SweepError(UserFacingError):
    """Some runs of a sweep failed (each one named with its reason); the others ran to the end."""


@dataclass(frozen=True)
class Arm:
    name: str
    agent_config: DDPGConfig
    folder: Path
    overrides: dict[str, Any]
    paired_with: str | None = None   # the reference arm, when the overrides do not say it (see reference_arm)


@dataclass(frozen=True)
class Job:
    """One cell of the grid: what a worker needs to train it."""

    arm: str
    seed: int
    agent_config: DDPGConfig
    train_config: TrainConfig
    run_dir: Path

    @property
    def label(self) -> str:
        return f"{self.arm} seed {self.seed}"


@dataclass(frozen=True)
class Sweep:
    name: str
    train_config: TrainConfig   # every run's, but its seed
    seeds: tuple[int, ...]
    arms: tuple[Arm, ...]
    text: str = ""              # the file as written, copied into each arm's folder

    def jobs(self) -> list[Job]:
        """Seed-major, so the arms of one seed (the pairs a comparison needs) finish together."""
        return [Job(arm.name, seed, arm.agent_config, replace(self.train_config, seed=seed),
                    seed_dir(arm.folder, seed)) for seed in self.seeds for arm in self.arms]


def seed_dir(run_root: Path, seed: int) -> Path:
    return Path(run_root) / f"seed{seed}"


# ---- the grid -------------------------------------------------------------
def load_sweep(path: str | Path) -> Sweep:
    """Read and check a sweep file; any problem is one ``SweepFileError`` naming it, before anything is written."""
    path = Path(path)
    if not path.is_file():
        raise SweepFileError(f"sweep file {path} does not exist")
    return _parse(path.read_text(), path.stem, str(path), lambda root: (path.parent / root).resolve())


def kept_grids(root: str | Path) -> list[Sweep]:
    """The grids kept under ``root`` (``<arm folder>/sweep-<name>.toml``), each with its arms' folders found
    from where the copy lies, so a results folder can be moved or cloned and still be paired by seed."""
    found: dict[tuple[str, Path], Sweep] = {}
    for copy in sorted(Path(root).rglob(f"{GRID_PREFIX}*.toml")):
        text, here = copy.read_text(), copy.parent.resolve()
        for name, spec in tomllib.loads(text).get("arms", {}).items():
            parts = Path(spec.get("folder", name)).parts
            if here.parts[-len(parts):] == parts:  # the copy's own arm: the root is what lies above its folder
                base = Path(*here.parts[:-len(parts)])
                grid = _parse(text, copy.stem[len(GRID_PREFIX):], str(copy), lambda _root: base)
                found.setdefault((grid.name, base), grid)
    return list(found.values())


def _parse(text: str, sweep_name: str, where: str, resolve_root) -> Sweep:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SweepFileError(f"{where} is not valid TOML: {exc}") from None

    def bad(message: str) -> SweepFileError:
        return SweepFileError(f"{where}: {message}")

    _no_unknown(data, _TOP_KEYS, "", bad)
    for key in ("env", "total_steps", "seeds", "root", "arms"):
        if key not in data:
            raise bad(f"'{key}' is missing")
    seeds = data["seeds"]
    if not isinstance(seeds, list) or not seeds:
        raise bad(f"'seeds' must be a non-empty list of integers, got {seeds!r}")
    if any(not isinstance(s, int) or isinstance(s, bool) or s < 0 for s in seeds):
        raise bad(f"'seeds' must hold integers >= 0, got {seeds!r}")
    if len(set(seeds)) != len(seeds):
        raise bad(f"'seeds' has duplicates: {sorted(s for s in set(seeds) if seeds.count(s) > 1)}")
    if not isinstance(data["root"], str) or not data["root"].strip():
        raise bad(f"'root' must be a folder path, got {data['root']!r}")
    train = data.get("train", {})
    if not isinstance(train, dict):
        raise bad("[train] must be a table of TrainConfig fields")
    for key in train:
        if key in _SET_AT_TOP:
            raise bad(f"[train] sets '{key}'; give it as '{_SET_AT_TOP[key]}' at the top of the file")
    _no_unknown(train, {f.name for f in fields(TrainConfig)}, "[train] ", bad, "a TrainConfig field")
    try:
        train_config = TrainConfig(env_id=data["env"], total_steps=data["total_steps"], seed=seeds[0], **train)
    except (TypeError, ValueError) as exc:
        raise bad(str(exc)) from None

    arms_table = data["arms"]
    if not isinstance(arms_table, dict) or not arms_table:
        raise bad("[arms] must name at least one arm, e.g. [arms.td3] with algo = \"td3\"")
    root = resolve_root(data["root"])
    arms = []
    for name, spec in arms_table.items():
        arms.append(_arm(name, spec, root, bad))
    folders = [arm.folder for arm in arms]
    for folder in folders:
        if folders.count(folder) > 1:
            raise bad(f"two arms train into the same folder {folder}")
    for arm in arms:
        if arm.paired_with is not None and not any(a.name == arm.paired_with and a is not arm and
                                                   a.agent_config.algo == arm.agent_config.algo for a in arms):
            raise bad(f"arm '{arm.name}': paired_with = {arm.paired_with!r} names no other "
                      f"{arm.agent_config.algo} arm of this grid")
    return Sweep(sweep_name, train_config, tuple(seeds), tuple(arms), text)


def _arm(name: str, spec: Any, root: Path, bad) -> Arm:
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", name):
        raise bad(f"arm name {name!r} must be letters, digits, '_', '.' or '-'")
    if not isinstance(spec, dict):
        raise bad(f"arm '{name}' must be a table ([arms.{name}])")
    _no_unknown(spec, _ARM_KEYS, f"arm '{name}' ", bad)
    algo = spec.get("algo")
    if algo not in AGENT_CONFIGS:
        raise bad(f"arm '{name}': algo must be one of {', '.join(AGENT_CONFIGS)}, got {algo!r}")
    overrides = spec.get("overrides", {})
    if not isinstance(overrides, dict):
        raise bad(f"arm '{name}': overrides must be a table of {AGENT_CONFIGS[algo].__name__} fields")
    known = {f.name for f in fields(AGENT_CONFIGS[algo])}
    _no_unknown(overrides, known, f"arm '{name}' overrides ", bad, f"a {AGENT_CONFIGS[algo].__name__} field")
    try:
        config = agent_config_for(algo, **overrides)
    except (TypeError, ValueError) as exc:
        raise bad(f"arm '{name}': {exc}") from None
    folder = spec.get("folder", name)
    if not isinstance(folder, str) or not folder.strip():
        raise bad(f"arm '{name}': folder must be a path, got {folder!r}")
    paired_with = spec.get("paired_with")
    if paired_with is not None and not isinstance(paired_with, str):
        raise bad(f"arm '{name}': paired_with must be an arm name, got {paired_with!r}")
    return Arm(name, config, (root / folder).resolve(), overrides, paired_with)


def reference_arm(sweep: Sweep, arm: Arm) -> Arm | None:
    """The arm ``arm`` is paired with by seed: the one its ``paired_with`` names, else of the grid's arms of
    its algorithm whose overrides are a part of its own (the shipped defaults: none), the nearest one;
    None for a reference itself."""
    if arm.paired_with is not None:
        return next(a for a in sweep.arms if a.name == arm.paired_with)

    def items(a: Arm) -> set:
        return {(k, repr(v)) for k, v in a.overrides.items()}

    below = [a for a in sweep.arms if a.agent_config.algo == arm.agent_config.algo and items(a) < items(arm)]
    return max(below, key=lambda a: len(a.overrides), default=None)


def _no_unknown(table: dict, known: set[str], where: str, bad, what: str = "a known field") -> None:
    unknown = sorted(set(table) - known)
    if unknown:
        raise bad(f"{where}'{unknown[0]}' is not {what} (known: {', '.join(sorted(known))})")


def one_arm(agent_config: DDPGConfig, train_config: TrainConfig, seeds: Sequence[int], root: str | Path) -> Sweep:
    """``train --seeds``: one arm, its runs in ``root/seed<S>`` as always."""
    if not seeds or len(set(seeds)) != len(seeds):
        raise SweepFileError(f"seeds must be distinct and at least one, got {list(seeds)}")
    arm = Arm(agent_config.algo, agent_config, Path(root).resolve(), {})
    return Sweep("train", train_config, tuple(seeds), (arm,))


# ---- the state of a run, read from its folder --------------------------------
@dataclass(frozen=True)
class RunProgress:
    state: str                       # not started, running, stopped, complete
    step: int
    steps_per_second: float | None   # over the last episodes
    last_eval: float | None          # mean return of the last deterministic evaluation
    hosts: tuple[str, ...]           # every host it trained on, in order


def run_progress(job: Job, probe_lock: bool = True) -> RunProgress:
    run_dir = job.run_dir
    if not (run_dir / runs.CONFIG).exists():
        return RunProgress("not started", 0, None, None, ())
    metadata = runs.read_json(run_dir / runs.METADATA) if (run_dir / runs.METADATA).exists() else {}
    episodes = runs.read_csv(run_dir / runs.EPISODES) if (run_dir / runs.EPISODES).exists() else {}
    evaluations = runs.read_csv(run_dir / runs.EVALUATIONS) if (run_dir / runs.EVALUATIONS).exists() else {}
    steps, walls = episodes.get("step", np.array([])), episodes.get("wall_time", np.array([]))
    step = int(max(metadata.get("step", 0), steps[-1] if len(steps) else 0))
    rate = metadata.get("steps_per_second")
    if len(steps) > 1:  # recent speed, not the whole run's average
        k = max(len(steps) - 20, 0)
        if walls[-1] > walls[k]:
            rate = float((steps[-1] - steps[k]) / (walls[-1] - walls[k]))
    means = evaluations.get("mean_return", np.array([]))
    if runs.is_complete(run_dir, job.train_config.total_steps):
        state = "complete"
    else:
        state = "running" if probe_lock and runs.is_locked(run_dir) else "stopped"
    hosts = tuple(dict.fromkeys(e["host"] for e in metadata.get("ran_on", []))) \
        or ((metadata["machine"]["host"],) if "host" in metadata.get("machine", {}) else ())
    return RunProgress(state, step, rate, float(means[-1]) if len(means) else None, hosts)


def status_table(sweep: Sweep) -> str:
    """The grid's state from the run folders alone (no scheduler needed): one line per run."""
    header = f"{'arm':<20} {'seed':>4}  {'state':<11} {'step':>9} {'steps/s':>8} {'last eval':>9}  ran on"
    lines = [header]
    for job in sweep.jobs():
        p = run_progress(job)
        rate = "-" if p.steps_per_second is None else f"{p.steps_per_second:.0f}"
        ev = "-" if p.last_eval is None else f"{p.last_eval:.1f}"
        lines.append(f"{job.arm:<20} {job.seed:>4}  {p.state:<11} {p.step:>9,} {rate:>8} {ev:>9}  "
                     f"{', '.join(p.hosts) or '-'}")
    return "\n".join(lines)


# ---- running --------------------------------------------------------------
def run_job(job: Job) -> dict[str, Any]:
    """The task a worker runs: bring one run folder to its budget (see ``training.run_to_budget``)."""
    from .training import run_to_budget

    try:
        from distributed import get_worker
        worker = str(get_worker().name)
    except (ImportError, ValueError):  # called outside a Dask worker
        worker = None
    _heap_not_mmap()
    if not job.run_dir.parent.is_dir():  # the driver made it: this machine does not see the driver's storage
        raise SweepError(f"{socket.gethostname()} cannot see {job.run_dir.parent}: the results root must be "
                         f"storage every worker sees (NFS or a shared mount)")
    run = run_to_budget(job.agent_config, job.train_config, job.run_dir, progress=False, worker=worker)
    return {"step": run.metadata.get("step"), "status": run.metadata.get("status")}


def _heap_not_mmap() -> None:
    """Undo what Dask's nanny sets for its workers, MALLOC_TRIM_THRESHOLD_=65536: setting it turns off
    glibc's adaptive mmap threshold, so every tensor above 128 KiB (a 256 x 400 activation) is mmap'd
    and unmapped again, and page faults took half of the CPU time (training 1.3x slower, measured)."""
    if "MALLOC_TRIM_THRESHOLD_" not in os.environ or not sys.platform.startswith("linux"):
        return
    import ctypes

    libc = ctypes.CDLL(None)
    m_trim_threshold, m_mmap_threshold = -1, -3  # glibc's mallopt parameters
    libc.mallopt(m_mmap_threshold, 64 << 20)
    libc.mallopt(m_trim_threshold, 256 << 20)


@contextmanager
def connect(backend: str, scheduler: str | None, workers: int | None) -> Iterator[Any]:
    """A ``distributed.Client``: of a fresh LocalCluster (``local``) or of the scheduler at ``scheduler``."""
    import dask
    from distributed import Client, LocalCluster

    if backend not in SWEEP_BACKENDS:
        raise SweepFileError(f"backend must be one of {', '.join(SWEEP_BACKENDS)}, got {backend!r}")
    if backend == "dask":
        if scheduler is None:
            raise SweepFileError("--backend dask needs --scheduler ADDRESS (e.g. tcp://10.0.0.5:8786)")
        if workers is not None:
            raise SweepFileError("--workers is for the local backend; a scheduler uses the workers it has")
        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError) as exc:
            raise SweepFileError(f"no Dask scheduler answered at {scheduler} within {CONNECT_TIMEOUT_S} s "
                                 f"({type(exc).__name__})") from None
        with client:
            yield client
        return
    if scheduler is not None:
        raise SweepFileError("--scheduler goes with --backend dask")
    workers = 2 if workers is None else workers
    if workers < 1:
        raise SweepFileError(f"workers must be a positive integer, got {workers}")
    # the statistical profiler samples every thread each 10 ms: no use here, and it competes for the GIL
    with dask.config.set({"distributed.worker.profile.enabled": False,
                          "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}), \
            LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                         # the scheduler's HTTP server (health checks) starts anyway: a free loopback port,
                         # not 8787, and no dashboard on it
                         dashboard_address="127.0.0.1:0", scheduler_kwargs={"dashboard": False},
                         # a failed run is reported once, by the driver, in one line: not by each worker's log too
                         silence_logs=logging.CRITICAL) as cluster, Client(cluster) as client:
        yield client


def run_sweep(sweep: Sweep, *, backend: str = "local", scheduler: str | None = None, workers: int | None = None,
              progress: bool = True, only: Sequence[str] = ()) -> list[Path]:
    """Train every run of ``sweep`` not yet finished; returns the run folders.

    Finished runs are left untouched, stopped ones continue from their last checkpoint, and a
    folder still held by another process (an orphaned run of an earlier sweep) is waited for.
    ``only`` picks cells as ``ARM`` or ``ARM:SEED``. Raises ``SweepError`` naming every run that
    failed, after the others have finished.
    """
    from .training import check_same_settings

    jobs = _select(sweep.jobs(), only)
    todo = []
    for job in jobs:  # everything a run folder could refuse is asked here, before anything is written
        if (job.run_dir / runs.CONFIG).exists():
            check_same_settings(job.run_dir, job.agent_config, job.train_config)
            if runs.is_complete(job.run_dir, job.train_config.total_steps):
                continue
        elif runs.holds_something_else(job.run_dir):
            raise SweepFileError(f"{job.run_dir} is not empty and holds no hw4lib run")
        todo.append(job)
    if not todo:
        print(f"all {len(jobs)} runs of {sweep.name} are complete", file=sys.stderr)
        return [job.run_dir for job in jobs]
    for job in todo:
        if runs.is_locked(job.run_dir):
            print(f"{job.label}: {job.run_dir} is being trained by another process (an orphaned run of an "
                  f"earlier sweep?); waiting for it", file=sys.stderr)
    with connect(backend, scheduler, workers) as client:
        if not client.scheduler_info()["workers"]:
            print(f"the scheduler at {client.scheduler.address} has no workers yet; the runs start as they "
                  f"connect", file=sys.stderr)
        _keep_grid(sweep)
        futures = {client.submit(run_job, job, key=f"{job.arm}-seed{job.seed}-{uuid.uuid4().hex[:8]}",
                                 pure=False): job for job in todo}
        failures = _watch(futures, jobs, progress)
    if failures:
        raise SweepError("; ".join(failures))
    return [job.run_dir for job in jobs]


def _select(jobs: list[Job], only: Sequence[str]) -> list[Job]:
    if not only:
        return jobs
    picked = []
    for cell in only:
        arm, _, seed = cell.partition(":")
        match = [j for j in jobs if j.arm == arm and (not seed or str(j.seed) == seed)]
        if not match:
            raise SweepFileError(f"--only {cell}: no such run in the grid (arms: "
                                 f"{', '.join(dict.fromkeys(j.arm for j in jobs))}; seeds as ARM:SEED)")
        picked += [j for j in match if j not in picked]
    return [j for j in jobs if j in picked]


def _keep_grid(sweep: Sweep) -> None:
    """The sweep file goes into each arm's folder, so the results say which grid they belong to."""
    for arm in sweep.arms:
        arm.folder.mkdir(parents=True, exist_ok=True)
        if sweep.text:
            runs.atomic_write_bytes(arm.folder / f"{GRID_PREFIX}{sweep.name}.toml", sweep.text.encode())


def _watch(futures: dict[Any, Job], jobs: list[Job], progress: bool) -> list[str]:
    """Wait for every future, showing one line per run read from its folder; the failures, one line each."""
    from tqdm.auto import tqdm

    width = max(len(j.label) for j in jobs)
    bars = {job: tqdm(total=job.train_config.total_steps, position=i, desc=job.label.ljust(width), unit="step",
                      disable=not progress, dynamic_ncols=True, leave=True) for i, job in enumerate(jobs)}
    failures, pending = [], dict(futures)
    stale = set(jobs) if progress else set()  # folders to read: all once, then those of the runs still going
    try:
        while True:
            for job in stale:
                bar, p = bars[job], run_progress(job, probe_lock=False)
                bar.update(p.step - bar.n)
                rate = "" if p.steps_per_second is None else f"{p.steps_per_second:.0f} steps/s"
                ev = "" if p.last_eval is None else f"eval {p.last_eval:.0f}"
                bar.set_postfix_str(", ".join(x for x in (rate, ev) if x), refresh=False)
                bar.refresh()
            if not pending:
                return failures
            stale = set(pending.values()) if progress else set()
            for future, job in list(pending.items()):
                if future.done():  # its folder is read once more, for the final line
                    del pending[future]
                    if future.status == "finished":
                        if not progress:
                            print(f"{job.label}: complete ({job.run_dir})", file=sys.stderr)
                    elif future.status == "cancelled":
                        failures.append(f"{job.label}: cancelled by the scheduler")
                    else:
                        exc = future.exception()
                        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
                        failures.append(f"{job.label}: {type(exc).__name__}: {reason}")
            if pending:
                time.sleep(POLL_S)
    finally:
        for bar in bars.values():
            bar.close()
