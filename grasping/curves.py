"""Training curves of a run: the loss terms of ``log.csv`` (train, smoothed, and held-out) against iteration.

    python -m grasping.curves .cache/grasping/runs/cpu_small/log.csv --out training_curves.png
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

TERMS = [("total", "total loss"), ("score", "score BCE (top-k)"), ("add_s", "ADD-S (m)"), ("width", "width-bin BCE")]


def read_log(path: str | Path) -> dict[str, np.ndarray]:
    """Columns of a training ``log.csv`` as float arrays (NaN where a row has no value, e.g. validation)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no training log at {path}")
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise ValueError(f"{path}: no rows")
    missing = [k for k in ["step"] + [t for t, _ in TERMS] if k not in rows[0]]
    if missing:
        raise ValueError(f"{path}: missing column(s) {', '.join(missing)}; expected a grasping.train log.csv")
    return {k: np.array([float(r[k]) if r.get(k) not in (None, "") else np.nan for r in rows]) for k in rows[0]}


def plot_curves(log: dict[str, np.ndarray], out: str | Path, smooth: int = 50, title: str = "") -> Path:
    """2 x 2 panels (total, score, ADD-S, width): train loss as a running mean over ``smooth`` logged rows,
    held-out loss (``val_*``) as markers."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    step = log["step"]
    order = np.argsort(step, kind="stable")
    fig, axes = plt.subplots(2, 2, figsize=(9, 6), sharex=True)
    for ax, (key, label) in zip(axes.ravel(), TERMS, strict=True):
        y = log[key][order]
        k = max(1, min(smooth, len(y)))
        running = np.convolve(y, np.ones(k) / k, mode="valid")
        ax.plot(step[order], y, color="tab:blue", alpha=0.15, lw=0.5)
        ax.plot(step[order][k - 1:], running, color="tab:blue", label=f"train (mean of {k})")
        val = log.get(f"val_{key}")
        if val is not None and np.isfinite(val).any():
            m = np.isfinite(val[order])
            ax.plot(step[order][m], val[order][m], "o-", color="tab:orange", ms=3, label="held-out")
        ax.set_title(label)
        ax.grid(alpha=0.3)
        lo, hi = np.nanpercentile(y, [1, 99])
        pad = 0.1 * (hi - lo) if hi > lo else 0.1 * abs(hi) + 1e-3
        ax.set_ylim(max(0.0, lo - pad), hi + pad)
    for ax in axes[1]:
        ax.set_xlabel("iteration")
    axes[0, 0].legend(fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m grasping.curves", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log", help="a run's log.csv")
    p.add_argument("--out", default="training_curves.png")
    p.add_argument("--smooth", type=int, default=50, help="running mean over this many logged rows")
    p.add_argument("--title", default="")
    a = p.parse_args(argv)
    if a.smooth < 1:
        raise SystemExit(f"--smooth must be >= 1, got {a.smooth}")
    print(plot_curves(read_log(a.log), a.out, a.smooth, a.title))
    return 0


if __name__ == "__main__":
    sys.exit(main())
