"""A results tree's groups: which run folders under a root belong together, what each group is called, and
which arm pairs with which reference. It finds and names folders (through ``runs.load_runs`` and
``grids.pairings``); ``analysis`` computes on the groups it returns and opens no file itself.
"""

from __future__ import annotations

import itertools
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from .analysis import Ablation, ablation, require_runs
from .config import differences
from .grids import pairings
from .runs import Run, RunFolder, load_run, load_runs

# TrainConfig fields that say how long and how a run ran, not what it learned: runs that differ only in these
# are one group's (a run extended to more steps, resumed on another device or with another thread count)
HOW_IT_RAN = ("seed", "total_steps", "checkpoint_every", "torch_threads", "flush_denormals", "device")
_SEPARATORS = "-_."


def settings(run: Run) -> tuple[Any, ...]:
    """What groups loose runs: the algorithm, the agent config and the train config but ``HOW_IT_RAN`` (the
    env id, the evaluation interval and episodes stay: they decide what the scores mean)."""
    train = tuple((f.name, getattr(run.train_config, f.name)) for f in fields(run.train_config)
                  if f.name not in HOW_IT_RAN)
    return run.algo, run.agent_config, train


def _setting_differences(a: Run, b: Run) -> dict[str, tuple[Any, Any]]:
    found = differences(a.agent_config, b.agent_config)
    found.update((k, v) for k, v in differences(a.train_config, b.train_config).items() if k not in HOW_IT_RAN)
    return found


@dataclass(frozen=True)
class SettingsGroup:
    """A group that ``find_groups`` made of run folders lying directly under its root, by ``settings``."""

    name: str
    runs: list[Run]         # one run per seed, in seed order
    note: str = ""          # why it stands apart: a seed repeated, or how its settings differ from a namesake's

    @property
    def folders(self) -> list[str]:
        return [run.run_dir.name for run in self.runs]


@dataclass(frozen=True)
class Groups:
    """What ``find_groups`` found under a root: name -> runs (arms included), the (arm, reference) pairs, and
    the groups made of loose run folders by their settings, in the order they were named."""

    groups: dict[str, list[Run]]
    pairs: list[tuple[str, str]]
    by_settings: list[SettingsGroup] = field(default_factory=list)


def _stem(run: Run) -> str:
    """The run folder's name without a last part that names its seed: ``td3-s0`` -> ``td3``, ``seed3`` -> ""."""
    return re.sub(rf"(^|[{_SEPARATORS}])(s|seed)?{run.train_config.seed}$", "", run.run_dir.name, flags=re.I)


def _common_stem(names: Sequence[str]) -> str:
    """The leading parts (between ``-``, ``_``, ``.``) that all ``names`` share: ``td3``, ``td3`` -> ``td3``."""
    prefix = os.path.commonprefix(list(names))
    if any(len(name) > len(prefix) and name[len(prefix)] not in _SEPARATORS for name in names):
        prefix = prefix[:max(prefix.rfind(c) for c in _SEPARATORS) + 1]  # a part cut in the middle is not shared
    return prefix.rstrip(_SEPARATORS)


def _group_name(runs: Sequence[Run], root: Path, taken: set[str]) -> str:
    stem = _common_stem([_stem(run) for run in runs])
    env = runs[0].train_config.env_id.replace(":", "_").replace("/", "_")
    seeds_alone = all(not _stem(run) for run in runs)  # seed0, seed1: the folder holding them names them
    candidates = [stem] if stem else ([root.resolve().name] if seeds_alone else []) + [f"{runs[0].algo}-{env}"]
    return next((name for name in candidates if name and name not in taken), None) or next(
        name for k in itertools.count(2) if (name := f"{candidates[0]}-{k}") not in taken)


def _settings_groups(root: Path, taken: Mapping[str, Sequence[Run]]) -> list[SettingsGroup]:
    """The run folders directly under ``root`` grouped by ``settings``: runs of one algorithm, env and settings
    are one group, one run per seed; a run whose seed the group has already starts a second group of the same
    settings (the runs taken in folder-name order), so no seed is counted twice and none is dropped. A group is
    named after its folders' common stem (their names without the seed part: ``td3-s0``, ``td3-s1`` ->
    ``td3``); with none, after ``root`` where the names are seeds alone (``seed0``, ``seed1``), else
    ``<algo>-<env>``; with ``-2``, ``-3``, ... where the name is taken (by a folder of seed runs, an arm or
    another group). Runs that share a folder group's settings are not pooled with it: a note says so. Runs that
    a group holds already (``root`` a sweep's folder, whose grid names its seed runs) are left to it."""
    held = {run.run_dir.resolve() for runs in taken.values() for run in runs}
    loose = [run for p in sorted(root.iterdir()) if p.resolve() not in held
             and (run := _run_or_none(p)) is not None] if root.is_dir() else []
    layers: dict[tuple[Any, ...], list[list[Run]]] = {}  # settings -> groups, one run per seed in each
    for run in sorted(loose, key=lambda r: r.run_dir.name):
        groups = layers.setdefault(settings(run), [])
        free = next((g for g in groups if run.train_config.seed not in {r.train_config.seed for r in g}), None)
        if free is None:
            groups.append(free := [])
        free.append(run)
    names = set(taken)
    folder_settings = {name: settings(runs[0]) for name, runs in taken.items()
                       if runs and len({settings(run) for run in runs}) == 1}
    found: list[SettingsGroup] = []
    for key, groups in layers.items():
        first = ""
        for group in groups:
            runs = sorted(group, key=lambda r: (r.train_config.seed, str(r.run_dir)))
            name = _group_name(runs, root, names)
            names.add(name)
            same = [g for g, other in folder_settings.items() if other == key]
            near = next((g for g in found if (g.runs[0].algo, g.runs[0].train_config.env_id)
                         == (runs[0].algo, runs[0].train_config.env_id)), None)
            if first:
                seeds = sorted({r.train_config.seed for r in runs} & {r.train_config.seed for r in groups[0]})
                note = (f"the settings of {first}, whose seed{'s' * (len(seeds) > 1)} {', '.join(map(str, seeds))} "
                        "it repeats: a group of its own, not pooled")
            elif same:
                note = f"the settings of {', '.join(same)} (a folder of seed runs), not pooled with it"
            elif near is not None:
                note = f"differs from {near.name} in " + ", ".join(
                    f"{k} {a} -> {b}" for k, (a, b) in _setting_differences(near.runs[0], runs[0]).items())
            else:
                note = ""
            first = first or name
            found.append(SettingsGroup(name, runs, note))
    return found


def find_groups(root: str | Path) -> Groups:
    """The groups of a results tree, its (arm, reference) pairs and how its loose run folders were grouped.

    - each folder under ``root`` holding seed runs (``td3/seed0``, ``ddpg/seed0``; those under ``peers/``
      too) is a group named after it;
    - each arm that a grid kept under ``root`` pairs with a reference (``grids.pairings``) is a group of its
      own; a sweep's own folder (no groups at its top) gives its grid's arms and references;
    - the run folders lying directly under ``root`` (the README's ``runs/td3-s0``, ``runs/td3-s1``,
      ``runs/ddpg-s0``) are grouped by algorithm, env and settings, seed and budget aside
      (``_settings_groups``, which names them); a run no other run shares its settings with is a group of
      one, so every run folder under ``root`` is in some group."""
    root = Path(root)
    folders = [p for p in sorted(root.iterdir()) if p.is_dir()] if root.is_dir() else []
    folders += [p for p in sorted((root / "peers").iterdir()) if p.is_dir()] if (root / "peers").is_dir() else []
    groups = {p.name: runs for p in folders if (runs := load_runs_here(p))}
    pairs = []
    for pairing in pairings(root):
        for name, folder in ((pairing.reference, pairing.reference_folder), (pairing.arm, pairing.arm_folder)):
            if name not in groups and (runs := load_runs_here(folder)):
                groups[name] = runs
        pairs.append((pairing.arm, pairing.reference))
    by_settings = _settings_groups(root, groups)
    groups.update((group.name, group.runs) for group in by_settings)
    return Groups(groups, pairs, by_settings)


def load_groups(root: str | Path) -> tuple[dict[str, list[Run]], list[tuple[str, str]]]:
    """The groups of a results tree and its (arm, reference) pairs (``find_groups``, which says which groups
    it made of loose run folders and how)."""
    found = find_groups(root)
    return found.groups, found.pairs


def load_runs_here(folder: str | Path) -> list[Run]:
    """The seed runs directly in ``folder`` (``folder/seed*``), not those of the arms below it."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    return sorted((r for p in sorted(folder.iterdir()) if (r := _run_or_none(p)) is not None),
                  key=lambda r: (r.train_config.seed, str(r.run_dir)))


def _run_or_none(path: Path) -> Run | None:
    return load_run(path) if path.is_dir() and RunFolder(path).started() else None


def ablations(reference: Sequence[Run], arm_dirs: Sequence[str | Path], at_step: int | None = None,
              reference_name: str = "reference") -> list[Ablation]:
    """Each arm folder (of seed runs, as ``grids.pairings`` names them) against ``reference``; arms with no
    seed to compare left out."""
    require_runs(reference)
    found = [ablation(Path(d).name, load_runs(d), reference, at_step, reference_name) for d in arm_dirs]
    return [a for a in found if a is not None]
