"""Grasp widths corrected on the observed cloud: widen and re-centre along the closing axis.

A contact grasp puts one finger at its contact c and the other at c + w b (b = +-y of G). A width
predicted too small (the network's widths are 8 mm bins, and its procedural training objects are thinner
on average than household ones) puts that second finger inside the object, where no opening of the hand
fixes it because the hand's centre sits too close to c. The observed points the fingers would sweep over
tell the width directly: those in the fingers' slab of G (|x| <= FINGER_HALF_DEPTH, z from the finger
bodies to the pad tips), connected to the contact along y (gaps < ``max_gap``), must lie between the
pads. :func:`refine_widths` widens a grasp to that extent and moves G along its y axis so the extent is
centred, but only where nothing else helps: a grasp whose extent fits its width, fits between the pads
of the fully open hand (the filter's and the evaluation's open-wide retry takes those), or exceeds
MAX_GRASP_WIDTH keeps its pose and width. (Widening every grasp to its extent made wide openings of
good rim and pinch grasps and lost picks.) Only translation along G's y changes: the approach, the
depth and the contact stay the network's.

A contact on an edge (the rim of a can seen from above) puts the pad centres on that edge, with half of
each pad beyond the object: the fingers close on the corner and slip off. :func:`seat_grasps` slides
such a grasp along its approach until the observed points of its object between the fingers reach at
least ``seat`` past the nearest of them, by at most ``max_slide``, where the hand stays clear of the
cloud (:func:`grasping.verify.check_grasps`).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.spatial import cKDTree

from grasping import gripper
from grasping.types import GraspSet
from grasping.verify import check_grasps

FINGER_HALF_DEPTH = 0.0105
"""[m] half of the finger body's extent along x of G (the pads are 0.009)."""
FINGER_Z = (0.0584, gripper.BASELINE_DEPTH + 0.009)
"""[m] z range in G swept by the fingers: bottom of the finger bodies to the tips of the pads."""
MAX_GAP = 0.01
"""[m] points further than this along y from the contact's cluster belong to something else."""


def refine_widths(grasps: GraspSet, points: np.ndarray, segments: np.ndarray | None = None,
                  max_gap: float = MAX_GAP) -> GraspSet:
    """``grasps`` with widths and positions corrected on ``points`` (N, 3), in the grasps' frame.

    With ``segments`` (N,) a grasp looks only at points of its own segment (``grasps.segment_ids``);
    a grasp with segment -1, or without segments, looks at all points. Scores, contacts, rotations and
    order are unchanged.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(grasps) == 0 or len(points) == 0:
        return grasps
    clouds = _SegmentClouds(points, segments)
    X, widths = grasps.X.copy(), grasps.widths.copy()
    # Every point the open hand's fingers can reach lies within this radius of the baseline's middle.
    radius = float(np.hypot(gripper.MAX_OPENING / 2 + max_gap + 0.02, FINGER_Z[1] - FINGER_Z[0]))
    half = gripper.MAX_OPENING / 2  # the fully open hand's pads, about its centre
    for i in range(len(grasps)):
        tree, P = clouds.of(grasps.segment_ids[i])
        if len(P) == 0:
            continue
        R, t = X[i, :3, :3], X[i, :3, 3]
        middle = t + gripper.BASELINE_DEPTH * R[:, 2]
        idx = tree.query_ball_point(middle, radius)
        if not idx:
            continue
        p_G = (P[idx] - t) @ R
        slab = (np.abs(p_G[:, 0]) <= FINGER_HALF_DEPTH) & (p_G[:, 2] >= FINGER_Z[0]) & (p_G[:, 2] <= FINGER_Z[1])
        y = np.sort(p_G[slab, 1])
        c_y = float((grasps.contacts[i] - t) @ R[:, 1])
        lo, hi = _cluster(y, c_y, max_gap)
        extent = hi - lo
        if extent <= widths[i] or extent > gripper.MAX_GRASP_WIDTH or (-half < lo and hi < half):
            continue
        X[i, :3, 3] = t + (lo + hi) / 2 * R[:, 1]
        widths[i] = extent
    return dataclasses.replace(grasps, X=X, widths=widths)


class _SegmentClouds:
    """The points a grasp of a segment looks at, with their KD-tree, built once per segment: those of its
    segment, or all ``points`` for segment -1 or without ``segments`` (N,)."""

    def __init__(self, points: np.ndarray, segments: np.ndarray | None):
        if segments is not None:
            segments = np.asarray(segments).reshape(-1)
            if len(segments) != len(points):
                raise ValueError(f"segments: expected {len(points)} labels, got {len(segments)}")
        self.points, self.segments = points, segments
        self._cache: dict[int, tuple[cKDTree, np.ndarray]] = {}

    def of(self, segment_id) -> tuple[cKDTree, np.ndarray]:
        s = int(segment_id) if self.segments is not None else -1
        if s not in self._cache:
            P = self.points if s < 0 else self.points[self.segments == s]
            self._cache[s] = (cKDTree(P), P)
        return self._cache[s]


def _cluster(y: np.ndarray, start: float, max_gap: float) -> tuple[float, float]:
    """The interval of sorted values ``y`` connected to ``start`` by steps below ``max_gap`` (``start``
    itself included)."""
    lo = hi = start
    if len(y) == 0:
        return lo, hi
    k = int(np.searchsorted(y, start))
    for v in y[k:]:  # upwards from start
        if v - hi > max_gap:
            break
        hi = max(hi, v)
    for v in y[:k][::-1]:  # downwards
        if lo - v > max_gap:
            break
        lo = min(lo, v)
    return lo, hi


def seat_grasps(grasps: GraspSet, points: np.ndarray, segments: np.ndarray | None = None, seat: float = 0.015,
                max_slide: float = 0.02, tries: int = 3, tree: cKDTree | None = None) -> GraspSet:
    """``grasps`` slid along their approach (z of G) so that their pad centres lie at least ``seat`` (m)
    beyond the nearest observed point of their object between the fingers (|x| <= FINGER_HALF_DEPTH,
    |y| <= width / 2 + 5 mm, from the palm to the pad tips), by at most ``max_slide`` (m).

    ``points`` (N, 3) in the grasps' frame; with ``segments`` (N,) a grasp looks only at its own segment
    (as :func:`refine_widths`). The slide is tried at full length, then in ``tries`` equal steps shorter;
    the longest at which the hand is clear of ``points`` (:func:`grasping.verify.check_grasps`) is kept,
    none if it is clear at none. Widths, scores, contacts, rotations and order are unchanged. ``tree``: a
    ``cKDTree(points)`` the caller already has.
    """
    if seat < 0 or max_slide < 0 or tries < 1:
        raise ValueError(f"need seat >= 0, max_slide >= 0 and tries >= 1, got {seat}, {max_slide}, {tries}")
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(grasps) == 0 or len(points) == 0 or max_slide == 0:
        return grasps
    clouds = _SegmentClouds(points, segments)
    need = np.zeros(len(grasps))
    radius = float(np.hypot(gripper.MAX_OPENING / 2 + 0.005 + FINGER_HALF_DEPTH, FINGER_Z[1]))
    for i in range(len(grasps)):
        own_tree, P = clouds.of(grasps.segment_ids[i])
        if len(P) == 0:
            continue
        R, t = grasps.X[i, :3, :3], grasps.X[i, :3, 3]
        idx = own_tree.query_ball_point(t + FINGER_Z[1] / 2 * R[:, 2], radius)
        if not idx:
            continue
        p_G = (P[idx] - t) @ R
        between = ((np.abs(p_G[:, 0]) <= FINGER_HALF_DEPTH) & (np.abs(p_G[:, 1]) <= grasps.widths[i] / 2 + 0.005)
                   & (p_G[:, 2] >= 0.0) & (p_G[:, 2] <= FINGER_Z[1]))
        if between.any():
            need[i] = p_G[between, 2].min() - (gripper.BASELINE_DEPTH - seat)
    slide = np.clip(need, 0.0, max_slide)
    X = grasps.X.copy()
    todo = slide > 0
    for k in range(tries, 0, -1):
        if not todo.any():
            break
        idx = np.flatnonzero(todo)
        moved = X[idx].copy()
        moved[:, :3, 3] += (slide[idx] * k / tries)[:, None] * moved[:, :3, 2]
        if tree is None:
            tree = cKDTree(points)
        clear = check_grasps(dataclasses.replace(grasps.select(idx), X=moved), points, tree=tree).clear
        X[idx[clear]] = moved[clear]
        todo[idx[clear]] = False
    return dataclasses.replace(grasps, X=X)
