"""The training loop: env, buffer, warm-up, exploration, evaluation, checkpoints.

The loop owns everything with side effects; the agent only acts and updates.
Checkpoints are taken at episode ends (so the env needs no mid-episode state)
and hold every generator's state, which makes a resumed run identical to one
that was never stopped.
"""

from __future__ import annotations

import math
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Union

import gymnasium as gym
import numpy as np
import torch
from tqdm.auto import tqdm

from .agents import DDPG, make_agent
from .buffer import ReplayBuffer
from .config import DDPGConfig, TrainConfig, check_budget, differences
from .curves import LiveCurves, tensorboard_events
from .envs import env_spec, make_env
from .errors import PROG, NoSpaceError, RunFolderError, UsageError, UserFacingError
from .files import NO_SPACE
from .machine import bf16_warning, device_record, device_type, resolve_device, resolve_route
from .records import Checkpoint, EpisodeRow, EvaluationRow, LoopState
from .rollout import evaluate, evaluation_seeds, numerics
from .runs import Run, RunFolder, load_run


# True: a tqdm bar; False: silent; a callable: called as report(step, status_text) every 100 steps
Progress = Union[bool, Callable[[int, str], None]]


class NumericalError(UserFacingError):
    """A non-finite loss, Q value or parameter; training stops, the last good checkpoint stays."""


class Interrupted(KeyboardInterrupt):
    """Stopped by a signal: ``signum`` is SIGINT (Ctrl-C) or SIGTERM (``kill``, ``timeout``, a batch scheduler,
    a shutdown), or None for a sweep driver's request. The CLI exits 128 + signum: 130 after Ctrl-C, 143 after
    SIGTERM. A ``KeyboardInterrupt`` still, so callers that stop on Ctrl-C stop on it too."""

    def __init__(self, message: str = "", signum: int | None = signal.SIGINT) -> None:
        super().__init__(message)
        self.signum = signum


class TrainingStopped(Interrupted):
    """Ctrl-C or SIGTERM (or a sweep driver's request) stopped training at the end of an episode, after writing
    a checkpoint that ``resume`` continues from exactly; metadata.json says "stopped" at its step."""


SIGNAL_NAMES = {signal.SIGINT: "Ctrl-C", signal.SIGTERM: "SIGTERM"}


class _StopAtEpisodeEnd:
    """SIGINT (Ctrl-C) or SIGTERM while training, or ``request`` set by another thread (a sweep's worker, asked
    by its driver): the first asks the loop to stop at the end of the current episode with a checkpoint; a
    second signal stops at once (``Interrupted``). Each signal only in the main thread and only over its
    default handler (Python's for SIGINT, the system's for SIGTERM): a sweep's worker threads, a process
    started with the signal ignored, or a caller with a handler of its own keep theirs."""

    DEFAULTS = {signal.SIGINT: signal.default_int_handler, signal.SIGTERM: signal.SIG_DFL}

    def __init__(self, request: threading.Event | None = None) -> None:
        self.signum: int | None = None  # the first signal
        self.request = request
        self.previous: dict = {}

    @property
    def asked(self) -> bool:
        return self.signum is not None or (self.request is not None and self.request.is_set())

    def __enter__(self) -> "_StopAtEpisodeEnd":
        if threading.current_thread() is threading.main_thread():
            for signum, default in self.DEFAULTS.items():
                if signal.getsignal(signum) is default:
                    self.previous[signum] = signal.signal(signum, self._handle)
        return self

    def _handle(self, signum: int, frame: object) -> None:
        if self.signum is not None:
            raise Interrupted(f"{SIGNAL_NAMES[signum]}: stopped at once", signum)
        self.signum = signum  # the loop says so: printing here could land inside a write to stderr

    def __exit__(self, *exc: object) -> None:
        for signum, previous in self.previous.items():
            signal.signal(signum, previous)


# ---- starting, continuing, extending -------------------------------------------
def train(agent_config: DDPGConfig, train_config: TrainConfig, run_dir: str | Path, *,
          overwrite: bool = False, progress: Progress = True, tensorboard: str = "auto") -> Run:
    """Train a new run into ``run_dir`` and return it loaded. ``tensorboard``: write its curves as TensorBoard
    events too (``tensorboard_events``: "auto", "on" or "off")."""
    check_budget(agent_config, train_config)
    events = tensorboard_events(tensorboard)
    folder = RunFolder(run_dir)
    spec = _checked_spec(agent_config, train_config)
    with folder.lock(), _stops_when_full(folder):  # the lock before anything is checked or replaced
        folder.clear(overwrite)
        _begin(folder, agent_config, train_config, spec)
        return _run(folder, None, progress, events=events)


def run_to_budget(agent_config: DDPGConfig, train_config: TrainConfig, run_dir: str | Path, *,
                  progress: Progress = False, worker: str | None = None,
                  stop: threading.Event | None = None, tensorboard: str = "auto") -> Run:
    """Bring ``run_dir`` to ``train_config.total_steps``, whatever it holds: start it (missing or
    empty folder), continue it from its last checkpoint, extend it, or leave a finished one
    untouched. A sweep's unit of work, so running it again after any kill is always safe.

    It waits while another process trains the folder (an orphaned run of an earlier sweep,
    which Dask does not stop), so a run is never trained twice at once. ``worker`` names
    where it runs, for ``ran_on`` in metadata.json. ``stop``, once set (from another thread: a
    sweep's driver asking), stops the run at the end of its episode with a checkpoint, as Ctrl-C
    does, raising ``TrainingStopped``. ``tensorboard``: as for ``train``.
    """
    check_budget(agent_config, train_config)
    events = tensorboard_events(tensorboard)
    folder = RunFolder(run_dir)
    spec = _checked_spec(agent_config, train_config)
    with folder.lock(wait=True), _stops_when_full(folder):
        if not folder.started():
            folder.clear(overwrite=False)  # refuses a folder holding something else
            _begin(folder, agent_config, train_config, spec)
            return _run(folder, None, progress, worker, stop, events)
        check_same_settings(folder.path, agent_config, train_config)
        return _continue(folder, train_config.total_steps, train_config.flush_denormals, progress, worker, stop,
                         events)


@contextmanager
def _stops_when_full(folder: RunFolder) -> Iterator[None]:
    """A full disk (or quota) under ``folder`` stops the run with one line naming the file it could not write and
    how to go on, not a traceback; its last checkpoint is whole, as every run file is replaced atomically."""
    try:
        yield
    except (OSError, NoSpaceError) as exc:
        chain = [exc]  # the TensorBoard writer's close, in a finally, repeats the error that stopped the run
        while chain[-1].__context__ is not None:
            chain.append(chain[-1].__context__)
        named = [e for e in chain if isinstance(e, NoSpaceError)]
        if not named and exc.errno not in NO_SPACE:
            raise
        what = named[-1] if named else f"no space left on the device for {folder}"
        then = f"its last checkpoint kept: free space, then {PROG} resume {folder}" if folder.has_checkpoint() \
            else "before its first checkpoint: free space, then start it again"
        raise NoSpaceError(f"{what}; the run stopped, {then} (a sweep: the same command again)") from None


def check_same_settings(run_dir: Path, agent_config: DDPGConfig, train_config: TrainConfig) -> None:
    """A run continued by a sweep must have been started with the settings asked for now."""
    folder = RunFolder(run_dir)
    # the budget may grow, and flushing (float speed, not the algorithm) may be switched on for the rest;
    # 'auto' is the device it resolves to here, so a run started with it continues on the same card
    old_train = replace(folder.train_config(), total_steps=train_config.total_steps,
                        flush_denormals=train_config.flush_denormals)
    old_train = replace(old_train, device=device_type(old_train.device))
    train_config = replace(train_config, device=device_type(train_config.device))
    for old, new in ((folder.agent_config(), agent_config), (old_train, train_config)):
        if old != new:
            diff = [f"{k}={a!r} (asked {b!r})" for k, (a, b) in differences(old, new).items()]
            raise UsageError(f"{run_dir} was trained with other settings: {', '.join(diff) or type(old).__name__}")


def _checked_spec(agent_config: DDPGConfig, train_config: TrainConfig):
    """The env's spec; a bad env id or device, or losses the hand-derived route no longer follows (an agent
    built once: ``agents.check_hand_derived``), are refused here, before anything is written."""
    device = resolve_device(train_config.device)
    env = make_env(train_config.env_id)
    try:
        spec = env_spec(env, train_config.env_id)
    finally:
        env.close()
    make_agent(spec, agent_config, train_config.seed, device)
    return spec


def _begin(folder: RunFolder, agent_config: DDPGConfig, train_config: TrainConfig, spec) -> None:
    """A new run's config.json and metadata.json. config.json records the route this machine takes for the
    config's "auto" (``machine.resolve_route``): the run continues on it wherever it resumes."""
    folder.write_config(resolve_route(agent_config, resolve_device(train_config.device).type), train_config, spec)
    folder.begin(train_config)


def resume(run_dir: str | Path, *, total_steps: int | None = None, flush_denormals: bool | None = None,
           progress: Progress = True, tensorboard: str = "auto") -> Run:
    """Continue a stopped run from its last checkpoint to its ``total_steps``.

    A larger ``total_steps`` extends a run, finished or not; the result is identical
    to a run trained to that budget from the start. ``flush_denormals`` switches the
    subnormal flushing for the rest of an unfinished run (recorded in its metadata). ``tensorboard``: as for
    ``train``; the events a stopped or killed stretch wrote past the checkpoint are purged.
    """
    events = tensorboard_events(tensorboard)
    folder = RunFolder(run_dir)
    folder.train_config()  # a clear error for a missing or foreign folder, before it is locked
    with folder.lock(), _stops_when_full(folder):
        return _continue(folder, total_steps, flush_denormals, progress, events=events)


def _continue(folder: RunFolder, total_steps: int | None, flush_denormals: bool | None, progress: Progress,
              worker: str | None = None, stop: threading.Event | None = None, events: bool = False) -> Run:
    cfg = folder.train_config()
    new = replace(cfg, total_steps=cfg.total_steps if total_steps is None else total_steps,
                  flush_denormals=cfg.flush_denormals if flush_denormals is None else flush_denormals)
    if new.total_steps < cfg.total_steps:
        raise UsageError(f"{folder} was set up for {cfg.total_steps} steps; a run can be extended, not shortened "
                         f"(asked for {new.total_steps})")
    if new.total_steps == cfg.total_steps and folder.is_complete(cfg.total_steps):
        return load_run(folder.path)  # finished: nothing is read but its records, nothing is written
    checkpoint = folder.load_checkpoint()
    if checkpoint is None and folder.has_final():  # committed results keep no checkpoint
        raise RunFolderError(f"{folder} is finished and holds no checkpoint to continue from "
                             f"(checkpoints are not committed), so it cannot be extended")
    finished = checkpoint is not None and checkpoint.state.step >= cfg.total_steps
    if checkpoint is not None and checkpoint.state.step < new.total_steps and not checkpoint.state.at_episode_end():
        # a finished run's last checkpoint sits mid-episode (at its old total_steps); the one before it is at
        # an episode end, and continuing from there replays exactly what a longer run would have done
        checkpoint = folder.load_previous_checkpoint()
        if checkpoint is not None and not checkpoint.state.at_episode_end():
            raise RunFolderError(f"{folder} has no checkpoint at an episode end to continue from")
    if checkpoint is not None:
        _check_device(folder, resolve_device(cfg.device))  # before anything is rewritten
    if new.total_steps != cfg.total_steps or (new != cfg and not finished):
        folder.record_extension(new, checkpoint.state.step if checkpoint else 0)
    if checkpoint is None:  # nothing to keep: say so, a user who typed `resume` expects to go on
        why = "no checkpoint at an episode end" if folder.has_checkpoint() else "stopped before its first one"
        print(f"{folder}: no checkpoint to continue from ({why}); starting over from step 0", file=sys.stderr)
    return _run(folder, checkpoint, progress, worker, stop, events)


def _check_device(folder: RunFolder, device: torch.device) -> None:
    """A run resumes only on the device type it started on: CUDA and CPU kernels round differently,
    so a run continued on the other would no longer be the run its first steps belong to."""
    started_on = folder.started_on()
    if (started_on == "cpu") != (device.type == "cpu"):
        raise RunFolderError(f"{folder} started on {started_on} and would continue on "
                             f"{device_record(device)}; a run resumes only on the device type it started "
                             f"on (--device {'cpu' if started_on == 'cpu' else 'cuda'})")


# ---- the loop --------------------------------------------------------------------
class _Bar:
    """The progress shown every 100 steps: a tqdm bar, a caller's ``report(step, text)``, or nothing."""

    def __init__(self, progress: Progress, total: int, initial: int, desc: str):
        self.report = progress if callable(progress) else None
        self.bar = tqdm(total=total, initial=initial, disable=not progress or self.report is not None, unit="step",
                        dynamic_ncols=True, desc=desc, mininterval=0.5, smoothing=0.05)

    def show(self, step: int, text: str) -> None:
        if self.report is not None:
            self.report(step, text)
        else:
            self.bar.update(step - self.bar.n)
            self.bar.set_postfix_str(text, refresh=False)

    def close(self) -> None:
        self.bar.close()


@dataclass
class Trainer:
    """What the loop carries from step to step, and the steps it takes: act, store, update, evaluate, the end
    of an episode, checkpoint, close. The loop (``_loop``) only calls them in the algorithm's order."""

    folder: RunFolder
    agent_config: DDPGConfig
    cfg: TrainConfig
    agent: DDPG
    buffer: ReplayBuffer
    env: gym.Env
    eval_env: gym.Env
    warmup_rng: np.random.Generator   # uniform actions during learning_starts
    eval_seeds: list[int]             # the same start states at every evaluation
    state: LoopState
    metadata: dict
    saved_at: int | None              # the step a resume would continue from; None: no checkpoint yet
    clock: float = field(default_factory=time.perf_counter)  # wall time counts from here
    episode_return: float = 0.0
    episode_length: int = 0
    curves: LiveCurves = field(default_factory=LiveCurves)  # TensorBoard events, when switched on

    def wall(self) -> float:
        return self.state.wall_time + time.perf_counter() - self.clock

    def act(self, obs: np.ndarray) -> np.ndarray:
        """a_t in the unit box: uniform during the warm-up, else Π_A(μ(s_t) + N(0, σ²I))."""
        if self.state.step < self.agent_config.learning_starts:
            return self.warmup_rng.uniform(-1.0, 1.0, self.agent.spec.act_dim).astype(np.float32)
        return self.agent.act_unit(obs, explore=True)

    def store(self, obs, unit_action, reward, next_obs, terminated: bool) -> None:
        # s'_t is the real next observation even on truncation; only `terminated` stops bootstrapping
        self.buffer.add(obs, unit_action, reward, next_obs, terminated)
        self.state.step += 1
        self.episode_return += float(reward)
        self.episode_length += 1

    def update(self) -> None:
        info = self.agent.update(self.buffer.sample(self.agent_config.batch_size))
        _check_update(self.agent, info, self.state.step, self.folder)
        self.curves.update(info)

    def evaluate(self) -> None:
        returns = evaluate(self.agent, self.eval_env, self.eval_seeds)
        row = EvaluationRow(self.state.step, float(returns.mean()), float(returns.std()),
                            ";".join(f"{r:.3f}" for r in returns), round(self.wall(), 3))
        self.state.evaluations.append(row)
        self.folder.append_evaluation(row)
        self.curves.evaluation(row)

    def end_episode(self) -> None:
        self.state.episode += 1
        row = EpisodeRow(self.state.episode, self.state.step, round(self.episode_return, 6), self.episode_length,
                         round(self.wall(), 3))
        self.state.episodes.append(row)
        self.folder.append_episode(row)
        self.curves.episode(self.state.episodes)
        self.episode_return, self.episode_length = 0.0, 0

    def checkpoint_due(self) -> bool:
        return self.state.step - self.state.last_checkpoint >= self.cfg.checkpoint_every

    def checkpoint(self, status: str) -> None:
        """Everything a resume needs, at an episode end: the agent, the buffer, every generator, the records."""
        self.saved_at = self.state.step
        _check_parameters(self.agent, self.state.step)  # never save a checkpoint that cannot be resumed
        self.state.wall_time, self.clock = self.wall(), time.perf_counter()
        self.folder.write_records(self.state.episodes, self.state.evaluations)
        self.curves.flush()
        self.folder.save_checkpoint(Checkpoint(self.agent.state_dict(), self.buffer.state_dict(),
                                               self.warmup_rng.bit_generator.state,
                                               self.env.unwrapped.np_random.bit_generator.state, self.state))
        self.folder.record_progress(self.metadata, status, self.state.step, self.state.wall_time)

    def close(self, save_checkpoint: bool = True) -> None:
        """The run at its budget: final weights, then (with ``save_checkpoint``) the last checkpoint, then
        "complete". A kill between any two leaves the run open, and the next resume closes it here."""
        _check_parameters(self.agent, self.state.step)
        self.folder.write_final({"actor": self.agent.actor.state_dict(), "critic": self.agent.critic.state_dict()})
        self.state.last_checkpoint = self.state.step
        if save_checkpoint:
            self.checkpoint("complete")
        else:  # the checkpoint at the budget is saved: only its records and the status are left to write
            self.folder.write_records(self.state.episodes, self.state.evaluations)
            self.folder.record_progress(self.metadata, "complete", self.state.step, self.state.wall_time)

    def status_text(self) -> str:
        last_eval = self.state.evaluations[-1].mean_return if self.state.evaluations else float("nan")
        last_return = self.state.episodes[-1].episode_return if self.state.episodes else float("nan")
        return f"episode {self.state.episode} return {last_return:.0f} eval {last_eval:.0f}"


def _run(folder: RunFolder, resume_from: Checkpoint | None, progress: Progress, worker: str | None = None,
         stop: threading.Event | None = None, events: bool = False) -> Run:
    agent_config, cfg = folder.agent_config(), folder.train_config()
    device = resolve_device(cfg.device)
    from_step = resume_from.state.step if resume_from is not None else 0
    if from_step < cfg.total_steps:
        folder.record_stretch(device_record(device), from_step, worker)
        if warning := bf16_warning(agent_config, device):
            print(warning, file=sys.stderr)
    env, eval_env = make_env(cfg.env_id), make_env(cfg.env_id)
    curves = LiveCurves()
    try:
        if events and from_step < cfg.total_steps:
            curves = LiveCurves.open(folder, from_step)
        with numerics(cfg):
            trainer, obs = _trainer(folder, agent_config, cfg, env, eval_env, resume_from, device)
            trainer.curves = curves
            if trainer.state.step >= cfg.total_steps:  # killed after its last checkpoint, before it was closed
                trainer.close(save_checkpoint=False)
            else:
                _train_to_budget(trainer, obs, progress, stop)
    finally:
        curves.close()
        env.close()
        eval_env.close()
    return load_run(folder.path)


def _trainer(folder: RunFolder, agent_config: DDPGConfig, cfg: TrainConfig, env: gym.Env, eval_env: gym.Env,
             resume_from: Checkpoint | None, device: torch.device) -> tuple[Trainer, np.ndarray]:
    """A fresh run's working set, or the checkpoint's restored; and the first observation."""
    spec = env_spec(env, cfg.env_id)
    agent = make_agent(spec, agent_config, cfg.seed, device=device)
    buffer = ReplayBuffer(spec.obs_dim, spec.act_dim, agent_config.buffer_size, seed=cfg.seed + 2, device=device)
    trainer = Trainer(folder, agent_config, cfg, agent, buffer, env, eval_env, np.random.default_rng(cfg.seed + 3),
                      evaluation_seeds(cfg.seed, cfg.eval_episodes), LoopState(), folder.metadata(),
                      saved_at=None if resume_from is None else resume_from.state.step)
    obs, _ = env.reset(seed=cfg.seed)
    if resume_from is not None:
        agent.load_state_dict(resume_from.agent)
        buffer.load_state_dict(resume_from.buffer)
        trainer.warmup_rng.bit_generator.state = resume_from.warmup_rng
        trainer.state = resume_from.state
        env.unwrapped.np_random.bit_generator.state = resume_from.env_rng
        obs, _ = env.reset()  # checkpoints sit at episode ends: the next episode starts here
    # rows appended after the last checkpoint (or, on a fresh start, by a run stopped before its
    # first checkpoint) are dropped: the CSVs restart from the checkpoint's records
    folder.write_records(trainer.state.episodes, trainer.state.evaluations)
    return trainer, obs


def _train_to_budget(trainer: Trainer, obs: np.ndarray, progress: Progress,
                     request: threading.Event | None = None) -> None:
    """The loop with its progress bar and Ctrl-C and SIGTERM handling around it; the bar closes however it
    ends. A stop asked for by ``request`` (a sweep's driver, which reports it) prints nothing."""
    cfg, state = trainer.cfg, trainer.state
    bar = _Bar(progress, cfg.total_steps, state.step, f"{trainer.agent_config.algo} seed {cfg.seed}")
    try:
        with _StopAtEpisodeEnd(request) as stop:  # the handlers are back to the caller's however the loop ends
            stopped = _loop(trainer, obs, stop, bar)
    except KeyboardInterrupt:  # a second Ctrl-C or SIGTERM (or one over a handler of the caller's): at once
        bar.close()
        if trainer.saved_at is None:
            where = "no checkpoint yet, so 'resume' starts over from step 0"
        else:
            where = f"the steps since the checkpoint at step {trainer.saved_at} are lost; continue with: " \
                    f"{PROG} resume {trainer.folder}"
        print(f"stopped at once at step {state.step}; {where}", file=sys.stderr)
        raise
    finally:
        bar.close()
    if stopped and stop.signum is None:  # asked by a sweep's driver
        raise TrainingStopped(f"stopped at step {state.step}, asked by the sweep's driver", None)
    if stopped:
        print(f"stopped at step {state.step}, the end of episode {state.episode}, with a checkpoint; continue with: "
              f"{PROG} resume {trainer.folder}", file=sys.stderr)
        raise TrainingStopped(f"stopped at step {state.step}", stop.signum)
    trainer.close()


def _loop(t: Trainer, obs: np.ndarray, stop: _StopAtEpisodeEnd, bar: _Bar) -> bool:
    """Algorithms 1 and 2, one env step per iteration. True: stopped by Ctrl-C or SIGTERM at an episode end."""
    state, cfg, told = t.state, t.cfg, False
    while state.step < cfg.total_steps:
        told = told or _tell(stop, state.step, state.episode + 1)
        unit_action = t.act(obs)                                                      # act
        next_obs, reward, terminated, truncated, _ = t.env.step(t.agent.scaler.to_env(unit_action))
        t.store(obs, unit_action, reward, next_obs, terminated)                      # store
        if state.step > t.agent_config.learning_starts:
            t.update()                                                                # update
        if state.step % cfg.eval_every == 0 or state.step == cfg.total_steps:
            t.evaluate()                                                              # evaluate
        if terminated or truncated:                                                   # end of episode
            t.end_episode()
            # read once: the checkpoint's status and the stop agree wherever the signal lands (one during
            # this checkpoint's writes stops at the next episode end)
            asked, due = stop.asked, t.checkpoint_due()
            if (due or asked) and state.step < cfg.total_steps:                       # checkpoint
                told = told or (asked and _tell(stop, state.step, state.episode))  # it came in the last step
                if due:  # an extra checkpoint on Ctrl-C leaves the schedule as an uninterrupted run's
                    state.last_checkpoint = state.step
                t.checkpoint("stopped" if asked else "running")
                if asked:  # before env.reset: the checkpoint's env RNG starts the next episode on resume
                    return True
            if state.step < cfg.total_steps:  # at the budget, the closing checkpoint's env RNG starts the
                obs, _ = t.env.reset()        # next episode of an extension, as a longer run's reset here would
        else:
            obs = next_obs
        if state.step % 100 == 0 or state.step == cfg.total_steps:
            bar.show(state.step, t.status_text())
    return False


def _tell(stop: _StopAtEpisodeEnd, step: int, episode: int) -> bool:
    """Once a stop is asked: say so if a signal asked it (a sweep's driver reports its own). True: asked."""
    if stop.asked and stop.signum is not None:
        name = SIGNAL_NAMES[stop.signum]
        again = "Ctrl-C again" if stop.signum == signal.SIGINT else "a second SIGTERM or a Ctrl-C"
        tqdm.write(f"{name} at step {step}: finishing episode {episode}, then a checkpoint and stop ({again} "
                   f"stops at once)", file=sys.stderr)
    return stop.asked


def _check_update(agent: DDPG, info: dict[str, float], step: int, folder: RunFolder) -> None:
    """After every update: its losses and Q, and the parameters it just stepped, are finite. The parameters
    in one fused norm pass and one sync (about 1.5% of a Hopper update); a sum of norms that overflows
    (weights past ~1e19) is told apart from a real NaN or inf by the exact check that names the network."""
    for key, name in (("critic_loss", "critic loss"), ("q", "Q value"), ("actor_loss", "actor loss")):
        if key in info and not math.isfinite(info[key]):  # actor_loss: only on updates that step the actor
            raise NumericalError(f"non-finite {name} at step {step} ({key}={info[key]}); "
                                 f"the last good checkpoint is kept in {folder}")
    stepped = [("critic", agent.critic)] + ([("actor", agent.actor)] if "actor_loss" in info else [])
    with torch.no_grad():
        if math.isfinite(torch.stack(torch._foreach_norm([p for _, m in stepped for p in m.parameters()])).sum()):
            return
    for name, module in stepped:
        if not all(torch.isfinite(p).all() for p in module.parameters()):
            raise NumericalError(f"non-finite {name} parameter at step {step}, after its update; "
                                 f"the last good checkpoint is kept in {folder}")


def _check_parameters(agent: DDPG, step: int) -> None:
    for name, module in (("actor", agent.actor), ("critic", agent.critic)):
        if not all(torch.isfinite(p).all() for p in module.parameters()):
            raise NumericalError(f"non-finite {name} parameter at step {step}")
