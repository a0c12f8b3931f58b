"""What the Hopper notebooks (02 DDPG, 03 TD3) share, so that they hold only text, calls and figures:
the env and rendering setup, loading the runs (or training a budget of the student's own), the collapse
measurements, the arms beside the runs and the video of the trained policy. Every sentence that states a
fact of the runs shown is in ``sentences``.

Environment variables, read here and nowhere else: ``HW4_ENV`` (default Hopper-v5), ``HW4_RESULTS``
(default the checkout's ``results/``; ``make report RUNS=DIR`` sets it), ``HW4_TRAIN_STEPS``,
``HW4_TRAIN_SEEDS`` and ``HW4_LEARNING_STARTS`` (train here instead of loading, with the settings of
``sweeps/reported.toml``; see ``own_budget``) and ``HW4_BUILD`` (where those runs and the videos go: its
``notebook-runs/`` and ``videos/``; default the checkout's ``build/``; ``report --out-dir`` sets it).
"""

from __future__ import annotations

import contextlib
import inspect
import io
import os
import textwrap
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from . import analysis, grouping, render, sweep, training
from .analysis import RULE_PAIRS, RULE_T
from .config import AGENT_CONFIGS
from .envs import is_mujoco
from .errors import PROG, UsageError
from .grids import with_settings
from .protocol import ENV_ID, REPORTED, RESULTS, ROOT, TOTAL_STEPS, VALUE_BIAS_MARGIN
from .rollout import value_bias
from .runs import RunFolder, load_run, load_runs
from .tables import count, make_table, seeds_text, value_bias_table


PEER = "sb3-td3"  # the group of the peer's runs (benchmarks/peer_sb3_td3.py) beside the reported ones
WARMUP_SHARE = 5  # an own budget warms up for at most a fifth of its steps (own_budget), so it always updates


class Listing(str):
    """Python source for a notebook: a fenced code block in Jupyter, in the PDF a listing in the report's
    monospace font at \\small that wraps a line longer than the text width at a space (never inside an
    identifier), the continuation indented under it."""
    def _repr_markdown_(self) -> str:
        return f"```python\n{self}\n```"

    def _repr_latex_(self) -> str:
        # plain Verbatim: no command characters, so the code needs no escaping
        return ("\\begin{Verbatim}[fontsize=\\small, breaklines=true, breakanywhere=false, breakautoindent=true]\n"
                + str(self) + "\n\\end{Verbatim}")

    def _repr_pretty_(self, printer: Any, cycle: bool) -> None:
        printer.text(str(self))


def source_listing(*functions: Any) -> Listing:
    """The source of ``functions`` (methods included), dedented, one blank line between them."""
    return Listing("\n\n".join(textwrap.dedent(inspect.getsource(f)).rstrip() for f in functions))


def shown_path(path: str | Path, root: str | Path | None = None) -> str:
    """``path`` as a reader should see it: relative to the project checkout (``root``) when it lies inside
    it, else as given. The PDF and the executed notebooks never show where the checkout happens to be."""
    try:
        return Path(path).resolve().relative_to(Path(root or ROOT).resolve()).as_posix() or "."
    except ValueError:
        return str(path)


@dataclass(frozen=True)
class Setup:
    env_id: str
    hopper: bool         # Hopper-v5: the TD3 paper's reference points and the Hopper facts apply
    mujoco: bool         # a MuJoCo env, which hw4lib.render can film
    backend: str | None  # the offscreen GL backend; None: no video here
    started: float       # time.perf_counter() at setup

    def seconds(self) -> float:
        """Since setup: the notebook's execution time, for the build log."""
        return time.perf_counter() - self.started


def runs_env() -> str | None:
    """The env of the runs the sections would load (``HW4_RESULTS``, default ``results/``), read from their
    config.json alone (no env is made, so MuJoCo is not imported yet): Hopper-v5 where they hold it, else
    their one env; None for none or several. So ``make report RUNS=DIR`` shows DIR's env without ``HW4_ENV``."""
    if _env_int("HW4_TRAIN_STEPS", 1) is not None:  # training here: the env is HW4_ENV's or Hopper's
        return None
    envs = set()
    for algo in ("td3", "ddpg"):
        folder = results_folder() / algo
        for path in sorted(folder.iterdir()) if folder.is_dir() else ():
            with contextlib.suppress(UsageError):  # not a run folder: not a run to show
                envs.add(RunFolder(path).train_config().env_id)
    return ENV_ID if ENV_ID in envs else envs.pop() if len(envs) == 1 else None


def setup() -> Setup:
    """The env (``HW4_ENV``; unset: the env of the runs to show, ``runs_env``) and, for a MuJoCo env, the
    offscreen rendering backend. MuJoCo binds its OpenGL backend when it is first imported, so call this
    before anything makes an env."""
    started = time.perf_counter()
    env_id = os.environ.get("HW4_ENV", "").strip() or runs_env() or ENV_ID
    mujoco, backend = is_mujoco(env_id), None
    if mujoco:
        try:
            backend = render.select_backend()
            print(f"offscreen rendering backend: {backend}")
        except render.RenderBackendError as err:
            print(f"no video in this notebook: {err}")
    else:
        print(f"{env_id} is not a MuJoCo env: no video")
    return Setup(env_id, env_id == ENV_ID, mujoco, backend, started)


def _box(space: Any) -> str:
    """'11 real values, unbounded' or '3 values, each in [-1, 1]': a Box space in words, never its repr."""
    low, high = np.asarray(space.low, dtype=float).ravel(), np.asarray(space.high, dtype=float).ravel()
    n = f"{low.size} real {'value' if low.size == 1 else 'values'}"
    if np.all(np.isinf(low)) and np.all(np.isinf(high)):
        return f"{n}, unbounded"
    if np.all(low == low[0]) and np.all(high == high[0]):
        return f"{n}, each in [{low[0]:g}, {high[0]:g}]"
    return f"{n}, bounded coordinate by coordinate: " + ", ".join(f"[{a + 0:g}, {b + 0:g}]" for a, b in zip(low, high))


def environment_text(env_id: str) -> str:
    """Section 2.1 for the env the runs are of: its heading, what it is (from its spec; Hopper's own words
    only for Hopper) and how the loop stores its two endings."""
    env = gym.make(env_id)
    try:
        obs, act, limit = _box(env.observation_space), _box(env.action_space), env.spec.max_episode_steps
        n_obs, n_act = env.observation_space.shape[0], env.action_space.shape[0]
    finally:
        env.close()
    if env_id.startswith("Hopper-"):  # the spaces' sizes from the env, what they mean from Hopper's docs
        what = (f"`{env_id}` from Gymnasium (MuJoCo): {n_obs} real-valued observations (height, joint angles, "
                f"velocities), {n_act} torques, {act.split(', ', 1)[1]}, a reward per step of a healthy bonus plus "
                f"the forward velocity minus a control cost in $\\|a\\|^2$. An episode *terminates* when the hopper "
                f"falls (height, torso angle or a state out of range) and is *truncated* after {limit:,} steps; "
                f"printed below from the env itself.")
        why = "the hopper did not fall, time ran out"
    else:
        what = (f"`{env_id}` from Gymnasium, the env these runs are of: the observation is {obs}, the action "
                f"{act}; " + (f"an episode is *truncated* after {limit:,} steps" if limit else "no time limit")
                + "; printed below from the env itself.")
        why = "the episode did not end, time ran out"
    return (f"# 2.1 Environment: {env_id}\n\n{what}\n\nThe two endings are stored differently. On termination $s'$ "
            f"is terminal and the target is $y = r$. On truncation ({why}) the stored transition keeps its real "
            f"next observation with `terminated = False`, so the target still bootstraps, "
            f"$y = r + \\gamma Q(s', a'; \\phi_{{\\text{{tar}}}})$.")


def describe_env(env_id: str) -> None:
    """The spaces and the time limit in words and, for Hopper, the reward and the healthy ranges."""
    env = gym.make(env_id)
    print("env:              ", env_id)
    print("observation:      ", _box(env.observation_space))
    print("action:           ", _box(env.action_space))
    print("truncation after: ", f"{env.spec.max_episode_steps} steps" if env.spec.max_episode_steps else "none")
    if env_id == ENV_ID:
        hopper = env.unwrapped
        print(f"reward per step:   {hopper._healthy_reward} (healthy) + {hopper._forward_reward_weight} * x-velocity"
              f" - {hopper._ctrl_cost_weight} * ||a||^2")
        print("healthy ranges:    z", tuple(map(float, hopper._healthy_z_range)), "angle",
              tuple(map(float, hopper._healthy_angle_range)), "other states",
              tuple(map(float, hopper._healthy_state_range)))
    env.close()


@dataclass(frozen=True)
class OwnBudget:
    """What the notebooks train when ``HW4_TRAIN_STEPS`` is set (``own_budget``)."""
    steps: int            # HW4_TRAIN_STEPS
    seeds: int            # HW4_TRAIN_SEEDS, default 1
    learning_starts: int  # HW4_LEARNING_STARTS, default the reported warm-up or a fifth of the budget


def _env_int(name: str, low: int) -> int | None:

    text = os.environ.get(name, "").strip()
    if not text:
        return None
    try:
        value = int(text.replace("_", ""))
    except ValueError:
        value = None
    if value is None or value < low:
        raise UsageError(f"{name}={text!r}: expected an integer >= {low}")
    return value


def own_budget() -> OwnBudget | None:
    """The notebooks' budget switch, checked before anything trains (``report`` asks it first, so a bad one
    is one line): ``HW4_TRAIN_STEPS`` steps per seed, ``HW4_TRAIN_SEEDS`` seeds (default 1), a warm-up of
    ``HW4_LEARNING_STARTS`` steps, by default the reported runs' 10,000 or, when that is more than a fifth
    of the budget, a fifth of it (a 2,000-step budget warms up for 400 and then updates 1,600 times).
    None when ``HW4_TRAIN_STEPS`` is unset: the notebooks then train nothing."""
    steps = _env_int("HW4_TRAIN_STEPS", 1)
    if steps is None:
        return None
    seeds = _env_int("HW4_TRAIN_SEEDS", 1) or 1
    reported = min(arm.agent_config.learning_starts for arm in _reported_grid().arms)
    warmup = _env_int("HW4_LEARNING_STARTS", 0)
    warmup = min(reported, steps // WARMUP_SHARE) if warmup is None else warmup
    if steps <= warmup:
        raise UsageError(f"HW4_TRAIN_STEPS={steps} is not above HW4_LEARNING_STARTS={warmup}: every step would be "
                         f"warm-up and no update would run; give a larger HW4_TRAIN_STEPS or a smaller "
                         f"HW4_LEARNING_STARTS")
    return OwnBudget(steps, seeds, warmup)


def _reported_grid(**settings: Any):
    """``sweeps/reported.toml``, with ``settings`` replaced (``grids.with_settings``)."""
    return with_settings(REPORTED, **settings)


@dataclass
class Runs:
    runs: list           # the algorithm's runs of the env
    source: Path         # the folder they came from: results/, HW4_RESULTS, or build/notebook-runs when trained here
    others: list         # the other algorithm's runs in the same folder (for the comparisons)
    trained_here: bool = False

    def shown(self) -> list:
        """The runs of both algorithms that 2.2 and 2.3 show: trained here, the other algorithm's are trained by
        its own notebook (any in the folder now are an earlier build's)."""
        return self.runs + ([] if self.trained_here else self.others)


def runs_beside(found: Runs) -> dict[str, list]:
    """The groups 2.3 shows beside the reported runs, from their folder: each ablation arm paired with them
    (``grids.pairings``) and Stable-Baselines3's TD3; none for runs trained here."""
    if found.trained_here:
        return {}
    groups, pairs = grouping.load_groups(found.source)
    beside = {arm: groups[arm] for arm, reference in pairs if reference in ("ddpg", "td3") and arm in groups}
    return {**beside, **({PEER: groups[PEER]} if PEER in groups else {})}


def results_folder() -> Path:
    return Path(os.environ.get("HW4_RESULTS", "").strip() or RESULTS).resolve()


def build_folder() -> Path:
    """Where the notebooks write: the runs they train (``notebook-runs/``) and their videos (``videos/``)."""
    return Path(os.environ.get("HW4_BUILD", "").strip() or ROOT / "build").resolve()


def check_runs_folder(runs: Path, env_id: str | None = None) -> None:
    """Refuse, in one line naming what is missing and the command that makes it, a folder of runs that cannot make
    the handout's PDF: no runs at all, runs of one algorithm only (2.2 shows DDPG, 2.3 TD3), runs of more than
    one env (the PDF is about one), or (``env_id``: ``HW4_ENV``) none of the env asked for. Checked before any
    notebook runs, so nothing trains and nothing is written."""
    found = {algo: load_runs(runs / algo) for algo in ("ddpg", "td3")}  # the folders load_or_train reads
    where = shown_path(runs)
    if not any(found.values()):
        raise UsageError(f"{where}: no runs there (it needs {where}/td3/seed* and {where}/ddpg/seed*); make them "
                         f"with `make train RUNS={where}`")
    for algo, other in (("ddpg", "td3"), ("td3", "ddpg")):
        if not found[algo]:
            like, first = found[other][0].train_config, found[other][0]  # the other algorithm's protocol
            seeds = " ".join(str(s) for s in sorted({run.train_config.seed for run in found[other]}))
            raise UsageError(f"{where}: {other.upper()} runs but no {algo.upper()} runs (in {where}/{algo}), "
                             f"which the PDF's {'2.2' if algo == 'ddpg' else '2.3'} shows; make them with "
                             f"`{PROG} sweep sweeps/reported.toml --root {where} --only {algo} --env {like.env_id} "
                             f"--total-steps {like.total_steps} --seeds {seeds} --learning-starts "
                             f"{first.agent_config.learning_starts} --eval-every {like.eval_every} --eval-episodes "
                             f"{like.eval_episodes}`")
    envs: dict[str, list[str]] = {}
    for run in found["ddpg"] + found["td3"]:
        envs.setdefault(run.train_config.env_id, []).append(f"{run.algo}/{run.run_dir.name}")
    if len(envs) > 1:
        which = "; ".join(f"{env}: {', '.join(names)}" for env, names in envs.items())
        raise UsageError(f"{where}: runs of {len(envs)} envs ({which}); the PDF shows one env: give each "
                         "env's runs a folder of its own")
    if env_id and env_id not in envs:
        raise UsageError(missing_runs(runs, "td3", env_id, found["td3"]) + f" (HW4_ENV={env_id})")


def missing_runs(results: Path, algo: str, env_id: str, found: list) -> str:
    """Why there is nothing of ``algo`` on ``env_id`` to show, and the two ways to get it, in one line."""
    what = f"runs of {found[0].train_config.env_id}, not {env_id}," if found else f"no runs of {env_id}"
    make = ("make train RUNS=runs" if env_id == ENV_ID else
            f"{PROG} sweep sweeps/reported.toml --root runs --env {env_id}")
    return (f"{shown_path(results / algo)} holds {what} and HW4_TRAIN_STEPS is unset: make them with `{make}` and "
            f"show them with `make report RUNS=runs`, or set HW4_TRAIN_STEPS=<steps> to train some here")


def load_or_train(algo: str, env_id: str, other: str | None = None) -> Runs:
    """The runs of ``algo`` on ``env_id`` from ``HW4_RESULTS`` (default ``results/``), or with ``HW4_TRAIN_STEPS``
    set the reported group's settings (``sweeps/reported.toml``) trained here on the budget of ``own_budget``;
    neither: a ``UsageError`` saying how to get them. ``run_listing`` shows which runs it found."""
    results = results_folder()
    here = build_folder() / "notebook-runs"
    here = here if env_id == ENV_ID else here / env_id.replace(":", "_").replace("/", "_")
    budget = own_budget()
    found = [] if budget else load_runs(results / algo)
    runs = [run for run in found if run.train_config.env_id == env_id]
    source = results if runs else here
    if runs:
        print(f"loaded {count(len(runs), 'run')} from {shown_path(results / algo)} ({env_id}; nothing is trained here)")
    elif budget is None:  # the notebooks train only what HW4_TRAIN_STEPS asks for
        raise UsageError(missing_runs(results, algo, env_id, found))
    else:
        every = min(_reported_grid().train_config.eval_every, max(1, budget.steps // 4))  # a few evaluations
        grid = _reported_grid(root=here, env=env_id, total_steps=budget.steps, seeds=range(budget.seeds),
                              train={"eval_every": every}, overrides={"learning_starts": budget.learning_starts})
        arm = next(arm for arm in grid.arms if arm.name == algo)
        print(f"training {algo.upper()}: {count(budget.seeds, 'seed')} x {budget.steps:,} steps of {env_id} "
              f"({budget.learning_starts:,} of warm-up), evaluation every {every:,} steps, with the settings of "
              f"{shown_path(REPORTED)}, into {shown_path(here / algo)}")
        if budget.seeds == 1:  # in this process: no cluster to start for one run
            folders = [sweep.seed_dir(here / algo, 0)]
            training.train(arm.agent_config, grid.train_config, folders[0], overwrite=True, progress=False)
        else:  # the sweep's line per finished run names the checkout's absolute path: the table below says it
            with contextlib.redirect_stderr(io.StringIO()):
                folders = sweep.train_seeds(arm.agent_config, grid.train_config, list(grid.seeds), here / algo,
                                            workers=min(budget.seeds, os.cpu_count() or 1), overwrite=True,
                                            progress=False)
        runs = [load_run(folder) for folder in folders]  # the wall times are in their metadata.json
    others = []
    if other is not None:
        others = [run for run in load_runs(source / other) if run.train_config.env_id == env_id]
        print(f"{other.upper()} runs for the comparisons: {len(others)} in {shown_path(source / other)}")
    return Runs(runs, source, others, trained_here=source == here)


def collapse(runs: list, table: analysis.ResultsTable) -> None:
    """The critics' bias per seed, and which seeds ended below half of their best evaluation."""
    from IPython.display import display

    measured = value_bias(runs)
    display(value_bias_table(measured))
    if not any(r.states for r in measured):
        print(f"no critic bias here: every episode of {runs[0].train_config.env_id} measured was truncated within "
              f"the {VALUE_BIAS_MARGIN} states left out after a time limit")
    best = {row["seed"]: row for row in table.seeds if row["best_return"] is not None}
    positive = [seed for seed, row in best.items() if row["best_return"] > 0]  # "half of a best" needs best > 0
    collapsed = [seed for seed in positive if best[seed]["final_return"] < 0.5 * best[seed]["best_return"]]
    print(f"seeds whose final evaluation is below half of their best: {len(collapsed)} of {len(positive)}"
          + (f" ({seeds_text(collapsed)})" if collapsed else "")
          + ("" if len(positive) == len(best) else f" with a positive best, of {len(best)}"))
    for seed, row in best.items():
        print(f"  seed {seed}: best {row['best_return']:.1f} at step {row['best_step']:,}, "
              f"final {row['final_return']:.1f}")


def arms(runs: list, source: Path, at_step: int | None = None) -> list:
    """Every arm that the grids kept under ``source`` pair with the folder of ``runs`` (``grids.pairings``),
    against those runs seed by seed (``analysis.ablation``); none for runs trained here."""
    groups, pairs = grouping.load_groups(source)
    reference = Path(runs[0].run_dir).parent.resolve()
    found = []
    for arm, name in pairs:
        if name in groups and Path(groups[name][0].run_dir).parent.resolve() == reference:
            if (ablation := analysis.ablation(arm, groups[arm], runs, at_step, name)) is not None:
                found.append(ablation)
    return found


def film_best(runs: list, setup: Setup, size: int = 360) -> dict | None:
    """The video of the seed with the best final evaluation, from its first evaluation start state (so the
    filmed return is its last evaluation's first episode), with a line saying which run and weights it is.
    Returns ``render_run``'s result (None without a video)."""
    from IPython.display import Markdown, display


    best = max((run for run in runs if len(run.evaluations["step"])),
               key=lambda run: run.evaluations["mean_return"][-1])
    last = best.evaluations
    film = [f"{best.algo.upper()} seed {best.train_config.seed}, the best final evaluation: "
            f"{last['mean_return'][-1]:.1f} at step {int(last['step'][-1]):,}; its first evaluation episode "
            f"returned {last['returns'][-1][0]:.1f}."]
    if best.status != "complete" and setup.mujoco and setup.backend is not None:  # only beside a video
        film.append(f"The run is {'still training' if best.status == 'running' else 'stopped, not complete'}: the "
                    f"video shows its last checkpoint (step {int(best.metadata.get('step', 0)):,}), not the weights "
                    f"of that evaluation.")
    if not setup.mujoco:
        print(f"no video: {setup.env_id} is not a MuJoCo env (hw4lib.render films MuJoCo envs)")
    elif setup.backend is None:
        print("no offscreen OpenGL backend here (the build log says why), so no video")
    display(Markdown(" ".join(film)))
    if not setup.mujoco or setup.backend is None:
        return None
    out = build_folder() / "videos" / f"{best.algo}-seed{best.train_config.seed}.mp4"
    result = render.render_run(best.run_dir, out, width=size, height=size)[0]
    display(Markdown(f"The filmed episode, from the same start state: return {result['return']:.1f} over "
                     f"{result['length']} steps."))
    display(render.video_display(result))
    return result


def exploring_actor(reported: dict[str, list], source: Path, at_step: int = TOTAL_STEPS):
    """The pre-registered rule for each algorithm's exploring actor, as a table: the arm that explores with
    the online actor against the reported runs (the target actor), seed-paired on the last-three score at
    ``at_step``; the default switches to 'online' only if the paired t over ``RULE_PAIRS`` pairs is at least
    ``RULE_T`` (``analysis``: t at 0.975 for nine degrees of freedom, 2.26).
    The last column is the actor the reported runs themselves explored with. None when no algorithm has
    such an arm beside its runs (own runs: the section is left out)."""
    rows = []
    for algo, runs in reported.items():
        online = [a for a in (arms(runs, source, at_step=at_step) if runs else [])
                  if a.changed.get("behavior_actor", (None, None))[1] == "online"]
        default = AGENT_CONFIGS[algo]().behavior_actor
        used = ", ".join(sorted({f"'{r.agent_config.behavior_actor}'" for r in runs})) or "–"
        if not online:  # no arm beside these runs: nothing to say about the rule here
            continue
        t = online[0].paired()
        if t.n < RULE_PAIRS:
            verdict = f"{t.n} of {RULE_PAIRS} pairs: the rule waits; default '{default}'"
        else:
            verdict = (f"t {'≥' if t.t >= RULE_T else '<'} {RULE_T}: "
                       + ("switch to 'online'" if t.t >= RULE_T else "stay 'target'") + f"; default '{default}'")
        rows.append([algo.upper(), str(t.n), f"{t.mean:+.1f} ± {t.std:.1f}", f"{t.t:.2f}", verdict, used])
    if not rows:
        return None
    return make_table(["algorithm", "pairs", "online - target: mean ± std", "paired t", "rule and default",
                       "reported runs"], rows,
                      caption=f"Per seed, the mean of the last three evaluations up to step {at_step:,}, the arm "
                      "exploring with the online actor minus the run with the target actor.")


def peer_groups(runs: list, source: Path, step: int) -> dict[str, list]:
    """Our TD3 (the runs shown, and the online-actor arm) and Stable-Baselines3's as they stood at ``step``,
    from the groups beside ``runs`` in ``source``; a group with no run there left out."""
    here = grouping.load_groups(source)[0]
    peer = {"TD3, target actor": runs, "TD3, online actor": here.get("td3-online", []),
            "SB3 TD3": here.get(PEER, [])}
    peer = {name: analysis.runs_at(group, step) for name, group in peer.items()}  # as they stood there
    return {name: group for name, group in peer.items() if group}


def peer_settings(recorded: dict) -> dict:
    """A peer run's recorded settings (its config.json's ``peer`` section) but its seed: what its runs share."""
    return {**recorded, "arguments": {k: v for k, v in recorded.get("arguments", {}).items() if k != "seed"}}


def ablations_compared(runs: list, source: Path, steps: tuple[int, ...]) -> list[analysis.Ablation]:
    """Every arm beside ``runs`` against them at each of ``steps`` it reached; an arm that reached none of them
    (still training, or a short run) at the steps all its seeds reached."""
    compared = [a for step in steps for a in arms(runs, source, at_step=step)]
    names = {a.name for a in compared}
    return compared + [a for a in arms(runs, source) if a.name not in names]


# the looks at the exploring-actor pairs, in the order they were taken: (seeds 0..n-1, whether a rule was set
# before the look: then the online actor needed the two-sided 95% critical t of n pairs); results/README.md
EXPLORING_ACTOR_LOOKS = ((3, False), (5, True), (RULE_PAIRS, True))


def exploring_actor_looks(runs: list, source: Path, at_step: int) -> list[list[str]]:
    """One table row per look at the ``td3-online`` pairs at ``at_step`` (seeds, n, the rule, the paired
    difference, t, p, the decision), and seeds 5 on alone, the ten-pair rule's clean test; none without
    the arm."""
    online = [a for a in arms(runs, source, at_step=at_step) if a.name == "td3-online"]
    if not online:
        return []
    reference, arm = online[0].scores()
    seeds = np.array(online[0].seeds)
    looks = [(f"0-{n - 1}", seeds < n, round(analysis.critical_t(n), 2) if ruled else None)  # as registered
             for n, ruled in EXPLORING_ACTOR_LOOKS if (seeds < n).sum() == n]
    if (seeds >= 5).sum() > 1:
        looks.append((f"5-{seeds.max()} alone", seeds >= 5, None))
    rows = []
    for label, keep, rule in looks:
        t = analysis.paired_t(arm[keep], reference[keep])
        decision = "none" if rule is None else "online" if t.t >= rule else "target"  # t ≥ rule > 0: positive
        rows.append([label, str(t.n), "no rule" if rule is None else str(rule),
                     f"{t.mean:+.1f} ± {t.std:.1f}", f"{t.t:.2f}", f"{t.p:.3f}", decision])
    return rows

