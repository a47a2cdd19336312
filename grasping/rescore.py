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

    python -m grasping.rescore data --data .cache/grasping/datasets/train --scenes 600 --passes 2 \\
        --out .cache/grasping/rescore/train --workers 2
    python -m grasping.rescore data --data .cache/grasping/datasets/heldout_val --passes 8 \\
        --out .cache/grasping/rescore/val --workers 2
    python -m grasping.rescore train --data .cache/grasping/rescore/train --val .cache/grasping/rescore/val \\
        --out models/contact_graspnet/rescorer.pt
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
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


# ---------------------------------------------------------------- training data and training

def _data_task(task: tuple) -> dict:
    """One scene file -> the generator's grasps on its first ``views`` views, their crops and labels."""
    path, checkpoint, passes, views, crop_points, cache = task
    from grasping.cloud import up_in_camera
    from grasping.data import scenes as S
    from grasping.evaluate import SceneGeometry, scene_labels

    gen = _cached_generator(checkpoint, passes)
    data = S.load_scene(path)
    scene = S.scene_from_file(data)
    geo = SceneGeometry(scene, cache)
    n_gt = np.bincount(scene.grasp_object, minlength=len(scene.object_ids))
    scene_index = int(Path(path).stem.split("_")[-1])
    parts = []
    for v in range(min(views, data["points"].shape[0])):
        points = data["points"][v].astype(np.float64)
        segments = data["segments"][v].astype(np.int64) - 1  # -1: table
        X_WC = data["X_WC"][v]
        up = up_in_camera(X_WC[:3, :3])
        g = gen.predict(points, segments=segments, seed=scene_index * 10 + v, up_C=up)
        g = g.select(g.segment_ids >= 0)  # may be empty: the scene still gets its (empty) file
        labels = scene_labels(geo, np.einsum("ij,njk->nik", X_WC, g.X), g.widths)
        crops, scalars = grasp_features(points, segments, g, up, crop_points)
        parts.append({"pts": crops, "scal": scalars, "y": labels["positive"], "seg": g.segment_ids,
                      "view": np.full(len(g), v), "n_gt": n_gt[g.segment_ids],
                      "scene": np.full(len(g), scene_index)})
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


_GENERATORS: dict = {}


def _cached_generator(checkpoint: str | None, passes: int):
    key = (checkpoint, passes)
    if key not in _GENERATORS:
        from grasping.contact_graspnet.checkpoint import DEFAULT_CHECKPOINT
        from grasping.evaluate import load_generators

        _GENERATORS[key] = load_generators(checkpoint or str(DEFAULT_CHECKPOINT), baseline=False,
                                           forward_passes=passes)["contact_graspnet"]
    return _GENERATORS[key]


def make_data(data_dir: Path, out: Path, n_scenes: int | None = None, passes: int = 2, views: int = 1,
              checkpoint: str | None = None, crop_points: int = 128, workers: int = 1, executor: str = "local",
              cache: str | Path | None = None, progress: bool = True) -> int:
    """Write one ``scene_XXXXXX.npz`` of re-scorer examples per scene file of ``data_dir`` into ``out``
    (skips scenes already written, so an interrupted run resumes). Returns the number of examples written."""
    from tqdm import tqdm

    from grasping.data import scenes as S
    from grasping.parallel import map_tasks

    if views < 1:
        raise ValueError(f"views must be >= 1, got {views}")
    files = sorted(f for f in Path(data_dir).glob("scene_*.npz") if ".tmp" not in f.name)[:n_scenes]
    if not files:
        raise FileNotFoundError(f"no scene_*.npz files in {data_dir}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    todo = [f for f in files if not (out / f.name).is_file()]
    cache = str(cache or S.DEFAULT_CACHE)
    tasks = [(str(f), checkpoint, passes, views, crop_points, cache) for f in todo]
    written = 0
    bar = tqdm(total=len(tasks), desc="re-scorer data", file=sys.stderr, disable=not progress)
    for i, result in map_tasks(_data_task, tasks, executor=executor, workers=workers):
        tmp = out / f"{todo[i].stem}.tmp.npz"
        np.savez(tmp, **result)
        tmp.rename(out / todo[i].name)
        written += len(result["y"])
        bar.update()
    bar.close()
    return written


def load_data(data_dir: str | Path) -> dict:
    files = sorted(f for f in Path(data_dir).glob("scene_*.npz") if ".tmp" not in f.name)
    if not files:
        raise FileNotFoundError(f"no re-scorer examples (scene_*.npz) in {data_dir}")
    parts = [dict(np.load(f)) for f in files]
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def top1_precision(data: dict, scores: np.ndarray) -> float:
    """Mean over (scene, view, segment) groups of the label of the group's best-scored example."""
    key = (data["scene"].astype(np.int64) * 100 + data["view"]) * 1000 + data["seg"]
    order = np.lexsort((-scores, key))
    first = order[np.r_[True, key[order][1:] != key[order][:-1]]]
    return float(np.mean(data["y"][first]))


def train_rescorer(data: dict, epochs: int = 6, batch: int = 256, lr: float = 1e-3, seed: int = 0,
                   config: RescorerConfig | None = None, val: dict | None = None, log=print) -> GraspRescorer:
    """Binary cross-entropy on the analytic labels, Adam with a cosine schedule, random 180 deg turns of
    each crop about the approach axis (the hand's symmetry). Logs the top-1 precision of the training
    scenes held out (a tenth) and of ``val`` after each epoch."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    scenes = np.unique(data["scene"])
    held = np.isin(data["scene"], rng.choice(scenes, max(1, len(scenes) // 10), replace=False))
    model = GraspRescorer(config)
    P = torch.from_numpy(data["pts"][~held].astype(np.float32))
    S = torch.from_numpy(data["scal"][~held].astype(np.float32))
    Y = torch.from_numpy(data["y"][~held].astype(np.float32))
    checks = {"held-out training scenes": {k: v[held] for k, v in data.items()}}
    if val is not None:
        checks["val"] = val
    for name, d in checks.items():
        log(f"{name}: {len(d['y'])} examples, top-1 by the generator's score {top1_precision(d, d['scal'][:, 0]):.4f}")
    n = len(Y)
    if n == 0:
        raise ValueError("no training examples")
    steps = epochs * ((n + batch - 1) // batch)
    optimiser = torch.optim.Adam(model.parameters(), lr=lr)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimiser, steps)
    loss_fn = nn.BCEWithLogitsLoss()
    for epoch in range(epochs):
        t0, total = time.perf_counter(), 0.0
        model.train()
        for b, idx in enumerate(torch.randperm(n).split(batch)):
            crops = P[idx].clone()
            turn = torch.rand(len(idx)) < 0.5
            crops[turn, :, :2] *= -1
            loss = loss_fn(model(crops, S[idx]), Y[idx])
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            schedule.step()
            total += loss.item() * len(idx)
        parts = [f"epoch {epoch + 1}/{epochs}: loss {total / n:.4f}"]
        for name, d in checks.items():
            new = model.combine(d["scal"][:, 0].astype(np.float64), model.logits(d["pts"].astype(np.float32),
                                                                                 d["scal"].astype(np.float32)))
            parts.append(f"{name} top-1 {top1_precision(d, new):.4f}")
        log(", ".join(parts) + f" ({time.perf_counter() - t0:.0f} s)")
    return model.eval()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m grasping.rescore", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    d = sub.add_parser("data", help="the generator's grasps on dataset views, their crops and analytic labels")
    d.add_argument("--data", required=True, help="a scene dataset (grasping.data.generate scenes)")
    d.add_argument("--out", required=True)
    d.add_argument("--scenes", type=int, default=None, help="the first N scene files (default all)")
    d.add_argument("--views", type=int, default=1, help="views per scene")
    d.add_argument("--passes", type=int, default=2, help="Contact-GraspNet forward passes per view")
    d.add_argument("--checkpoint", default=None, help="Contact-GraspNet checkpoint (default: the shipped one)")
    d.add_argument("--workers", type=int, default=1)
    d.add_argument("--executor", default="local", choices=["serial", "local", "ray"])
    d.add_argument("--cache", default=None, help="annotation cache (default .cache/grasping)")
    t = sub.add_parser("train", help="train the re-scorer on examples written by 'data'")
    t.add_argument("--data", required=True)
    t.add_argument("--val", default=None, help="examples of a held-out split, to report")
    t.add_argument("--out", required=True, help="checkpoint to write")
    t.add_argument("--epochs", type=int, default=6)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--threads", type=int, default=0)
    a = p.parse_args(argv)
    if a.command == "data":
        for name in ("views", "passes", "workers"):
            if getattr(a, name) < 1:
                raise SystemExit(f"--{name} must be >= 1, got {getattr(a, name)}")
        n = make_data(Path(a.data), Path(a.out), a.scenes, a.passes, a.views, a.checkpoint, workers=a.workers,
                      executor=a.executor, cache=a.cache)
        print(f"{n} examples written to {a.out}")
        return 0
    if a.epochs < 1:
        raise SystemExit(f"--epochs must be >= 1, got {a.epochs}")
    if a.threads:
        torch.set_num_threads(a.threads)
    t0 = time.perf_counter()
    model = train_rescorer(load_data(a.data), a.epochs, seed=a.seed, val=load_data(a.val) if a.val else None)
    out = model.save(a.out, {"data": str(a.data), "val": a.val, "epochs": a.epochs, "seed": a.seed,
                             "wall_s": round(time.perf_counter() - t0, 1)})
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
