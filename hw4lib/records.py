"""The records of a run, as named types: written and read through the same type, never indexed by position.

* ``EpisodeRow``: one training episode, a row of episodes.csv;
* ``EvaluationRow``: one deterministic evaluation, a row of evaluations.csv;
* ``LoopState``: the loop's counters and both lists of rows;
* ``Checkpoint``: everything a resume needs (agent, buffer, every generator, the loop's state);
* ``Trained``: how far a run has trained (env steps and wall seconds).

A row is one line of its CSV, field for field (``csv_columns``: the field ``episode_return`` is the column
``return``, a Python keyword). A field added to a row type takes a default of NaN: older checkpoints (shorter
tuples) and older CSVs (without its column) then read it as missing, never as a crash. On disk a checkpoint
holds plain tuples and dicts only, which ``torch.load(weights_only=True)`` reads without running any code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, NamedTuple


class EpisodeRow(NamedTuple):
    """A training episode as episodes.csv records it."""

    episode: int            # training episodes finished, this one included
    step: int               # env steps at its end
    episode_return: float   # the undiscounted return (column "return")
    length: int             # env steps in it
    wall_time: float        # seconds trained at its end


class EvaluationRow(NamedTuple):
    """A deterministic evaluation as evaluations.csv records it."""

    step: int               # env steps trained when it ran
    mean_return: float      # over its episodes
    std_return: float
    returns: str            # each episode's return to 3 decimals, ';'-joined (the CSV's form)
    wall_time: float        # seconds trained when it ran


_COLUMN_OF = {"episode_return": "return"}  # a field whose CSV column has another name


def csv_columns(row_type: type) -> tuple[str, ...]:
    """The CSV header of a row type, in field order."""
    return tuple(_COLUMN_OF.get(name, name) for name in row_type._fields)


def row_from_tuple(row_type: type, values: Any) -> Any:
    """A row of ``row_type`` from a checkpoint's plain tuple; fields it lacks (an older checkpoint) are NaN."""
    values = tuple(values)
    missing = len(row_type._fields) - len(values)
    return row_type(*values, *([math.nan] * missing)) if missing > 0 else row_type(*values[:len(row_type._fields)])


class Trained(NamedTuple):
    """How far a run has trained."""

    steps: int
    wall_time: float


@dataclass
class LoopState:
    """Counters and records of the loop; saved whole in every checkpoint."""

    step: int = 0                  # env steps taken
    episode: int = 0               # training episodes finished
    last_checkpoint: int = 0       # step of the last checkpoint
    wall_time: float = 0.0         # seconds spent training before this process
    episodes: list[EpisodeRow] = field(default_factory=list)        # rows of episodes.csv
    evaluations: list[EvaluationRow] = field(default_factory=list)  # rows of evaluations.csv

    def at_episode_end(self) -> bool:
        """Whether the state is that of an episode's end (a fresh run's step 0 included)."""
        return self.step == 0 or (bool(self.episodes) and self.episodes[-1].step == self.step)

    def to_dict(self) -> dict[str, Any]:
        return {**vars(self), "episodes": [tuple(r) for r in self.episodes],
                "evaluations": [tuple(r) for r in self.evaluations]}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "LoopState":
        return cls(**{**data, "episodes": [row_from_tuple(EpisodeRow, r) for r in data["episodes"]],
                      "evaluations": [row_from_tuple(EvaluationRow, r) for r in data["evaluations"]]})


@dataclass
class Checkpoint:
    """Everything a resume needs, taken at an episode end."""

    agent: dict[str, Any]        # ``DDPG.state_dict()``: networks, optimizers, the agent's generators
    buffer: dict[str, Any]       # ``ReplayBuffer.state_dict()``
    warmup_rng: dict[str, Any]   # the uniform warm-up actions' generator
    env_rng: dict[str, Any]      # the training env's generator, which starts the next episode
    state: LoopState

    def to_dict(self) -> dict[str, Any]:
        return {"agent": self.agent, "buffer": self.buffer, "warmup_rng": self.warmup_rng, "env_rng": self.env_rng,
                "state": self.state.to_dict()}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "Checkpoint":
        return cls(data["agent"], data["buffer"], data["warmup_rng"], data["env_rng"],
                   LoopState.from_dict(data["state"]))
