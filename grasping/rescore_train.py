"""Training data and training of the grasp re-scorer (:mod:`grasping.rescore`): the generator's own grasps on
training-split views, the observed cloud around each hand and its analytic label, then the network.

    python -m grasping.rescore_train data --data .cache/grasping/datasets/train --scenes 600 --passes 2 \\
        --out .cache/grasping/rescore/train --workers 2
    python -m grasping.rescore_train data --data .cache/grasping/datasets/heldout_val --passes 8 \\
        --out .cache/grasping/rescore/val --workers 2
    python -m grasping.rescore_train train --data .cache/grasping/rescore/train --val .cache/grasping/rescore/val \\
        --out models/contact_graspnet/rescorer.pt
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

from grasping.rescore import GraspRescorer, RescorerConfig, grasp_features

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
    p = argparse.ArgumentParser(prog="python -m grasping.rescore_train", description=__doc__,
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
