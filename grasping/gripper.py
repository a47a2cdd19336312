"""Franka Panda hand constants shared by every grasp module.

Frame G is the gripper base frame, identical to Drake's ``panda_hand`` body frame: z = approach
direction (base towards the fingertips), y = closing direction (the fingers slide along +-y, the left
finger at +y), x = y cross z. All lengths are metres.

Contact-GraspNet's public release places the fingers along x; its control points are given here rotated
by +90 degrees about z, (x, y, z)_paper -> (-y, x, z)_G, which is the same physical hand.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MAX_OPENING = 0.08
"""Largest distance between the finger pads."""
COMMAND_MARGIN = 0.01
"""Opening an executor commands beyond a grasp's contact width (m, capped at MAX_OPENING): the opening at
which pickplace's planner checks the hand, the annotation labels a candidate and grasping.evaluate and
grasping.verify check a prediction. It covers the width bins' quantisation (a bin stands for widths up to
4 mm either side)."""
EXTRA_OPENING = 0.005
"""Smallest clearance left beside a reported contact width: see MAX_GRASP_WIDTH and opening_for_width."""
MAX_GRASP_WIDTH = MAX_OPENING - EXTRA_OPENING
"""Largest contact width a generator reports, so that width + EXTRA_OPENING fits the hand."""
BASELINE_DEPTH = 0.1034
"""d: distance along z from the origin of G to the finger-pad centre line (the grasp baseline)."""

WIDTH_BIN_EDGES = np.array([0.0, 0.00794435, 0.0158887, 0.02383305, 0.0317774, 0.03972175,
                            0.0476661, 0.05561045, 0.0635548, 0.07149914, 0.08])
"""Edges of the 10 contact-width bins over [0, MAX_OPENING]."""
WIDTH_BIN_VALUES = np.concatenate([(WIDTH_BIN_EDGES[:-2] + WIDTH_BIN_EDGES[1:-1]) / 2, [MAX_OPENING]])
"""Width a bin stands for: its midpoint, the last bin MAX_OPENING (clipped to MAX_GRASP_WIDTH on use)."""
WIDTH_BIN_WEIGHTS = np.array([0.1665, 0.2149, 0.3703, 0.5562, 0.7512, 0.9394, 1.0782, 1.1942, 1.5573, 3.1716])
"""Per-bin loss weights, anti-proportional to the bin frequencies of ACRONYM."""

CONTROL_POINTS_G = np.array([
    [0.0, 0.0, 0.0],
    [6e-5, 0.052687, 0.075273],
    [-6e-5, -0.052687, 0.075273],
    [6e-5, 0.052687, 0.105273],
    [-6e-5, -0.052687, 0.105273],
])
"""The five ADD-S points in G: base origin, then left/right finger at the knuckle and at the tip height."""
SYMMETRIC_CONTROL_POINTS_G = CONTROL_POINTS_G[[0, 2, 1, 4, 3]]
"""The control points of the same hand rotated by pi about z (left and right swapped)."""


def opening_for_width(width: np.ndarray | float) -> np.ndarray:
    """The tightest opening for a contact width: width + EXTRA_OPENING, within [0, MAX_OPENING] (executors
    command width + COMMAND_MARGIN)."""
    return np.clip(np.asarray(width, dtype=np.float64) + EXTRA_OPENING, 0.0, MAX_OPENING)


@dataclass(frozen=True)
class Box:
    """An axis-aligned box in G: centre (3,) and full edge lengths (3,), metres."""

    name: str
    center: np.ndarray
    size: np.ndarray

    def contains(self, points_G: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """(N,) mask of the points (N, 3) in G inside the box grown by ``margin`` on every side."""
        half = self.size / 2 + margin
        return np.all(np.abs(np.asarray(points_G) - self.center) <= half, axis=-1)


def hand_boxes(opening: float) -> list[Box]:
    """Collision boxes of the simulated hand in G for a finger opening in [0, MAX_OPENING].

    Two palm boxes, then for each finger (left at +y, right mirrored) its pad and its body; each finger's
    inner pad face sits at y = +-opening/2.
    """
    if not 0.0 <= opening <= MAX_OPENING + 1e-9:
        raise ValueError(f"opening must lie in [0, {MAX_OPENING}] m, got {opening}")
    q = opening / 2
    boxes = [
        Box("palm", np.array([0.0, 0.0, 0.0]), np.array([0.063, 0.208, 0.02])),
        Box("palm_upper", np.array([0.0, 0.0, 0.038]), np.array([0.044, 0.204, 0.056])),
    ]
    for side, sign in (("left", 1.0), ("right", -1.0)):
        boxes.append(Box(f"{side}_pad", np.array([0.0, sign * (q + 0.004), BASELINE_DEPTH]),
                         np.array([0.018, 0.008, 0.018])))
        boxes.append(Box(f"{side}_finger", np.array([0.0, sign * (q + 0.017), 0.0754]),
                         np.array([0.021, 0.018, 0.034])))
    return boxes


def points_in_hand(points_G: np.ndarray, opening: float, margin: float = 0.0) -> np.ndarray:
    """(N,) mask of the points (N, 3) in G that lie inside any hand box (grown by ``margin``)."""
    points_G = np.asarray(points_G, dtype=np.float64).reshape(-1, 3)
    inside = np.zeros(len(points_G), dtype=bool)
    for box in hand_boxes(opening):
        inside |= box.contains(points_G, margin)
    return inside
