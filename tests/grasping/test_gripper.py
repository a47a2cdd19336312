import numpy as np
import pytest

from grasping import gripper


def test_constants():
    assert gripper.MAX_OPENING == 0.08 and gripper.EXTRA_OPENING == 0.005 and gripper.BASELINE_DEPTH == 0.1034
    assert len(gripper.WIDTH_BIN_EDGES) == 11 and np.all(np.diff(gripper.WIDTH_BIN_EDGES) > 0)
    np.testing.assert_allclose(gripper.WIDTH_BIN_VALUES[0], 0.00794435 / 2)
    assert gripper.WIDTH_BIN_VALUES[-1] == 0.08 and len(gripper.WIDTH_BIN_WEIGHTS) == 10
    np.testing.assert_allclose(gripper.opening_for_width([0.01, 0.079]), [0.015, 0.08])


def test_control_points_fingers_on_y_and_symmetry():
    v, s = gripper.CONTROL_POINTS_G, gripper.SYMMETRIC_CONTROL_POINTS_G
    assert v.shape == (5, 3)
    np.testing.assert_allclose(np.abs(v[1:, 1]), 0.052687)
    # a half turn about the approach axis maps the control points onto the symmetric set
    Rz = np.diag([-1.0, -1.0, 1.0])
    np.testing.assert_allclose(v @ Rz.T, s, atol=1e-12)


def test_hand_boxes_follow_opening():
    boxes = {b.name: b for b in gripper.hand_boxes(0.06)}
    assert set(boxes) == {"palm", "palm_upper", "left_pad", "left_finger", "right_pad", "right_finger"}
    np.testing.assert_allclose(boxes["left_pad"].center, [0, 0.034, 0.1034])
    np.testing.assert_allclose(boxes["right_finger"].center, [0, -0.047, 0.0754])
    # inner pad faces at +-opening/2
    assert boxes["left_pad"].center[1] - boxes["left_pad"].size[1] / 2 == pytest.approx(0.03)
    np.testing.assert_allclose(boxes["palm_upper"].size, [0.044, 0.204, 0.056])
    with pytest.raises(ValueError):
        gripper.hand_boxes(0.09)


def test_points_in_hand():
    pts = np.array([[0, 0, 0.1034],        # between the pads: free
                    [0, 0.034, 0.1034],    # inside the left pad
                    [0, -0.047, 0.0754],   # inside the right finger body
                    [0, 0, 0.05],          # inside the upper palm
                    [0.1, 0, 0.1034]])     # beside the hand
    np.testing.assert_array_equal(gripper.points_in_hand(pts, 0.06), [False, True, True, True, False])
    assert gripper.points_in_hand(np.array([[0, 0.0295, 0.1034]]), 0.06, margin=0.001)[0]
