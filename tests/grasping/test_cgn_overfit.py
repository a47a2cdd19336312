"""Acceptance: the network overfits one synthetic scene with known grasps and then recovers them."""

import numpy as np
import pytest
import torch

from grasping.contact_graspnet import representation as rep
from grasping.contact_graspnet.inference import ContactGraspNetGenerator
from grasping.contact_graspnet.losses import GraspTargets, LossWeights, contact_graspnet_loss
from grasping.contact_graspnet.model import ContactGraspNet
from grasping.synthetic import Primitive, look_at, pose, render

BOXES = [Primitive("box", pose((0.0, -0.07, 0.04)), (0.04, 0.10, 0.08)),
         Primitive("box", pose((0.03, 0.08, 0.035), np.radians(30)), (0.06, 0.10, 0.07))]


def _known_grasps():
    """Top-down grasps across each box's local x, on a 3 mm grid of contact positions (world frame).

    Returns contacts (2G, 3), their grasps X_WG (2G, 4, 4) and widths (2G,): each grasp once per contact.
    """
    X, contacts, widths = [], [], []
    a = torch.tensor([0.0, 0.0, -1.0], dtype=torch.float64)
    for box in BOXES:
        sx, sy, sz = box.size
        R, p = box.X_WO[:3, :3], box.X_WO[:3, 3]
        b = R[:, 0]
        for y in np.arange(-sy / 2 + 0.01, sy / 2 - 0.01 + 1e-9, 0.003):
            for z in np.arange(0.015, sz - 0.005 + 1e-9, 0.003):
                c = p + R @ [-sx / 2, y, 0.0]
                c[2] = z
                X_WG = rep.grasp_poses(torch.tensor(c), torch.tensor(b), a, torch.tensor(sx)).numpy()
                X += [X_WG, X_WG]
                contacts += [c, c + sx * b]
                widths += [sx, sx]
    return np.array(contacts), np.array(X), np.array(widths)


def _rotation_error_deg(R_label, R):
    """Angle between R and the nearer of R_label and its half turn about the approach (same hand pose)."""
    errors = []
    for Rl in (R_label, R_label @ np.diag([-1.0, -1.0, 1.0])):
        cos = (np.trace(Rl.T @ R) - 1) / 2
        errors.append(np.degrees(np.arccos(np.clip(cos, -1, 1))))
    return min(errors)


@pytest.mark.slow
def test_overfit_one_scene_and_recover_its_grasps(small_config):
    X_WC = look_at(0.8 * np.array([-np.cos(np.radians(50)), 0, np.sin(np.radians(50))]), np.zeros(3))
    cloud = render(BOXES, X_WC, resolution=(320, 240), table_half_extent=(0.15, 0.2))
    contacts_W, X_WG, widths = _known_grasps()
    X_CW = np.linalg.inv(X_WC)
    contacts_C = contacts_W @ X_CW[:3, :3].T + X_CW[:3, 3]
    X_CG = X_CW @ X_WG
    positive, X_label, w_label = rep.point_labels(cloud.points_C, contacts_C, X_CG, widths)
    assert positive.sum() > 300

    cfg = small_config()
    net = ContactGraspNet(cfg).train()
    optimiser = torch.optim.Adam(net.parameters(), lr=3e-3)
    weights = LossWeights(direction=1.0)
    rng = np.random.default_rng(0)
    for _ in range(800):
        chosen = rng.choice(len(cloud.points_C), cfg.n_points, replace=False)
        mean = cloud.points_C[chosen].mean(axis=0)
        x = torch.tensor(cloud.points_C[chosen] - mean, dtype=torch.float32)[None]
        X_c = X_label[chosen].copy()
        X_c[:, :3, 3] -= mean
        out = net(x)
        targets = GraspTargets.at_points(torch.tensor(positive[chosen])[None],
                                         torch.tensor(X_c, dtype=torch.float32)[None],
                                         torch.tensor(w_label[chosen], dtype=torch.float32)[None], out.indices)
        terms = contact_graspnet_loss(out, targets, weights)
        optimiser.zero_grad()
        terms["total"].backward()
        optimiser.step()
    assert terms["add_s"].item() < 0.003 and terms["score"].item() < 0.1

    # recover the grasps through the generator, on a resampling it has not seen
    grasps = ContactGraspNetGenerator(net.eval()).predict(cloud.points_C, seed=12345)
    assert len(grasps) >= 10
    top = grasps.select(np.arange(10))
    dist = np.linalg.norm(top.contacts[:, None] - contacts_C[None], axis=-1)
    assert dist.min(axis=1).max() < 0.005, "top-scored contacts must lie on labelled contacts"
    on_box = set()
    for i in range(len(top)):
        j = np.flatnonzero(np.all(np.abs(cloud.points_C - top.contacts[i]) < 1e-6, axis=1))[0]
        assert positive[j]
        assert np.linalg.norm(top.X[i, :3, 3] - X_label[j, :3, 3]) < 0.01
        assert _rotation_error_deg(X_label[j, :3, :3], top.X[i, :3, :3]) < 10.0
        assert abs(top.widths[i] - w_label[j]) < 0.008
        on_box.add(cloud.segments[j])
    assert on_box == {1, 2}, "grasps on both boxes are recovered"

    # bfloat16 blocks (the default on CPUs with AMX) predict the same grasps as float32
    raw = {p: ContactGraspNetGenerator(net, precision=p).run_network(cloud.points_C, seed=7)[0]
           for p in ("float32", "bfloat16")}
    a, b = raw["float32"], raw["bfloat16"]
    assert np.abs(a.scores - b.scores).max() < 0.02
    confident = a.scores > 0.5
    assert confident.sum() >= 5
    cos = np.einsum("nij,nij->nj", a.X[confident, :3, :3], b.X[confident, :3, :3])
    assert np.degrees(np.arccos(np.clip(cos.min(), -1, 1))) < 0.5
    assert np.abs(a.X[confident, :3, 3] - b.X[confident, :3, 3]).max() < 0.001
