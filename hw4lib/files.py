"""Files that a kill or a full disk cannot leave half-written: atomic replacement (temporary file, fsync,
rename), JSON that refuses to read a torn file, and CSVs appended row by row whose torn last line is never
read. Nothing here knows what a run is; ``runs.RunFolder`` names the files and their schema."""

from __future__ import annotations

import csv
import errno
import io
import json
import os
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from .errors import NoSpaceError, RunFolderError

NO_SPACE = (errno.ENOSPC, errno.EDQUOT)


@contextmanager
def space_for(path: Path) -> Iterator[None]:
    """An ``OSError`` for want of space inside the block raised as a ``NoSpaceError`` naming ``path``: the error
    a failed ``write`` gives names no file, and a full disk is the user's to fix, not a traceback."""
    try:
        yield
    except OSError as exc:
        if exc.errno not in NO_SPACE:
            raise
        raise NoSpaceError(f"no space left on the device for {exc.filename or path}") from None


def atomic_write_bytes(path: Path, data: bytes) -> None:
    path = Path(path)
    with space_for(path):
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
            os.chmod(tmp, 0o644)  # mkstemp makes 0600; run folders are meant to be shared
            os.replace(tmp, path)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise


def write_json(path: Path, data: dict[str, Any]) -> None:
    atomic_write_bytes(path, (json.dumps(data, indent=2, sort_keys=False) + "\n").encode())


def read_json(path: Path) -> dict[str, Any]:
    """A run file written by ``write_json``; one that is not JSON (torn where renames are not atomic, or cut by
    hand) is refused in one line naming it, never read as empty."""
    try:
        return json.loads(Path(path).read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        where = f"{exc.msg}: line {exc.lineno}, column {exc.colno}" if isinstance(exc, json.JSONDecodeError) \
            else "not text"
        raise RunFolderError(f"{path} is not valid JSON ({where}): torn by a crash or cut by hand; put back a "
                             f"whole copy of it, or remove {Path(path).parent} and train it again") from None


def _csv_text(columns: Sequence[str], rows: Sequence[tuple]) -> str:
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(columns)
    writer.writerows(rows)
    return out.getvalue()


def write_csv(path: Path, columns: Sequence[str], rows: Sequence[tuple]) -> None:
    atomic_write_bytes(path, _csv_text(columns, rows).encode())


def append_csv_row(path: Path, columns: Sequence[str], row: tuple) -> None:
    """Live progress between checkpoints; the checkpoint rewrites the file whole."""
    new = not Path(path).exists()
    with space_for(path), open(path, "a", newline="") as f:
        writer = csv.writer(f, lineterminator="\n")
        if new:
            writer.writerow(columns)
        writer.writerow(row)


def read_csv(path: Path) -> dict[str, np.ndarray]:
    """Columns of a run CSV as numpy arrays (``returns`` stays a list of arrays).

    A last line without its newline is a row still being appended (or torn by a power
    loss): it is left out, so a reader of a live run never sees half a row."""
    text = Path(path).read_text()
    if not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    reader = csv.DictReader(io.StringIO(text, newline=""))
    rows = list(reader)
    columns = reader.fieldnames or []
    out: dict[str, Any] = {}
    for name in columns:
        if name == "returns":
            out[name] = [np.array([float(x) for x in r[name].split(";") if x]) for r in rows]
        else:
            out[name] = np.array([float(r[name]) for r in rows])
    return out
