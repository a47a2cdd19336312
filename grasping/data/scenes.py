"""Table-top training scenes: 8-12 annotated objects at stable poses, scene-collision-free grasps, views.

World W: the table top is the plane z = 0 (a square of ``TABLE_SIZE``), objects are placed by rejection
sampling of their footprints (2-D convex hulls, separating-axis test) inside ``PLACEMENT_HALF``. An object's
positive grasps (from its annotation) are kept when the hand at that pose and opening clears the table
(no hand-box corner below z = 0) and every other object (surface samples in the hand boxes).

A dataset is a folder of ``scene_<index:06d>.npz`` files plus ``dataset.json``; each scene file holds the
scene (object ids, poses, grasps) and ``n_views`` rendered views with their per-point labels:
``points`` (V, N, 3) float32 in C, ``segments`` (V, N) int16 (0 table, k + 1 object k), ``X_WC`` (V, 4, 4),
``pos_index`` / ``pos_offsets`` (indices of the positive points of view v are
pos_index[pos_offsets[v]:pos_offsets[v + 1]]), ``pos_X`` (P, 3, 4) float32 their label grasps X_CG (top
three rows), ``pos_width`` (P,) float32.
"""

from __future__ import annotations

import functools
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import ConvexHull, cKDTree

from grasping import gripper
from grasping.data import labels as lab
from grasping.data import render
from grasping.data.annotate import (
    ANNOTATION_VERSION,
    DEFAULT_CACHE,
    Annotation,
    MeshQuery,
    annotate_cached,
    annotation_path,
    cached_object,
    hand_collision,
    mesh_dir,
)
from grasping.data.objects import imported_mesh_ids, object_id, stable_poses
from grasping.files import write_atomically

TABLE_SIZE = 0.8
PLACEMENT_HALF = 0.3
N_OBJECTS = (8, 12)
MAX_GRASPS_PER_OBJECT = 1500
SCENE_VERSION = 2  # 2: the grasps' subsampling draws on its own stream (sample_scene)


@dataclass
class Scene:
    """Objects (ids (K,), X_WO (K, 4, 4)) and their scene-collision-free grasps: X_WG (G, 4, 4), widths (G,),
    openings (G,), contacts_W (G, 2, 3), object (G,) index into ids."""

    object_ids: list[str]
    X_WO: np.ndarray
    X_WG: np.ndarray
    widths: np.ndarray
    openings: np.ndarray
    contacts_W: np.ndarray
    grasp_object: np.ndarray


def _object_data(oid: str, cache: str | Path = DEFAULT_CACHE):
    """(object, stable poses, their probabilities) of a procedural or imported object (memoised)."""
    return _object_data_cached(oid, str(cache))


@functools.lru_cache(maxsize=2048)
def _object_data_cached(oid: str, cache: str):
    obj = cached_object(oid, cache)
    poses, probs = stable_poses(obj)
    return obj, poses, probs


@functools.lru_cache(maxsize=2048)
def _annotation(oid: str, cache: str) -> Annotation:
    """The object's positive grasps; an object not annotated yet is annotated first (``annotate_missing``)."""
    path = annotation_path(oid, cache)
    if not path.is_file():
        annotate_cached(oid, cache)
    return Annotation.load(path).positives()


def _footprint(vertices_W: np.ndarray) -> np.ndarray:
    xy = vertices_W[:, :2]
    hull = ConvexHull(xy)
    return xy[hull.vertices]


def _polygons_overlap(a: np.ndarray, b: np.ndarray, gap: float = 0.003) -> bool:
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        normals = np.stack([-edges[:, 1], edges[:, 0]], axis=1)
        normals /= np.linalg.norm(normals, axis=1, keepdims=True) + 1e-12
        pa, pb = a @ normals.T, b @ normals.T
        if np.any((pa.max(0) + gap < pb.min(0)) | (pb.max(0) + gap < pa.min(0))):
            return False
    return True


def _yaw(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    X = np.eye(4)
    X[:2, :2] = [[c, -s], [s, c]]
    return X


def sample_scene(pool: list[str], rng: np.random.Generator, cache: str | Path = DEFAULT_CACHE,
                 n_objects: tuple[int, int] = N_OBJECTS, max_tries: int = 40) -> Scene:
    """A random scene of objects from ``pool`` (ids with cached annotations)."""
    cache = str(cache)
    n = int(rng.integers(n_objects[0], n_objects[1] + 1))
    candidates = rng.permutation(len(pool))[: 3 * n]
    ids, poses, feet = [], [], []
    for k in candidates:
        if len(ids) == n:
            break
        oid = pool[int(k)]
        obj, stable, probs = _object_data(oid, cache)
        for _ in range(max_tries):
            X_rest = stable[rng.choice(len(stable), p=probs)]
            X = _yaw(rng.uniform(0, 2 * np.pi)) @ X_rest
            v = obj.mesh.vertices @ X[:3, :3].T + X[:3, 3]
            lo, hi = v[:, :2].min(0), v[:, :2].max(0)
            span = np.maximum(PLACEMENT_HALF - (hi - lo) / 2, 0.0)
            shift = rng.uniform(-span, span) - (lo + hi) / 2
            X[:2, 3] += shift
            foot = _footprint(v) + shift
            if not any(_polygons_overlap(foot, f) for f in feet):
                ids.append(oid)
                poses.append(X)
                feet.append(foot)
                break
    # The annotations' subsampling draws on a stream of its own, so that what ``rng`` draws next (the views)
    # does not depend on how many grasps each annotation holds.
    return _scene_grasps(ids, np.array(poses), cache, rng.spawn(1)[0])


def _scene_grasps(ids: list[str], X_WO: np.ndarray, cache: str, rng: np.random.Generator) -> Scene:
    queries = [MeshQuery.from_parts(_object_data(oid, cache)[0].parts, seed=0, spacing=0.005, max_points=2500,
                                    transform=X) for oid, X in zip(ids, X_WO, strict=True)]
    centres = np.array([q.surface_points.mean(0) for q in queries])
    # Typical distance between neighbouring surface samples of each object [m] (median nearest neighbour).
    spacing = [float(np.median(cKDTree(q.surface_points).query(q.surface_points, k=2)[0][:, 1])) for q in queries]
    radii = np.array([np.linalg.norm(q.surface_points - c, axis=1).max() for q, c in zip(queries, centres,
                                                                                        strict=True)])
    out = {k: [] for k in ("X", "w", "o", "c", "i")}
    reach = 0.25  # hand extent from the grasp centre, generous
    for i, (oid, X) in enumerate(zip(ids, X_WO, strict=True)):
        ann = _annotation(oid, cache)
        if len(ann) > MAX_GRASPS_PER_OBJECT:
            ann = ann.select(np.sort(rng.choice(len(ann), MAX_GRASPS_PER_OBJECT, replace=False)))
        if len(ann) == 0:
            continue
        X_WG = np.einsum("ij,gjk->gik", X, ann.X.astype(np.float64))
        keep = ~table_collision(X_WG, ann.openings)
        near = [j for j in range(len(ids)) if j != i
                and np.linalg.norm(centres[j] - centres[i]) < radii[i] + radii[j] + reach]
        if near and keep.any():
            pts = np.vstack([queries[j].surface_points for j in near])
            pts = pts[np.linalg.norm(pts - centres[i], axis=1) < radii[i] + reach]
            idx = np.flatnonzero(keep)
            # The hand grown by half the samples' spacing: a box edge cutting an object between two samples
            # still counts.
            keep[idx] = ~hand_collision(pts, X_WG[idx], ann.openings[idx], margin=max(spacing[j] for j in near) / 2)
        contacts = ann.contacts.astype(np.float64) @ X[:3, :3].T + X[:3, 3]
        out["X"].append(X_WG[keep])
        out["w"].append(ann.widths[keep])
        out["o"].append(ann.openings[keep])
        out["c"].append(contacts[keep])
        out["i"].append(np.full(int(keep.sum()), i))
    def cat(key, shape):
        return np.concatenate(out[key]) if out[key] else np.zeros(shape)

    return Scene(ids, X_WO, cat("X", (0, 4, 4)), cat("w", (0,)), cat("o", (0,)), cat("c", (0, 2, 3)),
                 cat("i", (0,)).astype(np.int64))


def table_collision(X_WG: np.ndarray, openings: np.ndarray, table_z: float = 0.0, margin: float = 0.001
                    ) -> np.ndarray:
    """(N,) hands whose collision boxes reach below the table top."""
    from grasping.data.annotate import _BOX_CENTRE0, _BOX_HALF, _BOX_SLOPE

    signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T  # (8, 3)
    c = _BOX_CENTRE0[None] + _BOX_SLOPE[None] * np.asarray(openings)[:, None, None]  # (N, 6, 3)
    corners = c[:, :, None, :] + signs[None, None] * _BOX_HALF[None, :, None, :]      # (N, 6, 8, 3)
    z = np.einsum("nk,nbck->nbc", X_WG[:, 2, :3], corners) + X_WG[:, 2, 3][:, None, None]
    return z.reshape(len(X_WG), -1).min(axis=1) < table_z + margin


def scene_triangles(scene: Scene, cache: str | Path = DEFAULT_CACHE, table_size: float = TABLE_SIZE,
                    table_tiles: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Triangles (F, 3, 3) in W of the table top (a square of edge ``table_size``, m, made of table_tiles^2
    squares) and the objects, labels (F,) 0 table, k + 1 object k. The renderer drops a triangle with a
    corner behind the camera, so a table that reaches behind a camera needs small tiles."""
    edges = np.linspace(-table_size / 2, table_size / 2, table_tiles + 1)
    x0, y0 = (a.reshape(-1) for a in np.meshgrid(edges[:-1], edges[:-1]))
    x1, y1 = x0 + (edges[1] - edges[0]), y0 + (edges[1] - edges[0])
    zero = np.zeros_like(x0)
    corners = [np.stack([x, y, zero], axis=1) for x, y in ((x0, y0), (x1, y0), (x1, y1), (x0, y1))]
    table = np.concatenate([np.stack([corners[0], corners[1], corners[2]], axis=1),
                            np.stack([corners[0], corners[2], corners[3]], axis=1)])
    tris = [table]
    labels = [np.zeros(len(table), dtype=np.int64)]
    for k, (oid, X) in enumerate(zip(scene.object_ids, scene.X_WO, strict=True)):
        t = _object_data(oid, cache)[0].mesh.triangles
        tris.append(t @ X[:3, :3].T + X[:3, 3])
        labels.append(np.full(len(t), k + 1))
    return np.concatenate(tris), np.concatenate(labels)


def render_view(scene: Scene, X_WC: np.ndarray, rng: np.random.Generator,
                camera: render.CameraIntrinsics = render.STATION_CAMERA, triangles=None):
    """Points (N, 3) in C and segments (N,) of one noisy view of ``scene``."""
    tris_W, labels = triangles if triangles is not None else scene_triangles(scene)
    X_CW = np.linalg.inv(X_WC)
    tris_C = tris_W @ X_CW[:3, :3].T + X_CW[:3, 3]
    depth, label = render.rasterize(tris_C, labels, camera)
    depth = render.noisy_depth(depth, rng, camera)
    points, pix = render.backproject(depth, camera)
    return points, label.reshape(-1)[pix]


LAYOUTS = ("clutter", "mixed")
"""``clutter``: the paper's training scenes (8-12 objects on a 0.8 m table, cameras 0.9-1.3 m away, 30-90 deg up,
the stored points drawn from the whole frame). ``mixed``: nearer a user's table: a single object (a quarter
of the scenes), 2-5 objects (a quarter) or 8-12, on a 1.6 m table (tiled), cameras 0.6-1.3 m away and 20-90 deg
up, each aimed within a few cm of a random object; each view's stored points are drawn, half of the time, from the local region (the inference's cube) of a
random object in view instead of the whole frame, as the generator's local regions feed the network."""
MIXED_COUNTS = ((1, 1), (2, 5), N_OBJECTS)
MIXED_COUNT_P = (0.25, 0.25, 0.5)
MIXED_DISTANCE = (0.6, 1.3)
MIXED_POLAR_DEG = (20.0, 160.0)
MIXED_CROP_P = 0.5
MIXED_TABLE = (1.6, 32)


def make_scene_file(path: Path, pool: list[str], seed_key: tuple[int, ...], n_views: int, n_store: int,
                    cache: str | Path = DEFAULT_CACHE, layout: str = "clutter") -> dict:
    """Generate, render, label and write one scene file (``layout``: see LAYOUTS); returns a small summary."""
    t0 = time.perf_counter()
    rng = np.random.default_rng(list(seed_key))
    if layout == "clutter":
        scene = sample_scene(pool, rng, cache)
        tris = scene_triangles(scene, cache)
    elif layout == "mixed":
        counts = MIXED_COUNTS[int(rng.choice(len(MIXED_COUNTS), p=MIXED_COUNT_P))]
        scene = sample_scene(pool, rng, cache, n_objects=counts)
        tris = scene_triangles(scene, cache, table_size=MIXED_TABLE[0], table_tiles=MIXED_TABLE[1])
    else:
        raise ValueError(f"layout must be one of {LAYOUTS}, got {layout!r}")
    centre = np.r_[rng.normal(0, 0.05, 2), 0.0]
    views = []
    for _ in range(n_views):
        if layout == "clutter":
            X_WC = render.sample_view(rng, centre)
        else:  # aimed near one of the objects, as a user points the camera at what is to be picked
            k = int(rng.integers(len(scene.object_ids))) if len(scene.object_ids) else -1
            aim = scene.X_WO[k][:3, 3] * [1, 1, 0] if k >= 0 else centre
            X_WC = render.sample_view(rng, aim + np.r_[rng.normal(0, 0.03, 2), 0.0], MIXED_POLAR_DEG, MIXED_DISTANCE)
        pts, seg = render_view(scene, X_WC, rng, triangles=tris)
        if layout == "mixed" and rng.random() < MIXED_CROP_P:
            pts, seg = _crop_to_region(pts, seg, rng)
        sel = rng.choice(len(pts), n_store, replace=len(pts) < n_store)
        pts, seg = pts[sel], seg[sel]
        positive, X_CG, widths = lab.view_labels(pts, X_WC, scene.X_WG, scene.widths, scene.contacts_W)
        views.append((pts, seg, X_WC, np.flatnonzero(positive), X_CG, widths))
    offsets = write_scene_file(path, scene, views)
    return {"scene": path.name, "objects": len(scene.object_ids), "grasps": len(scene.X_WG),
            "positive_fraction": float(offsets[-1] / (n_views * n_store)), "seconds": time.perf_counter() - t0}


def _crop_to_region(points: np.ndarray, segments: np.ndarray, rng: np.random.Generator, min_points: int = 50
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The points in the local region (the paper's cube, as inference crops it) of a random object with at
    least ``min_points`` in view; all of them where none has."""
    from grasping.contact_graspnet.inference import local_region_mask

    ids, counts = np.unique(segments[segments > 0], return_counts=True)
    ids = ids[counts >= min_points]
    if not len(ids):
        return points, segments
    k = ids[rng.integers(len(ids))]
    inside = local_region_mask(points, points[segments == k])
    return points[inside], segments[inside]


def write_scene_file(path: Path, scene: Scene, views: list[tuple]) -> np.ndarray:
    """Write a scene file (module docstring) atomically from the scene and its views, each (points (N, 3) in C,
    segments (N,), X_WC, indices of the positive points, label grasps X_CG (N, 4, 4), widths (N,)). Views of
    fewer points than the largest are padded with NaN points of segment 0 (the table), which every reader
    drops as non-finite. Returns pos_offsets."""
    offsets = np.cumsum([0] + [len(v[3]) for v in views]).astype(np.int64)
    n = max(len(v[0]) for v in views)
    data = {"points": np.stack([np.pad(v[0].astype(np.float32), ((0, n - len(v[0])), (0, 0)),
                                       constant_values=np.nan) for v in views]),
            "segments": np.stack([np.pad(v[1].astype(np.int16), (0, n - len(v[1]))) for v in views]),
            "X_WC": np.stack([v[2] for v in views]),
            "pos_index": np.concatenate([v[3].astype(np.int32) for v in views]),
            "pos_X": np.concatenate([v[4][v[3], :3, :].astype(np.float32) for v in views]),
            "pos_width": np.concatenate([v[5][v[3]].astype(np.float32) for v in views])}
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp.npz")
    np.savez(tmp, version=SCENE_VERSION, pos_offsets=offsets,
             object_ids=np.array(scene.object_ids), X_WO=scene.X_WO, grasp_X_WG=scene.X_WG.astype(np.float32),
             grasp_widths=scene.widths.astype(np.float32), grasp_openings=scene.openings.astype(np.float32),
             grasp_contacts_W=scene.contacts_W.astype(np.float32), grasp_object=scene.grasp_object, **data)
    tmp.replace(path)
    return offsets


def load_scene(path: str | Path) -> dict:
    with np.load(path) as d:
        return {k: d[k] for k in d.files}


def scene_from_file(data: dict) -> Scene:
    return Scene([str(s) for s in data["object_ids"]], data["X_WO"], data["grasp_X_WG"].astype(np.float64),
                 data["grasp_widths"].astype(np.float64), data["grasp_openings"].astype(np.float64),
                 data["grasp_contacts_W"].astype(np.float64), data["grasp_object"])


def _scene_task(args):
    path, pool, seed_key, n_views, n_store, cache, layout = args
    return make_scene_file(Path(path), pool, seed_key, n_views, n_store, cache, layout)


SPLIT_SEED = {"train": 11, "heldout": 22, "test": 33}


def dataset_pool(split: str, n_objects: int, cache: str | Path = DEFAULT_CACHE, meshes: bool = False,
                 annotated_only: bool = True) -> list[str]:
    """Ids of objects 0..n-1 of ``split`` (objects without positives stay in the pool as clutter), then, with
    ``meshes``, the meshes imported into ``cache``; with ``annotated_only``, only those annotated already."""
    ids = [object_id(split, i) for i in range(n_objects)]
    if meshes:
        ids += imported_mesh_ids(mesh_dir(cache))
    return [oid for oid in ids if not annotated_only or annotation_path(oid, cache).is_file()]


def label_width_stats(folder: str | Path, n_scenes: int | None = None) -> dict:
    """Contact widths of the positive points of a dataset folder's views (its first ``n_scenes`` scenes; None:
    all), by object family (the last part of an object id: cup, box, ...): per family the number of positive
    points, the fraction in each width bin (gripper.WIDTH_BIN_EDGES) and the median width (m); ``all``: the
    same over every positive point."""
    files = sorted(p for p in Path(folder).glob("scene_*.npz") if ".tmp" not in p.name)[:n_scenes]
    if not files:
        raise FileNotFoundError(f"{folder}: no scene files")
    widths: dict[str, list[np.ndarray]] = {}
    for f in files:
        with np.load(f) as d:
            ids, offsets, segments = d["object_ids"], d["pos_offsets"], d["segments"]
            for v in range(len(offsets) - 1):
                index, w = d["pos_index"][offsets[v]:offsets[v + 1]], d["pos_width"][offsets[v]:offsets[v + 1]]
                seg = segments[v][index]
                for k in np.unique(seg[seg >= 1]):
                    widths.setdefault(str(ids[k - 1]).rsplit("-", 1)[-1], []).append(w[seg == k])

    def summary(w: np.ndarray) -> dict:
        counts = np.histogram(np.clip(w, 0.0, gripper.MAX_OPENING - 1e-9), gripper.WIDTH_BIN_EDGES)[0]
        return {"positives": int(len(w)), "bin_fraction": [round(float(c) / max(1, len(w)), 4) for c in counts],
                "median_width": float(np.median(w)) if len(w) else None}

    families = {k: summary(np.concatenate(v)) for k, v in sorted(widths.items())}
    every = np.concatenate([np.concatenate(v) for v in widths.values()]) if widths else np.zeros(0)
    return {"folder": str(folder), "scenes": len(files), "all": summary(every), "families": families}


def generate_dataset(out: Path, split: str = "train", n_objects: int = 1000, n_scenes: int = 1000,
                     n_views: int = 4, seed: int = 0, cache: str | Path = DEFAULT_CACHE, executor: str = "local",
                     workers: int = 1, address: str | None = None, n_store: int = 20000,
                     meshes: bool = False, layout: str = "clutter", annotate_missing: bool = False) -> dict:
    """Write scenes 0..n_scenes-1 of a dataset folder (existing scene files are kept: resumable). The object
    pool is objects 0..n_objects-1 of ``split`` and, with ``meshes``, every mesh imported into ``cache``
    (``python -m grasping.data.generate import-meshes``). Without ``annotate_missing`` every object of the pool
    must be annotated first (``generate annotate``); with it, each scene annotates the objects it uses that are
    not (the same scenes, made without waiting for the whole pool)."""
    from tqdm import tqdm

    from grasping.parallel import map_tasks

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    pool = dataset_pool(split, n_objects, cache, meshes, annotated_only=not annotate_missing)
    imported = imported_mesh_ids(mesh_dir(cache)) if meshes else []
    if meshes and not imported:
        raise RuntimeError(f"no meshes imported into {mesh_dir(cache)}: run `python -m grasping.data.generate "
                           "import-meshes DIR` first")
    missing = [oid for oid in imported if not annotation_path(oid, cache).is_file()]
    if missing and not annotate_missing:
        raise RuntimeError(f"{len(missing)} imported meshes are not annotated ({', '.join(missing[:3])}): run "
                           "`python -m grasping.data.generate annotate --meshes` first")
    if len(pool) - len(imported) < n_objects:
        raise RuntimeError(f"only {len(pool) - len(imported)} of objects 0..{n_objects - 1} of split {split!r} are "
                           f"annotated in {cache}: run `python -m grasping.data.generate annotate --split {split} "
                           f"--count {n_objects}` first (scenes depend on the whole pool)")
    meta = {"version": SCENE_VERSION, "annotation_version": ANNOTATION_VERSION, "split": split,
            "n_objects": n_objects, "pool_size": len(pool), "n_views": n_views, "n_store": n_store, "seed": seed,
            "camera": render.STATION_CAMERA.__dict__, "table_size": TABLE_SIZE, "placement_half": PLACEMENT_HALF,
            "contact_radius": lab.CONTACT_RADIUS, "meshes": imported, "layout": layout}
    meta_path = out / "dataset.json"
    old = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
    if old:
        for key in ("version", "annotation_version", "split", "n_views", "n_store", "seed", "meshes", "layout"):
            if old.get(key, {"meshes": [], "layout": "clutter"}.get(key)) != meta[key]:
                raise ValueError(f"{out} was generated with {key}={old.get(key)!r}, not {meta[key]!r}")
    meta["n_scenes"] = max(n_scenes, old.get("n_scenes", 0))
    write_atomically(meta_path, json.dumps(meta, indent=1))  # another process may be reading it
    tasks = [(str(out / f"scene_{i:06d}.npz"), pool, (seed, SPLIT_SEED.get(split, 99), i), n_views, n_store,
              str(cache), layout) for i in range(n_scenes) if not (out / f"scene_{i:06d}.npz").is_file()]
    print(f"{n_scenes - len(tasks)} of {n_scenes} scenes exist; generating {len(tasks)}", file=sys.stderr)
    t0 = time.perf_counter()
    with open(out / "progress.jsonl", "a") as log:
        for _, summary in tqdm(map_tasks(_scene_task, tasks, executor, workers, address=address), total=len(tasks),
                               desc="scenes", file=sys.stderr):
            log.write(json.dumps({**summary, "time": time.time()}) + "\n")
            log.flush()
    wall = time.perf_counter() - t0
    if tasks:
        print(f"{len(tasks)} scenes x {n_views} views in {wall:.0f} s: {len(tasks) / wall:.3f} scenes/s "
              f"({workers} worker(s))", file=sys.stderr)
    return meta

