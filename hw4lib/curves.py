"""Live curves: TensorBoard events beside a run's CSVs, for ``tensorboard --logdir`` while it trains.

A logging switch (``--tensorboard auto|on|off``): it changes no number of the run, so no config holds it, and
nothing in hw4lib reads the events (the CSVs stay the record)."""

from __future__ import annotations

import time

from .errors import UsageError
from .records import EpisodeRow, EvaluationRow
from .runs import RunFolder

TENSORBOARD = ("auto", "on", "off")
UPDATE_TAGS = {"critic_loss": "update/critic_loss", "actor_loss": "update/actor_loss", "q": "update/mean_q"}


def _summary_writer() -> type | None:
    """torch's ``SummaryWriter``, or None where the ``tensorboard`` package (an optional extra) is not installed."""
    try:
        import tensorboard  # noqa: F401  (torch.utils.tensorboard needs it: asked first, so its absence shows)
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        return None
    return SummaryWriter


def tensorboard_events(switch: str = "auto") -> bool:
    """Whether training writes TensorBoard events: "auto" where ``tensorboard`` is installed, "on" (refused in one
    line where it is not), "off" never. A logging switch: it changes no number of the run, so no config holds it."""
    if switch not in TENSORBOARD:
        raise UsageError(f"tensorboard must be one of {', '.join(TENSORBOARD)}, got {switch!r}")
    if switch == "off":
        return False
    if _summary_writer() is not None:
        return True
    if switch == "on":
        raise UsageError("--tensorboard on, but the tensorboard package is not installed here: pip install "
                         "'tensorboard>=2.15' (the extra: pip install -e '.[tensorboard]'), or use --tensorboard "
                         "auto or off")
    return False


class LiveCurves:
    """The run's scalars as TensorBoard event files in its ``events/`` folder, for ``tensorboard --logdir`` while it
    trains; the CSVs stay the record that everything else reads. At each training episode's end, at its env step:
    ``train/episode_return`` and ``train/episode_length`` (its episodes.csv row), ``time/steps_per_second`` (env
    steps over wall time since the episode end before, from the same rows: evaluations and checkpoints included),
    and the means over the episode's updates of ``update/critic_loss``, ``update/actor_loss`` (the updates that
    stepped the actor) and ``update/mean_q``; at each evaluation ``eval/mean_return`` and ``eval/std_return`` (its
    evaluations.csv row). A stretch continued from a checkpoint at step S opens its event file with TensorBoard's
    purge at S + 1: the reader drops what a stopped or killed stretch wrote past the checkpoint, so no step appears
    twice. Events go to disk from a background thread, every 10 s and before each checkpoint; nothing here touches
    a generator or a computed value. Without a writer (switched off) every call does nothing."""

    def __init__(self, writer=None) -> None:
        self.writer = writer
        self.sums: dict[str, float] = {}
        self.counts: dict[str, int] = {}

    @classmethod
    def open(cls, folder: RunFolder, from_step: int) -> "LiveCurves":
        # TensorBoard reads a folder's event files in name order, and a name starts with the second it was made
        # in: a new file made in the newest one's second could sort before it, and its purge be read too early
        newest, deadline = folder.newest_events_second(), time.monotonic() + 2.0
        while int(time.time()) <= newest and time.monotonic() < deadline:
            time.sleep(0.05)
        return cls(_summary_writer()(str(folder.events_dir()), purge_step=from_step + 1, flush_secs=10))

    def update(self, info: dict[str, float]) -> None:
        if self.writer is not None:
            for key, value in info.items():
                self.sums[key] = self.sums.get(key, 0.0) + value
                self.counts[key] = self.counts.get(key, 0) + 1

    def episode(self, rows: list[EpisodeRow]) -> None:
        """A training episode ended: its row is the last of ``rows`` (episodes.csv's)."""
        if self.writer is None:
            return
        row = rows[-1]
        before = rows[-2] if len(rows) > 1 else EpisodeRow(0, 0, 0.0, 0, 0.0)
        self.writer.add_scalar("train/episode_return", row.episode_return, row.step)
        self.writer.add_scalar("train/episode_length", row.length, row.step)
        if row.wall_time > before.wall_time:
            self.writer.add_scalar("time/steps_per_second",
                                   (row.step - before.step) / (row.wall_time - before.wall_time), row.step)
        for key, tag in UPDATE_TAGS.items():
            if self.counts.get(key):
                self.writer.add_scalar(tag, self.sums[key] / self.counts[key], row.step)
        self.sums.clear()
        self.counts.clear()

    def evaluation(self, row: EvaluationRow) -> None:
        if self.writer is not None:
            self.writer.add_scalar("eval/mean_return", row.mean_return, row.step)
            self.writer.add_scalar("eval/std_return", row.std_return, row.step)

    def flush(self) -> None:
        """Every event so far on disk: before a checkpoint, so a kill after it loses none at or before its step."""
        if self.writer is not None:
            self.writer.flush()

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
