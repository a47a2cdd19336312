"""Check predicted grasps against the observed cloud they came from (not in the Contact-GraspNet paper).

A network trained on few scenes places some confident grasps where the cloud itself says they cannot
work. Two checks need nothing but the cloud (any frame; grasps X in the same frame, G as in
:mod:`grasping.gripper`):

- ``clear``: no observed point (any object, the table) lies inside the hand's collision boxes, grown by
  ``margin``, at the opening an executor commands, width + ``opening_margin`` (capped at the hand's
  ``MAX_OPENING``), or fully open (the planner retries fully open the same way). Points between the
  fingers are the object being grasped and never collide. With ``shadow_depth`` (needs the cloud in the
  camera frame C, camera at the origin), the space hidden behind each observed point of a segment counts
  as occupied too, up to that depth along the camera ray: ``shadow_depth`` behind the points of other
  segments (an occluded neighbour, the unseen part of one), ``own_shadow_depth`` behind those of the
  grasp's own segment (whose far side the fingers must reach around).
- ``friction``: the surface normal at the grasp's contact point (PCA of its ``k`` nearest observed points)
  lies inside the friction cone of the closing axis (``|<n, y_G>| >= cos(atan(mu))``). The far contact is
  usually unseen and is not checked.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from grasping import gripper
from grasping.cloud import pca_normals
from grasping.types import GraspSet

FRICTION = 0.5
"""Coefficient of the friction cone (the annotation's)."""


def _bounding_sphere() -> tuple[float, float]:
    """(z of the centre on G's z axis, radius) of a sphere holding every corner of the fully open hand's boxes."""
    signs = 2 * np.array(list(np.ndindex(2, 2, 2))) - 1
    corners = np.concatenate([b.center + b.size / 2 * signs for b in gripper.hand_boxes(gripper.MAX_OPENING)])
    z = (corners[:, 2].min() + corners[:, 2].max()) / 2
    return float(z), float(np.linalg.norm(corners - [0.0, 0.0, z], axis=1).max())


_REACH_Z, _REACH = _bounding_sphere()


@dataclass(frozen=True)
class CloudChecks:
    """Per-grasp results (N,) of :func:`check_grasps`."""

    clear: np.ndarray
    """The hand is clear of the cloud at the commanded opening or fully open."""
    opening: np.ndarray
    """[m] the opening ``clear`` holds for (the commanded one, else MAX_OPENING); NaN where not clear."""
    friction: np.ndarray
    """The observed normal at the contact lies inside the friction cone of the closing axis."""

    @property
    def passed(self) -> np.ndarray:
        return self.clear & self.friction


SHADOW_STEP = 0.005
"""[m] spacing along the camera ray of the points that stand for the space hidden behind an observed one."""


def check_grasps(grasps: GraspSet, points: np.ndarray, opening_margin: float = gripper.COMMAND_MARGIN,
                 margin: float = 0.003, mu: float = FRICTION, k: int = 16, segments: np.ndarray | None = None,
                 shadow_depth: float = 0.0, own_shadow_depth: float = 0.0) -> CloudChecks:
    """Run both checks (module docstring) for ``grasps`` on the finite cloud ``points`` (M, 3), metres.

    ``segments`` (M,): integer ids, -1 = none (no shadow); the grasps' ``segment_ids`` say which is their own.
    Without segments every point counts as the grasp's own (``own_shadow_depth``). Depths in metres."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if opening_margin < 0 or margin < 0 or mu <= 0 or k < 3:
        raise ValueError(f"need opening_margin >= 0, margin >= 0, mu > 0 and k >= 3; got {opening_margin}, "
                         f"{margin}, {mu}, {k}")
    if not (0 <= shadow_depth <= 0.2 and 0 <= own_shadow_depth <= 0.2):
        raise ValueError(f"shadow_depth and own_shadow_depth must be in [0, 0.2] m, got {shadow_depth} and "
                         f"{own_shadow_depth}")
    if segments is not None and np.shape(segments) != (len(points),):
        raise ValueError(f"segments must have shape ({len(points)},), got {np.shape(segments)}")
    n = len(grasps)
    clear, opening = np.zeros(n, bool), np.full(n, np.nan)
    if n == 0 or len(points) < k:
        return CloudChecks(clear, opening, np.zeros(n, bool))
    tree = cKDTree(points)
    commanded = np.clip(grasps.widths + opening_margin, 0.0, gripper.MAX_OPENING)
    centres = grasps.X[:, :3, 3] + _REACH_Z * grasps.X[:, :3, 2]
    reach = _REACH + np.sqrt(3.0) * margin  # boxes grown by margin
    near = tree.query_ball_point(centres, reach)
    shadows = _Shadows(points, segments, shadow_depth, own_shadow_depth, centres, reach)
    for i in range(n):
        R, t = grasps.X[i, :3, :3], grasps.X[i, :3, 3]
        p_G = (np.concatenate([points[near[i]], shadows.of(i, grasps.segment_ids[i])]) - t) @ R
        for o in (commanded[i], gripper.MAX_OPENING):
            if not gripper.points_in_hand(p_G, o, margin).any():
                clear[i], opening[i] = True, o
                break
            if o >= gripper.MAX_OPENING:
                break
    normals = pca_normals(points, tree.query(grasps.contacts, k=k)[1])
    friction = np.abs(np.einsum("ni,ni->n", normals, grasps.X[:, :3, 1])) >= np.cos(np.arctan(mu))
    return CloudChecks(clear, opening, friction)


class _Shadows:
    """Points standing for the space hidden behind observed ones (C frame), each with its segment and depth,
    gathered per grasp near its hand (``of``)."""

    def __init__(self, points: np.ndarray, segments: np.ndarray | None, depth: float, own_depth: float,
                 centres: np.ndarray, reach: float):
        self.depth, self.own_depth = depth, own_depth
        self.all_own = segments is None
        labels = np.zeros(len(points), np.int64) if segments is None else np.asarray(segments).astype(np.int64)
        source = np.flatnonzero(labels != -1) if max(depth, own_depth) > 0 else np.zeros(0, int)
        steps = np.arange(1, int(np.floor(max(depth, own_depth) / SHADOW_STEP + 1e-9)) + 1) * SHADOW_STEP
        p = points[source]
        r = np.linalg.norm(p, axis=1, keepdims=True)
        r[r == 0] = 1.0
        self.points = (p[None] * (1.0 + steps[:, None, None] / r[None])).reshape(-1, 3)
        self.labels = np.tile(labels[source], len(steps))
        self.depths = np.repeat(steps, len(source))
        self.near = cKDTree(self.points).query_ball_point(centres, reach) if len(self.points) else None

    def of(self, i: int, segment: int) -> np.ndarray:
        if self.near is None:
            return self.points
        idx = np.asarray(self.near[i], dtype=np.int64)
        own = True if self.all_own else self.labels[idx] == segment
        keep = self.depths[idx] <= np.where(own, self.own_depth, self.depth) + 1e-9
        return self.points[idx[keep]]
