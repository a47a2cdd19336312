"""The experiment's nine scenes: the study's design (9 scenes, 51 targets, ~23 objects) and physics."""
import csv

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from pickplace.scenario import load_scenario
from pickplace.simulation import hold_initial_configuration
from pickplace.station import make_station

SCENES = [f"scene_{i:02d}.yaml" for i in range(1, 10)]


@pytest.fixture(scope="module")
def scenes(repo):
    return {name: load_scenario(repo / "scenarios" / name) for name in SCENES}


def test_study_design(scenes, repo):
    counts = [len(s.objects) for s in scenes.values()]
    assert sum(counts) == 51 and all(4 <= c <= 9 for c in counts)
    distinct = {o.model for s in scenes.values() for o in s.objects}
    assert 20 <= len(distinct) <= 26
    for name, s in scenes.items():
        assert sorted(s.targets) == sorted(o.name for o in s.objects), name  # every object is a target
        assert len(s.cameras) == 1
    rows = list(csv.DictReader(open(repo / "scenarios" / "scenes.csv")))
    assert [(r["scene"] + ".yaml", r["target"]) for r in rows] == \
        [(name, t) for name, s in scenes.items() for t in s.targets]
    visible = np.array([float(r["visible_fraction"]) for r in rows])
    assert visible.min() >= 0.2
    assert 0.3 <= (visible < 0.95).mean() <= 0.7  # about half of the targets are partly occluded


@pytest.mark.parametrize("name", SCENES)
def test_scene_settles(scenes, name):
    station = make_station(scenes[name])
    simulator = Simulator(station.diagram)
    context = simulator.get_mutable_context()
    hold_initial_configuration(station, context)
    plant = station.plant
    plant_context = plant.GetMyContextFromRoot(context)
    start = {n: plant.EvalBodyPoseInWorld(plant_context, station.object_body(n)).translation() for n in station.objects}
    simulator.AdvanceTo(1.0)
    for n, p0 in start.items():
        X = plant.EvalBodyPoseInWorld(plant_context, station.object_body(n))
        assert np.linalg.norm(X.translation() - p0) < 0.005, n
        assert X.translation()[2] > -0.005, n
