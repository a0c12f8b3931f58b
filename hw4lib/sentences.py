"""Every sentence the Hopper notebooks state about the runs they show, computed from the loaded runs (their
configs, records and metadata), never written for one set of runs: what was run and for how long, whose runs
they are, how they were evaluated, whether they are long enough to read, where they deviate from the handout,
and the interval estimates in words. Pure text from loaded runs: the folders are ``notebook``'s to read.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from .analysis import estimate, final_returns, iqm
from .config import AGENT_CONFIGS, differences
from .machine import git_commit
from .notebook import Runs, exploring_actor, shown_path
from .protocol import RESULTS
from .runs import trained_so_far
from .tables import count, hyperparameter_table, listing, make_table, seeds_text


def run_listing(runs: list):
    """The run folders as a table: seed, status, steps trained, episodes and evaluations."""
    listing = [[shown_path(run.run_dir), str(run.train_config.seed), run.status,
                f"{trained_so_far(run).steps:,}/{run.train_config.total_steps:,}", f"{len(run.episodes['episode'])}",
                f"{len(run.evaluations['step'])}"] for run in runs]
    running = [run for run in runs if run.status != "complete"]
    return make_table(["run folder", "seed", "status", "env steps", "training episodes", "evaluations"], listing,
                      caption="" if not running else f"{len(running)} of {count(len(runs), 'run')} "
                      f"{'is' if len(running) == 1 else 'are'} not complete: the "
                      "figures and tables show them as far as they got.")


def _steps(values: list[int]) -> str:
    values = sorted(set(values))
    return f"{values[0]:,}" if len(values) == 1 else f"{values[0]:,} to {values[-1]:,}"


def what_was_run(runs: list, name: str) -> str:
    """How many seeds, how many steps, from which folder; how long the warm-up was; which budgets."""
    warmups = [run.agent_config.learning_starts for run in runs]
    return (f"{name}: {count(len(runs), 'run')} ({seeds_text([run.train_config.seed for run in runs])}) of "
            f"{_steps([trained_so_far(run).steps for run in runs])} env steps on {runs[0].train_config.env_id}, "
            f"the first {_steps(warmups)} of them uniform-random warm-up, from "
            f"`{shown_path(Path(runs[0].run_dir).parent)}`, with the config below. {budgets_text(runs)}")


def budgets_text(runs: list) -> str:
    """Each run's budget as its folder records it: the budget it started with and every extension
    (``resume --total-steps``), e.g. 'Seeds 0-4 were trained for 300,000 steps, then extended to 400,000 ...'."""
    by_history: dict[tuple[int, ...], list[int]] = {}
    unfinished = [run for run in runs if run.status != "complete"]
    for run in (run for run in runs if run.status == "complete"):
        budgets = [run.train_config.total_steps]
        for entry in run.metadata.get("extended", []):  # each continuation, with the budget it ran to
            budgets.append(int(entry.get("total_steps", budgets[-1])))
        first = budgets[1] if len(budgets) > 1 else budgets[0]  # the budget the run was started with
        history = tuple(dict.fromkeys([first, *(b for b in budgets[1:] if b > first)]))
        by_history.setdefault(history, []).append(run.train_config.seed)
    if not unfinished and len(by_history) == 1 and len(next(iter(by_history))) == 1:
        return f"Every run was trained to a budget of {next(iter(by_history))[0]:,} steps."
    parts = []
    for history, seeds in sorted(by_history.items()):
        who = seeds_text(seeds)
        who = who[0].upper() + who[1:]
        if len(history) == 1:
            parts.append(f"{who} {'was' if len(seeds) == 1 else 'were'} trained to {history[0]:,} steps.")
        else:
            parts.append(f"{who} {'was' if len(seeds) == 1 else 'were'} trained to {history[0]:,} steps, then "
                         f"extended to {' and then '.join(f'{b:,}' for b in history[1:])} (`resume --total-steps`, "
                         f"which replays the first {history[0]:,} bit for bit).")
    return " ".join(parts + [_unfinished_text(run) for run in unfinished])


def _unfinished_text(run: Any) -> str:
    """'Seed 2 stopped at step 1,998 of its 3,000 (`resume` continues it).' or '... is still training ...'."""
    steps, budget = trained_so_far(run).steps, run.train_config.total_steps
    if run.status == "running":
        return f"Seed {run.train_config.seed} is still training, at step {steps:,} of its {budget:,}."
    return f"Seed {run.train_config.seed} stopped at step {steps:,} of its {budget:,} (`resume` continues it)."


def whose_runs(found: Runs, beside: dict[str, list] | None = None) -> str:
    """Whose runs the Hopper sections show, every source named: the committed reference runs, or runs trained
    on given dates and machines by this checkout (their metadata.json: start time, CPU, commit), or by the
    notebooks' budget switch; and ``beside``, the groups 2.3 shows next to them (ablation arms, the peer's
    runs: ``notebook.runs_beside``)."""
    runs = found.shown()
    dates = sorted({str(run.metadata.get("started", "?"))[:10] for run in runs})
    when = dates[0] if len(dates) == 1 else f"between {dates[0]} and {dates[-1]}"
    machine = [run.metadata.get("machine", {}) for run in runs]
    cpus = sorted({m.get("cpu") or m.get("processor") or "?" for m in machine})
    cores = sorted({m.get("cpus") for m in machine if m.get("cpus")})
    where = " and ".join(cpus) + (f" ({'/'.join(map(str, cores))} cores)" if cores else "")
    commits = sorted({str(run.metadata.get("git_commit", "?"))[:7] for run in runs})
    algos = listing(sorted({run.algo.upper() for run in runs}))
    extra = ""
    if beside:
        folders = sorted({shown_path(Path(group[0].run_dir).parent.parent) for group in beside.values()})
        extra = (f", and in 2.3 the {count(sum(map(len, beside.values())), 'run')} of "
                 f"{listing([f'`{name}`' for name in beside])} beside them (in "
                 f"{listing([f'`{folder}`' for folder in folders])})")
    if Path(found.source).resolve() == RESULTS.resolve():
        return (f"The runs shown are the committed reference runs in `results/`: {count(len(runs), 'run')} of "
                f"{algos} started {when}{extra}; `results/README.md` gives the command, date, commit and machine "
                f"of each.")
    head = git_commit()[:7]
    by = (f"this checkout (commit {head})" if commits == [head] else
          f"hw4lib at commit{'s' if len(commits) > 1 else ''} {', '.join(commits)}")
    how = f"in `{shown_path(found.source)}`"
    if found.trained_here:
        how = (f"by the notebooks' budget switch (`HW4_TRAIN_STEPS`) into `{shown_path(found.source)}` (2.3's TD3 "
               f"runs are trained there the same way)")
    return (f"The runs shown are not the committed reference runs: {count(len(runs), 'run')} of {algos} trained "
            f"{how}, started {when} on {where} by {by}{extra}.")


def _protocol(run: Any) -> tuple[int, int]:
    return run.train_config.eval_every, run.train_config.eval_episodes


def _protocol_text(protocol: tuple[int, int]) -> str:
    return f"every {protocol[0]:,} env steps for {count(protocol[1], 'episode')}"


def evaluation_text(runs: list) -> str:
    """How the runs were evaluated, from their configs: one sentence where every run shares one protocol, else
    each algorithm's, and within one each run's where its runs differ."""
    protocols = sorted({_protocol(run) for run in runs})
    if len(protocols) == 1:
        (every, episodes), = protocols
        head = (f"Every {every:,} env steps the training loop runs the deterministic policy $\\mu(s; \\theta)$, "
                f"without noise, for {episodes} episodes on a separate env; an evaluation return is their mean.")
    else:
        parts = []
        for algo in sorted({run.algo for run in runs}):
            own = sorted((run for run in runs if run.algo == algo), key=lambda run: run.train_config.seed)
            seeds = {p: [r.train_config.seed for r in own if _protocol(r) == p]
                     for p in dict.fromkeys(map(_protocol, own))}
            parts.append(f"{algo.upper()} " + (_protocol_text(next(iter(seeds))) if len(seeds) == 1 else ", ".join(
                f"{seeds_text(who)} {_protocol_text(p)}" for p, who in seeds.items())))
        head = ("The training loop runs the deterministic policy $\\mu(s; \\theta)$, without noise, on a separate "
                f"env, as often and for as many episodes as each run's config says: {'; '.join(parts)}. An "
                "evaluation return is the mean over its episodes.")
    return (f"*Evaluation.* {head} A run's *final eval* is its last evaluation, its *last three* the mean of its "
            f"last three (one evaluation is a noisy draw: a trained policy fails on some episodes and not on others).")


def too_short(runs: list, name: str) -> str | None:
    """Why the numbers of ``runs`` say nothing about ``name``, or None: a run that never updated (it did not
    get past its warm-up) or one with fewer than three evaluations after the warm-up (a last-three score
    would then still hold an untrained policy's return)."""
    idle = [run for run in runs if trained_so_far(run).steps <= run.agent_config.learning_starts]
    if idle:
        return (f"{count(len(idle), 'run')} of {name} never updated: {_steps([trained_so_far(r).steps for r in idle])} "
                f"env steps, all within the {_steps([r.agent_config.learning_starts for r in idle])}-step warm-up. "
                f"Its returns are those of an untrained policy and say nothing about {name}; the numbers below are "
                f"not read.")
    few = [run for run in runs
           if int((np.asarray(run.evaluations["step"]) > run.agent_config.learning_starts).sum()) < 3]
    if few:
        return (f"{count(len(few), 'run')} of {name} {'has' if len(few) == 1 else 'have'} fewer than three "
                f"evaluations after the warm-up: too short to tell anything about {name}; the numbers below are "
                f"not read.")
    return None


def deviations_text(runs: list, source: Path) -> str:
    """The two switches where the runs may deviate from the handout, with the values these runs used and the
    library's default exploring actor, and where that default comes from."""
    algo = runs[0].algo
    warmups = sorted({run.agent_config.learning_starts for run in runs})
    actors = sorted({run.agent_config.behavior_actor for run in runs})
    default = AGENT_CONFIGS[algo]().behavior_actor
    warmup = ("`learning_starts = 0`, as the handout: the actor acts and updates from $t = 1$" if warmups == [0] else
              f"`learning_starts`, uniform-random actions without updates for the first {_steps(warmups)} steps "
              f"(the TD3 paper's start-up; the handout acts with the actor and updates from $t = 1$)")
    actor = " and ".join("the handout's target actor" if a == "target" else "the papers' online actor"
                         for a in actors)
    rule = ("the rule and its measurement are in 2.3, *Which actor explores*"
            if exploring_actor({algo: runs}, source) is not None else
            "chosen by a rule fixed before ten seed pairs of the reference runs, `results/README.md`")
    return (f"Two settings can deviate from the handout, each a switch of the config: {warmup}; and "
            f"`behavior_actor`, which actor explores (`'target'`: the handout's "
            f"$\\mu(s_t; \\theta_{{\\text{{tar}}}})$; `'online'`: the papers' $\\mu(s_t; \\theta)$). These runs "
            f"explore with {actor}; "
            f"`{AGENT_CONFIGS[algo].__name__}`'s default is `'{default}'` ({rule}).")


def hyperparameters(runs: list, meanings: bool = True):
    """The first run's config with the handout's symbols (``tables.hyperparameter_table``), with a note
    when the runs do not share one config."""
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
    e = estimate(values, iqm if statistic_name == "IQM" else np.mean)
    return f"{statistic_name} {e.point:.1f}{bracket(e)} over {count(len(values), 'seed')}"


def route_text(runs: list) -> str:
    """How the runs computed their update's gradients, from their configs (the route each recorded when it
    started): the losses above by autograd, or their hand-derived backward, which every agent checks against
    the losses' autograd gradients when it is built (``agents.check_hand_derived``)."""
    routes = sorted({(run.agent_config.update_path, run.agent_config.matmul) for run in runs})
    named = []
    for path, matmul in routes:
        if path == "autograd":
            named.append("by autograd from `critic_loss` and `actor_loss` (`update_path='autograd'`)")
        else:
            products = "oneDNN's" if matmul == "onednn" else "torch's BLAS"
            named.append(f"by their hand-derived backward, `handgrad.critic_grads` and `handgrad.actor_grads` "
                         f"(`update_path='manual'`, matrix products on {products})")
    check = (" The hand-derived route computes the gradients of the losses shown here, to float32 rounding: every "
             "agent on it checks that on one batch when it is built, and refuses to train losses edited without it."
             if any(path == "manual" for path, _ in routes) else "")
    return f"These runs computed the losses' gradients {' and '.join(named)}.{check}"


def peer_text(compared: Any, peer: dict[str, list], step: int) -> str:
    """The peer comparison in words: each group's IQM of the last-three score at ``step``, then each P(X > Y)."""
    iqm = {e.name: e.scores["last three"]["IQM"].point for e in compared.estimates}
    text = [f"At {step:,} steps, the IQM of the last-three score: "
            + ", ".join(f"{name} {value:.1f} ({count(len(peer[name]), 'seed')})" for name, value in iqm.items())
            + "."]
    return " ".join(text + [probability_text(c) + "." for c in compared.comparisons])


# the ablations the defaults rest on: the agent-config field each changes, what it is, and how a sentence names it
PLANNED_ABLATIONS = {"behavior_actor": ("which actor explores", "the exploring actor"),
                     "learning_starts": ("uniform warm-up before updates", "the warm-up"),
                     "hidden_sizes": ("network size, with the learning rates", "the network with its learning rates"),
                     "update_dtype": ("bfloat16 matrix products", "the bfloat16 switch")}


def ablation_budgets_text(compared: list, steps: tuple[int, int]) -> str:
    """At which budgets the arms are compared: every arm at the first, those extended to the second named
    with their seeds."""
    late = [f"{next(named for key, (_, named) in PLANNED_ABLATIONS.items() if key in a.changed)} "
            f"({seeds_text(a.seeds)})" for a in compared
            if a.budget_steps == steps[1] and any(k in PLANNED_ABLATIONS for k in a.changed)]
    extended = (f"The arms extended to the goal's budget, {listing(late)}, are compared at {steps[1]:,} steps too, "
                f"with the same score (the last three evaluations up "
                f"to {steps[1]:,}) against the reference runs cut there. They were extended with `--resume`, which "
                f"reproduced their first {steps[0]:,} steps bit for bit.\n\n") if late else "\n\n"
    return (f"Every arm is compared at {steps[0]:,} steps. {extended}"
            "The last line of the cell says which of them have runs here.")


def final_evaluations_text(ablation: Any) -> str:
    """'final evaluations at step 100,000: reference 1.0 / 2.0; arm 3.0 / 4.0'."""
    return (f"final evaluations at step {ablation.budget_steps:,}: "
            + "; ".join(f"{side} " + " / ".join(f"{x:.1f}" for x in final_returns(group))
                        for side, group in (("reference", ablation.reference), ("arm", ablation.arm))))


def missing_ablations_text(compared: list) -> str:
    """Which of the planned ablations have no runs beside the runs shown."""
    found = {name for ablation in compared for name in ablation.changed}
    missing = [f"{name} ({what})" for name, (what, _) in PLANNED_ABLATIONS.items() if name not in found]
    return "ablations without runs here: " + ("; ".join(missing) if missing else "none")

