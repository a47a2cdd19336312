"""The pick sequencer alone: a LeafSystem driven by fixed inputs (a rendered demo view), no robot simulated."""
import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from grasping.types import GraspSet
from pickplace.perception import segment_cloud
from pickplace.planning_scene import make_planning_scene
from pickplace.scenario import load_scenario
from pickplace.sequencer import OPEN_WIDTH, Mode, PickSequencer, make_grasp_generator
from pickplace.simulation import hold_initial_configuration
from pickplace.station import make_station


@pytest.fixture(scope="module")
def view(demo_path):
    """The demo's camera outputs and robot state, evaluated once."""
    scenario = load_scenario(demo_path)
    station = make_station(scenario)
    context = station.diagram.CreateDefaultContext()
    hold_initial_configuration(station, context)
    d = station.diagram
    ports = {name: d.GetOutputPort(name).Eval(context) for name in
             ("arm.state", "hand.state", "camera0.point_cloud_C", "camera0.label_image", "camera0.X_WC")}
    labels = {n: int(station.object_body(n).index()) for n in station.objects}
    return scenario, ports, labels, make_planning_scene(scenario)


def run(view, generate, target="tomato_soup_can", label=None, until=0.2, **kwargs):
    """The sequencer on the fixed view; ``label``: the target's label value in the image (default its own)."""
    scenario, ports, labels, scene = view
    sequencer = PickSequencer(scene, generate, target, scenario.robot.initial_positions, scenario.planner, seed=2,
                              grasp_filter=scenario.filter, **kwargs)
    names = list(labels)
    seen = segment_cloud(ports["camera0.point_cloud_C"], ports["camera0.label_image"], ports["camera0.X_WC"], names,
                         [label if (n == target and label is not None) else labels[n] for n in names])
    simulator = Simulator(sequencer)
    context = simulator.get_mutable_context()
    sequencer.GetInputPort("arm.state").FixValue(context, ports["arm.state"])
    sequencer.GetInputPort("hand.state").FixValue(context, ports["hand.state"])
    sequencer.GetInputPort("observation").FixValue(context, seen)
    simulator.AdvanceTo(until)
    return sequencer, context


def test_no_grasp_on_the_target_ends_the_attempt(view):
    scenario = view[0]
    calls = []

    def generate(points_C, segments, seed, up_C):
        calls.append((len(points_C), int((segments == 0).sum()), seed, up_C))
        return GraspSet.empty("C")

    sequencer, context = run(view, generate)
    record = sequencer.GetOutputPort("record").Eval(context)
    assert record.cause == "no_grasp_on_target" and sequencer.is_done(context)
    assert len(calls) == 1 and calls[0][1] == record.visible_points > 500 and calls[0][2] == 2
    R_WC = view[1]["camera0.X_WC"].rotation().matrix()
    np.testing.assert_allclose(calls[0][3], R_WC.T @ [0.0, 0.0, 1.0], atol=1e-12)  # world up in C
    q_d = sequencer.GetOutputPort("arm.desired_state").Eval(context)
    np.testing.assert_allclose(q_d[:7], scenario.robot.initial_positions, atol=1e-9)  # holds still
    np.testing.assert_allclose(q_d[7:], 0.0)
    assert sequencer.GetOutputPort("hand.width").Eval(context)[0] == OPEN_WIDTH


def test_target_out_of_view(view):
    sequencer, context = run(view, lambda *a, **k: pytest.fail("nothing to generate from"), label=12345)
    assert sequencer.GetOutputPort("record").Eval(context).cause == "target_not_visible"


def test_plans_and_starts_the_approach(view):
    scenario, ports, labels, scene = view
    generate = make_grasp_generator(scenario.grasp_generator, "antipodal")
    sequencer, context = run(view, generate, target="apple", until=0.5)
    record = sequencer.GetOutputPort("record").Eval(context)
    assert record.grasps > 0 and record.feasible > 0 and record.plans_tried >= 1, record
    assert sequencer._state(context).mode == Mode.TO_GRASP
    assert record.lift_height >= scenario.filter.lift_height
    # The arm command follows the planned trajectory away from home; the hand opens to width + margin.
    q_d = sequencer.GetOutputPort("arm.desired_state").Eval(context)
    assert np.linalg.norm(q_d[:7] - scenario.robot.initial_positions) > 1e-3
    assert np.linalg.norm(q_d[7:]) > 1e-3
    width = sequencer.GetOutputPort("hand.width").Eval(context)[0]
    assert width == pytest.approx(min(OPEN_WIDTH, record.grasp["width"] + scenario.filter.width_margin))


def test_the_generator_sees_the_other_objects_as_negative_segments(view):
    scenario, ports, labels, scene = view
    seen = {}

    def generate(points_C, segments, seed, up_C):
        seen["segments"] = segments.copy()
        return GraspSet.empty("C")

    target = "tomato_soup_can"
    others = [labels[n] for n in labels if n != target]
    sequencer, context = run(view, generate, target)
    image = ports["camera0.label_image"].data[:, :, 0].reshape(-1)
    valid = np.isfinite(ports["camera0.point_cloud_C"].xyzs().T).all(axis=1)
    expected = np.full(int(valid.sum()), -1)
    expected[image[valid] == labels[target]] = 0
    for k, label in enumerate(others):
        expected[image[valid] == label] = -2 - k
    np.testing.assert_array_equal(seen["segments"], expected)
    assert (expected <= -2).sum() > 100 and (expected == 0).sum() > 100 and (expected == -1).sum() > 100
    assert sequencer.GetOutputPort("record").Eval(context).cause == "no_grasp_on_target"
