"""Perception alone: the demo camera's cloud is segmented into the scenario's objects."""
import numpy as np
import pytest

from pickplace.objects import library_object
from pickplace.perception import NO_SEGMENT, observe
from pickplace.scenario import load_scenario
from pickplace.simulation import hold_initial_configuration
from pickplace.station import make_station


@pytest.fixture(scope="module")
def observation(demo_path):
    station = make_station(load_scenario(demo_path))
    context = station.diagram.CreateDefaultContext()
    hold_initial_configuration(station, context)
    return station, observe(station, context)


def test_points_are_valid_and_segmented(observation):
    station, obs = observation
    assert obs.points_C.shape[1] == 3 and len(obs.points_C) == len(obs.segments) == len(obs.colors)
    assert np.isfinite(obs.points_C).all()
    assert obs.segment_names == list(station.objects)
    # The table fills most of the view; every demo object is seen with many points.
    assert (obs.segments == NO_SEGMENT).mean() > 0.5
    for name in station.objects:
        assert obs.visible_points(name) > 200, name


def test_segment_points_lie_on_their_object(observation):
    station, obs = observation
    plant = station.plant
    context = plant.CreateDefaultContext()
    points_W = obs.points_W
    for name in station.objects:
        X_WO = plant.EvalBodyPoseInWorld(context, station.object_body(name))
        p_O = X_WO.inverse().multiply(points_W[obs.segments == obs.segment_id(name)].T).T
        extents = library_object(name).extents_m
        # Within the object's bounding box (origin at its bottom centre), up to depth noise and settling.
        assert (np.abs(p_O[:, :2]) <= extents[:2] / 2 + 0.01).all(axis=1).mean() > 0.98, name
        assert ((p_O[:, 2] > -0.01) & (p_O[:, 2] < extents[2] + 0.01)).mean() > 0.98, name


def test_the_perception_system_gives_the_same_segmented_cloud(observation, demo_path):
    """PerceptionSystem alone, its inputs fixed to the camera's outputs: the Observation observe() gives."""
    from pickplace.perception import PerceptionSystem

    station, _ = observation
    context = station.diagram.CreateDefaultContext()
    hold_initial_configuration(station, context)
    obs = observe(station, context)
    system = PerceptionSystem.for_station(station)
    own = system.CreateDefaultContext()
    for port in ("point_cloud_C", "label_image", "X_WC"):
        system.GetInputPort(port).FixValue(own, station.diagram.GetOutputPort(f"camera0.{port}").Eval(context))
    seen = system.GetOutputPort("observation").Eval(own)
    np.testing.assert_array_equal(seen.points_C, obs.points_C)
    np.testing.assert_array_equal(seen.segments, obs.segments)
    assert seen.segment_names == obs.segment_names
    np.testing.assert_allclose(seen.X_WC.GetAsMatrix4(), obs.X_WC.GetAsMatrix4())
    with pytest.raises(ValueError, match="one distinct label per object"):
        PerceptionSystem(["a", "b"], [3, 3])


def test_the_perception_system_feeds_a_grasp_generator_for_its_target(observation):
    """The generator-facing ports: the observation's points as a PointCloud, the target's points 0, every
    other object's -2, -3, ... in segment order, the rest -1; without a target each object its own id."""
    from pickplace.perception import PerceptionSystem, target_segments

    station, _ = observation
    context = station.diagram.CreateDefaultContext()
    hold_initial_configuration(station, context)
    names = list(station.objects)
    target = names[1]
    system = PerceptionSystem.for_station(station, target)
    own = system.CreateDefaultContext()
    for port in ("point_cloud_C", "label_image", "X_WC"):
        system.GetInputPort(port).FixValue(own, station.diagram.GetOutputPort(f"camera0.{port}").Eval(context))
    seen = system.GetOutputPort("observation").Eval(own)
    cloud = system.GetOutputPort("point_cloud").Eval(own)
    np.testing.assert_array_equal(np.asarray(cloud.xyzs(), np.float64).T, seen.points_C)  # float32 round trip
    segments = system.GetOutputPort("segments").Eval(own)
    assert segments.dtype == np.int64 and segments.shape == (len(seen.points_C),)
    np.testing.assert_array_equal(segments == 0, seen.segments == seen.segment_id(target))
    np.testing.assert_array_equal(segments == -1, seen.segments == -1)
    for k, name in enumerate(n for n in names if n != target):
        np.testing.assert_array_equal(segments == -2 - k, seen.segments == seen.segment_id(name))
    assert (segments == 0).sum() > 100 and (segments <= -2).sum() > 100
    np.testing.assert_array_equal(target_segments(seen, None), seen.segments)
    np.testing.assert_allclose(system.GetOutputPort("X_WC").Eval(own).GetAsMatrix4(), seen.X_WC.GetAsMatrix4())
    with pytest.raises(ValueError, match="target 'nothing' is not one of the objects"):
        PerceptionSystem.for_station(station, "nothing")
