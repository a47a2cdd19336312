"""The cluttered-table pick experiment: scenes, the two-attempt protocol, results and resumption.

Protocol (Contact-GraspNet's robot study): in each scene the targets are picked in the
scene's fixed order; each target gets at most `max_attempts` attempts without
rearranging (the scene is perceived again before a second attempt); a target still on
the table after its attempts is removed and the next one follows; an object knocked
off the table counts against the attempt that did it (and leaves the scene).

A second attempt does not execute again a grasp that the first executed and lost (FilterConfig's
tried_distance, tried_angle): it sees the same scene, and would otherwise choose the same grasp.

Every attempt is simulated in a fresh station built from the scene with the objects
that remain, at the poses where the previous attempt left them, so an attempt is a
pure function of (scene, poses, target, seed, the grasps its target lost before). Each
attempt appends one line to a JSONL file, including the object poses it left behind;
rerunning resumes from there.
"""

import dataclasses
import json
import logging
import math
import subprocess
import time
import typing
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Diagram, DiagramBuilder

from grasping.files import append_line, drop_torn_tail, write_atomically
from grasping.files import read_jsonl as read_results
from grasping.system import GraspGeneratorSystem
from pickplace.feasibility import GraspFilterSystem
from pickplace.perception import PerceptionSystem
from pickplace.planner import PickPlannerSystem
from pickplace.planning_scene import make_planning_scene
from pickplace.reasoning import make_observer
from pickplace.scenario import (
    Range,
    Scenario,
    ScenarioError,
    _transform,
    check_ranges,
    in_bin,
    load_scenario,
    load_typed_yaml,
    on_table,
)
from pickplace.sequencer import EMPTY_HAND_WIDTH, Cause, PickSequencer, make_grasp_generator
from pickplace.station import Station, make_station

log = logging.getLogger(__name__)

MAX_PLANS = 5  # feasible grasps searched for and planned for per attempt, best first
DISPLACED = 0.02  # [m] another object moved more than this: the attempt disturbed the scene


@dataclass
class ExperimentConfig:
    """`scenarios/experiment.yaml`: which scenes, and the protocol's limits."""
    RANGES: typing.ClassVar[dict[str, Range]] = {
        "max_attempts": Range(1, 10), "max_attempt_time": Range(0.0, 3600.0, "s", open_lo=True),
        "seed": Range(0, 2**32 - 1)}
    scenes: list[str] = field(default_factory=list)  # scenario files, relative to this file
    max_attempts: int = 2
    max_attempt_time: float = 60.0  # [s] simulated, per attempt
    seed: int = 0


def code_version() -> str:
    """Short git commit of the code that runs ("-dirty" with uncommitted changes to tracked files), or ""
    outside a git checkout. Every attempt row records it."""
    repo = Path(__file__).resolve().parents[1]
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=repo, capture_output=True, text=True,
                              check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=repo,
                               capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return ""
    return head + ("-dirty" if dirty else "")


def load_experiment(path: str | Path) -> tuple[ExperimentConfig, list[Path]]:
    """The experiment file's config and its scenario files (resolved); ScenarioError names the key."""
    config = load_typed_yaml(path, ExperimentConfig, what="experiment")
    check_ranges(config, str(path))
    if not config.scenes:
        raise ScenarioError(f"{path}: scenes: expected at least one scenario file, got an empty list")
    base = Path(path).resolve().parent
    scenes = [(base / s).resolve() for s in config.scenes]
    first: dict[Path, int] = {}
    for i, scene in enumerate(scenes):
        if not scene.is_file():
            raise ScenarioError(f"{path}: scenes[{i}]: file not found: {scene}")
        if scene in first:
            raise ScenarioError(f"{path}: scenes[{i}]: {config.scenes[i]!r} is scenes[{first[scene]}] again; "
                                "list each scene once")
        first[scene] = i
    return config, scenes


# ----------------------------------------------------------------------------------------------
# One attempt.


def _pose_list(X: RigidTransform) -> list[float]:
    """[x, y, z, qw, qx, qy, qz] of a pose."""
    q = X.rotation().ToQuaternion()
    return [*np.round(X.translation(), 6).tolist(), *np.round([q.w(), q.x(), q.y(), q.z()], 6).tolist()]


def _pose_from_list(values) -> RigidTransform:
    from pydrake.common.eigen_geometry import Quaternion
    x, y, z, qw, qx, qy, qz = values
    return RigidTransform(RotationMatrix(Quaternion(np.array([qw, qx, qy, qz]) / np.linalg.norm([qw, qx, qy, qz]))),
                          [x, y, z])


def scene_with_poses(scenario: Scenario, poses: dict[str, list[float]]) -> Scenario:
    """A copy of `scenario` holding only the objects in `poses`, at those poses."""
    import copy
    scene = copy.deepcopy(scenario)
    scene.base_dir = scenario.base_dir
    objects = []
    for obj in scenario.objects:
        if obj.name in poses:
            X = _pose_from_list(poses[obj.name])
            o = copy.deepcopy(obj)
            o.X_WO = _transform(X.translation(), np.degrees(X.rotation().ToRollPitchYaw().vector()))
            objects.append(o)
    scene.objects = objects
    scene.targets = [t for t in scenario.targets if t in poses]
    return scene


@dataclass
class AttemptResult:
    scene: str
    target: str
    attempt: int  # 1-based
    success: bool
    cause: str  # "success" or why not
    record: dict  # the sequencer's AttemptRecord
    poses_after: dict[str, list[float]]  # objects left on the table (and their poses)
    displaced: list[str]  # other objects moved more than DISPLACED
    knocked_off: list[str]
    wall_time: float  # [s]
    sim_time: float  # [s]
    seed: int
    finished_at: float = 0.0  # [s] Unix time at the end of the attempt (0: rows written before it existed)

    def to_json(self) -> dict:
        return dict(self.__dict__)


def make_pick_diagram(scene: Scenario, target: str, generator, seed: int = 0, meshcat=None, time_origin: float = 0.0,
                      observer=None, tried_X_WG=None) -> tuple[Diagram, Station, PickSequencer]:
    """One attempt's diagram: the station (plant, scene graph, cameras, controllers) -> perception (the first
    camera's segmented cloud, `target` as segment 0) -> grasp generator (``generator.predict``, see
    make_grasp_generator, with ``seed``) -> grasp filter -> planner -> the pick sequencer (the state machine)
    -> the station's arm and hand commands. ``observer``: see PickSequencer. ``tried_X_WG``: (K, 4, 4) grasps
    that earlier attempts on `target` executed and lost, which the filter does not choose again."""
    station = make_station(scene, meshcat=meshcat, time_origin=time_origin)
    planning = make_planning_scene(scene)
    builder = DiagramBuilder()
    builder.AddSystem(station.diagram)
    perception = builder.AddNamedSystem("perception", PerceptionSystem.for_station(station, target))
    grasps = builder.AddNamedSystem("grasp_generator", GraspGeneratorSystem(generator, seed=seed))
    grasp_filter = builder.AddNamedSystem("grasp_filter", GraspFilterSystem(planning, scene.filter, MAX_PLANS,
                                                                            tried_X_WG))
    planner = builder.AddNamedSystem("planner", PickPlannerSystem(planning, scene.planner, MAX_PLANS))
    sequencer = builder.AddNamedSystem("sequencer", PickSequencer(
        planning, target, scene.robot.initial_positions, scene.planner, observer=observer))
    d = station.diagram
    camera = station.camera_names[0]

    def connect(source, port, *sinks, as_port=None):
        for sink in sinks:
            builder.Connect(source.GetOutputPort(port), sink.GetInputPort(as_port or port))

    for port in ("point_cloud_C", "label_image", "X_WC"):
        builder.Connect(d.GetOutputPort(f"{camera}.{port}"), perception.GetInputPort(port))
    connect(perception, "point_cloud", grasps, grasp_filter)
    connect(perception, "X_WC", grasps, grasp_filter)
    connect(perception, "segments", grasps, grasp_filter, sequencer)
    connect(perception, "observation", sequencer)
    connect(grasps, "grasps_W", grasp_filter, sequencer)
    connect(grasp_filter, "feasible", planner, sequencer)
    connect(planner, "plan", sequencer)
    connect(d, "arm.state", grasp_filter, planner, sequencer)
    connect(d, "hand.state", sequencer)
    connect(sequencer, "arm.desired_state", d)
    connect(sequencer, "hand.width", d)
    diagram = builder.Build()
    diagram.set_name("pick")
    return diagram, station, sequencer


def run_attempt(scenario: Scenario, scene_name: str, poses: dict[str, list[float]], target: str, attempt: int,
                generator, seed: int, max_time: float = 60.0, meshcat=None, start_time: float = 0.0,
                tried_X_WG=None) -> AttemptResult:
    """Simulates one attempt on `target` with the objects at `poses`, from simulated time `start_time`
    (a multiple of 1 s: attempts recorded one after the other into one Meshcat animation); `tried_X_WG`: see
    make_pick_diagram."""
    t_wall = time.perf_counter()
    scene = scene_with_poses(scenario, poses)
    if meshcat is not None:  # keep what earlier attempts showed (e.g. objects in the bin)
        scene.visualization.delete_on_initialization_event = False
    observer = make_observer(meshcat, scene.reasoning, f"{scene_name}_{target}_{attempt}")
    diagram, station, sequencer = make_pick_diagram(scene, target, generator, seed, meshcat=meshcat,
                                                    time_origin=start_time, observer=observer, tried_X_WG=tried_X_WG)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant = station.plant
    plant_context = plant.GetMyContextFromRoot(context)
    start = {n: plant.EvalBodyPoseInWorld(plant_context, station.object_body(n)).translation().copy()
             for n in station.objects}
    context.SetTime(start_time)
    simulator.Initialize()
    sequencer_context = sequencer.GetMyContextFromRoot(context)
    while not sequencer.is_done(sequencer_context) and context.get_time() - start_time < max_time:
        simulator.AdvanceTo(context.get_time() + 0.25)
    # Let what was released come to rest.
    simulator.AdvanceTo(context.get_time() + 0.5)
    if observer is not None:
        observer.hide(context.get_time())  # the next attempt shows its own
    record = sequencer.GetOutputPort("record").Eval(sequencer_context)

    poses_after, displaced, knocked = {}, [], []
    target_in_bin = False
    p_target = plant.EvalBodyPoseInWorld(plant_context, station.object_body(target)).translation()
    for name in station.objects:
        X = plant.EvalBodyPoseInWorld(plant_context, station.object_body(name))
        p = X.translation()
        if name == target and in_bin(scene, p):
            target_in_bin = True
            continue
        if in_bin(scene, p):
            continue  # another object went into the bin with it: it leaves the scene
        if not on_table(scene, p):
            knocked.append(name)
            continue
        poses_after[name] = _pose_list(X)
        if name != target and np.linalg.norm(p - start[name]) > DISPLACED:
            displaced.append(name)
    cause = attempt_cause(sequencer.is_done(sequencer_context), record.cause, target_in_bin, target in knocked,
                          [n for n in knocked if n != target], float(np.linalg.norm(p_target - start[target])),
                          record.hand_width_after_lift)
    return AttemptResult(scene=scene_name, target=target, attempt=attempt, success=cause == "success", cause=cause,
                         record=record.to_json(), poses_after=poses_after, displaced=displaced, knocked_off=knocked,
                         wall_time=round(time.perf_counter() - t_wall, 3), finished_at=round(time.time(), 3),
                         sim_time=round(context.get_time() - start_time, 3),
                         seed=seed)


def attempt_cause(done: bool, sequencer_cause: str, target_in_bin: bool, target_off_table: bool,
                  knocked_others: list[str], target_moved: float, hand_width_after_lift: float) -> str:
    """The outcome of an attempt from what the simulation left: "success" or why not (report.py lists them).
    ``target_moved`` [m]: how far the target ended from where it started."""
    if not done:
        return "timeout"
    if knocked_others:
        return "knocked_object_off_table"
    if target_in_bin:
        return "success"
    if sequencer_cause == Cause.NOT_VISIBLE.value and target_moved > DISPLACED:
        return "target_moved_before_perception"  # it rolled or fell before the camera looked
    if sequencer_cause != Cause.EXECUTED.value:
        return sequencer_cause
    if target_off_table:
        return "dropped_off_table"  # no second attempt: the target has left the table
    if hand_width_after_lift > EMPTY_HAND_WIDTH:
        return "dropped"  # held after the lift, back on the table at the end
    return "missed"  # closed on it, lost it during the lift


# ----------------------------------------------------------------------------------------------
# The protocol over one scene, resumable.


def attempt_seed(base: int, scene_index: int, target_index: int, attempt: int) -> int:
    return int(np.random.SeedSequence([base, scene_index, target_index, attempt]).generate_state(1)[0])


def initial_poses(scenario: Scenario) -> dict[str, list[float]]:
    return {o.name: _pose_list(o.X_WO.GetDeterministicValue()) for o in scenario.objects}


def tried_grasps(rows: list[dict], target: str) -> np.ndarray:
    """(K, 4, 4) X_WG of the grasps that the attempts in `rows` on `target` executed without success."""
    X = [r["record"]["grasp"]["X_WG"] for r in rows
         if r["target"] == target and not r["success"] and r["record"].get("grasp", {}).get("X_WG")]
    return np.asarray(X, dtype=float).reshape(-1, 4, 4)


def run_scene(scene_path: Path, scene_index: int, generator: str, config: ExperimentConfig, results: Path,
              record_dir: Path | None = None, progress=None, commit: str = "", meshcat=None) -> list[dict]:
    """Runs (or resumes) the protocol on one scene; appends each attempt to `results` (JSONL), tagged with
    the code's `commit`. `record_dir`: write the scene's Meshcat playback there; `meshcat`: show the attempts
    in this (live) Meshcat."""
    scenario = load_scenario(scene_path)
    scene_name = scene_path.stem
    drop_torn_tail(results)
    done = [r for r in read_results(results) if r["scene"] == scene_name]
    for r in done:  # a results folder holds one experiment seed: resuming must not mix two
        if r.get("target") in scenario.targets and "seed" in r:
            expected = attempt_seed(config.seed, scene_index, scenario.targets.index(r["target"]), int(r["attempt"]))
            if int(r["seed"]) != expected:
                raise ValueError(f"{results}: holds attempts of another experiment seed than {config.seed} (attempt "
                                 f"{r['attempt']} of {r['target']} ran with attempt seed {r['seed']}, expected "
                                 f"{expected}); use another results folder")
    grasp_generator = None
    clock = 0.0  # simulated time at which the next attempt starts (attempts follow each other when recording)
    if record_dir is not None:
        if meshcat is None:
            from pickplace.station import local_meshcat
            meshcat = local_meshcat()
        meshcat.StartRecording(frames_per_second=30.0, set_visualizations_while_recording=False)
    poses = done[-1]["poses_after"] if done else initial_poses(scenario)
    finished = {(r["target"], r["attempt"]) for r in done}
    out = list(done)
    for target_index, target in enumerate(scenario.targets):
        history = [r for r in out if r["target"] == target]
        if any(r["success"] for r in history):
            continue
        for attempt in range(1, config.max_attempts + 1):
            if (target, attempt) in finished:
                continue
            if target not in poses:
                break  # knocked off the table earlier: nothing left to pick
            if grasp_generator is None:
                grasp_generator = make_grasp_generator(scenario.grasp_generator, generator)
            seed = attempt_seed(config.seed, scene_index, target_index, attempt)
            result = run_attempt(scenario, scene_name, poses, target, attempt, grasp_generator, seed,
                                 config.max_attempt_time, meshcat=meshcat, start_time=clock,
                                 tried_X_WG=tried_grasps(out, target))
            if meshcat is not None:
                clock += float(np.ceil(result.sim_time)) + 1.0
            row = result.to_json()
            row["generator"] = generator
            row["commit"] = commit
            append_result(results, row)
            out.append(row)
            poses = result.poses_after
            if progress is not None:
                progress(row)
            if result.success:
                break
        if target in poses and not any(r["success"] for r in out if r["target"] == target):
            poses = {n: p for n, p in poses.items() if n != target}  # removed after its failed attempts
    if record_dir is not None:
        from pickplace.simulation import write_recording
        write_recording(meshcat, record_dir / f"{scene_name}.html")
    return out


def finished_attempts(out_dir: Path) -> int:
    """Attempts recorded so far in `out_dir`'s per-scene files (``attempts/<scene>.jsonl``, appended as each
    attempt ends; the merged ``attempts.jsonl`` is only rewritten when a run completes)."""
    return sum(len(read_results(f)) for f in sorted((Path(out_dir) / "attempts").glob("*.jsonl")))


def strict_json(value, indent: int | None = None) -> str:
    """`value` as strict JSON: NaN and inf (values not measured, e.g. the hand's width after a lift that never
    happened) become null, which every JSON parser reads."""
    def finite(v):
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: finite(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [finite(x) for x in v]
        return v

    return json.dumps(finite(value), indent=indent, allow_nan=False)


def json_line(row: dict) -> str:
    """``row`` as one line of strict JSON (strict_json)."""
    return strict_json(row) + "\n"


def append_result(path: Path, row: dict) -> None:
    """Appends `row` as one line of strict JSON that reaches the disk whole or torn (grasping.files.append_line;
    drop_torn_tail removes a torn one on resume)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    append_line(path, json_line(row))


def _scene_task(task):
    """One scene in a worker process: results go to the scene's own JSONL file."""
    scene_path, scene_index, generator, config, out_dir, record_dir, commit = task
    logging.getLogger("drake").setLevel(logging.WARNING)  # the collision checker's per-attempt notices
    results = out_dir / "attempts" / f"{Path(scene_path).stem}.jsonl"

    def progress(row):
        print(f"{generator} {row['scene']} {row['target']} attempt {row['attempt']}: {row['cause']} "
              f"({row['wall_time']:.0f} s wall, {row['sim_time']:.0f} s simulated)", flush=True)

    run_scene(Path(scene_path), scene_index, generator, config, results, record_dir, progress=progress, commit=commit)
    return str(results)


def run_experiment(experiment_path: Path, generator: str, out_dir: Path, workers: int = 1, executor: str = "local",
                   record_dir: Path | None = None, seed: int | None = None) -> list[dict]:
    """All scenes (in parallel over `workers`), then the merged per-attempt JSONL in `out_dir`. ``seed``: the
    experiment seed instead of the file's (every attempt's seed derives from it: attempt_seed)."""
    from tqdm import tqdm

    from grasping.parallel import map_tasks

    config, scenes = load_experiment(experiment_path)
    if seed is not None:
        config = dataclasses.replace(config, seed=seed)
        check_ranges(config, "--seed")
    out_dir = Path(out_dir)
    commit = code_version()
    tasks = [(str(p), i + 1, generator, config, out_dir, record_dir, commit) for i, p in enumerate(scenes)]
    t0 = time.perf_counter()
    with tqdm(total=len(tasks), desc=f"{generator}: scenes", unit="scene") as bar:
        for _ in map_tasks(_scene_task, tasks, executor=executor, workers=workers):
            bar.update(1)
    rows = [r for p in scenes for r in read_results(out_dir / "attempts" / f"{p.stem}.jsonl")]
    merged = out_dir / "attempts.jsonl"
    write_atomically(merged, "".join(json_line(r) for r in rows))
    earlier = sorted({r.get("commit", "") for r in rows} - {commit})
    if earlier:
        log.warning("%s: %s holds attempts of other code versions too: %s (now %s)", generator, merged,
                    ", ".join(c or "unrecorded" for c in earlier), commit or "unknown")
    log.info("%s: %d attempts in %.0f s", generator, len(rows), time.perf_counter() - t0)
    return rows


def wall_time(rows: list[dict]) -> dict:
    """What the attempt rows say of the time spent: ``attempts`` (s, summed over attempts) and ``elapsed`` (s,
    the span the attempts covered, overlapping ones of parallel workers counted once; a killed and resumed run
    counts the attempts it kept, not the time lost). Rows without ``finished_at`` count in the sum only."""
    spans = sorted((r["finished_at"] - r["wall_time"], r["finished_at"]) for r in rows if r.get("finished_at"))
    elapsed, end = 0.0, -math.inf
    for a, b in spans:
        if b > end:
            elapsed += b - max(a, end)
            end = b
    return {"attempts": round(sum(r.get("wall_time", 0.0) for r in rows), 1), "elapsed": round(elapsed, 1),
            "rows": len(rows), "rows_timed": len(spans)}


def summarize(rows: list[dict], targets_per_scene: dict[str, list[str]]) -> dict:
    """The paper's figures: success rate, first-attempt success rate, number of attempts; per scene; causes."""
    def figures(scene_rows, targets):
        n = len(targets)
        picked = {(r["scene"], r["target"]) for r in scene_rows if r["success"]}
        first = {(r["scene"], r["target"]) for r in scene_rows if r["success"] and r["attempt"] == 1}
        causes = {}
        for r in scene_rows:
            if not r["success"]:
                causes[r["cause"]] = causes.get(r["cause"], 0) + 1
        return {"targets": n, "success": len(picked), "first_attempt": len(first), "attempts": len(scene_rows),
                "success_rate": len(picked) / n if n else 0.0, "first_attempt_rate": len(first) / n if n else 0.0,
                "failure_causes": causes,
                "displacing_attempts": sum(bool(r.get("displaced")) for r in scene_rows)}

    per_scene = {s: figures([r for r in rows if r["scene"] == s], t) for s, t in targets_per_scene.items()}
    total = figures(rows, [(s, t) for s, ts in targets_per_scene.items() for t in ts])
    return {"total": total, "scenes": per_scene}
