"""Run folders: the one interface between training and everything after it.

``RunFolder`` owns every file of a run and its schema; no other module names a run file or parses
one. A run folder holds (names and columns are a public contract, see docs/architecture.md):

* ``config.json``      algorithm, agent config (with the route its machine took), train config, env spec
* ``metadata.json``    versions, git commit, machine, seed, status, wall time
* ``episodes.csv``     episode, step, return, length, wall_time  (training episodes: ``records.EpisodeRow``)
* ``evaluations.csv``  step, mean_return, std_return, returns, wall_time  (deterministic: ``EvaluationRow``)
* ``checkpoint.pt``    everything needed to resume exactly (``records.Checkpoint``; ``checkpoint.prev.pt``:
  the one before)
* ``final.pt``         online actor and critic weights after the last step
* ``events/``          TensorBoard event files of the training curves (optional; nothing here reads them)

Every file is written atomically (``files.py``), so a killed process leaves either the old file or the new
one, never half of one. To read: ``load_run(path)`` for one run, ``load_runs(root)`` for a folder of them,
``load_agent(path)`` for a trained policy. To write (training): ``RunFolder(path)``.
"""

from __future__ import annotations

import io
import os
import socket
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .agents import DDPG, make_agent
from .config import AGENT_CONFIGS, DDPGConfig, TrainConfig, from_dict, to_dict
from .envs import EnvSpec
from .errors import PROG, NoSpaceError, RunFolderError  # noqa: F401  (both raised from here: runs.X names them)
from .files import append_csv_row, atomic_write_bytes, read_csv, read_json, write_csv, write_json
from .machine import cpu_model, git_commit, machine_record, versions_record
from .records import Checkpoint, EpisodeRow, EvaluationRow, Trained, csv_columns

try:  # the folder lock; where fcntl is missing (Windows) nothing is locked
    import fcntl
except ImportError:  # pragma: no cover
    fcntl = None

CONFIG, METADATA, EPISODES, EVALUATIONS = "config.json", "metadata.json", "episodes.csv", "evaluations.csv"
CHECKPOINT, PREVIOUS_CHECKPOINT, FINAL = "checkpoint.pt", "checkpoint.prev.pt", "final.pt"
RUN_FILES = (CONFIG, METADATA, EPISODES, EVALUATIONS, CHECKPOINT, PREVIOUS_CHECKPOINT, FINAL)
# a folder: one TensorBoard event file per stretch of training, named events.out.tfevents.<seconds>.<host>.<pid>.<n>
EVENTS, EVENT_FILE_PREFIX = "events", "events.out.tfevents."
EPISODE_COLUMNS = csv_columns(EpisodeRow)        # episode, step, return, length, wall_time
EVALUATION_COLUMNS = csv_columns(EvaluationRow)  # step, mean_return, std_return, returns, wall_time
FORMAT_VERSION = 1


# ---- reading: one run, a folder of runs, a trained policy ---------------------------------------------------
@dataclass
class Run:
    """What a finished or running run folder holds, loaded for plots and tables. ``episodes`` and
    ``evaluations`` are their CSVs by column (``EPISODE_COLUMNS``, ``EVALUATION_COLUMNS``): a column an
    older folder lacks reads as NaN, one value per row."""

    run_dir: Path
    algo: str
    agent_config: DDPGConfig
    train_config: TrainConfig
    metadata: dict[str, Any]
    episodes: dict[str, np.ndarray]
    evaluations: dict[str, Any]
    status: str = "complete"  # when loaded: "complete", "running" (a live process trains it) or "stopped"


def _table(path: Path, columns: tuple[str, ...]) -> dict[str, Any]:
    """A run CSV by column; a missing file, or one torn inside its header (a crash mid-append, or cut by
    hand), reads as one without rows, and a column it lacks as NaN."""
    found = read_csv(path) if path.exists() else {}
    rows = len(next(iter(found.values()), []))
    return {c: found[c] if c in found else np.full(rows, np.nan) for c in columns}


def load_run(run_dir: str | Path, probe_lock: bool = True) -> Run:
    """One run folder's config, metadata and records, and its status: complete, running (a live process holds
    its lock) or stopped. ``probe_lock`` False: a run whose metadata says running is taken at its word (the
    probe holds the lock for a moment, which a sweep's progress lines must not do to the runs they watch)."""
    folder = RunFolder(run_dir)
    data = folder.config_json()
    train_config, metadata = _train_config(data), folder.metadata()
    status = "complete" if _closed(metadata, folder.has_final(), train_config.total_steps) else "stopped"
    if status == "stopped" and metadata.get("status") == "running":  # killed, or training now
        status = "running" if not probe_lock or folder.is_locked() else "stopped"
    return Run(run_dir=folder.path, algo=data["algo"], agent_config=_agent_config(data),
               train_config=train_config, metadata=metadata,
               episodes=_table(folder.path / EPISODES, EPISODE_COLUMNS),
               evaluations=_table(folder.path / EVALUATIONS, EVALUATION_COLUMNS), status=status)


def run_folders(root: str | Path) -> list[Path]:
    """The run folders under ``root``: ``root`` itself if it is one, else those directly in it
    (results/<algo>/seed*), else any deeper; none for a missing ``root``."""
    root = Path(root)
    if not root.is_dir():
        return []
    if (root / CONFIG).exists():
        return [root]
    folders = [p for p in sorted(root.iterdir()) if (p / CONFIG).is_file()]
    return folders or sorted({p.parent for p in root.rglob(CONFIG)})


def load_runs(root: str | Path) -> list[Run]:
    """Every run folder under ``root`` (``run_folders``), sorted by seed; none for a missing ``root``, so
    ``if load_runs(...)`` asks whether results exist."""
    return sorted((load_run(folder) for folder in run_folders(root)),
                  key=lambda r: (r.train_config.seed, str(r.run_dir)))


def load_agent(run_dir: str | Path) -> DDPG:
    """The trained agent of a run: final weights if the run finished, else its latest checkpoint.

    ``agent.act(obs, explore=False)`` gives a numpy action in the env's bounds,
    ``agent.q_values(obs, action)`` one estimate per online critic.
    """
    folder = RunFolder(run_dir)
    data = folder.config_json()  # read once: the spec, the agent's config and the seed
    agent = make_agent(_spec(data), _agent_config(data), _train_config(data).seed)
    if folder.has_final():
        try:
            weights = _load_trusted(folder.path / FINAL)
        except Exception as exc:
            raise RunFolderError(f"{folder.path / FINAL} is unreadable ({type(exc).__name__})") from None
    else:
        checkpoint = folder.load_checkpoint()
        if checkpoint is None:
            raise RunFolderError(f"no checkpoint in {folder}; nothing to resume")
        weights = checkpoint.agent
    agent.actor.load_state_dict(weights["actor"])
    agent.critic.load_state_dict(weights["critic"])
    return agent


def trained_so_far(run: Run) -> Trained:
    """Env steps and wall seconds trained so far: the largest of metadata.json and the
    CSVs' last rows (a live run's metadata lags until its next checkpoint)."""
    steps = [float(run.metadata.get("step", 0) or 0)]
    walls = [float(run.metadata.get("wall_time", 0.0) or 0.0)]
    for table in (run.episodes, run.evaluations):
        if len(table["step"]):
            steps.append(float(table["step"][-1]))
            walls.append(float(table["wall_time"][-1]))
    return Trained(int(max(steps)), max(walls))


def up_to(run: Run, step: int) -> Run:
    """The run as it stood at env step ``step``: episodes and evaluations after it dropped, so runs of
    different lengths compare at one budget (an arm of 100k against reference runs of 150k). The steps
    and wall time trained are the cut run's too."""
    def keep(table: dict[str, Any], mask: np.ndarray) -> dict[str, Any]:
        return {k: [x for x, m in zip(v, mask) if m] if isinstance(v, list) else v[mask] for k, v in table.items()}

    metadata = run.metadata
    if trained_so_far(run).steps > step:  # metadata.json speaks of the whole run: let the kept rows tell
        metadata = {**metadata, "step": 0, "wall_time": 0.0}
    return replace(run, metadata=metadata, episodes=keep(run.episodes, run.episodes["step"] <= step),
                   evaluations=keep(run.evaluations, run.evaluations["step"] <= step))


def _agent_config(data: dict[str, Any]) -> DDPGConfig:
    # runs from before the hand-derived update took the autograd path, and continue on it
    # runs from before a field: the path and the products of their time
    return from_dict(AGENT_CONFIGS[data["algo"]], {"update_path": "autograd", "matmul": "blas", **data["agent"]})


def _train_config(data: dict[str, Any]) -> TrainConfig:
    # runs from before flush_denormals existed trained without flushing
    return from_dict(TrainConfig, {"flush_denormals": False, **data["train"]})


def _spec(data: dict[str, Any]) -> EnvSpec:
    return EnvSpec(**{k: tuple(v) if isinstance(v, list) else v for k, v in data["env"].items()})


def _load_trusted(path: Path) -> dict[str, Any]:
    # weights_only: tensors and plain containers only; a pickled payload is refused, never run
    return torch.load(path, map_location="cpu", weights_only=True)


def _closed(metadata: dict[str, Any], has_final: bool, total_steps: int) -> bool:
    return has_final and metadata.get("status") == "complete" and metadata.get("step", 0) >= total_steps


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S%z")


@dataclass(frozen=True)
class RunState:
    """Where a run stands, read from its folder alone (no process is asked)."""

    status: str                      # not started, running, stopped, complete
    step: int                        # env steps trained so far (``trained_so_far``)
    steps_per_second: float | None   # over the last 20 episodes
    last_eval: float | None          # mean return of the last deterministic evaluation
    hosts: tuple[str, ...]           # every host it trained on, in order


# ---- the run folder: every file of a run, and its schema ---------------------------------------------------
class RunFolder:
    """One run's folder and every file in it, with the schema of each: config, metadata (status, the
    ``ran_on`` stretches, the ``extended`` budget changes), the CSV records, checkpoints and final weights.
    Training and the sweep write through it; every reader loads through ``load_run``, ``load_runs`` and
    ``load_agent``, which read through it."""

    def __init__(self, path: str | Path):
        self.path = Path(path)

    def __repr__(self) -> str:
        return f"RunFolder({str(self.path)!r})"

    def __str__(self) -> str:
        return str(self.path)

    # ---- what it holds ------------------------------------------------------
    def started(self) -> bool:
        """A run was started here: its config is written (the first file a run writes)."""
        return (self.path / CONFIG).exists()

    def holds_something_else(self) -> bool:
        """Whether the folder holds files that are not a run's: neither its files nor the temporary file
        of an atomic write that a kill interrupted (``.<name>.*.tmp``, left by a run killed while starting)."""
        if not self.path.is_dir() or self.started():
            return False
        ours = tuple(f".{name}." for name in RUN_FILES)
        return any(not (p.name.startswith(ours) and p.name.endswith(".tmp")) and not _only_events(p)
                   for p in self.path.iterdir())

    @contextmanager
    def lock(self, wait: bool = False) -> Iterator[None]:
        """Hold the folder (made if missing) for one training process at a time.

        A second ``train`` or ``resume`` of a folder that a live process is training fails at
        once, instead of interleaving its CSV rows and checkpoints with the first one's; with
        ``wait`` it blocks until the folder is free (a sweep's run waiting out an orphaned one).
        The lock is the kernel's (``flock`` on the folder), so it dies with its process, however
        that ends.
        """
        if self.path.exists() and not self.path.is_dir():
            raise RunFolderError(f"{self.path} exists and is not a folder")
        self.path.mkdir(parents=True, exist_ok=True)
        if fcntl is None:
            yield
            return
        fd = os.open(self.path, os.O_RDONLY)
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX if wait else fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise RunFolderError(f"{self.path} is being trained by another process; "
                                     "wait for it to finish or stop it first") from None
            yield
        finally:
            os.close(fd)  # releases the lock

    def is_locked(self) -> bool:
        """Whether a live process is training the folder now (a momentary probe of its lock)."""
        if not self.path.is_dir():
            return False
        try:
            with self.lock():
                return False
        except RunFolderError:
            return True

    def clear(self, overwrite: bool) -> None:
        """Make room for a new run: refuse a folder of something else, or (without ``overwrite``) one that
        holds a run; remove what a run killed while starting left, and only our own files otherwise."""
        if self.holds_something_else():
            raise RunFolderError(f"{self.path} is not empty and holds no hw4lib run; choose another --run-dir")
        if not self.path.is_dir() or not any(self.path.iterdir()):
            return
        if not self.started():  # only what a run killed while starting left: start it anew
            self._clear_events()
            for leftover in self.path.iterdir():
                leftover.unlink()
            return
        if not overwrite:
            raise RunFolderError(f"{self.path} already holds a run; use '{PROG} resume {self.path}' or pass "
                                 "--overwrite")
        for name in RUN_FILES:  # anything else the user put there stays
            (self.path / name).unlink(missing_ok=True)
        self._clear_events()  # the old run's curves, which the new one's would mix with

    def _clear_events(self) -> None:
        for path in self.event_files():
            path.unlink()
        if self.events_dir().is_dir():
            self.events_dir().rmdir()  # only event files were in it (holds_something_else)

    # ---- config ---------------------------------------------------------------
    def write_config(self, agent_config: DDPGConfig, train_config: TrainConfig, spec: EnvSpec,
                     **extra: Any) -> None:
        """``extra``: more top-level sections (a peer library's own settings, say), kept as given."""
        write_json(self.path / CONFIG, {"format": FORMAT_VERSION, "algo": agent_config.algo,
                                        "agent": to_dict(agent_config), "train": to_dict(train_config),
                                        "env": asdict(spec), **extra})

    def config_json(self) -> dict[str, Any]:
        """config.json as written; a missing or foreign folder refused in one line."""
        if not self.path.is_dir():
            raise RunFolderError(f"run folder {self.path} does not exist")
        path = self.path / CONFIG
        if not path.exists():
            raise RunFolderError(f"{self.path} is not a run folder (no {CONFIG})")
        data = read_json(path)
        if not isinstance(data, dict) or data.get("format") != FORMAT_VERSION or data.get("algo") not in AGENT_CONFIGS:
            raise RunFolderError(f"{path} is not an hw4lib run config (unknown format or algorithm)")
        if not all(isinstance(data.get(k), dict) for k in ("agent", "train", "env")):
            raise RunFolderError(f"{path} is not an hw4lib run config (no agent, train or env section)")
        return data

    def agent_config(self) -> DDPGConfig:
        return _agent_config(self.config_json())

    def train_config(self) -> TrainConfig:
        return _train_config(self.config_json())

    def spec(self) -> EnvSpec:
        return _spec(self.config_json())

    def section(self, name: str) -> dict[str, Any] | None:
        """A top-level section of config.json that ``write_config`` took as ``extra`` (None if absent)."""
        return self.config_json().get(name)

    # ---- metadata ---------------------------------------------------------------
    def metadata(self) -> dict[str, Any]:
        """metadata.json, or {} where a run killed while starting wrote none."""
        return read_json(self.path / METADATA) if (self.path / METADATA).exists() else {}

    def write_metadata(self, metadata: dict[str, Any]) -> None:
        write_json(self.path / METADATA, metadata)

    def begin(self, train_config: TrainConfig, **versions: str) -> dict[str, Any]:
        """The metadata of a run that starts now: status running at step 0. ``versions``: more libraries."""
        metadata = {"seed": train_config.seed, "git_commit": git_commit(), "versions": versions_record(**versions),
                    "machine": machine_record(train_config.torch_threads),
                    "started": _now(), "status": "running", "step": 0, "wall_time": 0.0}
        self.write_metadata(metadata)
        return metadata

    def record_stretch(self, device: str, from_step: int, worker: str | None = None) -> None:
        """Append where this stretch of the run trains (host, worker, process, device, first step) to ``ran_on``."""
        metadata = self.metadata()
        entry = {"host": socket.gethostname(), "worker": worker, "pid": os.getpid(), "device": device,
                 "cpu": cpu_model(), "from_step": from_step, "at": _now()}
        self.write_metadata({**metadata, "ran_on": metadata.get("ran_on", []) + [entry]})

    def started_on(self) -> str:
        """The device record of the run's first stretch ('cpu' or a CUDA card's name); runs from before
        ``ran_on`` trained on the CPU."""
        return self.metadata().get("ran_on", [{"device": "cpu"}])[0]["device"]

    def record_extension(self, new: TrainConfig, from_step: int) -> None:
        """A new budget or flushing for the rest of the run: config.json rewritten, the change noted in
        metadata.json, and the final weights removed (the run is no longer finished)."""
        config = read_json(self.path / CONFIG)
        config["train"].update(total_steps=new.total_steps, flush_denormals=new.flush_denormals)
        write_json(self.path / CONFIG, config)
        (self.path / FINAL).unlink(missing_ok=True)
        if (self.path / METADATA).exists():  # which code carried the run on, and from where
            metadata = self.metadata()
            extended = metadata.get("extended", []) + [{"git_commit": git_commit(), "total_steps": new.total_steps,
                                                        "flush_denormals": new.flush_denormals,
                                                        "from_step": from_step}]
            self.write_metadata({**metadata, "status": "running", "extended": extended})

    def record_progress(self, metadata: dict[str, Any], status: str, step: int, wall_time: float) -> None:
        """``metadata`` updated in place with the status, the step, the wall time and the mean speed, and written."""
        metadata.update(status=status, step=step, wall_time=round(wall_time, 3),
                        steps_per_second=round(step / max(wall_time, 1e-9), 1))
        self.write_metadata(metadata)

    def is_complete(self, total_steps: int | None = None) -> bool:
        """Trained to ``total_steps`` (default: its own) and closed: its final weights and its last checkpoint
        both written (a kill between the two leaves ``final.pt`` beside an older checkpoint, and the run
        unfinished)."""
        total = self.train_config().total_steps if total_steps is None else total_steps
        return _closed(self.metadata(), self.has_final(), total)

    def state(self, total_steps: int | None = None, probe_lock: bool = True) -> RunState:
        if not self.started():
            return RunState("not started", 0, None, None, ())
        run = load_run(self.path, probe_lock)
        steps, walls = run.episodes["step"], run.episodes["wall_time"]
        rate = run.metadata.get("steps_per_second")
        if len(steps) > 1:  # recent speed, not the whole run's average
            k = max(len(steps) - 20, 0)
            if walls[-1] > walls[k]:
                rate = float((steps[-1] - steps[k]) / (walls[-1] - walls[k]))
        means = run.evaluations["mean_return"]
        status = run.status
        if total_steps is not None and total_steps != run.train_config.total_steps:  # a budget asked of it
            status = "complete" if _closed(run.metadata, self.has_final(), total_steps) else \
                "running" if status == "running" else "stopped"
        machine = run.metadata.get("machine", {})
        hosts = tuple(dict.fromkeys(e["host"] for e in run.metadata.get("ran_on", []))) \
            or ((machine["host"],) if "host" in machine else ())
        return RunState(status, trained_so_far(run).steps, rate, float(means[-1]) if len(means) else None, hosts)

    # ---- records -------------------------------------------------------------------
    def write_records(self, episodes: list[EpisodeRow], evaluations: list[EvaluationRow]) -> None:
        """Both CSVs rewritten whole (at a checkpoint: rows appended after the last one are dropped)."""
        write_csv(self.path / EPISODES, EPISODE_COLUMNS, episodes)
        write_csv(self.path / EVALUATIONS, EVALUATION_COLUMNS, evaluations)

    def append_episode(self, row: EpisodeRow) -> None:
        append_csv_row(self.path / EPISODES, EPISODE_COLUMNS, row)

    def append_evaluation(self, row: EvaluationRow) -> None:
        append_csv_row(self.path / EVALUATIONS, EVALUATION_COLUMNS, row)

    # ---- TensorBoard events ----------------------------------------------------------
    def events_dir(self) -> Path:
        """Where training writes its TensorBoard event files, read by ``tensorboard --logdir`` alone: the CSVs
        stay the record that hw4lib reads."""
        return self.path / EVENTS

    def event_files(self) -> list[Path]:
        """The event files in ``events/``, oldest first (the order TensorBoard reads them in)."""
        folder = self.events_dir()
        return sorted(p for p in folder.iterdir() if p.name.startswith(EVENT_FILE_PREFIX)) if folder.is_dir() else []

    def newest_events_second(self) -> int:
        """The second (Unix time) the newest event file was created in, from its name; 0 if there is none."""
        seconds = [int(part) for p in self.event_files()
                   if (part := p.name[len(EVENT_FILE_PREFIX):].split(".", 1)[0]).isdigit()]
        return max(seconds, default=0)

    # ---- checkpoints and weights ---------------------------------------------------
    def save_checkpoint(self, checkpoint: Checkpoint) -> None:
        """Write ``checkpoint.pt`` atomically; the previous one becomes ``checkpoint.prev.pt``."""
        buffer = io.BytesIO()
        torch.save(checkpoint.to_dict(), buffer)
        current = self.path / CHECKPOINT
        if current.exists():
            os.replace(current, self.path / PREVIOUS_CHECKPOINT)
        atomic_write_bytes(current, buffer.getvalue())

    def has_checkpoint(self) -> bool:
        return any((self.path / name).exists() for name in (CHECKPOINT, PREVIOUS_CHECKPOINT))

    def load_checkpoint(self) -> Checkpoint | None:
        """The newest readable checkpoint, falling back to the previous one if the newest is damaged; None
        where there is none, and one line naming both where neither can be read."""
        errors = []
        for name in (CHECKPOINT, PREVIOUS_CHECKPOINT):
            path = self.path / name
            if not path.exists():
                continue
            try:
                data = _load_trusted(path)
            except Exception as exc:  # damaged or untrusted: say so, try the older one
                first_line = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
                errors.append(f"{name}: unreadable, torn or not a checkpoint ({first_line[:200]})")  # torch's own
                # words for a cut file can be as bare as "[Errno 22] Invalid argument"
                continue
            if errors:
                print(f"warning: {errors[0]}; using {name} instead", file=sys.stderr)
            return Checkpoint.from_dict(data)
        if errors:
            raise RunFolderError(f"no usable checkpoint in {self.path} ({'; '.join(errors)})")
        return None

    def load_previous_checkpoint(self) -> Checkpoint | None:
        previous = self.path / PREVIOUS_CHECKPOINT
        return Checkpoint.from_dict(_load_trusted(previous)) if previous.exists() else None

    def has_final(self) -> bool:
        return (self.path / FINAL).exists()

    def write_final(self, weights: dict[str, Any]) -> None:
        """``weights``: {"actor": state_dict, "critic": state_dict}, what ``load_agent`` reads."""
        buffer = io.BytesIO()
        torch.save(weights, buffer)
        atomic_write_bytes(self.path / FINAL, buffer.getvalue())


def _only_events(path: Path) -> bool:
    """Whether ``path`` is a run's ``events/`` folder holding TensorBoard event files alone (or nothing)."""
    return path.name == EVENTS and path.is_dir() and all(p.name.startswith(EVENT_FILE_PREFIX) for p in path.iterdir())
