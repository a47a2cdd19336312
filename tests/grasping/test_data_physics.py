"""Drake physics check: a centred grasp across a light box holds through the pulls, firmly; a grasp beside
the box closes on nothing and fails."""

import numpy as np
import pytest
import trimesh

from grasping import gripper
from grasping.data import physics
from grasping.data.objects import ProceduralObject


def _box():
    mesh = trimesh.creation.box((0.04, 0.06, 0.06))
    mesh.apply_translation([0, 0, 0.03])
    return ProceduralObject("test-box", "box", 1, [mesh])


def _top_down(centre):
    a = np.array([0.0, 0.0, -1.0])
    y = np.array([1.0, 0.0, 0.0])
    X = np.eye(4)
    X[:3, :3] = np.column_stack([np.cross(y, a), y, a])
    X[:3, 3] = np.asarray(centre) - gripper.BASELINE_DEPTH * a
    return X


@pytest.fixture(scope="module")
def rig():
    return physics.build_rig(_box())


def test_centred_grasp_holds(rig):
    result = physics.simulate_grasp(rig, _top_down([0, 0, 0.045]), float(gripper.opening_for_width(0.04)))
    assert result["held"] and result["firm"] and result["displacement"] < 0.005
    assert 0.03 < result["final_opening"] < 0.041


def test_held_is_in_the_gripper_and_firm_is_also_still(rig, monkeypatch):
    """Held asks only that the object touches both fingers after the pulls (the paper's criterion); firm
    also bounds how far it moved: with a bound below the few micrometres this grasp yields, it is held and
    not firm."""
    monkeypatch.setattr(physics, "HOLD_TOLERANCE", 1e-9)
    result = physics.simulate_grasp(rig, _top_down([0, 0, 0.045]), float(gripper.opening_for_width(0.04)))
    assert result["held"] and not result["firm"] and result["displacement"] > 1e-9


def test_grasp_beside_the_box_fails(rig):
    result = physics.simulate_grasp(rig, _top_down([0, 0.06, 0.045]), float(gripper.opening_for_width(0.04)))
    assert not result["held"] and not result["firm"]
    assert result["displacement"] > 0.1 and result["final_opening"] < 0.001  # pushed away, closed on nothing


def test_agreement_summary():
    recs = [{"object": "a", "label": True, "held": True, "seconds_per_grasp": 1.0},
            {"object": "a", "label": False, "held": True, "seconds_per_grasp": 1.0},
            {"object": "b", "label": False, "held": False, "seconds_per_grasp": 2.0}]
    s = physics.summarize_agreement(recs)
    assert s["agreement"] == pytest.approx(2 / 3) and s["held_given_positive"] == 1.0
    assert s["held_given_negative"] == 0.5 and s["n_objects"] == 2
    assert s["firm_given_positive"] is None  # records without the firm outcome
    for r, firm in zip(recs, (False, True, False)):
        r["firm"] = firm
    assert physics.summarize_agreement(recs)["firm_given_positive"] == 0.0
