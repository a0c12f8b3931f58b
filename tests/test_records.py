"""A run's records are named types, written and read through the same type: a field added to a row reads as
NaN from an older checkpoint or CSV, never as a crash (the one change a new per-episode column needs)."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from hw4lib import records, runs
from hw4lib.records import EpisodeRow, EvaluationRow, LoopState, csv_columns, row_from_tuple


def test_the_csv_headers_are_the_row_types_fields_with_return_named_as_the_csv_names_it():
    assert csv_columns(EpisodeRow) == runs.EPISODE_COLUMNS == ("episode", "step", "return", "length", "wall_time")
    assert csv_columns(EvaluationRow) == runs.EVALUATION_COLUMNS == ("step", "mean_return", "std_return", "returns",
                                                                      "wall_time")


class LongerRow(NamedTuple):
    """EpisodeRow as it would be with one more per-episode field."""

    episode: int
    step: int
    episode_return: float
    length: int
    wall_time: float
    mean_q: float = math.nan


def test_a_field_added_to_a_row_reads_as_nan_from_an_older_checkpoint_and_an_older_csv(tmp_path, monkeypatch):
    old = tuple(EpisodeRow(1, 200, -1200.5, 200, 1.5))  # as a checkpoint stores it: a plain tuple
    row = row_from_tuple(LongerRow, old)
    assert row[:5] == old and math.isnan(row.mean_q)
    state = LoopState.from_dict({**LoopState(step=200, episodes=[EpisodeRow(*old)]).to_dict()})
    assert state.episodes == [EpisodeRow(*old)] and state.at_episode_end()

    folder = runs.RunFolder(tmp_path / "run")
    folder.path.mkdir()
    folder.write_records([EpisodeRow(*old)], [])  # an older folder: its CSV without the new column
    monkeypatch.setattr(runs, "EPISODE_COLUMNS", csv_columns(LongerRow))
    table = runs._table(folder.path / runs.EPISODES, runs.EPISODE_COLUMNS)
    assert table["step"].tolist() == [200] and np.isnan(table["mean_q"]).all() and len(table["mean_q"]) == 1


def test_a_checkpoint_round_trips_through_its_type():
    state = LoopState(step=400, episode=2, last_checkpoint=400, wall_time=3.0,
                      episodes=[EpisodeRow(1, 200, -1.0, 200, 1.0), EpisodeRow(2, 400, -2.0, 200, 2.0)],
                      evaluations=[EvaluationRow(400, -1.5, 0.5, "-1.000;-2.000", 2.5)])
    checkpoint = records.Checkpoint({"updates": 3}, {"size": 0}, {"s": 1}, {"s": 2}, state)
    data = checkpoint.to_dict()
    assert all(type(r) is tuple for r in data["state"]["episodes"] + data["state"]["evaluations"])  # plain on disk
    assert records.Checkpoint.from_dict(data) == checkpoint
