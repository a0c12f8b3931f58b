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
import signal
import socket
import sys
import threading
import time
import uuid
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from . import runs
from .config import DDPGConfig, TrainConfig
from .errors import UserFacingError
from .files import atomic_write_bytes
from .training import TrainingStopped, check_same_settings, run_to_budget, tensorboard_events
from .grids import (GRID_PREFIX, Arm, Job, Pairing, Sweep, SweepFileError, kept_grids,  # noqa: F401
                    load_sweep, one_arm, pairings, reference_arm, seed_dir, with_settings)

SWEEP_BACKENDS = ("local", "dask")
CONNECT_TIMEOUT_S = 10           # an address where no scheduler answers is reported after this long
POLL_S = 2.0                     # how often the driver reads the run folders


class SweepError(UserFacingError):
    """Some runs of a sweep failed (each one named with its reason); the others ran to the end."""


def train_seeds(agent_config: DDPGConfig, train_config: TrainConfig, seeds: Sequence[int], root: str | Path, *,
                workers: int = 2, overwrite: bool = False, resume: bool = False, progress: bool = True,
                tensorboard: str = "auto") -> list[Path]:
    """``train --seeds``: one arm, seed ``S`` in ``root/seed<S>``, ``workers`` at a time on the local backend.
    Without ``resume`` a folder holding a run is refused (with ``overwrite``: emptied) before anything starts."""

    tensorboard_events(tensorboard)  # "on" without the package: refused before anything is emptied
    grid = one_arm(agent_config, train_config, seeds, root)
    if not resume:
        for job in grid.jobs():
            folder = runs.RunFolder(job.run_dir)
            if job.run_dir.is_dir() and any(job.run_dir.iterdir()):
                if not overwrite:
                    folder.clear(overwrite=False)  # raises the usual one-line error
                with folder.lock():
                    folder.clear(overwrite=True)
    return run_sweep(grid, workers=workers, progress=progress, tensorboard=tensorboard)


# ---- the state of a run, read from its folder --------------------------------
def run_state(job: Job, probe_lock: bool = True) -> runs.RunState:
    return runs.RunFolder(job.run_dir).state(job.train_config.total_steps, probe_lock)


def status_table(sweep: Sweep) -> str:
    """The grid's state from the run folders alone (no scheduler needed): one line per run, with the arm each
    arm is paired with by seed (``grids.reference_arm``, the rule ``summary`` and the notebooks pair by)."""
    header = (f"{'arm':<20} {'paired with':<12} {'seed':>4}  {'state':<11} {'step':>9} {'steps/s':>8} "
              f"{'last eval':>9}  ran on")
    lines = [header]
    arms = {arm.name: arm for arm in sweep.arms}
    for job in sweep.jobs():
        p = run_state(job)
        reference = reference_arm(sweep, arms[job.arm])
        rate = "-" if p.steps_per_second is None else f"{p.steps_per_second:.0f}"
        ev = "-" if p.last_eval is None else f"{p.last_eval:.1f}"
        lines.append(f"{job.arm:<20} {reference.name if reference else '-':<12} {job.seed:>4}  {p.status:<11} "
                     f"{p.step:>9,} {rate:>8} {ev:>9}  {', '.join(p.hosts) or '-'}")
    return "\n".join(lines)


# ---- running --------------------------------------------------------------
_STOPS: dict[str, threading.Event] = {}  # on a worker: the stop switch of each task, by its key (``stop_runs``)
_STOPS_LOCK = threading.Lock()


def _stop_switch(key: str) -> threading.Event:
    with _STOPS_LOCK:
        return _STOPS.setdefault(key, threading.Event())


def stop_runs(keys: Sequence[str]) -> None:
    """Run on every worker by a driver that was stopped (``client.run``): the tasks of ``keys`` training there
    stop at the end of their episode with a checkpoint, as on Ctrl-C; those not started yet return at once."""
    for key in keys:
        _stop_switch(key).set()


def run_job(job: Job, tensorboard: str = "auto") -> dict[str, Any]:
    """The task a worker runs: bring one run folder to its budget (see ``training.run_to_budget``), writing its
    TensorBoard events as ``tensorboard`` says ("auto": where this worker has the package)."""

    try:
        from distributed import get_worker
        worker, key = str(get_worker().name), str(get_worker().get_current_task())
    except (ImportError, ValueError):  # called outside a Dask worker
        worker = key = None
    stop = threading.Event() if key is None else _stop_switch(key)
    try:
        if stop.is_set():  # the driver was stopped before this task started
            return {"step": None, "status": "not run: the sweep was stopped"}
        _heap_not_mmap()
        if not job.run_dir.parent.is_dir():  # the driver made it: this machine does not see the driver's storage
            raise SweepError(f"{socket.gethostname()} cannot see {job.run_dir.parent}: the results root must be "
                             f"storage every worker sees (NFS or a shared mount)")
        try:
            run = run_to_budget(job.agent_config, job.train_config, job.run_dir, progress=False, worker=worker,
                                stop=stop, tensorboard=tensorboard)
        except TrainingStopped:  # asked by the driver (``stop_runs``): a result, not a failure
            return {"step": runs.RunFolder(job.run_dir).metadata().get("step"), "status": "stopped"}
        return {"step": run.metadata.get("step"), "status": run.metadata.get("status")}
    finally:
        if key is not None:
            with _STOPS_LOCK:
                _STOPS.pop(key, None)


def _heap_not_mmap() -> None:
    """Undo what Dask's nanny sets for its workers, MALLOC_TRIM_THRESHOLD_=65536: setting it turns off
    glibc's adaptive mmap threshold, so every tensor above 128 KiB (a 256 x 400 activation) is mmap'd
    and unmapped again, and page faults take half of the CPU time (training 1.3x slower: docs/cluster.md)."""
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
        # a lost scheduler is reported once, by the driver, in one line (``_watch``): not by the client's log too,
        # which prints the traceback of its reconnection when the driver closes it
        client_log = logging.getLogger("distributed.client")
        level, client_log.level = client_log.level, logging.CRITICAL
        try:
            with client:
                yield client
        finally:
            client_log.setLevel(level)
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
        client.run(_leave_signals_to_the_driver)
        yield client


def _leave_signals_to_the_driver() -> None:
    """On each local worker, in its main thread (``client.run``): Ctrl-C and SIGTERM sent to the whole process
    group (a terminal, a batch scheduler, a shutdown) are the driver's, which stops the runs at their episode
    ends (``_stop_at_episode_ends``); the default handlers would end a worker mid-episode, leaving its run
    "running" in metadata.json. The cluster still ends its workers: by message, then SIGKILL."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)


def run_sweep(sweep: Sweep, *, backend: str = "local", scheduler: str | None = None, workers: int | None = None,
              progress: bool = True, only: Sequence[str] = (), tensorboard: str = "auto") -> list[Path]:
    """Train every run of ``sweep`` not yet finished; returns the run folders.

    Finished runs are left untouched, stopped ones continue from their last checkpoint, and a
    folder still held by another process (an orphaned run of an earlier sweep) is waited for.
    ``only`` picks cells as ``ARM`` or ``ARM:SEED``. Raises ``SweepError`` naming every run that
    failed, after the others have finished. ``tensorboard``: each run's TensorBoard events ("auto", "on", "off";
    see ``curves.tensorboard_events``), "on" refused here where the package is missing.
    """

    tensorboard_events(tensorboard)
    jobs = _select(sweep.jobs(), only)
    todo = []
    for job in jobs:  # everything a run folder could refuse is asked here, before anything is written
        folder = runs.RunFolder(job.run_dir)
        if folder.started():
            check_same_settings(job.run_dir, job.agent_config, job.train_config)
            if folder.is_complete(job.train_config.total_steps):
                continue
        elif folder.holds_something_else():
            raise SweepFileError(f"{job.run_dir} is not empty and holds no hw4lib run")
        todo.append(job)
    if not todo:
        print(f"all {len(jobs)} runs of {sweep.name} are complete", file=sys.stderr)
        return [job.run_dir for job in jobs]
    for job in todo:
        if runs.RunFolder(job.run_dir).is_locked():
            print(f"{job.label}: {job.run_dir} is being trained by another process (an orphaned run of an "
                  f"earlier sweep?); waiting for it", file=sys.stderr)
    with connect(backend, scheduler, workers) as client:
        if not client.scheduler_info()["workers"]:
            print(f"the scheduler at {client.scheduler.address} has no workers yet; the runs start as they "
                  f"connect", file=sys.stderr)
        _keep_grid(sweep)
        futures = {client.submit(run_job, job, tensorboard, key=f"{job.arm}-seed{job.seed}-{uuid.uuid4().hex[:8]}",
                                 pure=False): job for job in todo}
        try:
            failures = _watch(futures, jobs, progress)
        except KeyboardInterrupt:  # Ctrl-C, or SIGTERM through the CLI: every run stops as a single run does
            _stop_at_episode_ends(client, futures)
            raise
    if failures:
        raise SweepError("; ".join(failures))
    return [job.run_dir for job in jobs]


def _stop_at_episode_ends(client: Any, futures: dict[Any, Job]) -> None:
    """The driver was stopped: each run still training finishes its episode and writes a checkpoint, so its
    metadata.json says "stopped" at the step its folder shows (what ``--status`` reads), and runs not started
    yet never start. The driver waits for them; a second Ctrl-C or SIGTERM stops at once (the workers end with
    the cluster, and each run resumes from its last checkpoint)."""
    going = {future: job for future, job in futures.items() if not future.done()}
    if not going:
        return
    print(f"stopping: {len(going)} run(s) finish their episode and write a checkpoint (Ctrl-C or SIGTERM again "
          f"stops at once)", file=sys.stderr)
    keys = [future.key for future in going]
    while True:
        try:  # asked again each round: a worker started since (a restarted one, a late one) has not heard it
            client.run(stop_runs, keys)
        except Exception:  # noqa: BLE001 - a worker going away while asked; the next round asks the others
            pass
        if all(future.done() for future in going):
            break
        time.sleep(0.5)
    for job in futures.values():
        p = run_state(job)
        print(f"{job.label}: {p.status} at step {p.step:,} ({job.run_dir})", file=sys.stderr)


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
            atomic_write_bytes(arm.folder / f"{GRID_PREFIX}{sweep.name}.toml", sweep.text.encode())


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
                bar, p = bars[job], run_state(job, probe_lock=False)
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
                    elif future.status == "cancelled" and future.client.status != "running":
                        # the scheduler went away (killed, or its machine lost): the client cancelled every future,
                        # finished runs' too, so no run is named; the workers end their runs or are ended with it
                        raise SweepError(f"lost the scheduler at {future.client.scheduler.address}: run the same "
                                         f"command again once a scheduler and its workers are up; finished runs "
                                         f"are left as they are, the others continue from their last checkpoints")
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
