"""Evaluate grasp generators on held-out scenes (objects from procedural seeds never used for training).

    python -m grasping.evaluate --checkpoint .cache/grasping/runs/cpu_small/checkpoint_last.pt \\
        --data .cache/grasping/datasets/heldout --out out/eval [--scenes 20] [--no-physics] [--workers 2]

For each scene view (the stored cloud of the dataset, camera frame, with its object segments) every
generator (the checkpoint's Contact-GraspNet and the antipodal baseline ``grasping.antipodal``) predicts
grasps per segment. Each predicted grasp gets
- the analytic label in the scene (``scene_labels``): pad-ray contacts both on one object, inside the
  friction cone (mu = 0.5), hand boxes clear of every object and of the table at the opening an executor
  commands: contact width + ``--opening-margin`` (10 mm, as ``pickplace``'s planner), or fully open when
  that collides (the paper's criterion is the open gripper; the planner retries fully open the same way).
  The margin covers the width bins' quantisation (a bin stands for widths up to 4 mm either side);
- for the top-1 grasp of each visible object, the Drake physics check (``grasping.data.physics``, the
  object alone in the hand; success = hand clear of the scene as above AND still held after the pulls, the
  paper's "still in the gripper after a shaking motion"; ``top1_physics_firm`` also asks that the object did
  not move more than 2 cm in the hand).

Outputs in ``--out``: ``scenes.jsonl`` (each scene's records as it finishes; the same command again resumes
there), ``summary.json`` (per generator: top-1 / top-10 precision per object by analytic
label, top-1 physics success, each top-1 rate's Wilson 95 % interval under ``ci95``, coverage, the
success-vs-coverage curve; and, under ``graspable``, the same precisions over the visible objects that have at least one ground-truth grasp clear of their scene: an
object too large for the hand, or boxed in by its neighbours, fails every generator's top-1 alike; under
``best_of_proposals``, the top-1 rates a perfect re-ranking of each object's proposals would reach, which
tells whether a generator's ranking or its proposals hold it back; with ``--ground-truth``, a row
``ground_truth`` of random ground-truth grasps per object, checked the same way: the ceiling that the scenes
and the checks put on any generator),
``records.json`` (per object: ``n_gt``, its ground-truth grasps clear of the scene), ``success_coverage.png``
(the paper's plot: success rate vs coverage while lowering the score threshold; coverage = fraction of
ground-truth grasps whose base lies within 2 cm of a predicted grasp's base), ``precision.png``.
``python -m grasping.compare RUN_A RUN_B`` compares two such runs object by object (``grasping.compare``).
``--workers N`` evaluates N scenes at a time in worker processes (``--executor ray``: on a Ray cluster); the
records are those of one worker.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

from grasping import gripper
from grasping.cloud import up_in_camera
from grasping.contact_graspnet.settings import add_inference_arguments, inference_arguments
from grasping.data import raycast
from grasping.data import scenes as S
from grasping.data.annotate import (
    _BOX_CENTRE0,
    _BOX_SLOPE,
    FRICTION,
    MeshQuery,
    friction_ok,
    hand_collision,
    pad_rays,
)
from grasping.files import append_line, drop_torn_tail, read_jsonl
from grasping.parallel import add_executor_arguments

COVERAGE_RADIUS = 0.02
MIN_SEGMENT_POINTS = 50
MIN_CURVE_GRASPS = 20
"""A point of the success-vs-coverage curve needs at least this many grasps above its threshold."""
GROUND_TRUTH = "ground_truth"
"""The records' name of the ground-truth row (``--ground-truth``): no generator may take it."""
NETWORK_ALONE = "network_alone"
"""The records' name of the row ``--network-alone`` adds (as :mod:`grasping.evaluate_real` names it)."""


class SceneGeometry:
    """All objects of a scene in W: triangles with their object index, surface samples, parts."""

    def __init__(self, scene: S.Scene, cache: str | Path = S.DEFAULT_CACHE):
        self.scene = scene
        tris, owner, parts, points = [], [], [], []
        self.queries = []
        for k, (oid, X) in enumerate(zip(scene.object_ids, scene.X_WO, strict=True)):
            q = MeshQuery.from_parts(S._object_data(oid, cache)[0].parts, seed=k, spacing=0.003, max_points=6000,
                                     transform=X)
            self.queries.append(q)
            tris.append(q.triangles)
            owner.append(np.full(len(q.triangles), k))
            parts += q.parts_triangles
            points.append(q.surface_points)
        self.triangles = np.concatenate(tris)
        self.owner = np.concatenate(owner)
        self.normals = np.concatenate([q.face_normals for q in self.queries])
        self.parts = parts
        self.points = np.concatenate(points)


def scene_labels(geo: SceneGeometry, X_WG: np.ndarray, widths: np.ndarray, mu: float = FRICTION,
                 margin: float = gripper.COMMAND_MARGIN, open_wide_retry: bool = True) -> dict:
    """Analytic labels of hand poses X_WG (N, 4, 4) with contact widths (N,) in a scene (see the module
    docstring): {"positive", "collision_free", "friction_ok", "object" (index of the object both contacts lie
    on, -1), "opening" (the opening the label holds for, m)}.

    The hand is checked at width + ``margin`` (default ``gripper.COMMAND_MARGIN``, as the annotation and the planner) and,
    with ``open_wide_retry``, the grasps that fail there are checked again fully open."""
    X_WG = np.asarray(X_WG, dtype=np.float64).reshape(-1, 4, 4)
    n = len(X_WG)
    widths = np.asarray(widths, dtype=np.float64)
    if margin < 0:
        raise ValueError(f"opening margin must be >= 0 m, got {margin}")
    openings = np.clip(widths + margin, 0.0, gripper.MAX_OPENING)
    out = _labels_at(geo, X_WG, openings, mu)
    if open_wide_retry and n:
        retry = np.flatnonzero(~out["positive"] & (openings < gripper.MAX_OPENING))
        if len(retry):
            wide = _labels_at(geo, X_WG[retry], np.full(len(retry), gripper.MAX_OPENING), mu)
            better = retry[wide["positive"]]
            for key, value in wide.items():
                out[key][better] = value[wide["positive"]]
    return out


def _labels_at(geo: SceneGeometry, X_WG: np.ndarray, openings: np.ndarray, mu: float) -> dict:
    n = len(X_WG)
    out = {"positive": np.zeros(n, bool), "collision_free": np.zeros(n, bool), "object": np.full(n, -1),
           "friction_ok": np.zeros(n, bool), "opening": openings.copy()}
    if n == 0:
        return out
    o, d = pad_rays(X_WG, openings)
    t, f = raycast.first_hits(geo.triangles, o.reshape(-1, 3), d.reshape(-1, 3), 0.0, np.repeat(openings, 2))
    t, f = t.reshape(-1, 2), f.reshape(-1, 2)
    normals = np.where(f[..., None] >= 0, geo.normals[np.maximum(f, 0)], np.nan)
    facing = np.einsum("nik,nik->ni", np.nan_to_num(normals), d) < 0
    obj = np.where(f >= 0, geo.owner[np.maximum(f, 0)], -1)
    ok = np.all(f >= 0, 1) & np.all(facing, 1) & (obj[:, 0] == obj[:, 1])
    fric = ok & friction_ok(normals, X_WG, mu)
    free = ~S.table_collision(X_WG, openings) & ~hand_collision(geo.points, X_WG, openings)
    cand = np.flatnonzero(free)
    if len(cand):
        c = _BOX_CENTRE0[None] + _BOX_SLOPE[None] * openings[cand, None, None]
        centres = np.einsum("nij,nbj->nbi", X_WG[cand, :3, :3], c) + X_WG[cand, None, :3, 3]
        inside = raycast.contains(geo.parts, centres.reshape(-1, 3)).reshape(len(cand), -1).any(1)
        free[cand[inside]] = False
    out.update(positive=fric & free, collision_free=free, object=np.where(ok, obj[:, 0], -1), friction_ok=fric)
    return out


def load_generators(checkpoint: str | None, device: str = "cpu", baseline: bool = True,
                    rescorer: str | None = None, network_alone: bool = False, **settings) -> dict:
    """Contact-GraspNet from ``checkpoint`` (none: no such row) with the settings the checkpoint carries, any of
    them replaced by ``settings`` (InferenceConfig fields), and the antipodal baseline. ``rescorer``: a
    re-scorer checkpoint for Contact-GraspNet (``grasping.rescore``; "" = the shipped one, None = none).
    ``network_alone`` adds the row ``network_alone``: the same network and settings without any step after its
    selection (:meth:`InferenceConfig.network_alone`: one pass, its own widths, as the paper runs it)."""
    gens = {}
    if checkpoint:
        from grasping.contact_graspnet.inference import ContactGraspNetGenerator
        from grasping.rescore import GraspRescorer

        gens["contact_graspnet"] = ContactGraspNetGenerator.from_checkpoint(
            checkpoint, device=device, **settings,
            rescorer=None if rescorer is None else GraspRescorer.from_checkpoint(rescorer or None))
        if network_alone:
            gens[NETWORK_ALONE] = ContactGraspNetGenerator.from_checkpoint(checkpoint, device=device,
                                                                           **settings).network_alone()
    if baseline:
        from grasping.antipodal import AntipodalGenerator

        gens["antipodal"] = AntipodalGenerator()
    return gens


def evaluate(generators: dict, data_dir: Path, n_scenes: int | None = None, views_per_scene: int = 1,
             physics: bool = True, seed: int = 0, progress: bool = True,
             opening_margin: float = gripper.COMMAND_MARGIN, open_wide_retry: bool | dict = True,
             cache: str | Path = S.DEFAULT_CACHE, executor: str = "serial", workers: int = 1,
             address: str | None = None, ground_truth: bool = False, journal: str | Path | None = None) -> dict:
    """Run every generator on the scenes; returns per-generator raw records (and, with ``ground_truth``,
    those of the scenes' own ground-truth grasps under ``GROUND_TRUTH``, see ``_ground_truth_rows``).

    With ``workers`` > 1 (``executor`` local or ray, :mod:`grasping.parallel`) the scenes run in worker
    processes, each with its own copy of the generators (torch on one thread); the records are merged in
    scene order and do not depend on the worker count (scene i's seed is ``seed + i``). ``open_wide_retry``
    is one setting for every row or {row name: setting} (rows not named retry).

    ``journal``: a JSON-lines file that each scene's records are appended to as it finishes (one fsynced line
    each); rerun with the same file, the scenes already there are read back and only the others evaluated.
    Its first line describes the run (scenes, generators with their settings and weights, seed, checks): a
    journal of another run is a ValueError naming the file."""
    from tqdm import tqdm

    from grasping.parallel import map_tasks

    files = sorted(f for f in Path(data_dir).glob("scene_*.npz") if ".tmp" not in f.name)[:n_scenes]
    if not files:
        raise FileNotFoundError(f"no scenes in {data_dir}")
    if GROUND_TRUTH in generators:
        raise ValueError(f"a generator may not be named {GROUND_TRUTH!r}: that is the ground-truth row's name")
    run = {"scenes": [f.name for f in files], "generators": {n: _describe(g) for n, g in generators.items()},
           "views_per_scene": views_per_scene, "physics": physics, "seed": seed, "opening_margin": opening_margin,
           "open_wide_retry": open_wide_retry, "ground_truth": ground_truth}
    done = _read_journal(Path(journal), run) if journal is not None else {}
    tasks = [(generators, str(path), si, views_per_scene, physics, seed + si, opening_margin, open_wide_retry,
              str(cache), ground_truth) for si, path in enumerate(files) if si not in done]
    parts = map_tasks(_evaluate_scene, tasks, executor=executor, workers=workers, ordered=True, address=address)
    for i, part in tqdm(parts, total=len(tasks), desc="scenes", file=sys.stderr, disable=not progress):
        si = tasks[i][2]
        done[si] = part
        if journal is not None:
            append_line(journal, json.dumps({"scene": si, "file": files[si].name, "records": part}) + "\n")
    records = _empty_records(generators, ground_truth)
    for si in sorted(done):
        for name, rec in done[si].items():
            for key, rows in rec.items():
                records[name][key].extend(rows)
    return records


def _describe(generator) -> dict:
    """What makes a generator's grasps (the journal's record of a run): its class, its settings and, for a
    network, the digest of its weights and the precision its settings resolve to on this machine."""
    out = {"type": f"{type(generator).__module__}.{type(generator).__qualname__}"}
    config = getattr(generator, "config", None)
    if dataclasses.is_dataclass(config):
        out["config"] = dataclasses.asdict(config)
    model = getattr(generator, "model", None)
    if hasattr(model, "state_dict"):
        from grasping.contact_graspnet.checkpoint import tensor_digest

        out["weights"] = tensor_digest(model.state_dict())
        out["block_dtype"] = str(getattr(generator, "block_dtype", ""))  # "auto" resolves per machine
        out["rescorer"] = None if getattr(generator, "rescorer", None) is None else \
            tensor_digest(generator.rescorer.state_dict())
    else:
        out["settings"] = {k: v for k, v in sorted(vars(generator).items())
                           if isinstance(v, (bool, int, float, str, tuple, type(None)))}
    return out


def _read_journal(path: Path, run: dict) -> dict[int, dict]:
    """The scenes' records that the journal ``path`` holds, by scene index; a new journal starts with ``run``."""
    run = json.loads(json.dumps(run))  # as it reads back: tuples as lists
    drop_torn_tail(path)
    rows = read_jsonl(path)
    if not rows:
        path.parent.mkdir(parents=True, exist_ok=True)
        append_line(path, json.dumps({"run": run}) + "\n")
        return {}
    if rows[0].get("run") != run:
        differ = sorted(k for k in run if rows[0].get("run", {}).get(k) != run[k])
        raise ValueError(f"{path}: a journal of another run (it differs in {', '.join(differ) or 'its header'}); "
                         "remove it to start again, or write to another folder")
    return {int(r["scene"]): r["records"] for r in rows[1:]}


def _empty_records(generators: dict, ground_truth: bool) -> dict:
    """{name: {"grasps": [], "objects": [], "coverage": []}} for every generator (and the ground-truth row)."""
    names = [*generators, GROUND_TRUTH] if ground_truth else list(generators)
    return {name: {"grasps": [], "objects": [], "coverage": []} for name in names}


def _evaluate_scene(task: tuple) -> dict:
    """The records of every generator on one scene file (worker entry point of :func:`evaluate`)."""
    generators, path, si, views_per_scene, physics, seed, opening_margin, open_wide_retry, cache, ground_truth = task
    records = _empty_records(generators, ground_truth)
    data = S.load_scene(path)
    scene = S.scene_from_file(data)
    geo = SceneGeometry(scene, cache)
    gt_base = scene.X_WG[:, :3, 3]
    for v in range(min(views_per_scene, data["points"].shape[0])):
        pts = data["points"][v].astype(np.float64)
        segs = data["segments"][v].astype(np.int64) - 1  # -1: table
        X_WC = data["X_WC"][v]
        visible = [k for k in range(len(scene.object_ids)) if (segs == k).sum() >= MIN_SEGMENT_POINTS]
        for name, gen in generators.items():
            t0 = time.perf_counter()
            g = gen.predict(pts, segments=segs, seed=seed, up_C=up_in_camera(X_WC[:3, :3]))
            dt = time.perf_counter() - t0
            X_WG = np.einsum("ij,njk->nik", X_WC, g.X) if len(g) else np.zeros((0, 4, 4))
            lab = scene_labels(geo, X_WG, g.widths, margin=opening_margin,
                               open_wide_retry=_retry_for(open_wide_retry, name))
            rec = records[name]
            for i in range(len(g)):
                rec["grasps"].append({"scene": si, "view": v, "score": float(g.scores[i]),
                                      "segment": int(g.segment_ids[i]), "positive": bool(lab["positive"][i])})
            # coverage per score threshold is computed later from the base positions
            rec["coverage"].append({"scene": si, "view": v, "scores": g.scores.tolist(),
                                    "gt_near": _coverage_lists(gt_base, X_WG[:, :3, 3]), "n_gt": len(gt_base),
                                    "seconds": dt})
            for k in visible:
                mine = np.flatnonzero(g.segment_ids == k)
                mine = mine[np.argsort(-g.scores[mine], kind="stable")]
                rec["objects"].append(_object_row(scene, si, v, k, mine, X_WG, g.widths, lab, physics,
                                                  opening_margin, cache))
        if ground_truth:
            _ground_truth_rows(records[GROUND_TRUTH], scene, geo, si, v, visible, physics, seed, opening_margin,
                               _retry_for(open_wide_retry, GROUND_TRUTH), cache)
    return records


def _retry_for(open_wide_retry: bool | dict, row: str) -> bool:
    """Whether ``row``'s labels retry fully open: one setting for every row, or {row name: setting} (rows not
    named retry)."""
    return open_wide_retry.get(row, True) if isinstance(open_wide_retry, dict) else bool(open_wide_retry)


def _object_row(scene: S.Scene, si: int, v: int, k: int, ranked: np.ndarray, X_WG: np.ndarray, widths: np.ndarray,
                lab: dict, physics: bool, margin: float, cache: str | Path) -> dict:
    """The record of visible object k from its grasps ``ranked`` (indices into X_WG, ``widths`` and the labels
    ``lab``, best first): top-1 / top-10 analytic, top-1 physics, the best of these proposals (the best-ranked
    analytic positive, physics-checked), the top-1's contact width and whether its hand clears the scene at
    the commanded opening (width + ``margin``), before any fully-open retry."""
    row = {"scene": si, "view": v, "object": scene.object_ids[k], "n_grasps": len(ranked),
           "n_gt": int((scene.grasp_object == k).sum()),
           "top1_analytic": bool(lab["positive"][ranked[0]]) if len(ranked) else False,
           "top10_analytic": float(lab["positive"][ranked[:10]].mean()) if len(ranked) else 0.0,
           "top1_physics": None, "top1_physics_firm": None, "best_physics": None,
           "top1_width": float(widths[ranked[0]]) if len(ranked) else None,
           "top1_clear_at_command": bool(lab["collision_free"][ranked[0]] and lab["opening"][ranked[0]]
                                         <= min(widths[ranked[0]] + margin, gripper.MAX_OPENING) + 1e-9)
           if len(ranked) else None}
    positives = ranked[lab["positive"][ranked]]
    row["best_analytic"] = bool(len(positives))
    if physics and len(ranked):
        i = ranked[0]
        row["top1_physics"], row["top1_physics_firm"] = _physics(scene, k, X_WG[i], lab, i, cache)
        if not len(positives):
            row["best_physics"] = False
        elif positives[0] == i:
            row["best_physics"] = row["top1_physics"]
        else:
            row["best_physics"] = _physics(scene, k, X_WG[positives[0]], lab, positives[0], cache)[0]
    elif physics:
        row["top1_physics"] = row["top1_physics_firm"] = row["best_physics"] = False
    return row


def _ground_truth_rows(rec: dict, scene: S.Scene, geo: SceneGeometry, si: int, v: int, visible: list[int],
                       physics: bool, seed: int, opening_margin: float, open_wide_retry: bool,
                       cache: str | Path) -> None:
    """The ``ground_truth`` row: for each visible object, 10 of its ground-truth grasps clear of the scene
    (a random draw, seeded per view) in place of a generator's ranked grasps, labelled and physics-checked
    as a generator's. Its top-1 rates are what a generator that proposes only ground-truth grasps, ranked
    at random, would reach: the ceiling these scenes and checks put on every generator."""
    rng = np.random.default_rng((seed, v))
    for k in visible:
        ranked_gt = rng.permutation(np.flatnonzero(scene.grasp_object == k))[:10]
        X_WG, widths = scene.X_WG[ranked_gt], scene.widths[ranked_gt]
        lab = scene_labels(geo, X_WG, widths, margin=opening_margin, open_wide_retry=open_wide_retry)
        for i in range(len(ranked_gt)):
            rec["grasps"].append({"scene": si, "view": v, "score": 1.0, "segment": k,
                                  "positive": bool(lab["positive"][i])})
        rec["objects"].append(_object_row(scene, si, v, k, np.arange(len(ranked_gt)), X_WG, widths, lab, physics,
                                          opening_margin, cache))


def _physics(scene: S.Scene, k: int, X_WG: np.ndarray, lab: dict, i: int, cache: str | Path) -> tuple[bool, bool]:
    """(held, firm) in the Drake check (``grasping.data.physics``), closing from the opening at which the
    hand was found clear of the scene; (False, False) where it was not."""
    if not lab["collision_free"][i]:
        return False, False
    from grasping.data import physics

    X_OG = np.linalg.inv(scene.X_WO[k]) @ X_WG
    result = physics.check_grasps(scene.object_ids[k], X_OG[None], np.array([lab["opening"][i]]), cache)[0]
    return bool(result["held"]), bool(result["firm"])


def _coverage_lists(gt_base: np.ndarray, pred_base: np.ndarray) -> list[int]:
    """For each ground-truth grasp, the index (in score order, 0 = best) of the first predicted grasp whose
    base lies within COVERAGE_RADIUS, or -1."""
    if len(gt_base) == 0:
        return []
    if len(pred_base) == 0:
        return [-1] * len(gt_base)
    from scipy.spatial import cKDTree

    tree = cKDTree(pred_base)
    near = tree.query_ball_point(gt_base, COVERAGE_RADIUS)
    return [min(n) if n else -1 for n in near]


def summarize(records: dict) -> dict:
    out = {}
    for name, rec in records.items():
        objs = rec["objects"]
        grasps = rec["grasps"]
        scores = np.array([g["score"] for g in grasps])
        positive = np.array([g["positive"] for g in grasps], bool)
        curve = []
        # (the ground-truth row has no coverage, so no curve)
        thresholds = np.unique(np.quantile(scores, np.linspace(0, 1, 21))) if len(scores) and rec["coverage"] else []
        for thr in thresholds[::-1]:
            sel = scores >= thr
            if sel.sum() < min(MIN_CURVE_GRASPS, len(scores)):
                continue  # a success rate of a handful of grasps is noise, not a point of the curve
            covered = total = 0
            for c in rec["coverage"]:
                sc = np.array(c["scores"])
                # predicted grasps are sorted by score: index j is kept iff its score >= thr
                kept = int((sc >= thr).sum())
                near = np.array(c["gt_near"], dtype=np.int64)
                covered += int(((near >= 0) & (near < kept)).sum())
                total += c["n_gt"]
            curve.append({"threshold": float(thr), "success": float(positive[sel].mean()) if sel.any() else 0.0,
                          "coverage": covered / max(1, total)})
        phys = [o["top1_physics"] for o in objs if o["top1_physics"] is not None]
        graspable = [o for o in objs if o["n_gt"] > 0]
        graspable_phys = [o["top1_physics"] for o in graspable if o["top1_physics"] is not None]
        out[name] = {
            "n_objects": len(objs), "n_grasps": len(grasps),
            "ci95": _intervals(objs),
            "top1_analytic": float(np.mean([o["top1_analytic"] for o in objs])) if objs else float("nan"),
            "top10_analytic": float(np.mean([o["top10_analytic"] for o in objs])) if objs else float("nan"),
            "top1_physics": float(np.mean(phys)) if phys else None,
            "top1_physics_firm": _rate_of(objs, "top1_physics_firm"),
            "objects_with_grasps": float(np.mean([o["n_grasps"] > 0 for o in objs])) if objs else float("nan"),
            "graspable": {
                "n_objects": len(graspable),
                "top1_analytic": float(np.mean([o["top1_analytic"] for o in graspable])) if graspable else None,
                "top10_analytic": float(np.mean([o["top10_analytic"] for o in graspable])) if graspable else None,
                "top1_physics": float(np.mean(graspable_phys)) if graspable_phys else None,
                "top1_physics_firm": _rate_of(graspable, "top1_physics_firm"),
                "ci95": _intervals(graspable),
            },
            "best_of_proposals": {"all": _best_of_proposals(objs), "graspable": _best_of_proposals(graspable)},
            "success_all": float(positive.mean()) if len(positive) else float("nan"),
            "coverage_all": (curve[-1]["coverage"] if curve else 0.0) if rec["coverage"] else None,
            "seconds_per_view": float(np.mean([c["seconds"] for c in rec["coverage"]])) if rec["coverage"] else None,
            "curve": curve,
        }
    return out


def _rate_of(objs: list[dict], measure: str) -> float | None:
    """The mean of a per-object outcome; None where a record lacks it or it was not measured."""
    x = [o.get(measure) for o in objs]
    return float(np.mean(x)) if x and all(v is not None for v in x) else None


def _best_of_proposals(objs: list[dict]) -> dict:
    """The top-1 rates a perfect re-ranking of each object's proposals by analytic label would reach:
    ``analytic``, the objects with at least one positive among their grasps; ``physics``, those whose
    best-scored positive passes the physics check. None where the records predate these keys or the run
    had no physics check."""
    return {"analytic": _rate_of(objs, "best_analytic"), "physics": _rate_of(objs, "best_physics")}


def _intervals(objs: list[dict]) -> dict:
    """Wilson 95 % intervals [low, high] of the top-1 rates over these objects (``grasping.compare`` tests a
    difference between two runs on the same objects)."""
    from grasping.compare import wilson

    out = {}
    for m in ("top1_analytic", "top1_physics", "top1_physics_firm"):
        x = [o[m] for o in objs if o.get(m) is not None]
        if x:
            out[m] = list(wilson(int(sum(x)), len(x)))
    return out


def plot(summary: dict, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 4))
    for name, s in summary.items():
        c = s["curve"]
        if not c:
            continue
        ax.plot([p["coverage"] for p in c], [p["success"] for p in c], marker="o", ms=3, label=name)
    ax.set_xlabel("coverage (GT grasps within 2 cm)")
    ax.set_ylabel("success rate (analytic label)")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    if any(s["curve"] for s in summary.values()):
        ax.legend()
    fig.tight_layout()
    fig.savefig(out / "success_coverage.png", dpi=120)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(5, 3.5))
    names = list(summary)
    bars = {"top1_analytic": lambda s: s["top1_analytic"], "top10_analytic": lambda s: s["top10_analytic"],
            "top1_physics": lambda s: s["top1_physics"],
            "top1_physics, graspable objects": lambda s: s["graspable"]["top1_physics"]}
    for j, (label, value) in enumerate(bars.items()):
        vals = [value(summary[n]) or 0.0 for n in names]
        ax.bar(np.arange(len(names)) + 0.2 * (j - 1.5), vals, width=0.2, label=label)
    ax.set_xticks(np.arange(len(names)), names)
    ax.set_ylim(0, 1)
    ax.set_ylabel("precision per visible object")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "precision.png", dpi=120)
    plt.close(fig)


def arguments() -> argparse.ArgumentParser:
    """The command line of ``python -m grasping.evaluate``."""
    p = argparse.ArgumentParser(prog="python -m grasping.evaluate", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", help="Contact-GraspNet checkpoint (default: none, baseline only)")
    p.add_argument("--data", default=".cache/grasping/datasets/heldout", help="held-out dataset folder")
    p.add_argument("--out", default="out/eval")
    p.add_argument("--scenes", type=int, default=None)
    p.add_argument("--views", type=int, default=1, help="views per scene")
    p.add_argument("--no-physics", action="store_true")
    p.add_argument("--no-baseline", action="store_true")
    p.add_argument("--network-alone", action="store_true",
                   help="add the row network_alone: the checkpoint's network without the steps after it "
                        "(one pass, its own widths, no open-wide retry in its labels)")
    p.add_argument("--ground-truth", action="store_true",
                   help=f"also a row {GROUND_TRUTH!r}: random ground-truth grasps of each object, checked as a "
                        "generator's (the ceiling these scenes put on any generator)")
    p.add_argument("--opening-margin", type=float, default=gripper.COMMAND_MARGIN,
                   help="commanded opening = contact width + this (m); default %(default)s")
    p.add_argument("--no-open-wide-retry", action="store_true",
                   help="do not check a grasp whose hand collides at that opening again fully open")
    p.add_argument("--device", default="cpu")
    add_inference_arguments(p)
    p.add_argument("--rescore", action="store_true",
                   help="re-rank Contact-GraspNet's grasps with the learned re-scorer (grasping.rescore)")
    p.add_argument("--rescorer", default="", help="with --rescore, its checkpoint (default: the shipped one)")
    p.add_argument("--cache", default=str(S.DEFAULT_CACHE), help="annotation cache (imported meshes live there)")
    p.add_argument("--threads", type=int, default=0, help="torch threads of this process (0: torch's default)")
    add_executor_arguments(p)
    return p


def main(argv: list[str] | None = None) -> int:
    a = arguments().parse_args(argv)
    if a.threads:
        import torch

        torch.set_num_threads(a.threads)
    meta = json.loads((Path(a.data) / "dataset.json").read_text())
    if meta.get("split") == "train":
        raise SystemExit("refusing to evaluate on a training-split dataset")
    settings = inference_arguments(a)
    try:
        gens = load_generators(a.checkpoint, a.device, not a.no_baseline, a.rescorer if a.rescore else None,
                               a.network_alone, **settings)
    except ValueError as e:  # an inference setting out of range, named
        raise SystemExit(f"error: {e}") from None
    if not gens and not a.ground_truth:
        raise SystemExit("nothing to evaluate: give --checkpoint, keep the baseline or ask for --ground-truth")
    if a.opening_margin < 0:
        raise SystemExit(f"--opening-margin must be >= 0 m, got {a.opening_margin}")
    if a.workers < 1:
        raise SystemExit(f"--workers must be >= 1, got {a.workers}")
    # the network alone is scored at its own commanded opening: no fully-open retry in its labels
    retry = {name: not a.no_open_wide_retry and name != NETWORK_ALONE for name in [*gens, GROUND_TRUTH]}
    out = Path(a.out)
    try:
        records = evaluate(gens, Path(a.data), a.scenes, a.views, physics=not a.no_physics,
                           opening_margin=a.opening_margin, open_wide_retry=retry, cache=a.cache,
                           executor=a.executor, workers=a.workers, address=a.ray_address,
                           ground_truth=a.ground_truth, journal=out / "scenes.jsonl")
    except ValueError as e:  # a journal of another run in --out, named
        raise SystemExit(f"error: {e}") from None
    summary = summarize(records)
    (out / "summary.json").write_text(json.dumps({"data": str(a.data), "checkpoint": a.checkpoint,
                                                  "split": meta.get("split"), "opening_margin": a.opening_margin,
                                                  "inference": gens["contact_graspnet"].config.to_dict()
                                                  if "contact_graspnet" in gens else None,
                                                  "rescorer": (a.rescorer or "shipped") if a.rescore else None,
                                                  "open_wide_retry": retry,
                                                  "generators": summary}, indent=1))
    (out / "records.json").write_text(json.dumps(records))
    plot(summary, out)
    for name, s in summary.items():
        g = s["graspable"]
        print(f"{name}: top-1 analytic {_rate(s, 'top1_analytic')}, top-10 {s['top10_analytic']:.3f}, "
              f"top-1 physics {_rate(s, 'top1_physics')} (firm {_fraction(s['top1_physics_firm'])}), "
              f"coverage {_fraction(s['coverage_all'])} "
              f"({s['n_objects']} objects); graspable objects: top-1 analytic {_rate(g, 'top1_analytic')}, "
              f"top-1 physics {_rate(g, 'top1_physics')} ({g['n_objects']} objects)")
        b = s["best_of_proposals"]
        print(f"{name}: best of its proposals per object (a perfect ranking by analytic label): analytic "
              f"{_fraction(b['all']['analytic'])}, physics {_fraction(b['all']['physics'])}; graspable objects: "
              f"analytic {_fraction(b['graspable']['analytic'])}, physics {_fraction(b['graspable']['physics'])}")
    print("intervals: Wilson 95 %; `python -m grasping.compare RUN_A RUN_B` tests a difference between two runs")
    return 0


def _fraction(x: float | None) -> str:
    return "None" if x is None else f"{x:.3f}"


def _rate(s: dict, measure: str) -> str:
    """'0.698 [0.652, 0.741]', or 'None' for a rate not measured."""
    if s[measure] is None or measure not in s["ci95"]:
        return str(s[measure])
    lo, hi = s["ci95"][measure]
    return f"{s[measure]:.3f} [{lo:.3f}, {hi:.3f}]"


if __name__ == "__main__":
    sys.exit(main())
