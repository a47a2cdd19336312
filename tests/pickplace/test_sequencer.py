"""The pick sequencer alone: the state machine driven by fixed stage outputs (a rendered demo view), no robot
simulated; then the stages chained (generator -> filter -> planner -> sequencer) on the same view.

An input a test leaves unfixed must not be read: Drake raises when an unconnected input without a value is
evaluated, so these tests also check that the sequencer stops at the first stage that gives nothing."""
import numpy as np
import pytest
from pydrake.perception import PointCloud
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from grasping.system import GraspGeneratorSystem
from grasping.types import GraspSet
from pickplace.feasibility import FilterOutput, FilterResult, GraspCandidate, GraspFilterSystem, Reason
from pickplace.planner import PickPlannerSystem, PlannerOutput
from pickplace.sequencer import OPEN_WIDTH, Mode, PickSequencer, make_grasp_generator


def _grasps(n: int, segment: int = 0) -> GraspSet:
    X = np.tile(np.eye(4), (n, 1, 1))
    X[:, :3, 3] = [0.6, 0.0, 0.1]
    return GraspSet(X, np.full(n, 0.03), np.linspace(0.9, 0.5, n), X[:, :3, 3], np.full(n, segment), "W")


def run(view, target="tomato_soup_can", until=0.2, **inputs):
    """The sequencer with arm.state, hand.state and the given stage ``inputs`` (port name -> value) fixed."""
    sequencer = PickSequencer(view.scene, target, view.scenario.robot.initial_positions, view.scenario.planner)
    simulator = Simulator(sequencer)
    context = simulator.get_mutable_context()
    sequencer.GetInputPort("arm.state").FixValue(context, view.ports["arm.state"])
    sequencer.GetInputPort("hand.state").FixValue(context, view.ports["hand.state"])
    for port, value in inputs.items():
        sequencer.GetInputPort(port).FixValue(context, value)
    simulator.AdvanceTo(until)
    return sequencer, context, sequencer.GetOutputPort("record").Eval(context)


def test_target_out_of_view(demo_view):
    segments = demo_view.segments("tomato_soup_can")
    _, _, record = run(demo_view, segments=np.where(segments == 0, -1, segments))
    assert record.cause == "target_not_visible" and record.visible_points == 0
    assert set(record.timings) == {"perceive"}


def test_no_grasp_on_the_target_ends_the_attempt(demo_view):
    segments = demo_view.segments("tomato_soup_can")
    sequencer, context, record = run(demo_view, segments=segments, grasps_W=_grasps(3, segment=-2))
    assert record.cause == "no_grasp_on_target" and sequencer.is_done(context)
    assert record.visible_points == (segments == 0).sum() > 500 and record.grasps == 0
    assert set(record.timings) == {"perceive", "generate"}
    q_d = sequencer.GetOutputPort("arm.desired_state").Eval(context)
    np.testing.assert_allclose(q_d[:7], demo_view.scenario.robot.initial_positions, atol=1e-9)  # holds still
    np.testing.assert_allclose(q_d[7:], 0.0)
    assert sequencer.GetOutputPort("hand.width").Eval(context)[0] == OPEN_WIDTH


def test_none_feasible_and_planning_failed_are_recorded(demo_view):
    segments = demo_view.segments("apple")
    grasps = _grasps(2)
    candidates = [GraspCandidate(i, grasps.X[i], 0.5, 0.03, 0.04, 0, reason=r)
                  for i, r in enumerate([Reason.OUT_OF_REACH, Reason.IK_FAILED_GRASP])]
    empty = FilterOutput.empty()
    none = FilterOutput(grasps, empty.cloud_W, demo_view.scenario.filter, FilterResult([], candidates))
    _, _, record = run(demo_view, "apple", segments=segments, grasps_W=grasps, feasible=none)
    assert record.cause == "none_feasible" and record.grasps == 2 and record.feasible == 0
    assert record.reasons == {"out_of_reach": 1, "ik_failed_grasp": 1}
    assert record.lift_height == demo_view.scenario.filter.lift_height

    candidates[0].reason = Reason.FEASIBLE
    one = FilterOutput(grasps, empty.cloud_W, demo_view.scenario.filter, FilterResult(candidates[:1], candidates))
    failed = PlannerOutput(tried=1, failures=["goal_in_collision"])
    _, _, record = run(demo_view, "apple", segments=segments, grasps_W=grasps, feasible=one, plan=failed)
    assert record.cause == "planning_failed" and record.feasible == 1 and record.plans_tried == 1
    assert record.plan_failures == ["goal_in_collision"]
    assert set(record.timings) == {"perceive", "generate", "filter", "plan"}


@pytest.fixture(scope="module")
def chained(demo_view):
    """Generator (antipodal) -> filter -> planner -> sequencer on the demo view, the target the apple."""
    view, target = demo_view, "apple"
    seen = view.observation()
    cloud = PointCloud(len(seen.points_C))
    cloud.mutable_xyzs()[:] = seen.points_C.T
    builder = DiagramBuilder()
    generator = builder.AddSystem(GraspGeneratorSystem(make_grasp_generator(view.scenario.grasp_generator,
                                                                            "antipodal"), seed=2))
    grasp_filter = builder.AddSystem(GraspFilterSystem(view.scene, view.scenario.filter))
    planner = builder.AddSystem(PickPlannerSystem(view.scene, view.scenario.planner))
    sequencer = builder.AddSystem(PickSequencer(view.scene, target, view.scenario.robot.initial_positions,
                                                view.scenario.planner))
    for port in ("point_cloud", "X_WC", "segments"):
        builder.ExportInput(generator.GetInputPort(port), port)
        builder.ConnectInput(port, grasp_filter.GetInputPort(port))
    builder.ConnectInput("segments", sequencer.GetInputPort("segments"))
    builder.ExportInput(sequencer.GetInputPort("arm.state"), "arm.state")
    for system in (grasp_filter, planner):
        builder.ConnectInput("arm.state", system.GetInputPort("arm.state"))
    builder.ExportInput(sequencer.GetInputPort("hand.state"), "hand.state")
    builder.Connect(generator.GetOutputPort("grasps_W"), grasp_filter.GetInputPort("grasps_W"))
    builder.Connect(generator.GetOutputPort("grasps_W"), sequencer.GetInputPort("grasps_W"))
    builder.Connect(grasp_filter.GetOutputPort("feasible"), planner.GetInputPort("feasible"))
    builder.Connect(grasp_filter.GetOutputPort("feasible"), sequencer.GetInputPort("feasible"))
    builder.Connect(planner.GetOutputPort("plan"), sequencer.GetInputPort("plan"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    for port, value in [("point_cloud", cloud), ("X_WC", seen.X_WC), ("segments", view.segments(target)),
                        ("arm.state", view.ports["arm.state"]), ("hand.state", view.ports["hand.state"])]:
        diagram.GetInputPort(port).FixValue(context, value)
    simulator.AdvanceTo(0.5)
    return diagram, sequencer, sequencer.GetMyContextFromRoot(context)


def test_the_chained_stages_plan_and_start_the_approach(chained, demo_view):
    _, sequencer, context = chained
    scenario = demo_view.scenario
    record = sequencer.GetOutputPort("record").Eval(context)
    assert record.cause == "" and record.grasps > 0 and record.feasible > 0 and record.plans_tried >= 1, record
    assert set(record.timings) == {"perceive", "generate", "filter", "plan"}
    assert sequencer._state(context).mode == Mode.TO_GRASP
    assert record.lift_height >= scenario.filter.lift_height
    # The arm command follows the planned trajectory away from home; the hand opens to width + margin.
    q_d = sequencer.GetOutputPort("arm.desired_state").Eval(context)
    assert np.linalg.norm(q_d[:7] - scenario.robot.initial_positions) > 1e-3
    assert np.linalg.norm(q_d[7:]) > 1e-3
    width = sequencer.GetOutputPort("hand.width").Eval(context)[0]
    assert width == pytest.approx(min(OPEN_WIDTH, record.grasp["width"] + scenario.filter.width_margin))
