"""Analytic grasp annotation: positives are antipodal (friction cone), collision-free with the simulator's
hand boxes, with contacts from the finger-pad rays; the cache round-trips."""

import numpy as np
import pytest
import trimesh

from grasping import gripper
from grasping.data import annotate as A
from grasping.data.objects import ProceduralObject, make_object


def _box_object(size=(0.04, 0.12, 0.08)):
    mesh = trimesh.creation.box(size)
    mesh.apply_translation([0, 0, size[2] / 2])
    return ProceduralObject("test-box", "box", 123, [mesh])


def _top_down(centre, angle=0.0, width=0.04):
    """Hand above ``centre`` approaching along -z, closing along the direction at ``angle`` in the xy plane."""
    a = np.array([0.0, 0.0, -1.0])
    y = np.array([np.cos(angle), np.sin(angle), 0.0])
    X = np.eye(4)
    X[:3, :3] = np.column_stack([np.cross(y, a), y, a])
    X[:3, 3] = np.asarray(centre) - gripper.BASELINE_DEPTH * a
    return X, float(gripper.opening_for_width(width))


def test_hand_collision_matches_the_gripper_boxes():
    obj = make_object("train", 3)
    q = A.MeshQuery.from_object(obj)
    X, op = A.sample_candidates(q, np.random.default_rng(0), 150, 4, mesh=obj.mesh)
    fast = A.hand_collision(q.surface_points, X, op)
    slow = [gripper.points_in_hand((q.surface_points - x[:3, 3]) @ x[:3, :3], o).any() for x, o in zip(X, op)]
    assert np.array_equal(fast, slow) and 0 < fast.sum() < len(fast)


def test_hand_made_grasps_on_a_box():
    obj = _box_object()
    q = A.MeshQuery.from_object(obj)
    good, op = _top_down([0, 0, 0.07], 0.0)            # across the 4 cm side, pads 1 cm below the top
    long_way, op2 = _top_down([0, 0, 0.07], np.pi / 2, 0.075)  # across the 12 cm side: does not fit
    deep, op3 = _top_down([0, 0, 0.02], 0.0)           # palm inside the box
    tilted, op4 = _top_down([0, 0, 0.07], np.radians(40))  # closing line 40 deg off the face normal
    lab = A.label_poses(q, np.array([good, long_way, deep, tilted]), np.array([op, op2, op3, op4]))
    assert lab["positive"].tolist() == [True, False, False, False]
    assert not lab["contacts_ok"][1] and lab["contacts_ok"][0]
    assert lab["friction_ok"][2] and not lab["collision_free"][2]
    assert not lab["friction_ok"][3]
    assert abs(lab["widths"][0] - 0.04) < 1e-6
    assert np.allclose(lab["contacts"][0], [[0.02, 0, 0.07], [-0.02, 0, 0.07]], atol=1e-9)


@pytest.fixture(scope="module")
def box_annotation():
    return A.annotate_object(_box_object(), n_samples=400, n_approach=6)


def test_box_positives_are_antipodal_and_collision_free(box_annotation):
    ann = box_annotation.positives()
    assert len(ann) > 100
    half = np.array([0.02, 0.06, 0.04])
    rng = np.random.default_rng(1)
    dense, _ = trimesh.sample.sample_surface(_box_object().mesh, 20000, seed=5)
    for i in rng.choice(len(ann), 60, replace=False):
        X, c = ann.X[i].astype(float), ann.contacts[i].astype(float)
        y = X[:3, 1]
        for k, contact in enumerate(c):
            local = contact - [0, 0, 0.04]
            face = int(np.argmax(np.abs(local) / half))
            assert abs(abs(local[face]) - half[face]) < 1e-5, "contact on the surface"
            normal = np.zeros(3)
            normal[face] = np.sign(local[face])
            closing = -y if k == 0 else y
            assert -normal @ closing >= np.cos(np.arctan(A.FRICTION)) - 1e-6, "inside the friction cone"
        assert abs(np.linalg.norm(c[0] - c[1]) - ann.widths[i]) < 1e-5
        assert abs(ann.openings[i] - gripper.opening_for_width(ann.widths[i])) < 1e-6
        local = (dense - X[:3, 3]) @ X[:3, :3]
        assert not gripper.points_in_hand(local, float(ann.openings[i]), margin=-0.001).any()


def test_positive_rate_and_cache_round_trip(tmp_path):
    oid = make_object("train", 4).object_id
    path = A.annotate_cached(oid, tmp_path, n_samples=200, n_approach=4)
    ann = A.Annotation.load(path)
    assert ann.object_id == oid and ann.positive.sum() >= 50
    mtime = path.stat().st_mtime_ns
    assert A.annotate_cached(oid, tmp_path) == path and path.stat().st_mtime_ns == mtime  # cached
    assert np.array_equal(ann.positive, ann.contacts_ok & ann.friction_ok & ann.collision_free)
