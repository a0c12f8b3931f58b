"""What the Hopper notebooks (02 DDPG, 03 TD3) share, so that they hold only text, calls and figures:
the env and rendering setup, loading the runs (or training a short budget when there are none), the
hyperparameter table, the collapse measurements and the video of the trained policy.

Environment variables, read here and nowhere else: ``HW4_ENV`` (default Hopper-v5), ``HW4_RESULTS``
(default the checkout's ``results/``), ``HW4_TRAIN_STEPS`` and ``HW4_TRAIN_SEEDS`` (train here instead
of loading; runs go to ``build/notebook-runs``).
"""

from __future__ import annotations

import contextlib
import inspect
import io
import os
import textwrap
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]  # the checkout
DEFAULT_STEPS = 20_000  # what a notebook trains when there are no runs: far too few for Hopper to learn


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


def setup() -> Setup:
    """The env (``HW4_ENV``) and, for a MuJoCo env, the offscreen rendering backend. MuJoCo binds its
    OpenGL backend when it is first imported, so call this before anything makes an env."""
    from . import render
    from .envs import is_mujoco

    started = time.perf_counter()
    env_id = os.environ.get("HW4_ENV", "").strip() or "Hopper-v5"
    mujoco, backend = is_mujoco(env_id), None
    if mujoco:
        try:
            backend = render.select_backend()
            print(f"offscreen rendering backend: {backend}")
        except render.RenderBackendError as err:
            print(f"no video in this notebook: {err}")
    else:
        print(f"{env_id} is not a MuJoCo env: no video")
    return Setup(env_id, env_id == "Hopper-v5", mujoco, backend, started)


def describe_env(env_id: str) -> None:
    """The spaces, the time limit and, for Hopper, the reward and the healthy ranges."""
    import gymnasium as gym

    env = gym.make(env_id)
    print("env:              ", env_id)
    print("observation space:", env.observation_space)
    print("action space:     ", env.action_space)
    print("truncation after: ", env.spec.max_episode_steps, "steps")
    if env_id == "Hopper-v5":
        hopper = env.unwrapped
        print(f"reward per step:   {hopper._healthy_reward} (healthy) + {hopper._forward_reward_weight} * x-velocity"
              f" - {hopper._ctrl_cost_weight} * ||a||^2")
        print("healthy ranges:    z", hopper._healthy_z_range, "angle", hopper._healthy_angle_range,
              "other states", hopper._healthy_state_range)
    env.close()


@dataclass
class Runs:
    runs: list           # the algorithm's runs of the env
    source: Path         # the folder they came from: results/, or build/notebook-runs when trained here
    others: list         # the other algorithm's runs in the same folder (for the comparisons)


def load_or_train(algo: str, env_id: str, other: str | None = None) -> Runs:
    """The runs of ``algo`` on ``env_id`` from ``HW4_RESULTS`` (default ``results/``); with none, or with
    ``HW4_TRAIN_STEPS`` set, ``HW4_TRAIN_SEEDS`` seeds (default 1) of the shipped defaults trained here for
    ``HW4_TRAIN_STEPS`` (default 20,000) steps. ``run_listing`` shows which runs it found."""
    from . import sweep, training
    from .config import TrainConfig
    from .runs import load_run, load_runs
    from .tables import count

    results = Path(os.environ.get("HW4_RESULTS", ROOT / "results"))
    here = ROOT / "build" / "notebook-runs"
    here = here if env_id == "Hopper-v5" else here / env_id.replace(":", "_").replace("/", "_")
    budget = os.environ.get("HW4_TRAIN_STEPS", "").strip()
    found = [] if budget else load_runs(results / algo)
    runs = [run for run in found if run.train_config.env_id == env_id]
    source = results if runs else here
    if runs:
        print(f"loaded {count(len(runs), 'run')} from {shown_path(results / algo)} ({env_id}; nothing is trained here)")
    else:
        if found:
            print(f"the runs in {shown_path(results / algo)} are of {found[0].train_config.env_id}, not {env_id}")
        if not budget:
            print(f"No runs of {env_id} in {shown_path(results / algo)}: produce them with `make train`,\n"
                  f"or set HW4_TRAIN_STEPS. Training {DEFAULT_STEPS:,} steps per seed\n"
                  "here instead, far too few for Hopper to learn.")
        steps, n_seeds = int(budget or DEFAULT_STEPS), int(os.environ.get("HW4_TRAIN_SEEDS", "1"))
        every = min(TrainConfig().eval_every, max(1, steps // 4))  # a short budget still gets a few evaluations
        train_config = TrainConfig(env_id=env_id, total_steps=steps, eval_every=every)
        agent_config = reported_config(algo, results)
        print(f"training {algo.upper()}: {count(n_seeds, 'seed')} x {steps:,} steps of {env_id}, "
              f"evaluation every {every:,} steps, into {shown_path(here / algo)}")
        if n_seeds == 1:  # in this process: no cluster to start for one run
            folders = [sweep.seed_dir(here / algo, 0)]
            training.train(agent_config, replace(train_config, seed=0), folders[0], overwrite=True, progress=False)
        else:  # the sweep's line per finished run names the checkout's absolute path: the table below says it
            with contextlib.redirect_stderr(io.StringIO()):
                folders = sweep.train_seeds(agent_config, train_config, list(range(n_seeds)), here / algo,
                                            workers=min(n_seeds, os.cpu_count() or 1), overwrite=True,
                                            progress=False)
        runs = [load_run(folder) for folder in folders]  # the wall times are in their metadata.json
    others = []
    if other is not None:
        others = [run for run in load_runs(source / other) if run.train_config.env_id == env_id]
        print(f"{other.upper()} runs for the comparisons: {len(others)} in {shown_path(source / other)}")
    return Runs(runs, source, others)


def run_listing(runs: list):
    """The run folders as a table: seed, status, steps trained, episodes and evaluations."""
    from .runs import trained_so_far
    from .tables import count, make_table

    listing = [[shown_path(run.run_dir), str(run.train_config.seed), run.metadata.get("status", "?"),
                f"{trained_so_far(run)[0]:,}/{run.train_config.total_steps:,}", f"{len(run.episodes['episode'])}",
                f"{len(run.evaluations['step'])}"] for run in runs]
    running = [run for run in runs if run.metadata.get("status") != "complete"]
    return make_table(["run folder", "seed", "status", "env steps", "training episodes", "evaluations"], listing,
                      caption="" if not running else f"{len(running)} of {count(len(runs), 'run')} "
                      f"{'is' if len(running) == 1 else 'are'} not complete: the "
                      "figures and tables show them as far as they got.")


def what_was_run(runs: list, name: str) -> str:
    """One sentence: how many seeds, how many steps, from which folder."""
    from .runs import trained_so_far
    from .tables import count

    ends = sorted({trained_so_far(run)[0] for run in runs})
    steps = f"{ends[0]:,}" if len(ends) == 1 else f"{ends[0]:,} to {ends[-1]:,}"
    seeds = sorted(run.train_config.seed for run in runs)
    span = f"seed {seeds[0]}" if len(seeds) == 1 else f"seeds {seeds[0]}-{seeds[-1]}"
    return (f"{name}: {count(len(runs), 'run')} ({span}) of {steps} env steps on {runs[0].train_config.env_id}, from "
            f"`{shown_path(Path(runs[0].run_dir).parent)}`, with the config below.")


def reported_config(algo: str, results: Path) -> Any:
    """The agent config of the runs the section reports (``results/<algo>``), so that a student who trains
    here gets the algorithm the text describes; the library's default where there are none. One line
    says where the two differ (TD3's exploring actor: the reported runs use the handout's)."""
    from .config import AGENT_CONFIGS, differences
    from .runs import load_runs

    default = AGENT_CONFIGS[algo]()
    reported = load_runs(results / algo)
    if not reported:
        print(f"no reported runs in {shown_path(results / algo)}: training the library's defaults")
        return default
    config = reported[0].agent_config
    changed = differences(default, config)
    if changed:
        print(f"training {algo.upper()} as {shown_path(results / algo)} was trained: "
              + ", ".join(f"{k}={new!r} (the library's default: {old!r})" for k, (old, new) in changed.items()))
    return config


def hyperparameters(runs: list, meanings: bool = True):
    """The first run's config with the handout's symbols (``tables.hyperparameter_table``), with a note
    when the runs do not share one config."""
    from .config import differences
    from .tables import hyperparameter_table

    first = runs[0]
    differ = sorted({name for run in runs[1:] for name in {**differences(first.agent_config, run.agent_config),
                                                            **differences(replace(first.train_config, seed=0),
                                                                          replace(run.train_config, seed=0))}})
    if differ:
        print(f"the {len(runs)} runs differ in {', '.join(differ)}; the table shows {first.run_dir.name}'s")
    return hyperparameter_table(first, meanings=meanings)


def spread(values: np.ndarray) -> str:
    """mean ± sample std over seeds, with the interval of the mean (``analysis.estimate``: the 95% CI with
    five seeds or more, the range with fewer)"""
    from .analysis import estimate

    if len(values) < 2:
        return f"{values.mean():.1f} (one seed)"
    e = estimate(values, np.mean)
    return f"{e.point:.1f} ± {values.std(ddof=1):.1f} ({e.kind} of the mean [{e.low:.1f}, {e.high:.1f}])"


def bracket(e: Any, digits: int = 1) -> str:
    """' [95% CI 1306.7, 2770.3]' or ' [range ...]' of an ``analysis.Estimate``; '' when it has no interval."""
    return f" [{e.kind} {e.low:.{digits}f}, {e.high:.{digits}f}]" if e.kind else ""


def probability_text(comparison: Any, score: str = "last three") -> str:
    """'P(A > B) = 0.56 [95% CI 0.28, 0.82]', and what it says: which side its interval puts ahead, or that
    the interval holds 0.5 (the runs do not tell the two apart); the point alone without an interval."""
    p = comparison.probability[score]
    ahead, behind = comparison.label.split(" over ", 1)  # analysis.summary's "X over Y"
    said = f"P({ahead} > {behind}) = {p.point:.2f}"
    if not p.kind:
        return f"{said} (no interval under five runs a side)"
    reading = (f"the interval lies above 0.5, so {ahead} is ahead" if p.low > 0.5
               else f"the interval lies below 0.5, so {behind} is ahead" if p.high < 0.5
               else "the interval holds 0.5, so these runs do not tell the two apart")
    return f"{said}{bracket(p, digits=2)}: {reading}"


def interval_text(values: np.ndarray, statistic_name: str = "IQM") -> str:
    """'IQM 2012.6 [95% CI 1306.7, 2770.3] over 10 seeds' (the range under five seeds)."""
    from .analysis import estimate, iqm
    from .tables import count

    e = estimate(values, iqm if statistic_name == "IQM" else np.mean)
    return f"{statistic_name} {e.point:.1f}{bracket(e)} over {count(len(values), 'seed')}"


def collapse(runs: list, rows: list[dict]) -> None:
    """The critics' bias per seed, and which seeds ended below half of their best evaluation."""
    from IPython.display import display

    from .rollout import value_bias
    from .tables import value_bias_table

    measured = value_bias(runs)
    display(value_bias_table(measured))
    if not any(r.states for r in measured):
        print(f"no critic bias here: every episode of {runs[0].train_config.env_id} measured was truncated within "
              "the 500 states left out after a time limit")
    best = {row["seed"]: row for row in rows[:-1] if row["best_return"] is not None}
    collapsed = [seed for seed, row in best.items() if row["final_return"] < 0.5 * row["best_return"]]
    print(f"seeds whose final evaluation is below half of their best: {len(collapsed)}/{len(best)} {collapsed}")
    for seed, row in best.items():
        print(f"  seed {seed}: best {row['best_return']:.1f} at step {row['best_step']:,}, "
              f"final {row['final_return']:.1f}")


def arms(runs: list, source: Path, at_step: int | None = None) -> list:
    """Every arm that the grids kept under ``source`` pair with the folder of ``runs`` (``grids.pairings``),
    against those runs seed by seed (``analysis.ablation``); none for runs trained here."""
    from . import analysis

    groups, pairs = analysis.load_groups(source)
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

    from . import render

    best = max((run for run in runs if len(run.evaluations["step"])),
               key=lambda run: run.evaluations["mean_return"][-1])
    last = best.evaluations
    film = [f"{best.algo.upper()} seed {best.train_config.seed}, the best final evaluation: "
            f"{last['mean_return'][-1]:.1f} at step {int(last['step'][-1]):,}; its first evaluation episode "
            f"returned {last['returns'][-1][0]:.1f}."]
    if best.metadata.get("status") != "complete":
        film.append(f"The run is still going: the video shows its last checkpoint "
                    f"(step {int(best.metadata.get('step', 0)):,}), not the weights of that evaluation.")
    if not setup.mujoco:
        print(f"no video: {setup.env_id} is not a MuJoCo env (hw4lib.render films MuJoCo envs)")
    elif setup.backend is None:
        print("no offscreen OpenGL backend here (the build log says why), so no video")
    display(Markdown(" ".join(film)))
    if not setup.mujoco or setup.backend is None:
        return None
    out = ROOT / "build" / "videos" / f"{best.algo}-seed{best.train_config.seed}.mp4"
    result = render.render_run(best.run_dir, out, width=size, height=size)[0]
    display(Markdown(f"The filmed episode, from the same start state: return {result['return']:.1f} over "
                     f"{result['length']} steps."))
    display(render.video_display(result))
    return result


RULE_T, RULE_PAIRS = 2.26, 10  # results/README.md: switch to the online actor iff the ten-pair paired t >= 2.26


def exploring_actor(reported: dict[str, list], source: Path, at_step: int = 300_000):
    """The pre-registered rule for each algorithm's exploring actor, as a table: the arm that explores with
    the online actor against the reported runs (the target actor), seed-paired on the last-three score at
    ``at_step``; the default switches to 'online' only if the paired t over ten pairs is at least 2.26.
    The last column is the actor the reported runs themselves explored with."""
    from .config import AGENT_CONFIGS
    from .tables import make_table

    rows = []
    for algo, runs in reported.items():
        online = [a for a in (arms(runs, source, at_step=at_step) if runs else [])
                  if a.changed.get("behavior_actor", (None, None))[1] == "online"]
        default = AGENT_CONFIGS[algo]().behavior_actor
        used = ", ".join(sorted({f"'{r.agent_config.behavior_actor}'" for r in runs})) or "–"
        if not online:
            rows.append([algo.upper(), "0", "–", "–", f"no arm here yet; default '{default}'", used])
            continue
        t = online[0].paired()
        if t.n < RULE_PAIRS:
            verdict = f"{t.n} of {RULE_PAIRS} pairs: the rule waits; default '{default}'"
        else:
            verdict = (f"t {'≥' if t.t >= RULE_T else '<'} {RULE_T}: "
                       + ("switch to 'online'" if t.t >= RULE_T else "stay 'target'") + f"; default '{default}'")
        rows.append([algo.upper(), str(t.n), f"{t.mean:+.1f} ± {t.std:.1f}", f"{t.t:.2f}", verdict, used])
    return make_table(["algorithm", "pairs", "online - target: mean ± std", "paired t", "rule and default",
                       "reported runs"], rows,
                      caption=f"Per seed, the mean of the last three evaluations up to step {at_step:,}, the arm "
                      "exploring with the online actor minus the run with the target actor.")
