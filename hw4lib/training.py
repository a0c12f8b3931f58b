"""The training loop: env, buffer, warm-up, exploration, evaluation, checkpoints.

The loop owns everything with side effects; the agent only acts and updates.
Checkpoints are taken at episode ends (so the env needs no mid-episode state)
and hold every generator's state, which makes a resumed run identical to one
that was never stopped.
"""

from __future__ import annotations

import io
import math
import os
import platform
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Union

import numpy as np
import torch
from tqdm.auto import tqdm

from . import runs
from .agents import DDPG, make_agent
from .buffer import ReplayBuffer
from .config import DDPGConfig, TrainConfig, differences
from .envs import env_spec, make_env
from .errors import UsageError, UserFacingError
from .rollout import evaluate, evaluation_seeds, numerics


# True: a tqdm bar; False: silent; a callable: called as report(step, status_text) every 100 steps
Progress = Union[bool, Callable[[int, str], None]]


class NumericalError(UserFacingError):
    """A non-finite loss, Q value or parameter; training stops, the last good checkpoint stays."""


class TrainingStopped(KeyboardInterrupt):
    """Ctrl-C stopped training at the end of an episode, after writing a checkpoint that ``resume`` continues
    from exactly. A ``KeyboardInterrupt`` still, so callers that stop on Ctrl-C stop on it too."""


class _StopAtEpisodeEnd:
    """SIGINT while training: the first asks the loop to stop at the end of the current episode with a
    checkpoint, the second stops at once (``KeyboardInterrupt``). Only in the main thread and only over
    Python's default handler: a sweep's worker threads, or a process started with SIGINT ignored, keep theirs."""

    def __init__(self) -> None:
        self.asked = False
        self.previous = None

    def __enter__(self) -> "_StopAtEpisodeEnd":
        if (threading.current_thread() is threading.main_thread()
                and signal.getsignal(signal.SIGINT) is signal.default_int_handler):
            self.previous = signal.signal(signal.SIGINT, self._handle)
        return self

    def _handle(self, signum: int, frame: object) -> None:
        if self.asked:
            raise KeyboardInterrupt
        self.asked = True  # the loop says so: printing here could land inside a write to stderr

    def __exit__(self, *exc: object) -> None:
        if self.previous is not None:
            signal.signal(signal.SIGINT, self.previous)


@dataclass
class LoopState:
    """Counters and records of the loop; saved whole in every checkpoint."""

    step: int = 0                  # env steps taken
    episode: int = 0               # training episodes finished
    last_checkpoint: int = 0       # step of the last checkpoint
    wall_time: float = 0.0         # seconds spent training before this process
    episodes: list = field(default_factory=list)      # rows of episodes.csv
    evaluations: list = field(default_factory=list)   # rows of evaluations.csv

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def resolve_device(name: str) -> torch.device:
    """'cpu', 'cuda', or 'auto' (CUDA when this machine has it, else the CPU)."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise UsageError("device 'cuda' was asked for, but torch sees no CUDA device on this machine "
                         f"({socket.gethostname()}); use --device cpu or auto")
    return torch.device(name)


def _cpu_flags() -> set[str] | None:
    """The CPU's feature flags from /proc/cpuinfo; None where it cannot be read (not Linux)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return None
    for line in text.splitlines():
        if line.startswith(("flags", "Features")):  # x86, ARM
            return set(line.partition(":")[2].split())
    return None


def bf16_warning(agent_config: DDPGConfig, device: torch.device) -> str | None:
    """One warning line when bfloat16 updates were chosen on a CPU without bfloat16 matrix units, else None."""
    if agent_config.update_dtype != "bfloat16" or device.type != "cpu":
        return None
    flags = _cpu_flags()
    if flags is None or flags & {"amx_bf16", "avx512_bf16"}:
        return None
    return ("warning: update_dtype=bfloat16 on a CPU without bfloat16 matrix units (no amx_bf16 or avx512_bf16 in "
            "/proc/cpuinfo): the update is likely about 4x slower than float32 here (on such a Xeon a bfloat16 "
            "matrix product ran at 16 GFLOP/s against 70 in float32)")


def _device_record(device: torch.device) -> str:
    return torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu"


def _git_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parent,
                             capture_output=True, text=True, timeout=5)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _metadata(train_config: TrainConfig) -> dict:
    import gymnasium
    try:
        import mujoco
        mujoco_version = mujoco.__version__
    except ImportError:
        mujoco_version = None
    return {"seed": train_config.seed, "git_commit": _git_commit(),
            "versions": {"python": platform.python_version(), "torch": torch.__version__,
                         "gymnasium": gymnasium.__version__, "mujoco": mujoco_version, "numpy": np.__version__},
            "machine": {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
                        "cpus": os.cpu_count(), "torch_threads": train_config.torch_threads,
                        "host": socket.gethostname()},
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "status": "running", "step": 0, "wall_time": 0.0}


def prepare_run_dir(run_dir: Path, overwrite: bool) -> None:
    """Refuse to mix runs: an existing run folder is replaced only with ``overwrite``.

    ``train`` calls it inside ``runs.one_trainer``, which has already refused a path that is
    not a folder and made a missing one."""
    run_dir = Path(run_dir)
    if runs.holds_something_else(run_dir):
        raise runs.RunFolderError(f"{run_dir} is not empty and holds no hw4lib run; choose another --run-dir")
    if run_dir.is_dir() and any(run_dir.iterdir()):
        if not (run_dir / runs.CONFIG).exists():  # only what a run killed while starting left: start it anew
            for leftover in run_dir.iterdir():
                leftover.unlink()
            return
        if not overwrite:
            raise runs.RunFolderError(f"{run_dir} already holds a run; use 'resume {run_dir}' or pass --overwrite")
        for name in runs.RUN_FILES:  # only our own files; anything else the user put there stays
            (run_dir / name).unlink(missing_ok=True)


def train(agent_config: DDPGConfig, train_config: TrainConfig, run_dir: str | Path, *,
          overwrite: bool = False, progress: Progress = True) -> runs.Run:
    """Train a new run into ``run_dir`` and return it loaded."""
    run_dir = Path(run_dir)
    spec = _checked_spec(train_config)
    with runs.one_trainer(run_dir):  # before anything is checked or replaced
        prepare_run_dir(run_dir, overwrite)
        return _start(run_dir, agent_config, train_config, spec, progress)


def run_to_budget(agent_config: DDPGConfig, train_config: TrainConfig, run_dir: str | Path, *,
                  progress: Progress = False, worker: str | None = None) -> runs.Run:
    """Bring ``run_dir`` to ``train_config.total_steps``, whatever it holds: start it (missing or
    empty folder), continue it from its last checkpoint, extend it, or leave a finished one
    untouched. A sweep's unit of work, so running it again after any kill is always safe.

    It waits while another process trains the folder (an orphaned run of an earlier sweep,
    which Dask does not stop), so a run is never trained twice at once. ``worker`` names
    where it runs, for ``ran_on`` in metadata.json.
    """
    run_dir = Path(run_dir)
    spec = _checked_spec(train_config)
    with runs.one_trainer(run_dir, wait=True):
        if not (run_dir / runs.CONFIG).exists():
            prepare_run_dir(run_dir, overwrite=False)  # refuses a folder holding something else
            return _start(run_dir, agent_config, train_config, spec, progress, worker)
        check_same_settings(run_dir, agent_config, train_config)
        return _continue(run_dir, train_config.total_steps, train_config.flush_denormals, progress, worker)


def check_same_settings(run_dir: Path, agent_config: DDPGConfig, train_config: TrainConfig) -> None:
    """A run continued by a sweep must have been started with the settings asked for now."""
    # the budget may grow, and flushing (float speed, not the algorithm) may be switched on for the rest
    old_train = replace(runs.read_train_config(run_dir), total_steps=train_config.total_steps,
                        flush_denormals=train_config.flush_denormals)
    for old, new in ((runs.read_agent_config(run_dir), agent_config), (old_train, train_config)):
        if old != new:
            diff = [f"{k}={a!r} (asked {b!r})" for k, (a, b) in differences(old, new).items()]
            raise UsageError(f"{run_dir} was trained with other settings: {', '.join(diff) or type(old).__name__}")


def _checked_spec(train_config: TrainConfig):
    """The env's spec; a bad env id or device is refused here, before anything is written."""
    resolve_device(train_config.device)
    env = make_env(train_config.env_id)
    try:
        return env_spec(env, train_config.env_id)
    finally:
        env.close()


def _start(run_dir: Path, agent_config: DDPGConfig, train_config: TrainConfig, spec, progress: Progress,
           worker: str | None = None) -> runs.Run:
    runs.write_config(run_dir, agent_config, train_config, spec)
    runs.write_json(run_dir / runs.METADATA, _metadata(train_config))
    return _run_loop(run_dir, resume_from=None, progress=progress, worker=worker)


def resume(run_dir: str | Path, *, total_steps: int | None = None, flush_denormals: bool | None = None,
           progress: Progress = True) -> runs.Run:
    """Continue a stopped run from its last checkpoint to its ``total_steps``.

    A larger ``total_steps`` extends a run, finished or not; the result is identical
    to a run trained to that budget from the start. ``flush_denormals`` switches the
    subnormal flushing for the rest of an unfinished run (recorded in its metadata).
    """
    run_dir = Path(run_dir)
    runs.read_train_config(run_dir)  # a clear error for a missing or foreign folder, before it is locked
    with runs.one_trainer(run_dir):
        return _continue(run_dir, total_steps, flush_denormals, progress)


def _continue(run_dir: Path, total_steps: int | None, flush_denormals: bool | None, progress: Progress,
              worker: str | None = None) -> runs.Run:
    cfg = runs.read_train_config(run_dir)
    new = replace(cfg, total_steps=cfg.total_steps if total_steps is None else total_steps,
                  flush_denormals=cfg.flush_denormals if flush_denormals is None else flush_denormals)
    if new.total_steps < cfg.total_steps:
        raise UsageError(f"{run_dir} was set up for {cfg.total_steps} steps; a run can be extended, not shortened "
                         f"(asked for {new.total_steps})")
    if new.total_steps == cfg.total_steps and runs.is_complete(run_dir, cfg.total_steps):
        return runs.load_run(run_dir)  # finished: nothing is read but its records, nothing is written
    checkpoint = runs.load_checkpoint(run_dir) if runs.has_checkpoint(run_dir) else None
    if checkpoint is None and (run_dir / runs.FINAL).exists():  # committed results keep no checkpoint
        raise runs.RunFolderError(f"{run_dir} is finished and holds no checkpoint to continue from "
                                  f"(checkpoints are not committed), so it cannot be extended")
    finished = checkpoint is not None and checkpoint["state"]["step"] >= cfg.total_steps
    if checkpoint is not None and checkpoint["state"]["step"] < new.total_steps and not _at_episode_end(checkpoint):
        # a finished run's last checkpoint sits mid-episode (at its old total_steps); the one before it is at
        # an episode end, and continuing from there replays exactly what a longer run would have done
        previous = run_dir / runs.PREVIOUS_CHECKPOINT
        checkpoint = runs.load_trusted(previous) if previous.exists() else None
        if checkpoint is not None and not _at_episode_end(checkpoint):
            raise runs.RunFolderError(f"{run_dir} has no checkpoint at an episode end to continue from")
    if checkpoint is not None:
        _check_device(run_dir, resolve_device(cfg.device))  # before anything is rewritten
    if new.total_steps != cfg.total_steps or (new != cfg and not finished):
        _record_extension(run_dir, new, checkpoint)
    if checkpoint is None:  # nothing to keep: say so, a user who typed `resume` expects to go on
        why = "no checkpoint at an episode end" if runs.has_checkpoint(run_dir) else "stopped before its first one"
        print(f"{run_dir}: no checkpoint to continue from ({why}); starting over from step 0", file=sys.stderr)
    return _run_loop(run_dir, resume_from=checkpoint, progress=progress, worker=worker)


def _record_extension(run_dir: Path, new: TrainConfig, checkpoint: dict | None) -> None:
    """Rewrite the run's budget and flushing in config.json, and note the change in metadata.json."""
    config = runs.read_json(run_dir / runs.CONFIG)
    config["train"].update(total_steps=new.total_steps, flush_denormals=new.flush_denormals)
    runs.write_json(run_dir / runs.CONFIG, config)
    (run_dir / runs.FINAL).unlink(missing_ok=True)  # the run is no longer finished; rewritten at the new end
    if (run_dir / runs.METADATA).exists():  # which code carried the run on, and from where
        metadata = runs.read_json(run_dir / runs.METADATA)
        extended = metadata.get("extended", []) + [{"git_commit": _git_commit(), "total_steps": new.total_steps,
                                                    "flush_denormals": new.flush_denormals,
                                                    "from_step": checkpoint["state"]["step"] if checkpoint else 0}]
        runs.write_json(run_dir / runs.METADATA, {**metadata, "status": "running", "extended": extended})


def _at_episode_end(checkpoint: dict) -> bool:
    state = checkpoint["state"]
    return state["step"] == 0 or (bool(state["episodes"]) and state["episodes"][-1][1] == state["step"])


def _run_loop(run_dir: Path, resume_from: dict | None, progress: Progress, worker: str | None = None) -> runs.Run:
    agent_config, cfg = runs.read_agent_config(run_dir), runs.read_train_config(run_dir)
    device = resolve_device(cfg.device)
    from_step = resume_from["state"]["step"] if resume_from is not None else 0
    if from_step < cfg.total_steps:
        _record_where(run_dir, device, from_step, worker)
    if from_step < cfg.total_steps and (warning := bf16_warning(agent_config, device)):
        print(warning, file=sys.stderr)
    env, eval_env = make_env(cfg.env_id), make_env(cfg.env_id)
    try:
        with numerics(cfg):
            return _loop(run_dir, agent_config, cfg, env, eval_env, resume_from, progress, device)
    finally:
        env.close()
        eval_env.close()


def _check_device(run_dir: Path, device: torch.device) -> None:
    """A run resumes only on the device type it started on: CUDA and CPU kernels round differently,
    so a run continued on the other would no longer be the run its first steps belong to."""
    metadata = runs.read_json(run_dir / runs.METADATA) if (run_dir / runs.METADATA).exists() else {}
    started_on = metadata.get("ran_on", [{"device": "cpu"}])[0]["device"]  # runs from before ran_on: CPU
    if (started_on == "cpu") != (device.type == "cpu"):
        raise runs.RunFolderError(f"{run_dir} started on {started_on} and would continue on "
                                  f"{_device_record(device)}; a run resumes only on the device type it started "
                                  f"on (--device {'cpu' if started_on == 'cpu' else 'cuda'})")


def _record_where(run_dir: Path, device: torch.device, from_step: int, worker: str | None) -> None:
    """Append where this stretch of the run trains (host, worker, process, device, first step) to ``ran_on``."""
    metadata = runs.read_json(run_dir / runs.METADATA)
    entry = {"host": socket.gethostname(), "worker": worker, "pid": os.getpid(), "device": _device_record(device),
             "from_step": from_step, "at": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    runs.write_json(run_dir / runs.METADATA, {**metadata, "ran_on": metadata.get("ran_on", []) + [entry]})


def _loop(run_dir, agent_config, cfg, env, eval_env, resume_from, progress, device) -> runs.Run:
    spec = env_spec(env, cfg.env_id)
    agent = make_agent(spec, agent_config, cfg.seed, device=device)
    buffer = ReplayBuffer(spec.obs_dim, spec.act_dim, agent_config.buffer_size, seed=cfg.seed + 2, device=device)
    warmup_rng = np.random.default_rng(cfg.seed + 3)  # uniform actions during learning_starts
    state = LoopState()
    metadata = runs.read_json(run_dir / runs.METADATA)

    obs, _ = env.reset(seed=cfg.seed)
    if resume_from is not None:
        if resume_from["state"]["step"] >= cfg.total_steps:
            return runs.load_run(run_dir)  # nothing left to do
        agent.load_state_dict(resume_from["agent"])
        buffer.load_state_dict(resume_from["buffer"])
        warmup_rng.bit_generator.state = resume_from["warmup_rng"]
        state = LoopState(**resume_from["state"])
        env.unwrapped.np_random.bit_generator.state = resume_from["env_rng"]
        obs, _ = env.reset()  # checkpoints sit at episode ends: the next episode starts here
    # rows appended after the last checkpoint (or, on a fresh start, by a run stopped before its
    # first checkpoint) are dropped: the CSVs restart from the checkpoint's records
    _write_records(run_dir, state)

    seeds = evaluation_seeds(cfg.seed, cfg.eval_episodes)
    started = time.perf_counter()
    wall = lambda: state.wall_time + time.perf_counter() - started  # noqa: E731
    episode_return, episode_length = 0.0, 0
    last_eval = state.evaluations[-1][1] if state.evaluations else float("nan")
    last_return = state.episodes[-1][2] if state.episodes else float("nan")
    report = progress if callable(progress) else None
    bar = tqdm(total=cfg.total_steps, initial=state.step, disable=not progress or report is not None, unit="step",
               dynamic_ncols=True, desc=f"{agent_config.algo} seed {cfg.seed}", mininterval=0.5, smoothing=0.05)
    saved_at = state.step if resume_from is not None else None  # where a resume would continue from
    stop, stopped, told = _StopAtEpisodeEnd(), False, False

    def checkpoint(status: str) -> None:
        nonlocal started, saved_at
        saved_at = state.step
        _check_parameters(agent, state.step)  # never save a checkpoint that cannot be resumed
        state.wall_time, started = wall(), time.perf_counter()  # wall time now counts from here
        _write_records(run_dir, state)
        runs.save_checkpoint(run_dir, {"agent": agent.state_dict(), "buffer": buffer.state_dict(),
                                       "warmup_rng": warmup_rng.bit_generator.state,
                                       "env_rng": env.unwrapped.np_random.bit_generator.state,
                                       "state": state.as_dict()})
        metadata.update(status=status, step=state.step, wall_time=round(state.wall_time, 3),
                        steps_per_second=round(state.step / max(state.wall_time, 1e-9), 1))
        runs.write_json(run_dir / runs.METADATA, metadata)

    with stop:  # the handler is back to the caller's however the loop ends
        try:
            while state.step < cfg.total_steps:
                if stop.asked and not told:
                    told = True
                    tqdm.write(f"Ctrl-C at step {state.step}: finishing episode {state.episode + 1}, then a checkpoint "
                               f"and stop (Ctrl-C again stops at once)", file=sys.stderr)
                if state.step < agent_config.learning_starts:
                    unit_action = warmup_rng.uniform(-1.0, 1.0, spec.act_dim).astype(np.float32)
                else:
                    unit_action = agent.act_unit(obs, explore=True)
                next_obs, reward, terminated, truncated, _ = env.step(agent.scaler.to_env(unit_action))
                # s'_t is the real next observation even on truncation; only `terminated` stops bootstrapping
                buffer.add(obs, unit_action, reward, next_obs, terminated)
                state.step += 1
                episode_return += float(reward)
                episode_length += 1

                if state.step > agent_config.learning_starts:
                    info = agent.update(buffer.sample(agent_config.batch_size))
                    _check_update(agent, info, state.step, run_dir)

                if state.step % cfg.eval_every == 0 or state.step == cfg.total_steps:
                    returns = evaluate(agent, eval_env, seeds)
                    last_eval = float(returns.mean())
                    row = (state.step, last_eval, float(returns.std()), ";".join(f"{r:.3f}" for r in returns),
                           round(wall(), 3))
                    state.evaluations.append(row)
                    runs.append_csv_row(run_dir / runs.EVALUATIONS, runs.EVALUATION_COLUMNS, row)

                if terminated or truncated:
                    state.episode += 1
                    last_return = episode_return
                    row = (state.episode, state.step, round(episode_return, 6), episode_length, round(wall(), 3))
                    state.episodes.append(row)
                    runs.append_csv_row(run_dir / runs.EPISODES, runs.EPISODE_COLUMNS, row)
                    due = state.step - state.last_checkpoint >= cfg.checkpoint_every
                    if (due or stop.asked) and state.step < cfg.total_steps:
                        if due:  # an extra checkpoint on Ctrl-C leaves the schedule as an uninterrupted run's
                            state.last_checkpoint = state.step
                        checkpoint("stopped" if stop.asked else "running")
                        if stop.asked:  # before env.reset: the checkpoint's env RNG starts the next episode on resume
                            stopped = True
                            break
                    obs, _ = env.reset()
                    episode_return, episode_length = 0.0, 0
                else:
                    obs = next_obs

                if state.step % 100 == 0 or state.step == cfg.total_steps:
                    status = f"episode {state.episode} return {last_return:.0f} eval {last_eval:.0f}"
                    if report is not None:
                        report(state.step, status)
                    else:
                        bar.update(state.step - bar.n)
                        bar.set_postfix_str(status, refresh=False)
        except KeyboardInterrupt:  # a second Ctrl-C (or one over a handler of the caller's): at once
            bar.close()
            if saved_at is None:
                where = "no checkpoint yet, so 'resume' starts over from step 0"
            else:
                where = f"the steps since the checkpoint at step {saved_at} are lost; continue with: " \
                        f"python -m hw4lib resume {run_dir}"
            print(f"stopped at once at step {state.step}; {where}", file=sys.stderr)
            raise
    bar.close()
    if stopped:
        print(f"stopped at step {state.step}, the end of episode {state.episode}, with a checkpoint; continue with: "
              f"python -m hw4lib resume {run_dir}", file=sys.stderr)
        raise TrainingStopped(f"stopped at step {state.step}")

    _check_parameters(agent, state.step)
    # final weights first: a kill between the two leaves an older checkpoint, whose resume rewrites them
    runs.atomic_write_bytes(run_dir / runs.FINAL, _final_weights(agent))
    state.last_checkpoint = state.step
    checkpoint("complete")
    return runs.load_run(run_dir)


def _write_records(run_dir: Path, state: LoopState) -> None:
    runs.write_csv(run_dir / runs.EPISODES, runs.EPISODE_COLUMNS, state.episodes)
    runs.write_csv(run_dir / runs.EVALUATIONS, runs.EVALUATION_COLUMNS, state.evaluations)


def _check_update(agent: DDPG, info: dict[str, float], step: int, run_dir: Path) -> None:
    """After every update: its losses and Q, and the parameters it just stepped, are finite. The parameters
    in one fused norm pass and one sync (about 1.5% of a Hopper update); a sum of norms that overflows
    (weights past ~1e19) is told apart from a real NaN or inf by the exact check that names the network."""
    for key, name in (("critic_loss", "critic loss"), ("q", "Q value"), ("actor_loss", "actor loss")):
        if key in info and not math.isfinite(info[key]):  # actor_loss: only on updates that step the actor
            raise NumericalError(f"non-finite {name} at step {step} ({key}={info[key]}); "
                                 f"the last good checkpoint is kept in {run_dir}")
    stepped = [("critic", agent.critic)] + ([("actor", agent.actor)] if "actor_loss" in info else [])
    with torch.no_grad():
        if math.isfinite(torch.stack(torch._foreach_norm([p for _, m in stepped for p in m.parameters()])).sum()):
            return
    for name, module in stepped:
        if not all(torch.isfinite(p).all() for p in module.parameters()):
            raise NumericalError(f"non-finite {name} parameter at step {step}, after its update; "
                                 f"the last good checkpoint is kept in {run_dir}")


def _check_parameters(agent: DDPG, step: int) -> None:
    for name, module in (("actor", agent.actor), ("critic", agent.critic)):
        if not all(torch.isfinite(p).all() for p in module.parameters()):
            raise NumericalError(f"non-finite {name} parameter at step {step}")


def _final_weights(agent: DDPG) -> bytes:
    buffer = io.BytesIO()
    torch.save({"actor": agent.actor.state_dict(), "critic": agent.critic.state_dict()}, buffer)
    return buffer.getvalue()
