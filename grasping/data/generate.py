"""Command line of the offline data pipeline (every step resumable: finished files are skipped).

    python -m grasping.data.generate annotate --split train --count 1000 [--workers 2]
    python -m grasping.data.generate scenes --split train --objects 1000 --count 2000 --views 4 \\
        --out .cache/grasping/datasets/train [--workers 2]
    python -m grasping.data.generate physics --split train --objects 40 --grasps 6   # label vs Drake
    python -m grasping.data.generate label-stats --data .cache/grasping/datasets/train   # widths by family

Your own objects: import a folder of closed meshes (OBJ, STL, PLY, ...; ``--scale 0.001`` for millimetres),
annotate them, and build scenes from them (alone, or with ``--objects N`` procedural ones as well):

    python -m grasping.data.generate import-meshes my_meshes/ [--scale 0.001]
    python -m grasping.data.generate annotate --meshes [--workers 2]
    python -m grasping.data.generate scenes --meshes --count 500 --out .cache/grasping/datasets/mine

Progress goes to stderr (tqdm) and one JSON line per finished chunk to ``<out>/progress.jsonl``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from grasping.data.annotate import DEFAULT_CACHE, annotate_cached, is_current, mesh_dir
from grasping.data.objects import import_mesh, imported_mesh_ids, mesh_name, object_id
from grasping.parallel import WorkerDied, add_executor_arguments, map_tasks


def _annotate_task(args):
    oid, cache = args
    t = time.perf_counter()
    path = annotate_cached(oid, cache)
    return oid, str(path), time.perf_counter() - t


MESH_SUFFIXES = (".obj", ".stl", ".ply", ".off", ".glb", ".gltf")


def cmd_import_meshes(a) -> int:
    folder = Path(a.folder)
    if not folder.is_dir():
        raise SystemExit(f"import-meshes: {folder} is not a folder")
    files = sorted(f for f in folder.rglob("*") if f.suffix.lower() in MESH_SUFFIXES)
    if not files:
        raise SystemExit(f"import-meshes: no mesh files ({', '.join(MESH_SUFFIXES)}) in {folder}")
    out = mesh_dir(a.cache)
    names = {}
    for f in files:
        names.setdefault(mesh_name(f), []).append(f)  # the name import_mesh stores the object under
    clashes = {k: v for k, v in names.items() if len(v) > 1}
    if clashes:
        k, v = next(iter(clashes.items()))
        raise SystemExit(f"import-meshes: {len(v)} files become object {k!r} ({v[0]}, {v[1]}); names must be "
                         "unique")
    failed = 0
    for f in tqdm(files, desc="import", file=sys.stderr):
        try:
            obj = import_mesh(f, out, scale=a.scale)
        except ValueError as e:
            failed += 1
            print(f"skipped: {e}", file=sys.stderr)
            continue
        ext = " x ".join(f"{100 * x:.1f}" for x in obj.extents)
        print(f"{obj.object_id}: {len(obj.parts)} part(s), {ext} cm, from {f}", file=sys.stderr)
    print(f"imported {len(files) - failed} of {len(files)} meshes into {out}", file=sys.stderr)
    return 1 if failed else 0


def cmd_annotate(a) -> int:
    count = a.count if a.count is not None else (0 if a.meshes else 1000)
    ids = [object_id(a.split, i) for i in range(a.start, a.start + count)]
    if a.meshes:
        imported = imported_mesh_ids(mesh_dir(a.cache))
        if not imported:
            raise SystemExit(f"annotate --meshes: no meshes imported into {mesh_dir(a.cache)}; run import-meshes")
        ids += imported
    todo = [oid for oid in ids if not is_current(oid, a.cache)]  # missing, older version or another mesh
    log = Path(a.cache) / "annotations" / "progress.jsonl"
    log.parent.mkdir(parents=True, exist_ok=True)
    print(f"{len(ids) - len(todo)} of {len(ids)} objects already annotated; {len(todo)} to go", file=sys.stderr)
    t0 = time.perf_counter()
    with open(log, "a") as f:
        for _, (oid, _, dt) in tqdm(map_tasks(_annotate_task, [(o, a.cache) for o in todo], a.executor,
                                              a.workers, address=a.ray_address), total=len(todo),
                                    desc="annotate", file=sys.stderr):
            f.write(json.dumps({"object": oid, "seconds": round(dt, 3), "time": time.time()}) + "\n")
            f.flush()
    if todo:
        wall = time.perf_counter() - t0
        print(f"annotated {len(todo)} objects in {wall:.0f} s ({wall / len(todo):.2f} s/object wall, "
              f"{a.workers} worker(s))", file=sys.stderr)
    return 0


def cmd_scenes(a) -> int:
    from grasping.data.scenes import generate_dataset

    n_objects = a.objects if a.objects is not None else (0 if a.meshes else 1000)
    generate_dataset(Path(a.out), split=a.split, n_objects=n_objects, n_scenes=a.count, n_views=a.views,
                     seed=a.seed, cache=a.cache, executor=a.executor, workers=a.workers,
                     address=a.ray_address, n_store=a.points, meshes=a.meshes, layout=a.layout,
                     annotate_missing=a.annotate_missing)
    return 0


def cmd_physics(a) -> int:
    from grasping.data.physics import agreement_study

    out = Path(a.out or Path(a.cache) / "physics" / f"{a.split}_agreement.json")
    summary = agreement_study(a.split, a.objects, a.grasps, cache=a.cache, seed=a.seed, executor=a.executor,
                              workers=a.workers, address=a.ray_address, out=out)
    print(json.dumps({k: v for k, v in summary.items() if k != "records"}, indent=1))
    return 0


def cmd_label_stats(a) -> int:
    from grasping.data.scenes import label_width_stats

    stats = label_width_stats(a.data, a.scenes)
    if a.json:
        print(json.dumps(stats, indent=1))
        return 0
    print(f"{stats['folder']}: {stats['scenes']} scenes; positive points by object family, the share of each in the "
          "first width bin (< 7.9 mm) and their median contact width")
    rows = [("all", stats["all"])] + sorted(stats["families"].items(), key=lambda kv: -kv[1]["positives"])
    total = max(1, stats["all"]["positives"])
    for name, s in rows:
        print(f"{name:14s} {s['positives']:8d} ({100 * s['positives'] / total:5.1f} %)  first bin "
              f"{100 * s['bin_fraction'][0]:5.1f} %  median {1000 * (s['median_width'] or 0.0):5.1f} mm")
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m grasping.data.generate", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    imp = sub.add_parser("import-meshes", help="make training objects of a folder of your own meshes")
    imp.add_argument("folder")
    imp.add_argument("--scale", type=float, default=1.0, help="multiplies the vertices (0.001: millimetres)")
    imp.add_argument("--cache", default=str(DEFAULT_CACHE))
    for name in ("annotate", "scenes", "physics"):
        s = sub.add_parser(name)
        s.add_argument("--split", default="train")
        s.add_argument("--cache", default=str(DEFAULT_CACHE))
        s.add_argument("--seed", type=int, default=0)
        add_executor_arguments(s)
        if name == "annotate":
            s.add_argument("--count", type=int, default=None,
                           help="procedural objects (default 1000; 0 with --meshes)")
            s.add_argument("--start", type=int, default=0)
            s.add_argument("--meshes", action="store_true", help="also annotate the imported meshes")
        elif name == "scenes":
            s.add_argument("--objects", type=int, default=None,
                           help="object pool: indices 0..N-1 of the split (default 1000; 0 with --meshes)")
            s.add_argument("--meshes", action="store_true", help="add the imported meshes to the object pool")
            s.add_argument("--count", type=int, default=1000, help="number of scenes")
            s.add_argument("--views", type=int, default=4, help="camera views per scene")
            s.add_argument("--points", type=int, default=20000, help="points stored per view")
            s.add_argument("--layout", default="clutter", choices=("clutter", "mixed"),
                           help="clutter: 8-12 objects, the paper's views; mixed: single objects, sparse and "
                                "cluttered tables at a user's camera distances, half the views cropped to an "
                                "object's local region (grasping.data.scenes.LAYOUTS)")
            s.add_argument("--annotate-missing", action="store_true",
                           help="annotate the objects a scene uses that are not annotated yet, in the scene's worker "
                                "(no need to annotate the whole pool first; the same scenes)")
            s.add_argument("--out", required=True)
        else:
            s.add_argument("--objects", type=int, default=40)
            s.add_argument("--grasps", type=int, default=6, help="positives and as many negatives per object")
            s.add_argument("--out", default=None)
    stats = sub.add_parser("label-stats", help="contact widths of a dataset's positive points by object family")
    stats.add_argument("--data", required=True, help="dataset folder (scene_*.npz)")
    stats.add_argument("--scenes", type=int, default=None, help="the first N scenes (default: all)")
    stats.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    np.set_printoptions(precision=4)
    try:
        return {"import-meshes": cmd_import_meshes, "annotate": cmd_annotate, "scenes": cmd_scenes,
                "physics": cmd_physics, "label-stats": cmd_label_stats}[a.cmd](a)
    except WorkerDied as e:  # what finished is cached; a rerun goes on from there
        print(f"error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
