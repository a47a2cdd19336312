"""Per-stage timing of Contact-GraspNet inference at the paper configuration.

    python -m grasping.bench [--runs 10] [--warmup 2] [--threads N] [--no-write]

Times sampling, grouping, MLPs, heads, selection and the checks on the cloud of a full-scene forward (20000 points, 2048
contacts, batch 1, eval mode, inference mode, random weights) on a synthetic 20000-point table-top
cloud seen from ~1 m (camera frame), on the CPU (float32 and bfloat16 blocks) and on CUDA when present;
reports the median (and minimum) of ``--runs`` runs after ``--warmup`` runs, and writes them into the
``## Grasp generation`` section of BENCHMARKS.md at the repository root.
"""

from __future__ import annotations

import argparse
import datetime
import os
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from grasping.benchmarks import cpu_model, write_section
from grasping.contact_graspnet import representation as rep
from grasping.contact_graspnet.inference import ContactGraspNetGenerator
from grasping.contact_graspnet.model import ContactGraspNet
from grasping.refine import refine_widths, seat_grasps
from grasping.verify import check_grasps
from grasping.synthetic import table_top_cloud

BENCHMARKS = Path(__file__).resolve().parents[1] / "BENCHMARKS.md"
SECTION = "## Grasp generation"
STAGES = ("sampling", "grouping", "MLPs", "heads", "selection", "checks")
STAGE_LABELS = {
    "sampling": "sampling: farthest points 20000 -> 2048 -> 512 -> 128",
    "grouping": "grouping: ball queries of 3 levels + three-NN weights",
    "MLPs": "MLPs: set abstraction (incl. gathers) + feature propagation",
    "heads": "heads + 6-DoF grasps (Gram-Schmidt, widths)",
    "selection": "selection: score > 0.23, farthest-point sampling to 150",
    "checks": "width refinement, seating + cloud checks (4 cm hidden space) of the 150 (grasping.refine, .verify)",
    "forward": "**network forward (sampling .. heads)**",
    "predict": "predict() end to end (resampling, centring, forward, selection, checks)",
}


def time_stages(generator: ContactGraspNetGenerator, points_C: np.ndarray, runs: int, warmup: int,
                segments: np.ndarray | None = None) -> dict[str, list[float]]:
    """Seconds per run of each stage (and of the forward and of predict()) on the generator's device.

    ``segments`` (objects >= 0, the table -1) give the cloud check its hidden space: the selected grasps
    belong to no segment, so every object's counts as another's, the deepest (``shadow_depth``)."""
    model, device = generator.model.eval(), generator.device
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    chosen = np.random.default_rng(0).choice(len(points_C), model.config.n_points, replace=False)
    sample = points_C[chosen]
    x = torch.from_numpy((sample - sample.mean(axis=0)).astype(np.float32))[None].to(device)
    times: dict[str, list[float]] = {k: [] for k in (*STAGES, "forward", "predict")}

    def clock(fn: Callable[[], object]) -> tuple[object, float]:
        sync()
        start = time.perf_counter()
        value = fn()
        sync()
        return value, time.perf_counter() - start

    with torch.inference_mode():
        for run in range(warmup + runs):
            geometry, t_sample = clock(lambda: model.sample(x))
            geometry, t_group = clock(lambda: model.group(geometry))
            features, t_mlp = clock(lambda: model.encode(geometry, block_dtype=generator.block_dtype))

            def heads():
                out = model.predict_heads(geometry, features)
                X, widths = rep.predicted_grasps(out.points, out.z1, out.z2, out.width_logits)
                return out, X, widths, torch.sigmoid(out.score_logits)

            (out, X, widths, scores), t_heads = clock(heads)
            grasps, idx, _ = generator.run_network(sample, seed=0)
            selected, t_select = clock(lambda: generator.select(
                generator.candidates(grasps, np.full(len(idx), -1), False, "C"), -1))
            _, t_checks = clock(lambda: check_grasps(
                seat_grasps(refine_widths(selected, points_C), points_C, seat=generator.config.seat_depth), points_C,
                segments=segments, shadow_depth=generator.config.shadow_depth,
                own_shadow_depth=generator.config.own_shadow_depth))
            _, t_predict = clock(lambda: generator.predict(points_C, seed=0))
            if run >= warmup:
                for key, value in zip((*STAGES, "forward", "predict"),
                                      (t_sample, t_group, t_mlp, t_heads, t_select, t_checks,
                                       t_sample + t_group + t_mlp + t_heads, t_predict)):
                    times[key].append(value)
    return times


def machine_description() -> str:
    """CPU model, core count, torch version and thread count (and GPU name when present)."""
    text = f"{cpu_model()}, {os.cpu_count()} cores, torch {torch.__version__}, {torch.get_num_threads()} threads"
    if torch.cuda.is_available():
        text += f"; GPU {torch.cuda.get_device_name(0)}"
    return text


def format_section(results: dict[str, dict[str, list[float]]], command: str, runs: int, warmup: int,
                   load: tuple[float, float]) -> str:
    """The markdown of the ``## Grasp generation`` section for stage times per "device precision" column."""
    date = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    devices = list(results)
    lines = [
        SECTION, "",
        f"Command: `{command}` ({date}). Machine: {machine_description()}.",
        f"Load average (1 min) at start / end: {load[0]:.2f} / {load[1]:.2f} (other processes share the cores).",
        "",
        "Contact-GraspNet, paper configuration: 20000 input points, 2048 contacts, batch 1, eval mode under",
        "`torch.inference_mode()`, random weights, on a synthetic 20000-point table-top cloud seen from ~1 m",
        f"(`grasping.synthetic.table_top_cloud`). Milliseconds: median (min) of {runs} runs after {warmup} "
        "warm-up runs.",
        "Columns: device and precision of the grouped MLP blocks (`ContactGraspNetGenerator(precision=...)`;",
        "the default `auto` is bfloat16 on CPUs with AMX, float32 elsewhere).",
        "",
        "| stage | " + " | ".join(devices) + " |",
        "|---|" + "---|" * len(devices),
    ]
    for key in (*STAGES, "forward", "predict"):
        cells = [f"{1000 * np.median(results[d][key]):.1f} ({1000 * np.min(results[d][key]):.1f})" for d in devices]
        lines.append(f"| {STAGE_LABELS[key]} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m grasping.bench", description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's)")
    parser.add_argument("--no-write", action="store_true", help="print only; leave BENCHMARKS.md alone")
    args = parser.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    cloud = table_top_cloud(n_points=20000, seed=0)
    points_C, segments = cloud.points_C, np.where(cloud.segments == 0, -1, cloud.segments)  # 0: the table
    variants = [("cpu", "float32"), ("cpu", "bfloat16")] + ([("cuda", "float32")] if torch.cuda.is_available() else [])
    load_start = os.getloadavg()[0]
    results = {}
    for device, precision in variants:
        generator = ContactGraspNetGenerator(ContactGraspNet(), device=device, precision=precision)
        results[f"{device} {precision}"] = time_stages(generator, points_C, args.runs, args.warmup, segments)
    command = "python -m grasping.bench" + (f" --threads {args.threads}" if args.threads else "") + \
        (f" --runs {args.runs}" if args.runs != 10 else "")
    section = format_section(results, command, args.runs, args.warmup, (load_start, os.getloadavg()[0]))
    print(section)
    if not args.no_write:
        write_section(BENCHMARKS, section)
        print(f"written to {BENCHMARKS}")


if __name__ == "__main__":
    main()
