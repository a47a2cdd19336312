"""Turns a Scenario into one Drake diagram: the simulated pick-and-place station.

Contents: a discrete MultibodyPlant (SAP) + SceneGraph with the Franka Panda arm
and hand, a box table, an open bin and the scenario's objects; joint-level arm
control (PD actuators with exact gravity compensation) tracking desired joint
positions and velocities; a force-limited, position-controlled parallel hand;
one RgbdSensor per camera (RenderEngineVtk, headless) with colour, depth and
label images and point clouds in the camera and world frames; Meshcat.

Exported ports (stable names; `<cam>` is the camera's `config.name`):
  inputs   arm.desired_state   [q_d (7) rad, v_d (7) rad/s]
           hand.width          desired distance between the finger pads [m]
  outputs  arm.state           [q (7), v (7)]
           hand.state          [width (m), width rate (m/s)]
           plant.state, body_poses, query_object, contact_results
           <cam>.rgb_image, <cam>.depth_image (32F, m), <cam>.label_image,
           <cam>.X_WC (RigidTransform of the depth camera C in world W),
           <cam>.point_cloud_C, <cam>.point_cloud_W (PointCloud with XYZ + RGB)
"""
from __future__ import annotations

import functools
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    CollisionFilterDeclaration,
    MakeRenderEngineVtk,
    Meshcat,
    MeshcatParams,
    RenderEngineVtkParams,
    SceneGraph,
)
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlant
from pydrake.multibody.tree import JointActuatorIndex, ModelInstanceIndex, PdControllerGains
from pydrake.perception import BaseField, DepthImageToPointCloud
from pydrake.systems.framework import BasicVector, Diagram, DiagramBuilder, LeafSystem
from pydrake.lcm import DrakeLcm
from pydrake.systems.sensors import ImageDepth32F, PixelType, RgbdSensor
from pydrake.visualization import ApplyVisualizationConfig

from pickplace.objects import MODELS_DIR, resolve_object_model
from pickplace.scenario import BinConfig, RgbdCameraConfig, Scenario, TableConfig, look_at

ARM_JOINTS = [f"panda_joint{i}" for i in range(1, 8)]
FINGER_JOINTS = ["panda_finger_joint1", "panda_finger_joint2"]
MAX_HAND_WIDTH = 0.08  # [m] between the finger pads


def add_model_packages(parser: Parser) -> None:
    """Resolves package://drake_models/... to the vendored copy in models/ (nothing is downloaded)."""
    package_map = parser.package_map()
    if package_map.Contains("drake_models"):
        package_map.Remove("drake_models")
    package_map.Add("drake_models", str(MODELS_DIR))


@dataclass
class Station:
    """The built diagram and handles into it."""
    diagram: Diagram
    plant: MultibodyPlant
    scene_graph: SceneGraph
    scenario: Scenario
    robot: ModelInstanceIndex
    objects: dict[str, ModelInstanceIndex] = field(default_factory=dict)
    camera_names: list[str] = field(default_factory=list)
    meshcat: Meshcat | None = None

    def object_body(self, name: str):
        """The (single) rigid body of object `name`."""
        return self.plant.get_body(self.plant.GetBodyIndices(self.objects[name])[0])

    def default_arm_command(self) -> np.ndarray:
        """arm.desired_state that holds the scenario's initial configuration."""
        return np.concatenate([self.scenario.robot.initial_positions, np.zeros(7)])


# ----------------------------------------------------------------------------------------------
# Small systems that adapt the plant's ports to the station's.


class PandaCommandMux(LeafSystem):
    """(arm desired state, hand width) -> the Panda instance's PD desired state [q_d (9), v_d (9)]."""

    def __init__(self):
        super().__init__()
        self.DeclareVectorInputPort("arm.desired_state", 14)
        self.DeclareVectorInputPort("hand.width", 1)
        self.DeclareVectorOutputPort("desired_state", 18, self._calc)

    def _calc(self, context, output: BasicVector):
        arm = self.get_input_port(0).Eval(context)
        finger = 0.5 * np.clip(self.get_input_port(1).Eval(context)[0], 0.0, MAX_HAND_WIDTH)
        output.SetFromVector(np.concatenate([arm[:7], [finger, finger], arm[7:], [0.0, 0.0]]))


class PandaStateSplitter(LeafSystem):
    """Panda instance state [q (9), v (9)] -> arm.state [q (7), v (7)] and hand.state [width, rate]."""

    def __init__(self):
        super().__init__()
        self.DeclareVectorInputPort("panda_state", 18)
        self.DeclareVectorOutputPort("arm.state", 14, self._calc_arm)
        self.DeclareVectorOutputPort("hand.state", 2, self._calc_hand)

    def _calc_arm(self, context, output: BasicVector):
        x = self.get_input_port(0).Eval(context)
        output.SetFromVector(np.concatenate([x[:7], x[9:16]]))

    def _calc_hand(self, context, output: BasicVector):
        x = self.get_input_port(0).Eval(context)
        output.SetFromVector([x[7] + x[8], x[16] + x[17]])


class DepthNoise(LeafSystem):
    """Adds N(0, sigma^2) noise clipped at +-clip [m] to valid depth pixels; seeded by (seed, time since
    `time_origin`), so the same image at the same time gives the same noise."""

    def __init__(self, width: int, height: int, sigma: float, clip: float, seed: int, time_origin: float = 0.0):
        super().__init__()
        self._sigma, self._clip, self._seed, self._origin = sigma, clip, seed, time_origin
        self.DeclareAbstractInputPort("depth_image", AbstractValue.Make(ImageDepth32F(width, height)))
        self.DeclareAbstractOutputPort("depth_image", lambda: AbstractValue.Make(ImageDepth32F(width, height)),
                                       self._calc)

    def _calc(self, context, output):
        depth = self.get_input_port(0).Eval(context).data[:, :, 0]
        rng = np.random.default_rng([self._seed, int(round((context.get_time() - self._origin) * 1e6))])
        noise = np.clip(rng.normal(0.0, self._sigma, depth.shape), -self._clip, self._clip)
        valid = np.isfinite(depth) & (depth > 0)
        out = output.get_mutable_value()
        out.mutable_data[:, :, 0] = np.where(valid, depth + noise, depth).astype(np.float32)


class CameraPose(LeafSystem):
    """Sensor body pose X_WB -> depth camera pose X_WC = X_WB X_BC."""

    def __init__(self, X_BC: RigidTransform):
        super().__init__()
        self._X_BC = X_BC
        self.DeclareAbstractInputPort("X_WB", AbstractValue.Make(RigidTransform()))
        self.DeclareAbstractOutputPort("X_WC", lambda: AbstractValue.Make(RigidTransform()), self._calc)

    def _calc(self, context, output):
        output.set_value(self.get_input_port(0).Eval(context) @ self._X_BC)


# ----------------------------------------------------------------------------------------------
# Static scenery.


def _proximity(friction: float) -> str:
    """Rigid point contact for table and bin: hydroelastic contact of many resting object pieces
    against them cost ~3x in simulation speed (measured on the demo); the finger pads stay
    compliant-hydroelastic against the objects' rigid-hydroelastic pieces."""
    return f"""<drake:proximity_properties>
          <drake:mu_dynamic>{friction:g}</drake:mu_dynamic>
          <drake:mu_static>{friction * 1.1:g}</drake:mu_static>
        </drake:proximity_properties>"""


def _box_link_elements(name: str, center, size, friction: float, color) -> str:
    pose = " ".join(f"{v:.6g}" for v in center) + " 0 0 0"
    sz = " ".join(f"{v:.6g}" for v in size)
    rgba = " ".join(f"{v:.3g}" for v in color)
    return f"""
      <visual name="{name}_visual"><pose>{pose}</pose>
        <geometry><box><size>{sz}</size></box></geometry>
        <material><diffuse>{rgba}</diffuse></material></visual>
      <collision name="{name}"><pose>{pose}</pose>
        <geometry><box><size>{sz}</size></box></geometry>
        {_proximity(friction)}
      </collision>"""


def table_box(table: TableConfig) -> tuple[list[float], list[float]]:
    """(centre in world, size) of the table box [m]: its top face is at z = table.top_z."""
    x, y, t = table.size
    return [table.center_xy[0], table.center_xy[1], table.top_z - t / 2], [x, y, t]


def bin_parts(bin_config: BinConfig) -> list[tuple[str, list[float], list[float]]]:
    """(name, centre in the bin frame, size) of the bin's floor and four walls [m]; the bin frame's
    origin is at the centre of the floor's bottom face."""
    ix, iy, h = bin_config.inner_size
    w = bin_config.wall_thickness
    return [("floor", [0, 0, w / 2], [ix + 2 * w, iy + 2 * w, w]),
            ("wall_px", [(ix + w) / 2, 0, h / 2 + w / 2], [w, iy + 2 * w, h + w]),
            ("wall_nx", [-(ix + w) / 2, 0, h / 2 + w / 2], [w, iy + 2 * w, h + w]),
            ("wall_py", [0, (iy + w) / 2, h / 2 + w / 2], [ix, w, h + w]),
            ("wall_ny", [0, -(iy + w) / 2, h / 2 + w / 2], [ix, w, h + w])]


def table_sdf(table: TableConfig) -> str:
    """A static box whose top face is at z = table.top_z."""
    center, size = table_box(table)
    return f"""<?xml version="1.0"?>
<sdf version="1.9" xmlns:drake="http://drake.mit.edu"><model name="table"><static>true</static>
  <link name="table">{_box_link_elements("top", center, size, table.friction, table.color)}
  </link></model></sdf>"""


def bin_sdf(bin_config: BinConfig) -> str:
    """A static open box: floor and four walls (`bin_parts`), welded at bin_config.X_WB."""
    elements = "".join(_box_link_elements(n, c, s, bin_config.friction, bin_config.color)
                       for n, c, s in bin_parts(bin_config))
    return f"""<?xml version="1.0"?>
<sdf version="1.9" xmlns:drake="http://drake.mit.edu"><model name="bin">
  <link name="bin">{elements}
  </link></model></sdf>"""


# ----------------------------------------------------------------------------------------------


def load_robot(plant: MultibodyPlant, parser: Parser, scenario: Scenario, X_WB: RigidTransform) -> ModelInstanceIndex:
    """Parses `scenario.robot.model` (a package:// URL or a path relative to the scenario file) as the model
    instance "panda" with its base link B welded to the world at X_WB."""
    model = scenario.robot.model
    if model.startswith("package://"):
        (robot,) = parser.AddModels(url=model)
    else:
        path = Path(model).expanduser()
        (robot,) = parser.AddModels(str(path if path.is_absolute() else scenario.base_dir / path))
    plant.RenameModelInstance(robot, "panda")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("panda_link0", robot), X_WB)
    return robot


def _add_robot(plant: MultibodyPlant, parser: Parser, scenario: Scenario) -> ModelInstanceIndex:
    robot_config = scenario.robot
    robot = load_robot(plant, parser, scenario, robot_config.X_WB.GetDeterministicValue())
    for name, q0, kp, kd in zip(ARM_JOINTS, robot_config.initial_positions, robot_config.arm_kp,
                                robot_config.arm_kd):
        joint = plant.GetJointByName(name, robot)
        joint.set_default_angle(q0)
        plant.get_joint_actuator(_actuator_of(plant, joint)).set_controller_gains(PdControllerGains(p=kp, d=kd))
    for name in FINGER_JOINTS:
        joint = plant.GetJointByName(name, robot)
        joint.set_default_translation(robot_config.initial_hand_width / 2)
        actuator = plant.get_joint_actuator(_actuator_of(plant, joint))
        actuator.set_controller_gains(PdControllerGains(p=robot_config.hand_kp, d=robot_config.hand_kd))
        actuator.set_effort_limit(robot_config.hand_force_limit)
    # The Panda hand's fingers are mechanically coupled: they always open symmetrically.
    plant.AddCouplerConstraint(plant.GetJointByName(FINGER_JOINTS[0], robot),
                               plant.GetJointByName(FINGER_JOINTS[1], robot), 1.0, 0.0)
    # Exact gravity compensation of the arm and hand (a payload is still felt by the controller).
    plant.set_gravity_enabled(robot, False)
    return robot


def _actuator_of(plant: MultibodyPlant, joint):
    for i in range(plant.num_actuators()):  # GetJointActuatorIndices() is empty before Finalize().
        if plant.get_joint_actuator(JointActuatorIndex(i)).joint().index() == joint.index():
            return JointActuatorIndex(i)
    raise ValueError(f"joint {joint.name()} has no actuator")


def _add_camera(builder: DiagramBuilder, plant: MultibodyPlant, scene_graph: SceneGraph,
                camera: RgbdCameraConfig, seed: int, time_origin: float) -> str:
    config = camera.config
    name = config.name
    if not scene_graph.HasRenderer(config.renderer_name):
        scene_graph.AddRenderer(config.renderer_name, MakeRenderEngineVtk(RenderEngineVtkParams()))
    if camera.look_at is not None:
        parent_id, X_PB = scene_graph.world_frame_id(), look_at(camera.look_at.eye, camera.look_at.target)
    else:
        base = config.X_PB.base_frame
        frame = plant.world_frame() if base in (None, "", "world") else plant.GetFrameByName(base)
        parent_id = plant.GetBodyFrameIdOrThrow(frame.body().index())
        X_PB = frame.GetFixedPoseInBodyFrame() @ config.X_PB.GetDeterministicValue()
    color_camera, depth_camera = config.MakeCameras()
    sensor = builder.AddNamedSystem(f"{name}.sensor", RgbdSensor(parent_id, X_PB, color_camera, depth_camera))
    builder.Connect(scene_graph.get_query_output_port(), sensor.query_object_input_port())

    depth_port = sensor.depth_image_32F_output_port()
    if camera.depth_noise.sigma > 0:
        noise = builder.AddNamedSystem(f"{name}.depth_noise", DepthNoise(
            config.width, config.height, camera.depth_noise.sigma, camera.depth_noise.clip, seed, time_origin))
        builder.Connect(depth_port, noise.get_input_port())
        depth_port = noise.get_output_port()
    pose = builder.AddNamedSystem(f"{name}.pose", CameraPose(depth_camera.core().sensor_pose_in_camera_body()))
    builder.Connect(sensor.body_pose_in_world_output_port(), pose.get_input_port())

    info = depth_camera.core().intrinsics()
    fields = BaseField.kXYZs | BaseField.kRGBs
    for frame_name, with_pose in (("C", False), ("W", True)):
        to_cloud = builder.AddNamedSystem(f"{name}.to_point_cloud_{frame_name}", DepthImageToPointCloud(
            info, PixelType.kDepth32F, 1.0, fields))
        builder.Connect(depth_port, to_cloud.depth_image_input_port())
        builder.Connect(sensor.color_image_output_port(), to_cloud.color_image_input_port())
        if with_pose:
            builder.Connect(pose.get_output_port(), to_cloud.camera_pose_input_port())
        builder.ExportOutput(to_cloud.point_cloud_output_port(), f"{name}.point_cloud_{frame_name}")
    builder.ExportOutput(sensor.color_image_output_port(), f"{name}.rgb_image")
    builder.ExportOutput(depth_port, f"{name}.depth_image")
    builder.ExportOutput(sensor.label_image_output_port(), f"{name}.label_image")
    builder.ExportOutput(pose.get_output_port(), f"{name}.X_WC")
    return name


@functools.cache
def _in_process_lcm() -> DrakeLcm:
    """The LCM that the visualisers publish on: in memory, for the life of the process (the publishers keep a
    pointer to it), instead of the default UDP multicast to the local network."""
    return DrakeLcm("memq://")


def local_meshcat() -> Meshcat:
    """A Meshcat server reachable from this machine only (127.0.0.1, the first free port from 7000)."""
    return Meshcat(MeshcatParams(host="localhost"))


def make_station(scenario: Scenario, meshcat: Meshcat | None = None, time_origin: float = 0.0) -> Station:
    """Builds the station diagram for `scenario`; visualises in `meshcat` when given.

    `time_origin` [s] is the simulated time at which this station starts (e.g. one attempt of many
    recorded into one Meshcat animation); the sensor noise depends on the time since then.
    """
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(scenario.plant_config, builder)
    parser = Parser(plant)
    add_model_packages(parser)
    parser.SetAutoRenaming(True)

    robot = _add_robot(plant, parser, scenario)
    parser.AddModelsFromString(table_sdf(scenario.table), "sdf")
    if scenario.bin.enabled:
        (bin_instance,) = parser.AddModelsFromString(bin_sdf(scenario.bin), "sdf")
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("bin", bin_instance),
                         scenario.bin.X_WB.GetDeterministicValue())

    objects: dict[str, ModelInstanceIndex] = {}
    for obj in scenario.objects:
        path = resolve_object_model(obj.model, base_dir=scenario.base_dir, mass_kg=obj.mass_kg)
        instances = parser.AddModels(str(path))
        if len(instances) != 1 or len(plant.GetBodyIndices(instances[0])) != 1:
            raise ValueError(f"object '{obj.name}' ({path}): expected one model with one rigid body, got "
                             f"{len(instances)} model(s)")
        plant.RenameModelInstance(instances[0], obj.name)
        objects[obj.name] = instances[0]
    plant.Finalize()
    for obj in scenario.objects:
        body = plant.get_body(plant.GetBodyIndices(objects[obj.name])[0])
        plant.SetDefaultFloatingBaseBodyPose(body, obj.X_WO.GetDeterministicValue())

    # The arm's own links never collide in simulation (planning checks self-collision separately).
    robot_geometries = plant.CollectRegisteredGeometries([plant.get_body(i) for i in plant.GetBodyIndices(robot)])
    scene_graph.collision_filter_manager().Apply(CollisionFilterDeclaration().ExcludeWithin(robot_geometries))

    mux = builder.AddNamedSystem("panda.command", PandaCommandMux())
    builder.Connect(mux.get_output_port(), plant.get_desired_state_input_port(robot))
    builder.ExportInput(mux.get_input_port(0), "arm.desired_state")
    builder.ExportInput(mux.get_input_port(1), "hand.width")
    splitter = builder.AddNamedSystem("panda.state", PandaStateSplitter())
    builder.Connect(plant.get_state_output_port(robot), splitter.get_input_port())
    builder.ExportOutput(splitter.get_output_port(0), "arm.state")
    builder.ExportOutput(splitter.get_output_port(1), "hand.state")
    builder.ExportOutput(plant.get_state_output_port(), "plant.state")
    builder.ExportOutput(plant.get_body_poses_output_port(), "body_poses")
    builder.ExportOutput(plant.get_contact_results_output_port(), "contact_results")
    builder.ExportOutput(scene_graph.get_query_output_port(), "query_object")

    camera_names = [_add_camera(builder, plant, scene_graph, cam, scenario.random_seed, time_origin)
                    for cam in scenario.cameras]
    if meshcat is not None:
        ApplyVisualizationConfig(scenario.visualization, builder, meshcat=meshcat, lcm=_in_process_lcm())
        meshcat.SetCameraPose(scenario.viewer.eye, scenario.viewer.target)
    diagram = builder.Build()
    diagram.set_name("station")
    return Station(diagram=diagram, plant=plant, scene_graph=scene_graph, scenario=scenario, robot=robot,
                   objects=objects, camera_names=camera_names, meshcat=meshcat)
