"""Contact-GraspNet training losses: top-k score BCE, score-weighted ADD-S, weighted width-bin BCE.

The score's target is the paper's (``score_target="contact"``: a label contact lies within 5 mm of the point)
or, with ``score_target="grasp"``, that contact AND the grasp the network itself predicts there (its rotation,
its width from the most confident bin) lies within ``grasp_tolerance`` ADD-S of a label grasp of the cloud
and opens at least to that label's width: the score then ranks the network's own grasps, not only the points
where some grasp exists. ``score_target="clear"`` asks in addition that the hand of that grasp, at the opening an
executor commands (its width + COMMAND_MARGIN), holds none of the input cloud's points (the network then learns
to score down grasps whose fingers or palm would enter what it sees).

The optional ``rank`` term (not in the paper) asks for what the network alone is used for, its highest-scored
grasp: per cloud, minus the log of the softmax mass of the score logits on the points the score's target calls
positive. The per-point BCE weighs every point alike; this term only moves the points that outrank the positives.

All poses are X_CG in the network's input frame C (metres); see :mod:`.representation`.
"""

import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from grasping import gripper
from grasping.contact_graspnet import representation as rep
from grasping.contact_graspnet.model import ContactGraspNetOutput

Tensor = torch.Tensor


@dataclass
class GraspTargets:
    """Labels at the M predicted points of each cloud: positive (B, M) bool, X (B, M, 4, 4) the label grasp
    re-anchored at the point (ignored at negatives), widths (B, M) contact widths in metres."""

    positive: Tensor
    X: Tensor
    widths: Tensor

    @classmethod
    def at_points(cls, positive: Tensor, X: Tensor, widths: Tensor, indices: Tensor) -> "GraspTargets":
        """Pick per-input-point labels (B, N), (B, N, 4, 4), (B, N) at the network's output indices (B, M)."""
        rows = torch.arange(indices.shape[0], device=indices.device)[:, None]
        return cls(positive[rows, indices], X[rows, indices], widths[rows, indices])


@dataclass
class LossWeights:
    """Weights of the total loss (paper: 1, 10, 1), the number of hardest score terms kept per cloud, and
    the weight of the optional direction cosine loss (0 in the paper; the public release has it as an
    option). ADD-S alone has a local minimum where the baseline points out of the object (the grasp then
    sits beside it); the cosine term removes it when few scenes constrain the network.

    ``direction_radius`` (m): 0 takes the direction term's approach target from the point's own label grasp;
    > 0 from the label grasp, among those of the positive points within that radius, whose approach is nearest
    the predicted one. Neighbouring points inherit grasps from different sides (approaches 20 deg apart
    within 1 cm on the procedural held-out views), and their mean is no grasp: the nearest mode is.

    ``add_s_weighting``: "score" (the paper) weighs each point's ADD-S by its predicted probability; "uniform"
    weighs every positive point alike. With ``score_target="clear"`` few positives score high (sigmoid 0.13 at
    the median), so the score-weighted term hands the pose heads about a tenth of its nominal weight."""

    score: float = 1.0
    add_s: float = 10.0
    width: float = 1.0
    direction: float = 0.0
    direction_radius: float = 0.0
    rank: float = 0.0
    add_s_weighting: str = "score"
    top_k: int = 512
    score_target: str = "contact"
    grasp_tolerance: float = 0.01

    def __post_init__(self):
        for name in ("score", "add_s", "width", "direction", "direction_radius", "rank", "grasp_tolerance"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise ValueError(f"loss.{name}: expected a finite number >= 0, got {value!r}")
        if not isinstance(self.top_k, int) or self.top_k < 1:
            raise ValueError(f"loss.top_k: expected an integer >= 1, got {self.top_k!r}")
        if self.score_target not in SCORE_TARGETS:
            raise ValueError(f"loss.score_target: expected one of {SCORE_TARGETS}, got {self.score_target!r}")
        if self.add_s_weighting not in ADD_S_WEIGHTINGS:
            raise ValueError(f"loss.add_s_weighting: expected one of {ADD_S_WEIGHTINGS}, got {self.add_s_weighting!r}")
        if self.score_target in ("grasp", "clear") and self.grasp_tolerance <= 0:
            raise ValueError(f"loss.grasp_tolerance: expected > 0 m, got {self.grasp_tolerance!r}")


SCORE_TARGETS = ("contact", "grasp", "clear")
ADD_S_WEIGHTINGS = ("score", "uniform")
CLEAR_MARGIN = 0.001
"""Depth (m) a cloud point must lie inside a hand box to count against a grasp (the depth noise of a camera)."""


def score_loss(score_logits: Tensor, positive: Tensor, top_k: int) -> Tensor:
    """Mean of the top_k largest per-point binary cross-entropies of each cloud (B, M), over the batch."""
    bce = F.binary_cross_entropy_with_logits(score_logits, positive.to(score_logits.dtype), reduction="none")
    return bce.topk(min(top_k, bce.shape[-1]), dim=-1).values.mean()


def rank_loss(score_logits: Tensor, positive: Tensor) -> Tensor:
    """Mean over the clouds with a positive point of logsumexp(all logits) - logsumexp(positive logits), (B, M):
    -log of the softmax probability that the highest-scored point is a positive; 0 when no cloud has one."""
    has = positive.any(dim=1)
    if not has.any():
        return score_logits.sum() * 0.0
    logits = score_logits[has]
    on = logits.masked_fill(~positive[has], float("-inf"))
    return (torch.logsumexp(logits, dim=1) - torch.logsumexp(on, dim=1)).mean()


def control_points(X: Tensor, symmetric: bool = False) -> Tensor:
    """The five gripper control points (..., 5, 3) of the poses X (..., 4, 4)."""
    v = gripper.SYMMETRIC_CONTROL_POINTS_G if symmetric else gripper.CONTROL_POINTS_G
    v = torch.as_tensor(v, dtype=X.dtype, device=X.device)
    return v @ X[..., :3, :3].transpose(-1, -2) + X[..., None, :3, 3]


def _nearest_label(X_pred: Tensor, X_gt: Tensor) -> Tensor:
    """(P, L) mean control-point distances of the poses X_pred (P, 4, 4) to the label poses X_gt (L, 4, 4),
    the smaller of the two symmetric forms."""
    pred = control_points(X_pred)
    distances = []
    for symmetric in (False, True):
        gt = control_points(X_gt, symmetric)
        distances.append(sum(torch.cdist(pred[:, k], gt[:, k]) for k in range(pred.shape[1])) / pred.shape[1])
    return torch.minimum(*distances)


def add_s_loss(out: ContactGraspNetOutput, targets: GraspTargets, weighting: str = "score") -> Tensor:
    """Score-weighted (``weighting="score"``) or plain (``"uniform"``) ADD-S over positive points.

    For each positive point, the predicted grasp (its rotation from z1, z2; its translation with the label
    width, the binned width being supervised by the width loss) is compared with every positive label
    grasp of the same cloud, in both symmetric forms; the mean control-point distance to the nearest one,
    times the predicted probability (or 1), is averaged over all positive points of the batch.
    """
    total = out.z1.new_zeros(())
    n_positive = 0
    for i in range(out.z1.shape[0]):
        pos = targets.positive[i]
        if not pos.any():
            continue
        b, a = rep.baseline_and_approach(out.z1[i, pos], out.z2[i, pos])
        X_pred = rep.grasp_poses(out.points[i, pos].to(b.dtype), b, a, targets.widths[i, pos].to(b.dtype))
        nearest = _nearest_label(X_pred, targets.X[i, pos].to(b.dtype)).min(dim=1).values
        if weighting == "score":
            nearest = torch.sigmoid(out.score_logits[i, pos]) * nearest
        total = total + nearest.sum()
        n_positive += int(pos.sum())
    return total / max(n_positive, 1)


def hand_clear(X: Tensor, openings: Tensor, cloud: Tensor, margin: float = CLEAR_MARGIN) -> Tensor:
    """(P,) bool: no point of ``cloud`` (N, 3) lies deeper than ``margin`` inside a collision box of the hand
    (gripper.hand_boxes: palm, pads, fingers) at pose X (P, 4, 4) and finger opening ``openings`` (P,), metres,
    all in one frame."""
    if len(X) == 0:
        return torch.ones(0, dtype=torch.bool, device=X.device)
    boxes = gripper.hand_boxes(0.0)
    centres = torch.as_tensor(np.array([b.center for b in boxes]), dtype=X.dtype, device=X.device)  # (6, 3)
    half = torch.as_tensor(np.array([b.size / 2 - margin for b in boxes]), dtype=X.dtype, device=X.device)
    # At opening o the pads and fingers move out by o / 2 along y (left +, right -).
    side = torch.as_tensor([0.0 if b.name.startswith("palm") else (1.0 if b.name.startswith("left") else -1.0)
                            for b in boxes], dtype=X.dtype, device=X.device)
    centres = centres.expand(len(X), -1, -1).clone()
    centres[..., 1] += side * openings[:, None] / 2
    p_G = (cloud[None] - X[:, None, :3, 3]) @ X[:, :3, :3]  # (P, N, 3)
    inside = ((p_G[:, None] - centres[:, :, None]).abs() <= half[None, :, None]).all(-1)  # (P, 6, N)
    return ~inside.flatten(1).any(-1)


def _own_grasps(out: ContactGraspNetOutput, i: int, pos: Tensor) -> tuple[Tensor, Tensor]:
    """The network's own grasps (X (P, 4, 4), widths (P,): most confident bin) at the points ``pos`` of cloud i."""
    b, a = rep.baseline_and_approach(out.z1[i, pos], out.z2[i, pos])
    widths = rep.widths_from_logits(out.width_logits[i, pos].to(b.dtype))
    return rep.grasp_poses(out.points[i, pos].to(b.dtype), b, a, widths), widths


@torch.no_grad()
def good_grasps(out: ContactGraspNetOutput, targets: GraspTargets, tolerance: float,
                cloud: Tensor | None = None) -> Tensor:
    """(B, M) bool: positive points whose predicted grasp, with its own width (most confident bin), lies within
    ``tolerance`` (m, mean control-point distance) of a positive label grasp of its cloud and opens, at
    ``gripper.COMMAND_MARGIN`` beyond its width, at least to that label grasp's width; given the input
    ``cloud`` (B, N, 3), also with its hand at that opening clear of the cloud's points (:func:`hand_clear`)."""
    near, opens = own_grasp_quality(out, targets, tolerance)
    good = near & opens
    return good if cloud is None else _clear_of_cloud(out, good, cloud)


def _clear_of_cloud(out: ContactGraspNetOutput, good: Tensor, cloud: Tensor) -> Tensor:
    """``good`` (B, M) bool, keeping only the points whose own grasp's hand, at its width + COMMAND_MARGIN, is
    clear of the input ``cloud`` (B, N, 3) (:func:`hand_clear`)."""
    good = good.clone()
    for i in range(out.z1.shape[0]):
        ok = good[i].clone()
        if ok.any():
            X_pred, widths = _own_grasps(out, i, ok)
            openings = (widths + gripper.COMMAND_MARGIN).clamp_max(gripper.MAX_OPENING)
            good[i, ok] = hand_clear(X_pred, openings, cloud[i].to(X_pred.dtype))
    return good


@torch.no_grad()
def own_grasp_quality(out: ContactGraspNetOutput, targets: GraspTargets, tolerance: float) -> tuple[Tensor, Tensor]:
    """(near (B, M), opens (B, M)) bool at the positive points (False elsewhere): the network's own grasp there
    (most confident width bin) lies within ``tolerance`` (m, mean control-point distance) of a positive label
    grasp of its cloud; its width + ``gripper.COMMAND_MARGIN`` reaches the width of that nearest label grasp."""
    near, opens = torch.zeros_like(targets.positive), torch.zeros_like(targets.positive)
    for i in range(out.z1.shape[0]):
        pos = targets.positive[i]
        if not pos.any():
            continue
        X_pred, widths = _own_grasps(out, i, pos)
        distance, j = _nearest_label(X_pred, targets.X[i, pos].to(X_pred.dtype)).min(dim=1)
        near[i, pos] = distance < tolerance
        opens[i, pos] = widths + gripper.COMMAND_MARGIN >= targets.widths[i, pos].to(X_pred.dtype)[j]
    return near, opens


def width_loss(width_logits: Tensor, targets: GraspTargets) -> Tensor:
    """Bin-weighted multi-label BCE of the width logits (B, M, 10) at positive points."""
    pos = targets.positive
    if not pos.any():
        return width_logits.sum() * 0.0
    logits = width_logits[pos]
    labels = rep.width_bin_labels(targets.widths[pos].to(logits.dtype))
    weights = torch.as_tensor(gripper.WIDTH_BIN_WEIGHTS, dtype=logits.dtype, device=logits.device)
    return (F.binary_cross_entropy_with_logits(logits, labels, reduction="none") * weights).mean()


def direction_loss(out: ContactGraspNetOutput, targets: GraspTargets, radius: float = 0.0) -> Tensor:
    """Mean over positive points of (1 - <b, b_label>) + (1 - <a, a_target>): b's target is the point's own
    label grasp; a's is its approach too (``radius`` 0), else the approach nearest the predicted one among the
    label grasps of the cloud's positive points within ``radius`` (m) of the point (its own included)."""
    pos = targets.positive
    if not pos.any():
        return out.z1.sum() * 0.0
    b, a = rep.baseline_and_approach(out.z1[pos], out.z2[pos])
    X = targets.X[pos].to(b.dtype)
    if radius <= 0:
        return (2.0 - (b * X[:, :3, 1]).sum(-1) - (a * X[:, :3, 2]).sum(-1)).mean()
    approach_cos = []
    start = 0
    for i in range(out.z1.shape[0]):  # neighbours within one cloud only
        n = int(pos[i].sum())
        if n == 0:
            continue
        ai, Xi = a[start:start + n], X[start:start + n]
        pts = out.points[i, pos[i]].to(b.dtype)
        cos = ai @ Xi[:, :3, 2].T                                   # (n, n): predicted vs label approaches
        near = torch.cdist(pts, pts) <= radius
        approach_cos.append(cos.masked_fill(~near, -2.0).max(dim=1).values)
        start += n
    return (2.0 - (b * X[:, :3, 1]).sum(-1) - torch.cat(approach_cos)).mean()


def contact_graspnet_loss(out: ContactGraspNetOutput, targets: GraspTargets,
                          weights: LossWeights = LossWeights(), cloud: Tensor | None = None) -> dict[str, Tensor]:
    """{"score", "add_s", "width", ["direction",] ["rank",] "good", "near", "opens", "top1_good", ["clear",
    "top1_clear",] "total"}: the terms and their weighted sum; ``good``, not part of the total, is the fraction of positive
    points whose predicted grasp counts as good (:func:`good_grasps` at ``grasp_tolerance``): how well the network
    places its own grasps, ``near`` and ``opens`` the fractions meeting each of its two conditions
    (:func:`own_grasp_quality`); with the input ``cloud`` (B, N, 3), ``clear`` is the fraction that are good with the hand clear
    of the cloud (the score's labels for ``score_target="clear"``, which needs the cloud). ``top1_good`` and
    ``top1_clear``: the fraction of clouds whose highest-scored point's grasp is good (and clear): what the
    network alone offers first."""
    tolerance = weights.grasp_tolerance or LossWeights.grasp_tolerance
    near_points, opens_points = own_grasp_quality(out, targets, tolerance)
    good_points = near_points & opens_points
    n_positive = targets.positive.sum().clamp_min(1)
    good = good_points.sum() / n_positive
    clear_points = None
    if cloud is not None:
        clear_points = _clear_of_cloud(out, good_points, cloud)
    elif weights.score_target == "clear":
        raise ValueError("loss.score_target 'clear' needs the input cloud (contact_graspnet_loss(..., cloud=))")
    score_labels = {"grasp": good_points, "clear": clear_points}.get(weights.score_target, targets.positive)
    terms = {
        "score": score_loss(out.score_logits, score_labels, weights.top_k),
        "add_s": add_s_loss(out, targets, weights.add_s_weighting),
        "width": width_loss(out.width_logits, targets),
    }
    total = weights.score * terms["score"] + weights.add_s * terms["add_s"] + weights.width * terms["width"]
    if weights.direction:
        terms["direction"] = direction_loss(out, targets, weights.direction_radius)
        total = total + weights.direction * terms["direction"]
    if weights.rank:
        terms["rank"] = rank_loss(out.score_logits, score_labels)
        total = total + weights.rank * terms["rank"]
    terms["total"] = total
    terms["good"] = good.to(total.dtype)
    terms["near"] = (near_points.sum() / n_positive).to(total.dtype)
    terms["opens"] = (opens_points.sum() / n_positive).to(total.dtype)
    best = out.score_logits.argmax(dim=1, keepdim=True)  # (B, 1) each cloud's highest-scored point
    terms["top1_good"] = good_points.gather(1, best).float().mean().to(total.dtype)
    if clear_points is not None:
        terms["clear"] = (clear_points.sum() / n_positive).to(total.dtype)
        terms["top1_clear"] = clear_points.gather(1, best).float().mean().to(total.dtype)
    return terms
