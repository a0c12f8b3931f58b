"""The declared grid: a sweep file's env, budget, seeds and arms, and which arm pairs with which.

A sweep file (TOML, kept in ``sweeps/``) names the env, the budget, the seeds and
the arms; each arm is an algorithm plus config overrides and trains into
``<folder>/seed<S>`` (see ``hw4lib.sweep`` for the file's fields). A copy of the file
kept in each arm's folder (``sweep-<name>.toml``) is how a results tree says its
pairings: ``pairings`` reads them, and ``sweep --status``, ``summary`` and the notebooks
all pair an arm with its reference through it.
"""

from __future__ import annotations

import json
import re
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

from .config import AGENT_CONFIGS, DDPGConfig, TrainConfig, agent_config_for, check_budget
from .errors import UsageError

GRID_PREFIX = "sweep-"           # <arm folder>/sweep-<file stem>.toml: the grid, kept with its results
_TOP_KEYS = {"env", "total_steps", "seeds", "root", "train", "arms"}
_ARM_KEYS = {"algo", "folder", "overrides", "paired_with"}
_SET_AT_TOP = {"env_id": "env", "total_steps": "total_steps", "seed": "seeds"}


class SweepFileError(UsageError):
    """A sweep that cannot start: a bad sweep file, settings that clash with a run, no scheduler."""


@dataclass(frozen=True)
class Arm:
    name: str
    agent_config: DDPGConfig
    folder: Path
    overrides: dict[str, Any]
    paired_with: str | None = None   # the reference arm, when the overrides do not say it (see reference_arm)


@dataclass(frozen=True)
class Job:
    """One cell of the grid: what a worker needs to train it."""

    arm: str
    seed: int
    agent_config: DDPGConfig
    train_config: TrainConfig
    run_dir: Path

    @property
    def label(self) -> str:
        return f"{self.arm} seed {self.seed}"


@dataclass(frozen=True)
class Sweep:
    name: str
    train_config: TrainConfig   # every run's, but its seed
    seeds: tuple[int, ...]
    arms: tuple[Arm, ...]
    text: str = ""              # the file as written, copied into each arm's folder

    def jobs(self) -> list[Job]:
        """Seed-major, so the arms of one seed (the pairs a comparison needs) finish together."""
        return [Job(arm.name, seed, arm.agent_config, replace(self.train_config, seed=seed),
                    seed_dir(arm.folder, seed)) for seed in self.seeds for arm in self.arms]


def seed_dir(run_root: Path, seed: int) -> Path:
    return Path(run_root) / f"seed{seed}"


# ---- the grid -------------------------------------------------------------
def load_sweep(path: str | Path) -> Sweep:
    """Read and check a sweep file; any problem is one ``SweepFileError`` naming it, before anything is written."""
    return _budgets_checked(_read(path), str(path))


def _read(path: str | Path) -> Sweep:
    """The sweep file at ``path``, checked but for its budgets (``_budgets_checked``)."""
    path = Path(path)
    if not path.is_file():
        raise SweepFileError(f"sweep file {path} does not exist")
    return _parse(path.read_text(), path.stem, str(path), lambda root: (path.parent / root).resolve())


def _budgets_checked(sweep: Sweep, where: str) -> Sweep:
    """A grid to train: every arm's budget must get past its warm-up (``config.check_budget``). Grids kept
    beside finished runs are only read, so ``kept_grids`` does not ask."""
    for arm in sweep.arms:
        try:
            check_budget(arm.agent_config, sweep.train_config)
        except UsageError as exc:
            raise SweepFileError(f"{where}: arm '{arm.name}': {exc}") from None
    return sweep


def with_settings(path: str | Path, *, root: str | Path | None = None, env: str | None = None,
                  total_steps: int | None = None, seeds: Sequence[int] | None = None,
                  train: dict[str, Any] | None = None, overrides: dict[str, Any] | None = None) -> Sweep:
    """The sweep file at ``path`` with some settings replaced, as ``sweep FILE --root ... --total-steps ...``
    trains it: ``root`` (relative to the working folder, not to the file), the env, the budget, the seeds,
    ``[train]`` fields and agent ``overrides`` for every arm. The grid is rebuilt from a TOML text that says
    exactly that, so the copy kept in each arm's folder describes the runs it holds, not the file's defaults."""
    base = _read(path)  # the file itself must be valid; its budget may be the one replaced
    data = tomllib.loads(base.text)
    for key, value in (("root", None if root is None else str(root)), ("env", env),
                       ("total_steps", total_steps), ("seeds", None if seeds is None else list(seeds))):
        if value is not None:
            data[key] = value
    if train:
        data["train"] = {**data.get("train", {}), **train}
    for spec in data["arms"].values() if overrides else ():
        spec["overrides"] = {**spec.get("overrides", {}), **overrides}
    changed = [f"{k}={v}" for k, v in (("root", root), ("env", env), ("total_steps", total_steps),
                                       ("seeds", None if seeds is None else " ".join(map(str, seeds))))
               if v is not None] + [f"{k}={v}" for k, v in {**(train or {}), **(overrides or {})}.items()]
    if not changed:
        return _budgets_checked(base, str(path))
    text = (f"# {Path(path).name} with {', '.join(changed)}: the grid these runs were trained with\n"
            + _toml(data))
    where = f"{path} with {', '.join(changed)}"
    return _budgets_checked(_parse(text, base.name, where, lambda folder: Path(folder).resolve()), where)


def _toml(data: dict[str, Any]) -> str:
    """A sweep file's tables as TOML (the subset ``_parse`` reads: scalars, lists, inline tables)."""
    def key(name: str) -> str:
        return name if re.fullmatch(r"[A-Za-z0-9_-]+", name) else json.dumps(name)

    def value(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (int, float)):
            return repr(v)
        if isinstance(v, str):
            return json.dumps(v)  # a TOML basic string: JSON's escapes are TOML's
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return "{ " + ", ".join(f"{key(k)} = {value(x)}" for k, x in v.items()) + " }"

    lines = [f"{key(k)} = {value(v)}" for k, v in data.items() if k not in ("train", "arms")]
    if data.get("train"):
        lines += ["", "[train]", *(f"{key(k)} = {value(v)}" for k, v in data["train"].items())]
    for name, spec in data["arms"].items():
        lines += ["", f"[arms.{key(name)}]", *(f"{key(k)} = {value(v)}" for k, v in spec.items())]
    return "\n".join(lines) + "\n"


def kept_grids(root: str | Path) -> list[Sweep]:
    """The grids kept under ``root`` (``<arm folder>/sweep-<name>.toml``), each with its arms' folders found
    from where the copy lies, so a results folder can be moved or cloned and still be paired by seed."""
    found: dict[tuple[str, Path], Sweep] = {}
    for copy in sorted(Path(root).rglob(f"{GRID_PREFIX}*.toml")):
        text, here = copy.read_text(), copy.parent.resolve()
        for name, spec in tomllib.loads(text).get("arms", {}).items():
            parts = Path(spec.get("folder", name)).parts
            if here.parts[-len(parts):] == parts:  # the copy's own arm: the root is what lies above its folder
                base = Path(*here.parts[:-len(parts)])
                grid = _parse(text, copy.stem[len(GRID_PREFIX):], str(copy), lambda _root: base)
                found.setdefault((grid.name, base), grid)
    return list(found.values())


def _parse(text: str, sweep_name: str, where: str, resolve_root) -> Sweep:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SweepFileError(f"{where} is not valid TOML: {exc}") from None

    def bad(message: str) -> SweepFileError:
        return SweepFileError(f"{where}: {message}")

    _no_unknown(data, _TOP_KEYS, "", bad)
    for key in ("env", "total_steps", "seeds", "root", "arms"):
        if key not in data:
            raise bad(f"'{key}' is missing")
    seeds = data["seeds"]
    if not isinstance(seeds, list) or not seeds:
        raise bad(f"'seeds' must be a non-empty list of integers, got {seeds!r}")
    if any(not isinstance(s, int) or isinstance(s, bool) or s < 0 for s in seeds):
        raise bad(f"'seeds' must hold integers >= 0, got {seeds!r}")
    if len(set(seeds)) != len(seeds):
        raise bad(f"'seeds' has duplicates: {sorted(s for s in set(seeds) if seeds.count(s) > 1)}")
    if not isinstance(data["root"], str) or not data["root"].strip():
        raise bad(f"'root' must be a folder path, got {data['root']!r}")
    train = data.get("train", {})
    if not isinstance(train, dict):
        raise bad("[train] must be a table of TrainConfig fields")
    for key in train:
        if key in _SET_AT_TOP:
            raise bad(f"[train] sets '{key}'; give it as '{_SET_AT_TOP[key]}' at the top of the file")
    _no_unknown(train, {f.name for f in fields(TrainConfig)}, "[train] ", bad, "a TrainConfig field")
    try:
        train_config = TrainConfig(env_id=data["env"], total_steps=data["total_steps"], seed=seeds[0], **train)
    except (TypeError, ValueError) as exc:
        raise bad(str(exc)) from None

    arms_table = data["arms"]
    if not isinstance(arms_table, dict) or not arms_table:
        raise bad("[arms] must name at least one arm, e.g. [arms.td3] with algo = \"td3\"")
    root = resolve_root(data["root"])
    arms = []
    for name, spec in arms_table.items():
        arms.append(_arm(name, spec, root, bad))
    folders = [arm.folder for arm in arms]
    for folder in folders:
        if folders.count(folder) > 1:
            raise bad(f"two arms train into the same folder {folder}")
    for arm in arms:
        if arm.paired_with is not None and not any(a.name == arm.paired_with and a is not arm and
                                                   a.agent_config.algo == arm.agent_config.algo for a in arms):
            raise bad(f"arm '{arm.name}': paired_with = {arm.paired_with!r} names no other "
                      f"{arm.agent_config.algo} arm of this grid")
    return Sweep(sweep_name, train_config, tuple(seeds), tuple(arms), text)


def _arm(name: str, spec: Any, root: Path, bad) -> Arm:
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", name):
        raise bad(f"arm name {name!r} must be letters, digits, '_', '.' or '-'")
    if not isinstance(spec, dict):
        raise bad(f"arm '{name}' must be a table ([arms.{name}])")
    _no_unknown(spec, _ARM_KEYS, f"arm '{name}' ", bad)
    algo = spec.get("algo")
    if algo not in AGENT_CONFIGS:
        raise bad(f"arm '{name}': algo must be one of {', '.join(AGENT_CONFIGS)}, got {algo!r}")
    overrides = spec.get("overrides", {})
    if not isinstance(overrides, dict):
        raise bad(f"arm '{name}': overrides must be a table of {AGENT_CONFIGS[algo].__name__} fields")
    known = {f.name for f in fields(AGENT_CONFIGS[algo])}
    _no_unknown(overrides, known, f"arm '{name}' overrides ", bad, f"a {AGENT_CONFIGS[algo].__name__} field")
    try:
        config = agent_config_for(algo, **overrides)
    except (TypeError, ValueError) as exc:
        raise bad(f"arm '{name}': {exc}") from None
    folder = spec.get("folder", name)
    if not isinstance(folder, str) or not folder.strip():
        raise bad(f"arm '{name}': folder must be a path, got {folder!r}")
    paired_with = spec.get("paired_with")
    if paired_with is not None and not isinstance(paired_with, str):
        raise bad(f"arm '{name}': paired_with must be an arm name, got {paired_with!r}")
    return Arm(name, config, (root / folder).resolve(), overrides, paired_with)


def reference_arm(sweep: Sweep, arm: Arm) -> Arm | None:
    """The arm ``arm`` is paired with by seed: the one its ``paired_with`` names, else of the grid's arms of
    its algorithm whose overrides are a part of its own (the shipped defaults: none), the nearest one;
    None for a reference itself."""
    if arm.paired_with is not None:
        return next(a for a in sweep.arms if a.name == arm.paired_with)

    def items(a: Arm) -> set:
        return {(k, repr(v)) for k, v in a.overrides.items()}

    below = [a for a in sweep.arms if a.agent_config.algo == arm.agent_config.algo and items(a) < items(arm)]
    return max(below, key=lambda a: len(a.overrides), default=None)


def _no_unknown(table: dict, known: set[str], where: str, bad, what: str = "a known field") -> None:
    unknown = sorted(set(table) - known)
    if unknown:
        raise bad(f"{where}'{unknown[0]}' is not {what} (known: {', '.join(sorted(known))})")


def one_arm(agent_config: DDPGConfig, train_config: TrainConfig, seeds: Sequence[int], root: str | Path) -> Sweep:
    """``train --seeds``: one arm, its runs in ``root/seed<S>`` as always."""
    if not seeds or len(set(seeds)) != len(seeds):
        raise SweepFileError(f"seeds must be distinct and at least one, got {list(seeds)}")
    check_budget(agent_config, train_config)
    arm = Arm(agent_config.algo, agent_config, Path(root).resolve(), {})
    return Sweep("train", train_config, tuple(seeds), (arm,))


@dataclass(frozen=True)
class Pairing:
    """An arm and the reference it is compared with seed by seed, as a grid declares them."""

    arm: str
    arm_folder: Path
    reference: str
    reference_folder: Path


def pairings(root: str | Path) -> list[Pairing]:
    """Every arm of the grids kept under ``root`` with its reference (``reference_arm``), one per arm folder."""
    found: dict[Path, Pairing] = {}
    for grid in kept_grids(root):
        for arm in grid.arms:
            reference = reference_arm(grid, arm)
            if reference is not None:
                found.setdefault(arm.folder, Pairing(arm.name, arm.folder, reference.name, reference.folder))
    return list(found.values())
