"""Shared helpers of the readers and writers: one-line file errors and atomic text writes."""

from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

from .._umask import umask_file_mode
from ..errors import JamstressError


def file_error(path, line: int | None, message: str) -> JamstressError:
    """``<path>:<line>: <message>`` (or ``<path>: <message>``) as a one-line JamstressError."""
    where = f"{path}:{line}" if line is not None else f"{path}"
    text = " ".join(str(message).split())
    return JamstressError(f"{where}: {text}")


def existing_file(path, what: str = "file") -> Path:
    path = Path(path)
    if not path.exists():
        raise JamstressError(f"{path}: no such {what}")
    if path.is_dir():
        raise JamstressError(f"{path}: is a directory, expected a {what}")
    return path


def _check_target(path: Path) -> None:
    if path.is_dir():
        raise JamstressError(f"{path}: is a directory, expected a file name")
    if not path.parent.exists():
        raise JamstressError(f"{path}: directory {path.parent} does not exist")


@contextmanager
def atomic_texts(*paths):
    """Write several text files all-or-nothing.

    Yields one open text handle per path (temporary files beside each target); only when the
    block succeeds are they renamed onto the targets, so a failure leaves no partial file and
    any existing targets untouched.
    """
    targets = [Path(p) for p in paths]
    for t in targets:
        _check_target(t)
    temps, handles = [], []
    mode = umask_file_mode()
    try:
        for t in targets:
            fd, tmp = tempfile.mkstemp(prefix=f".{t.name}.", suffix=".tmp", dir=t.parent)
            os.fchmod(fd, mode)  # mkstemp's 0600 would make the files private to their owner
            temps.append(tmp)
            handles.append(os.fdopen(fd, "w"))
        yield handles
        for h in handles:
            h.close()
        for tmp, t in zip(temps, targets):
            os.replace(tmp, t)
        temps = []
    finally:
        for h in handles:
            if not h.closed:
                h.close()
        for tmp in temps:
            if os.path.exists(tmp):
                os.unlink(tmp)
