import numpy as np
import pytest

from grasping import gripper
from grasping.antipodal import AntipodalGenerator
from grasping.cloud import checked_cloud, estimate_normals
from grasping.synthetic import Primitive, look_at, pose, render, table_top_cloud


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
    assert len(g) >= 40 and g.frame == "C" and set(g.segment_ids) == {-1}
    closing_x = np.abs(g.X[:, 0, 1])
    assert np.all(closing_x > 0.7)                            # never across the 10 or 12 cm sides
    good = g.scores > 0.9
    assert good.sum() >= 15 and np.all(closing_x[good] > 0.99)
    assert np.all((g.widths[good] > 0.04 - 1e-6) & (g.widths[good] < 0.045))
    np.testing.assert_allclose(g.widths[0], 0.04, atol=1e-3)
    assert np.all(np.abs(np.abs(g.contacts[good, 0] - 0.1) - 0.02) < 0.002)   # contacts on the x faces
    assert np.all(np.diff(g.scores) <= 0) and np.all((g.scores >= 0.0) & (g.scores <= 1.0))
    assert g.scores[0] > 0.99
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
    gen = AntipodalGenerator(viewpoint=None, n_samples=32)
    a, b, c = gen.predict(pts, seed=7), gen.predict(pts, seed=7), gen.predict(pts, seed=8)
    assert len(a) > 0
    np.testing.assert_array_equal(a.X, b.X)
    np.testing.assert_array_equal(a.scores, b.scores)
    assert a.X.shape != c.X.shape or not np.array_equal(a.X, c.X)
    np.testing.assert_allclose([a.widths[0], np.median(a.widths)], 0.05, atol=0.002)


def test_obstacles_block_grasps():
    box = _box_surface((0.04, 0.10, 0.12), [0.0, 0.0, 0.7], seed=2)
    free = AntipodalGenerator(viewpoint=None).predict(box)
    # a wall of points 1 cm beyond the +x face: the left/right finger cannot go there
    yy, zz = np.meshgrid(np.linspace(-0.1, 0.1, 40), np.linspace(0.6, 0.8, 40))
    wall = np.column_stack([np.full(yy.size, 0.03), yy.ravel(), zz.ravel()])
    cloud = np.concatenate([box, wall])
    segs = np.concatenate([np.zeros(len(box), int), np.full(len(wall), -1)])
    blocked = AntipodalGenerator(viewpoint=None).predict(cloud, segments=segs)
    assert len(free) > 0 and len(blocked) == 0
    assert _collision_free(free, box)


def test_single_view_cylinder_silhouette_and_segments():
    cyl = Primitive("cylinder", pose((0.0, 0.0, 0.06)), (0.025, 0.12))
    box = Primitive("box", pose((0.0, 0.15, 0.05)), (0.1, 0.1, 0.1))
    X_WC = look_at(np.array([-0.5, 0.0, 0.45]), np.array([0.0, 0.05, 0.05]))
    cloud = render([cyl, box], X_WC, resolution=(320, 240), table_half_extent=(0.25, 0.3))
    segs = np.where(cloud.segments == 0, -1, cloud.segments)
    g = AntipodalGenerator().predict(cloud.points_C, segments=segs)
    assert len(g) > 0 and set(g.segment_ids) <= {1, 2}
    on_cyl = g.segment_ids == 1
    # the 10 cm box does not fit the hand: at most a few weak corner pinches (unseen far corner)
    assert (~on_cyl).sum() <= 5 and np.all(g.scores[~on_cyl] < 0.6)
    assert on_cyl[:20].all() and np.all(g.scores[:20] > 0.9)
    np.testing.assert_allclose(g.widths[on_cyl], 0.05, atol=0.006)
    on = cloud.points_C[cloud.segments == 1]
    axis_W = np.array([0.0, 0.0, 1.0])         # contacts near the cylinder (r = 2.5 cm; its back is mirrored)
    c_W = g.contacts[on_cyl] @ X_WC[:3, :3].T + X_WC[:3, 3]
    assert np.all(np.linalg.norm(c_W[:, :2], axis=1) < 0.025 + 0.015) and np.all(c_W[:, 2] < 0.124)
    assert len(on) > 0 and np.all(c_W @ axis_W > -0.004)
    assert _collision_free(g, cloud.points_C)
    # approaches come from the camera's side, the best ones from above (world -z)
    centre = g.X[:, :3, 3] + gripper.BASELINE_DEPTH * g.X[:, :3, 2]
    assert np.all(np.einsum("ni,ni->n", g.X[:, :3, 2], centre) > 0)
    approach_W = g.X[:, :3, 2] @ X_WC[:3, :3].T
    assert np.all(approach_W[:5, 2] < -0.99)


@pytest.mark.parametrize("sid", [1, 2, 3, 4])
def test_single_view_table_top_targets(sid):
    """Product use: camera-frame cloud, one target (id 0), everything else (table, objects) -1."""
    cloud = table_top_cloud()
    segs = np.where(cloud.segments == sid, 0, -1)
    gen = AntipodalGenerator()
    g = gen.predict(cloud.points_C, segments=segs, seed=3)
    assert len(g) >= 20 and set(g.segment_ids) == {0}
    assert np.all(g.widths <= gen.max_width + 1e-9) and np.all(g.widths > 0.02)
    assert g.scores[0] > 0.9
    assert _collision_free(g, cloud.points_C)
    target = cloud.points_C[cloud.segments == sid]
    centre = target.mean(axis=0)               # contacts on the target, seen or on its mirrored back
    radius = np.linalg.norm(target - centre, axis=1).max()
    assert np.all(np.linalg.norm(g.contacts - centre, axis=1) < radius + 0.01)
    # no hand box reaches below the table (z_W = 0)
    for X, w in zip(g.X[:20], g.widths[:20]):
        X_WG = cloud.X_WC @ X
        for b in gripper.hand_boxes(float(gripper.opening_for_width(w))):
            corners = b.center + b.size / 2 * np.array(np.meshgrid(*[[-1, 1]] * 3)).reshape(3, -1).T
            assert (corners @ X_WG[:3, :3].T + X_WG[:3, 3])[:, 2].min() > 0.0
    np.testing.assert_array_equal(gen.predict(cloud.points_C, segments=segs, seed=3).X, g.X)


def test_table_top_cylinder_width():
    cloud = table_top_cloud()
    g = AntipodalGenerator().predict(cloud.points_C, segments=np.where(cloud.segments == 4, 0, -1))
    good = g.scores > 0.9
    assert good.sum() >= 3
    np.testing.assert_allclose(g.widths[good], 0.06, atol=0.006)        # cylinder of radius 3 cm


def test_bad_input_and_tiny_clouds():
    gen = AntipodalGenerator()
    with pytest.raises(ValueError, match=r"shape \(N, 3\)"):
        gen.predict(np.zeros((10, 2)))
    with pytest.raises(ValueError, match="segments must have shape"):
        gen.predict(np.zeros((100, 3)), segments=np.zeros(3, int))
    assert len(gen.predict(np.zeros((0, 3)))) == 0
    assert len(gen.predict(np.full((100, 3), np.nan))) == 0
    assert len(gen.predict(np.random.default_rng(0).random((100, 3)), segments=np.full(100, -1))) == 0
    assert len(gen.predict(np.zeros((49, 3)) + [0, 0, 1.0])) == 0                 # below min_points
    small = _box_surface((0.04, 0.04, 0.04), [0, 0, 0.6], n=60)
    assert len(gen.predict(small, segments=np.r_[np.zeros(40, int), np.full(20, -1)])) == 0  # segment too small
    with pytest.raises(ValueError, match="friction"):
        AntipodalGenerator(friction_coefficient=0.0)
    for bad in ({"n_samples": 0}, {"max_grasps": 0}, {"min_points": 2}, {"closing_angles": 0},
                {"min_contact_points": 0}):
        with pytest.raises(ValueError, match=">= 1"):
            AntipodalGenerator(**bad)
    for bad in ({"voxel": 0.0}, {"max_width": 0.09}, {"offsets": ()}):
        with pytest.raises(ValueError, match="voxel must be > 0"):
            AntipodalGenerator(**bad)
    with pytest.raises(ValueError, match="weights"):
        AntipodalGenerator(weights=(0.0, 0.0, 1.0))


def test_normals_of_a_plane_face_the_viewpoint():
    rng = np.random.default_rng(0)
    plane = np.column_stack([rng.random(500), rng.random(500), np.full(500, 1.0)])
    n = estimate_normals(plane, viewpoint=np.zeros(3))
    np.testing.assert_allclose(n, np.broadcast_to([0, 0, -1.0], n.shape), atol=1e-6)
    pts, segs = checked_cloud(np.array([[0, 0, 1.0], [np.nan, 0, 0], [1, 1, np.inf]]), np.array([3, 4, 5]))
    assert pts.shape == (1, 3) and segs.tolist() == [3]


def test_upward_direction_constrains_the_support_plane():
    cloud = table_top_cloud()
    segs = np.where(cloud.segments == 4, 0, -1)
    gen = AntipodalGenerator()
    up_C = cloud.X_WC[:3, :3].T @ [0.0, 0.0, 1.0]
    plain = gen.predict(cloud.points_C, segments=segs, seed=3)
    # the right direction keeps the table as the support: the same grasps
    same = gen.predict(cloud.points_C, segments=segs, seed=3, up_C=up_C)
    np.testing.assert_array_equal(same.X, plain.X)
    np.testing.assert_array_equal(same.scores, plain.scores)
    # world x as "up" rules the table out: no support plane, no top-down frames or term, and no table
    # clearance either, so the grasps change
    sideways = gen.predict(cloud.points_C, segments=segs, seed=3, up_C=cloud.X_WC[:3, :3].T @ [1.0, 0.0, 0.0])
    assert len(sideways) and not np.array_equal(sideways.scores, plain.scores)
    from_above = [((g.X[:, :3, 2] @ cloud.X_WC[:3, :3].T)[:, 2] < -0.99).sum() for g in (plain, sideways)]
    assert from_above[0] >= 5 and from_above[1] < from_above[0]
    with pytest.raises(ValueError, match="up_C must be a finite non-zero 3-vector"):
        gen.predict(cloud.points_C, segments=segs, up_C=[0.0, 0.0])
