"""grasping.verify: hand-vs-cloud clearance and the friction cone at the observed contact."""

import numpy as np
import pytest

from grasping import gripper
from grasping.types import GraspSet
from grasping.verify import check_grasps

D = gripper.BASELINE_DEPTH


def _block(half=(0.02, 0.02, 0.015), centre=(0.0, 0.0, D), spacing=0.002):
    """Surface samples of an axis-aligned block (metres), in G of the identity grasp."""
    h, c = np.array(half), np.array(centre)
    pts = []
    for axis in range(3):
        others = [a for a in range(3) if a != axis]
        u = np.arange(-h[others[0]], h[others[0]] + 1e-9, spacing)
        v = np.arange(-h[others[1]], h[others[1]] + 1e-9, spacing)
        U, V = np.meshgrid(u, v)
        for sign in (-1, 1):
            p = np.zeros((U.size, 3))
            p[:, others[0]], p[:, others[1]], p[:, axis] = U.ravel(), V.ravel(), sign * h[axis]
            pts.append(p + c)
    return np.concatenate(pts)


def _grasps(widths, contacts, X=None):
    n = len(widths)
    X = np.tile(np.eye(4), (n, 1, 1)) if X is None else X
    return GraspSet(X, np.array(widths, float), np.ones(n), np.array(contacts, float), np.zeros(n, np.int64), "G")


def test_a_grasp_around_the_block_is_clear_and_inside_the_friction_cone():
    block = _block()
    side = [0.0, -0.02, D]              # on the -y face: normal along the closing axis
    top = [0.0, 0.0, D - 0.015]         # on the face towards the palm: normal along the approach
    r = check_grasps(_grasps([0.04, 0.04], [side, top]), block)
    assert r.clear.tolist() == [True, True]
    np.testing.assert_allclose(r.opening, [0.05, 0.05])
    assert r.friction.tolist() == [True, False] and r.passed.tolist() == [True, False]


def test_a_width_too_small_is_checked_fully_open_and_an_obstacle_in_the_palm_blocks():
    block = _block()
    side = [0.0, -0.02, D]
    r = check_grasps(_grasps([0.03], [side]), block)   # commanded 4 cm: the pads are in the 4 cm block
    assert r.clear[0] and r.opening[0] == gripper.MAX_OPENING
    wide = _block(half=(0.02, 0.045, 0.015))            # 9 cm: inside the fingers even fully open
    r = check_grasps(_grasps([0.04], [[0.0, -0.02, D]]), wide)
    assert not r.clear[0] and np.isnan(r.opening[0])
    palm = np.concatenate([block, [[0.0, 0.05, 0.0]]])  # one point inside the palm box
    assert not check_grasps(_grasps([0.04], [side]), palm).clear[0]
    # the margin grows the boxes: a point 2 mm outside the left pad's outer face collides only with a 3 mm
    # margin at the commanded opening; fully open, the pad has moved past it
    outer = np.concatenate([block, [[0.0, 0.025 + 0.008 + 0.002, D]]])
    assert check_grasps(_grasps([0.04], [side]), outer, margin=0.0).opening[0] == pytest.approx(0.05)
    assert check_grasps(_grasps([0.04], [side]), outer, margin=0.003).opening[0] == gripper.MAX_OPENING


def test_the_checks_follow_the_grasp_pose():
    block = _block()
    angle = np.radians(90.0)                            # G turned about its approach axis: y_G along -x
    R = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    X = np.eye(4)
    X[:3, :3] = R
    X[:3, 3] = [0.3, -0.1, 0.2]
    X_WG = X[None]
    r = check_grasps(_grasps([0.04], [X[:3, :3] @ [0.0, -0.02, D] + X[:3, 3]], X_WG), block @ R.T + X[:3, 3])
    assert r.clear[0] and r.friction[0]
    tilt = np.radians(40.0)                             # the block turned 40 deg about the approach axis
    Rz = np.array([[np.cos(tilt), -np.sin(tilt), 0], [np.sin(tilt), np.cos(tilt), 0], [0, 0, 1]])
    contact = Rz @ [0.0, -0.02, D]
    assert not check_grasps(_grasps([0.04], [contact]), _block() @ Rz.T).friction[0]  # 40 > atan(0.5)
    assert check_grasps(_grasps([0.04], [contact]), _block() @ Rz.T, mu=1.0).friction[0]


def test_empty_input_and_bad_arguments():
    r = check_grasps(GraspSet.empty("G"), _block())
    assert r.clear.shape == r.friction.shape == r.opening.shape == (0,)
    r = check_grasps(_grasps([0.04], [[0.0, -0.02, D]]), np.zeros((2, 3)))
    assert not r.passed[0]                              # too few points to see anything
    for kwargs in ({"margin": -0.001}, {"opening_margin": -1.0}, {"mu": 0.0}, {"k": 2}):
        with pytest.raises(ValueError, match="need opening_margin"):
            check_grasps(_grasps([0.04], [[0.0, 0.0, D]]), _block(), **kwargs)


def test_points_at_the_far_corners_of_the_hand_are_seen():
    block = _block()
    side = [0.0, -0.02, D]
    for box in gripper.hand_boxes(gripper.MAX_OPENING):
        corner = box.center + box.size / 2 * np.array([1.0, 1.0, -1.0]) * 0.999
        r = check_grasps(_grasps([0.075], [side]), np.concatenate([block, [corner]]))
        assert not r.clear[0], box.name


def _patch(x, y, z, spacing=0.002):
    """A grid of points at depth z_C (camera at the origin, looking along +z_C) over x and y ranges (m)."""
    X, Y = np.meshgrid(np.arange(x[0], x[1] + 1e-9, spacing), np.arange(y[0], y[1] + 1e-9, spacing))
    return np.column_stack([X.ravel(), Y.ravel(), np.full(X.size, z)])


def _side_grasp(width):
    """A grasp X_CG from the side (approach +x_C, closing axis +y_C) with its pad centre at (0, 0, 1) m in C,
    on segment 0."""
    X = np.eye(4)
    X[:3, :3] = np.column_stack([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    X[:3, 3] = [-D, 0.0, 1.0]
    return _grasps([width], [[0.0, -0.02, 1.0]], X[None])


def test_the_space_hidden_behind_a_neighbour_counts_as_occupied_up_to_shadow_depth():
    target = _patch((-0.02, 0.02), (-0.02, 0.02), 0.98)      # the seen face of a 4 cm block, segment 0
    # a neighbour (segment 1) 2.65 cm in front of the left finger's margin-grown face (z_C 0.9865), at the
    # commanded opening and fully open alike, beside the palm; none of its own points is in the hand
    neighbour = _patch((-0.032, -0.014), (0.03, 0.07), 0.96)
    points = np.concatenate([target, neighbour])
    segments = np.concatenate([np.zeros(len(target), int), np.ones(len(neighbour), int)])
    grasp = _side_grasp(0.04)
    assert check_grasps(grasp, points).opening[0] == pytest.approx(0.05)
    for depth, clear in ((0.02, True), (0.03, False), (0.04, False)):
        r = check_grasps(grasp, points, segments=segments, shadow_depth=depth)
        assert r.clear[0] == clear, depth
    # the grasp's own segment gets own_shadow_depth: the neighbour counted as the target hides only 1 cm
    own = np.zeros(len(points), int)
    assert check_grasps(grasp, points, segments=own, shadow_depth=0.04, own_shadow_depth=0.01).clear[0]
    # without segments every point is the grasp's own; unsegmented points (-1) hide nothing
    assert check_grasps(grasp, points, shadow_depth=0.04, own_shadow_depth=0.01).clear[0]
    assert not check_grasps(grasp, points, shadow_depth=0.04, own_shadow_depth=0.04).clear[0]
    unsegmented = np.where(segments == 1, -1, 0)
    assert check_grasps(grasp, points, segments=unsegmented, shadow_depth=0.2, own_shadow_depth=0.2).clear[0]


def test_a_pad_right_behind_the_targets_seen_face_is_clear_only_fully_open():
    target = _patch((-0.02, 0.02), (-0.02, 0.02), 0.98)
    segments = np.zeros(len(target), int)
    grasp = _side_grasp(0.02)                                # commanded 3 cm on a 4 cm block
    assert check_grasps(grasp, target, segments=segments).opening[0] == pytest.approx(0.03)
    r = check_grasps(grasp, target, segments=segments, own_shadow_depth=0.01)
    assert r.clear[0] and r.opening[0] == gripper.MAX_OPENING  # the pads sit 1.1 cm behind the face
    # fully open the fingers pass beside the block's silhouette, however deep its shadow
    assert check_grasps(grasp, target, segments=segments, own_shadow_depth=0.2).opening[0] == gripper.MAX_OPENING


def test_bad_shadow_arguments_are_errors():
    target = _patch((-0.02, 0.02), (-0.02, 0.02), 0.98)
    with pytest.raises(ValueError, match="shadow_depth and own_shadow_depth"):
        check_grasps(_side_grasp(0.04), target, shadow_depth=-0.01)
    with pytest.raises(ValueError, match="shadow_depth and own_shadow_depth"):
        check_grasps(_side_grasp(0.04), target, own_shadow_depth=0.5)
    with pytest.raises(ValueError, match=r"segments must have shape \(441,\)"):
        check_grasps(_side_grasp(0.04), target, segments=np.zeros(3, int), shadow_depth=0.04)


def test_obstacle_segments_below_minus_one_are_other_objects():
    """Ids <= -2 (objects not to grasp, as the pick sequencer labels them) hide shadow_depth, not own_shadow_depth."""
    target = _patch((-0.02, 0.02), (-0.02, 0.02), 0.98)
    neighbour = _patch((-0.032, -0.014), (0.03, 0.07), 0.96)
    points = np.concatenate([target, neighbour])
    for obstacle in (-2, -3):
        segments = np.concatenate([np.zeros(len(target), int), np.full(len(neighbour), obstacle)])
        r = check_grasps(_side_grasp(0.04), points, segments=segments, shadow_depth=0.04, own_shadow_depth=0.01)
        assert not r.clear[0], obstacle


def _brute_force_clear(grasps, points, segments, shadow_depth, own_shadow_depth, margin=0.003):
    """The clearance check spelled out: every point and every hidden-space sample against the hand's boxes;
    the opening it holds for (the commanded one, else fully open; NaN where neither)."""
    from grasping.verify import SHADOW_STEP

    labels = np.zeros(len(points), np.int64) if segments is None else segments
    steps = np.arange(1, int(np.floor(max(shadow_depth, own_shadow_depth) / SHADOW_STEP + 1e-9)) + 1) * SHADOW_STEP
    out = []
    for i in range(len(grasps)):
        own = labels == grasps.segment_ids[i] if segments is not None else np.ones(len(points), bool)
        depth = np.where(own, own_shadow_depth, shadow_depth) * (labels != -1)
        r = np.linalg.norm(points, axis=1)
        hidden = [points[depth >= s - 1e-9] * (1 + s / r[depth >= s - 1e-9])[:, None] for s in steps]
        p_G = (np.concatenate([points, *hidden]) - grasps.X[i, :3, 3]) @ grasps.X[i, :3, :3]
        commanded = min(grasps.widths[i] + gripper.COMMAND_MARGIN, gripper.MAX_OPENING)
        if not gripper.points_in_hand(p_G, commanded, margin).any():
            out.append(commanded)
        elif not gripper.points_in_hand(p_G, gripper.MAX_OPENING, margin).any():
            out.append(gripper.MAX_OPENING)
        else:
            out.append(np.nan)
    return np.array(out)


@pytest.mark.parametrize("seed", range(3))
def test_clearance_equals_the_brute_force_check(seed):
    """Random clutter of blocks seen from a camera at the origin, random hands near it: the fast check
    (cells, then bounds, in blocks of grasps) decides exactly as testing every point and hidden sample."""
    rng = np.random.default_rng(seed)
    blocks = [_block(half=rng.uniform(0.01, 0.04, 3), centre=rng.uniform([-0.15, -0.15, 0.6], [0.15, 0.15, 0.8]),
                     spacing=0.005) for _ in range(5)]
    table = np.column_stack([rng.uniform(-0.3, 0.3, 2000), rng.uniform(-0.3, 0.3, 2000), np.full(2000, 0.85)])
    points = np.concatenate([*blocks, table])
    segments = np.concatenate([np.full(len(b), k - 2 if k > 1 else k) for k, b in enumerate(blocks)]
                              + [np.full(len(table), -1)])
    n = 150  # more than one block of GRASP_BLOCK grasps
    X = np.tile(np.eye(4), (n, 1, 1))
    for i in range(n):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        w, x, y, z = q
        X[i, :3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
        X[i, :3, 3] = points[rng.integers(len(points))] - D * X[i, :3, 2] + rng.normal(0, 0.01, 3)
    grasps = GraspSet(X, rng.uniform(0.0, 0.08, n), np.ones(n), X[:, :3, 3] + D * X[:, :3, 2],
                      rng.integers(0, 2, n), "C")
    fully_open = commanded = 0
    for segs, shadow, own in ((segments, 0.04, 0.01), (None, 0.0, 0.0), (None, 0.0, 0.02), (segments, 0.03, 0.0)):
        fast = check_grasps(grasps, points, segments=segs, shadow_depth=shadow, own_shadow_depth=own)
        np.testing.assert_array_equal(fast.opening, _brute_force_clear(grasps, points, segs, shadow, own))
        np.testing.assert_array_equal(fast.clear, ~np.isnan(fast.opening))
        assert 0 < fast.clear.sum() < n  # the random hands give both outcomes
        fully_open += int((fast.opening == gripper.MAX_OPENING).sum())
        commanded += int((fast.clear & (fast.opening < gripper.MAX_OPENING)).sum())
    assert fully_open > 0 and commanded > 0  # and both openings


def _random_rotations(rng, n):
    q = rng.normal(size=(n, 4))
    w, x, y, z = (q / np.linalg.norm(q, axis=1, keepdims=True)).T
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
                     np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
                     np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1)], 1)


@pytest.mark.parametrize("seed", range(2))
def test_clearance_on_a_sparse_cloud_equals_the_brute_force_check(seed):
    """Scattered points, a few in each hand, so that single points near box faces decide: the cells the
    check bins the cloud into must not lose any (a cell's points lie up to its half diagonal from its centre
    along any axis of the hand)."""
    rng = np.random.default_rng(100 + seed)
    points = rng.uniform([-0.2, -0.2, 0.6], [0.2, 0.2, 0.9], (60, 3))
    segments = rng.integers(-1, 2, len(points))
    n = 1000
    X = np.tile(np.eye(4), (n, 1, 1))
    X[:, :3, :3] = _random_rotations(rng, n)
    X[:, :3, 3] = rng.uniform([-0.15, -0.15, 0.65], [0.15, 0.15, 0.85], (n, 3))
    grasps = GraspSet(X, rng.uniform(0.0, 0.08, n), np.ones(n), X[:, :3, 3] + D * X[:, :3, 2],
                      rng.integers(0, 2, n), "C")
    for segs, shadow, own in ((None, 0.0, 0.0), (segments, 0.02, 0.01)):
        fast = check_grasps(grasps, points, segments=segs, shadow_depth=shadow, own_shadow_depth=own, k=3)
        np.testing.assert_array_equal(fast.opening, _brute_force_clear(grasps, points, segs, shadow, own))
        assert 0.1 * n < fast.clear.sum() < 0.9 * n
