"""The motion planner alone (obstacle avoidance, limits, end points, failures), a whole pick, and one
end-to-end check: a planned trajectory executed by the simulated station."""
import dataclasses

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, TrajectorySource

from grasping.gripper import BASELINE_DEPTH
from pickplace.feasibility import filter_grasps, solve_ik
from pickplace.planner import (
    concatenate,
    plan_cartesian_line,
    plan_joint_motion,
    plan_pick,
    plan_to_pose,
    sample_times,
    validate_trajectory,
)
from pickplace.planning_scene import BoxObstacle, make_planning_scene
from pickplace.scenario import PlannerConfig, load_scenario
from pickplace.station import make_station

DOWN = RotationMatrix(RollPitchYaw(np.pi, 0.0, 0.0))  # gripper z pointing down
WALL = BoxObstacle("wall", RigidTransform([0.5, 0.0, 0.2]), (0.3, 0.04, 0.4))


@pytest.fixture(scope="module")
def wall_scene():
    return make_planning_scene(obstacles=[WALL])


@pytest.fixture(scope="module")
def wall_ends(wall_scene):
    scene = wall_scene
    qa = solve_ik(scene, RigidTransform(DOWN, [0.5, 0.25, 0.25]), [scene.q_nominal]).q
    qb = solve_ik(scene, RigidTransform(DOWN, [0.5, -0.25, 0.25]), [scene.q_nominal]).q
    return qa, qb


@pytest.fixture(scope="module")
def wall_plan(wall_scene, wall_ends):
    return plan_joint_motion(wall_scene, *wall_ends)


def fine_samples(scene, traj, joint_step=0.005):
    """q at times no more than `joint_step` apart in any joint (checked independently of the planner)."""
    ts = np.linspace(traj.start_time(), traj.end_time(), 50)
    for _ in range(10):
        Q = np.column_stack([traj.value(t).ravel() for t in ts])
        gaps = np.max(np.abs(np.diff(Q, axis=1)), axis=0)
        if gaps.max() <= joint_step:
            return ts, Q
        ts = np.sort(np.concatenate([ts, (ts[:-1] + ts[1:])[gaps > joint_step] / 2]))
    raise AssertionError("could not sample finely")


def test_the_straight_line_would_hit_the_wall(wall_scene, wall_ends):
    qa, qb = wall_ends
    assert wall_scene.clearance(qa) > 0.02 and wall_scene.clearance(qb) > 0.02
    assert min(wall_scene.clearance(qa + u * (qb - qa)) for u in np.linspace(0, 1, 51)) < 0.0


def test_trajectory_avoids_the_wall_by_1cm_everywhere(wall_scene, wall_plan):
    assert wall_plan.success, (wall_plan.reason, wall_plan.attempts)
    ts, Q = fine_samples(wall_scene, wall_plan.trajectory)
    hand = np.array([wall_scene.X_WG(q).translation() for q in Q.T])
    assert np.max(np.linalg.norm(np.diff(hand, axis=0), axis=1)) <= 0.01  # also <= 1 cm of hand travel
    clearance = np.array([wall_scene.clearance(q) for q in Q.T])
    assert clearance.min() >= 0.01
    assert wall_plan.min_clearance >= 0.01
    assert len(ts) > 100


def test_trajectory_respects_position_velocity_acceleration_limits(wall_scene, wall_plan):
    traj = wall_plan.trajectory
    ts = np.linspace(traj.start_time(), traj.end_time(), 2001)
    v, a = traj.MakeDerivative(), traj.MakeDerivative(2)
    Q = np.column_stack([traj.value(t).ravel() for t in ts])
    V = np.column_stack([v.value(t).ravel() for t in ts])
    A = np.column_stack([a.value(t).ravel() for t in ts])
    assert np.all(Q >= wall_scene.q_lower[:, None] - 1e-9) and np.all(Q <= wall_scene.q_upper[:, None] + 1e-9)
    assert np.all(np.abs(V) <= wall_scene.v_limit[:, None] * (1 + 1e-6))
    assert np.all(np.abs(A) <= wall_scene.a_limit[:, None] * (1 + 1e-6))
    np.testing.assert_allclose(wall_scene.a_limit, [15, 7.5, 10, 12.5, 15, 20, 20])  # drake:acceleration
    # It does move: some joint uses a good part of its velocity limit.
    assert np.max(np.abs(V) / wall_scene.v_limit[:, None]) > 0.3


def test_start_and_goal_are_met(wall_plan, wall_ends):
    traj = wall_plan.trajectory
    qa, qb = wall_ends
    np.testing.assert_allclose(traj.value(traj.start_time()).ravel(), qa, atol=1e-3)
    np.testing.assert_allclose(traj.value(traj.end_time()).ravel(), qb, atol=1e-3)
    v = traj.MakeDerivative()
    np.testing.assert_allclose(v.value(traj.start_time()).ravel(), 0.0, atol=1e-6)
    np.testing.assert_allclose(v.value(traj.end_time()).ravel(), 0.0, atol=1e-6)
    assert wall_plan.method in ("kto", "kto_retry", "rrt_connect+kto", "rrt_connect")
    assert wall_plan.timings["total"] > 0


def test_unreachable_pose_is_a_clear_failure(wall_scene, wall_ends):
    result = plan_to_pose(wall_scene, wall_ends[0], RigidTransform(DOWN, [1.5, 0.0, 0.2]))
    assert not result.success and result.reason == "ik_failed" and result.trajectory is None
    assert result.timings["total"] >= 0


def test_goal_in_collision_and_out_of_limits_fail_clearly(wall_scene, wall_ends):
    qa = wall_ends[0]
    q_in_wall = solve_ik(wall_scene, RigidTransform(DOWN, [0.5, 0.0, 0.3]), [wall_scene.q_nominal]).q
    result = plan_joint_motion(wall_scene, qa, q_in_wall)
    assert (result.success, result.reason) == (False, "goal_in_collision")
    q_bad = qa.copy()
    q_bad[3] = 0.5  # joint 4 upper limit is -0.0698
    assert plan_joint_motion(wall_scene, qa, q_bad).reason == "goal_out_of_limits"
    assert plan_joint_motion(wall_scene, q_in_wall, qa).reason == "start_in_collision"


def test_impossible_goal_fails_within_the_time_limit(wall_scene, wall_ends):
    # 30 cm of clearance cannot be had between these two configurations: every stage must give up, the
    # optimisation stopped at its share of the time limit, and a failure come back (no exception, no hang).
    config = dataclasses.replace(PlannerConfig(), min_clearance=0.3, time_limit=1.0)
    result = plan_joint_motion(wall_scene, *wall_ends, config)
    assert not result.success and result.trajectory is None
    assert result.reason in ("time_limit", "no_path_found", "validation_failed: collision"), result.reason
    assert any("time limit" in a or a == "time_limit" for a in result.attempts), result.attempts
    assert result.timings["total"] > 0


def test_rrt_connect_fallback_when_the_optimisation_gives_up(wall_scene, wall_ends):
    config = dataclasses.replace(PlannerConfig(), max_major_iterations=2, max_refinements=0)
    result = plan_joint_motion(wall_scene, *wall_ends, config)
    assert result.success, result.attempts
    assert result.method.startswith("rrt_connect")
    assert validate_trajectory(wall_scene, result.trajectory, q_start=wall_ends[0], q_goal=wall_ends[1]).ok
    _, Q = fine_samples(wall_scene, result.trajectory)
    assert min(wall_scene.clearance(q) for q in Q.T) >= 0.01


def test_cartesian_line_is_straight(wall_scene, wall_ends):
    qa = wall_ends[0]
    X0 = wall_scene.X_WG(qa)
    X1 = RigidTransform(X0.rotation(), X0.translation() + [0.05, 0.0, -0.10])
    result = plan_cartesian_line(wall_scene, qa, X1)
    assert result.success, result.attempts
    traj = result.trajectory
    P = np.array([wall_scene.X_WG(traj.value(t).ravel()).translation()
                  for t in np.linspace(0, traj.end_time(), 200)])
    d = (X1.translation() - X0.translation()) / np.linalg.norm(X1.translation() - X0.translation())
    off = P - X0.translation()
    assert np.max(np.linalg.norm(off - np.outer(off @ d, d), axis=1)) < 0.003
    assert np.all(np.diff(off @ d) > -1e-4)  # monotone along the line
    assert np.linalg.norm(P[-1] - X1.translation()) < 2e-3
    # Peak hand speed at most the configured 0.1 m/s (+ spline overshoot).
    speed = np.linalg.norm(np.diff(P, axis=0), axis=1) / (traj.end_time() / 199)
    assert speed.max() < 0.13


def test_sample_times_bound_joint_and_hand_steps(wall_scene, wall_plan):
    ts = sample_times(wall_scene, wall_plan.trajectory, 0.01, 0.01)
    Q = np.column_stack([wall_plan.trajectory.value(t).ravel() for t in ts])
    assert np.max(np.abs(np.diff(Q, axis=1))) <= 0.01
    P = np.array([wall_scene.X_WG(q).translation() for q in Q.T])
    assert np.max(np.linalg.norm(np.diff(P, axis=0), axis=1)) <= 0.01


# ------------------------------------------------------------------------------------------------
# A whole pick on a constructed scene.


@pytest.fixture(scope="module")
def pick():
    scene = make_planning_scene()
    X = np.eye(4)
    X[:3, :3] = np.diag([1.0, -1.0, -1.0])
    X[:3, 3] = [0.55, 0.1, 0.04 + BASELINE_DEPTH]
    grasp = filter_grasps(scene, X[None], scene.q_nominal, None).best
    assert grasp is not None
    return scene, grasp, plan_pick(scene, scene.q_nominal, grasp)


def test_pick_chains_four_segments_continuously(pick):
    scene, grasp, plan = pick
    assert plan.success, (plan.reason, {k: s.attempts for k, s in plan.segments.items()})
    assert list(plan.segments) == ["transit", "approach", "lift", "transport"]
    traj, v = plan.trajectory, plan.trajectory.MakeDerivative()
    assert traj.start_time() == 0.0
    assert traj.end_time() == pytest.approx(sum(s.duration for s in plan.segments.values()))
    for name, (t0, t1) in plan.segment_times.items():
        seg = plan.segments[name].trajectory
        np.testing.assert_allclose(traj.value(t0 + 1e-9).ravel(), seg.value(seg.start_time()).ravel(), atol=1e-6)
        np.testing.assert_allclose(traj.value(t1 - 1e-9).ravel(), seg.value(seg.end_time()).ravel(), atol=1e-6)
        np.testing.assert_allclose(v.value(t1 - 1e-9).ravel(), 0.0, atol=1e-4)  # each segment ends at rest
    t_grasp = plan.segment_times["approach"][1]
    X = scene.X_WG(traj.value(t_grasp).ravel())
    assert np.max(np.abs(X.translation() - grasp.X_WG[:3, 3])) <= 1e-3 + 1e-6
    t_lift = plan.segment_times["lift"][1]
    assert scene.X_WG(traj.value(t_lift).ravel()).translation()[2] == pytest.approx(grasp.X_WG[2, 3] + 0.15, abs=2e-3)
    X_drop = scene.X_WG(traj.value(traj.end_time()).ravel())
    assert np.linalg.norm(X_drop.translation()[:2] - [0.2, -0.5]) < 2e-3
    for key in ("transit", "approach", "lift", "transport", "total"):
        assert plan.timings[key] >= 0.0


def test_pick_trajectory_feeds_a_trajectory_source(pick):
    _, _, plan = pick
    builder = DiagramBuilder()
    source = builder.AddSystem(TrajectorySource(plan.trajectory, output_derivative_order=1))
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    t = 0.5 * plan.trajectory.end_time()
    context.SetTime(t)
    x = source.get_output_port().Eval(source.GetMyContextFromRoot(context))
    assert x.shape == (14,)
    np.testing.assert_allclose(x[:7], plan.trajectory.value(t).ravel())
    np.testing.assert_allclose(x[7:], plan.trajectory.EvalDerivative(t, 1).ravel(), atol=1e-9)


def test_concatenate_shifts_segments():
    from pydrake.trajectories import PiecewisePolynomial
    a = PiecewisePolynomial.FirstOrderHold([0.0, 1.0], np.array([[0.0, 1.0]]))
    b = PiecewisePolynomial.FirstOrderHold([5.0, 7.0], np.array([[1.0, 3.0]]))
    c = concatenate([a, b])
    assert (c.start_time(), c.end_time()) == (0.0, 3.0)
    assert c.value(2.0)[0, 0] == pytest.approx(2.0)


# ------------------------------------------------------------------------------------------------
# End to end: plan to a pre-grasp above the demo's apple and execute it in the station.


def test_station_tracks_a_planned_pregrasp_to_1cm(demo_path):
    scenario = load_scenario(demo_path)
    apple = next(o for o in scenario.objects if o.name == "apple").X_WO.GetDeterministicValue()
    scene = make_planning_scene(scenario)
    q0 = np.asarray(scenario.robot.initial_positions)
    X_pre = RigidTransform(DOWN, apple.translation() + [0.0, 0.0, 0.036 + BASELINE_DEPTH + 0.10])
    plan = plan_to_pose(scene, q0, X_pre)
    assert plan.success, (plan.reason, plan.attempts)

    station = make_station(scenario)
    builder = DiagramBuilder()
    builder.AddSystem(station.diagram)
    source = builder.AddSystem(TrajectorySource(plan.trajectory, output_derivative_order=1))
    hand = builder.AddSystem(ConstantVectorSource([0.08]))
    builder.Connect(source.get_output_port(), station.diagram.GetInputPort("arm.desired_state"))
    builder.Connect(hand.get_output_port(), station.diagram.GetInputPort("hand.width"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(plan.trajectory.end_time() + 0.5)
    plant = station.plant
    plant_context = plant.GetMyContextFromRoot(simulator.get_context())
    X_hand = plant.EvalBodyPoseInWorld(plant_context, plant.GetBodyByName("panda_hand"))
    assert np.linalg.norm(X_hand.translation() - X_pre.translation()) < 0.01
    assert (X_hand.rotation().inverse() @ X_pre.rotation()).ToAngleAxis().angle() < 0.05


# ------------------------------------------------------------------------------------------------
# The observed scene as obstacles: columns per segment, the held object on the hand.


def _box_points(center, size, n, rng):
    half = np.asarray(size) / 2
    return np.asarray(center) + rng.uniform(-1, 1, (n, 3)) * half


def test_cloud_columns_cover_every_point():
    from pickplace.planning_scene import cloud_columns, segment_columns
    rng = np.random.default_rng(0)
    a = _box_points([0.5, 0.0, 0.05], [0.06, 0.06, 0.1], 2000, rng)
    b = _box_points([0.6, 0.15, 0.02], [0.1, 0.04, 0.04], 2000, rng)
    points = np.vstack([a, b])
    columns = cloud_columns(points, cell=0.03)
    assert 0 < len(columns) < 40
    covered = np.zeros(len(points), bool)
    for box in columns:
        X = box.X_WO
        covered |= np.all(np.abs(points - X.translation()) <= np.asarray(box.size) / 2 + 1e-9, axis=1)
    assert covered.mean() > 0.99  # cells with < 3 points are noise by design
    groups = segment_columns(points, np.r_[np.zeros(2000, int), np.ones(2000, int)])
    assert set(groups) == {0, 1} and all(groups.values())


def test_held_object_box_contains_the_object():
    from pickplace.planner import held_object_box
    rng = np.random.default_rng(1)
    X = np.eye(4)
    X[:3, :3] = np.diag([1.0, -1.0, -1.0])
    X[:3, 3] = [0.5, 0.0, 0.07 + BASELINE_DEPTH]
    obj = _box_points([0.5, 0.0, 0.05], [0.05, 0.05, 0.1], 500, rng)
    size, X_GO = held_object_box(obj, X, margin=0.005)
    p_G = (obj - X[:3, 3]) @ X[:3, :3]
    assert np.all(np.abs(p_G - X_GO.translation()) <= np.asarray(size) / 2)
    np.testing.assert_allclose(size, [0.06, 0.06, 0.11], atol=2e-3)


def test_pick_keeps_1cm_from_the_observed_neighbours():
    from grasping.types import GraspSet
    from pickplace.planner import held_object_box
    from pickplace.planning_scene import segment_columns
    rng = np.random.default_rng(2)
    target = _box_points([0.5, 0.0, 0.05], [0.05, 0.05, 0.10], 3000, rng)
    tower = _box_points([0.5, 0.16, 0.125], [0.08, 0.08, 0.25], 3000, rng)  # a tall neighbour in the way
    points = np.vstack([target, tower])
    segments = np.r_[np.full(3000, 1), np.full(3000, 2)]
    scene = make_planning_scene()
    q_start = solve_ik(scene, RigidTransform(DOWN, [0.5, 0.42, 0.15]), [scene.q_nominal]).q
    X = np.eye(4)
    X[:3, :3] = np.diag([1.0, -1.0, -1.0])
    X[:3, 3] = [0.5, 0.0, 0.075 + BASELINE_DEPTH]
    grasps = GraspSet(X[None], [0.05], [1.0], X[None, :3, 3], [1], "W")
    grasp = filter_grasps(scene, grasps, q_start, points, segments=segments).best
    assert grasp is not None
    columns = segment_columns(points, segments)
    held = held_object_box(target, grasp.X_WG)
    plan = plan_pick(scene, q_start, grasp, cloud_obstacles=columns, held_box=held)
    assert plan.success, plan.reason
    assert not any(scene.checker.GetAllAddedCollisionShapes().values())  # the checker is left as it was
    # The joint-space straight line to the pre-grasp would go through the tower.
    scene.set_extra_obstacles(columns[2], "check")
    assert min(scene.clearance(q_start + u * (grasp.q_pregrasp - q_start)) for u in np.linspace(0, 1, 41)) < 0
    scene.checker.RemoveAllAddedCollisionShapes()
    # Re-check independently: transit against both objects' columns, transport against the tower's with
    # the object in the hand; 1 cm everywhere except where an end itself is closer.
    for name, groups, with_held in (("transit", (1, 2), False), ("transport", (2,), True)):
        for g in groups:
            scene.set_extra_obstacles(columns[g], f"check{g}")
        if with_held:
            scene.attach_box_to_hand(*held, group="check_held")
        traj = plan.segments[name].trajectory
        ts, Q = fine_samples(scene, traj)
        d = np.array([scene.clearance(q) for q in Q.T])
        s = (ts - ts[0]) / (ts[-1] - ts[0])
        inner = (s > 0.1) & (s < 0.9)
        assert d[inner].min() >= 0.01, (name, d[inner].min())
        assert d.min() >= min(0.01, d[0], d[-1]) - 1e-3 - 1e-6, (name, d.min())
        scene.checker.RemoveAllAddedCollisionShapes()


def test_demo_scene_pick_from_the_rendered_cloud(demo_path):
    # What the benchmark does, for one object: camera0's cloud, synthesised grasps, filter and plan.
    from pickplace.bench_planning import observe, one_pick, synthesize_grasps
    from pickplace.planning_scene import voxel_downsample
    scenario = load_scenario(demo_path)
    points, labels, object_labels = observe(make_station(scenario))
    points, labels = voxel_downsample(points, 0.004, labels)
    scene = make_planning_scene(scenario)
    grasps = synthesize_grasps(scenario, object_labels, seed=scenario.random_seed)
    assert all(len(g) > 0 for g in grasps.values())
    q0 = np.asarray(scenario.robot.initial_positions)
    timings, ok, detail, counts, duration, target = one_pick(scene, q0, points, labels, grasps["sugar_box"],
                                                              scenario.planner, scenario.filter)
    assert ok, detail
    assert target == object_labels["sugar_box"]
    assert counts.get("feasible", 0) >= 1
    assert 1.0 < duration < 20.0
    assert timings["total"] > 0


def test_planning_budget_is_cpu_time_not_wall_clock():
    """Waiting (another job holding the core) does not use up a query's budget; computing does."""
    import time as _time

    from pickplace.planner import _Deadline

    d = _Deadline(0.05)
    _time.sleep(0.15)
    assert not d.expired and d.left > 0.0
    t_end = _time.process_time() + 0.06
    while _time.process_time() < t_end:
        pass
    assert d.expired


@pytest.fixture(scope="module")
def demo_feasible(demo_view):
    """The filter's output for the apple of the demo view (antipodal grasps), as GraspFilterSystem gives it."""
    from grasping.antipodal import AntipodalGenerator
    from pickplace.feasibility import FilterOutput, SceneCloud

    view = demo_view
    seen = view.observation()
    segments = view.segments("apple")
    q = view.ports["arm.state"][:7]
    grasps_W = AntipodalGenerator(max_grasps=40).predict(seen.points_C, segments, seed=1).transformed(
        seen.X_WC.GetAsMatrix4(), "W")
    cloud_W = SceneCloud.make(seen.points_W, view.scene, segments=np.where(segments == 0, 0, -1), q_robot=q)
    result = filter_grasps(view.scene, grasps_W, q, scene_cloud=cloud_W, config=view.scenario.filter, max_feasible=2)
    assert result.feasible
    return FilterOutput(grasps_W, cloud_W, view.scenario.filter, result)


def _plan_with(view, feasible, max_plans):
    from pickplace.planner import PickPlannerSystem

    system = PickPlannerSystem(view.scene, view.scenario.planner, max_plans=max_plans)
    context = system.CreateDefaultContext()
    system.GetInputPort("feasible").FixValue(context, feasible)
    system.GetInputPort("arm.state").FixValue(context, view.ports["arm.state"])
    return system.GetOutputPort("plan").Eval(context)


def test_the_planner_system_plans_the_best_plannable_grasp(demo_view, demo_feasible):
    """PickPlannerSystem alone, on a fixed filter output: the first grasp (rank order) whose whole pick plans;
    a grasp that cannot be planned is recorded and the next one tried, at most max_plans of them."""
    from pickplace.feasibility import FilterOutput, FilterResult
    from pickplace.planner import PlannerOutput

    view, ranked = demo_view, demo_feasible.result.feasible
    out = _plan_with(view, demo_feasible, max_plans=5)
    assert out.success
    k = [c.index for c in ranked].index(out.candidate.index)  # (a fixed input value is a copy)
    assert out.tried == k + 1 and len(out.failures) == k and "ok" not in out.failures
    assert set(out.plan.segments) == {"transit", "approach", "lift", "transport"}
    np.testing.assert_allclose(out.plan.trajectory.value(0.0).ravel(), view.ports["arm.state"][:7], atol=1e-6)

    # A pre-grasp configuration with the arm down in the table cannot be reached.
    good = out.candidate
    bad = dataclasses.replace(good, q_pregrasp=np.array([0.0, 1.7, 0.0, -0.3, 0.0, 1.5, 0.0]))
    ranked = FilterOutput(demo_feasible.grasps_W, demo_feasible.cloud_W, demo_feasible.config,
                          FilterResult([bad, good], demo_feasible.result.candidates))
    first_only = _plan_with(view, ranked, max_plans=1)
    assert not first_only.success and first_only.tried == 1 and len(first_only.failures) == 1
    assert first_only.candidate is None and first_only.failures[0] != "ok"
    both = _plan_with(view, ranked, max_plans=2)
    assert both.success and both.candidate.index == good.index and both.tried == 2 and both.failures == first_only.failures
    nothing = _plan_with(view, FilterOutput.empty(), max_plans=5)
    assert nothing == PlannerOutput() and not nothing.success
