"""The hand closes on a box placed between its fingers and holds it while the arm lifts it 10 cm."""
import textwrap

import numpy as np
import pytest
from pydrake.math import RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.solvers import Solve
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from pickplace.scenario import PANDA_HOME, PANDA_URDF, ObjectConfig, Scenario, _transform
from pickplace.station import add_model_packages, make_station

BOX = 0.05  # [m] edge
BOX_MASS = 0.3  # [kg]
PAD_CENTRE_G = [0.0, 0.0, 0.1034]  # finger-pad centre in the hand frame G (panda_hand)


def box_sdf(path):
    inertia = BOX_MASS * BOX**2 / 6
    path.write_text(textwrap.dedent(f"""\
        <?xml version="1.0"?>
        <sdf version="1.9" xmlns:drake="http://drake.mit.edu"><model name="box"><link name="box">
          <inertial><pose>0 0 {BOX / 2} 0 0 0</pose><mass>{BOX_MASS}</mass>
            <inertia><ixx>{inertia}</ixx><iyy>{inertia}</iyy><izz>{inertia}</izz>
              <ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia></inertial>
          <visual name="v"><pose>0 0 {BOX / 2} 0 0 0</pose>
            <geometry><box><size>{BOX} {BOX} {BOX}</size></box></geometry></visual>
          <collision name="c"><pose>0 0 {BOX / 2} 0 0 0</pose>
            <geometry><box><size>{BOX} {BOX} {BOX}</size></box></geometry>
            <drake:proximity_properties><drake:rigid_hydroelastic/>
              <drake:mu_dynamic>0.6</drake:mu_dynamic><drake:mu_static>0.7</drake:mu_static>
            </drake:proximity_properties></collision>
        </link></model></sdf>"""))
    return path


def arm_ik(p_WQ, q_seed):
    """Arm joint positions that put the pad centre at p_WQ with the hand pointing down."""
    plant = MultibodyPlant(0.0)
    parser = Parser(plant)
    add_model_packages(parser)
    parser.AddModels(url=PANDA_URDF)
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("panda_link0"))
    plant.Finalize()
    context = plant.CreateDefaultContext()
    ik = InverseKinematics(plant, context)
    hand = plant.GetFrameByName("panda_hand")
    ik.AddPositionConstraint(hand, PAD_CENTRE_G, plant.world_frame(), p_WQ, p_WQ)
    R_WG = RotationMatrix.MakeXRotation(np.pi)  # approach z_G = -z_W, fingers close along world y
    ik.AddOrientationConstraint(hand, RotationMatrix(), plant.world_frame(), R_WG, 1e-3)
    q = ik.q()
    ik.prog().AddBoundingBoxConstraint(0.04, 0.04, q[7:9])
    ik.prog().AddQuadraticErrorCost(np.eye(7), q_seed, q[:7])
    result = Solve(ik.prog(), np.concatenate([q_seed, [0.04, 0.04]]))
    assert result.is_success()
    return result.GetSolution(q)[:7]


@pytest.fixture(scope="module")
def grasp_run(tmp_path_factory):
    box_centre = np.array([0.5, 0.0, BOX / 2])
    q_grasp = arm_ik(box_centre, np.array(PANDA_HOME))
    q_lift = arm_ik(box_centre + [0, 0, 0.10], q_grasp)
    scenario = Scenario()
    scenario.bin.enabled = False
    scenario.robot.initial_positions = list(q_grasp)
    scenario.objects = [ObjectConfig(name="box", model=str(box_sdf(tmp_path_factory.mktemp("box") / "box.sdf")),
                                     X_WO=_transform([0.5, 0.0, 0.0005]))]
    station = make_station(scenario)

    # 0-0.5 s open; 0.5-1.2 s close; 1.5-3.0 s lift 10 cm; hold to 3.5 s.
    builder = DiagramBuilder()
    builder.AddSystem(station.diagram)
    times = [0.0, 1.5, 3.0, 3.5]
    arm = PiecewisePolynomial.CubicWithContinuousSecondDerivatives(
        times, np.column_stack([q_grasp, q_grasp, q_lift, q_lift]), np.zeros(7), np.zeros(7))
    arm_source = builder.AddSystem(TrajectorySource(arm, output_derivative_order=1))
    hand = PiecewisePolynomial.FirstOrderHold([0.0, 0.5, 1.2, 3.5], [[0.08, 0.08, 0.0, 0.0]])
    hand_source = builder.AddSystem(TrajectorySource(hand))
    builder.Connect(arm_source.get_output_port(), station.diagram.GetInputPort("arm.desired_state"))
    builder.Connect(hand_source.get_output_port(), station.diagram.GetInputPort("hand.width"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant = station.plant
    body = station.object_body("box")
    record = {}
    for t in (1.4, 3.5):
        simulator.AdvanceTo(t)
        station_context = station.diagram.GetMyContextFromRoot(context)
        record[t] = (plant.EvalBodyPoseInWorld(plant.GetMyContextFromRoot(context), body),
                     station.diagram.GetOutputPort("hand.state").Eval(station_context).copy())
    return record


def test_hand_closes_on_the_box(grasp_run):
    X_WO, hand = grasp_run[1.4]
    assert hand[0] == pytest.approx(BOX, abs=0.003)  # pads squeeze the 5 cm box (soft pads compress a little)
    assert X_WO.translation()[2] == pytest.approx(0.0, abs=0.003)  # still on the table before the lift


def test_box_is_held_through_a_10cm_lift(grasp_run):
    X_before, _ = grasp_run[1.4]
    X_after, hand = grasp_run[3.5]
    rise = X_after.translation()[2] - X_before.translation()[2]
    assert rise == pytest.approx(0.10, abs=0.01)
    assert hand[0] == pytest.approx(BOX, abs=0.003)  # still between the pads, not dropped
    # The box barely slipped or tilted in the hand.
    assert np.linalg.norm(X_after.translation()[:2] - X_before.translation()[:2]) < 0.01
    assert X_after.rotation().matrix()[2, 2] > np.cos(np.radians(10))
