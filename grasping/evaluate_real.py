"""The real-object evaluation: household objects never trained on, single-object and cluttered table views.

    python -m grasping.evaluate_real --split test [--checkpoint PATH] [--out out/eval_real] [--workers 2]
        [--write-card models/contact_graspnet/evaluation_real.json]

Datasets (:mod:`grasping.data.real`, made and annotated on first use, then reused): ``single``, one scene
per object of the split that the hand can grasp resting on a table, with ``--views`` tripod views each (full
640 x 480 frames, the table in them), and ``clutter``, ``--clutter-scenes`` tables of 5-8 of the split's
objects with ``--clutter-views`` views each.
Rows (each evaluated by :func:`grasping.evaluate.evaluate`: analytic labels, the Drake physics check of
every visible object's top-1, coverage):

- ``network_alone``: Contact-GraspNet as the paper runs it: one forward pass, the paper's score thresholds
  and farthest-point selection, its own widths commanded at width + ``gripper.COMMAND_MARGIN``, none of the
  steps around the network (width refinement, cloud check, top-down weight, turned copies, seating, keep-best)
  and no fully-open retry in the labels;
- ``pipeline``: the shipped generator as ``pickplace`` builds it by default (8 passes, every step);
- ``antipodal``: the baseline (:mod:`grasping.antipodal`);
- ``ground_truth``: random ground-truth grasps of each object (the ceiling these views put on any generator).

Outputs in ``--out``/``<split>``: each dataset's ``scenes.jsonl`` (each scene's records as it finishes: a rerun
with the same settings resumes there), ``records.json``, ``summary.json`` and plots (as
``grasping.evaluate``), ``report.md`` (rates with Wilson intervals, paired exact McNemar tests against the
baseline, the per-object table, the share of top-1 hands that are not clear at the commanded opening) and
``evaluation_real.json``; ``--write-card FILE`` copies the latter for the model card.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from grasping.compare import compare, wilson
from grasping.contact_graspnet.settings import add_inference_arguments, inference_arguments
from grasping.data import real
from grasping.evaluate import GROUND_TRUTH, evaluate, plot, summarize
from grasping.parallel import add_executor_arguments

ROWS = ("network_alone", "pipeline", "antipodal")
BASELINE = "antipodal"
DATASETS = real.REAL_CACHE.parent / "datasets"


def make_generators(checkpoint: str | None = None, device: str = "cpu", rows: tuple[str, ...] = ROWS,
                    **settings) -> dict:
    """The generators of the ``rows`` (module docstring), by row name. Both Contact-GraspNet rows start from
    the settings the checkpoint carries with ``settings`` (InferenceConfig fields, e.g. local_regions) on top;
    the network-alone row then turns every step after the network's selection off
    (:meth:`InferenceConfig.network_alone`), the pipeline row runs 8 passes unless told otherwise."""
    from grasping.antipodal import AntipodalGenerator
    from grasping.contact_graspnet.inference import ContactGraspNetGenerator

    unknown = sorted(set(rows) - set(ROWS))
    if unknown:
        raise ValueError(f"rows: unknown row names {unknown}, expected some of {list(ROWS)}")

    makers = {
        "network_alone": lambda: ContactGraspNetGenerator.from_checkpoint(checkpoint, device, **settings).network_alone(),
        "pipeline": lambda: ContactGraspNetGenerator.from_checkpoint(checkpoint, device,
                                                                     **{"forward_passes": 8, **settings}),
        "antipodal": AntipodalGenerator,
    }
    return {row: makers[row]() for row in ROWS if row in rows}


def objects_of(records: dict, row: str) -> dict[tuple, dict]:
    """The per-object records of one row keyed by (scene, view, object id), as ``grasping.compare`` pairs them."""
    return {(int(o["scene"]), int(o["view"]), str(o["object"])): o for o in records[row]["objects"]}


def row_summary(records: dict, summary: dict, row: str) -> dict:
    """Top-1 physics / analytic (Wilson 95 %), top-10, graspable top-1 physics, the share of top-1 hands clear of
    the scene at the commanded opening, and the paired exact McNemar test against the baseline."""
    objs = records[row]["objects"]
    phys = [bool(o["top1_physics"]) for o in objs if o["top1_physics"] is not None]
    s = summary[row]
    out = {"n_views": len({(o["scene"], o["view"]) for o in objs}), "n_objects": len(objs),
           "top1_physics": float(np.mean(phys)) if phys else None,
           "top1_physics_ci95": list(wilson(sum(phys), len(phys))) if phys else None,
           "top1_physics_firm": s["top1_physics_firm"], "top1_analytic": s["top1_analytic"],
           "top10_analytic": s["top10_analytic"], "graspable_top1_physics": s["graspable"]["top1_physics"],
           "graspable_n_objects": s["graspable"]["n_objects"],
           "coverage": s["coverage_all"]}
    clear = [o["top1_clear_at_command"] for o in objs if o.get("top1_clear_at_command") is not None]
    out["top1_not_clear_at_command"] = float(1 - np.mean(clear)) if clear else None
    if row != BASELINE and BASELINE in records:
        c = compare(objects_of(records, BASELINE), objects_of(records, row), (BASELINE, row))
        # physics where measured, else the analytic label
        m = c["all"].get("top1_physics") or c["all"]["top1_analytic"]
        out.update(gained_vs_antipodal=m["gained"], lost_vs_antipodal=m["lost"], p_vs_antipodal=m["p_value"])
    return out


def per_object(records: dict, rows: list[str]) -> dict[str, dict]:
    """{object name: {row: [held, of views]}} of the top-1 physics outcome."""
    table = defaultdict(dict)
    for row in rows:
        for o in records[row]["objects"]:
            held = table[real.name_of(o["object"])].setdefault(row, [0, 0])
            held[0] += int(bool(o["top1_physics"] if o["top1_physics"] is not None else o["top1_analytic"]))
            held[1] += 1
    return dict(sorted(table.items()))


def report(results: dict, split: str) -> str:
    """report.md of one split's results."""
    lines = [f"# Real-object evaluation, split `{split}`", ""]
    for kind, res in results["datasets"].items():
        lines += [f"## {kind} ({res['n_views']} views, {res['n_objects']} visible objects)", "",
                  ("| row | top-1 physics [95 %] | firm | top-1 analytic | top-10 | graspable top-1 physics | "
                   "top-1 not clear at the commanded opening | vs antipodal (gained / lost, p) |"),
                  "|---|---|---|---|---|---|---|---|"]
        for row, r in res["rows"].items():
            ci = r.get("top1_physics_ci95")
            pair = (f"{r['gained_vs_antipodal']} / {r['lost_vs_antipodal']}, p = {r['p_vs_antipodal']:.2g}"
                    if "p_vs_antipodal" in r else "")
            lines.append(f"| {row} | {_pct(r['top1_physics'])} [{_pct(ci[0]) if ci else ''}, "
                         f"{_pct(ci[1]) if ci else ''}] | {_pct(r['top1_physics_firm'])} | "
                         f"{_pct(r['top1_analytic'])} | {_pct(r['top10_analytic'])} | "
                         f"{_pct(r['graspable_top1_physics'])} ({r['graspable_n_objects']}) | "
                         f"{_pct(r['top1_not_clear_at_command'])} | {pair} |")
        rows = list(res["rows"])
        lines += ["", "Per object, top-1 held / views:", "", "| object | " + " | ".join(rows) + " |",
                  "|---|" + "---|" * len(rows)]
        for name, cells in res["per_object"].items():
            lines.append(f"| {name} | " + " | ".join(f"{cells[r][0]} / {cells[r][1]}" if r in cells else ""
                                                  for r in rows) + " |")
        if res.get("not_graspable"):
            lines += ["", "Not in these views: no stable pose on a table holds an annotated grasp clear of the "
                      "table for " + ", ".join(res["not_graspable"]) + "."]
        lines.append("")
    return "\n".join(lines)


def _pct(x) -> str:
    return "" if x is None else f"{100 * x:.1f} %"


def run(split: str, checkpoint: str | None, out: Path, views: int = 3, clutter_scenes: int = 12,
        clutter_views: int = 2, workers: int = 1, executor: str = "local", seed: int = 0,
        physics: bool = True, kinds: tuple[str, ...] = ("single", "clutter"), data_root: Path = DATASETS,
        cache: Path = real.REAL_CACHE, generators: dict | None = None, single_scenes: int | None = None,
        ground_truth: bool = True) -> dict:
    """Make (or reuse) the split's datasets, evaluate every row on them, and write the outputs (module
    docstring); returns the results. ``single_scenes``: the first that many objects of the split (default
    all); ``ground_truth``: also the ground-truth row."""
    gens = generators if generators is not None else make_generators(checkpoint)
    results = {"split": split, "checkpoint": checkpoint or "shipped", "objects": real.object_names(split),
               "date": time.strftime("%Y-%m-%d"), "datasets": {}}
    for kind in kinds:
        n_scenes, n_views = (single_scenes, views) if kind == "single" else (clutter_scenes, clutter_views)
        data = data_root / f"real{real.REAL_DATASET_VERSION}_{split}_{kind}_{n_views}views"
        meta = real.generate(data, split, kind, n_scenes, n_views, seed=seed, cache=cache, workers=workers,
                      executor=executor)
        t0 = time.perf_counter()
        folder = out / split / kind
        records = evaluate(gens, data, views_per_scene=n_views, physics=physics, seed=seed, cache=cache,
                           executor=executor, workers=workers, ground_truth=ground_truth,
                           open_wide_retry={"network_alone": False}, journal=folder / "scenes.jsonl")
        summary = summarize(records)
        (folder / "records.json").write_text(json.dumps(records))
        (folder / "summary.json").write_text(json.dumps(summary, indent=1))
        plot(summary, folder)
        rows = [*gens, GROUND_TRUTH] if ground_truth else list(gens)
        figures = {row: row_summary(records, summary, row) for row in rows}
        results["datasets"][kind] = {
            "data": str(data), "seconds": round(time.perf_counter() - t0, 1),
            "n_views": figures[rows[0]]["n_views"], "n_objects": figures[rows[0]]["n_objects"],
            "rows": figures, "per_object": per_object(records, rows),
            "not_graspable": meta.get("not_graspable", [])}
    # The headline: one entry per row name, its single-object figures with its clutter figures inside.
    for row in rows:
        single = results["datasets"].get("single", {}).get("rows", {}).get(row, {})
        clutter = results["datasets"].get("clutter", {}).get("rows", {}).get(row)
        results[row] = {**single, "p_vs_antipodal": single.get("p_vs_antipodal"), "clutter": clutter}
    (out / split / "report.md").write_text(report(results, split))
    (out / split / "evaluation_real.json").write_text(json.dumps(results, indent=1))
    return results


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m grasping.evaluate_real", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--split", choices=real.SPLITS, required=True)
    p.add_argument("--checkpoint", default=None, help="Contact-GraspNet checkpoint (default: the shipped one)")
    p.add_argument("--out", default="out/eval_real")
    p.add_argument("--views", type=int, default=3, help="tripod views per object (single)")
    p.add_argument("--clutter-scenes", type=int, default=12)
    p.add_argument("--clutter-views", type=int, default=2)
    p.add_argument("--kinds", nargs="+", choices=tuple(real.KINDS), default=list(real.KINDS))
    p.add_argument("--no-physics", action="store_true")
    p.add_argument("--rows", nargs="+", choices=ROWS, default=list(ROWS), help="generator rows to evaluate")
    p.add_argument("--no-ground-truth", action="store_true", help="leave out the ground-truth row")
    add_inference_arguments(p)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--write-card", default=None, help="also copy evaluation_real.json to this file")
    add_executor_arguments(p)
    a = p.parse_args(argv)
    for name in ("views", "clutter_scenes", "clutter_views", "workers"):
        if getattr(a, name) < 1:
            raise SystemExit(f"--{name.replace('_', '-')} must be >= 1, got {getattr(a, name)}")
    try:
        gens = make_generators(a.checkpoint, rows=tuple(a.rows), **inference_arguments(a))
    except ValueError as e:  # an inference setting out of range, named
        raise SystemExit(f"error: {e}") from None
    results = run(a.split, a.checkpoint, Path(a.out), a.views, a.clutter_scenes, a.clutter_views, a.workers,
                  a.executor, a.seed, not a.no_physics, tuple(a.kinds), generators=gens,
                  ground_truth=not a.no_ground_truth)
    print(report(results, a.split))
    if a.write_card:
        Path(a.write_card).write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
