import numpy as np
import pytest
import torch

from grasping import gripper
from grasping.contact_graspnet import representation as rep

D = gripper.BASELINE_DEPTH


def test_hand_computed_top_down_grasp():
    # contact at the origin, baseline along +x, approach straight down (-z), width 4 cm
    c = torch.tensor([0.0, 0.0, 0.0], dtype=torch.float64)
    b, a = rep.baseline_and_approach(torch.tensor([2.0, 0, 0], dtype=torch.float64),
                                     torch.tensor([0.3, 0, -5.0], dtype=torch.float64))
    torch.testing.assert_close(b, torch.tensor([1.0, 0, 0], dtype=torch.float64))
    torch.testing.assert_close(a, torch.tensor([0.0, 0, -1], dtype=torch.float64))
    X = rep.grasp_poses(c, b, a, torch.tensor(0.04, dtype=torch.float64))
    expected = np.eye(4)
    expected[:3, :3] = np.column_stack([np.cross([1, 0, 0], [0, 0, -1]), [1, 0, 0], [0, 0, -1]])
    expected[:3, 3] = [0.02, 0.0, D]
    np.testing.assert_allclose(X.numpy(), expected, atol=1e-12)
    # the finger pads of G at +-w/2 on y and d on z land on the two contacts
    pads_G = np.array([[0, -0.02, D, 1], [0, 0.02, D, 1]])
    np.testing.assert_allclose((X.numpy() @ pads_G.T).T[:, :3], [[0, 0, 0], [0.04, 0, 0]], atol=1e-12)


def test_rotations_are_proper_for_a_batch_of_three():
    # batch size 3 is where torch.cross without dim= picks the wrong axis
    g = torch.Generator().manual_seed(0)
    z1, z2 = torch.randn(3, 3, generator=g), torch.randn(3, 3, generator=g)
    b, a = rep.baseline_and_approach(z1, z2)
    R = rep.grasp_rotations(b, a)
    torch.testing.assert_close(R.transpose(-1, -2) @ R, torch.eye(3).expand(3, 3, 3), atol=1e-6, rtol=0)
    torch.testing.assert_close(torch.linalg.det(R), torch.ones(3), atol=1e-6, rtol=0)
    for i in range(3):
        np.testing.assert_allclose(R[i, :, 0].numpy(), np.cross(b[i].numpy(), a[i].numpy()), atol=1e-6)


def test_width_bins_including_the_max_width_defect():
    edges = gripper.WIDTH_BIN_EDGES
    w = torch.tensor([0.0, edges[1] - 1e-6, edges[1], 0.05, 0.0799, 0.08, 0.1], dtype=torch.float64)
    assert rep.width_bins(w).tolist() == [0, 0, 1, 6, 9, 9, 9]
    labels = rep.width_bin_labels(w)
    assert labels.shape == (7, 10) and torch.all(labels.sum(-1) == 1)
    logits = torch.full((3, 10), -5.0)
    logits[0, 0], logits[1, 6], logits[2, 9] = 5.0, 5.0, 5.0
    torch.testing.assert_close(rep.widths_from_logits(logits),
                               torch.tensor([edges[1] / 2, (edges[6] + edges[7]) / 2, gripper.MAX_GRASP_WIDTH],
                                            dtype=torch.float32))


def test_labels_round_trip_from_either_contact():
    g = torch.Generator().manual_seed(1)
    b, a = rep.baseline_and_approach(torch.randn(6, 3, generator=g, dtype=torch.float64),
                                     torch.randn(6, 3, generator=g, dtype=torch.float64))
    c = torch.rand(6, 3, generator=g, dtype=torch.float64)
    w = torch.rand(6, generator=g, dtype=torch.float64) * 0.07
    X = rep.grasp_poses(c, b, a, w)
    z1, z2, X_again = rep.direction_labels(X, c, w)
    torch.testing.assert_close(z1, b)
    torch.testing.assert_close(z2, a)
    torch.testing.assert_close(X_again, X)
    # seen from the other contact, the baseline flips and the pose is the same grasp turned by pi about a
    other = c + w[:, None] * b
    z1o, _, X_other = rep.direction_labels(X, other, w)
    torch.testing.assert_close(z1o, -b)
    torch.testing.assert_close(X_other[:, :3, 3], X[:, :3, 3])
    torch.testing.assert_close(X_other[:, :3, :3], X[:, :3, :3] @ torch.diag(torch.tensor([-1.0, -1, 1],
                                                                                         dtype=torch.float64)))
    # predicted grasps from the label directions reproduce the pose (width from its bin)
    logits = 10 * rep.width_bin_labels(w) - 5
    X_pred, w_pred = rep.predicted_grasps(c, 3 * z1, 2 * z2 + 0.5 * z1, logits)
    torch.testing.assert_close(X_pred[:, :3, :3], X[:, :3, :3])
    assert torch.all((w_pred - w).abs() <= 0.0080)


def test_point_labels_propagate_within_radius_and_reanchor():
    b = torch.tensor([[0.0, 1, 0]], dtype=torch.float64)
    a = torch.tensor([[0.0, 0, -1]], dtype=torch.float64)
    contact = torch.tensor([[0.0, 0.0, 0.5]], dtype=torch.float64)
    X = rep.grasp_poses(contact, b, a, torch.tensor([0.03], dtype=torch.float64)).numpy()
    contacts = np.array([[0.0, 0.0, 0.5], [0.0, 0.03, 0.5]])          # both contacts of the grasp
    points = np.array([[0.0, 0.0, 0.503], [0.0, 0.0, 0.51], [0.002, 0.031, 0.5]])
    positive, X_lab, w_lab = rep.point_labels(points, contacts, np.repeat(X, 2, 0), np.array([0.03, 0.03]))
    assert positive.tolist() == [True, False, True]
    np.testing.assert_allclose(w_lab, [0.03, 0.0, 0.03])
    np.testing.assert_allclose(X_lab[0, :3, :3], X[0, :3, :3])
    np.testing.assert_allclose(X_lab[0, :3, 3], points[0] + [0, 0.015, D])
    np.testing.assert_allclose(X_lab[2, :3, 1], [0, -1, 0])   # baseline points back towards the first contact
    np.testing.assert_allclose(X_lab[1], np.eye(4))
    empty = rep.point_labels(points, np.zeros((0, 3)), np.zeros((0, 4, 4)), np.zeros(0))
    assert not empty[0].any()


@pytest.mark.parametrize("n", [1, 3, 7])
def test_poses_keep_leading_shape(n):
    c, z = torch.zeros(2, n, 3), torch.randn(2, n, 3)
    X, w = rep.predicted_grasps(c, z, torch.randn(2, n, 3), torch.randn(2, n, 10))
    assert X.shape == (2, n, 4, 4) and w.shape == (2, n)


def test_width_quantile_reads_the_upper_quantile_of_the_bins():
    from grasping.contact_graspnet.representation import widths_from_logits

    # sigmoid probabilities 0.5 on bins 1 and 6 and ~0 elsewhere: normalised, 0.5 up to bin 1 and 1.0 at 6
    logits = torch.full((1, 10), -30.0)
    logits[0, [1, 6]] = 0.0
    values = torch.as_tensor(gripper.WIDTH_BIN_VALUES)
    assert float(widths_from_logits(logits)) == pytest.approx(float(values[1]))           # argmax: the first
    assert float(widths_from_logits(logits, 0.4)) == pytest.approx(float(values[1]))
    assert float(widths_from_logits(logits, 0.6)) == pytest.approx(float(values[6]))
    top = torch.full((1, 10), -30.0)
    top[0, 9] = 5.0
    assert float(widths_from_logits(top, 0.99)) == pytest.approx(gripper.MAX_GRASP_WIDTH)   # clipped
