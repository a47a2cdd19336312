"""Contact grasp representation: a contact point c, a baseline b, an approach a and a width w <-> X_CG.

All positions are metres in one frame C (the network's input frame), directions are unit vectors in C.
The gripper frame G is Drake's ``panda_hand`` frame (see :mod:`grasping.gripper`), so that
R_CG = [b x a, b, a]: the paper's R = [b, a x b, a] (closing direction on x) turned by -90 degrees about
the approach, which puts the closing direction on y. Base position t = c + (w/2) b - d a: the point
midway between the fingers, c + (w/2) b, lies d = BASELINE_DEPTH ahead of the base along a.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial import cKDTree

from grasping import gripper

Tensor = torch.Tensor

_EPS = 1e-12


def baseline_and_approach(z1: Tensor, z2: Tensor) -> tuple[Tensor, Tensor]:
    """Gram-Schmidt: b = z1/|z1|, a = (z2 - <b, z2> b) normalised; inputs and outputs (..., 3)."""
    b = z1 / z1.norm(dim=-1, keepdim=True).clamp_min(_EPS)
    a = z2 - (b * z2).sum(-1, keepdim=True) * b
    return b, a / a.norm(dim=-1, keepdim=True).clamp_min(_EPS)


def grasp_rotations(b: Tensor, a: Tensor) -> Tensor:
    """R_CG (..., 3, 3) with columns [b x a, b, a] for orthonormal b, a (..., 3)."""
    return torch.stack([torch.linalg.cross(b, a, dim=-1), b, a], dim=-1)


def grasp_poses(contacts: Tensor, b: Tensor, a: Tensor, widths: Tensor) -> Tensor:
    """X_CG (..., 4, 4) from contacts (..., 3), unit b and a (..., 3) and widths (...) in metres."""
    X = torch.zeros(*contacts.shape[:-1], 4, 4, dtype=contacts.dtype, device=contacts.device)
    X[..., :3, :3] = grasp_rotations(b, a)
    X[..., :3, 3] = contacts + widths.unsqueeze(-1) / 2 * b - gripper.BASELINE_DEPTH * a
    X[..., 3, 3] = 1.0
    return X


def widths_from_logits(width_logits: Tensor, quantile: float | None = None) -> Tensor:
    """Contact width (...) from the width logits (..., 10), at most MAX_GRASP_WIDTH: the value of the most
    confident bin (``quantile`` None, the paper), or of the first bin at which the bins' sigmoid
    probabilities, normalised to sum to one, reach ``quantile`` from below (an upper quantile of the
    network's own belief: a width one bin too small closes the hand on the object, one too large costs a
    few millimetres of travel)."""
    values = torch.as_tensor(gripper.WIDTH_BIN_VALUES, dtype=width_logits.dtype, device=width_logits.device)
    if quantile is None:
        return values[width_logits.argmax(-1)].clamp_max(gripper.MAX_GRASP_WIDTH)
    p = torch.sigmoid(width_logits)
    cdf = (p / p.sum(-1, keepdim=True).clamp_min(1e-12)).cumsum(-1)
    first = (cdf < quantile).sum(-1).clamp_max(len(gripper.WIDTH_BIN_VALUES) - 1)
    return values[first].clamp_max(gripper.MAX_GRASP_WIDTH)


def predicted_grasps(contacts: Tensor, z1: Tensor, z2: Tensor, width_logits: Tensor,
                     width_quantile: float | None = None) -> tuple[Tensor, Tensor]:
    """Head outputs -> (X_CG (..., 4, 4), widths (...)), the full 6-DoF grasps of the network
    (``width_quantile``: see :func:`widths_from_logits`)."""
    b, a = baseline_and_approach(z1, z2)
    widths = widths_from_logits(width_logits, width_quantile)
    return grasp_poses(contacts, b, a, widths), widths


def width_bins(widths: Tensor) -> Tensor:
    """Bin index (...) of each width: bins are half-open [e_i, e_i+1), widths >= the max fall in the last."""
    inner = torch.as_tensor(gripper.WIDTH_BIN_EDGES[1:-1], dtype=widths.dtype, device=widths.device)
    return torch.bucketize(widths, inner, right=True)


def width_bin_labels(widths: Tensor) -> Tensor:
    """One-hot width-bin targets (..., 10) for widths (...) in metres."""
    return torch.nn.functional.one_hot(width_bins(widths), len(gripper.WIDTH_BIN_VALUES)).to(widths.dtype)


def direction_labels(X_CG: Tensor, contacts: Tensor, widths: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Targets of one grasp seen from one of its contacts: (z1 = b, z2 = a, X_CG re-anchored at the contact).

    X_CG (..., 4, 4), contacts (..., 3), widths (...). b is the gripper's +-y axis that points from the
    contact towards the point between the fingers (the hand is symmetric under a half turn about a);
    the returned pose uses that b and t = c + (w/2) b - d a.
    """
    R = X_CG[..., :3, :3]
    y, a = R[..., :, 1], R[..., :, 2]
    middle = X_CG[..., :3, 3] + gripper.BASELINE_DEPTH * a
    sign = torch.where(((middle - contacts) * y).sum(-1, keepdim=True) < 0, -1.0, 1.0).to(y.dtype)
    b = sign * y
    return b, a, grasp_poses(contacts, b, a, widths)


def point_labels(points: np.ndarray, contacts: np.ndarray, X_CG: np.ndarray, widths: np.ndarray,
                 radius: float = 0.005) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-point labels of a cloud from ground-truth grasp contacts (the paper's label propagation).

    points (N, 3); contacts (G, 3) with the grasp X_CG (G, 4, 4) and width (G,) each belongs to (list a
    grasp once per contact). A point is positive if a contact lies within ``radius``; it inherits the
    nearest contact's grasp re-anchored at the point. Returns (positive (N,) bool, X (N, 4, 4), widths
    (N,)); X is the identity and the width 0 at negatives.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    n = len(points)
    positive = np.zeros(n, dtype=bool)
    X = np.tile(np.eye(4), (n, 1, 1))
    w = np.zeros(n)
    if len(contacts) == 0 or n == 0:
        return positive, X, w
    dist, nearest = cKDTree(np.asarray(contacts, dtype=np.float64)).query(points, distance_upper_bound=radius)
    positive = dist < radius
    j = nearest[positive]
    if positive.any():
        w[positive] = np.asarray(widths, dtype=np.float64)[j]
        _, _, X_pos = direction_labels(torch.from_numpy(np.asarray(X_CG, dtype=np.float64)[j]),
                                       torch.from_numpy(points[positive]), torch.from_numpy(w[positive]))
        X[positive] = X_pos.numpy()
    return positive, X, w
