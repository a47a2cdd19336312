"""Files that readers in other processes may open at any moment: written whole or not at all; JSON-lines
files that long runs append to and resume from."""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Callable
from pathlib import Path

log = logging.getLogger(__name__)


def replace_atomically(path: str | Path, write: Callable[[Path], None]) -> None:
    """``write(tmp)`` writes the new content to a temporary path beside ``path``, which then replaces ``path`` in
    one rename: ``path`` holds its old content or the whole new one, whoever reads it and whenever the process is
    killed."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    write(tmp)
    os.replace(tmp, path)


def write_atomically(path: str | Path, text: str) -> None:
    """``text`` into ``path`` (:func:`replace_atomically`), flushed to disk before the rename."""
    def write(tmp: Path) -> None:
        with open(tmp, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())

    replace_atomically(path, write)


def append_line(path: str | Path, line: str) -> None:
    """Append ``line`` (text ending in a newline) with a single write and wait until it is on disk (fsync): a kill
    leaves every earlier line intact and at most this one torn (:func:`drop_torn_tail` removes it on resume)."""
    data = line.encode()
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        written = os.write(fd, data)
        while written < len(data):  # a regular file takes it at once; a short write is finished, never dropped
            written += os.write(fd, data[written:])
        os.fsync(fd)
    finally:
        os.close(fd)


def read_jsonl(path: str | Path) -> list[dict]:
    """The rows of a JSON-lines file ([] where there is none); a line that is not JSON is a ValueError naming the
    file and the line."""
    if not Path(path).is_file():
        return []
    rows = []
    for i, line in enumerate(Path(path).read_text().splitlines()):
        if line.strip():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError as e:
                raise ValueError(f"{path}:{i + 1}: not a JSON line ({e}); remove the broken line to resume") from None
    return rows


def drop_torn_tail(path: str | Path) -> bool:
    """Remove a last line that an interrupted append left unfinished (no newline, not JSON), so that a resumed
    run redoes what it held; True if one was removed. Broken lines elsewhere are left for :func:`read_jsonl` to
    report."""
    path = Path(path)
    if not path.is_file():
        return False
    data = path.read_bytes()
    if not data or data.endswith(b"\n"):
        return False
    start = data.rfind(b"\n") + 1
    try:
        json.loads(data[start:])
        return False  # complete, only its newline is missing
    except (json.JSONDecodeError, UnicodeDecodeError):
        pass
    with open(path, "r+b") as f:
        f.truncate(start)
    log.warning("%s: dropped an unfinished last line (%d bytes) left by an interrupted run; it is redone",
                path, len(data) - start)
    return True
