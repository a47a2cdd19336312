import numpy as np
import pytest

from grasping import gripper
from grasping.antipodal import AntipodalGenerator
from grasping.cloud import checked_cloud, estimate_normals
from grasping.synthetic import Primitive, look_at, pose, render


def _box_surface(size, centre, n=3000, seed=0):
    """Points sampled uniformly on all six faces of an axis-aligned box (a complete, multi-view cloud)."""
    rng = np.random.default_rng(seed)
    size = np.asarray(size, float)
    areas = np.array([size[1] * size[2], size[0] * size[2], size[0] * size[1]]).repeat(2)
    face = rng.choice(6, n, p=areas / areas.sum())
    p = (rng.random((n, 3)) - 0.5) * size
    axis, sign = face // 2, np.where(face % 2, 1.0, -1.0)
    p[np.arange(n), axis] = sign * size[axis] / 2
    return p + centre


def _collision_free(grasps, points):
    for X, w in zip(grasps.X, grasps.widths):
        inside = gripper.points_in_hand((points - X[:3, 3]) @ X[:3, :3], float(gripper.opening_for_width(w)))
        if inside.any():
            return False
    return True


def test_complete_box_is_grasped_across_its_narrow_side():
    pts = _box_surface((0.04, 0.10, 0.12), [0.1, 0.0, 0.7])
    g = AntipodalGenerator(viewpoint=None).predict(pts, seed=0)
    assert len(g) == 150 and g.frame == "C"
    np.testing.assert_allclose(g.widths, 0.04, atol=0.003)
    assert np.all(np.abs(g.X[:, 0, 1]) > 0.97)                 # closing direction along the box's x
    assert np.all(np.abs(np.abs(g.contacts[:, 0] - 0.1) - 0.02) < 1e-9)   # contacts on the x faces
    assert np.all(np.diff(g.scores) <= 0) and np.all((g.scores > 0.9) & (g.scores <= 1.0))
    R = g.X[:, :3, :3]
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-9)
    # the pads sit on the contacts: contact = base + d a - (w/2) y
    np.testing.assert_allclose(g.X[:, :3, 3] + gripper.BASELINE_DEPTH * R[:, :, 2] - g.widths[:, None] / 2 * R[:, :, 1],
                               g.contacts, atol=1e-9)
    assert _collision_free(g, pts)


def test_too_wide_object_gives_no_grasp_and_seed_reproduces():
    wide = _box_surface((0.1, 0.1, 0.1), [0, 0, 0.6])
    assert len(AntipodalGenerator(viewpoint=None).predict(wide)) == 0
    pts = _box_surface((0.05, 0.05, 0.15), [0, 0, 0.6], seed=1)
    gen = AntipodalGenerator(viewpoint=None, n_contacts=100)
    a, b = gen.predict(pts, seed=7), gen.predict(pts, seed=7)
    np.testing.assert_array_equal(a.X, b.X)
    assert not np.array_equal(a.contacts, gen.predict(pts, seed=8).contacts)


def test_obstacles_block_grasps():
    box = _box_surface((0.04, 0.10, 0.12), [0.0, 0.0, 0.7], seed=2)
    free = AntipodalGenerator(viewpoint=None, n_contacts=200).predict(box)
    # a wall of points 1 cm beyond the +x face: the left/right finger cannot go there
    yy, zz = np.meshgrid(np.linspace(-0.1, 0.1, 40), np.linspace(0.6, 0.8, 40))
    wall = np.column_stack([np.full(yy.size, 0.03), yy.ravel(), zz.ravel()])
    cloud = np.concatenate([box, wall])
    segs = np.concatenate([np.zeros(len(box), int), np.full(len(wall), -1)])
    blocked = AntipodalGenerator(viewpoint=None, n_contacts=200).predict(cloud, segments=segs)
    assert len(free) > 0 and len(blocked) == 0
    assert _collision_free(free, box)


def test_single_view_cylinder_silhouette_and_segments():
    cyl = Primitive("cylinder", pose((0.0, 0.0, 0.06)), (0.025, 0.12))
    box = Primitive("box", pose((0.0, 0.15, 0.05)), (0.1, 0.1, 0.1))
    X_WC = look_at(np.array([-0.5, 0.0, 0.45]), np.array([0.0, 0.05, 0.05]))
    cloud = render([cyl, box], X_WC, resolution=(320, 240), table_half_extent=(0.25, 0.3))
    segs = np.where(cloud.segments == 0, -1, cloud.segments)
    g = AntipodalGenerator(n_contacts=600).predict(cloud.points_C, segments=segs)
    assert len(g) > 0 and set(g.segment_ids) == {1}           # only the cylinder fits the hand
    np.testing.assert_allclose(g.widths, 0.05, atol=0.006)
    on = cloud.points_C[cloud.segments == 1]
    assert np.linalg.norm(on[None] - g.contacts[:, None], axis=-1).min(1).max() < 1e-9
    assert _collision_free(g, cloud.points_C)
    # approaches come from the camera's side
    centre = g.X[:, :3, 3] + gripper.BASELINE_DEPTH * g.X[:, :3, 2]
    assert np.all(np.einsum("ni,ni->n", g.X[:, :3, 2], centre) > 0)


def test_bad_input_and_tiny_clouds():
    gen = AntipodalGenerator()
    with pytest.raises(ValueError, match=r"shape \(N, 3\)"):
        gen.predict(np.zeros((10, 2)))
    with pytest.raises(ValueError, match="segments must have shape"):
        gen.predict(np.zeros((100, 3)), segments=np.zeros(3, int))
    assert len(gen.predict(np.zeros((0, 3)))) == 0
    assert len(gen.predict(np.full((100, 3), np.nan))) == 0
    assert len(gen.predict(np.random.default_rng(0).random((100, 3)), segments=np.full(100, -1))) == 0
    with pytest.raises(ValueError, match="friction"):
        AntipodalGenerator(friction_coefficient=0.0)


def test_normals_of_a_plane_face_the_viewpoint():
    rng = np.random.default_rng(0)
    plane = np.column_stack([rng.random(500), rng.random(500), np.full(500, 1.0)])
    n = estimate_normals(plane, viewpoint=np.zeros(3))
    np.testing.assert_allclose(n, np.broadcast_to([0, 0, -1.0], n.shape), atol=1e-6)
    pts, segs = checked_cloud(np.array([[0, 0, 1.0], [np.nan, 0, 0], [1, 1, np.inf]]), np.array([3, 4, 5]))
    assert pts.shape == (1, 3) and segs.tolist() == [3]
