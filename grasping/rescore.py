"""A learned re-scorer of grasp candidates: a small PointNet that reads the observed cloud around each grasp.

Contact-GraspNet ranks its grasps poorly (the model card): on held-out scenes the best of its proposals on an
object is a positive far more often than its top-scored one. The re-scorer looks at what the network's
single contact point does not: every observed point inside a box about the hand (in the gripper frame G:
x in +-5 cm, y (closing) in +-8 cm, z (approach) 0-15 cm from the hand base), each with a flag "on the
grasp's own segment", plus four numbers (the generator's score, the width in dm, the approach's
alignment with gravity, the log of the crop's point count). It is trained on the analytic labels
(``grasping.evaluate.scene_labels``: contacts in the friction cone and the hand clear of the true scene)
of the generator's own grasps on training-split views, so it learns which clouds around a hand go with a
grasp that works, unseen geometry included.

A grasp's new score is ``sigmoid(logit) * score ** score_weight``: the re-scorer's probability, tempered by
the generator's score. Not in the paper, and off by default (``ContactGraspNetGenerator(rescorer=...)``,
``grasp_generator.rescore`` in a scenario, ``grasping.evaluate --rescore``): it ranks better on held-out
procedural scenes and worse on the pick experiment's household objects (the model card).

Its training data and training are in :mod:`grasping.rescore_train` (``make rescorer``).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import torch
from scipy.spatial import cKDTree
from torch import nn

from grasping.contact_graspnet.checkpoint import checkpoint_dict, read_checkpoint
from grasping.types import GraspSet

FORMAT = "pickplace.grasp_rescorer"
VERSION = 1
DEFAULT_RESCORER = Path(__file__).resolve().parents[1] / "models" / "contact_graspnet" / "rescorer.pt"
CROP_LO = np.array([-0.05, -0.08, 0.0])
CROP_HI = np.array([0.05, 0.08, 0.15])
"""The crop box in the gripper frame G [m]."""
_CROP_CENTRE_Z = 0.075  # [m] along the approach: the box centre; a ball of _CROP_RADIUS holds the box
_CROP_RADIUS = 0.115
COORD_SCALE = 10.0
"""Crop coordinates are given to the network in dm."""
N_SCALARS = 4


@dataclasses.dataclass
class RescorerConfig:
    crop_points: int = 128          # points per crop (resampled with replacement when fewer)
    point_widths: tuple = (32, 64, 128)  # shared per-point MLP, then a max-pool
    head_widths: tuple = (64, 64)
    score_weight: float = 0.5       # new score = sigmoid(logit) * score ** score_weight

    def __post_init__(self) -> None:
        if self.crop_points < 1:
            raise ValueError(f"RescorerConfig.crop_points must be >= 1, got {self.crop_points}")
        if not self.point_widths or min(self.point_widths) < 1 or (self.head_widths and min(self.head_widths) < 1):
            raise ValueError("RescorerConfig.point_widths must be a non-empty list of widths >= 1 and head_widths "
                             f"widths >= 1, got {list(self.point_widths)} and {list(self.head_widths)}")
        if not self.score_weight >= 0:
            raise ValueError(f"RescorerConfig.score_weight must be >= 0, got {self.score_weight}")

    def to_dict(self) -> dict:
        return {"crop_points": self.crop_points, "point_widths": list(self.point_widths),
                "head_widths": list(self.head_widths), "score_weight": self.score_weight}

    @classmethod
    def from_dict(cls, d: dict, source: str = "config") -> RescorerConfig:
        names = {f.name for f in dataclasses.fields(cls)}
        if set(d) != names:
            raise ValueError(f"{source}: rescorer config keys {sorted(d)}, expected {sorted(names)}")
        return cls(crop_points=int(d["crop_points"]), point_widths=tuple(int(w) for w in d["point_widths"]),
                   head_widths=tuple(int(w) for w in d["head_widths"]), score_weight=float(d["score_weight"]))


def grasp_features(points: np.ndarray, segments: np.ndarray | None, grasps: GraspSet, up: np.ndarray | None,
                   crop_points: int = 128, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Inputs of the re-scorer for ``grasps`` (X in the frame of ``points`` (M, 3), m): crops (N, crop_points,
    4) float32 (x, y, z in G in dm; 1 where the point is on the grasp's own segment) and scalars (N, 4)
    float32 (score, width in dm, <approach, up> (-1: from straight above), log(1 + points in the box) / 5).
    ``up`` (3,): against gravity in the same frame (None: 0 for the third scalar)."""
    n = len(grasps)
    crops = np.zeros((n, crop_points, 4), np.float32)
    counts = np.zeros(n, np.int64)
    if n and len(points):
        tree = cKDTree(points)
        near = tree.query_ball_point(grasps.X[:, :3, 3] + _CROP_CENTRE_Z * grasps.X[:, :3, 2], _CROP_RADIUS)
        rng = np.random.default_rng(seed)
        for i in range(n):
            nb = np.asarray(near[i], dtype=np.int64)
            if len(nb) == 0:
                continue
            P = (points[nb] - grasps.X[i, :3, 3]) @ grasps.X[i, :3, :3]
            inside = np.all((P >= CROP_LO) & (P <= CROP_HI), axis=1)
            P, nb = P[inside], nb[inside]
            counts[i] = len(P)
            if len(P) == 0:
                continue
            k = rng.choice(len(P), crop_points, replace=len(P) < crop_points)
            crops[i, :, :3] = P[k] * COORD_SCALE
            if segments is not None:
                crops[i, :, 3] = segments[nb[k]] == grasps.segment_ids[i]
    along = grasps.X[:, :3, 2] @ np.asarray(up, float) if up is not None else np.zeros(n)
    scalars = np.stack([grasps.scores, grasps.widths * COORD_SCALE, along, np.log1p(counts) / 5.0], axis=1)
    return crops, scalars.astype(np.float32)


class GraspRescorer(nn.Module):
    """crops (B, P, 4), scalars (B, 4) -> logit (B,) that the grasp is a positive."""

    def __init__(self, config: RescorerConfig | None = None):
        super().__init__()
        self.config = config or RescorerConfig()
        layers, width = [], 4
        for i, w in enumerate(self.config.point_widths):
            layers += [nn.Conv1d(width, w, 1)] + ([nn.ReLU()] if i < len(self.config.point_widths) - 1 else [])
            width = w
        self.point = nn.Sequential(*layers)
        layers, width = [], width + N_SCALARS
        for w in self.config.head_widths:
            layers += [nn.Linear(width, w), nn.ReLU()]
            width = w
        self.head = nn.Sequential(*layers, nn.Linear(width, 1))

    def forward(self, crops: torch.Tensor, scalars: torch.Tensor) -> torch.Tensor:
        pooled = self.point(crops.transpose(1, 2)).max(dim=2).values
        return self.head(torch.cat([pooled, scalars], dim=1)).squeeze(1)

    def logits(self, crops: np.ndarray, scalars: np.ndarray, batch: int = 2048) -> np.ndarray:
        self.eval()
        with torch.inference_mode():
            out = [self(torch.from_numpy(crops[b:b + batch]), torch.from_numpy(scalars[b:b + batch]))
                   for b in range(0, len(crops), batch)]
        return torch.cat(out).numpy().astype(np.float64) if out else np.zeros(0)

    def combine(self, scores: np.ndarray, logits: np.ndarray) -> np.ndarray:
        """The new scores: sigmoid(logit) * score ** score_weight."""
        return (1.0 / (1.0 + np.exp(-logits))) * np.clip(scores, 0.0, None) ** self.config.score_weight

    def rescore(self, grasps: GraspSet, points: np.ndarray, segments: np.ndarray | None,
                up: np.ndarray | None) -> GraspSet:
        """``grasps`` with their scores replaced by :meth:`combine`, sorted by the new score."""
        if len(grasps) == 0:
            return grasps
        crops, scalars = grasp_features(points, segments, grasps, up, self.config.crop_points)
        scores = self.combine(grasps.scores, self.logits(crops, scalars))
        return dataclasses.replace(grasps, scores=scores).sorted_by_score()

    def save(self, path: str | Path, metadata: dict | None = None) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        torch.save(checkpoint_dict(FORMAT, self.config.to_dict(), self, metadata, VERSION), path)
        return path

    @classmethod
    def from_checkpoint(cls, path: str | Path | None = None) -> GraspRescorer:
        """Strict load of a file written by :meth:`save` (None: the shipped ``models/contact_graspnet/rescorer.pt``)."""
        path = Path(path) if path else DEFAULT_RESCORER
        data = read_checkpoint(path, fmt=FORMAT, version=VERSION, kind="grasp re-scorer")
        model = cls(RescorerConfig.from_dict(data["config"], str(path)))
        try:
            model.load_state_dict(data["state_dict"], strict=True)
        except RuntimeError as exc:
            raise ValueError(f"{path}: weights do not match its config: {exc}") from exc
        model.metadata = data["metadata"]
        return model.eval()
