"""BENCHMARKS.md helpers shared by every bench script (grasping's and pickplace's): the machine line and
replacing one ``## `` section while leaving the others alone."""

from __future__ import annotations

import os
import platform
from pathlib import Path


def cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo (platform's processor string where that is unreadable)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def machine() -> str:
    """CPU model, core count, Python version and the 1-minute load average now."""
    return (f"{cpu_model()}, {os.cpu_count()} cores, Python {platform.python_version()} "
            f"(1-min load {os.getloadavg()[0]:.1f} at start)")


def write_section(path: Path, section: str) -> None:
    """Replace the section of ``path`` whose heading is ``section``'s first line (``## ...``) up to the next
    ``## `` heading, or append it; a missing file starts as ``# Benchmarks``. Sections stay one blank
    line apart."""
    heading = section.splitlines()[0] if section else ""
    if not heading.startswith("## "):
        raise ValueError(f"a BENCHMARKS section must start with a '## ' heading, got {heading!r}")
    body = section.strip("\n") + "\n"
    old = path.read_text() if path.exists() else "# Benchmarks\n"
    lines = old.splitlines(keepends=True)
    start = next((i for i, line in enumerate(lines) if line.rstrip() == heading), None)
    if start is None:
        path.write_text(old.rstrip("\n") + "\n\n" + body)
        return
    end = next((i for i in range(start + 1, len(lines)) if lines[i].startswith("## ")), len(lines))
    rest = "".join(lines[end:])
    path.write_text("".join(lines[:start]) + body + ("\n" + rest if rest else ""))
