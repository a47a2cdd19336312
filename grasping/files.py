"""Files that readers in other processes may open at any moment: written whole or not at all."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path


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
