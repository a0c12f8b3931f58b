"""The two base classes of the failures a user can act on from the message alone, and the name those
messages, usage lines and hints give the program."""

from __future__ import annotations

# the one source of the program's name in every usage line and hint; the single-file .py (hw4lib.bundle)
# rewrites these two lines to name its own file and to leave out `report`, which needs the notebooks
PROG = "python -m hw4lib"
STANDALONE = False


class UsageError(ValueError):
    """Bad input: a flag, a config value, a sweep file, a run folder that cannot be used as asked. The CLI
    prints the message and exits 2, with nothing written; every other ``ValueError`` is a bug and keeps its
    traceback. A ``ValueError`` still, so ``except ValueError`` around library calls keeps working."""


class UserFacingError(RuntimeError):
    """The run cannot go on for a reason its message names, with what to do (no GL backend, a
    non-finite loss, missing TeX, seeds of a sweep that failed). The CLI prints the message, not a
    traceback, and exits 1; every other ``RuntimeError`` is a bug and keeps its traceback."""


class RunFolderError(UsageError):
    """A run folder that is missing, foreign, incomplete or corrupted."""


class NoSpaceError(UserFacingError):
    """A run file could not be written for want of space on its device (ENOSPC, or EDQUOT: over a quota); the
    message names the file. What was written before stays whole, the last checkpoint included: every file but
    a CSV's appended rows is replaced atomically, and a torn last row is never read (``read_csv``)."""
