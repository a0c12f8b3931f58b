"""Run folders: the one interface between training and everything after it.

``RunFolder`` owns every file of a run and its schema; no other module names a run file or parses
one. A run folder holds (names and columns are a public contract, see docs/architecture.md):

* ``config.json``      algorithm, agent config, train config, env spec
* ``metadata.json``    versions, git commit, machine, seed, status, wall time
* ``episodes.csv``     episode, step, return, length, wall_time  (training episodes)
* ``evaluations.csv``  step, mean_return, std_return, returns, wall_time  (deterministic)
* ``checkpoint.pt``    everything needed to resume exactly (``checkpoint.prev.pt``: the one before)
* ``final.pt``         online actor and critic weights after the last step
* ``events/``          TensorBoard event files of the training curves (optional; nothing here reads them)

Every file is written atomically (temporary file, fsync, rename), so a killed
process leaves either the old file or the new one, never half of one.
"""

from __future__ import annotations

import csv
import errno
import io
import json
import os
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager, nullcontext
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .config import AGENT_CONFIGS, DDPGConfig, TrainConfig, cpu_info, from_dict, to_dict
from .envs import EnvSpec
from .errors import PROG, UsageError, UserFacingError

CONFIG, METADATA, EPISODES, EVALUATIONS = "config.json", "metadata.json", "episodes.csv", "evaluations.csv"
CHECKPOINT, PREVIOUS_CHECKPOINT, FINAL = "checkpoint.pt", "checkpoint.prev.pt", "final.pt"
RUN_FILES = (CONFIG, METADATA, EPISODES, EVALUATIONS, CHECKPOINT, PREVIOUS_CHECKPOINT, FINAL)
# a folder: one TensorBoard event file per stretch of training, named events.out.tfevents.<seconds>.<host>.<pid>.<n>
EVENTS, EVENT_FILE_PREFIX = "events", "events.out.tfevents."
EPISODE_COLUMNS = ("episode", "step", "return", "length", "wall_time")
EVALUATION_COLUMNS = ("step", "mean_return", "std_return", "returns", "wall_time")
FORMAT_VERSION = 1


class RunFolderError(UsageError):
    """A run folder that is missing, foreign, incomplete or corrupted."""


class NoSpaceError(UserFacingError):
    """A run file could not be written for want of space on its device (ENOSPC, or EDQUOT: over a quota); the
    message names the file. What was written before stays whole, the last checkpoint included: every file but
    a CSV's appended rows is replaced atomically, and a torn last row is never read (``read_csv``)."""


NO_SPACE = (errno.ENOSPC, errno.EDQUOT)


@contextmanager
def space_for(path: Path) -> Iterator[None]:
    """An ``OSError`` for want of space inside the block raised as a ``NoSpaceError`` naming ``path``: the error
    a failed ``write`` gives names no file, and a full disk is the user's to fix, not a traceback."""
    try:
        yield
    except OSError as exc:
        if exc.errno not in NO_SPACE:
            raise
        raise NoSpaceError(f"no space left on the device for {exc.filename or path}") from None


@contextmanager
def one_trainer(run_dir: Path, wait: bool = False) -> Iterator[None]:
    """Hold ``run_dir`` (made if missing) for one training process at a time.

    A second ``train`` or ``resume`` of a folder that a live process is training fails at
    once, instead of interleaving its CSV rows and checkpoints with the first one's; with
    ``wait`` it blocks until the folder is free (a sweep's run waiting out an orphaned one).
    The lock is the kernel's (``flock`` on the folder), so it dies with its process, however
    that ends; where ``fcntl`` is missing (Windows) nothing is locked.
    """
    run_dir = Path(run_dir)
    if run_dir.exists() and not run_dir.is_dir():
        raise RunFolderError(f"{run_dir} exists and is not a folder")
    run_dir.mkdir(parents=True, exist_ok=True)
    try:
        import fcntl
    except ImportError:
        yield
        return
    fd = os.open(run_dir, os.O_RDONLY)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX if wait else fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise RunFolderError(f"{run_dir} is being trained by another process; "
                                 "wait for it to finish or stop it first") from None
        yield
    finally:
        os.close(fd)  # releases the lock


def is_locked(run_dir: Path) -> bool:
    """Whether a live process is training ``run_dir`` now (a momentary probe of its lock)."""
    try:
        with one_trainer(run_dir) if Path(run_dir).is_dir() else nullcontext():
            return False
    except RunFolderError:
        return True


def holds_something_else(run_dir: Path) -> bool:
    """Whether ``run_dir`` holds files that are not a run's: neither its files nor the temporary file
    of an atomic write that a kill interrupted (``.<name>.*.tmp``, left by a run killed while starting)."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir() or (run_dir / CONFIG).exists():
        return False
    ours = tuple(f".{name}." for name in RUN_FILES)
    return any(not (p.name.startswith(ours) and p.name.endswith(".tmp")) and not _only_events(p)
               for p in run_dir.iterdir())


def _only_events(path: Path) -> bool:
    """Whether ``path`` is a run's ``events/`` folder holding TensorBoard event files alone (or nothing)."""
    return path.name == EVENTS and path.is_dir() and all(p.name.startswith(EVENT_FILE_PREFIX) for p in path.iterdir())


def is_complete(run_dir: Path, total_steps: int) -> bool:
    """Trained to ``total_steps`` and closed: its final weights and its last checkpoint both written
    (a kill between the two leaves ``final.pt`` beside an older checkpoint, and the run unfinished)."""
    run_dir = Path(run_dir)
    return _closed(RunFolder(run_dir).metadata(), (run_dir / FINAL).exists(), total_steps)


def _closed(metadata: dict[str, Any], has_final: bool, total_steps: int) -> bool:
    return has_final and metadata.get("status") == "complete" and metadata.get("step", 0) >= total_steps


# ---- atomic writes ------------------------------------------------------
def atomic_write_bytes(path: Path, data: bytes) -> None:
    path = Path(path)
    with space_for(path):
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
            os.chmod(tmp, 0o644)  # mkstemp makes 0600; run folders are meant to be shared
            os.replace(tmp, path)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise


def write_json(path: Path, data: dict[str, Any]) -> None:
    atomic_write_bytes(path, (json.dumps(data, indent=2, sort_keys=False) + "\n").encode())


def read_json(path: Path) -> dict[str, Any]:
    """A run file written by ``write_json``; one that is not JSON (torn where renames are not atomic, or cut by
    hand) is refused in one line naming it, never read as empty."""
    try:
        return json.loads(Path(path).read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        where = f"{exc.msg}: line {exc.lineno}, column {exc.colno}" if isinstance(exc, json.JSONDecodeError) \
            else "not text"
        raise RunFolderError(f"{path} is not valid JSON ({where}): torn by a crash or cut by hand; put back a "
                             f"whole copy of it, or remove {Path(path).parent} and train it again") from None


def _csv_text(columns: tuple[str, ...], rows: list[tuple]) -> str:
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(columns)
    writer.writerows(rows)
    return out.getvalue()


def write_csv(path: Path, columns: tuple[str, ...], rows: list[tuple]) -> None:
    atomic_write_bytes(path, _csv_text(columns, rows).encode())


def append_csv_row(path: Path, columns: tuple[str, ...], row: tuple) -> None:
    """Live progress between checkpoints; the checkpoint rewrites the file whole."""
    new = not Path(path).exists()
    with space_for(path), open(path, "a", newline="") as f:
        writer = csv.writer(f, lineterminator="\n")
        if new:
            writer.writerow(columns)
        writer.writerow(row)


def read_csv(path: Path) -> dict[str, np.ndarray]:
    """Columns of a run CSV as numpy arrays (``returns`` stays a list of arrays).

    A last line without its newline is a row still being appended (or torn by a power
    loss): it is left out, so a reader of a live run never sees half a row."""
    text = Path(path).read_text()
    if not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    reader = csv.DictReader(io.StringIO(text, newline=""))
    rows = list(reader)
    columns = reader.fieldnames or []
    out: dict[str, Any] = {}
    for name in columns:
        if name == "returns":
            out[name] = [np.array([float(x) for x in r[name].split(";") if x]) for r in rows]
        else:
            out[name] = np.array([float(r[name]) for r in rows])
    return out


# ---- checkpoints --------------------------------------------------------
def save_checkpoint(run_dir: Path, state: dict[str, Any]) -> None:
    """Write ``checkpoint.pt`` atomically; the previous one becomes ``checkpoint.prev.pt``."""
    run_dir = Path(run_dir)
    buffer = io.BytesIO()
    torch.save(state, buffer)
    current = run_dir / CHECKPOINT
    if current.exists():
        os.replace(current, run_dir / PREVIOUS_CHECKPOINT)
    atomic_write_bytes(current, buffer.getvalue())


def load_trusted(path: Path) -> dict[str, Any]:
    # weights_only: tensors and plain containers only; a pickled payload is refused, never run
    return torch.load(path, map_location="cpu", weights_only=True)


def has_checkpoint(run_dir: Path) -> bool:
    return any((Path(run_dir) / name).exists() for name in (CHECKPOINT, PREVIOUS_CHECKPOINT))


def load_checkpoint(run_dir: Path) -> dict[str, Any]:
    """The newest readable checkpoint; falls back to the previous one if the newest is damaged."""
    run_dir = Path(run_dir)
    errors = []
    for name in (CHECKPOINT, PREVIOUS_CHECKPOINT):
        path = run_dir / name
        if not path.exists():
            continue
        try:
            state = load_trusted(path)
        except Exception as exc:  # damaged or untrusted: say so, try the older one
            first_line = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            errors.append(f"{name}: unreadable, torn or not a checkpoint ({first_line[:200]})")  # torch's own
            # words for a cut file can be as bare as "[Errno 22] Invalid argument"
            continue
        if errors:
            print(f"warning: {errors[0]}; using {name} instead", file=sys.stderr)
        return state
    if errors:
        raise RunFolderError(f"no usable checkpoint in {run_dir} ({'; '.join(errors)})")
    raise RunFolderError(f"no checkpoint in {run_dir}; nothing to resume")


# ---- configs and agents -------------------------------------------------
def _config_json(run_dir: Path) -> dict[str, Any]:
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise RunFolderError(f"run folder {run_dir} does not exist")
    path = run_dir / CONFIG
    if not path.exists():
        raise RunFolderError(f"{run_dir} is not a run folder (no {CONFIG})")
    try:
        data = read_json(path)
        if data.get("format") != FORMAT_VERSION or data.get("algo") not in AGENT_CONFIGS:
            raise ValueError("unknown format or algorithm")
        return data
    except RunFolderError:
        raise
    except (ValueError, KeyError) as exc:
        raise RunFolderError(f"{path} is not an hw4lib run config ({exc})") from None


def _agent_config(data: dict[str, Any]) -> DDPGConfig:
    # runs from before the hand-derived update took the autograd path, and continue on it
    # runs from before a field: the path and the products of their time
    return from_dict(AGENT_CONFIGS[data["algo"]], {"update_path": "autograd", "matmul": "blas", **data["agent"]})


def _train_config(data: dict[str, Any]) -> TrainConfig:
    # runs from before flush_denormals existed trained without flushing
    return from_dict(TrainConfig, {"flush_denormals": False, **data["train"]})


def read_agent_config(run_dir: Path) -> DDPGConfig:
    return _agent_config(_config_json(run_dir))


def read_train_config(run_dir: Path) -> TrainConfig:
    return _train_config(_config_json(run_dir))


def read_spec(run_dir: Path) -> EnvSpec:
    env = _config_json(run_dir)["env"]
    return EnvSpec(**{k: tuple(v) if isinstance(v, list) else v for k, v in env.items()})


def load_agent(run_dir: Path):
    """The trained agent of a run: final weights if the run finished, else its latest checkpoint.

    ``agent.act(obs, explore=False)`` gives a numpy action in the env's bounds,
    ``agent.q_values(obs, action)`` one estimate per online critic.
    """
    from .agents import make_agent

    run_dir = Path(run_dir)
    agent = make_agent(read_spec(run_dir), read_agent_config(run_dir), read_train_config(run_dir).seed)
    if (run_dir / FINAL).exists():
        try:
            weights = load_trusted(run_dir / FINAL)
        except Exception as exc:
            raise RunFolderError(f"{run_dir / FINAL} is unreadable ({type(exc).__name__})") from None
    else:
        weights = load_checkpoint(run_dir)["agent"]
    agent.actor.load_state_dict(weights["actor"])
    agent.critic.load_state_dict(weights["critic"])
    return agent


@dataclass
class Run:
    """What a finished or running run folder holds, loaded for plots and tables."""

    run_dir: Path
    algo: str
    agent_config: DDPGConfig
    train_config: TrainConfig
    metadata: dict[str, Any]
    episodes: dict[str, np.ndarray]
    evaluations: dict[str, Any]


def load_run(run_dir: Path) -> Run:
    run_dir = Path(run_dir)
    data = _config_json(run_dir)
    empty_ep = {c: np.array([]) for c in EPISODE_COLUMNS}
    empty_ev = {c: np.array([]) for c in EVALUATION_COLUMNS}
    # a CSV torn inside its header line (a crash mid-append, or cut by hand) reads as one without rows
    return Run(run_dir=run_dir, algo=data["algo"], agent_config=_agent_config(data), train_config=_train_config(data),
               metadata=RunFolder(run_dir).metadata(),
               episodes={**empty_ep, **read_csv(run_dir / EPISODES)} if (run_dir / EPISODES).exists() else empty_ep,
               evaluations={**empty_ev, **read_csv(run_dir / EVALUATIONS)} if (run_dir / EVALUATIONS).exists()
               else empty_ev)


def load_runs(root: str | Path) -> list[Run]:
    """Every run folder under ``root`` (``root`` itself if it is one), sorted by seed; none for a missing
    ``root``, so ``if load_runs(...)`` asks whether results exist."""
    root = Path(root)
    if not root.is_dir():
        return []
    if (root / CONFIG).exists():
        folders = [root]
    else:  # results/<algo>/seed*; deeper layouts are searched when there is none at the top
        folders = [p for p in sorted(root.iterdir()) if (p / CONFIG).is_file()]
        folders = folders or sorted({p.parent for p in root.rglob(CONFIG)})
    return sorted((load_run(folder) for folder in folders), key=lambda r: (r.train_config.seed, str(r.run_dir)))


def trained_so_far(run: Run) -> tuple[int, float]:
    """Env steps and wall seconds trained so far: the largest of metadata.json and the
    CSVs' last rows (a live run's metadata lags until its next checkpoint)."""
    steps = [float(run.metadata.get("step", 0) or 0)]
    walls = [float(run.metadata.get("wall_time", 0.0) or 0.0)]
    for table in (run.episodes, run.evaluations):
        if len(table["step"]):
            steps.append(float(table["step"][-1]))
            walls.append(float(table["wall_time"][-1]))
    return int(max(steps)), max(walls)


def up_to(run: Run, step: int) -> Run:
    """The run as it stood at env step ``step``: episodes and evaluations after it dropped, so runs of
    different lengths compare at one budget (an arm of 100k against reference runs of 150k). The steps
    and wall time trained are the cut run's too."""
    def keep(table: dict[str, Any], mask: np.ndarray) -> dict[str, Any]:
        return {k: [x for x, m in zip(v, mask) if m] if isinstance(v, list) else v[mask] for k, v in table.items()}

    metadata = run.metadata
    if trained_so_far(run)[0] > step:  # metadata.json speaks of the whole run: let the kept rows tell
        metadata = {**metadata, "step": 0, "wall_time": 0.0}
    return replace(run, metadata=metadata, episodes=keep(run.episodes, run.episodes["step"] <= step),
                   evaluations=keep(run.evaluations, run.evaluations["step"] <= step))


# ---- the run folder as one object --------------------------------------------
def _git_commit() -> str:
    import subprocess

    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parent,
                             capture_output=True, text=True, timeout=5)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo), else what ``platform`` knows: speeds differ by CPU, not by host."""
    import platform

    return cpu_info().get("model name") or platform.processor() or platform.machine()


def machine_record(torch_threads: int) -> dict[str, Any]:
    import platform
    import socket

    return {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
            "cpu": cpu_model(), "cpus": os.cpu_count(), "torch_threads": torch_threads, "host": socket.gethostname()}


def versions_record(**more: str) -> dict[str, Any]:
    import platform

    import gymnasium
    try:
        import mujoco
        mujoco_version = mujoco.__version__
    except ImportError:
        mujoco_version = None
    return {"python": platform.python_version(), "torch": torch.__version__, **more,
            "gymnasium": gymnasium.__version__, "mujoco": mujoco_version, "numpy": np.__version__}


@dataclass(frozen=True)
class RunState:
    """Where a run stands, read from its folder alone (no process is asked)."""

    status: str                      # not started, running, stopped, complete
    step: int                        # env steps trained so far (``trained_so_far``)
    steps_per_second: float | None   # over the last 20 episodes
    last_eval: float | None          # mean return of the last deterministic evaluation
    hosts: tuple[str, ...]           # every host it trained on, in order


class RunFolder:
    """One run's folder and every file in it, with the schema of each: config, metadata (status, the
    ``ran_on`` stretches, the ``extended`` budget changes), the CSV records, checkpoints and final weights.
    Training, the sweep, render, analysis, the notebooks and the CLI go through it."""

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
        return holds_something_else(self.path)

    def lock(self, wait: bool = False):
        """The folder for this process alone while training (``one_trainer``)."""
        return one_trainer(self.path, wait=wait)

    def is_locked(self) -> bool:
        return is_locked(self.path)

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

    def agent_config(self) -> DDPGConfig:
        return read_agent_config(self.path)

    def section(self, name: str) -> dict[str, Any] | None:
        """A top-level section of config.json that ``write_config`` took as ``extra`` (None if absent)."""
        return _config_json(self.path).get(name)

    def train_config(self) -> TrainConfig:
        return read_train_config(self.path)

    def spec(self) -> EnvSpec:
        return read_spec(self.path)

    # ---- metadata ---------------------------------------------------------------
    def metadata(self) -> dict[str, Any]:
        """metadata.json, or {} where a run killed while starting wrote none."""
        return read_json(self.path / METADATA) if (self.path / METADATA).exists() else {}

    def write_metadata(self, metadata: dict[str, Any]) -> None:
        write_json(self.path / METADATA, metadata)

    def begin(self, train_config: TrainConfig, **versions: str) -> dict[str, Any]:
        """The metadata of a run that starts now: status running at step 0. ``versions``: more libraries."""
        metadata = {"seed": train_config.seed, "git_commit": _git_commit(), "versions": versions_record(**versions),
                    "machine": machine_record(train_config.torch_threads),
                    "started": _now(), "status": "running", "step": 0, "wall_time": 0.0}
        self.write_metadata(metadata)
        return metadata

    def record_stretch(self, device: str, from_step: int, worker: str | None = None) -> None:
        """Append where this stretch of the run trains (host, worker, process, device, first step) to ``ran_on``."""
        import socket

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
            extended = metadata.get("extended", []) + [{"git_commit": _git_commit(), "total_steps": new.total_steps,
                                                        "flush_denormals": new.flush_denormals,
                                                        "from_step": from_step}]
            self.write_metadata({**metadata, "status": "running", "extended": extended})

    def record_progress(self, metadata: dict[str, Any], status: str, step: int, wall_time: float) -> None:
        """``metadata`` updated in place with the status, the step, the wall time and the mean speed, and written."""
        metadata.update(status=status, step=step, wall_time=round(wall_time, 3),
                        steps_per_second=round(step / max(wall_time, 1e-9), 1))
        self.write_metadata(metadata)

    def is_complete(self, total_steps: int | None = None) -> bool:
        """Trained to ``total_steps`` (default: its own) and closed (see ``is_complete``)."""
        return is_complete(self.path, self.train_config().total_steps if total_steps is None else total_steps)

    def state(self, total_steps: int | None = None, probe_lock: bool = True) -> RunState:
        if not self.started():
            return RunState("not started", 0, None, None, ())
        run = self.load()
        steps, walls = run.episodes["step"], run.episodes["wall_time"]
        rate = run.metadata.get("steps_per_second")
        if len(steps) > 1:  # recent speed, not the whole run's average
            k = max(len(steps) - 20, 0)
            if walls[-1] > walls[k]:
                rate = float((steps[-1] - steps[k]) / (walls[-1] - walls[k]))
        means = run.evaluations["mean_return"]
        total = run.train_config.total_steps if total_steps is None else total_steps
        if _closed(run.metadata, self.has_final(), total):  # the loaded metadata: not read again
            status = "complete"
        else:
            status = "running" if probe_lock and self.is_locked() else "stopped"
        machine = run.metadata.get("machine", {})
        hosts = tuple(dict.fromkeys(e["host"] for e in run.metadata.get("ran_on", []))) \
            or ((machine["host"],) if "host" in machine else ())
        return RunState(status, trained_so_far(run)[0], rate, float(means[-1]) if len(means) else None, hosts)

    # ---- records -------------------------------------------------------------------
    def write_records(self, episodes: list[tuple], evaluations: list[tuple]) -> None:
        """Both CSVs rewritten whole (at a checkpoint: rows appended after the last one are dropped)."""
        write_csv(self.path / EPISODES, EPISODE_COLUMNS, episodes)
        write_csv(self.path / EVALUATIONS, EVALUATION_COLUMNS, evaluations)

    def append_episode(self, row: tuple) -> None:
        append_csv_row(self.path / EPISODES, EPISODE_COLUMNS, row)

    def append_evaluation(self, row: tuple) -> None:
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
    def save_checkpoint(self, state: dict[str, Any]) -> None:
        save_checkpoint(self.path, state)

    def has_checkpoint(self) -> bool:
        return has_checkpoint(self.path)

    def load_checkpoint(self) -> dict[str, Any] | None:
        """The newest readable checkpoint, None where there is none."""
        return load_checkpoint(self.path) if self.has_checkpoint() else None

    def load_previous_checkpoint(self) -> dict[str, Any] | None:
        previous = self.path / PREVIOUS_CHECKPOINT
        return load_trusted(previous) if previous.exists() else None

    def has_final(self) -> bool:
        return (self.path / FINAL).exists()

    def write_final(self, weights: dict[str, Any]) -> None:
        """``weights``: {"actor": state_dict, "critic": state_dict}, what ``load_agent`` reads."""
        buffer = io.BytesIO()
        torch.save(weights, buffer)
        atomic_write_bytes(self.path / FINAL, buffer.getvalue())

    def load(self) -> Run:
        return load_run(self.path)

    def agent(self):
        """The trained agent (``load_agent``)."""
        return load_agent(self.path)


def _now() -> str:
    import time

    return time.strftime("%Y-%m-%dT%H:%M:%S%z")
