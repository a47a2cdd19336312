"""The station diagram built from demo.yaml: ports, camera images, and objects settling on the table."""
import numpy as np
import pytest
from pydrake.geometry import RenderLabel
from pydrake.systems.analysis import Simulator

from pickplace.scenario import load_scenario
from pickplace.simulation import hold_initial_configuration
from pickplace.station import make_station

INPUTS = ["arm.desired_state", "hand.width"]
OUTPUTS = ["arm.state", "hand.state", "plant.state", "body_poses", "query_object", "contact_results",
           "camera0.rgb_image", "camera0.depth_image", "camera0.label_image", "camera0.X_WC",
           "camera0.point_cloud_C", "camera0.point_cloud_W"]


@pytest.fixture(scope="module")
def settled(demo_path):
    """The demo simulated for 2 s; object poses recorded at 0, 1 and 2 s."""
    scenario = load_scenario(demo_path)
    station = make_station(scenario)
    simulator = Simulator(station.diagram)
    context = simulator.get_mutable_context()
    hold_initial_configuration(station, context)
    plant = station.plant
    poses = {}
    for t in (0.0, 1.0, 2.0):
        simulator.AdvanceTo(t)
        plant_context = plant.GetMyContextFromRoot(context)
        poses[t] = {name: plant.EvalBodyPoseInWorld(plant_context, station.object_body(name))
                    for name in station.objects}
    return station, simulator, poses


def test_diagram_ports_have_stable_names(settled):
    station, _, _ = settled
    diagram = station.diagram
    assert sorted(diagram.GetInputPort(n).get_name() for n in INPUTS) == sorted(INPUTS)
    for name in OUTPUTS:
        assert diagram.HasOutputPort(name), name
    assert diagram.GetInputPort("arm.desired_state").size() == 14
    assert diagram.GetInputPort("hand.width").size() == 1
    assert diagram.GetOutputPort("arm.state").size() == 14
    assert station.plant.num_positions() == 9 + 7 * len(station.objects)
    assert set(station.objects) == {o.name for o in station.scenario.objects}


def test_arm_holds_its_initial_configuration(settled):
    station, simulator, _ = settled
    q = station.diagram.GetOutputPort("arm.state").Eval(simulator.get_context())
    np.testing.assert_allclose(q[:7], station.scenario.robot.initial_positions, atol=2e-3)
    np.testing.assert_allclose(q[7:], 0.0, atol=1e-2)
    width = station.diagram.GetOutputPort("hand.state").Eval(simulator.get_context())[0]
    assert width == pytest.approx(station.scenario.robot.initial_hand_width, abs=1e-3)


def test_objects_rest_on_the_table(settled):
    station, simulator, poses = settled
    top = station.scenario.table.top_z
    for name in station.objects:
        moved_after_settling = np.linalg.norm(poses[2.0][name].translation() - poses[1.0][name].translation())
        moved_overall = np.linalg.norm(poses[2.0][name].translation() - poses[0.0][name].translation())
        assert moved_after_settling < 0.01, (name, moved_after_settling)
        assert moved_overall < 0.01, (name, moved_overall)
        # Object frames sit at the bottom centre of each object's resting pose.
        assert poses[2.0][name].translation()[2] > top - 0.005, name
        # Still upright: the body z axis within 10 degrees of world z.
        assert poses[2.0][name].rotation().matrix()[2, 2] > np.cos(np.radians(10)), name
    query = station.diagram.GetOutputPort("query_object").Eval(simulator.get_context())
    depths = [pair.depth for pair in query.ComputePointPairPenetration()]
    assert depths, "objects rest on the table, so there are contacts"
    assert max(depths) < 0.005


def test_depth_inside_configured_range(settled):
    station, simulator, _ = settled
    config = station.scenario.cameras[0].config
    depth = station.diagram.GetOutputPort("camera0.depth_image").Eval(simulator.get_context()).data[:, :, 0]
    assert depth.shape == (config.height, config.width)
    valid = np.isfinite(depth) & (depth > 0)
    assert valid.mean() > 0.8  # the table fills most of the view
    assert depth[valid].min() >= config.z_near and depth[valid].max() <= config.z_far
    # The camera is about 0.96 m from the target point at the image centre.
    assert 0.8 < depth[config.height // 2, config.width // 2] < 1.1


def test_every_visible_object_has_its_own_label(settled):
    station, simulator, _ = settled
    context = simulator.get_context()
    labels = station.diagram.GetOutputPort("camera0.label_image").Eval(context).data[:, :, 0]
    plant = station.plant
    inspector = station.diagram.GetOutputPort("query_object").Eval(context).inspector()
    object_labels = {}
    for name in station.objects:
        body = station.object_body(name)
        ids = plant.GetVisualGeometriesForBody(body)
        found = {int(inspector.GetPerceptionProperties(g).GetProperty("label", "id")) for g in ids}
        assert len(found) == 1, name
        object_labels[name] = int(found.pop())
    assert len(set(object_labels.values())) == len(object_labels)  # one label per object
    for name, label in object_labels.items():
        assert (labels == label).sum() > 200, f"{name} (label {label}) is not visible to camera0"
    # Nothing else shares an object's label.
    others = set(np.unique(labels)) - set(object_labels.values())
    assert int(RenderLabel.kDontCare) not in object_labels.values()
    assert others  # table, bin, robot or background


def test_point_clouds_agree_in_camera_and_world_frames(settled):
    station, simulator, _ = settled
    context = simulator.get_context()
    diagram = station.diagram
    X_WC = diagram.GetOutputPort("camera0.X_WC").Eval(context)
    p_C = diagram.GetOutputPort("camera0.point_cloud_C").Eval(context).xyzs()
    p_W = diagram.GetOutputPort("camera0.point_cloud_W").Eval(context).xyzs()
    valid = np.isfinite(p_C).all(axis=0)
    assert valid.sum() > 0.8 * p_C.shape[1]
    np.testing.assert_allclose(X_WC.multiply(p_C[:, valid]), p_W[:, valid], atol=1e-5)
    # Table points lie at the table height in the world frame.
    assert np.median(p_W[2, valid]) == pytest.approx(station.scenario.table.top_z, abs=0.03)
    cam = station.scenario.cameras[0].look_at
    np.testing.assert_allclose(X_WC.translation(), cam.eye, atol=1e-9)


def test_depth_noise_is_seeded_and_bounded(demo_path):
    scenario = load_scenario(demo_path)
    scenario.objects = []
    noisy = make_station(scenario)
    scenario_clean = load_scenario(demo_path)
    scenario_clean.objects = []
    scenario_clean.cameras[0].depth_noise.sigma = 0.0
    clean = make_station(scenario_clean)
    images = []
    for station in (noisy, noisy, clean):
        context = station.diagram.CreateDefaultContext()
        hold_initial_configuration(station, context)
        images.append(station.diagram.GetOutputPort("camera0.depth_image").Eval(context).data[:, :, 0].copy())
    valid = np.isfinite(images[2]) & (images[2] > 0)
    diff = images[0][valid] - images[2][valid]
    # Same seed, same time: same noise (VTK's rasteriser itself differs by < 1 um between contexts).
    np.testing.assert_allclose(images[0], images[1], atol=1e-5)
    assert np.abs(diff).max() <= scenario.cameras[0].depth_noise.clip + 1e-6
    assert diff.std() == pytest.approx(scenario.cameras[0].depth_noise.sigma, rel=0.1)
