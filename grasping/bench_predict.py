"""``predict()`` end to end, as users call it, against the camera's resolution (issue: <= 0.5 s a view).

    python -m grasping.bench_predict [--runs 5] [--no-write]

Views, ray-cast (:mod:`grasping.synthetic`, 1 mm depth noise): one box on a table seen from 0.9 m ("single
object"), and the five-object table (``table_top_primitives``) seen from 1 m ("clutter"), both in full
frames at 640x480, and the clutter also at 160x120, 320x240 and 1280x960 to show how the cost grows with the
cloud. One object is the target (segment 0), the others obstacles (-2), the table none (-1), as the pick
sequencer calls it. Generators: the shipped Contact-GraspNet with every step of the pipeline as pickplace runs
it (8 pooled passes, local regions, batch norm by the view's own statistics: ``norm_statistics="view"``, the
first pass's on the fused path), the same over the whole cloud with the view's and with the running statistics,
and the network alone (one pass, no steps after it) as shipped and over the whole cloud with running statistics;
the antipodal baseline for scale. Writes the ``## predict() end to
end`` section of BENCHMARKS.md: medians of ``--runs`` runs after one warm-up.
"""

from __future__ import annotations

import argparse
import datetime
import os
import sys
import time
from pathlib import Path

import numpy as np

from grasping import synthetic as sy
from grasping.benchmarks import machine, write_section

BENCHMARKS = Path(__file__).resolve().parents[1] / "BENCHMARKS.md"
SECTION = "## predict() end to end"
GOAL_S = 0.5


def views() -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """name -> (points_C, segments, up_C)."""
    out = {}
    box = [sy.Primitive("box", sy.pose((0.0, 0.0, 0.05), 0.4), (0.06, 0.09, 0.10))]
    clutter = sy.table_top_primitives()
    specs = [("single object, 640x480", box, 0.9, (640, 480)),
             *[(f"clutter, {w}x{h}", clutter, 1.0, (w, h)) for w, h in ((160, 120), (320, 240), (640, 480), (1280, 960))]]
    for name, prims, distance, resolution in specs:
        elevation = np.radians(50.0)
        X_WC = sy.look_at(distance * np.array([-np.cos(elevation), 0.0, np.sin(elevation)]), np.zeros(3))
        cloud = sy.render(prims, X_WC, resolution=resolution, depth_noise=0.001)
        segments = np.where(cloud.segments == 1, 0, np.where(cloud.segments >= 2, -2, -1))
        out[name] = (cloud.points_C, segments, X_WC[:3, :3].T @ np.array([0.0, 0.0, 1.0]))
    return out


def generators() -> dict:
    from grasping.antipodal import AntipodalGenerator
    from grasping.contact_graspnet.inference import ContactGraspNetGenerator

    return {  # each row names its settings: the rest are those the shipped checkpoint carries
        "pipeline as pickplace runs it (8 passes, local regions, view statistics)":
            ContactGraspNetGenerator.from_checkpoint(forward_passes=8, local_regions=True, norm_statistics="view"),
        "pipeline, 8 passes, whole cloud, view statistics":
            ContactGraspNetGenerator.from_checkpoint(forward_passes=8, local_regions=False, norm_statistics="view"),
        "pipeline, 8 passes, whole cloud, running statistics":
            ContactGraspNetGenerator.from_checkpoint(forward_passes=8, local_regions=False,
                                                     norm_statistics="running"),
        "network alone (1 pass, local regions, view statistics)":
            ContactGraspNetGenerator.from_checkpoint(local_regions=True, norm_statistics="view").network_alone(),
        "network alone, whole cloud, running statistics":
            ContactGraspNetGenerator.from_checkpoint(local_regions=False, norm_statistics="running").network_alone(),
        "antipodal baseline": AntipodalGenerator(),
    }


def main(argv: list[str] | None = None) -> int:
    import torch
    from tqdm import tqdm

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--no-write", action="store_true", help="print only; leave BENCHMARKS.md alone")
    args = parser.parse_args(argv)
    host, load = machine(), os.getloadavg()[0]
    cases, gens = views(), generators()
    times = {}
    for view, (points, segments, up) in tqdm(cases.items(), desc="views"):
        for name, gen in gens.items():
            gen.predict(points, segments, seed=0, up_C=up)
            runs = []
            for r in range(args.runs):
                start = time.perf_counter()
                gen.predict(points, segments, seed=r, up_C=up)
                runs.append(time.perf_counter() - start)
            times[view, name] = float(np.median(runs))
    lines = [SECTION, "",
             f"`python -m grasping.bench_predict --runs {args.runs}` (`make bench`), "
             f"{datetime.date.today().isoformat()}, {host}, torch {torch.__version__} on {torch.get_num_threads()} "
             f"threads.", "",
             "Seconds per view, median of the runs; the goal is <= 0.5 s for the pipeline on a full frame "
             "(and <= 0.8 s at 1M points), whatever the camera's resolution.", "",
             "| view | points | " + " | ".join(gens) + " |", "|---|---|" + "---|" * len(gens)]
    for view, (points, _, _) in cases.items():
        cells = [f"{times[view, g]:.2f}" + (" *" if "pipeline" in g and times[view, g] > GOAL_S else "") for g in gens]
        lines.append(f"| {view} | {len(points):,} | " + " | ".join(cells) + " |")
    lines += ["", f"`*`: over the {GOAL_S} s goal. Load average at start {load:.1f} (other jobs share the cores)."]
    section = "\n".join(lines)
    print(section)
    if not args.no_write:
        write_section(BENCHMARKS, section)
    return 0


if __name__ == "__main__":
    sys.exit(main())
