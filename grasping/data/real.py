"""Real-object evaluation data: the household meshes of ``models/objects``, never trained on, in table views.

The objects are split once into *tune* and *test* (``models/objects/evaluation_split.csv``, written before
any measurement on them): settings are chosen on tune, figures are reported on test. Each object's
``visual.obj`` is imported into a cache of its own (default ``.cache/grasping/real``, ids ``mesh-<name>``)
and annotated there as any training object is, which gives the ground-truth grasps of the evaluation.

Two kinds of dataset (the scene files of :mod:`grasping.data.scenes`, read by :mod:`grasping.evaluate`):

- ``single``: one object at a random stable pose near the centre of a 1.6 m table (one that holds an annotated
  grasp clear of the table: a user does not ask the hand for a grasp that cannot exist; objects with no such
  pose, a plate lying flat or a can wider than the hand opens, get no single views), ``views`` tripod views
  per object: a camera ``TRIPOD_DISTANCE`` (0.6-1.2 m) from the object, 20-65 deg above the table plane,
  from any side, aimed within 3 cm of the object. The whole 640 x 480 frame is kept (no subsampling):
  the table fills most of it, as a user's camera sees it.
- ``clutter``: 5-8 objects of the split at random stable poses (the training scenes' placement), seen by
  the same tripod camera, full frame.

Scene and view seeds come from (seed, kind, index), so a dataset is the same on every machine up to
floating-point rounding.
"""

from __future__ import annotations

import csv
import json
import sys
import time
from pathlib import Path

import numpy as np

from grasping.data import labels as lab
from grasping.data import render
from grasping.data import scenes as S
from grasping.data.annotate import ANNOTATION_VERSION, DEFAULT_CACHE, mesh_dir
from grasping.data.objects import MESH_PREFIX
from grasping.files import write_atomically

OBJECTS_DIR = Path(__file__).resolve().parents[2] / "models" / "objects"
SPLIT_FILE = OBJECTS_DIR / "evaluation_split.csv"
REAL_CACHE = DEFAULT_CACHE / "real"
SPLITS = ("tune", "test")
KINDS = {"single": 1, "clutter": 2}
REAL_TABLE_SIZE = 1.6
"""Edge (m) of the table of the real-object views: large enough to fill a tripod camera's frame."""
REAL_TABLE_TILES = 32
"""The table as 32 x 32 squares of 5 cm: the camera stands above it, and the renderer drops a triangle with
a corner behind the camera."""
TRIPOD_DISTANCE = (0.6, 1.2)
TRIPOD_ELEVATION_DEG = (20.0, 65.0)
AIM_JITTER = 0.03
CLUTTER_OBJECTS = (5, 8)
REAL_DATASET_VERSION = 3
"""3: a single object rests in a pose the hand can grasp it in, objects with none have no single views;
2: the table in tiles (1 lost it in views from above it)."""


def load_split(path: str | Path = SPLIT_FILE) -> dict[str, dict]:
    """{object name: {"split": "tune" | "test", "category": ...}} from the split file."""
    path = Path(path)
    rows = list(csv.DictReader(path.open()))
    out = {}
    for i, r in enumerate(rows, start=2):
        if r.get("split") not in SPLITS:
            raise ValueError(f"{path}:{i}: split {r.get('split')!r}, expected one of {SPLITS}")
        if r["name"] in out:
            raise ValueError(f"{path}:{i}: object {r['name']!r} listed twice")
        out[r["name"]] = {"split": r["split"], "category": r["category"]}
    return out


def object_names(split: str, path: str | Path = SPLIT_FILE) -> list[str]:
    """Names of the objects of one split, sorted."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    return sorted(n for n, r in load_split(path).items() if r["split"] == split)


def object_ids(split: str) -> list[str]:
    """Evaluation-cache ids (``mesh-<name>``) of the objects of one split."""
    return [f"{MESH_PREFIX}-{n}" for n in object_names(split)]


def name_of(oid: str) -> str:
    """The object name of an evaluation-cache id."""
    return oid[len(MESH_PREFIX) + 1:] if oid.startswith(MESH_PREFIX + "-") else oid


def prepare(cache: str | Path = REAL_CACHE, workers: int = 1, executor: str = "local",
            names: list[str] | None = None) -> list[str]:
    """Import the objects ``names`` (default: every object of the split file) into ``cache`` (once) and annotate
    them (resumable); returns their ids."""
    from tqdm import tqdm

    from grasping.data.annotate import is_current
    from grasping.data.objects import import_mesh
    from grasping.parallel import map_tasks

    names = sorted(load_split()) if names is None else sorted(names)
    for n in names:
        if not (mesh_dir(cache) / f"{n}.npz").is_file():
            import_mesh(OBJECTS_DIR / n / "visual.obj", mesh_dir(cache), name=n)
    ids = [f"{MESH_PREFIX}-{n}" for n in names]
    todo = [oid for oid in ids if not is_current(oid, cache)]
    print(f"{len(ids) - len(todo)} of {len(ids)} household objects annotated; {len(todo)} to go", file=sys.stderr)
    for _ in tqdm(map_tasks(_annotate, [(oid, str(cache)) for oid in todo], executor, workers), total=len(todo),
                  desc="annotate", file=sys.stderr):
        pass
    return ids


def _annotate(args):
    from grasping.data.annotate import annotate_cached

    return str(annotate_cached(*args))


def tripod_view(rng: np.random.Generator, target_W: np.ndarray) -> np.ndarray:
    """X_WC of a tripod camera: TRIPOD_DISTANCE from the aim point, TRIPOD_ELEVATION_DEG above the table
    plane, any azimuth, aimed within AIM_JITTER (m, horizontally) of ``target_W``."""
    az = rng.uniform(0, 2 * np.pi)
    el = np.radians(rng.uniform(*TRIPOD_ELEVATION_DEG))
    dist = rng.uniform(*TRIPOD_DISTANCE)
    aim = np.asarray(target_W, float) + np.r_[rng.uniform(-AIM_JITTER, AIM_JITTER, 2), 0.0]
    direction = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    return render.look_at(aim + dist * direction, aim)


def _single_scene(oid: str, rng: np.random.Generator, cache: str) -> S.Scene | None:
    """One object at a stable pose (drawn by probability), random yaw, within 5 cm of the table centre; if the
    drawn pose holds no annotated grasp clear of the table, the next most probable pose that does, at the
    same yaw and shift (the views' draws stay the same). None when no stable pose holds one."""
    obj, stable, probs = S._object_data(oid, cache)
    yaw = S._yaw(rng.uniform(0, 2 * np.pi))
    drawn = int(rng.choice(len(stable), p=probs))
    shift = rng.uniform(-0.05, 0.05, 2)
    for i in [drawn, *(j for j in np.argsort(-probs, kind="stable") if j != drawn)]:
        X = yaw @ stable[i]
        v = obj.mesh.vertices @ X[:3, :3].T + X[:3, 3]
        X[:2, 3] += shift - (v[:, :2].min(0) + v[:, :2].max(0)) / 2
        scene = S._scene_grasps([oid], X[None], cache, rng.spawn(1)[0])
        if len(scene.X_WG):
            return scene
    return None


def graspable_on_table(oid: str, cache: str | Path = REAL_CACHE) -> bool:
    """Whether the hand can grasp the object resting alone on a table: some stable pose holds an annotated
    grasp whose hand clears the table (a plate lying flat, or a can wider than the hand's opening, holds none).
    :func:`_single_scene` tries every pose; which grasps clear the table does not depend on its yaw or shift."""
    return _single_scene(oid, np.random.default_rng(0), str(cache)) is not None


def make_real_scene(path: Path, kind: str, pool: list[str], index: int, n_views: int, seed: int, cache: str) -> dict:
    """Generate, render (full frames), label and write scene ``index`` of a real-object dataset."""
    t0 = time.perf_counter()
    rng = np.random.default_rng([seed, KINDS[kind], index])
    if kind == "single":
        scene = _single_scene(pool[index % len(pool)], rng, cache)
        if scene is None:
            raise ValueError(f"object {name_of(pool[index % len(pool)])!r}: no stable pose on a table holds an "
                             "annotated grasp (see graspable_on_table); single-object views need one")
    else:
        scene = S.sample_scene(pool, rng, cache, n_objects=CLUTTER_OBJECTS)
    tris = S.scene_triangles(scene, cache, table_size=REAL_TABLE_SIZE, table_tiles=REAL_TABLE_TILES)
    centres = [S._object_data(o, cache)[0].mesh.vertices.mean(0) @ X[:3, :3].T + X[:3, 3]
               for o, X in zip(scene.object_ids, scene.X_WO, strict=True)]
    target = centres[0] if kind == "single" else np.r_[np.mean(centres, axis=0)[:2], 0.0]
    views = []
    for _ in range(n_views):
        X_WC = tripod_view(rng, target)
        pts, seg = S.render_view(scene, X_WC, rng, triangles=tris)
        positive, X_CG, widths = lab.view_labels(pts, X_WC, scene.X_WG, scene.widths, scene.contacts_W)
        views.append((pts, seg, X_WC, np.flatnonzero(positive), X_CG, widths))
    S.write_scene_file(path, scene, views)
    return {"scene": path.name, "objects": [name_of(o) for o in scene.object_ids], "grasps": len(scene.X_WG),
            "seconds": time.perf_counter() - t0}


def _scene_task(args):
    path, kind, pool, index, n_views, seed, cache = args
    return make_real_scene(Path(path), kind, pool, index, n_views, seed, cache)


def generate(out: str | Path, split: str, kind: str, n_scenes: int | None = None, n_views: int = 3, seed: int = 0,
             cache: str | Path = REAL_CACHE, workers: int = 1, executor: str = "local") -> dict:
    """Write a real-object dataset folder (resumable: existing scene files are kept). ``single``: one scene per
    object of the split (``n_scenes`` defaults to their number; more cycle through them again at new poses),
    none for an object the hand cannot grasp resting on a table (:func:`graspable_on_table`; listed under
    ``not_graspable`` in dataset.json): scene i stays object i % len(pool) either way."""
    from tqdm import tqdm

    from grasping.parallel import map_tasks

    if kind not in KINDS:
        raise ValueError(f"kind must be one of {tuple(KINDS)}, got {kind!r}")
    pool = object_ids(split)
    n_scenes = len(pool) if n_scenes is None else n_scenes
    if n_scenes < 1 or n_views < 1:
        raise ValueError(f"n_scenes and n_views must be >= 1, got {n_scenes} and {n_views}")
    needed = pool if kind == "clutter" else [pool[i % len(pool)] for i in range(min(n_scenes, len(pool)))]
    prepare(cache, workers, executor, [name_of(o) for o in needed])
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    meta = {"version": S.SCENE_VERSION, "real_version": REAL_DATASET_VERSION, "annotation_version": ANNOTATION_VERSION,
            "split": f"real-{split}", "kind": kind, "objects": [name_of(o) for o in pool], "n_views": n_views,
            "seed": seed, "camera": render.STATION_CAMERA.__dict__, "table_size": REAL_TABLE_SIZE,
            "tripod_distance": TRIPOD_DISTANCE, "tripod_elevation_deg": TRIPOD_ELEVATION_DEG}
    meta_path = out / "dataset.json"
    old = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
    for key in ("real_version", "annotation_version", "split", "kind", "objects", "n_views", "seed"):
        if old and old.get(key) != json.loads(json.dumps(meta[key])):
            raise ValueError(f"{meta_path}: {key} is {old.get(key)!r}, not {meta[key]!r}: use another --out")
    meta["n_scenes"] = max(n_scenes, old.get("n_scenes", 0))
    skip = set()
    if kind == "single":
        skip = {o for o in needed if not graspable_on_table(o, cache)}
        meta["not_graspable"] = sorted(name_of(o) for o in skip)
    write_atomically(meta_path, json.dumps(meta, indent=1))  # another process may be reading it
    tasks = [(str(out / f"scene_{i:06d}.npz"), kind, pool, i, n_views, seed, str(cache)) for i in range(n_scenes)
             if pool[i % len(pool)] not in skip and not (out / f"scene_{i:06d}.npz").is_file()]
    for _ in tqdm(map_tasks(_scene_task, tasks, executor, workers), total=len(tasks), desc=f"{kind} {split}",
                  file=sys.stderr):
        pass
    return meta
