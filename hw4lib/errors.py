"""The one base class of the failures a user can act on from the message alone."""

from __future__ import annotations


class UserFacingError(RuntimeError):
    """The run cannot go on for a reason its message names, with what to do (no GL backend, a
    non-finite loss, missing TeX, seeds of a sweep that failed). The CLI prints the message, not a
    traceback, and exits 1; every other ``RuntimeError`` is a bug and keeps its traceback."""
