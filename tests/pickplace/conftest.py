"""A rendered demo view shared by the tests of the pick stages (perception, generator, filter, planner,
sequencer), each run alone on these fixed inputs: no robot is simulated."""
from dataclasses import dataclass

import pytest

from pickplace.perception import Observation, segment_cloud, target_segments
from pickplace.planning_scene import PlanningScene, make_planning_scene
from pickplace.scenario import Scenario, load_scenario
from pickplace.simulation import hold_initial_configuration
from pickplace.station import make_station


@dataclass
class DemoView:
    scenario: Scenario
    ports: dict  # the station's outputs at the initial configuration
    labels: dict[str, int]  # object name -> label value
    scene: PlanningScene

    def observation(self, relabel: dict[str, int] | None = None) -> Observation:
        """The camera's segmented cloud; ``relabel``: label values to use instead of the objects' own."""
        names = list(self.labels)
        labels = [(relabel or {}).get(n, self.labels[n]) for n in names]
        p = self.ports
        return segment_cloud(p["camera0.point_cloud_C"], p["camera0.label_image"], p["camera0.X_WC"], names, labels)

    def segments(self, target: str):
        return target_segments(self.observation(), target)


@pytest.fixture(scope="session")
def demo_view(demo_path) -> DemoView:
    """The demo's camera outputs and robot state, evaluated once."""
    scenario = load_scenario(demo_path)
    station = make_station(scenario)
    context = station.diagram.CreateDefaultContext()
    hold_initial_configuration(station, context)
    d = station.diagram
    ports = {name: d.GetOutputPort(name).Eval(context) for name in
             ("arm.state", "hand.state", "camera0.point_cloud_C", "camera0.label_image", "camera0.X_WC")}
    labels = {n: int(station.object_body(n).index()) for n in station.objects}
    return DemoView(scenario, ports, labels, make_planning_scene(scenario))
