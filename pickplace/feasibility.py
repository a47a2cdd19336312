"""Grasp feasibility: which candidate grasps can the Panda reach without hitting anything?

For each candidate X_WG (and its twin X_WG Rz(pi): the hand is symmetric about its approach axis),
cheapest checks first:

1. sanity: finite pose, width within the hand, approach not pointing upwards (`approach_from_below`),
   wrist within reach of the shoulder (`out_of_reach`);
2. the open hand (at width + margin) swept from the pre-grasp to the grasp, and lifted, against the
   known static scene as analytic oriented boxes (`hand_collides_with_table` / `_bin` / `_obstacle`);
3. the same swept hand against the observed point cloud with a cKDTree
   (`hand_collides_with_cloud`; with per-point segment labels, that reason means points of other segments,
   and the target's own points get the smaller `target_margin` and their own reason,
   `hand_collides_with_target`: the grasp's width or placement puts the hand inside the object it
   grasps; points of the target segment between the fingers are expected, points of another
   segment there give `other_object_between_fingers`, and the lift is checked against the other
   segments: `lift_collides_with_cloud`); with `open_wide_retry`, a grasp whose hand hits the cloud or
   the target is checked once more with the hand fully open (a predicted width that is too small puts a
   finger inside the object), and keeps that opening (`GraspCandidate.opening`) if it passes
   (before all of these, with `tried`, the grasps earlier attempts on the target executed and lost, a
   candidate within `tried_distance` and `tried_angle` of one of them is `tried_before`);
4. only for survivors, in score order: Drake InverseKinematics to the grasp (seeded from the current
   and the nominal configuration, cost: joint distance from the current one; first `ik_joint_margin`
   inside every joint limit, then at the limits: a wrist at its limit needs large joint steps to the
   pre-grasp and the lift, which `max_approach_joint_step` rejects), then to the pre-grasp
   and lift poses seeded from the grasp solution, joint limits enforced (`ik_failed_grasp`,
   `ik_failed_pregrasp`, `ik_failed_lift`); then the arm at each solution against the static scene and
   itself with the SceneGraphCollisionChecker (`arm_in_collision`) and its link spheres against the
   cloud (`arm_collides_with_cloud`).

`max_feasible` stops after that many feasible grasps; the rest are `not_evaluated`.
Every candidate gets a reason; feasible ones are ranked by score, then joint-space distance.

Inputs are plain: a PlanningScene (pickplace.planning_scene), a GraspSet in W or (N, 4, 4) poses, the
cloud as (3, N) / (N, 3) numpy or a Drake PointCloud, optional per-point segment labels.
"""
from __future__ import annotations

import dataclasses
import time
from collections import Counter
from dataclasses import dataclass, field
from enum import Enum

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.perception import PointCloud
from pydrake.solvers import SnoptSolver, SolverOptions
from pydrake.systems.framework import LeafSystem
from scipy.spatial import cKDTree

from grasping.gripper import BASELINE_DEPTH, MAX_OPENING, hand_boxes
from grasping.types import GraspSet
from pickplace.planning_scene import PlanningScene, StaticBox
from pickplace.scenario import FilterConfig

SHOULDER_B = np.array([0.0, 0.0, 0.333])  # panda_joint2 axis in the base frame [m]
MAX_WRIST_REACH = 0.95  # [m] shoulder to panda_hand origin, a generous bound of the Panda's reach


class Reason(str, Enum):
    """Why a grasp was kept or rejected (the value is the stable string)."""
    FEASIBLE = "feasible"
    INVALID_POSE = "invalid_pose"
    WIDTH_TOO_LARGE = "width_too_large"
    APPROACH_FROM_BELOW = "approach_from_below"
    OUT_OF_REACH = "out_of_reach"
    HAND_COLLIDES_WITH_TABLE = "hand_collides_with_table"
    HAND_COLLIDES_WITH_BIN = "hand_collides_with_bin"
    HAND_COLLIDES_WITH_OBSTACLE = "hand_collides_with_obstacle"
    HAND_COLLIDES_WITH_CLOUD = "hand_collides_with_cloud"
    HAND_COLLIDES_WITH_TARGET = "hand_collides_with_target"
    OTHER_OBJECT_BETWEEN_FINGERS = "other_object_between_fingers"
    LIFT_COLLIDES_WITH_CLOUD = "lift_collides_with_cloud"
    IK_FAILED_GRASP = "ik_failed_grasp"
    IK_FAILED_PREGRASP = "ik_failed_pregrasp"
    IK_FAILED_LIFT = "ik_failed_lift"
    ARM_IN_COLLISION = "arm_in_collision"
    ARM_COLLIDES_WITH_CLOUD = "arm_collides_with_cloud"
    TRIED_BEFORE = "tried_before"
    NOT_EVALUATED = "not_evaluated"

    def __str__(self) -> str:
        return self.value


_HAND_IN_CLOUD = (Reason.HAND_COLLIDES_WITH_CLOUD, Reason.HAND_COLLIDES_WITH_TARGET)
_STATIC_REASON = {"table": Reason.HAND_COLLIDES_WITH_TABLE, "bin": Reason.HAND_COLLIDES_WITH_BIN,
                  "obstacle": Reason.HAND_COLLIDES_WITH_OBSTACLE}


# ------------------------------------------------------------------------------------------------
# Point clouds.


def as_points(cloud) -> np.ndarray:
    """(N, 3) float array from a Drake PointCloud, a (3, N) or an (N, 3) array (3x3 read as (N, 3))."""
    if cloud is None:
        return np.zeros((0, 3))
    if hasattr(cloud, "xyzs"):
        return np.asarray(cloud.xyzs(), dtype=float).T.copy()
    a = np.asarray(cloud, dtype=float)
    if a.ndim != 2 or 3 not in a.shape:
        raise ValueError(f"point cloud: expected shape (3, N) or (N, 3), got {a.shape}")
    return a.T.copy() if a.shape[0] == 3 and a.shape[1] != 3 else a.copy()


@dataclass
class SceneCloud:
    """The observed cloud in W, without the known static geometry and the robot, with a cKDTree."""
    points_W: np.ndarray  # (N, 3)
    segments: np.ndarray | None  # (N,) int labels or None
    tree: cKDTree

    @classmethod
    def make(cls, cloud, scene: PlanningScene | None = None, segments=None, q_robot=None,
             static_tolerance: float = 0.006, robot_margin: float = 0.03) -> SceneCloud:
        """Drops non-finite points, points on or in the known static boxes (within `static_tolerance`)
        and, given the robot's configuration `q_robot`, points on the robot (spheres + `robot_margin`)."""
        points = as_points(cloud)
        seg = None if segments is None else np.asarray(segments).reshape(-1)
        if seg is not None and len(seg) != len(points):
            raise ValueError(f"segments: expected {len(points)} labels, got {len(seg)}")
        keep = np.all(np.isfinite(points), axis=1)
        if scene is not None:
            keep &= points[:, 2] > scene.table_top_z + static_tolerance  # cheap, and most points go here
            idx = np.flatnonzero(keep)
            P = points[idx]
            alive = np.ones(len(P), dtype=bool)
            for box in scene.static_boxes:
                alive &= ~_points_in_box(P, box.X_WO, box.size / 2 + static_tolerance)
            if q_robot is not None and alive.any():
                centers, radii = scene.arm_sphere_centers_W(q_robot)
                tree = cKDTree(P)
                for c, r in zip(centers, radii):
                    alive[tree.query_ball_point(c, r + robot_margin)] = False
                X_WG = scene.X_WG(q_robot).GetAsMatrix4()
                near = np.flatnonzero(alive)[np.linalg.norm(P[alive] - X_WG[:3, 3], axis=1) < 0.3]
                p_G = (P[near] - X_WG[:3, 3]) @ X_WG[:3, :3]
                for box in hand_boxes(scene.opening):
                    alive[near[box.contains(p_G, robot_margin)]] = False
            keep[idx[~alive]] = False
        points = points[keep]
        seg = None if seg is None else seg[keep]
        return cls(points, seg, cKDTree(points if len(points) else np.zeros((0, 3))))

    def __len__(self) -> int:
        return len(self.points_W)


def _points_in_box(points_W: np.ndarray, X_WO: np.ndarray, half: np.ndarray) -> np.ndarray:
    p_O = (points_W - X_WO[:3, 3]) @ X_WO[:3, :3]
    return np.all(np.abs(p_O) <= half, axis=1)


# ------------------------------------------------------------------------------------------------
# Geometry: the open hand as boxes in G, swept back along its approach axis.


@dataclass(frozen=True)
class HandShape:
    """The open hand's boxes in G as (K, 3) centres and (K, 3) half sizes, the finger boxes apart."""
    centers: np.ndarray
    halves: np.ndarray
    names: list[str]

    @classmethod
    def make(cls, opening: float, margin: float = 0.0, sweep_back: float = 0.0) -> HandShape:
        """Boxes at `opening` grown by `margin`, each extended by `sweep_back` along -z (the swept volume of
        a straight approach from the pre-grasp)."""
        centers, halves, names = [], [], []
        for box in hand_boxes(opening):
            half = box.size / 2 + margin
            c = box.center.copy()
            c[2] -= sweep_back / 2
            half = half.copy()
            half[2] += sweep_back / 2
            centers.append(c)
            halves.append(half)
            names.append(box.name)
        return cls(np.array(centers), np.array(halves), names)

    def contains(self, points_G: np.ndarray) -> np.ndarray:
        """(N,) mask of points (N, 3) in G inside any box."""
        inside = np.zeros(len(points_G), dtype=bool)
        for c, h in zip(self.centers, self.halves):
            inside |= np.all(np.abs(points_G - c) <= h, axis=1)
        return inside

    def bounding_sphere(self) -> tuple[np.ndarray, float]:
        lo = (self.centers - self.halves).min(axis=0)
        hi = (self.centers + self.halves).max(axis=0)
        return (lo + hi) / 2, float(np.linalg.norm(hi - lo) / 2)


def _obb_overlap(cA: np.ndarray, hA: np.ndarray, X_WG: np.ndarray, box: StaticBox) -> bool:
    """True if any hand box (centres cA (K, 3) and half sizes hA (K, 3) in G at X_WG) overlaps `box`
    (separating-axis test of oriented boxes, vectorised over the K hand boxes)."""
    R_WG = X_WG[:3, :3]
    R_WB = box.X_WO[:3, :3]
    hB = box.size / 2
    # Hand boxes in the static box's frame B.
    R = R_WB.T @ R_WG  # (3, 3): columns = hand axes in B
    centers_W = cA @ R_WG.T + X_WG[:3, 3]
    t = (centers_W - box.X_WO[:3, 3]) @ R_WB  # (K, 3) in B
    absR = np.abs(R) + 1e-9
    separated = np.zeros(len(cA), dtype=bool)
    # Axes of B.
    rA = hA @ absR.T  # (K, 3): projection radius of each hand box on B's axes
    separated |= np.any(np.abs(t) > rA + hB, axis=1)
    # Axes of A (hand).
    tA = t @ R  # (K, 3): centre offset on the hand axes
    rB = hB @ absR  # (3,)
    separated |= np.any(np.abs(tA) > hA + rB, axis=1)
    # Cross products.
    for i in range(3):
        for j in range(3):
            i1, i2 = (i + 1) % 3, (i + 2) % 3
            j1, j2 = (j + 1) % 3, (j + 2) % 3
            ra = hA[:, j1] * absR[i, j2] + hA[:, j2] * absR[i, j1]
            rb = hB[i1] * absR[i2, j] + hB[i2] * absR[i1, j]
            d = np.abs(t[:, i2] * R[i1, j] - t[:, i1] * R[i2, j])
            separated |= d > ra + rb
    return bool(np.any(~separated))


# ------------------------------------------------------------------------------------------------
# Inverse kinematics.


@dataclass
class IkResult:
    success: bool
    q: np.ndarray | None
    solve_time: float


def solve_ik(scene: PlanningScene, X_WG, seeds, q_reference=None, position_tolerance: float = 1e-3,
             orientation_tolerance: float = 0.01, joint_margin: float = 0.0) -> IkResult:
    """InverseKinematics of the gripper frame G to X_WG within joint limits (shrunk by `joint_margin` [rad]
    on each side); tries each seed in turn.

    The cost is the squared joint distance to `q_reference` (default: the first seed), so the solution
    is the one nearest that configuration among those reachable from the seed."""
    t0 = time.perf_counter()
    X_WG = X_WG if isinstance(X_WG, RigidTransform) else RigidTransform(np.asarray(X_WG, dtype=float))
    plant = scene.plant
    seeds = [np.asarray(s, dtype=float) for s in seeds]
    q_reference = seeds[0] if q_reference is None else np.asarray(q_reference, dtype=float)
    ik = InverseKinematics(plant, plant.CreateDefaultContext(), with_joint_limits=True)
    q = ik.q()
    p = X_WG.translation()
    ik.AddPositionConstraint(scene.gripper_frame, np.zeros(3), plant.world_frame(), p - position_tolerance,
                             p + position_tolerance)
    ik.AddOrientationConstraint(scene.gripper_frame, RotationMatrix(), plant.world_frame(), X_WG.rotation(),
                                orientation_tolerance)
    prog = ik.get_mutable_prog()
    prog.AddQuadraticErrorCost(np.eye(len(q_reference)), q_reference, q)
    if joint_margin > 0:
        prog.AddBoundingBoxConstraint(scene.q_lower + joint_margin, scene.q_upper - joint_margin, q)
    solver = SnoptSolver()
    options = SolverOptions()
    options.SetOption(SnoptSolver.id(), "Major iterations limit", 200)
    lo, hi = scene.q_lower, scene.q_upper
    for seed in seeds:
        result = solver.Solve(prog, np.clip(seed, lo, hi), options)
        if result.is_success():
            return IkResult(True, result.GetSolution(q), time.perf_counter() - t0)
    return IkResult(False, None, time.perf_counter() - t0)


# ------------------------------------------------------------------------------------------------
# The filter.


@dataclass
class GraspCandidate:
    """One input grasp after filtering; for feasible ones the twin actually used and the IK solutions."""
    index: int  # into the input grasps
    X_WG: np.ndarray  # (4, 4) grasp pose (the twin when `twin`)
    score: float
    width: float
    opening: float  # hand opening used for the checks [m]
    segment_id: int
    reason: Reason = Reason.NOT_EVALUATED
    twin: bool = False
    X_WG_pregrasp: np.ndarray | None = None
    X_WG_lift: np.ndarray | None = None
    q_grasp: np.ndarray | None = None
    q_pregrasp: np.ndarray | None = None
    q_lift: np.ndarray | None = None
    joint_distance: float = float("inf")  # |q_pregrasp - q_current| [rad]
    clearance: float = float("nan")  # smallest robot distance to the static scene over the 3 solutions [m]
    detail: str = ""

    @property
    def feasible(self) -> bool:
        return self.reason == Reason.FEASIBLE


@dataclass
class FilterResult:
    feasible: list[GraspCandidate]  # ranked, best first
    candidates: list[GraspCandidate]  # every input grasp, in input order
    timings: dict[str, float] = field(default_factory=dict)  # [s] per stage
    ik_solves: int = 0

    @property
    def reasons(self) -> list[str]:
        return [c.reason.value for c in self.candidates]

    def counts(self) -> dict[str, int]:
        return dict(Counter(self.reasons))

    @property
    def best(self) -> GraspCandidate | None:
        return self.feasible[0] if self.feasible else None


def pregrasp_pose(X_WG: np.ndarray, distance: float) -> np.ndarray:
    """Pose `distance` back along the approach axis (G's z)."""
    X = X_WG.copy()
    X[:3, 3] -= distance * X_WG[:3, 2]
    return X


def lift_pose(X_WG: np.ndarray, height: float) -> np.ndarray:
    X = X_WG.copy()
    X[2, 3] += height
    return X


def repeats_of(X_WG: np.ndarray, tried, distance: float, angle: float) -> np.ndarray:
    """(N,) mask of the grasps X_WG (N, 4, 4) whose pad centre lies within `distance` [m] of that of one of
    the `tried` grasps (K, 4, 4) with a rotation between them of less than `angle` [rad], either twin."""
    X_WG = np.asarray(X_WG, dtype=float).reshape(-1, 4, 4)
    tried = np.zeros((0, 4, 4)) if tried is None else np.asarray(tried, dtype=float).reshape(-1, 4, 4)
    if not len(tried) or not len(X_WG) or distance <= 0 or angle <= 0:
        return np.zeros(len(X_WG), dtype=bool)
    pads = X_WG[:, :3, 3] + BASELINE_DEPTH * X_WG[:, :3, 2]
    tried_pads = tried[:, :3, 3] + BASELINE_DEPTH * tried[:, :3, 2]
    near = np.linalg.norm(pads[:, None] - tried_pads[None], axis=2) < distance          # (N, K)
    R = np.einsum("kji,njl->nkil", tried[:, :3, :3], X_WG[:, :3, :3])                   # R_tried^T R
    trace = np.einsum("nkii->nk", R)
    twin_trace = R[..., 2, 2] - R[..., 0, 0] - R[..., 1, 1]                               # of R Rz(pi)
    cos = (np.maximum(trace, twin_trace) - 1) / 2
    return np.any(near & (cos > np.cos(angle)), axis=1)


def twin_pose(X_WG: np.ndarray) -> np.ndarray:
    """The same grasp with the hand turned by pi about its approach axis."""
    return X_WG @ np.diag([-1.0, -1.0, 1.0, 1.0])


def filter_grasps(scene: PlanningScene, grasps, q_current, cloud=None, *, segments=None,
                  config: FilterConfig | None = None, q_nominal=None, max_feasible: int | None = None,
                  X_WF=None, scene_cloud: SceneCloud | None = None,
                  time_limit: float | None = None, tried=None) -> FilterResult:
    """Ranks the reachable, collision-free grasps of `grasps` (GraspSet, or (N, 4, 4) X_WG).

    `cloud` (with optional per-point `segments`) is the observed scene; it is cleaned with
    SceneCloud.make (static geometry and the robot at `q_current` removed) unless `scene_cloud` is
    given. A GraspSet in another frame F needs X_WF. `max_feasible` (default config.max_feasible,
    0 = all) caps the number of feasible grasps searched for. With `time_limit` [s of this process's CPU
    time, so that machine load does not change the result] the IK stage stops there; the grasps it did
    not reach stay `not_evaluated`. `tried`: (K, 4, 4) X_WG of grasps executed on this target before, without
    success; candidates that repeat one (config.tried_distance, tried_angle) are `tried_before`.
    """
    config = config or FilterConfig()
    timings = {"cloud": 0.0, "cheap_checks": 0.0, "ik": 0.0, "arm_checks": 0.0}
    t_start, cpu_start = time.perf_counter(), time.process_time()
    q_current = np.asarray(q_current, dtype=float)
    q_nominal = scene.q_nominal if q_nominal is None else np.asarray(q_nominal, dtype=float)
    max_feasible = config.max_feasible if max_feasible is None else max_feasible

    if isinstance(grasps, GraspSet):
        gs = grasps
        if X_WF is not None:
            gs = gs.transformed(np.asarray(X_WF, dtype=float), "W")
        elif gs.frame != "W":
            raise ValueError(f"grasps are in frame {gs.frame!r}: pass X_WF to express them in W")
        X_all, widths, scores, seg_ids = gs.X, gs.widths, gs.scores, gs.segment_ids
    else:
        X_all = np.asarray(grasps, dtype=float).reshape(-1, 4, 4)
        n = len(X_all)
        widths, scores, seg_ids = np.full(n, 0.04), np.zeros(n), np.full(n, -1)

    t0 = time.perf_counter()
    if scene_cloud is None:
        scene_cloud = SceneCloud.make(cloud, scene, segments=segments, q_robot=q_current)
    timings["cloud"] = time.perf_counter() - t0

    candidates = [GraspCandidate(index=i, X_WG=X_all[i].copy(), score=float(scores[i]), width=float(widths[i]),
                                 opening=float(min(MAX_OPENING, max(0.0, widths[i]) + config.width_margin)),
                                 segment_id=int(seg_ids[i])) for i in range(len(X_all))]
    order = np.argsort(-np.asarray(scores, dtype=float), kind="stable")

    # Stage 1-3: cheap checks for all grasps.
    t0 = time.perf_counter()
    survivors = []
    shapes: dict[float, tuple[HandShape, HandShape, HandShape]] = {}
    X_WB = scene.plant.GetFrameByName("panda_link0", scene.robot).CalcPoseInWorld(scene.plant_context)
    shoulder_W = X_WB.multiply(SHOULDER_B)
    repeats = repeats_of(X_all, tried, config.tried_distance, config.tried_angle)
    for i in order:
        c = candidates[i]
        if repeats[i]:
            c.reason = Reason.TRIED_BEFORE
            continue
        reason = _cheap_checks(c, scene, scene_cloud, config, shapes, shoulder_W)
        if reason in _HAND_IN_CLOUD and config.open_wide_retry and c.opening < MAX_OPENING:
            narrow, c.opening = c.opening, MAX_OPENING
            retried = _cheap_checks(c, scene, scene_cloud, config, shapes, shoulder_W)
            if retried is not None:
                c.opening = narrow
            else:
                reason = None
        c.reason = reason if reason is not None else Reason.NOT_EVALUATED
        if reason is None:
            survivors.append(c)
    timings["cheap_checks"] = time.perf_counter() - t0

    # Stage 4: IK and arm checks, in score order.
    feasible: list[GraspCandidate] = []
    ik_solves = 0
    t_end = None if time_limit is None else cpu_start + time_limit  # CPU seconds, as the planner's budgets
    for c in survivors:
        if max_feasible and len(feasible) >= max_feasible:
            break
        if t_end is not None and time.process_time() > t_end:
            break
        reason, n_ik = _ik_checks(c, scene, scene_cloud, config, q_current, q_nominal, timings)
        ik_solves += n_ik
        c.reason = reason
        if reason == Reason.FEASIBLE:
            feasible.append(c)
    feasible.sort(key=lambda c: (-c.score, c.joint_distance))
    timings["total"] = time.perf_counter() - t_start
    return FilterResult(feasible=feasible, candidates=candidates, timings=timings, ik_solves=ik_solves)


def _cheap_checks(c: GraspCandidate, scene: PlanningScene, cloud: SceneCloud, config: FilterConfig,
                  shapes: dict, shoulder_W: np.ndarray) -> Reason | None:
    X = c.X_WG
    if not np.all(np.isfinite(X)) or not np.allclose(X[:3, :3].T @ X[:3, :3], np.eye(3), atol=1e-4):
        return Reason.INVALID_POSE
    if c.width > MAX_OPENING + 1e-9:
        return Reason.WIDTH_TOO_LARGE
    if X[2, 2] > config.max_approach_up:
        return Reason.APPROACH_FROM_BELOW
    if np.linalg.norm(X[:3, 3] - shoulder_W) > MAX_WRIST_REACH:
        return Reason.OUT_OF_REACH
    key = round(c.opening, 4)
    if key not in shapes:
        swept_static = HandShape.make(c.opening, config.static_margin, config.pregrasp_distance)
        swept_cloud = HandShape.make(c.opening, config.hand_margin, config.pregrasp_distance)
        # Between the fingers (closing region), swept back with the hand: target points belong here.
        q = c.opening / 2
        between = HandShape(np.array([[0.0, 0.0, BASELINE_DEPTH - config.pregrasp_distance / 2]]),
                            np.array([[0.009, q, 0.009 + config.pregrasp_distance / 2]]), ["between"])
        grasp_shape = HandShape.make(c.opening, config.hand_margin, 0.0)
        between_at_grasp = HandShape(np.array([[0.0, 0.0, BASELINE_DEPTH]]), np.array([[0.009, q, 0.009]]),
                                     ["between"])
        swept_target = HandShape.make(c.opening, config.target_margin, config.pregrasp_distance)
        shapes[key] = (swept_static, swept_cloud, between, grasp_shape, between_at_grasp, swept_target)
    swept_static, swept_cloud, between, grasp_shape, between_at_grasp, swept_target = shapes[key]

    # Known static geometry: the swept hand at the grasp, and the hand lifted.
    X_lift = lift_pose(X, config.lift_height)
    for box in scene.static_boxes:
        if _obb_overlap(swept_static.centers, swept_static.halves, X, box) or \
                _obb_overlap(swept_static.centers, swept_static.halves, X_lift, box):
            return _STATIC_REASON[box.kind]

    if len(cloud):
        center_G, radius = swept_cloud.bounding_sphere()
        center_W = X[:3, :3] @ center_G + X[:3, 3]
        idx = cloud.tree.query_ball_point(center_W, radius)
        if idx:
            idx = np.asarray(idx)
            p_G = (cloud.points_W[idx] - X[:3, 3]) @ X[:3, :3]
            if cloud.segments is not None and c.segment_id >= 0:
                # The target's own surface sits next to the pads by design: it gets target_margin (its
                # noise is already in the width margin); everything else gets hand_margin.
                others = cloud.segments[idx] != c.segment_id
                if np.any(swept_cloud.contains(p_G[others])):
                    return Reason.HAND_COLLIDES_WITH_CLOUD
                if np.any(swept_target.contains(p_G[~others])):
                    return Reason.HAND_COLLIDES_WITH_TARGET
                if np.any(between.contains(p_G[others])):
                    return Reason.OTHER_OBJECT_BETWEEN_FINGERS
            elif np.any(swept_cloud.contains(p_G)):
                return Reason.HAND_COLLIDES_WITH_CLOUD
        # The lift: the hand moved straight up, against points of the other segments (the target is held).
        if cloud.segments is not None and c.segment_id >= 0:
            center_G, radius = grasp_shape.bounding_sphere()
            steps = max(1, int(np.ceil(config.lift_height / 0.02)))
            for k in range(1, steps + 1):
                Xk = lift_pose(X, config.lift_height * k / steps)
                idx = cloud.tree.query_ball_point(Xk[:3, :3] @ center_G + Xk[:3, 3], radius)
                if not idx:
                    continue
                idx = np.asarray(idx)
                idx = idx[cloud.segments[idx] != c.segment_id]
                p_G = (cloud.points_W[idx] - Xk[:3, 3]) @ Xk[:3, :3]
                if np.any(grasp_shape.contains(p_G) | between_at_grasp.contains(p_G)):
                    return Reason.LIFT_COLLIDES_WITH_CLOUD
    return None


def _twin_order(X: np.ndarray, q_current: np.ndarray, scene: PlanningScene) -> list[bool]:
    """Try first the twin whose hand x axis is closer to the current hand's (less wrist rotation)."""
    x_now = scene.X_WG(q_current).rotation().matrix()[:, 0]
    return [False, True] if X[:3, 0] @ x_now >= 0 else [True, False]


def _ik_checks(c: GraspCandidate, scene: PlanningScene, cloud: SceneCloud, config: FilterConfig,
               q_current: np.ndarray, q_nominal: np.ndarray, timings: dict) -> tuple[Reason, int]:
    n_ik = 0
    worst = Reason.IK_FAILED_GRASP
    rank = [Reason.IK_FAILED_GRASP, Reason.IK_FAILED_PREGRASP, Reason.IK_FAILED_LIFT,
            Reason.ARM_IN_COLLISION, Reason.ARM_COLLIDES_WITH_CLOUD]
    detail = ""
    for twin in _twin_order(c.X_WG, q_current, scene):
        X = twin_pose(c.X_WG) if twin else c.X_WG
        X_pre = pregrasp_pose(X, config.pregrasp_distance)
        X_lift = lift_pose(X, config.lift_height)
        t0 = time.perf_counter()
        kw = {"position_tolerance": config.ik_position_tolerance,
              "orientation_tolerance": config.ik_orientation_tolerance}
        r_grasp = solve_ik(scene, X, [q_current, q_nominal], q_reference=q_current,
                           joint_margin=config.ik_joint_margin, **kw)
        n_ik += 1
        if not r_grasp.success and config.ik_joint_margin > 0:  # reachable only near a joint limit
            r_grasp = solve_ik(scene, X, [q_current, q_nominal], q_reference=q_current, **kw)
            n_ik += 1
        reason = None
        if not r_grasp.success:
            reason = Reason.IK_FAILED_GRASP
        else:
            r_pre = solve_ik(scene, X_pre, [r_grasp.q, q_nominal, q_current], **kw)
            n_ik += 1
            if not r_pre.success or np.max(np.abs(r_pre.q - r_grasp.q)) > config.max_approach_joint_step:
                reason = Reason.IK_FAILED_PREGRASP
            else:
                r_lift = solve_ik(scene, X_lift, [r_grasp.q, q_nominal, q_current], **kw)
                n_ik += 1
                if not r_lift.success or np.max(np.abs(r_lift.q - r_grasp.q)) > config.max_approach_joint_step:
                    reason = Reason.IK_FAILED_LIFT
        timings["ik"] += time.perf_counter() - t0
        if reason is None:
            t0 = time.perf_counter()
            qs = [r_grasp.q, r_pre.q, r_lift.q]
            clearances = [scene.clearance(q, influence=0.05) for q in qs]
            if min(clearances) < config.arm_clearance:
                reason = Reason.ARM_IN_COLLISION
                detail = f"clearance {min(clearances):.4f} m"
            elif len(cloud):
                for q in qs:
                    centers, radii = scene.arm_sphere_centers_W(q)
                    hits = cloud.tree.query_ball_point(centers, radii + config.arm_cloud_margin)
                    if any(len(h) for h in hits):
                        reason = Reason.ARM_COLLIDES_WITH_CLOUD
                        break
            timings["arm_checks"] += time.perf_counter() - t0
        if reason is None:
            c.twin = twin
            c.X_WG, c.X_WG_pregrasp, c.X_WG_lift = X, X_pre, X_lift
            c.q_grasp, c.q_pregrasp, c.q_lift = r_grasp.q, r_pre.q, r_lift.q
            c.joint_distance = float(np.linalg.norm(r_pre.q - q_current))
            c.clearance = float(min(clearances))
            c.detail = ""
            return Reason.FEASIBLE, n_ik
        if rank.index(reason) >= rank.index(worst):  # report the furthest stage any twin got to
            worst = reason
            c.detail = detail
    return worst, n_ik


LIFT_CLEARANCE = 0.03  # [m] between the lifted target's bottom and the highest other observed object
MAX_LIFT = 0.35  # [m]


def lift_for_scene(cloud_W: SceneCloud, scene: PlanningScene, config: FilterConfig) -> FilterConfig:
    """``config`` with the lift that carries the target's bottom LIFT_CLEARANCE above the highest observed
    other object (segment != 0), within [config.lift_height, MAX_LIFT], so that the transport starts clear
    of the clutter."""
    others = cloud_W.points_W[cloud_W.segments != 0] if cloud_W.segments is not None else cloud_W.points_W
    top = others[:, 2].max() - scene.table_top_z if len(others) else 0.0
    lift = float(np.clip(top + LIFT_CLEARANCE, config.lift_height, MAX_LIFT))
    return dataclasses.replace(config, lift_height=lift)


@dataclass
class FilterOutput:
    """What GraspFilterSystem decided for one view, in W."""
    grasps_W: GraspSet  # the generator's grasps on the target (segment 0): the filter's input
    cloud_W: SceneCloud  # the observed cloud without the static scene and the robot; segment 0 = target, -1 rest
    config: FilterConfig  # the settings used (the lift height set for this scene)
    result: FilterResult | None  # None when there was no grasp on the target

    @classmethod
    def empty(cls) -> FilterOutput:
        return cls(GraspSet.empty("W"), SceneCloud(np.zeros((0, 3)), None, cKDTree(np.zeros((0, 3)))),
                   FilterConfig(), None)


class GraspFilterSystem(LeafSystem):
    """The feasibility filter as a Drake system, evaluated when read: the target's grasps, the observed
    cloud and the arm's state -> the ranked feasible grasps (filter_grasps).

    Ports: inputs ``grasps_W`` (GraspSet in W, e.g. grasping.system.GraspGeneratorSystem's), ``point_cloud``
    (PointCloud in the camera frame C), ``segments`` (np.ndarray (N,) per point: 0 the target, anything else
    not; pickplace.perception.target_segments), ``X_WC`` (RigidTransform), ``arm.state`` (14: q [rad], v);
    output ``feasible`` (FilterOutput). Only grasps on segment 0 are filtered; the lift height is set per
    view (lift_for_scene); at most ``max_feasible`` feasible grasps are searched for."""

    def __init__(self, scene: PlanningScene, config: FilterConfig | None = None, max_feasible: int = 5,
                 tried_X_WG=None):
        """`tried_X_WG`: (K, 4, 4) grasps that earlier attempts on this target executed and lost (see
        filter_grasps' `tried`)."""
        super().__init__()
        self._scene, self._config, self._max_feasible = scene, config or FilterConfig(), max_feasible
        self._tried = tried_X_WG
        self.DeclareAbstractInputPort("grasps_W", AbstractValue.Make(GraspSet.empty("W")))
        self.DeclareAbstractInputPort("point_cloud", AbstractValue.Make(PointCloud()))
        self.DeclareAbstractInputPort("segments", AbstractValue.Make(np.zeros(0, np.int64)))
        self.DeclareAbstractInputPort("X_WC", AbstractValue.Make(RigidTransform()))
        self.DeclareVectorInputPort("arm.state", 14)
        self.DeclareAbstractOutputPort("feasible", lambda: AbstractValue.Make(FilterOutput.empty()), self._calc)

    def _calc(self, context, output) -> None:
        grasps: GraspSet = self.GetInputPort("grasps_W").Eval(context)
        if grasps.frame != "W":
            raise ValueError(f"GraspFilterSystem: 'grasps_W' must be in frame 'W', got {grasps.frame!r}")
        grasps = grasps.select(grasps.segment_ids == 0)
        points_C = np.asarray(self.GetInputPort("point_cloud").Eval(context).xyzs(), dtype=np.float64)
        segments = np.asarray(self.GetInputPort("segments").Eval(context))
        if segments.shape != (points_C.shape[1],):
            raise ValueError(f"GraspFilterSystem: 'segments' has shape {segments.shape}, the point cloud has "
                             f"{points_C.shape[1]} points")
        X_WC: RigidTransform = self.GetInputPort("X_WC").Eval(context)
        q = self.GetInputPort("arm.state").Eval(context)[:7]
        cloud_W = SceneCloud.make(X_WC.multiply(points_C).T, self._scene, segments=np.where(segments == 0, 0, -1),
                                  q_robot=q)
        config = lift_for_scene(cloud_W, self._scene, self._config)
        result = None
        if len(grasps):
            result = filter_grasps(self._scene, grasps, q, scene_cloud=cloud_W, config=config,
                                   max_feasible=self._max_feasible, tried=self._tried)
        output.set_value(FilterOutput(grasps, cloud_W, config, result))
