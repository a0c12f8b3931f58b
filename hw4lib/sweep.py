"""Several seeds at once: one process per seed, ``workers`` at a time, one progress display.

Each seed trains into ``<run_root>/seed<S>`` exactly as ``train`` would alone
(same files, same numbers); processes use one torch thread each by default, so
two workers fill two cores.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import queue
import signal
import threading
from dataclasses import replace
from pathlib import Path

from tqdm.auto import tqdm

from .config import DDPGConfig, TrainConfig, differences
from .errors import UserFacingError


class SweepError(UserFacingError):
    """Some seeds of a sweep failed (each one named with its reason); the others ran to the end."""


def seed_dir(run_root: Path, seed: int) -> Path:
    return Path(run_root) / f"seed{seed}"


def _worker(agent_config: DDPGConfig, train_config: TrainConfig, run_dir: Path, overwrite: bool, resume: bool,
            updates: mp.Queue) -> None:
    from .training import resume as resume_run
    from .training import train

    seed = train_config.seed
    parent = mp.parent_process()

    def report(step: int, status: str) -> None:
        if parent is not None and not parent.is_alive():
            # orphaned (the sweep was killed hard): stop rather than train on unseen; nobody reads the queue
            # any more, and the run resumes from its last checkpoint as after any kill
            os._exit(1)
        updates.put((seed, step, status))

    try:
        if resume and (run_dir / "checkpoint.pt").exists():
            _check_same_settings(run_dir, agent_config, train_config)
            resume_run(run_dir, total_steps=train_config.total_steps, flush_denormals=train_config.flush_denormals,
                       progress=report)
        else:
            # in resume mode a folder without a checkpoint has nothing worth keeping
            train(agent_config, train_config, run_dir, overwrite=overwrite or resume, progress=report)
        updates.put((seed, train_config.total_steps, "done"))
    except BaseException as exc:  # noqa: BLE001 - reported to the parent, which raises
        updates.put((seed, -1, f"failed: {type(exc).__name__}: {exc}"))


def _check_same_settings(run_dir: Path, agent_config: DDPGConfig, train_config: TrainConfig) -> None:
    """A resumed seed must have been started with the settings asked for now."""
    from .runs import read_agent_config, read_train_config

    # the budget may grow, and flushing (float speed, not the algorithm) may be switched on for the rest
    old_train = replace(read_train_config(run_dir), total_steps=train_config.total_steps,
                        flush_denormals=train_config.flush_denormals)
    for old, new in ((read_agent_config(run_dir), agent_config), (old_train, train_config)):
        if old != new:
            diff = [f"{k}={a!r} (asked {b!r})" for k, (a, b) in differences(old, new).items()]
            raise ValueError(f"{run_dir} was trained with other settings: {', '.join(diff) or type(old).__name__}")


def train_seeds(agent_config: DDPGConfig, train_config: TrainConfig, seeds: list[int], run_root: str | Path, *,
                workers: int = 2, overwrite: bool = False, resume: bool = False, progress: bool = True) -> list[Path]:
    """Train ``seeds`` in parallel processes; returns their run folders.

    With ``resume``, a seed whose folder holds a checkpoint continues from it (extended
    to ``train_config.total_steps`` if that is larger) and a finished seed is left as it
    is, so the same command restarts a stopped sweep or lengthens a finished one.
    """
    if workers < 1:
        raise ValueError(f"workers must be a positive integer, got {workers}")
    if len(set(seeds)) != len(seeds) or not seeds:
        raise ValueError(f"seeds must be distinct and at least one, got {seeds}")
    run_root = Path(run_root)
    jobs = [(replace(train_config, seed=s), seed_dir(run_root, s)) for s in seeds]
    if not resume:  # refuse before any process starts, so nothing is half-written
        from .training import prepare_run_dir
        for _, run_dir in jobs:
            if run_dir.is_dir() and any(run_dir.iterdir()) and not overwrite:
                prepare_run_dir(run_dir, overwrite=False)  # raises the usual one-line error

    ctx = mp.get_context("spawn")  # fresh interpreters: no forked torch thread pools
    updates = ctx.Queue()
    bars = {s: tqdm(total=train_config.total_steps, position=i, desc=f"{agent_config.algo} seed {s}", unit="step",
                    disable=not progress, dynamic_ncols=True, leave=True) for i, s in enumerate(seeds)}
    pending, running, failures = list(jobs), {}, []
    previous_handler = None
    if threading.current_thread() is threading.main_thread():
        # `kill` (SIGTERM) ends the sweep like Ctrl-C does: through the `finally` that stops the workers
        previous_handler = signal.signal(signal.SIGTERM, _raise_keyboard_interrupt)
    try:
        while pending or running:
            while pending and len(running) < workers:
                cfg, run_dir = pending.pop(0)
                proc = ctx.Process(target=_worker, args=(agent_config, cfg, run_dir, overwrite, resume, updates))
                proc.start()
                running[cfg.seed] = proc
                bars[cfg.seed].reset()  # its clock starts now, not when the sweep did
            try:
                seed, step, status = updates.get(timeout=1.0)
            except queue.Empty:
                for seed, proc in list(running.items()):
                    if not proc.is_alive():  # died without a word (e.g. killed)
                        failures.append(f"seed {seed}: process exited with code {proc.exitcode}")
                        running.pop(seed)
                continue
            if step >= 0:
                bars[seed].update(step - bars[seed].n)
                bars[seed].set_postfix_str(status, refresh=False)
            if status == "done" or step < 0:
                if step < 0:
                    failures.append(f"seed {seed}: {status}")
                running.pop(seed).join()
    finally:
        for proc in running.values():
            proc.terminate()
        for proc in running.values():
            proc.join()
        for bar in bars.values():
            bar.close()
        if previous_handler is not None:
            signal.signal(signal.SIGTERM, previous_handler)
    if failures:
        raise SweepError("; ".join(failures))
    return [run_dir for _, run_dir in jobs]


def _raise_keyboard_interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt(f"signal {signum}")
