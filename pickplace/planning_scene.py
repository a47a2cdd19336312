"""The planning plant: Panda arm (7 DOFs, fingers welded at a fixed opening), table, bin, known boxes.

Built with `pydrake.planning.RobotDiagramBuilder` from a Scenario (or its parts) so that the feasibility
filter and the motion planner work on plain Drake objects, independent of the simulated station:

    scene = make_planning_scene(scenario, obstacles=[BoxObstacle("wall", pose, [0.3, 0.02, 0.4])])
    scene.checker            # SceneGraphCollisionChecker over the 7 arm joints
    scene.X_WG(q)            # pose of the gripper frame G (Drake body `panda_hand`) at q

Besides the Drake geometry, every static box (table top, bin floor and walls, obstacles) is kept as an
analytic oriented box in `scene.static_boxes`, so that a floating hand can be checked against it
without any inverse kinematics (see `pickplace.feasibility`).

Frames: W world, B Panda base (panda_link0), G gripper base frame (panda_hand: z approach, y closing).
Units: metres, radians.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pydrake.geometry import Box as DrakeBox
from pydrake.geometry import Sphere
from pydrake.math import RigidTransform
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.planning import RobotDiagramBuilder, SceneGraphCollisionChecker

from pickplace.scenario import BinConfig, Scenario, TableConfig
from pickplace.station import (
    ARM_JOINTS,
    FINGER_JOINTS,
    MAX_HAND_WIDTH,
    add_model_packages,
    bin_parts,
    bin_sdf,
    load_robot,
    table_box,
    table_sdf,
)

HAND_BODIES = ("panda_hand", "panda_leftfinger", "panda_rightfinger")


def as_transform(X) -> RigidTransform:
    """A RigidTransform from a RigidTransform or a 4x4 homogeneous matrix."""
    return X if isinstance(X, RigidTransform) else RigidTransform(np.asarray(X, dtype=float))


@dataclass(frozen=True)
class BoxObstacle:
    """A known box in world: pose X_WO of its centre (RigidTransform or 4x4) and full edge lengths [m]."""
    name: str
    X_WO: object
    size: tuple[float, float, float]


@dataclass(frozen=True)
class StaticBox:
    """An oriented box of the static scene for analytic checks; `kind` is table | bin | obstacle."""
    name: str
    kind: str
    X_WO: np.ndarray  # (4, 4) pose of the box centre
    size: np.ndarray  # (3,) full edge lengths


@dataclass
class ArmSpheres:
    """The arm's collision spheres (the Panda model's links are sets of spheres), hand excluded."""
    body_names: list[str]
    centers_B: list[np.ndarray]  # per body: (k, 3) sphere centres in the body frame
    radii: list[np.ndarray]  # per body: (k,)


@dataclass
class PlanningScene:
    """Planning plant + collision checker + the analytic copy of the static scene."""
    diagram: object  # pydrake.planning.RobotDiagram
    robot: ModelInstanceIndex
    checker: SceneGraphCollisionChecker
    opening: float  # finger opening the fingers are welded at [m]
    static_boxes: list[StaticBox]
    q_nominal: np.ndarray  # (7,)
    arm_spheres: ArmSpheres
    table_top_z: float
    bin_config: BinConfig | None
    context: object = None  # a diagram context for IK / kinematics, separate from the checker's
    added_shape_names: list[str] = field(default_factory=list)

    @property
    def plant(self):
        return self.diagram.plant()

    @property
    def plant_context(self):
        return self.diagram.plant().GetMyContextFromRoot(self.context)

    @property
    def gripper_frame(self):
        return self.plant.GetFrameByName("panda_hand", self.robot)

    @property
    def q_lower(self) -> np.ndarray:
        return self.plant.GetPositionLowerLimits()

    @property
    def q_upper(self) -> np.ndarray:
        return self.plant.GetPositionUpperLimits()

    @property
    def v_limit(self) -> np.ndarray:
        return self.plant.GetVelocityUpperLimits()

    @property
    def a_limit(self) -> np.ndarray:
        return self.plant.GetAccelerationUpperLimits()

    def X_WG(self, q) -> RigidTransform:
        """Pose of the gripper frame G in world at arm configuration q (7,)."""
        plant, ctx = self.plant, self.plant_context
        plant.SetPositions(ctx, np.asarray(q, dtype=float))
        return self.gripper_frame.CalcPoseInWorld(ctx)

    def within_limits(self, q, tol: float = 1e-6) -> bool:
        q = np.asarray(q, dtype=float)
        return bool(np.all(q >= self.q_lower - tol) and np.all(q <= self.q_upper + tol))

    def clearance(self, q, influence: float = 0.1) -> float:
        """Smallest signed distance between the robot and anything (itself included) at q, capped at
        `influence` [m]; negative means penetration."""
        c = self.checker.CalcRobotClearance(np.asarray(q, dtype=float), influence)
        d = c.distances()
        return float(d.min()) if len(d) else influence

    def arm_sphere_centers_W(self, q) -> tuple[np.ndarray, np.ndarray]:
        """(M, 3) world centres and (M,) radii of the arm's collision spheres at q."""
        plant, ctx = self.plant, self.plant_context
        plant.SetPositions(ctx, np.asarray(q, dtype=float))
        centers, radii = [], []
        for name, c_B, r in zip(self.arm_spheres.body_names, self.arm_spheres.centers_B, self.arm_spheres.radii):
            X = plant.EvalBodyPoseInWorld(ctx, plant.GetBodyByName(name, self.robot))
            centers.append(c_B @ X.rotation().matrix().T + X.translation())
            radii.append(r)
        return np.concatenate(centers), np.concatenate(radii)

    # --------------------------------------------------------------------------------------------
    # Extra collision shapes for the checker only (no plant rebuild): obstacles seen in the cloud,
    # an object held in the hand.

    def set_extra_obstacles(self, boxes: list[BoxObstacle], group: str = "extra") -> None:
        """Replaces the checker-only obstacle boxes of `group` (e.g. boxes made from the point cloud)."""
        self.checker.RemoveAllAddedCollisionShapes(group)
        for box in boxes:
            self.checker.AddCollisionShapeToFrame(group, self.plant.world_frame(), DrakeBox(*box.size),
                                                  as_transform(box.X_WO))

    def clear_extra_obstacles(self, group: str = "extra") -> None:
        self.checker.RemoveAllAddedCollisionShapes(group)

    def attach_box_to_hand(self, size, X_GO, group: str = "held") -> None:
        """Adds a box (size, pose X_GO in G) to the hand in the checker, e.g. a grasped object."""
        self.checker.RemoveAllAddedCollisionShapes(group)
        self.checker.AddCollisionShapeToFrame(group, self.gripper_frame, DrakeBox(*size), as_transform(X_GO))


def _box_poses_of_sdf_parts(table: TableConfig, bin_config: BinConfig | None, X_WBin) -> list[StaticBox]:
    """The station's table and bin boxes (station.table_box, station.bin_parts) as StaticBoxes in W."""
    center, size = table_box(table)
    X = np.eye(4)
    X[:3, 3] = center
    boxes = [StaticBox("table", "table", X, np.array(size, float))]
    if bin_config is not None and bin_config.enabled:
        X_WB = X_WBin.GetAsMatrix4()
        for name, c, s in bin_parts(bin_config):
            X_BP = np.eye(4)
            X_BP[:3, 3] = c
            boxes.append(StaticBox(f"bin_{name}", "bin", X_WB @ X_BP, np.array(s, float)))
    return boxes


def _weld_fingers(plant, robot, opening: float) -> None:
    """Replaces the two finger prismatic joints by welds at opening/2 each."""
    for name in FINGER_JOINTS:
        joint = plant.GetJointByName(name, robot)
        parent, child = joint.frame_on_parent(), joint.frame_on_child()
        X_PF = parent.GetFixedPoseInBodyFrame()
        X_CM = child.GetFixedPoseInBodyFrame()
        axis = joint.translation_axis()
        for index in plant.GetJointActuatorIndices():
            actuator = plant.get_joint_actuator(index)
            if actuator.joint().index() == joint.index():
                plant.RemoveJointActuator(actuator)
        plant.RemoveJoint(joint)
        X_FM = RigidTransform(axis * opening / 2)
        plant.WeldFrames(parent.body().body_frame(), child.body().body_frame(), X_PF @ X_FM @ X_CM.inverse())


def make_planning_scene(scenario: Scenario | None = None, *, obstacles: list[BoxObstacle] = (),
                        opening: float = MAX_HAND_WIDTH, edge_step_size: float = 0.01,
                        table: TableConfig | None = None, bin_config: BinConfig | None = None,
                        X_WB=None, q_nominal=None, with_bin: bool = True) -> PlanningScene:
    """Panda (arm joints free, fingers welded at `opening` [m]) + table + bin + `obstacles`.

    Table, bin, robot base pose and nominal configuration come from `scenario` (defaults of the schema
    when None); `table`, `bin_config`, `X_WB`, `q_nominal` override them. `with_bin=False` leaves the
    bin out. `edge_step_size` [rad] is the checker's resolution for edge checks.
    """
    scenario = scenario if scenario is not None else Scenario()
    table = table if table is not None else scenario.table
    bin_config = bin_config if bin_config is not None else scenario.bin
    if not with_bin or not bin_config.enabled:
        bin_config = None
    X_WB = as_transform(X_WB) if X_WB is not None else scenario.robot.X_WB.GetDeterministicValue()
    q_nominal = np.asarray(q_nominal if q_nominal is not None else scenario.robot.initial_positions, float)
    if not 0.0 <= opening <= MAX_HAND_WIDTH + 1e-9:
        raise ValueError(f"opening: expected 0 .. {MAX_HAND_WIDTH} m, got {opening}")

    builder = RobotDiagramBuilder(time_step=0.0)
    plant = builder.plant()
    parser = builder.parser()
    add_model_packages(parser)
    parser.SetAutoRenaming(True)
    robot = load_robot(plant, parser, scenario, X_WB)
    _weld_fingers(plant, robot, opening)

    parser.AddModelsFromString(table_sdf(table), "sdf")
    X_WBin = None
    if bin_config is not None:
        (bin_instance,) = parser.AddModelsFromString(bin_sdf(bin_config), "sdf")
        X_WBin = bin_config.X_WB.GetDeterministicValue()
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("bin", bin_instance), X_WBin)
    static_boxes = _box_poses_of_sdf_parts(table, bin_config, X_WBin)
    world = plant.world_body()
    for box in obstacles:
        X = as_transform(box.X_WO)
        plant.RegisterCollisionGeometry(world, X, DrakeBox(*box.size), f"obstacle_{box.name}",
                                        _proximity_properties())
        plant.RegisterVisualGeometry(world, X, DrakeBox(*box.size), f"obstacle_{box.name}_visual",
                                     np.array([0.8, 0.3, 0.3, 0.6]))
        static_boxes.append(StaticBox(box.name, "obstacle", X.GetAsMatrix4(), np.asarray(box.size, float)))
    plant.Finalize()
    for name, q0 in zip(ARM_JOINTS, q_nominal):
        plant.GetJointByName(name, robot).set_default_angle(q0)
    diagram = builder.Build()

    checker = SceneGraphCollisionChecker(model=diagram, robot_model_instances=[robot],
                                         edge_step_size=edge_step_size, env_collision_padding=0.0,
                                         self_collision_padding=0.0)
    scene = PlanningScene(diagram=diagram, robot=robot, checker=checker, opening=opening,
                          static_boxes=static_boxes, q_nominal=q_nominal,
                          arm_spheres=_arm_spheres(diagram, robot), table_top_z=table.top_z,
                          bin_config=bin_config)
    scene.context = diagram.CreateDefaultContext()
    return scene


def _proximity_properties():
    from pydrake.geometry import ProximityProperties
    return ProximityProperties()


def _arm_spheres(diagram, robot) -> ArmSpheres:
    plant = diagram.plant()
    inspector = diagram.scene_graph().model_inspector()
    names, centers, radii = [], [], []
    for index in plant.GetBodyIndices(robot):
        body = plant.get_body(index)
        if body.name() in HAND_BODIES:
            continue
        c, r = [], []
        for gid in plant.GetCollisionGeometriesForBody(body):
            shape = inspector.GetShape(gid)
            if isinstance(shape, Sphere):
                c.append(inspector.GetPoseInFrame(gid).translation())
                r.append(shape.radius())
        if c:
            names.append(body.name())
            centers.append(np.array(c))
            radii.append(np.array(r))
    return ArmSpheres(names, centers, radii)


def cloud_columns(points_W: np.ndarray, cell: float = 0.03, floor_z: float = 0.0, min_points: int = 3,
                  margin: float = 0.0, name: str = "cloud") -> list[BoxObstacle]:
    """Obstacle boxes from an observed cloud (N, 3) in W: a height map on a `cell` [m] grid, each occupied
    cell a column from `floor_z` up to its highest point (+ margin). The space under a seen surface is
    taken as occupied, which is what a single camera can tell. Cells with fewer than `min_points` points
    are ignored (noise). Neighbouring cells with similar heights (2 cm) are merged into rectangles (runs
    along y, stacked along x), each as tall as its highest cell."""
    points_W = np.asarray(points_W, dtype=float).reshape(-1, 3)
    points_W = points_W[points_W[:, 2] > floor_z]
    if len(points_W) == 0:
        return []
    ij = np.floor(points_W[:, :2] / cell).astype(np.int64)
    keys, inverse, counts = np.unique(ij, axis=0, return_inverse=True, return_counts=True)
    top = np.full(len(keys), -np.inf)
    np.maximum.at(top, inverse.reshape(-1), points_W[:, 2])
    keep = counts >= min_points
    keys, top = keys[keep], top[keep] + margin
    # Runs of cells along j (same i, heights within 2 cm), then runs stacked along i with the same j span.
    runs: list[list] = []  # [i0, i1, j0, j1, z]
    order = np.lexsort((keys[:, 1], keys[:, 0]))
    row_runs: list[list] = []
    for k in order:
        i, j, z = int(keys[k, 0]), int(keys[k, 1]), float(top[k])
        last = row_runs[-1] if row_runs else None
        if last is not None and last[0] == i and last[3] == j - 1 and abs(z - last[4]) <= 0.02:
            last[3], last[4] = j, max(last[4], z)
        else:
            row_runs.append([i, i, j, j, z])
    open_runs: dict[tuple[int, int], list] = {}
    for r in row_runs:
        prev = open_runs.get((r[2], r[3]))
        if prev is not None and prev[1] == r[0] - 1 and abs(prev[4] - r[4]) <= 0.02:
            prev[1], prev[4] = r[0], max(prev[4], r[4])
        else:
            runs.append(r)
            open_runs[(r[2], r[3])] = r
    boxes: list[BoxObstacle] = []
    for i0, i1, j0, j1, z in runs:
        center = [(i0 + i1 + 1) * 0.5 * cell, (j0 + j1 + 1) * 0.5 * cell, (floor_z + z) / 2]
        boxes.append(BoxObstacle(f"{name}_{len(boxes)}", RigidTransform(center),
                                 ((i1 - i0 + 1) * cell, (j1 - j0 + 1) * cell, max(z - floor_z, 1e-3))))
    return boxes


def voxel_downsample(points: np.ndarray, voxel: float, labels: np.ndarray | None = None):
    """One point (the first) per `voxel` [m] cube; returns (points, labels)."""
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(points) == 0:
        return points, labels
    keys = np.floor(points / voxel).astype(np.int64)
    _, index = np.unique(keys, axis=0, return_index=True)
    index = np.sort(index)
    return points[index], (None if labels is None else np.asarray(labels)[index])


def segment_columns(points_W: np.ndarray, segments: np.ndarray | None, cell: float = 0.03,
                    floor_z: float = 0.0, min_points: int = 3) -> dict[int, list[BoxObstacle]]:
    """`cloud_columns` per segment label ({label: boxes}; one group, label -1, without labels), so that a
    planner can drop the grasped object's columns once it is in the hand."""
    points_W = np.asarray(points_W, dtype=float).reshape(-1, 3)
    if segments is None:
        return {-1: cloud_columns(points_W, cell, floor_z, min_points, name="cloud")}
    segments = np.asarray(segments).reshape(-1)
    return {int(s): cloud_columns(points_W[segments == s], cell, floor_z, min_points, name=f"cloud{int(s)}")
            for s in np.unique(segments)}
