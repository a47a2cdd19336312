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
    X, w = A.sample_candidates(q, np.random.default_rng(0), 150, 4, mesh=obj.mesh)
    op = gripper.opening_for_width(w)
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
        assert (abs(ann.openings[i] - min(ann.widths[i] + gripper.COMMAND_MARGIN, gripper.MAX_OPENING)) < 1e-6
                or ann.openings[i] == gripper.MAX_OPENING)
        local = (dense - X[:3, 3]) @ X[:3, :3]
        assert not gripper.points_in_hand(local, float(ann.openings[i]), margin=-0.001).any()


def test_positive_rate_and_cache_round_trip(tmp_path):
    oid = next(o.object_id for o in (make_object("train", i) for i in range(50)) if o.kind == "box")
    path = A.annotate_cached(oid, tmp_path, n_samples=200, n_approach=4)
    ann = A.Annotation.load(path)
    assert ann.object_id == oid and ann.positive.sum() >= 50
    mtime = path.stat().st_mtime_ns
    assert A.annotate_cached(oid, tmp_path) == path and path.stat().st_mtime_ns == mtime  # cached
    assert np.array_equal(ann.positive, ann.contacts_ok & ann.friction_ok & ann.collision_free)


def _cone(height):
    cone = trimesh.creation.cone(radius=0.0325, height=height, sections=64)
    return ProceduralObject("test-cone", "cone", 7, [cone])


def test_labels_at_the_executors_opening_then_fully_open():
    """A cone 6.5 cm across (flanks 23 deg off vertical), closed horizontally: 5 mm of opening puts the lower
    pad edge into the widening flank; the executor's 10 mm clears it. The annotation labels at that opening
    (or fully open), with closing lines drawn wide enough of the normal to be square to the axis of a cone
    whose flanks lean 18 deg."""
    q = A.MeshQuery.from_object(_cone(0.077))
    a = np.array([1.0, 0.0, 0.0])  # approach along +x, closing along y, pads at z = 1.5 cm
    y = np.array([0.0, 1.0, 0.0])
    X = np.eye(4)
    X[:3, :3] = np.column_stack([np.cross(y, a), y, a])
    X[:3, 3] = np.array([0.0, 0.0, 0.015]) - gripper.BASELINE_DEPTH * a
    chord = 2 * 0.0325 * (1 - 0.015 / 0.077)
    tight = A.label_poses(q, X[None], np.array([chord + gripper.EXTRA_OPENING]))
    assert tight["friction_ok"][0] and not tight["collision_free"][0]
    roomy = A.label_poses(q, X[None], np.array([chord + gripper.COMMAND_MARGIN]))
    assert roomy["positive"][0] and abs(roomy["widths"][0] - chord) < 2e-3
    obj = _cone(0.1)
    ann = A.annotate_object(obj, n_samples=300, n_approach=8)
    assert ann.positive.sum() >= 20
    pos = ann.positives()
    at_margin = np.isclose(pos.openings, np.minimum(pos.widths + gripper.COMMAND_MARGIN, gripper.MAX_OPENING), atol=2e-3)
    assert np.all(at_margin | (pos.openings == gripper.MAX_OPENING)) and at_margin.any()
    # the positives are positive again at the opening each was labelled for (other surface samples, float32
    # poses: a few marginal contacts flip)
    again = A.label_poses(A.MeshQuery.from_object(obj), pos.X.astype(np.float64), pos.openings.astype(np.float64))
    assert again["positive"].mean() > 0.95
