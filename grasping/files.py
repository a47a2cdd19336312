"""Files that readers in other processes may open at any moment: written whole or not at all."""

from __future__ import annotations

import os
from pathlib import Path


def write_atomically(path: str | Path, text: str) -> None:
    """``path`` holds either its old content or all of ``text``, never a part, whenever the process is killed
    and whoever reads it meanwhile (a temporary file beside it, flushed to disk, then renamed over it)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
