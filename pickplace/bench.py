"""Station benchmarks: diagram build time, real-time factor of the demo, time per RGB-D frame.

    python -m pickplace.bench [--scenario scenarios/demo.yaml] [--repeats 5] [--no-write]

Prints a table and replaces the `## Station` section of BENCHMARKS.md with it
(command, machine, date included).
"""
from __future__ import annotations

import argparse
import datetime
import statistics
import time
from pathlib import Path

import numpy as np
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator

from grasping.benchmarks import machine, write_section
from pickplace.objects import MODELS_DIR
from pickplace.scenario import load_scenario
from pickplace.simulation import hold_initial_configuration
from pickplace.station import make_station

REPO = MODELS_DIR.parent
SECTION = "## Station"


def bench_build(scenario, repeats: int) -> list[float]:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        station = make_station(scenario)
        station.diagram.CreateDefaultContext()
        times.append(time.perf_counter() - t0)
    return times


def bench_simulation(scenario, duration: float, repeats: int) -> list[float]:
    factors = []
    for _ in range(repeats):
        station = make_station(scenario)
        simulator = Simulator(station.diagram)
        hold_initial_configuration(station, simulator.get_mutable_context())
        simulator.Initialize()
        t0 = time.perf_counter()
        simulator.AdvanceTo(duration)
        factors.append(duration / (time.perf_counter() - t0))
    return factors


def bench_frames(scenario, frames: int) -> tuple[float, list[float], list[float]]:
    """(first frame, later RGB-D frames, point clouds) [s]; each frame sees a moved object."""
    station = make_station(scenario)
    diagram, plant = station.diagram, station.plant
    context = diagram.CreateDefaultContext()
    hold_initial_configuration(station, context)
    plant_context = plant.GetMyContextFromRoot(context)
    name = scenario.cameras[0].config.name
    ports = [diagram.GetOutputPort(f"{name}.{p}") for p in ("rgb_image", "depth_image", "label_image")]
    cloud = diagram.GetOutputPort(f"{name}.point_cloud_W")
    body = station.object_body(next(iter(station.objects)))
    X0 = plant.EvalBodyPoseInWorld(plant_context, body)

    def frame(i):
        plant.SetFreeBodyPose(plant_context, body, RigidTransform(X0.rotation(), X0.translation() + [0, 0, 1e-4 * i]))
        t0 = time.perf_counter()
        for port in ports:
            port.Eval(context)
        t1 = time.perf_counter()
        cloud.Eval(context)
        return t1 - t0, time.perf_counter() - t1

    first, _ = frame(0)
    later = [frame(i + 1) for i in range(frames)]
    return first, [a for a, _ in later], [b for _, b in later]


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenario", type=Path, default=REPO / "scenarios" / "demo.yaml")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--no-write", action="store_true", help="print only; leave BENCHMARKS.md alone")
    args = parser.parse_args(argv)
    scenario = load_scenario(args.scenario)

    build = bench_build(scenario, args.repeats)
    rtf = bench_simulation(scenario, scenario.simulation_duration, max(1, args.repeats // 2))
    first, frames, clouds = bench_frames(scenario, args.frames)
    cam = scenario.cameras[0].config
    rows = [
        ("build the diagram (+ default context)", f"{statistics.median(build):.2f} s",
         f"median of {len(build)}; min {min(build):.2f} s"),
        (f"simulate the demo ({scenario.simulation_duration:g} s, {len(scenario.objects)} objects, "
         f"dt {scenario.plant_config.time_step:g} s), no visualiser",
         f"real-time factor {statistics.median(rtf):.2f}", f"median of {len(rtf)}"),
        (f"first RGB-D frame ({cam.width}x{cam.height}: colour + depth + label)", f"{first * 1e3:.0f} ms",
         "includes renderer set-up"),
        ("later RGB-D frames (colour + depth + label)", f"{statistics.median(frames) * 1e3:.1f} ms",
         f"median of {len(frames)}; p90 {np.percentile(frames, 90) * 1e3:.1f} ms"),
        ("depth -> world point cloud (XYZ + RGB)", f"{statistics.median(clouds) * 1e3:.1f} ms",
         f"median of {len(clouds)}"),
    ]
    command = "python -m pickplace.bench" + (f" --scenario {args.scenario}" if argv else "")
    scenario_path = args.scenario.relative_to(REPO) if args.scenario.is_relative_to(REPO) else args.scenario
    lines = [SECTION, "",
             f"Measured {datetime.date.today().isoformat()} on {machine()}, drake 1.51.1,",
             f"with `{command}` (`make bench`), scenario `{scenario_path}`.",
             "", "| what | figure | note |", "|---|---|---|"]
    lines += [f"| {a} | {b} | {c} |" for a, b, c in rows]
    text = "\n".join(lines) + "\n"
    print(text)
    if not args.no_write:
        write_section(REPO / "BENCHMARKS.md", text)


if __name__ == "__main__":
    main()
