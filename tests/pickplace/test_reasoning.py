"""Meshcat shows each attempt's reasoning: the cloud, the best candidates, the chosen grasp and the hand's path."""
import numpy as np
import pytest
from pydrake.geometry import Meshcat, MeshcatParams

from grasping.types import GraspSet
from pickplace.reasoning import Decision, ReasoningConfig, ReasoningDrawer, make_observer
from pickplace.scenario import ScenarioError, load_scenario


@pytest.fixture(scope="module")
def meshcat():
    return Meshcat(MeshcatParams(host="localhost", port=None))


def _decision(time=1.5) -> Decision:
    rng = np.random.default_rng(0)
    points = rng.uniform([0.4, -0.1, 0.0], [0.6, 0.1, 0.1], (500, 3))
    segments = np.where(points[:, 0] > 0.5, 0, -1)
    X = np.tile(np.eye(4), (3, 1, 1))
    X[:, :3, 3] = [[0.55, 0.0, 0.2], [0.55, 0.05, 0.2], [0.5, 0.0, 0.2]]
    grasps = GraspSet(X, [0.03, 0.04, 0.05], [0.9, 0.5, 0.1], X[:, :3, 3], [0, 0, 0], "W")
    path = np.linspace([0.3, 0.0, 0.5], [0.55, 0.0, 0.2], 5)
    return Decision(time=time, points_W=points, segments=segments, grasps_W=grasps, X_WG=X[0], opening=0.04,
                    approach_W=path, carry_W=path[::-1])


def test_each_picture_is_drawn_when_switched_on(meshcat):
    ReasoningDrawer(meshcat, ReasoningConfig(), "all")(_decision())
    for part in ("cloud", "candidates/000", "candidates/002", "chosen/000", "path/approach", "path/carry"):
        assert meshcat.HasPath(f"/reasoning/all/{part}"), part
    assert not meshcat.HasPath("/reasoning/all/candidates/003")  # three grasps, three outlines
    ReasoningDrawer(meshcat, ReasoningConfig(cloud=False, candidates=1, path=False), "some")(_decision())
    assert meshcat.HasPath("/reasoning/some/candidates/000") and meshcat.HasPath("/reasoning/some/chosen/000")
    for part in ("cloud", "candidates/001", "path"):
        assert not meshcat.HasPath(f"/reasoning/some/{part}"), part
    # a decision without a plan (no grasp was feasible): the cloud and the candidates only
    d = _decision()
    d.X_WG, d.approach_W, d.carry_W = None, None, None
    ReasoningDrawer(meshcat, ReasoningConfig(), "unplanned")(d)
    assert meshcat.HasPath("/reasoning/unplanned/candidates/000")
    assert not meshcat.HasPath("/reasoning/unplanned/chosen") and not meshcat.HasPath("/reasoning/unplanned/path")


def test_nothing_is_made_when_nothing_is_shown(meshcat):
    assert make_observer(None, ReasoningConfig(), "x") is None
    assert make_observer(meshcat, ReasoningConfig(cloud=False, candidates=0, chosen=False, path=False), "x") is None
    assert isinstance(make_observer(meshcat, ReasoningConfig(), "x"), ReasoningDrawer)


def test_a_recording_shows_the_decision_from_its_time_to_the_attempts_end(playback_commands):
    meshcat = Meshcat(MeshcatParams(host="localhost", port=None))
    meshcat.StartRecording(frames_per_second=10.0, set_visualizations_while_recording=False)
    drawer = ReasoningDrawer(meshcat, ReasoningConfig(), "smoke_can_1")
    drawer(_decision(time=1.5))
    drawer.hide(4.0)
    meshcat.StopRecording()
    meshcat.PublishRecording()
    commands = playback_commands(meshcat.StaticHtml())
    tracks = {a["path"]: a["clip"]["tracks"] for c in commands if c["type"] == "set_animation"
              for a in c["animations"]}
    keys = next(t["keys"] for t in tracks["/reasoning/smoke_can_1"] if t["name"] == ".visible")
    assert keys == [{"time": 0, "value": False}, {"time": 15, "value": True}, {"time": 40, "value": False}]


def test_scenario_switches_and_checks_the_pictures(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text("reasoning: {candidates: 5, path: false}\n")
    c = load_scenario(path).reasoning
    assert (c.cloud, c.candidates, c.chosen, c.path) == (True, 5, True, False)
    path.write_text("reasoning: {candidates: -1}\n")
    with pytest.raises(ScenarioError, match=r"reasoning.candidates: expected >= 0 and <= 200, got -1"):
        load_scenario(path)
