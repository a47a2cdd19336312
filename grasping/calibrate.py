"""Score thresholds for a checkpoint whose scores are not the paper's contact confidence.

    python -m grasping.calibrate CHECKPOINT [--data .cache/grasping/datasets/heldout_mixed] [--views 48]

The paper keeps a contact when its score is above 0.23 (0.19 for an object with too few). A network trained
with ``score_target: grasp`` (:mod:`grasping.contact_graspnet.losses`) scores whether its own grasp at a point is
good, which is rarer: its scores run lower and the paper's thresholds keep almost nothing. This finds the
thresholds that keep the same share of the network's output points as 0.23 and 0.19 keep for the shipped
(paper-target) network on the same kind of views, ``KEEP``, and writes them into the checkpoint's metadata
(``inference``, the InferenceConfig it carries, with these two thresholds; ``calibration``: how they were
found); the file is re-signed and replaced atomically. ``ContactGraspNetGenerator.from_checkpoint`` then
uses them unless given others.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np
import torch

from grasping.contact_graspnet.settings import NORM_STATISTICS
from grasping.files import replace_atomically

KEEP = (0.044, 0.052)
"""Shares of output points at or above 0.23 and 0.19 for the shipped network on 48 views of the mixed
held-out procedural scenes (4.43 % and 5.19 %, measured 2026-12-22)."""
DEFAULT_DATA = ".cache/grasping/datasets/heldout_mixed"


def output_scores(model, data: str | Path, views: int = 48, seed: int = 777, statistics: str = "running"
                  ) -> np.ndarray:
    """The network's scores (sigmoid) at its output points on ``views`` views of a scene dataset (fixed draw),
    with batch norm's ``statistics`` (ContactGraspNet.forward)."""
    from grasping.train import SceneViews, make_batch

    scenes = SceneViews(data)
    idx = sorted(np.random.default_rng(seed).choice(len(scenes), min(views, len(scenes)), replace=False))
    rng, out = np.random.default_rng(12345), []
    model.eval()
    with torch.no_grad():
        for i in idx:
            x, *_ = make_batch(scenes, [int(i)], model.config.n_points, rng, torch.device("cpu"))
            out.append(torch.sigmoid(model(x, statistics=statistics).score_logits[0]).numpy())
    return np.concatenate(out)


def thresholds(scores: np.ndarray, keep: tuple[float, float] = KEEP) -> tuple[float, float]:
    """(score_threshold, fallback_threshold): the scores at or above which the shares ``keep`` of ``scores`` lie."""
    if not len(scores) or not np.isfinite(scores).all():
        raise ValueError("scores: expected a non-empty array of finite numbers")
    if not 0 < keep[0] <= keep[1] < 1:
        raise ValueError(f"keep: expected 0 < share at the threshold <= share at the fallback < 1, got {keep}")
    hi, lo = (float(np.quantile(scores, 1.0 - k)) for k in keep)
    return hi, min(lo, hi)


def calibrate(checkpoint: str | Path, data: str | Path = DEFAULT_DATA, views: int = 48,
              norm_statistics: str | None = None) -> dict:
    """Measure and write the thresholds of ``checkpoint`` (module docstring) with the batch-norm statistics it
    carries, or ``norm_statistics`` (then written too); returns the two thresholds."""
    from grasping.contact_graspnet.checkpoint import save_checkpoint
    from grasping.contact_graspnet.model import ContactGraspNet
    from grasping.contact_graspnet.settings import checkpoint_inference

    path = Path(checkpoint)
    model = ContactGraspNet.from_checkpoint(path)
    metadata = dict(model.metadata)
    carried = checkpoint_inference(metadata, where=f"{path}: inference.")
    if norm_statistics is not None:
        carried = dataclasses.replace(carried, norm_statistics=norm_statistics)
    hi, lo = thresholds(output_scores(model, data, views, statistics=carried.norm_statistics))
    metadata["inference"] = dataclasses.replace(carried, score_threshold=round(hi, 5),
                                                fallback_threshold=round(lo, 5)).to_dict()
    metadata["calibration"] = {"keep": list(KEEP), "data": str(data), "views": views}
    replace_atomically(path, lambda tmp: save_checkpoint(model, tmp, metadata))
    return {k: metadata["inference"][k] for k in ("score_threshold", "fallback_threshold")}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m grasping.calibrate", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("checkpoint")
    p.add_argument("--data", default=DEFAULT_DATA, help="a scene dataset (grasping.data.generate scenes)")
    p.add_argument("--views", type=int, default=48)
    p.add_argument("--norm-statistics", choices=NORM_STATISTICS, default=None,
                   help="batch-norm statistics to run the checkpoint with, written with the thresholds "
                        "(default: the checkpoint's)")
    a = p.parse_args(argv)
    if a.views < 1:
        raise SystemExit(f"--views must be >= 1, got {a.views}")
    found = calibrate(a.checkpoint, a.data, a.views, a.norm_statistics)
    print(f"{a.checkpoint}: score_threshold {found['score_threshold']}, fallback_threshold "
          f"{found['fallback_threshold']} (keep {KEEP[0]:.1%} / {KEEP[1]:.1%} of output points)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
