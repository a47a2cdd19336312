"""Simulates a station: holds the robot at its initial configuration, advances time with a
progress bar, and optionally records a self-contained Meshcat HTML playback."""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path

from pydrake.geometry import Meshcat
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Context
from tqdm import tqdm

from pickplace.scenario import Scenario
from pickplace.station import Station, local_meshcat, make_station

log = logging.getLogger(__name__)


@dataclass
class SimulationResult:
    station: Station
    simulator: Simulator
    simulated_time: float  # [s]
    wall_time: float  # [s] spent in AdvanceTo, without building
    build_time: float  # [s] to build the diagram and create the context

    @property
    def realtime_factor(self) -> float:
        return self.simulated_time / self.wall_time if self.wall_time > 0 else float("inf")

    @property
    def context(self) -> Context:
        return self.simulator.get_context()


def hold_initial_configuration(station: Station, context: Context) -> None:
    """Fixes the station's command inputs to hold the scenario's initial arm and hand configuration."""
    diagram = station.diagram
    diagram.GetInputPort("arm.desired_state").FixValue(context, station.default_arm_command())
    diagram.GetInputPort("hand.width").FixValue(context, [station.scenario.robot.initial_hand_width])


def write_recording(meshcat: Meshcat, path: Path) -> Path:
    """Writes Meshcat's recorded animation as a self-contained HTML page (opens offline)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    meshcat.StopRecording()
    meshcat.PublishRecording()
    path.write_text(meshcat.StaticHtml())
    return path


def simulate(scenario: Scenario, duration: float | None = None, meshcat: Meshcat | None = None,
             record: Path | None = None, progress: bool = True, step: float = 0.05) -> SimulationResult:
    """Builds the station and simulates `duration` seconds (default: the scenario's).

    With `record`, a Meshcat is created if none is given and the playback is written there.
    """
    duration = scenario.simulation_duration if duration is None else duration
    if duration <= 0:
        raise ValueError(f"duration: expected > 0 s, got {duration}")
    if record is not None and meshcat is None:
        meshcat = local_meshcat()
    t0 = time.perf_counter()
    station = make_station(scenario, meshcat=meshcat)
    simulator = Simulator(station.diagram)
    context = simulator.get_mutable_context()
    hold_initial_configuration(station, context)
    build_time = time.perf_counter() - t0
    if record is not None:
        meshcat.StartRecording(frames_per_second=30.0, set_visualizations_while_recording=False)
    simulator.Initialize()
    t0 = time.perf_counter()
    with tqdm(total=round(duration, 6), unit="sim s", disable=not progress, desc="simulating",
              bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} sim s [{elapsed}<{remaining}]") as bar:
        while context.get_time() < duration - 1e-9:
            target = min(duration, context.get_time() + step)
            simulator.AdvanceTo(target)
            bar.update(target - bar.n)
    wall = time.perf_counter() - t0
    if record is not None:
        write_recording(meshcat, record)
        log.info("wrote Meshcat playback to %s", record)
    return SimulationResult(station=station, simulator=simulator, simulated_time=duration, wall_time=wall,
                            build_time=build_time)
