"""The two base classes of the failures a user can act on from the message alone."""

from __future__ import annotations


class UsageError(ValueError):
    """Bad input: a flag, a config value, a sweep file, a run folder that cannot be used as asked. The CLI
    prints the message and exits 2, with nothing written; every other ``ValueError`` is a bug and keeps its
    traceback. A ``ValueError`` still, so ``except ValueError`` around library calls keeps working."""


class UserFacingError(RuntimeError):
    """The run cannot go on for a reason its message names, with what to do (no GL backend, a
    non-finite loss, missing TeX, seeds of a sweep that failed). The CLI prints the message, not a
    traceback, and exits 1; every other ``RuntimeError`` is a bug and keeps its traceback."""
