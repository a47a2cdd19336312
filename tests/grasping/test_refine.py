import numpy as np
import pytest

from grasping import gripper
from grasping.refine import refine_widths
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
