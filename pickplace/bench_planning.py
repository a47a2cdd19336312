"""Planning benchmark: time per pick (grasp filtering + trajectories) on the demo scene.

    python -m pickplace.bench_planning [--scenario scenarios/demo.yaml] [--repeats 3] [--no-write]

The station (`make_station`) renders camera0's point cloud in W and its label image (segments). For
every object, candidate grasps are synthesised from its known pose and size in the scenario (top-down
across each narrow side, side grasps from the robot's direction), scored at random (seeded). One pick
= SceneCloud (static geometry and robot removed) + `filter_grasps` (max_feasible 3) + obstacle columns
from the cloud + `plan_pick` (transit, approach, lift, transport to the bin) for the best feasible
grasp, the next one if that fails. Prints a table and replaces the `## Planning` section of
BENCHMARKS.md (command, machine, date included).
"""
from __future__ import annotations

import argparse
import datetime
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from grasping.benchmarks import machine, write_section
from grasping.gripper import BASELINE_DEPTH, MAX_GRASP_WIDTH
from grasping.types import GraspSet
from pickplace import perception
from pickplace.bench import REPO
from pickplace.feasibility import SceneCloud, filter_grasps
from pickplace.objects import library_object
from pickplace.planner import drop_pose, held_object_box, plan_pick
from pickplace.planning_scene import make_planning_scene, segment_columns, voxel_downsample
from pickplace.scenario import load_scenario
from pickplace.station import make_station

SECTION = "## Planning"


def _top_down(p, closing_W) -> np.ndarray:
    y = np.asarray(closing_W, float)
    y /= np.linalg.norm(y)
    z = np.array([0.0, 0.0, -1.0])
    X = np.eye(4)
    X[:3, :3] = np.column_stack([np.cross(y, z), y, z])
    X[:3, 3] = np.asarray(p, float) - BASELINE_DEPTH * z
    return X


def _side(p, approach_W) -> np.ndarray:
    z = np.asarray(approach_W, float)
    z /= np.linalg.norm(z)
    y = np.cross([0.0, 0.0, 1.0], z)
    X = np.eye(4)
    X[:3, :3] = np.column_stack([np.cross(y, z), y, z])
    X[:3, 3] = np.asarray(p, float) - BASELINE_DEPTH * z
    return X


def _object_vertices_W(obj, n: int, rng) -> np.ndarray:
    """Up to n vertices of the object's visual mesh, at its scenario pose, in W."""
    import trimesh
    info = library_object(obj.model)
    mesh = trimesh.load(info.sdf.parent / "visual.obj", force="mesh")
    V = np.asarray(mesh.vertices)
    if len(V) > n:
        V = V[rng.choice(len(V), n, replace=False)]
    X = obj.X_WO.GetDeterministicValue().GetAsMatrix4()
    return V @ X[:3, :3].T + X[:3, 3]


def _grasp_width(V_G: np.ndarray, opening_max: float = 0.08):
    """(width, centre offset along y) of an object whose vertices V_G (in a provisional G) lie between the
    fingers, or None when the fingers' own space (at width + 1 cm) is not free of vertices. Only vertices the
    fingers sweep through matter (G x within +-1 cm, and up to the pad's far edge along z)."""
    swept = (np.abs(V_G[:, 0]) <= 0.0105) & (V_G[:, 2] <= BASELINE_DEPTH + 0.009)
    at_pads = swept & (V_G[:, 2] >= BASELINE_DEPTH - 0.009)
    inside = at_pads & (np.abs(V_G[:, 1]) < opening_max / 2)
    if inside.sum() < 5:
        return None
    y = V_G[inside, 1]
    width, mid = float(y.max() - y.min()), float((y.max() + y.min()) / 2)
    if width > MAX_GRASP_WIDTH:
        return None
    q = min(width + 0.01, 0.08) / 2
    yy = V_G[swept, 1] - mid
    if np.any((np.abs(yy) > q) & (np.abs(yy) < q + 0.026)):  # something where a finger would be
        return None
    return width, mid


def synthesize_grasps(scenario, labels: dict[str, int], seed: int = 0, per_object: int = 6) -> dict[str, GraspSet]:
    """Per object, at its known pose: top-down grasps (closing directions every 30 deg, centres at and
    around the object's centre, pad centre 2.5 cm under the top) and side grasps from the robot base's
    direction (+-25 deg); each kept only if the object's mesh fits between the open fingers, with the
    width measured there. At most `per_object` per object, random scores (seeded)."""
    rng = np.random.default_rng(seed)
    out = {}
    for obj in scenario.objects:
        V = _object_vertices_W(obj, 4000, rng)
        c = np.array([V[:, 0].mean(), V[:, 1].mean()])
        top = float(V[:, 2].max())
        poses, widths = [], []
        for theta in np.arange(0.0, np.pi, np.pi / 6):
            closing = np.array([np.cos(theta), np.sin(theta), 0.0])
            across = np.array([-closing[1], closing[0], 0.0])
            for dy in (0.0, -0.04, 0.04):
                for dx in (0.0, -0.02, 0.02):
                    p = np.array([*(c + dy * closing[:2] + dx * across[:2]), max(top - 0.025, top / 2)])
                    X = _top_down(p, closing)
                    V_G = (V - X[:3, 3]) @ X[:3, :3]
                    fit = _grasp_width(V_G)
                    if fit is not None:
                        X[:3, 3] += fit[1] * X[:3, 1]
                        poses.append(X)
                        widths.append(fit[0])
        radial = c / np.linalg.norm(c)
        for angle in (0.0, 0.44, -0.44):
            ca, sa = np.cos(angle), np.sin(angle)
            a = np.array([ca * radial[0] - sa * radial[1], sa * radial[0] + ca * radial[1], 0.0])
            p = np.array([*c, max(0.045, min(top / 2, 0.08))])
            X = _side(p, a)
            V_G = (V - X[:3, 3]) @ X[:3, :3]
            fit = _grasp_width(V_G)
            if fit is not None:
                X[:3, 3] += fit[1] * X[:3, 1]
                poses.append(X)
                widths.append(fit[0])
        if len(poses) > per_object:
            keep = np.sort(rng.choice(len(poses), per_object, replace=False))
            poses, widths = [poses[i] for i in keep], [widths[i] for i in keep]
        n = len(poses)
        X = np.array(poses).reshape(n, 4, 4)
        out[obj.name] = GraspSet(X, np.array(widths), rng.uniform(0.2, 1.0, n),
                                 X[:, :3, 3] + BASELINE_DEPTH * X[:, :3, 2] if n else np.zeros((0, 3)),
                                 np.full(n, labels[obj.name], dtype=np.int64), "W")
    return out


def observe(station):
    """camera0's cloud in W (N, 3) with its per-point segments (pickplace.perception), and each object's
    segment."""
    context = station.diagram.CreateDefaultContext()
    station.diagram.GetInputPort("arm.desired_state").FixValue(context, station.default_arm_command())
    station.diagram.GetInputPort("hand.width").FixValue(context, [station.scenario.robot.initial_hand_width])
    seen = perception.observe(station, context)
    return seen.points_W, seen.segments, {name: seen.segment_id(name) for name in seen.segment_names}


def one_pick(scene, q0, cloud_points, cloud_labels, grasps: GraspSet, config, checks, q_drop=None):
    """Filtering (``checks``: FilterConfig) + planning (``config``: PlannerConfig) for one target; returns
    (timings dict, success, detail)."""
    t0 = time.perf_counter()
    timings = {}
    scene_cloud = SceneCloud.make(cloud_points, scene, segments=cloud_labels, q_robot=q0)
    timings["cloud"] = time.perf_counter() - t0
    t1 = time.perf_counter()
    result = filter_grasps(scene, grasps, q0, None, config=checks, max_feasible=3, scene_cloud=scene_cloud)
    timings["filter"] = time.perf_counter() - t1
    counts = result.counts()
    plan, target = None, None
    t1 = time.perf_counter()
    columns = segment_columns(scene_cloud.points_W, scene_cloud.segments, floor_z=scene.table_top_z)
    timings["columns"] = time.perf_counter() - t1
    t1 = time.perf_counter()
    for grasp in result.feasible:
        target = grasp.segment_id
        held = held_object_box(scene_cloud.points_W[scene_cloud.segments == target], grasp.X_WG)
        plan = plan_pick(scene, q0, grasp, config, q_drop=q_drop, cloud_obstacles=columns, held_box=held)
        if plan.success:
            break
    timings["plan"] = time.perf_counter() - t1
    timings["total"] = time.perf_counter() - t0
    if plan is not None:
        for k in ("obstacles", "transit", "approach", "lift", "transport"):
            timings[k] = plan.timings.get(k, 0.0)
    success = plan is not None and plan.success
    if not result.feasible:
        detail = "no feasible grasp: " + ", ".join(f"{k} x{v}" for k, v in sorted(counts.items()))
    else:
        detail = plan.reason if not success else plan.segments["transit"].method
    return timings, success, detail, counts, (plan.trajectory.end_time() if success else float("nan")), target


def run(scenario_path: Path, repeats: int) -> tuple[str, dict]:
    scenario = load_scenario(scenario_path)
    config, checks = scenario.planner, scenario.filter
    t0 = time.perf_counter()
    station = make_station(scenario)
    points, labels, object_labels = observe(station)
    t_observe = time.perf_counter() - t0
    t0 = time.perf_counter()
    points, labels = voxel_downsample(points, 0.004, labels)
    t_voxel = time.perf_counter() - t0
    t0 = time.perf_counter()
    scene = make_planning_scene(scenario)
    t_scene = time.perf_counter() - t0
    grasps = synthesize_grasps(scenario, object_labels, seed=scenario.random_seed)
    q0 = np.asarray(scenario.robot.initial_positions)
    from pickplace.feasibility import solve_ik
    q_drop = solve_ik(scene, drop_pose(scene, config), [q0]).q

    rows, totals = [], []
    per_stage: dict[str, list[float]] = {}
    successes = 0
    for rep in range(repeats):
        for name, gs in grasps.items():
            timings, ok, detail, counts, duration, _ = one_pick(scene, q0, points, labels, gs, config, checks, q_drop)
            totals.append(timings["total"])
            successes += ok
            for k, v in timings.items():
                per_stage.setdefault(k, []).append(v)
            if rep == 0:
                rows.append((name, len(gs), counts.get("feasible", 0), "yes" if ok else "no", detail,
                             f"{duration:.1f}", f"{timings['total']:.2f}"))
    n = len(totals)
    med = statistics.median(totals)
    stage = {k: statistics.median(v) * 1e3 for k, v in per_stage.items()}
    lines = [
        f"Command: `python -m pickplace.bench_planning --scenario {scenario_path} --repeats {repeats}`",
        f"Machine: {machine()}; drake 1.51.1, SNOPT; date {datetime.date.today().isoformat()}.",
        "",
        (f"Scene: {len(scenario.objects)} objects; camera0's cloud, {len(points)} points after a 4 mm voxel "
         f"grid; {sum(len(g) for g in grasps.values())} candidate grasps synthesised at the objects' known "
         f"poses (top-down and side, widths measured on the meshes, random scores). One pick = cloud clean-up "
         f"+ filter (stop at 3 feasible) + obstacle columns of the cloud + approach / lift / transport / "
         f"transit plans for the best feasible grasp (the next one if that fails). Every object is picked "
         f"from the same initial scene; {repeats} rounds."),
        "",
        (f"Settings (scenario `planner` and `filter`): free motions keep >= {config.min_clearance * 100:g} cm clearance "
         f"(optimised for {(config.min_clearance + config.collision_margin) * 100:g} cm, SNOPT, "
         f"{config.num_control_points} control points, order {config.spline_order}, URDF velocity and "
         f"acceleration limits x{config.velocity_scale:g} / x{config.acceleration_scale:g}); every trajectory "
         f"checked every {config.check_joint_step:g} rad and {config.check_cartesian_step * 100:g} cm of hand "
         f"travel; hand vs cloud margin {checks.hand_margin * 1e3:g} mm (target's own points "
         f"{checks.target_margin * 1e3:g} mm), opening = width + {checks.width_margin * 100:g} cm; "
         f"approach {checks.pregrasp_distance * 100:g} cm and lift {checks.lift_height * 100:g} cm at "
         f"{config.cartesian_speed:g} m/s; time limit {config.time_limit:g} s per query."),
        "",
        "| measure | value |",
        "|---|---|",
        f"| **median planning time per pick** (filter + trajectories), {n} picks | **{med:.2f} s** (target <= 2 s) |",
        f"| mean / max per pick | {statistics.mean(totals):.2f} s / {max(totals):.2f} s |",
        (f"| median per stage: cloud clean-up / filter / columns / add to checker | {stage['cloud']:.0f} / "
         f"{stage['filter']:.0f} / {stage['columns']:.0f} / {stage.get('obstacles', 0):.0f} ms |"),
        (f"| median per stage: transit / approach / lift / transport | {stage.get('transit', 0):.0f} / "
         f"{stage.get('approach', 0):.0f} / {stage.get('lift', 0):.0f} / {stage.get('transport', 0):.0f} ms |"),
        f"| picks planned | {successes} / {n} |",
        (f"| one-off: station + rendered cloud / voxel grid / planning scene | {t_observe:.2f} s / "
         f"{t_voxel * 1e3:.0f} ms / {t_scene * 1e3:.0f} ms |"),
        "",
        "| object | grasps | feasible (of max 3) | planned | transit method or failure | trajectory [s] | time [s] |",
        "|---|---|---|---|---|---|---|",
    ]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    summary = {"median_s": med, "successes": successes, "picks": n}
    return "\n".join(lines), summary


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=Path, default=Path("scenarios/demo.yaml"))
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--no-write", action="store_true", help="print only; leave BENCHMARKS.md alone")
    args = parser.parse_args(argv)
    text, _ = run(args.scenario, args.repeats)
    print(text)
    if not args.no_write:
        write_section(REPO / "BENCHMARKS.md", f"{SECTION}\n\n{text}\n")
        print(f"\nwrote the {SECTION} section of {REPO / 'BENCHMARKS.md'}", file=sys.stderr)


if __name__ == "__main__":
    main()
