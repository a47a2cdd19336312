"""The grasp feasibility filter alone, on a constructed scene: two boxes on the table as a point cloud."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydrake.math import RigidTransform, RollPitchYaw

from grasping.gripper import BASELINE_DEPTH, MAX_OPENING
from grasping.types import GraspSet
from pickplace.feasibility import (
    HandShape,
    Reason,
    SceneCloud,
    _obb_overlap,
    as_points,
    filter_grasps,
    lift_pose,
    pregrasp_pose,
    repeats_of,
    solve_ik,
    twin_pose,
)
from pickplace.planning_scene import BoxObstacle, StaticBox, make_planning_scene
from pickplace.scenario import FilterConfig

A_CENTER, A_SIZE = np.array([0.55, 0.0, 0.05]), np.array([0.05, 0.05, 0.10])  # target, segment 1
B_CENTER, B_SIZE = np.array([0.55, 0.09, 0.05]), np.array([0.05, 0.05, 0.10])  # neighbour, segment 2
SHELF = BoxObstacle("shelf", RigidTransform([0.30, -0.45, 0.30]), (0.2, 0.2, 0.02))


def box_surface(center, size, n, rng):
    """Points on the top and the four sides of a box standing on the table."""
    half = np.asarray(size) / 2
    faces = rng.integers(0, 5, n)
    u = rng.uniform(-1, 1, (n, 3)) * half
    u[faces == 0, 2] = half[2]
    for f, (axis, sign) in enumerate([(0, 1), (0, -1), (1, 1), (1, -1)], start=1):
        u[faces == f, axis] = sign * half[axis]
    return np.asarray(center) + u


@pytest.fixture(scope="module")
def scene():
    return make_planning_scene(obstacles=[SHELF])


@pytest.fixture(scope="module")
def cloud():
    rng = np.random.default_rng(3)
    a = box_surface(A_CENTER, A_SIZE, 4000, rng)
    b = box_surface(B_CENTER, B_SIZE, 4000, rng)
    table = np.column_stack([rng.uniform(0.3, 0.8, 3000), rng.uniform(-0.3, 0.3, 3000),
                             rng.normal(0.0, 5e-4, 3000)])
    points = np.vstack([a, b, table])
    segments = np.concatenate([np.full(len(a), 1), np.full(len(b), 2), np.zeros(len(table), int)])
    return points.T, segments  # (3, N) as Drake's PointCloud.xyzs()


def top_down(p, yaw=0.0):
    """X_WG of a top-down grasp whose finger-pad centre is at p; closing axis at yaw from world +y."""
    c, s = np.cos(yaw), np.sin(yaw)
    X = np.eye(4)
    X[:3, :3] = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ np.diag([1.0, -1.0, -1.0])
    X[:3, 3] = np.asarray(p, float) + [0, 0, BASELINE_DEPTH]
    return X


def side(p, yaw):
    """Horizontal approach along (cos yaw, sin yaw, 0), closing horizontally; pad centre at p."""
    a = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    y = np.array([-np.sin(yaw), np.cos(yaw), 0.0])
    X = np.eye(4)
    X[:3, :3] = np.column_stack([np.cross(y, a), y, a])
    X[:3, 3] = np.asarray(p, float) - BASELINE_DEPTH * a
    return X


CASES = [  # name, X_WG, width, expected reason
    ("top_down_on_A", top_down(A_CENTER + [0, 0, 0.03], np.pi / 2), 0.05, Reason.FEASIBLE),
    ("through_table", top_down([0.40, -0.15, -0.02]), 0.04, Reason.HAND_COLLIDES_WITH_TABLE),
    ("finger_through_B", top_down([0.55, 0.06, 0.08]), 0.05, Reason.HAND_COLLIDES_WITH_CLOUD),
    ("B_between_fingers", top_down(B_CENTER + [0, 0, 0.03], np.pi / 2), 0.05, Reason.OTHER_OBJECT_BETWEEN_FINGERS),
    ("too_narrow_for_A", top_down(A_CENTER + [0, 0, 0.03], np.pi / 2), 0.03, Reason.FEASIBLE),  # fully open
    ("under_shelf", top_down([0.30, -0.45, 0.25]), 0.04, Reason.HAND_COLLIDES_WITH_OBSTACLE),
    ("upward_approach", np.array([[1, 0, 0, 0.4], [0, 1, 0, 0.2], [0, 0, 1, 0.3], [0, 0, 0, 1.0]]), 0.04,
     Reason.APPROACH_FROM_BELOW),
    ("far_away", top_down([1.4, 0.0, 0.05]), 0.04, Reason.OUT_OF_REACH),
    ("next_to_base", top_down([0.1, 0.0, 0.05]), 0.04, Reason.IK_FAILED_GRASP),
    ("edge_of_reach", top_down([0.85, 0.0, 0.05]), 0.04, Reason.IK_FAILED_GRASP),
    ("side_on_A", side(A_CENTER + [0, 0, 0.0], np.pi / 2 + 0.0) @ np.diag([1, 1, 1, 1.0]), 0.05, None),
    ("top_down_free", top_down([0.45, -0.15, 0.06]), 0.04, Reason.FEASIBLE),
]


@pytest.fixture(scope="module")
def filtered(scene, cloud):
    points, segments = cloud
    X = np.array([c[1] for c in CASES])
    n = len(CASES)
    grasps = GraspSet(X, np.array([c[2] for c in CASES]), np.linspace(1.0, 0.5, n), X[:, :3, 3],
                      np.array([1, 0, 1, 1, 1, 0, 0, 0, 0, 0, 1, 0]), "W")
    return filter_grasps(scene, grasps, scene.q_nominal, points, segments=segments)


@pytest.mark.parametrize("i", [i for i, c in enumerate(CASES) if c[3] is not None],
                         ids=[c[0] for c in CASES if c[3] is not None])
def test_reason_of_each_grasp(filtered, i):
    candidate = filtered.candidates[i]
    assert candidate.reason == CASES[i][3], (CASES[i][0], candidate.reason, candidate.detail)


def test_feasible_grasps_have_ik_solutions_that_reach_the_poses(scene, filtered):
    assert len(filtered.feasible) >= 2
    config = FilterConfig()
    for c in filtered.feasible:
        for q, X in ((c.q_grasp, c.X_WG), (c.q_pregrasp, c.X_WG_pregrasp), (c.q_lift, c.X_WG_lift)):
            assert scene.within_limits(q)
            X_got = scene.X_WG(q)
            assert np.max(np.abs(X_got.translation() - X[:3, 3])) <= 1e-3 + 1e-6
            R_err = X_got.rotation().inverse() @ RigidTransform(X).rotation()
            assert R_err.ToAngleAxis().angle() < 0.011
            assert scene.clearance(q) >= config.arm_clearance
        np.testing.assert_allclose(c.X_WG_pregrasp[:3, 3], c.X_WG[:3, 3] - 0.10 * c.X_WG[:3, 2], atol=1e-9)
        np.testing.assert_allclose(c.X_WG_lift[:3, 3], c.X_WG[:3, 3] + [0, 0, 0.15], atol=1e-9)
        assert c.joint_distance == pytest.approx(np.linalg.norm(c.q_pregrasp - scene.q_nominal))


def test_feasible_grasps_are_ranked_by_score(filtered):
    scores = [c.score for c in filtered.feasible]
    assert scores == sorted(scores, reverse=True)
    assert all(c.reason == Reason.FEASIBLE for c in filtered.feasible)
    assert set(filtered.counts()) >= {"feasible", "hand_collides_with_table", "hand_collides_with_cloud",
                                      "ik_failed_grasp"}
    assert sum(filtered.counts().values()) == len(CASES)


def test_ik_runs_only_for_survivors_of_the_cheap_checks(filtered):
    cheap = {Reason.HAND_COLLIDES_WITH_TABLE, Reason.HAND_COLLIDES_WITH_CLOUD, Reason.HAND_COLLIDES_WITH_TARGET,
             Reason.HAND_COLLIDES_WITH_OBSTACLE,
             Reason.OTHER_OBJECT_BETWEEN_FINGERS, Reason.APPROACH_FROM_BELOW, Reason.OUT_OF_REACH}
    n_survivors = sum(c.reason not in cheap for c in filtered.candidates)
    # At most 3 solves (grasp, pre-grasp, lift) per twin per survivor.
    assert 0 < filtered.ik_solves <= 6 * n_survivors
    for stage in ("cloud", "cheap_checks", "ik", "arm_checks", "total"):
        assert filtered.timings[stage] >= 0.0


def test_max_feasible_stops_early(scene, cloud):
    points, segments = cloud
    X = np.array([top_down([0.45, -0.15, 0.06], yaw) for yaw in np.linspace(0, np.pi / 2, 5)])
    grasps = GraspSet(X, np.full(5, 0.04), np.linspace(0.9, 0.5, 5), X[:, :3, 3], np.zeros(5, int), "W")
    result = filter_grasps(scene, grasps, scene.q_nominal, points, segments=segments, max_feasible=2)
    assert [c.reason for c in result.candidates] == [Reason.FEASIBLE] * 2 + [Reason.NOT_EVALUATED] * 3
    assert [c.index for c in result.feasible] == [0, 1]


def test_twin_keeps_the_wrist_turn_small(scene):
    # The hand is symmetric: of X and X Rz(pi) the filter takes the one nearer the current hand yaw, so
    # joint 7 never turns by much more than pi/2 from where it is.
    yaws = np.linspace(-np.pi, np.pi, 9)[:-1]
    X = np.array([top_down([0.5, 0.1, 0.05], yaw) for yaw in yaws])
    result = filter_grasps(scene, X, scene.q_nominal, None)
    x_now = scene.X_WG(scene.q_nominal).rotation().matrix()[:, 0]
    for c, X_in in zip(result.candidates, X):
        assert c.reason == Reason.FEASIBLE
        assert c.twin == (X_in[:3, 0] @ x_now < 0)
        np.testing.assert_allclose(c.X_WG, twin_pose(X_in) if c.twin else X_in)
        assert abs(c.q_grasp[6] - scene.q_nominal[6]) < np.pi / 2 + 0.3
    # yaw -pi, -3pi/4, 3pi/4 turn to the twin; +-pi/2 sit on the fence.
    assert 3 <= sum(c.twin for c in result.candidates) <= 5


def test_ik_joint_margin_keeps_the_solution_off_the_limits(scene):
    # A hand pose reached with joints 5 and 7 5 cm (rad) short of their upper limits: the IK nearest that
    # configuration sits there; with a 0.2 rad margin it finds another arm configuration for the same pose.
    q = scene.q_nominal.copy()
    q[4], q[6] = scene.q_upper[4] - 0.05, scene.q_upper[6] - 0.05
    X = scene.X_WG(q).GetAsMatrix4()
    at = solve_ik(scene, X, [q], q_reference=q)
    assert at.success and np.max(at.q - scene.q_upper) > -0.1
    inside = solve_ik(scene, X, [q, scene.q_nominal], q_reference=q, joint_margin=0.2)
    assert inside.success
    assert np.all(inside.q >= scene.q_lower + 0.2 - 1e-6) and np.all(inside.q <= scene.q_upper - 0.2 + 1e-6)
    assert np.max(np.abs(scene.X_WG(inside.q).translation() - X[:3, 3])) <= 1e-3 + 1e-6


def test_arm_in_collision_with_a_known_box():
    # A box around the elbow of the grasp's IK solution: the hand is far from it, the arm is not.
    X = top_down([0.6, -0.1, 0.05])
    free = make_planning_scene()
    result = filter_grasps(free, X[None], free.q_nominal, None)
    assert result.candidates[0].reason == Reason.FEASIBLE
    plant = free.plant
    plant.SetPositions(free.plant_context, result.candidates[0].q_grasp)
    elbow = plant.EvalBodyPoseInWorld(free.plant_context, plant.GetBodyByName("panda_link4")).translation()
    assert np.linalg.norm(elbow - X[:3, 3]) > 0.3
    scene = make_planning_scene(obstacles=[BoxObstacle("at_elbow", RigidTransform(elbow), (0.05, 0.05, 0.05))])
    result = filter_grasps(scene, X[None], scene.q_nominal, None)
    assert result.candidates[0].reason == Reason.ARM_IN_COLLISION, result.candidates[0].reason
    assert "clearance" in result.candidates[0].detail


def test_scene_cloud_drops_table_bin_and_robot_points(scene):
    rng = np.random.default_rng(0)
    table = np.column_stack([rng.uniform(0.3, 0.8, 500), rng.uniform(-0.3, 0.3, 500), np.full(500, 0.001)])
    bin_floor = np.column_stack([rng.uniform(0.1, 0.3, 200), rng.uniform(-0.6, -0.4, 200), np.full(200, 0.011)])
    hand = scene.X_WG(scene.q_nominal).translation() + [0.0, 0.0, 0.05]
    obj = box_surface(A_CENTER, A_SIZE, 300, rng)
    points = np.vstack([table, bin_floor, hand[None], obj, np.full((1, 3), np.nan)])
    cleaned = SceneCloud.make(points, scene, q_robot=scene.q_nominal)
    # Object points within the table tolerance (6 mm) go with the table.
    assert len(cleaned) == np.sum(obj[:, 2] > 0.006) > 250
    assert as_points(points.T).shape == points.shape


def test_obb_overlap_agrees_with_point_sampling():
    rng = np.random.default_rng(1)
    shape = HandShape.make(0.06, 0.0, 0.0)
    agree = 0
    for _ in range(150):
        R = RigidTransform(rng.normal(size=3) * 0.0).rotation()
        from pydrake.math import RollPitchYaw
        R = RollPitchYaw(rng.uniform(-np.pi, np.pi, 3)).ToRotationMatrix().matrix()
        X = np.eye(4)
        X[:3, :3] = R
        X[:3, 3] = rng.uniform(-0.15, 0.15, 3)
        box = StaticBox("b", "obstacle", np.eye(4), np.array([0.1, 0.06, 0.04]))
        overlap = _obb_overlap(shape.centers, shape.halves, X, box)
        # Dense samples of the hand boxes: any inside the static box means overlap.
        samples = np.concatenate([c + rng.uniform(-1, 1, (3000, 3)) * h for c, h in zip(shape.centers, shape.halves)])
        p_W = samples @ X[:3, :3].T + X[:3, 3]
        sampled = bool(np.any(np.all(np.abs(p_W) <= box.size / 2, axis=1)))
        if sampled:
            assert overlap  # sampling can miss thin overlaps, never invent them
        agree += overlap == sampled
    assert agree >= 140


def test_pose_helpers():
    X = top_down([0.5, 0.0, 0.05])
    np.testing.assert_allclose(pregrasp_pose(X, 0.1)[:3, 3], X[:3, 3] + [0, 0, 0.1])
    np.testing.assert_allclose(lift_pose(X, 0.15)[:3, 3], X[:3, 3] + [0, 0, 0.15])
    np.testing.assert_allclose(twin_pose(twin_pose(X)), X)
    np.testing.assert_allclose(twin_pose(X)[:3, 2], X[:3, 2])


def test_time_limit_leaves_the_rest_not_evaluated(scene):
    X = np.array([top_down([0.45, -0.15, 0.06], yaw) for yaw in np.linspace(0, np.pi / 2, 4)])
    result = filter_grasps(scene, X, scene.q_nominal, None, time_limit=0.0)
    assert [c.reason for c in result.candidates] == [Reason.NOT_EVALUATED] * 4
    assert result.feasible == []


def test_drake_point_cloud_input(scene, cloud):
    from pydrake.perception import PointCloud
    points, _ = cloud
    pc = PointCloud(points.shape[1])
    pc.mutable_xyzs()[:] = points
    np.testing.assert_allclose(as_points(pc), points.T)
    X = top_down(A_CENTER + [0, 0, 0.03], np.pi / 2)[None]
    from_numpy = filter_grasps(scene, X, scene.q_nominal, points)
    from_drake = filter_grasps(scene, X, scene.q_nominal, pc)
    assert from_numpy.reasons == from_drake.reasons


def test_too_narrow_width_is_retried_fully_open(scene, cloud, filtered):
    """A 3 cm width on the 5 cm box puts a finger inside it; the hand fully open clears it."""
    names = [c[0] for c in CASES]
    assert filtered.candidates[names.index("too_narrow_for_A")].opening == MAX_OPENING
    assert filtered.candidates[names.index("top_down_on_A")].opening == pytest.approx(0.06)  # 5 cm + 1 cm
    assert filtered.candidates[names.index("finger_through_B")].opening == pytest.approx(0.06)  # still rejected
    points, segments = cloud
    X = top_down(A_CENTER + [0, 0, 0.03], np.pi / 2)[None]
    grasps = GraspSet(X, np.array([0.03]), np.ones(1), X[:, :3, 3], np.array([1]), "W")
    strict = filter_grasps(scene, grasps, scene.q_nominal, points, segments=segments,
                           config=FilterConfig(open_wide_retry=False))
    # The finger is inside the grasped box's own points: a reason of its own, not the neighbours' one.
    assert strict.reasons == [Reason.HAND_COLLIDES_WITH_TARGET.value]
    unlabelled = filter_grasps(scene, grasps, scene.q_nominal, points, config=FilterConfig(open_wide_retry=False))
    assert unlabelled.reasons == [Reason.HAND_COLLIDES_WITH_CLOUD.value]


def _filter_system_on(view, target, grasps_W):
    """GraspFilterSystem alone, its inputs fixed to the demo view, ``grasps_W`` and the initial arm state."""
    from pydrake.perception import PointCloud

    from pickplace.feasibility import GraspFilterSystem

    seen = view.observation()
    cloud = PointCloud(len(seen.points_C))
    cloud.mutable_xyzs()[:] = seen.points_C.T
    system = GraspFilterSystem(view.scene, view.scenario.filter, max_feasible=3)
    context = system.CreateDefaultContext()
    for port, value in [("grasps_W", grasps_W), ("point_cloud", cloud), ("segments", view.segments(target)),
                        ("X_WC", seen.X_WC), ("arm.state", view.ports["arm.state"])]:
        system.GetInputPort(port).FixValue(context, value)
    return system, context, seen


def test_the_filter_system_is_filter_grasps_on_the_targets_grasps(demo_view):
    """The system's ranking is filter_grasps' on the same cloud (target segment 0, the rest -1) with the lift
    raised above the other objects; grasps on other segments are not considered."""
    from grasping.antipodal import AntipodalGenerator
    from pickplace.feasibility import LIFT_CLEARANCE, SceneCloud, filter_grasps

    view, target = demo_view, "apple"
    seen = view.observation()
    segments = view.segments(target)
    grasps_C = AntipodalGenerator(max_grasps=40).predict(seen.points_C, segments, seed=1)
    grasps_W = grasps_C.transformed(seen.X_WC.GetAsMatrix4(), "W")
    others = GraspSet(grasps_W.X[:5], grasps_W.widths[:5], grasps_W.scores[:5] + 1.0, grasps_W.contacts[:5],
                      np.full(5, 1), "W")  # higher scores, another segment: never filtered
    system, context, _ = _filter_system_on(view, target, GraspSet.concatenate([grasps_W, others]))
    out = system.GetOutputPort("feasible").Eval(context)
    assert len(out.grasps_W) == len(grasps_W) and (out.grasps_W.segment_ids == 0).all()
    q = view.ports["arm.state"][:7]
    cloud_W = SceneCloud.make(seen.points_W, view.scene, segments=np.where(segments == 0, 0, -1), q_robot=q)
    np.testing.assert_allclose(out.cloud_W.points_W, cloud_W.points_W, atol=1e-12)
    top = cloud_W.points_W[cloud_W.segments != 0][:, 2].max() - view.scene.table_top_z
    assert out.config.lift_height == pytest.approx(max(view.scenario.filter.lift_height, top + LIFT_CLEARANCE))
    direct = filter_grasps(view.scene, grasps_C, q, scene_cloud=cloud_W, config=out.config, max_feasible=3,
                           X_WF=seen.X_WC.GetAsMatrix4())
    assert out.result.reasons == direct.reasons and 0 < len(out.result.feasible) <= 3
    assert [c.index for c in out.result.feasible] == [c.index for c in direct.feasible]


def test_the_filter_system_refuses_grasps_in_another_frame_and_mismatched_segments(demo_view):
    view = demo_view
    grasps_C = GraspSet(np.eye(4)[None], [0.03], [0.5], [[0.0, 0.0, 0.5]], [0], "C")
    system, context, seen = _filter_system_on(view, "apple", grasps_C)
    with pytest.raises(ValueError, match="'grasps_W' must be in frame 'W', got 'C'"):
        system.GetOutputPort("feasible").Eval(context)
    system.GetInputPort("grasps_W").FixValue(context, GraspSet.empty("W"))
    system.GetInputPort("segments").FixValue(context, np.zeros(3, np.int64))
    with pytest.raises(ValueError, match=rf"'segments' has shape \(3,\), the point cloud has {len(seen.points_C)}"):
        system.GetOutputPort("feasible").Eval(context)
    system.GetInputPort("segments").FixValue(context, view.segments("apple"))
    assert system.GetOutputPort("feasible").Eval(context).result is None  # nothing to filter


def _turned_about_approach(X, angle):
    """X turned by `angle` about its approach axis through its pad centre."""
    c, s = np.cos(angle), np.sin(angle)
    Rz = np.eye(4)
    Rz[:2, :2] = [[c, -s], [s, c]]
    pad = np.eye(4)
    pad[2, 3] = BASELINE_DEPTH
    return X @ pad @ Rz @ np.linalg.inv(pad)


def test_repeats_of_the_grasps_an_attempt_lost():
    """The same grasp, its twin and small changes repeat it; a shifted or turned one does not."""
    X = top_down(A_CENTER + [0, 0, 0.03], np.pi / 2)
    moved = X.copy()
    moved[:3, 3] += [0.04, 0.0, 0.0]
    slid = X.copy()
    slid[:3, 3] += [0.0, 0.01, 0.01]
    candidates = np.array([X, twin_pose(X), slid, _turned_about_approach(X, np.radians(10)), moved,
                           _turned_about_approach(X, np.radians(30)), _turned_about_approach(X, np.radians(150)),
                           _turned_about_approach(X, np.radians(170))])  # 30 and 10 deg from the twin
    assert repeats_of(candidates, X[None], 0.03, np.radians(15)).tolist() == [True, True, True, True, False,
                                                                              False, False, True]
    assert not repeats_of(candidates, X[None], 0.0, np.radians(15)).any()  # 0: no memory
    assert not repeats_of(candidates, None, 0.03, np.radians(15)).any()
    assert repeats_of(candidates[:0], X[None], 0.03, np.radians(15)).shape == (0,)


@settings(max_examples=40, deadline=None)
@given(st.floats(-np.pi, np.pi), st.floats(-1.5, 1.5), st.floats(-np.pi, np.pi))
def test_every_grasp_repeats_itself_and_not_a_far_one(roll, pitch, yaw):
    X = RigidTransform(RollPitchYaw(roll, pitch, yaw), [0.5, 0.1, 0.2]).GetAsMatrix4()
    far = X.copy()
    far[:3, 3] += 0.05
    assert repeats_of(np.array([X, twin_pose(X), far]), X[None], 0.03, 0.26).tolist() == [True, True, False]


def test_a_grasp_lost_before_is_not_chosen_again(scene, cloud):
    """The box's feasible top-down grasp, once tried, is `tried_before`; its neighbour 4 cm along stays."""
    points, segments = cloud
    X = top_down(A_CENTER + [0, 0, 0.03], np.pi / 2)
    along = _turned_about_approach(X, np.pi / 2)
    grasps = GraspSet(np.array([X, along]), np.array([0.05, 0.05]), np.array([1.0, 0.9]), np.zeros((2, 3)),
                      np.array([1, 1]), "W")
    fresh = filter_grasps(scene, grasps, scene.q_nominal, points, segments=segments)
    again = filter_grasps(scene, grasps, scene.q_nominal, points, segments=segments, tried=X[None])
    assert fresh.reasons[0] == Reason.FEASIBLE.value
    assert again.reasons[0] == Reason.TRIED_BEFORE.value
    assert again.reasons[1] == fresh.reasons[1]
    off = filter_grasps(scene, grasps, scene.q_nominal, points, segments=segments, tried=X[None],
                        config=FilterConfig(tried_distance=0.0))
    assert off.reasons == fresh.reasons
