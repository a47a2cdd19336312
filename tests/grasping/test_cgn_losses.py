import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from grasping import gripper
from grasping.contact_graspnet import representation as rep
from grasping.contact_graspnet.losses import (
    GraspTargets,
    LossWeights,
    add_s_loss,
    contact_graspnet_loss,
    control_points,
    good_grasps,
    hand_clear,
    rank_loss,
    score_loss,
)
from grasping.contact_graspnet.model import ContactGraspNet, ContactGraspNetOutput


def _scene(b=2, m=40, seed=0):
    g = torch.Generator().manual_seed(seed)
    points = torch.rand(b, m, 3, generator=g)
    positive = torch.rand(b, m, generator=g) < 0.5
    z1, z2 = torch.randn(b, m, 3, generator=g), torch.randn(b, m, 3, generator=g)
    widths = torch.rand(b, m, generator=g) * 0.07
    bb, aa = rep.baseline_and_approach(z1, z2)
    X = rep.grasp_poses(points, bb, aa, widths)
    return points, positive, z1, z2, widths, GraspTargets(positive, X, widths)


def _output(points, z1, z2, score_logits, width_logits):
    b, m, _ = points.shape
    return ContactGraspNetOutput(points, torch.arange(m).expand(b, m), score_logits, z1, z2, width_logits)


def test_perfect_prediction_gives_zero_add_s_and_small_total():
    points, positive, z1, z2, widths, targets = _scene()
    logits = torch.where(positive, 20.0, -20.0)
    width_logits = 40 * rep.width_bin_labels(widths) - 20
    out = _output(points, 2.5 * z1, z2, logits, width_logits)
    terms = contact_graspnet_loss(out, targets)
    assert terms["add_s"].item() < 1e-6
    assert terms["score"].item() < 1e-6 and terms["width"].item() < 1e-6 and terms["total"].item() < 1e-5


def test_symmetric_grasp_gives_the_same_loss():
    points, positive, z1, z2, widths, targets = _scene(seed=1)
    noisy_z1 = z1 + 0.3 * torch.randn_like(z1)
    logits = torch.zeros_like(widths)
    out = _output(points, noisy_z1, z2, logits, torch.zeros(*widths.shape, 10))
    # the same grasps seen as their half-turn twins: X R_z(pi), i.e. control points swapped
    R_pi = torch.diag(torch.tensor([-1.0, -1.0, 1.0]))
    X_twin = targets.X.clone()
    X_twin[..., :3, :3] = targets.X[..., :3, :3] @ R_pi
    twin = GraspTargets(targets.positive, X_twin, targets.widths)
    torch.testing.assert_close(control_points(X_twin), control_points(targets.X, symmetric=True))
    a, b = add_s_loss(out, targets), add_s_loss(out, twin)
    assert a.item() > 1e-3
    torch.testing.assert_close(a, b)


def test_add_s_hand_computed_value():
    # one positive point (the origin, width 4 cm, approach +z) whose label baseline is +y and whose
    # predicted baseline is +x: the prediction is the label turned by -pi/2 about the approach axis
    points = torch.zeros(1, 1, 3)
    a = torch.tensor([[[0.0, 0, 1]]])
    w = torch.full((1, 1), 0.04)
    X = rep.grasp_poses(points, torch.tensor([[[0.0, 1, 0]]]), a, w)
    targets = GraspTargets(torch.ones(1, 1, dtype=torch.bool), X, w)
    out = _output(points, torch.tensor([[[1.0, 0, 0]]]), a, torch.zeros(1, 1), torch.zeros(1, 1, 10))
    d = gripper.BASELINE_DEPTH
    v = torch.as_tensor(gripper.CONTROL_POINTS_G, dtype=torch.float32)
    R_pred = torch.tensor([[0.0, 1, 0], [-1, 0, 0], [0, 0, 1]])      # columns [b x a, b, a] = [-y, x, z]
    pred = v @ R_pred.T + torch.tensor([0.02, 0, -d])
    label = v + torch.tensor([0, 0.02, -d])
    label_twin = torch.as_tensor(gripper.SYMMETRIC_CONTROL_POINTS_G, dtype=torch.float32) + torch.tensor([0, 0.02, -d])
    expected = min((pred - label).norm(dim=1).mean(), (pred - label_twin).norm(dim=1).mean()).item()
    assert expected > 0.02
    assert abs(add_s_loss(out, targets).item() - 0.5 * expected) < 1e-6   # weighted by sigmoid(0) = 0.5
    assert abs(add_s_loss(out, targets, "uniform").item() - expected) < 1e-6
    out.score_logits.fill_(-20.0)                                          # a positive scored near 0
    assert add_s_loss(out, targets).item() < 1e-8
    assert abs(add_s_loss(out, targets, "uniform").item() - expected) < 1e-6


def test_score_loss_keeps_the_hardest_k():
    logits = torch.tensor([[10.0, -10.0, 0.0, 3.0]])
    positive = torch.tensor([[False, True, True, True]])
    bce = torch.nn.functional.binary_cross_entropy_with_logits(logits, positive.float(), reduction="none")
    torch.testing.assert_close(score_loss(logits, positive, 2), bce[0].sort(descending=True).values[:2].mean())
    torch.testing.assert_close(score_loss(logits, positive, 512), bce.mean())


def test_rank_loss_is_minus_the_log_softmax_mass_on_the_positives():
    logits = torch.tensor([[2.0, 0.0, 1.0, -1.0], [0.0, 0.0, 0.0, 0.0], [5.0, 1.0, 1.0, 1.0]])
    positive = torch.tensor([[False, True, True, False], [True, False, False, False], [False] * 4])
    p = torch.softmax(logits[:2], dim=1)
    expected = -torch.log(torch.stack([p[0, 1] + p[0, 2], p[1, 0]])).mean()  # the cloud without one is left out
    torch.testing.assert_close(rank_loss(logits, positive), expected)
    # it falls as a positive overtakes the top-scored negative, and is 0 without any positive
    higher = logits.clone()
    higher[0, 2] = 3.0
    assert rank_loss(higher, positive) < rank_loss(logits, positive)
    assert rank_loss(logits, torch.zeros_like(positive)).item() == 0.0


def test_rank_term_enters_the_total_only_when_weighted():
    points, _, z1, z2, widths, targets = _scene()
    out = _output(points, z1, z2, torch.randn(2, 40, generator=torch.Generator().manual_seed(1)), torch.zeros(2, 40, 10))
    plain = contact_graspnet_loss(out, targets)
    ranked = contact_graspnet_loss(out, targets, LossWeights(rank=2.0))
    assert "rank" not in plain and ranked["rank"].item() > 0.0
    torch.testing.assert_close(ranked["total"], plain["total"] + 2.0 * ranked["rank"])
    torch.testing.assert_close(ranked["rank"], rank_loss(out.score_logits, targets.positive))


def test_no_positives_is_finite():
    points, _, z1, z2, widths, targets = _scene()
    none = GraspTargets(torch.zeros_like(targets.positive), targets.X, widths)
    terms = contact_graspnet_loss(_output(points, z1, z2, torch.zeros_like(widths), torch.zeros(2, 40, 10)), none)
    assert terms["add_s"].item() == 0 and terms["width"].item() == 0 and torch.isfinite(terms["total"])


def test_gradients_reach_every_head(small_config):
    net = ContactGraspNet(small_config()).train()
    pts = torch.rand(1, 1024, 3) * 0.3
    out = net(pts)
    m = out.points.shape[1]
    positive = torch.zeros(1, m, dtype=torch.bool)
    positive[0, ::3] = True
    widths = torch.full((1, m), 0.03)
    X = rep.grasp_poses(out.points.detach(), torch.tensor([1.0, 0, 0]).expand(1, m, 3),
                        torch.tensor([0.0, 0, 1]).expand(1, m, 3), widths)
    terms = contact_graspnet_loss(out, GraspTargets(positive, X, widths), LossWeights(top_k=64))
    terms["total"].backward()
    for head in (net.score_head, net.z1_head, net.z2_head, net.width_head):
        for name, p in head.named_parameters():
            assert p.grad is not None and p.grad.abs().sum() > 0, name
    assert net.set_abstraction[0][0].linears[0].weight.grad.abs().sum() > 0


def test_targets_at_points_picks_rows():
    positive = torch.tensor([[True, False, True]])
    X = torch.eye(4).expand(1, 3, 4, 4).clone()
    X[0, 2, 0, 3] = 7.0
    t = GraspTargets.at_points(positive, X, torch.tensor([[0.01, 0.02, 0.03]]), torch.tensor([[2, 1]]))
    assert t.positive.tolist() == [[True, False]] and t.X[0, 0, 0, 3] == 7.0 and t.widths[0, 1] == 0.02


def test_direction_loss_is_zero_when_aligned_and_two_when_baseline_flips():
    points, positive, z1, z2, widths, targets = _scene(seed=2)
    zeros = torch.zeros_like(widths)
    aligned = contact_graspnet_loss(_output(points, z1, z2, zeros, torch.zeros(2, 40, 10)), targets,
                                    LossWeights(direction=1.0))
    assert aligned["direction"].item() < 1e-6
    flipped = contact_graspnet_loss(_output(points, -z1, z2, zeros, torch.zeros(2, 40, 10)), targets,
                                    LossWeights(direction=0.5))
    assert abs(flipped["direction"].item() - 2.0) < 1e-5
    paper = contact_graspnet_loss(_output(points, -z1, z2, zeros, torch.zeros(2, 40, 10)), targets)
    assert "direction" not in paper
    torch.testing.assert_close(flipped["total"], paper["total"] + 0.5 * flipped["direction"])


def test_direction_radius_takes_the_nearest_approach_among_neighbouring_labels():
    """Two points 5 mm apart inherit grasps from opposite sides (approach +x and -x, one baseline): a prediction
    approaching from -x at the first point misses its own label's approach by 180 deg, but with a 1 cm radius
    it meets its neighbour's; a point 5 cm away lends nothing."""
    points = torch.tensor([[[0.0, 0.0, 0.0], [0.0, 0.005, 0.0], [0.0, 0.05, 0.0]]])
    b = torch.tensor([[0.0, 0.0, 1.0]] * 3)[None]
    a_label = torch.tensor([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])[None]
    widths = torch.full((1, 3), 0.03)
    X = rep.grasp_poses(points, b, a_label, widths)
    positive = torch.tensor([[True, True, True]])
    targets = GraspTargets(positive, X, widths)
    z2 = torch.tensor([[[-1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]])   # 0: its neighbour's side
    out = _output(points, b.clone(), z2, torch.zeros(1, 3), torch.zeros(1, 3, 10))
    own = contact_graspnet_loss(out, targets, LossWeights(direction=1.0))["direction"].item()
    nearest = contact_graspnet_loss(out, targets, LossWeights(direction=1.0, direction_radius=0.01))["direction"]
    assert own == pytest.approx((2.0 + 0.0 + 2.0) / 3, abs=1e-6)          # points 0 and 2 opposite their labels
    assert nearest.item() == pytest.approx((0.0 + 0.0 + 2.0) / 3, abs=1e-6)  # point 2 has no neighbour within 1 cm
    two = GraspTargets(torch.cat([positive, positive]), torch.cat([X, X]), torch.cat([widths, widths]))
    both = _output(torch.cat([points, points]), torch.cat([b, b]), torch.cat([z2, z2]), torch.zeros(2, 3),
                   torch.zeros(2, 3, 10))
    assert contact_graspnet_loss(both, two, LossWeights(direction=1.0, direction_radius=0.01))["direction"].item() \
        == pytest.approx(nearest.item(), abs=1e-6)   # clouds of a batch keep to their own neighbours


def test_good_grasps_needs_the_pose_and_the_opening():
    points, positive, z1, z2, widths, targets = _scene(seed=3)
    width_logits = 40 * rep.width_bin_labels(widths) - 20  # the label's own bin
    exact = _output(points, z1, z2, torch.zeros_like(widths), width_logits)
    good = good_grasps(exact, targets, tolerance=0.01)
    # the binned width moves the base by at most half a bin along b: within 1 cm, and opens wide enough
    assert torch.equal(good, positive)
    turned = _output(points, -torch.cross(z1, z2, dim=-1), z2, torch.zeros_like(widths), width_logits)
    assert not good_grasps(turned, targets, tolerance=0.01).any()  # baseline turned 90 deg about the approach
    narrow = _output(points, z1, z2, torch.zeros_like(widths), torch.zeros_like(width_logits).index_fill_(-1,
                     torch.tensor([0]), 5.0))
    wide_labels = targets.widths > gripper.WIDTH_BIN_VALUES[0] + gripper.COMMAND_MARGIN + 0.02
    assert not (good_grasps(narrow, targets, tolerance=1.0) & wide_labels).any()  # 4 mm cannot open to them


def test_grasp_score_target_labels_only_good_grasps():
    points, positive, z1, z2, widths, targets = _scene(seed=4)
    width_logits = 40 * rep.width_bin_labels(widths) - 20
    logits = torch.where(positive, 20.0, -20.0)
    good_out = _output(points, z1, z2, logits, width_logits)
    bad_out = _output(points, -torch.cross(z1, z2, dim=-1), z2, logits, width_logits)
    weights = LossWeights(score_target="grasp", grasp_tolerance=0.01)
    assert contact_graspnet_loss(good_out, targets, weights)["score"].item() < 1e-6
    bad = contact_graspnet_loss(bad_out, targets, weights)
    assert bad["score"].item() > 5 and bad["good"].item() == 0.0  # confident scores on grasps that are wrong
    paper = contact_graspnet_loss(bad_out, targets)
    assert paper["score"].item() < 1e-6 and paper["good"].item() == 0.0  # the paper's target ignores the pose
    assert contact_graspnet_loss(good_out, targets)["good"].item() == 1.0  # which every run logs
    assert contact_graspnet_loss(good_out, targets)["top1_good"].item() == 1.0
    assert contact_graspnet_loss(good_out, targets)["near"].item() == contact_graspnet_loss(
        good_out, targets)["opens"].item() == 1.0
    wrong_pose = contact_graspnet_loss(bad_out, targets)
    assert wrong_pose["near"].item() == 0.0 and wrong_pose["opens"].item() > 0.9  # the pose fails, the widths hold
    narrow = contact_graspnet_loss(_output(points, z1, z2, logits, torch.full_like(width_logits, -20.0).index_fill(
        -1, torch.tensor([0]), 20.0)), targets)  # every width the first bin (4 mm)
    wide = targets.widths[targets.positive] > gripper.WIDTH_BIN_VALUES[0] + gripper.COMMAND_MARGIN
    assert narrow["opens"].item() == pytest.approx(1 - wide.float().mean().item())
    assert contact_graspnet_loss(bad_out, targets)["top1_good"].item() == 0.0
    # the highest score on a negative point: the network's first grasp is not good, whatever the others are
    first_negative = torch.where(positive, 10.0, -20.0)
    first_negative[0, int(torch.nonzero(~positive[0])[0, 0])] = 30.0
    mixed = contact_graspnet_loss(_output(points, z1, z2, first_negative, width_logits), targets)
    assert mixed["good"].item() == 1.0 and mixed["top1_good"].item() == pytest.approx(
        1 - 1 / positive.shape[0])


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), opening=st.floats(0.0, gripper.MAX_OPENING))
def test_hand_clear_agrees_with_the_hand_boxes(seed, opening):
    """hand_clear (torch, batched) says what gripper.points_in_hand says for every pose: clear iff no point in a box."""
    rng = np.random.default_rng(seed)
    X = np.tile(np.eye(4), (4, 1, 1))
    X[:, :3, :3] = Rotation.random(4, random_state=seed).as_matrix()
    X[:, :3, 3] = rng.uniform(-0.05, 0.05, (4, 3))
    cloud = rng.uniform(-0.15, 0.15, (300, 3))
    openings = np.full(4, opening)
    got = hand_clear(torch.from_numpy(X), torch.from_numpy(openings), torch.from_numpy(cloud), margin=0.0)
    expected = [not gripper.points_in_hand((cloud - x[:3, 3]) @ x[:3, :3], opening).any() for x in X]
    assert got.tolist() == expected


def test_clear_score_target_labels_only_grasps_whose_hand_misses_the_cloud():
    """A point inside the left pad of the exact label grasps makes those grasps not clear: their score label is
    0 under score_target clear, 1 under grasp; a point 5 mm inside the pad counts, one 0.5 mm inside does not."""
    points, positive, z1, z2, widths, targets = _scene(b=1, seed=5)
    width_logits = 40 * rep.width_bin_labels(widths) - 20
    out = _output(points, z1, z2, torch.where(positive, 20.0, -20.0), width_logits)
    i = int(torch.nonzero(positive[0])[0, 0])
    X_pred, w_pred = rep.predicted_grasps(points[0, i], z1[0, i], z2[0, i], width_logits[0, i])
    q = float(min(w_pred + gripper.COMMAND_MARGIN, gripper.MAX_OPENING)) / 2
    far = torch.full((1, 1, 3), 100.0)

    def in_pad(depth):  # a point `depth` inside the left pad's inner face, at the pad's centre height
        p_G = torch.tensor([0.0, q + depth, gripper.BASELINE_DEPTH], dtype=X_pred.dtype)
        return (X_pred[:3, :3] @ p_G + X_pred[:3, 3]).reshape(1, 1, 3).to(points.dtype)

    clear = LossWeights(score_target="clear", grasp_tolerance=0.01)
    free = contact_graspnet_loss(out, targets, clear, cloud=far)
    assert free["clear"].item() == free["good"].item() == 1.0 and free["score"].item() < 1e-6
    assert free["top1_clear"].item() == 1.0
    hit = good_grasps(out, targets, 0.01, cloud=in_pad(0.005))
    assert not hit[0, i] and hit.sum() >= 1
    assert good_grasps(out, targets, 0.01, cloud=in_pad(0.0005))[0, i]  # within the noise margin
    assert contact_graspnet_loss(out, targets, clear, cloud=in_pad(0.005))["score"].item() > 0.0
    with pytest.raises(ValueError, match="'clear' needs the input cloud"):
        contact_graspnet_loss(out, targets, clear)


@pytest.mark.parametrize("field, value", [("score_target", "pose"), ("grasp_tolerance", float("nan")),
                                          ("add_s", -1.0), ("top_k", 0), ("score", float("inf")),
                                          ("rank", float("nan")), ("direction_radius", -0.01),
                                          ("add_s_weighting", "confidence")])
def test_loss_weights_refuse_bad_values(field, value):
    with pytest.raises(ValueError, match=f"loss.{field}"):
        LossWeights(**{field: value})
