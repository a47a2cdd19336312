import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.perception import PointCloud
from pydrake.systems.framework import DiagramBuilder

from grasping.antipodal import AntipodalGenerator
from grasping.contact_graspnet.inference import ContactGraspNetGenerator
from grasping.contact_graspnet.model import ContactGraspNet
from grasping.system import GraspGeneratorSystem
from grasping.types import GraspSet


class CountingGenerator:
    """Returns one fixed grasp in C per call and records its inputs."""

    def __init__(self):
        self.calls = []

    def predict(self, points_C, segments=None, seed=0, **options):
        self.calls.append((points_C.copy(), None if segments is None else segments.copy(), seed, options))
        X = np.eye(4)
        X[:3, 3] = [0.0, 0.0, 1.0]
        return GraspSet(X[None], [0.03], [0.9], [[0.0, 0.01, 1.0]], [7], "C")


def _cloud(points_C):
    cloud = PointCloud(len(points_C))
    cloud.mutable_xyzs()[:] = points_C.T
    return cloud


X_WC = RigidTransform(RollPitchYaw(np.pi, 0.0, np.pi / 2), [0.5, 0.0, 1.0])


def test_output_in_world_frame_and_cached_on_inputs():
    gen = CountingGenerator()
    system = GraspGeneratorSystem(gen, seed=5)
    context = system.CreateDefaultContext()
    pts = np.random.default_rng(0).random((50, 3))
    system.GetInputPort("point_cloud").FixValue(context, _cloud(pts))
    system.GetInputPort("X_WC").FixValue(context, X_WC)
    out = system.GetOutputPort("grasps_W").Eval(context)
    assert isinstance(out, GraspSet) and out.frame == "W" and len(out) == 1
    np.testing.assert_allclose(out.X[0, :3, 3], X_WC.multiply([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(out.X[0, :3, :3], X_WC.rotation().matrix())
    np.testing.assert_allclose(out.contacts[0], X_WC.multiply([0.0, 0.01, 1.0]))
    assert out.segment_ids.tolist() == [7]
    points, segments, seed, options = gen.calls[0]
    np.testing.assert_allclose(points, pts.astype(np.float32), rtol=1e-6)
    assert segments is None and seed == 5 and set(options) == {"up_C"}
    np.testing.assert_allclose(options["up_C"], X_WC.rotation().matrix().T @ [0.0, 0.0, 1.0])  # world +z in C
    # cached: evaluating again and advancing time do not rerun the generator
    system.GetOutputPort("grasps_W").Eval(context)
    context.SetTime(3.0)
    system.GetOutputPort("grasps_W").Eval(context)
    assert len(gen.calls) == 1
    # a new input invalidates the cache
    system.GetInputPort("X_WC").FixValue(context, RigidTransform([1.0, 2.0, 3.0]))
    moved = system.GetOutputPort("grasps_W").Eval(context)
    assert len(gen.calls) == 2
    np.testing.assert_allclose(moved.X[0, :3, 3], [1.0, 2.0, 4.0])


def test_segments_port_is_optional_and_passed_through():
    gen = CountingGenerator()
    system = GraspGeneratorSystem(gen, local_regions=True)
    context = system.CreateDefaultContext()
    pts = np.random.default_rng(1).random((20, 3))
    system.GetInputPort("point_cloud").FixValue(context, _cloud(pts))
    system.GetInputPort("X_WC").FixValue(context, RigidTransform())
    system.GetInputPort("segments").FixValue(context, np.arange(20))
    system.GetOutputPort("grasps_W").Eval(context)
    assert gen.calls[-1][1].tolist() == list(range(20)) and gen.calls[-1][3]["local_regions"] is True
    np.testing.assert_allclose(gen.calls[-1][3]["up_C"], [0.0, 0.0, 1.0])
    system.GetInputPort("segments").FixValue(context, np.arange(3))
    with pytest.raises(ValueError, match="'segments' has shape"):
        system.GetOutputPort("grasps_W").Eval(context)


@pytest.mark.parametrize("make", [lambda cfg: ContactGraspNetGenerator(ContactGraspNet(cfg), score_threshold=0.0,
                                                                     fallback_threshold=0.0),
                                  lambda cfg: AntipodalGenerator(n_samples=32)])
def test_real_generators_in_a_diagram(make, small_config, scene_cloud):
    builder = DiagramBuilder()
    system = builder.AddSystem(GraspGeneratorSystem(make(small_config())))
    builder.ExportInput(system.GetInputPort("point_cloud"), "cloud")
    builder.ExportInput(system.GetInputPort("X_WC"), "X_WC")
    builder.ExportInput(system.GetInputPort("segments"), "segments")
    builder.ExportOutput(system.GetOutputPort("grasps_W"), "grasps_W")
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    pts = scene_cloud.points_C.copy()
    pts[::50] = np.nan                                    # missing depth, as Drake clouds have
    diagram.GetInputPort("cloud").FixValue(context, _cloud(pts))
    X = RigidTransform(scene_cloud.X_WC)
    diagram.GetInputPort("X_WC").FixValue(context, X)
    segs = np.where(scene_cloud.segments == 0, -1, scene_cloud.segments)
    diagram.GetInputPort("segments").FixValue(context, segs)
    grasps = diagram.GetOutputPort("grasps_W").Eval(context)
    assert grasps.frame == "W" and len(grasps) > 0
    assert set(grasps.segment_ids) <= {1, 2, 3, 4, 5}
    # contacts are scene points, expressed in W: above the table, inside the scene
    assert np.all(grasps.contacts[:, 2] > -0.01) and np.all(np.abs(grasps.contacts[:, :2]) < 0.6)
