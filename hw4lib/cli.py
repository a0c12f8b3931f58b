"""Command line: python -m hw4lib {train, sweep, resume, evaluate, render, summary, report} ...

Every config field has a flag named after it with dashes (``batch_size`` ->
``--batch-size``); ``--help`` on each command lists them with their defaults.
Bad input gets one line on stderr and exit status 2, with nothing written.
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import sys
import threading
import typing
from dataclasses import replace
from pathlib import Path

import numpy as np

from . import analysis, envs, grouping, plotting, protocol, render, rollout, runs, sweep, tables, training
from . import bundle, report  # build tooling: not in the single-file .py, where no `report` verb reaches them
from .config import AGENT_CONFIGS, DEVICES, DDPGConfig, TD3Config, TrainConfig, field_help
from .curves import TENSORBOARD
from .errors import PROG, STANDALONE, UsageError, UserFacingError

EXIT_USAGE = 2
FLAG_ALIASES = {"env_id": ("--env",)}
LOCAL_WORKERS = 2  # worker processes of the local backend where --workers is not given (sweep.connect's too)
SWEEP_TRAIN_FLAGS = ("eval_every", "eval_episodes")  # sweep's flags that replace the file's [train] settings


def _flag(name: str) -> str:
    """The flag of a config field or setting: ``batch_size`` -> ``--batch-size``."""
    return "--" + name.replace("_", "-")


def _flag_type(cls: type, name: str):
    hint = typing.get_type_hints(cls)[name]
    origin = typing.get_origin(hint)
    if origin is typing.Literal:
        return str, {"choices": list(typing.get_args(hint))}
    if origin is tuple:
        return int, {"nargs": "+"}
    if hint is bool:  # --flag true|false: a default of True must be switchable off
        return _boolean, {"metavar": "{true,false}"}
    return hint, {}


def _boolean(text: str) -> bool:
    if text.lower() not in ("true", "false", "1", "0", "yes", "no"):
        raise argparse.ArgumentTypeError(f"expected true or false, got {text!r}")
    return text.lower() in ("true", "1", "yes")


def _add_config_flags(parser: argparse.ArgumentParser, cls: type, skip: tuple[str, ...] = ()) -> None:
    group = parser.add_argument_group(cls.__name__, cls.__doc__)
    ddpg = {name: default for name, (default, _) in field_help(DDPGConfig).items()} if cls is TD3Config else {}
    for name, (default, help_text) in field_help(cls).items():
        if name in skip:
            continue
        kind, extra = _flag_type(cls, name)
        shown = " ".join(map(str, default)) if isinstance(default, tuple) else default
        if name in ddpg and ddpg[name] != default:  # one flag, two algorithms' defaults
            shown = f"{shown} for TD3, {ddpg[name]} for DDPG"
        group.add_argument(_flag(name), *FLAG_ALIASES.get(name, ()), dest=name, type=kind, default=None,
                           help=f"{help_text} (default: {shown})", **extra)


def _overrides(args: argparse.Namespace, cls: type) -> dict:
    return {name: getattr(args, name) for name in field_help(cls)
            if getattr(args, name, None) is not None}


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors: ``error: <what> (see <prog> --help)``, exit status 2."""

    def error(self, message: str) -> typing.NoReturn:
        self.exit(EXIT_USAGE, f"error: {message} (see {self.prog} --help)\n")


# ---- the options several commands share, each defined once ---------------------------------------
def _add_tensorboard_flag(parser: argparse._ActionsContainer) -> None:
    parser.add_argument("--tensorboard", choices=list(TENSORBOARD), default="auto",
                        help="write the training curves as TensorBoard event files into each run folder's events/ "
                             "(tensorboard --logdir runs shows them live): auto, where the tensorboard package is "
                             "installed; on, refused without it; off (default: auto)")


def _add_progress_flag(parser: argparse._ActionsContainer, help_text: str = "no progress bar") -> None:
    parser.add_argument("--no-progress", action="store_true", help=help_text)


def _add_workers_flag(parser: argparse._ActionsContainer, what: str, default: int | None) -> None:
    """``default`` None (sweep): the local backend's own, so that --workers with a scheduler can be refused."""
    parser.add_argument("--workers", type=int, default=default, help=f"{what} (default: {LOCAL_WORKERS})")


def _add_seeds_flag(parser: argparse._ActionsContainer, help_text: str) -> None:
    parser.add_argument("--seeds", type=int, nargs="+", default=None, help=help_text)


def _add_total_steps_flag(parser: argparse._ActionsContainer, help_text: str) -> None:
    parser.add_argument("--total-steps", type=int, default=None, help=help_text)


def _add_run_dir(parser: argparse._ActionsContainer) -> None:
    parser.add_argument("run_dir", type=Path)


def _add_episode_flags(parser: argparse._ActionsContainer, what: str, default: int, so: str) -> None:
    """--episodes and --seed of a rollout of a trained run; ``so``: what the run's own start states give."""
    parser.add_argument("--episodes", type=int, default=default, help=f"episodes to {what} (default: {default})")
    parser.add_argument("--seed", type=int, default=None,
                        help="seed of the first episode's start state, then seed+1, ... (default: the run's own "
                             f"evaluation start states, so {so})")


def _add_file_settings(parser: argparse.ArgumentParser) -> None:
    """sweep's flags that replace the sweep file's own settings, in a group of their own."""
    own = parser.add_argument_group(
        "the file's settings, replaced", "Train the file's arms with other settings, e.g. your own runs of the "
        "reported groups: sweep sweeps/reported.toml --root my-runs --total-steps 100000 --seeds 0 1 2. The copy "
        "kept in each arm's folder records the settings the runs were trained with.")
    own.add_argument("--root", type=Path, default=None,
                     help="the folder the arms' folders go under, relative to the working folder")
    own.add_argument("--env", dest="env_id", default=None, help="gymnasium env id, for every run")
    _add_total_steps_flag(own, "env steps per run")
    _add_seeds_flag(own, "the seeds, each a run of every arm")
    for name, help_text in (("eval_every", "evaluate every this many env steps"),
                            ("eval_episodes", "episodes per evaluation"),
                            ("learning_starts", "uniform-random warm-up steps before the first update, for every arm")):
        own.add_argument(_flag(name), type=int, default=None, help=help_text)


# ---- one builder a command -----------------------------------------------------------------------
def _add_train(sub) -> None:
    p = sub.add_parser("train", help="train DDPG or TD3 into a run folder",
                       description="Train DDPG (handout Algorithm 1) or TD3 (Algorithm 2) into a new run folder. "
                                   "Agent flags default to the algorithm's config defaults. Ctrl-C or SIGTERM "
                                   "(kill, timeout, a batch scheduler) stops at the end of the episode with a "
                                   "checkpoint that 'resume' continues from exactly, exit status 130 or 143; "
                                   "a second one stops at once.")
    p.add_argument("--algo", choices=list(AGENT_CONFIGS), default="td3", help="algorithm (default: td3)")
    p.add_argument("--run-dir", type=Path, default=None,
                   help="run folder to create (default: runs/<algo>-<env>-seed<seed>)")
    p.add_argument("--overwrite", action="store_true", help="replace the run already in --run-dir")
    _add_progress_flag(p)
    _add_seeds_flag(p, "train several seeds, each into <run-dir>/seed<S> (replaces --seed): a one-arm sweep on "
                       "the local backend")
    _add_workers_flag(p, "parallel processes for --seeds", default=LOCAL_WORKERS)
    p.add_argument("--resume", action="store_true",
                   help="with --seeds: continue seeds that have a checkpoint, keep finished ones, start the rest")
    _add_tensorboard_flag(p)
    _add_config_flags(p, TrainConfig)
    _add_config_flags(p, TD3Config)  # TD3Config holds every DDPGConfig field too


def _add_sweep(sub) -> None:
    p = sub.add_parser("sweep", help="train a grid of arms x seeds from a sweep file, on this machine or a cluster",
                       description="Train every run of a sweep file (see sweeps/ and docs/cluster.md) that is "
                                   "not finished yet: finished runs are left untouched, stopped "
                                   "ones continue from their last checkpoint, so the same command resumes a "
                                   "sweep after any stop.")
    p.add_argument("file", type=Path, help="the sweep file (TOML)")
    p.add_argument("--backend", "--cluster-backend", dest="backend", choices=list(sweep.SWEEP_BACKENDS),
                   default="local", help="local: worker processes on this machine (127.0.0.1); dask: the workers "
                                         "of a running 'dask scheduler' (default: local)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="address of the running scheduler, with --backend dask (e.g. tcp://10.0.0.5:8786)")
    _add_workers_flag(p, "worker processes of the local backend, one run each at a time", default=None)
    p.add_argument("--status", action="store_true",
                   help="print each run's state from its folder and exit (needs no scheduler)")
    p.add_argument("--only", nargs="+", default=(), metavar="ARM[:SEED]",
                   help="train only these cells of the grid (an arm, or one seed of it)")
    p.add_argument("--device", choices=list(DEVICES), default=None,
                   help="where the runs train, in place of the file's [train] device (default: cpu)")
    _add_progress_flag(p, "no progress bars; a line as each run finishes")
    _add_tensorboard_flag(p)
    _add_file_settings(p)


def _add_resume(sub) -> None:
    p = sub.add_parser("resume", help="continue a stopped run to its total steps",
                       description="Continue a stopped run from its last checkpoint; the result is identical "
                                   "to a run that was never stopped.")
    _add_run_dir(p)
    _add_total_steps_flag(p, "extend the run to this many env steps (identical to a run started with this budget)")
    p.add_argument("--flush-denormals", type=_boolean, default=None, metavar="{true,false}",
                   help="switch subnormal flushing for the rest of an unfinished run (default: the run's own)")
    _add_progress_flag(p)
    _add_tensorboard_flag(p)


def _add_evaluate(sub) -> None:
    p = sub.add_parser("evaluate", help="deterministic returns of a trained run",
                       description="Roll out μ(s; θ) without exploration noise and print mean ± std return.")
    _add_run_dir(p)
    _add_episode_flags(p, "run", 10, so="the numbers match its recorded evaluations")


def _add_render(sub) -> None:
    p = sub.add_parser("render", help="write an mp4 and a filmstrip PNG of a trained run",
                       description="Roll out a trained agent offscreen (EGL or OSMesa) and write an h264 mp4 "
                                   "plus a filmstrip PNG beside it.")
    _add_run_dir(p)
    p.add_argument("--out", type=Path, default=Path("hopper.mp4"), help="mp4 path (default: hopper.mp4)")
    _add_episode_flags(p, "record", 1, so="the first episode is its last evaluation's first")
    p.add_argument("--width", type=int, default=480, help="frame width in pixels (default: 480)")
    p.add_argument("--height", type=int, default=480, help="frame height in pixels (default: 480)")
    p.add_argument("--fps", type=float, default=25.0,
                   help="video frames per second, rounded so the video plays in real time: one frame every "
                        "round(1 / (fps dt)) env steps (default: 25, every 5th step of Hopper)")
    p.add_argument("--backend", "--gl-backend", dest="backend", choices=list(render.BACKENDS), default=None,
                   help="OpenGL backend (default: MUJOCO_GL if set, else EGL, then OSMesa)")
    p.add_argument("--quality", action="store_true",
                   help="shadows, reflections and multisampling on (several times slower on a CPU)")


SUMMARY_DESCRIPTION = (
    "Print the per-seed results table of every group of runs under <root> (each folder of seed runs, peers/ "
    "included) as markdown, each arm against its reference seed by seed (the pairings its kept sweep grid "
    "declares), the interval estimates and the probabilities of improvement, and draw the comparison figure "
    "under build/ (the README's numbers come from here). Run folders lying directly under <root> (runs/td3-s0, "
    "runs/td3-s1, runs/ddpg-s0) are grouped by algorithm, env and settings (seed, budget, device, threads, "
    "checkpoint interval and denormal flushing aside), one run per seed: a group is named after its folders' "
    "names without the seed part (td3-s0, td3-s1: td3; seed0, seed1: <root>'s name), else <algo>-<env>, with "
    "-2, -3, ... where the name is taken; a run with a seed its group has already starts a second group of those "
    "settings; a run whose settings no other run shares is a group of one. The summary opens with one line per "
    "such group naming its folders. Nothing is written under <root>.")


def _add_summary(sub) -> None:
    p = sub.add_parser("summary", help="tables and figures of a results folder", description=SUMMARY_DESCRIPTION)
    p.add_argument("root", type=Path, nargs="?", default=Path("results"),
                   help="the folder of runs: run folders, folders of seed runs, arms (default: results)")
    p.add_argument("--figure", type=Path, default=None,
                   help="PNG to write; the performance profile goes beside it (default: build/summary/<root>.png)")
    p.add_argument("--threshold", type=float, default=None,
                   help=f"return to reach (default: the handout's {protocol.GOAL:g} beside {protocol.ENV_ID} runs, "
                        "none beside another env's)")
    p.add_argument("--at-step", type=int, default=None, metavar="STEP",
                   help="per-seed tables of the runs as they stood at this env step, and every estimate there on "
                        "the runs that reached it (default: the runs' end, each arm at the steps all its seeds "
                        "reached); the figure is unchanged")
    p.add_argument("--versus", nargs="+", default=None, metavar="X:Y",
                   help="the groups to compare as P(X > Y) (default: every pair of the groups that are not arms)")
    p.add_argument("--groups", nargs="+", default=None, metavar="NAME",
                   help="only these groups (folder names: td3, ddpg, td3-online, sb3-td3, ...); the figures draw "
                        "every one of them, arms too (default: every group; the figures leave arms out)")


def _add_report(sub) -> None:
    p = sub.add_parser("report", help="build the submission: the PDF and the single .py",
                       description="Execute every notebook headless, join them in handout order behind a title "
                                   "page with the statements from report.toml, and write build/hw4_report.pdf "
                                   "and build/hw4_submission.py.")
    p.add_argument("--out-dir", type=Path, default=Path("build"), help="output folder (default: build)")
    p.add_argument("--settings", type=Path, default=Path("report.toml"),
                   help="the student's statements (default: report.toml)")
    p.add_argument("--show-code", action="store_true", help="show code cells in the PDF (default: hidden)")
    p.add_argument("--no-execute", action="store_true",
                   help="reuse notebooks already executed into <out-dir>/executed")
    p.add_argument("--code-only", action="store_true", help="only write the single-file .py")
    p.add_argument("--runs", type=Path, default=None, metavar="DIR",
                   help="build the Hopper sections from your own runs in DIR (its td3/ and ddpg/ folders, as "
                        "`make train RUNS=DIR` makes them) instead of the committed reference runs in results/")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog=PROG, description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)
    for add in (_add_train, _add_sweep, _add_resume, _add_evaluate, _add_render, _add_summary):
        add(sub)
    if not STANDALONE:  # the single-file .py has no `report` (the last verb): the PDF needs the notebooks
        _add_report(sub)
    return parser


# ---- summary -------------------------------------------------------------------------------------
def _summary(args: argparse.Namespace) -> None:
    import matplotlib  # on first use, as plotting's: 0.1 s that the other verbs need not pay

    matplotlib.use("Agg")  # a script, not a notebook: no display needed
    if args.at_step is not None and args.at_step <= 0:
        raise UsageError(f"--at-step must be a positive number of env steps, got {args.at_step}")
    found = grouping.find_groups(args.root)
    groups, pairs = _chosen_groups(args, found.groups, found.pairs)
    arms = {arm for arm, _ in pairs}
    drawn = list(groups) if args.groups else [name for name in groups if name not in arms]
    if args.versus is None:  # every pair of the groups that are not arms, in reverse name order
        names = sorted((n for n in groups if n not in arms), reverse=True)
        versus = [(x, y) for i, x in enumerate(names) for y in names[i + 1:]]
    else:
        versus = [_pair(text, groups) for text in args.versus]
    _print_groupings(args.root, [group for group in found.by_settings if group.name in groups])
    _print_tables(args, groups, analysis.summary(groups, pairs, versus, step=args.at_step))
    _draw_figures(args, groups, drawn)


def _chosen_groups(args: argparse.Namespace, groups: dict, pairs: list) -> tuple[dict, list]:
    """The groups under --root that --groups names (every one without it), checked against --at-step, and the
    pairings of arm and reference among them."""
    if not groups:
        raise UsageError(f"no run folders under {args.root} (run folders, a folder of seed runs, or a sweep "
                         "grid's arms)")
    for run in (run for group_runs in groups.values() for run in group_runs if len(run.evaluations["step"])):
        if args.at_step is not None and args.at_step < run.evaluations["step"][0]:
            raise UsageError(f"--at-step {args.at_step:,} is before the first evaluation of {run.run_dir} "
                             f"(step {int(run.evaluations['step'][0]):,})")
    if not args.groups:
        return groups, pairs
    unknown = [name for name in args.groups if name not in groups]
    if unknown:
        raise UsageError(f"--groups: no group {', '.join(unknown)} under {args.root}; its groups: "
                         f"{', '.join(groups)}")
    groups = {name: groups[name] for name in args.groups}
    return groups, [(arm, reference) for arm, reference in pairs if arm in groups and reference in groups]


def _pair(text: str, groups: dict) -> tuple[str, str]:
    x, sep, y = text.partition(":")
    if not sep or x not in groups or y not in groups:
        raise UsageError(f"--versus {text}: expected X:Y, two of the groups {', '.join(groups)}")
    return x, y


def _print_groupings(root: Path, by_settings: list) -> None:
    """The opening lines: the groups made of run folders lying directly under ``root``, each with its folders."""
    if not by_settings:
        return
    print(f"Run folders under {root} grouped by algorithm, env and settings (seed and budget aside):\n")
    for group in by_settings:
        run = group.runs[0]
        print(f"- {group.name} ({run.algo}, {run.train_config.env_id}, {tables.count(len(group.runs), 'run')}): "
              f"{', '.join(group.folders)}" + (f"; {group.note}" if group.note else ""))
    print()


def _print_tables(args: argparse.Namespace, groups: dict, result) -> None:
    """Each group's per-seed table, the ablations, the interval estimates and the probabilities of improvement."""
    for name, group_runs in groups.items():  # at the step of the group's interval estimates
        step = analysis.group_step(group_runs, args.at_step)
        threshold = protocol.goal_for(group_runs[0].train_config.env_id) if args.threshold is None else args.threshold
        print(f"### {name} ({tables.count(len(group_runs), 'seed')}, at step {step:,})\n")
        print(f"{tables.display_table(analysis.results_table(group_runs, threshold=threshold, step=step))}\n")
    for ablation in result.ablations:
        print(f"{tables.ablation_table(ablation)}\n")
    where = f"at step {args.at_step:,}" if args.at_step else "each group at its longest run's steps, each arm at " \
        "the steps all its seeds reached"
    print(f"### Interval estimates over runs ({where}; runs short of it left out)\n")
    print(f"{tables.interval_table(result.estimates)}\n")
    if result.comparisons:
        print(f"### Probability of improvement ({where})\n")
        print(f"{tables.improvement_table(result.comparisons)}\n")


def _draw_figures(args: argparse.Namespace, groups: dict, drawn: list[str]) -> None:
    """The comparison figure of the ``drawn`` groups, and their performance profile beside it."""
    figure = args.figure or Path("build") / "summary" / f"{args.root.resolve().name}.png"
    figure.parent.mkdir(parents=True, exist_ok=True)
    plotting.compare_algorithms({name: groups[name] for name in drawn}).savefig(figure, dpi=110)
    print(f"figure: {figure}")
    profile = figure.with_name(f"{figure.stem}_profile{figure.suffix}")
    # one budget for every group, so that no group's final evaluation is taken further on than another's
    step = args.at_step or min(max(runs.trained_so_far(run).steps for run in groups[name]) for name in drawn)
    finals = {name: values for name in drawn if len(values := analysis.run_scores(groups[name], step)[0])}
    if finals:
        plotting.plot_performance_profile(finals, score=f"final evaluation return at step {step:,}").figure.savefig(
            profile, dpi=110)
        print(f"performance profile: {profile}")
    else:
        print(f"performance profile: none, no run reached step {step:,}")


# ---- the other commands --------------------------------------------------------------------------
def _report(args: argparse.Namespace) -> None:
    if args.code_only:
        print(bundle.write_bundle(args.out_dir / "hw4_submission.py"))
        return
    if args.runs is not None and args.no_execute:  # the notebooks executed earlier show other runs
        raise UsageError("--runs needs the notebooks executed on those runs: leave out --no-execute")
    result = report.build_report(args.out_dir, args.settings, show_code=args.show_code, execute=not args.no_execute,
                                 runs=args.runs)
    print(f"{result.pdf} and {result.code} written in {result.seconds:.0f} s")
    if result.missing_characters:
        print(f"warning: the PDF font lacks {', '.join(result.missing_characters)}", file=sys.stderr)


def _train(args: argparse.Namespace) -> None:
    cls = AGENT_CONFIGS[args.algo]
    agent_overrides = _overrides(args, cls)
    td3_only = sorted(set(_overrides(args, TD3Config)) - set(agent_overrides))
    if td3_only:
        raise UsageError(f"{_flag(td3_only[0])} is a TD3 setting; it does not apply to --algo {args.algo}")
    agent_config: DDPGConfig = cls(**agent_overrides)
    train_config = TrainConfig(**_overrides(args, TrainConfig))
    env_name = train_config.env_id.replace(":", "_").replace("/", "_")
    if args.seeds is not None:
        if args.seed is not None:
            raise UsageError("give either --seed or --seeds, not both")
        _train_seeds(args, agent_config, train_config, args.run_dir or Path("runs") / f"{args.algo}-{env_name}")
        return
    if args.resume:
        raise UsageError(f"--resume goes with --seeds; for one run use: {PROG} resume RUN_DIR")
    run_dir = args.run_dir or Path("runs") / f"{args.algo}-{env_name}-seed{train_config.seed}"
    run = training.train(agent_config, train_config, run_dir, overwrite=args.overwrite,
                         progress=not args.no_progress, tensorboard=args.tensorboard)
    _print_summary(run)


def _train_seeds(args: argparse.Namespace, agent_config: DDPGConfig, train_config: TrainConfig, root: Path) -> None:
    if args.workers < 1:
        raise UsageError(f"--workers must be a positive integer, got {args.workers}")
    with _sigterm_as_interrupt("continue with the same command" + ("" if args.resume else " and --resume")):
        done = sweep.train_seeds(agent_config, train_config, args.seeds, root, workers=args.workers,
                                 overwrite=args.overwrite, resume=args.resume, progress=not args.no_progress,
                                 tensorboard=args.tensorboard)
    for run_dir in done:
        _print_summary(runs.load_run(run_dir))


def _sweep(args: argparse.Namespace) -> None:
    results = protocol.RESULTS.resolve()
    if args.root is not None and (args.root.resolve() == results or results in args.root.resolve().parents):
        raise UsageError(f"--root {args.root} is inside {results}, the committed reference runs' folder; "
                         "name a folder of your own (e.g. runs)")
    train = {name: value for name in SWEEP_TRAIN_FLAGS if (value := getattr(args, name)) is not None}
    grid = sweep.with_settings(args.file, root=args.root, env=args.env_id, total_steps=args.total_steps,
                               seeds=args.seeds, train=train, overrides=None if args.learning_starts is None
                               else {"learning_starts": args.learning_starts})
    if args.device is not None:
        grid = replace(grid, train_config=replace(grid.train_config, device=args.device))
    if args.status:
        print(sweep.status_table(grid))
        return
    with _sigterm_as_interrupt():
        sweep.run_sweep(grid, backend=args.backend, scheduler=args.scheduler, workers=args.workers,
                        progress=not args.no_progress, only=args.only, tensorboard=args.tensorboard)
    print(sweep.status_table(grid))



@contextlib.contextmanager
def _sigterm_as_interrupt(hint: str = "continue with the same command"):
    """`kill` (SIGTERM) ends a sweep like Ctrl-C does: its runs stop at their episode ends with a checkpoint,
    then the cluster shuts down cleanly (``sweep.run_sweep``); a second one stops at once. Exit status 143.
    ``hint``, printed when it stops so, says how to go on."""

    def interrupt(signum: int, frame: object) -> None:
        raise training.Interrupted(f"signal {signum}", signum)

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    except KeyboardInterrupt:
        print(hint, file=sys.stderr)
        raise
    finally:
        signal.signal(signal.SIGTERM, previous)


def _print_summary(run) -> None:
    ev = run.evaluations
    if len(ev["step"]):
        print(f"{run.run_dir}: {run.metadata.get('step')} steps in {run.metadata.get('wall_time', 0):.0f} s "
              f"({run.metadata.get('steps_per_second')} steps/s); final evaluation "
              f"{ev['mean_return'][-1]:.1f} ± {ev['std_return'][-1]:.1f} at step {int(ev['step'][-1])}")


def _check_episodes(args: argparse.Namespace) -> None:
    """``--episodes`` and ``--seed`` of evaluate and render: start states are seeded from 0 up (gymnasium's)."""
    if args.episodes <= 0:
        raise UsageError(f"--episodes must be a positive integer, got {args.episodes}")
    if args.seed is not None and args.seed < 0:
        raise UsageError(f"--seed must be an integer >= 0 (a start state's seed), got {args.seed}")


def _evaluate(args: argparse.Namespace) -> None:
    _check_episodes(args)
    cfg = runs.RunFolder(args.run_dir).train_config()  # a missing or foreign folder is refused before any env work
    agent = runs.load_agent(args.run_dir)
    seeds = rollout.evaluation_seeds(cfg.seed, args.episodes) if args.seed is None else \
        [args.seed + i for i in range(args.episodes)]
    env = envs.make_env(cfg.env_id)
    try:
        with rollout.numerics(cfg):  # the run's: another thread count or flushing changes a long episode
            returns = rollout.evaluate(agent, env, seeds)
    finally:
        env.close()
    print(f"{args.run_dir}: deterministic return over {args.episodes} episode(s): "
          f"{np.mean(returns):.1f} ± {np.std(returns):.1f} (min {np.min(returns):.1f}, max {np.max(returns):.1f})")


def _render_line(result: dict, index: int, seed: int | None, eval_episodes: int) -> str:
    """One filmed episode's line, its start state in words: ``env.reset(seed=...)`` with the seed of the
    episode of the run's evaluations it replays (``rollout.evaluation_seeds``), or from ``--seed``."""
    if seed is not None:
        whose = f"--seed {seed}" + (f" + {index}" if index else "")
    elif index < eval_episodes:
        whose = f"the seed of episode {index + 1} of every evaluation of the run"
    else:
        whose = f"entry {index + 1} of the run's evaluation seeds; its evaluations use the first {eval_episodes}"
    return ", ".join([f"start-state seed {result['seed']} ({whose})"] + [
        f"{k} {v:.1f}" if isinstance(v, float) else f"{k} {v}" for k, v in result.items() if k != "seed"])


def _render(args: argparse.Namespace) -> None:
    _check_episodes(args)
    for name in ("width", "height", "fps"):
        if getattr(args, name) <= 0:
            raise UsageError(f"--{name} must be positive, got {getattr(args, name)}")
    # render_run refuses a missing or foreign folder before any GL work
    results = render.render_run(args.run_dir, args.out, episodes=args.episodes, seed=args.seed, width=args.width,
                                height=args.height, fps=args.fps, backend=args.backend, quality=args.quality)
    eval_episodes = runs.RunFolder(args.run_dir).train_config().eval_episodes
    for i, r in enumerate(results):
        print(_render_line(r, i, args.seed, eval_episodes))


def _complete_line(run_dir: Path, total_steps: int | None) -> str | None:
    """One line for a ``resume`` with nothing to do (the run is at its budget, closed), else None."""
    folder = runs.RunFolder(run_dir)
    budget = folder.train_config().total_steps  # a missing or foreign folder is refused here
    if total_steps not in (None, budget) or not folder.is_complete(budget):
        return None
    further = (f"to train it further: {PROG} resume {run_dir} --total-steps N, N > {budget}"
               if folder.has_checkpoint() else "it keeps no checkpoint, so it cannot be extended")
    return f"{run_dir} is complete: trained to its total_steps, {budget:,} steps; nothing to resume ({further})"


def _resume(args: argparse.Namespace) -> None:
    training.tensorboard_events(args.tensorboard)  # "on" without the package: refused before anything else is said
    if line := _complete_line(args.run_dir, args.total_steps):
        print(line, file=sys.stderr)
    _print_summary(training.resume(args.run_dir, total_steps=args.total_steps, flush_denormals=args.flush_denormals,
                                   progress=not args.no_progress, tensorboard=args.tensorboard))


COMMANDS = {"train": _train, "sweep": _sweep, "resume": _resume, "evaluate": _evaluate, "render": _render,
            "report": _report, "summary": _summary}


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        COMMANDS[args.command](args)
    except UsageError as exc:  # bad input (a bad run folder too: RunFolderError is one): one line, nothing written
        print(f"error: {exc}", file=sys.stderr)  # any other ValueError is a bug and keeps its traceback
        return EXIT_USAGE
    except KeyboardInterrupt as exc:  # Ctrl-C or SIGTERM, stopped with a checkpoint or at once: 128 + the signal
        return 128 + (getattr(exc, "signum", None) or signal.SIGINT)  # 130 (Ctrl-C), 143 (SIGTERM)
    except UserFacingError as exc:  # the machine or the run (no GL backend, a numerical fault): the message only
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0
