"""Scenario schema: everything needed to build one simulated pick-and-place station.

In the style of Drake's `examples/hardware_sim`: one `Scenario` dataclass made of
Drake's own config structs (MultibodyPlantConfig, CameraConfig,
VisualizationConfig, schema.Transform) where they exist, read from YAML with
`pydrake.common.yaml.yaml_load_typed`.

Units are SI (metres, radians, seconds, kilograms, newtons). Poses are
`schema.Transform`s; `X_WO` is object O in world W. The world origin is at the
Panda's base, on the table top plane (table top at z = 0 by default).

Loading validates what yaml_load_typed does not explain well: every key is
checked against the schema and every scalar against its type *before* the typed
load, so an error names the YAML file, the key path (e.g. `objects[2].X_WO`) and
what was expected. Referenced files (robot model, object meshes or SDFs) must
exist.
"""
import dataclasses
import difflib
import functools
import math
import re
import typing
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from pydrake.common.schema import Rotation, Transform
from pydrake.common.yaml import yaml_load_typed
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.sensors import CameraConfig
from pydrake.visualization import VisualizationConfig

from grasping.contact_graspnet.settings import InferenceOverrides
from grasping.gripper import COMMAND_MARGIN
from grasping.ranges import Range, non_finite
from pickplace.objects import check_model_file, check_object_model
from pickplace.reasoning import ReasoningConfig

PANDA_URDF = "package://drake_models/franka_description/urdf/panda_arm_hand.urdf"
PANDA_HOME = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]


class ScenarioError(ValueError):
    """A scenario file is malformed: the message names the file, the key and what was expected."""


def _transform(xyz=(0.0, 0.0, 0.0), rpy_deg=(0.0, 0.0, 0.0), base_frame: str | None = None) -> Transform:
    t = Transform()
    t.base_frame = base_frame
    t.translation = np.asarray(xyz, dtype=float)
    rotation = Rotation()
    rotation.value = Rotation.Rpy(deg=np.asarray(rpy_deg, dtype=float))
    t.rotation = rotation
    return t


def _default_plant_config() -> MultibodyPlantConfig:
    # SAP is required by PD-controlled actuators and the finger coupler constraint.
    return MultibodyPlantConfig(time_step=0.002, discrete_contact_approximation="sap",
                                contact_model="hydroelastic_with_fallback")


MAX_DISTANCE = 100.0
"""[m] Largest coordinate a scenario may place anything at (the station is a table a metre or two across)."""


@dataclass
class RobotConfig:
    """The Franka Panda arm and hand, and their joint-level controllers."""
    RANGES: typing.ClassVar[dict[str, Range]] = {
        "initial_positions": Range(-2 * math.pi, 2 * math.pi, "rad"), "initial_hand_width": Range(0.0, 0.08, "m"),
        "arm_kp": Range(0.0, 1e5, "N m/rad", open_lo=True), "arm_kd": Range(0.0, 1e4, "N m s/rad"),
        "hand_kp": Range(0.0, 1e6, "N/m", open_lo=True), "hand_kd": Range(0.0, 1e4, "N s/m"),
        "hand_force_limit": Range(0.0, 1000.0, "N", open_lo=True)}
    model: str = PANDA_URDF
    # Pose of the Panda base (panda_link0) in world.
    X_WB: Transform = field(default_factory=_transform)
    # Arm joint positions panda_joint1..7 at t = 0 [rad].
    initial_positions: list[float] = field(default_factory=lambda: list(PANDA_HOME))
    # Distance between the finger pads at t = 0 [m], 0 .. 0.08.
    initial_hand_width: float = 0.08
    # PD gains of the arm's joint actuators [N m / rad], [N m s / rad]; gravity is compensated exactly.
    arm_kp: list[float] = field(default_factory=lambda: [600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0])
    arm_kd: list[float] = field(default_factory=lambda: [50.0, 50.0, 50.0, 50.0, 20.0, 15.0, 5.0])
    # PD gains of each finger [N/m], [N s/m] and the grasp force limit per finger [N].
    hand_kp: float = 2000.0
    hand_kd: float = 40.0
    hand_force_limit: float = 40.0


@dataclass
class TableConfig:
    """A box table; its top face is at `top_z`."""
    RANGES: typing.ClassVar[dict[str, Range]] = {
        "size": Range(0.0, 10.0, "m", open_lo=True), "center_xy": Range(-MAX_DISTANCE, MAX_DISTANCE, "m"),
        "top_z": Range(-10.0, 10.0, "m"), "friction": Range(0.0, 10.0, open_lo=True), "color": Range(0.0, 1.0)}
    size: list[float] = field(default_factory=lambda: [1.4, 1.6, 0.05])  # x, y, thickness [m]
    center_xy: list[float] = field(default_factory=lambda: [0.35, 0.0])  # [m] in world
    top_z: float = 0.0
    friction: float = 0.6
    color: list[float] = field(default_factory=lambda: [0.72, 0.58, 0.42, 1.0])


@dataclass
class BinConfig:
    """An open box that picked objects are dropped into; it stands on the table."""
    RANGES: typing.ClassVar[dict[str, Range]] = {
        "inner_size": Range(0.0, 5.0, "m", open_lo=True), "wall_thickness": Range(0.0, 0.5, "m", open_lo=True),
        "friction": Range(0.0, 10.0, open_lo=True), "color": Range(0.0, 1.0)}
    enabled: bool = True
    # Pose of the bin frame (centre of the bin floor's bottom face) in world.
    X_WB: Transform = field(default_factory=lambda: _transform((0.2, -0.5, 0.0)))
    inner_size: list[float] = field(default_factory=lambda: [0.36, 0.30, 0.12])  # x, y, wall height [m]
    wall_thickness: float = 0.01
    friction: float = 0.6
    color: list[float] = field(default_factory=lambda: [0.25, 0.35, 0.55, 1.0])


@dataclass
class ObjectConfig:
    """One object: a library name (`models/objects`), or a path to an SDF/URDF or a mesh."""
    RANGES: typing.ClassVar[dict[str, Range]] = {"mass_kg": Range(0.0, 1000.0, "kg", open_lo=True)}
    name: str = ""
    model: str = ""
    X_WO: Transform = field(default_factory=_transform)
    # Mass for a user mesh [kg]; library objects and SDF/URDF files carry their own.
    mass_kg: typing.Optional[float] = None


@dataclass
class DepthNoiseConfig:
    """Gaussian noise added to the depth image [m], clipped at +-clip; seeded by the scenario."""
    RANGES: typing.ClassVar[dict[str, Range]] = {"sigma": Range(0.0, 0.1, "m"), "clip": Range(0.0, 1.0, "m")}
    sigma: float = 0.0
    clip: float = 0.005


@dataclass
class LookAt:
    """Camera placement by eye and target points in world [m]; up is world +z."""
    RANGES: typing.ClassVar[dict[str, Range]] = {"eye": Range(-MAX_DISTANCE, MAX_DISTANCE, "m"),
                                                 "target": Range(-MAX_DISTANCE, MAX_DISTANCE, "m")}
    eye: list[float] = field(default_factory=lambda: [1.2, 0.0, 0.6])
    target: list[float] = field(default_factory=lambda: [0.5, 0.0, 0.0])


@dataclass
class RgbdCameraConfig:
    """A tripod RGB-D camera: Drake's CameraConfig plus depth noise and an optional look-at pose."""
    config: CameraConfig = field(default_factory=lambda: CameraConfig(depth=True, label=True))
    # When set, replaces config.X_PB (with the world as parent).
    look_at: typing.Optional[LookAt] = None
    depth_noise: DepthNoiseConfig = field(default_factory=DepthNoiseConfig)


BUILTIN_GENERATORS = ("contact_graspnet", "antipodal")
_PLUGIN = re.compile(r"^[A-Za-z_][\w.]*:[A-Za-z_]\w*$")


def check_generator_name(kind: str) -> str:
    """``kind`` if it names a generator: one of BUILTIN_GENERATORS or an import path ``module:Name`` (a
    class, or a function, that builds an object with ``predict(points_C, segments, seed, up_C)``);
    ValueError otherwise."""
    if kind in BUILTIN_GENERATORS or _PLUGIN.match(kind):
        return kind
    raise ValueError(f"expected contact_graspnet, antipodal or an import path 'module:Name', got {kind!r}")


@dataclass
class GraspGeneratorConfig:
    """Which grasp generator to use, and Contact-GraspNet's inference settings."""
    RANGES: typing.ClassVar[dict[str, Range]] = {"max_grasps": Range(1, 10000)}
    kind: str = "contact_graspnet"  # contact_graspnet | antipodal | module:Name (your own, see README)
    checkpoint: str = ""  # empty: the shipped checkpoint
    # Contact-GraspNet's inference settings (grasping.contact_graspnet.inference.InferenceConfig: score
    # thresholds, passes, local regions, the steps after the network); a setting left out is the one the
    # checkpoint carries (its calibrated thresholds among them), or InferenceConfig's default. The pick
    # experiment runs 8 pooled passes over the whole cloud (more contacts on a small target).
    inference: InferenceOverrides = field(default_factory=lambda: InferenceOverrides(forward_passes=8))
    # The antipodal baseline: at most this many grasps (Contact-GraspNet: inference.max_grasps).
    max_grasps: int = 150
    # Contact-GraspNet: re-score the grasps with the learned re-scorer (grasping.rescore), a small network
    # that reads the observed cloud around each hand; rescorer: its checkpoint (empty: the shipped one).
    # Off by default: it ranks better on held-out procedural scenes and worse in the pick experiment
    # (models/contact_graspnet/MODEL_CARD.md).
    rescore: bool = False
    rescorer: str = ""


@dataclass
class FilterConfig:
    """Grasp feasibility filter settings (pickplace.feasibility): which grasps the arm can reach and execute."""
    RANGES: typing.ClassVar[dict[str, Range]] = {
        **{k: Range(0.0, 1.0, "m") for k in ("pregrasp_distance", "lift_height")},
        **{k: Range(0.0, 0.1, "m") for k in ("hand_margin", "target_margin", "width_margin", "static_margin",
                                              "arm_cloud_margin", "arm_clearance")},
        "max_approach_up": Range(-1.0, 1.0), "max_feasible": Range(0, 100000),
        "ik_position_tolerance": Range(0.0, 0.1, "m", True), "ik_orientation_tolerance": Range(0.0, 1.0, "rad", True),
        "max_approach_joint_step": Range(0.0, 2 * math.pi, "rad", True), "ik_joint_margin": Range(0.0, 0.5, "rad"),
        "tried_distance": Range(0.0, 0.2, "m"), "tried_angle": Range(0.0, math.pi, "rad")}
    pregrasp_distance: float = 0.10  # [m] back along the approach
    lift_height: float = 0.15  # [m] straight up from the grasp (the sequencer raises it above tall clutter)
    hand_margin: float = 0.004  # [m] hand boxes grown by this for the point-cloud check
    target_margin: float = 0.0  # [m] the same for points of the grasped segment (when labels are known)
    width_margin: float = COMMAND_MARGIN  # [m] (0.01) the open hand is checked at grasp width + this (capped at 0.08)
    open_wide_retry: bool = True  # a grasp whose open hand hits the cloud is checked again fully open
    static_margin: float = 0.002  # [m] hand boxes grown by this against table, bin and known boxes
    max_approach_up: float = 0.5  # largest world-z component of the approach axis (0.5: 30 deg upwards)
    arm_cloud_margin: float = 0.005  # [m] arm link spheres vs cloud points
    arm_clearance: float = 0.003  # [m] arm at the grasp / pre-grasp / lift IK solutions vs static scene
    max_feasible: int = 0  # stop after this many feasible grasps (0: evaluate all)
    ik_position_tolerance: float = 0.001  # [m] grasp, pre-grasp and lift IK
    ik_orientation_tolerance: float = 0.01  # [rad]
    max_approach_joint_step: float = 0.6  # [rad] largest joint change grasp <-> pre-grasp / lift IK
    # [rad] the grasp IK first looks for a solution this far inside every joint limit (then at the limits):
    # a wrist at its limit needs large joint steps to the pre-grasp and the lift (0.15 chosen on paired
    # replays of the experiment's first attempts: 44 picks against 40 at 0; BENCHMARKS.md).
    ik_joint_margin: float = 0.15
    # A grasp the same target's earlier attempt executed and lost (the experiment's second attempt sees the
    # same scene and would choose it again) is not tried twice: candidates whose pad centre lies within
    # tried_distance [m] of it, turned by less than tried_angle [rad] (up to the hand's symmetry), are
    # `tried_before`. Either at 0: no memory.
    tried_distance: float = 0.03
    tried_angle: float = 0.26


@dataclass
class PlannerConfig:
    """Motion planner settings (pickplace.planner): free-space motions, the Cartesian approach and retreat."""
    RANGES: typing.ClassVar[dict[str, Range]] = {
        "drop_height": Range(0.0, 1.0, "m"),
        **{k: Range(0.0, 0.1, "m") for k in ("min_clearance", "collision_margin", "influence_distance",
                                              "contact_clearance")},
        **{k: Range(0.0, 600.0, "s", open_lo=True) for k in ("time_limit", "kto_attempt_time", "max_duration")},
        "ik_position_tolerance": Range(0.0, 0.1, "m", True), "ik_orientation_tolerance": Range(0.0, 1.0, "rad", True),
        "num_control_points": Range(2, 1000), "spline_order": Range(2, 10), "collision_samples": Range(1, 10000),
        "max_refinements": Range(0, 100), "max_major_iterations": Range(1, 100000),
        "max_minor_iterations": Range(1, 10**7), "optimality_tolerance": Range(0.0, 1.0, open_lo=True),
        "velocity_scale": Range(0.0, 1.0, open_lo=True), "acceleration_scale": Range(0.0, 1.0, open_lo=True),
        "cartesian_step": Range(0.0, 0.5, "m", True), "cartesian_speed": Range(0.0, 10.0, "m/s", True),
        "max_joint_step": Range(0.0, 2 * math.pi, "rad", True), "rrt_step": Range(0.0, 2 * math.pi, "rad", True),
        "rrt_max_iterations": Range(1, 10**7), "shortcut_iterations": Range(0, 10**6),
        "check_joint_step": Range(0.0, 1.0, "rad", True), "check_cartesian_step": Range(0.0, 1.0, "m", True)}
    min_clearance: float = 0.01  # [m] arm and hand vs static scene (and itself) along free-space motions
    time_limit: float = 5.0  # [s] per planning query (one free-space motion or one pick)
    ik_position_tolerance: float = 0.001  # [m] IK of the Cartesian waypoints and the drop pose
    ik_orientation_tolerance: float = 0.01  # [rad]
    # -- Free-space motions: KinematicTrajectoryOptimization (B-spline) with SNOPT.
    num_control_points: int = 10
    spline_order: int = 4
    collision_samples: int = 10  # s values with a distance constraint in the first constrained solve
    collision_margin: float = 0.005  # [m] optimised for min_clearance + this
    influence_distance: float = 0.01  # [m] beyond the bound: pairs farther than this are ignored
    max_refinements: int = 4  # re-solves with constraints added where the dense check failed
    max_major_iterations: int = 200  # SNOPT major iterations per solve
    max_minor_iterations: int = 3000  # SNOPT total minor iterations per solve (bounds infeasible solves)
    optimality_tolerance: float = 1e-2  # SNOPT major optimality tolerance (feasibility: 1e-5)
    kto_attempt_time: float = 1.0  # [s] at most per initial guess, before the next guess / the RRT
    velocity_scale: float = 1.0  # fraction of the URDF velocity limits used
    acceleration_scale: float = 1.0  # fraction of the URDF (drake:acceleration) limits used
    max_duration: float = 10.0  # [s] of one free-space motion
    # -- Straight-line Cartesian approach (pre-grasp -> grasp) and retreat (grasp -> lift).
    cartesian_step: float = 0.01  # [m] between IK waypoints
    cartesian_speed: float = 0.1  # [m/s] peak hand speed
    max_joint_step: float = 0.1  # [rad] largest joint change between waypoints (continuity)
    contact_clearance: float = 0.0  # [m] robot vs static scene near the grasp (approach, lift)
    # -- Fallback: RRT-Connect over the collision checker, with shortcutting.
    rrt_step: float = 0.2  # [rad] extension step (Euclidean in joint space)
    rrt_max_iterations: int = 4000
    shortcut_iterations: int = 60
    # -- Validation of every returned trajectory.
    check_joint_step: float = 0.01  # [rad] largest joint change between checked samples
    check_cartesian_step: float = 0.01  # [m] largest hand travel between checked samples
    # -- Drop pose: gripper pointing down above the bin centre, this high above the rim.
    drop_height: float = 0.20  # [m]


@dataclass
class Scenario:
    """One simulated station and what happens in it."""
    RANGES: typing.ClassVar[dict[str, Range]] = {"simulation_duration": Range(0.0, 3600.0, "s", open_lo=True),
                                                 "random_seed": Range(0, 2**32 - 1)}
    # Simulated time for `pickplace run` [s].
    simulation_duration: float = 2.0
    random_seed: int = 0
    plant_config: MultibodyPlantConfig = field(default_factory=_default_plant_config)
    robot: RobotConfig = field(default_factory=RobotConfig)
    table: TableConfig = field(default_factory=TableConfig)
    bin: BinConfig = field(default_factory=BinConfig)
    objects: list[ObjectConfig] = field(default_factory=list)
    # Names of the objects to pick, in this fixed order (the experiment's protocol).
    targets: list[str] = field(default_factory=list)
    cameras: list[RgbdCameraConfig] = field(default_factory=list)
    # Meshcat's initial viewpoint (live and in recordings).
    viewer: LookAt = field(default_factory=lambda: LookAt(eye=[1.6, 0.9, 0.9], target=[0.4, -0.1, 0.05]))
    visualization: VisualizationConfig = field(
        default_factory=lambda: VisualizationConfig(publish_contacts=False, publish_inertia=False,
                                                    publish_proximity=False))
    # What Meshcat (live or recorded) shows of each attempt's decision: cloud, candidates, chosen grasp, path.
    reasoning: ReasoningConfig = field(default_factory=ReasoningConfig)
    grasp_generator: GraspGeneratorConfig = field(default_factory=GraspGeneratorConfig)
    filter: FilterConfig = field(default_factory=FilterConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    # Folder of the YAML file; relative paths in it are resolved against this. Not a YAML key:
    # load_scenario sets it on the instance.
    base_dir: typing.ClassVar[Path] = Path(".")


# ----------------------------------------------------------------------------------------------
# Loading and validation.


class _TagTolerantLoader(yaml.SafeLoader):
    """Reads Drake's YAML tags (!Rpy, !FovDegrees, ...) as a mapping with a `_tag` entry; reads numbers as
    YAML 1.2 and Drake do (``1e-3`` is a number); refuses a key given twice in one mapping."""

    def construct_mapping(self, node, deep=False):
        seen = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            if isinstance(key, typing.Hashable) and key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"key {key!r} is given twice (lines {seen[key] + 1} and "
                    f"{key_node.start_mark.line + 1}); each key may appear once", key_node.start_mark)
            if isinstance(key, typing.Hashable):
                seen[key] = key_node.start_mark.line
        return super().construct_mapping(node, deep=deep)


# PyYAML follows YAML 1.1, where 1e-3 (no dot) is a string; Drake's parser and YAML 1.2 read it as a number.
_TagTolerantLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"))
MAX_YAML_VALUES = 200_000
"""Values a scenario or experiment file may hold once its aliases are expanded (a guard against alias bombs)."""


def _construct_tagged(loader, tag_suffix, node):
    if isinstance(node, yaml.MappingNode):
        value = loader.construct_mapping(node, deep=True)
    elif isinstance(node, yaml.SequenceNode):
        value = {"_items": loader.construct_sequence(node, deep=True)}
    else:
        value = {"_scalar": loader.construct_scalar(node)}
    value["_tag"] = tag_suffix
    return value


_TagTolerantLoader.add_multi_constructor("!", _construct_tagged)


def _schema_fields(schema) -> dict[str, typing.Any] | None:
    """Field name -> type for a dataclass or a pydrake serializable struct, else None."""
    if dataclasses.is_dataclass(schema):
        hints = typing.get_type_hints(schema)
        return {f.name: hints[f.name] for f in dataclasses.fields(schema)}
    fields = getattr(schema, "__fields__", None)
    if isinstance(fields, tuple) and all(hasattr(f, "name") for f in fields):
        return {f.name: f.type for f in fields}
    return None


def _type_name(tp) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def _check(value, tp, where: str, errors: list[str]) -> None:
    """Appends to `errors` a message per mismatch between raw YAML `value` and type `tp`."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)):
        non_none = [a for a in args if a is not type(None)]
        if value is None and len(non_none) < len(args):
            return
        if len(non_none) == 1:
            _check(value, non_none[0], where, errors)
        elif isinstance(value, list) and np.ndarray in non_none:  # a vector given inline: numbers only
            if any("Vector𝓣3" in getattr(a, "__name__", "") for a in non_none) and len(value) != 3:
                errors.append(f"{where}: expected 3 numbers, got {len(value)}: {value!r}"[:300])
            for i, item in enumerate(value):
                _check(item, float, f"{where}[{i}]", errors)
        elif isinstance(value, dict) and "_tag" in value:  # a tagged variant (!Rpy, !FocalLength, ...)
            named = [a for a in non_none if getattr(a, "__name__", None) == value["_tag"]]
            if named:
                _check(value, named[0], where, errors)
        # Other variants are left to yaml_load_typed.
        return
    if origin is list:
        if not isinstance(value, list):
            errors.append(f"{where}: expected a list of {_type_name(args[0]) if args else 'values'}, "
                          f"got {value!r}")
            return
        for i, item in enumerate(value):
            _check(item, args[0] if args else typing.Any, f"{where}[{i}]", errors)
        return
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            errors.append(f"{where}: expected a number, got {value!r}")
        return
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            errors.append(f"{where}: expected an integer, got {value!r}")
        return
    if tp is bool:
        if not isinstance(value, bool):
            errors.append(f"{where}: expected true or false, got {value!r}")
        return
    if tp is str:
        if not isinstance(value, str):
            errors.append(f"{where}: expected a string, got {value!r}")
        return
    fields = _schema_fields(tp)
    if fields is None:
        return
    if not isinstance(value, dict):
        errors.append(f"{where}: expected a mapping ({_type_name(tp)}), got {value!r}")
        return
    for key, item in value.items():
        if key == "_tag":
            continue
        if key not in fields:
            close = difflib.get_close_matches(str(key), list(fields), n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            errors.append(f"{where + '.' if where else ''}{key}: unknown key{hint}; "
                          f"{_type_name(tp)} has keys {sorted(fields)}")
            continue
        _check(item, fields[key], f"{where + '.' if where else ''}{key}", errors)


def load_typed_yaml(path: str | Path, schema, what: str = "scenario"):
    """Reads YAML file `path` into dataclass `schema` (defaults for missing keys) after checking every
    key and scalar type; raises ScenarioError naming the file, the key path and the expectation."""
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(f"{path}: {what} file not found")
    try:
        raw = yaml.load(path.read_text(), Loader=_TagTolerantLoader)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
        problem = getattr(e, "problem", None) or str(e)
        raise ScenarioError(f"{path}: not valid YAML: {' '.join(str(problem).split())}{where}") from None
    except RecursionError:
        raise ScenarioError(f"{path}: not valid here: nested too deeply (a {what} is a few levels deep)") from None
    if not isinstance(raw, dict):
        raise ScenarioError(f"{path}: expected a mapping of {what} keys at the top level, got {raw!r}"[:300])
    # No field of a scenario takes NaN or inf: `.inf` would never end, `.nan` passes every `x <= 0` check.
    errors: list[str] = non_finite(raw, limit=MAX_YAML_VALUES)
    if errors:
        raise ScenarioError(f"{path}: " + "; ".join(errors[:5]))
    try:
        _check(raw, schema, "", errors)
    except RecursionError:
        errors.append(f"nested too deeply (a {what} is a few levels deep)")
    if errors:
        raise ScenarioError(f"{path}: " + "; ".join(errors))
    try:
        return yaml_load_typed(schema=schema, filename=str(path), defaults=schema())
    except Exception as e:  # Drake raises RuntimeError / ValueError / TypeError with its own wording.
        raise ScenarioError(f"{path}: {e}") from None


def load_scenario(path: str | Path) -> Scenario:
    """Reads and validates a scenario YAML file; raises ScenarioError naming file and key."""
    scenario = load_typed_yaml(path, Scenario)
    scenario.base_dir = Path(path).resolve().parent
    validate_scenario(scenario, source=str(path))
    return scenario


def _fail(source: str, key: str, message: str):
    raise ScenarioError(f"{source}: {key}: {message}")


def check_ranges(config, source: str, where: str = "") -> None:
    """Every number of the dataclass ``config``, and of the dataclasses, lists and transforms inside it,
    against its class's ``RANGES``; raises ScenarioError naming the key, the value and the range."""
    ranges = getattr(type(config), "RANGES", {})
    for f in dataclasses.fields(config):
        value, key = getattr(config, f.name), f"{where}{f.name}"
        rng = ranges.get(f.name)
        if rng is not None and value is not None:
            items = list(value) if isinstance(value, (list, tuple)) else [value]
            for i, item in enumerate(items):
                if not rng.admits(item):
                    at = f"{key}[{i}]" if isinstance(value, (list, tuple)) else key
                    _fail(source, at, f"expected {rng.describe()}, got {item!r}")
        if isinstance(value, Transform):
            check_transform(value, source, key)
        elif isinstance(value, CameraConfig):
            check_camera(value, source, key)
        elif dataclasses.is_dataclass(value):
            check_ranges(value, source, f"{key}.")
        elif isinstance(value, list):
            for i, item in enumerate(value):
                if dataclasses.is_dataclass(item):
                    check_ranges(item, source, f"{key}[{i}].")


def check_transform(X: Transform, source: str, key: str) -> None:
    """A pose's translation within MAX_DISTANCE of the origin and Rpy angles within one turn either way."""
    translation = np.asarray(X.translation, dtype=float) if isinstance(X.translation, np.ndarray) else None
    if translation is not None and np.abs(translation).max(initial=0.0) > MAX_DISTANCE:
        _fail(source, f"{key}.translation", f"expected coordinates within +-{MAX_DISTANCE:g} m, got "
              f"{translation.tolist()}")
    rotation = X.rotation.value if isinstance(X.rotation, Rotation) else X.rotation
    if isinstance(rotation, Rotation.Rpy) and isinstance(rotation.deg, np.ndarray) \
            and np.abs(rotation.deg).max(initial=0.0) > 360:
        _fail(source, f"{key}.rotation", f"expected roll, pitch, yaw within +-360 deg, got {rotation.deg.tolist()}")


MAX_IMAGE_SIZE = 8192
"""[px] Largest camera image side."""


def check_camera(c: CameraConfig, source: str, key: str) -> None:
    """Image size, intrinsics, clipping ranges, rate and poses of a Drake camera config."""
    for side in ("width", "height"):
        if not 1 <= getattr(c, side) <= MAX_IMAGE_SIZE:
            _fail(source, f"{key}.{side}", f"expected 1 .. {MAX_IMAGE_SIZE} px, got {getattr(c, side)}")
    focal = c.focal
    limit, what = (1e5, "px") if isinstance(focal, CameraConfig.FocalLength) else (179.0, "deg")
    for axis in ("x", "y"):
        value = getattr(focal, axis)
        if value is not None and not 0 < value <= limit:
            _fail(source, f"{key}.focal.{axis}", f"expected > 0 and <= {limit:g} {what}, got {value!r}")
    for axis, side in (("center_x", c.width), ("center_y", c.height)):
        value = getattr(c, axis)
        if value is not None and not 0 <= value <= side:
            _fail(source, f"{key}.{axis}", f"expected 0 .. {side} px (inside the image), got {value!r}")
    for near, far in (("clipping_near", "clipping_far"), ("z_near", "z_far")):
        lo, hi = getattr(c, near), getattr(c, far)
        if not 0 < lo < hi <= 1000:
            _fail(source, f"{key}.{near}/{far}", f"expected 0 < {near} < {far} <= 1000 m, got {lo!r}, {hi!r}")
    if not 0 < c.fps <= 1000:
        _fail(source, f"{key}.fps", f"expected > 0 and <= 1000 Hz, got {c.fps!r}")
    for frame in ("X_PB", "X_BC", "X_BD"):
        check_transform(getattr(c, frame), source, f"{key}.{frame}")


def validate_scenario(scenario: Scenario, source: str = "<scenario>") -> None:
    """Semantic checks (sizes, ranges, unique names, files exist); raises ScenarioError."""
    check_ranges(scenario, source)
    if not 0 < scenario.plant_config.time_step <= 0.1:
        _fail(source, "plant_config.time_step",
              f"expected a discrete plant, time_step > 0 and <= 0.1 s, got {scenario.plant_config.time_step}")
    robot = scenario.robot
    if len(robot.initial_positions) != 7:
        _fail(source, "robot.initial_positions",
              f"expected 7 joint positions [rad], got {len(robot.initial_positions)}")
    for key in ("arm_kp", "arm_kd"):
        if len(getattr(robot, key)) != 7:
            _fail(source, f"robot.{key}", f"expected 7 gains, got {len(getattr(robot, key))}")
    if not robot.model.startswith("package://"):
        model = _resolve_path(robot.model, scenario)
        if not model.is_file():
            _fail(source, "robot.model", f"file not found: {model}")
        if model.suffix.lower() not in (".urdf", ".sdf"):
            _fail(source, "robot.model", f"expected a .urdf or .sdf file, got {model.name}")
        try:
            check_model_file(model)
        except ValueError as exc:
            _fail(source, "robot.model", str(exc))
    if len(scenario.table.size) != 3:
        _fail(source, "table.size", f"expected 3 positive lengths [m], got {scenario.table.size}")
    if len(scenario.bin.inner_size) != 3:
        _fail(source, "bin.inner_size", f"expected 3 positive lengths [m], got {scenario.bin.inner_size}")
    names: set[str] = set()
    for i, obj in enumerate(scenario.objects):
        key = f"objects[{i}]"
        if not obj.name:
            _fail(source, f"{key}.name", "expected a non-empty, unique object name")
        if obj.name in names or obj.name in ("panda", "table", "bin"):
            _fail(source, f"{key}.name", f"name '{obj.name}' is already used; names must be unique")
        names.add(obj.name)
        if not obj.model:
            _fail(source, f"{key}.model",
                  "expected a library object name or a path to an .sdf/.urdf/.obj/.stl/.ply file")
        try:
            check_object_model(obj.model, base_dir=scenario.base_dir, mass_kg=obj.mass_kg)
        except (ValueError, FileNotFoundError) as e:
            _fail(source, f"{key}.mass_kg" if "mass_kg" in str(e) else f"{key}.model", str(e))
    for i, target in enumerate(scenario.targets):
        if target not in names:
            _fail(source, f"targets[{i}]", f"'{target}' is not an object of this scenario ({', '.join(sorted(names))})")
    if len(set(scenario.targets)) != len(scenario.targets):
        _fail(source, "targets", "an object is listed twice")
    if scenario.bin.enabled:
        for i, target in enumerate(scenario.targets):
            X_WO = next(o for o in scenario.objects if o.name == target).X_WO
            if isinstance(X_WO.translation, np.ndarray) and in_bin(scenario, X_WO.GetDeterministicValue().translation()):
                _fail(source, f"targets[{i}]", f"'{target}' starts where the bin is; it would count as picked "
                      "without moving (move the bin or the object)")
    camera_names: set[str] = set()
    for i, cam in enumerate(scenario.cameras):
        key = f"cameras[{i}]"
        c = cam.config
        if c.name in camera_names:
            _fail(source, f"{key}.config.name", f"camera name '{c.name}' is used twice")
        camera_names.add(c.name)
        if not c.depth:
            _fail(source, f"{key}.config.depth", "an RGB-D camera needs depth: true")
        if not 0 < c.z_near < c.z_far:
            _fail(source, f"{key}.config.z_near/z_far",
                  f"expected 0 < z_near < z_far [m], got {c.z_near}, {c.z_far}")
        if cam.look_at is not None and np.allclose(cam.look_at.eye, cam.look_at.target):
            _fail(source, f"{key}.look_at", "eye and target coincide")
    try:
        check_generator_name(scenario.grasp_generator.kind)
    except ValueError as exc:
        _fail(source, "grasp_generator.kind", str(exc))
    gen = scenario.grasp_generator
    for key, path, fmt in (("checkpoint", gen.checkpoint, None), ("rescorer", gen.rescorer if gen.rescore else "", "rescorer")):
        if path:
            _check_checkpoint(source, f"grasp_generator.{key}", Path(path).expanduser(), fmt)
    if gen.kind == "contact_graspnet":  # the settings as they will run: the checkpoint's, overridden
        from grasping.contact_graspnet.checkpoint import DEFAULT_CHECKPOINT
        from grasping.contact_graspnet.settings import InferenceConfig, checkpoint_inference

        path = Path(gen.checkpoint).expanduser() if gen.checkpoint else DEFAULT_CHECKPOINT
        try:
            carried = checkpoint_inference(_read_metadata(path), where=f"{path.resolve()}: inference.")
            InferenceConfig.from_dict(gen.inference.given(), base=carried, where="grasp_generator.inference.")
        except ValueError as exc:
            raise ScenarioError(f"{source}: {exc}") from None


def in_bin(scenario: Scenario, p_WO: np.ndarray) -> bool:
    """Whether an object origin lies inside the bin's walls (up to 5 cm above the rim)."""
    b = scenario.bin
    p_B = b.X_WB.GetDeterministicValue().inverse().multiply(p_WO)
    ix, iy, h = b.inner_size
    return abs(p_B[0]) < ix / 2 and abs(p_B[1]) < iy / 2 and -0.01 < p_B[2] < h + b.wall_thickness + 0.05


def on_table(scenario: Scenario, p_WO: np.ndarray) -> bool:
    t = scenario.table
    return (abs(p_WO[0] - t.center_xy[0]) < t.size[0] / 2 and abs(p_WO[1] - t.center_xy[1]) < t.size[1] / 2
            and p_WO[2] > t.top_z - 0.02)


@functools.lru_cache(maxsize=16)
def _checkpoint_metadata(path: str, mtime_ns: int, size: int, fmt: str | None) -> dict:
    """The metadata of the checkpoint file ``path`` (a grasp network's, or with ``fmt`` "rescorer" a
    re-scorer's), read and checked (format, version, weights' digest) once per file version: a run loads many
    scenarios of one checkpoint, and a scenario is checked and then asks for its settings."""
    from grasping.contact_graspnet import checkpoint as ck

    if fmt is None:
        return ck.read_checkpoint(path)["metadata"]
    from grasping.rescore import FORMAT, VERSION

    return ck.read_checkpoint(path, fmt=FORMAT, version=VERSION, kind="grasp re-scorer")["metadata"]


def _read_metadata(path: Path, fmt: str | None = None) -> dict:
    path = path.resolve()
    stat = path.stat()
    return _checkpoint_metadata(str(path), stat.st_mtime_ns, stat.st_size, fmt)


def _check_checkpoint(source: str, key: str, path: Path, fmt: str | None) -> None:
    """A checkpoint file that exists and reads as one (format, version, weights' digest), relative to the
    working directory as the generators open it."""
    if not path.is_file():
        _fail(source, key, f"checkpoint file not found: {path.resolve()}")
    from grasping.contact_graspnet import checkpoint as ck

    try:
        _read_metadata(path, fmt)
    except ck.CheckpointError as exc:
        _fail(source, key, str(exc))


def _resolve_path(path: str, scenario: "Scenario") -> Path:
    p = Path(path).expanduser()
    return p if p.is_absolute() else scenario.base_dir / p


def look_at(eye, target) -> RigidTransform:
    """X_WC of a camera at `eye` looking at `target` (Drake camera: +z forward, +x right, +y down)."""
    eye = np.asarray(eye, float)
    z = np.asarray(target, float) - eye
    z /= np.linalg.norm(z)
    up = np.array([0.0, 0.0, 1.0])
    if abs(z @ up) > 0.999:  # looking straight down or up: pick world +x as the image's "down"
        up = np.array([1.0, 0.0, 0.0])
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return RigidTransform(RotationMatrix(np.column_stack([x, y, z])), eye)
