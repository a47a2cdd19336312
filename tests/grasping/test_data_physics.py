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


# A grasp of the 20 g scissors scan (the real-object test split's clutter, 2026-12-24) at which SAP's 2 ms step
# turns the state non-finite; at 1 ms it simulates and the scissors slip out.
SCISSORS_X_OG = np.array([[-0.8839334330356902, -0.4593305990699244, 0.08761898606925106, -0.0015691803076197386],
                          [-0.46748456222526175, 0.8724266963689992, -0.142582760331429, -0.005542750245354673],
                          [-0.010948517835519311, -0.1669941921766702, -0.9858970888163057, 0.12294887936857984],
                          [0.0, 0.0, 0.0, 1.0]])
SCISSORS_OPENING = 0.0669043876463145


def test_a_diverging_simulation_runs_again_at_a_finer_step(tmp_path):
    from grasping.data import real
    from grasping.data.objects import import_mesh

    import_mesh(real.OBJECTS_DIR / "scissors" / "visual.obj", real.mesh_dir(tmp_path), name="scissors")
    oid = f"{real.MESH_PREFIX}-scissors"
    with pytest.raises(RuntimeError, match="non-finite"):
        physics.simulate_grasp(physics._rig_for(oid, str(tmp_path)), SCISSORS_X_OG, SCISSORS_OPENING)
    result = physics.simulate_stable(oid, SCISSORS_X_OG, SCISSORS_OPENING, tmp_path)
    assert result["time_step"] == physics.TIME_STEP / 2 and not result["diverged"]
    assert not result["held"] and np.isfinite(result["displacement"]) and result["displacement"] > 0.05
