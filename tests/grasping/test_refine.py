import numpy as np
import pytest

from grasping import gripper
from grasping.refine import refine_widths, seat_grasps
from grasping.types import GraspSet


def _block(y_range, x_half=0.02, z_range=(-0.03, 0.0), step=0.002):
    """Points of a solid block in W, its top face at z = 0."""
    xs = np.arange(-x_half, x_half + 1e-9, step)
    ys = np.arange(y_range[0], y_range[1] + 1e-9, step)
    zs = np.arange(z_range[0], z_range[1] + 1e-9, step)
    return np.stack(np.meshgrid(xs, ys, zs, indexing="ij"), -1).reshape(-1, 3)


def _top_grasp(contact_y, width, depth=0.02):
    """A top-down grasp (approach -z of W) whose contact sits at y = contact_y on the block's -y face and
    whose other finger is `width` further along +y; the pads' centre line `depth` below the top."""
    R = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])  # G: x = W x, y = -W y, z = -W z
    b = np.array([0.0, 1.0, 0.0])  # from the contact towards the middle, = -y of G
    contact = np.array([0.0, contact_y, -depth])
    X = np.eye(4)
    X[:3, :3] = R
    X[:3, 3] = contact + width / 2 * b - gripper.BASELINE_DEPTH * R[:, 2]
    return X, contact


def _set(poses, contacts, widths, segments=None):
    n = len(poses)
    return GraspSet(np.array(poses), np.array(widths, float), np.linspace(0.9, 0.5, n), np.array(contacts),
                    np.zeros(n, int) if segments is None else np.array(segments), "W")


def _middle_y(X):
    return (X[:3, 3] + gripper.BASELINE_DEPTH * X[:3, 2])[1]


def test_too_narrow_grasp_is_widened_to_the_block_and_centred():
    block = _block((-0.03, 0.03))  # 6 cm across y
    X, c = _top_grasp(-0.03, 0.036)  # predicted 3.6 cm: its +y finger would sit inside the block
    out = refine_widths(_set([X], [c], [0.036]), block)
    assert out.widths[0] == pytest.approx(0.06, abs=1e-6)
    assert _middle_y(out.X[0]) == pytest.approx(0.0, abs=1e-6)
    # Rotation, contact and score unchanged; only the translation along the closing axis moved.
    np.testing.assert_allclose(out.X[0, :3, :3], X[:3, :3])
    np.testing.assert_allclose(out.contacts, [c])
    shift = out.X[0, :3, 3] - X[:3, 3]
    assert abs(shift @ X[:3, 0]) < 1e-9 and abs(shift @ X[:3, 2]) < 1e-9
    assert out.scores[0] == pytest.approx(0.9)


def test_grasps_that_fit_open_or_cannot_fit_keep_their_prediction():
    block = _block((-0.03, 0.03))
    X_fit, c_fit = _top_grasp(-0.03, 0.07)  # wider than the block already
    out = refine_widths(_set([X_fit], [c_fit], [0.07]), block)
    np.testing.assert_allclose(out.X[0], X_fit)
    assert out.widths[0] == pytest.approx(0.07)
    wide = _block((-0.045, 0.045))  # 9 cm: more than the hand opens
    X_big, c_big = _top_grasp(-0.045, 0.04)
    out = refine_widths(_set([X_big], [c_big], [0.04]), wide)
    np.testing.assert_allclose(out.X[0], X_big)
    assert out.widths[0] == pytest.approx(0.04)
    # 3 cm block, 1.6 cm predicted: too narrow, but the fully open hand (+-4 cm about the predicted
    # centre) clears it, which an executor's open-wide retry finds: the prediction stays.
    small = _block((-0.03, 0.0))
    X_open, c_open = _top_grasp(-0.03, 0.016)
    out = refine_widths(_set([X_open], [c_open], [0.016]), small)
    np.testing.assert_allclose(out.X[0], X_open)
    assert out.widths[0] == pytest.approx(0.016)


def test_a_neighbour_beyond_the_gap_and_other_segments_are_ignored():
    block = _block((-0.03, 0.03))
    X, c = _top_grasp(-0.03, 0.036)
    neighbour = _block((0.045, 0.06))  # 1.5 cm further along y
    out = refine_widths(_set([X], [c], [0.036]), np.concatenate([block, neighbour]))  # the gap separates them
    assert out.widths[0] == pytest.approx(0.06, abs=1e-6)
    touching = _block((0.034, 0.05))  # 4 mm away: one 8 cm cluster without segments, too wide to fix...
    points = np.concatenate([block, touching])
    out = refine_widths(_set([X], [c], [0.036]), points)
    assert out.widths[0] == pytest.approx(0.036)
    segments = np.concatenate([np.zeros(len(block), int), np.ones(len(touching), int)])
    out = refine_widths(_set([X], [c], [0.036], segments=[0]), points, segments)  # ...but not with segments
    assert out.widths[0] == pytest.approx(0.06, abs=1e-6)
    assert _middle_y(out.X[0]) == pytest.approx(0.0, abs=1e-6)


def test_points_outside_the_fingers_slab_do_not_count():
    block = _block((-0.03, 0.03))
    beside = _block((0.03, 0.06)) + [0.05, 0, 0]  # beside the fingers, not between them
    X, c = _top_grasp(-0.03, 0.036)
    out = refine_widths(_set([X], [c], [0.036]), np.concatenate([block, beside]))
    assert out.widths[0] == pytest.approx(0.06, abs=1e-6)


def test_bad_segments_and_empty_input():
    X, c = _top_grasp(-0.03, 0.02)
    g = _set([X], [c], [0.02])
    with pytest.raises(ValueError, match="segments: expected 10 labels, got 3"):
        refine_widths(g, np.zeros((10, 3)), np.zeros(3, int))
    assert refine_widths(g, np.zeros((0, 3))) is g
    empty = GraspSet.empty("W")
    assert refine_widths(empty, np.zeros((10, 3))) is empty


def _on_table(height, extent=0.15, step=0.004):
    """A 6 cm block of ``height`` (top face at z = 0) on a table plane at z = -height, and their segments."""
    block = _block((-0.03, 0.03), z_range=(-height, 0.0))
    g = np.arange(-extent, extent + 1e-9, step)
    table = np.stack([*np.meshgrid(g, g, indexing="ij"), np.full((len(g), len(g)), -height)], -1).reshape(-1, 3)
    table = table[~((np.abs(table[:, 0]) <= 0.02) & (np.abs(table[:, 1]) <= 0.03))]
    return np.concatenate([block, table]), np.r_[np.ones(len(block), int), np.zeros(len(table), int)]


@pytest.mark.parametrize("height, slide", [(0.10, 0.015),   # the whole slide: pads 15 mm below the top
                                           (0.02, 0.005),   # the table stops the longer tries (15, 10 mm)
                                           (0.012, 0.0)])   # no try clears the table: as predicted
def test_seat_slides_a_rim_grasp_down_until_the_table_stops_it(height, slide):
    points, segs = _on_table(height)
    X, c = _top_grasp(-0.03, 0.06, depth=0.0)              # pads centred on the top edge
    seated = seat_grasps(_set([X], [c], [0.06], [1]), points, segs, seat=0.015)
    expected = X.copy()
    expected[:3, 3] += slide * X[:3, 2]
    np.testing.assert_allclose(seated.X[0], expected, atol=1e-12)
    np.testing.assert_array_equal(seated.contacts, [c])
    assert seated.widths.tolist() == [0.06]


def test_seat_leaves_seated_grasps_and_counts_only_the_grasps_segment():
    points, segs = _on_table(0.10)
    deep, c1 = _top_grasp(-0.03, 0.06, depth=0.02)         # already 20 mm down the block
    rim, c2 = _top_grasp(-0.03, 0.06, depth=0.0)
    grasps = _set([deep, rim], [c1, c2], [0.06, 0.06], [1, 1])
    out = seat_grasps(grasps, points, segs, seat=0.015)
    np.testing.assert_array_equal(out.X[0], deep)
    assert out.X[1, 2, 3] == pytest.approx(rim[2, 3] - 0.015)
    # the block as another segment: nothing of the grasp's own segment lies between the fingers
    np.testing.assert_array_equal(seat_grasps(_set([rim], [c2], [0.06], [2]), points, segs).X[0], rim)
    np.testing.assert_array_equal(seat_grasps(grasps, points, segs, max_slide=0.0).X, grasps.X)
    with pytest.raises(ValueError, match="need seat >= 0, max_slide >= 0 and tries >= 1, got -0.01"):
        seat_grasps(grasps, points, segs, seat=-0.01)
    with pytest.raises(ValueError, match="segments: expected"):
        seat_grasps(grasps, points, segs[:10])
