"""Check predicted grasps against the observed cloud they came from (not in the Contact-GraspNet paper).

A network trained on few scenes places some confident grasps where the cloud itself says they cannot
work. Two checks need nothing but the cloud (any frame; grasps X in the same frame, G as in
:mod:`grasping.gripper`):

- ``clear``: no observed point (any object, the table) lies inside the hand's collision boxes, grown by
  ``margin``, at the opening an executor commands, width + ``opening_margin`` (capped at the hand's
  ``MAX_OPENING``), or fully open (the planner retries fully open the same way). Points between the
  fingers are the object being grasped and never collide.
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


def check_grasps(grasps: GraspSet, points: np.ndarray, opening_margin: float = 0.01, margin: float = 0.003,
                 mu: float = FRICTION, k: int = 16) -> CloudChecks:
    """Run both checks (module docstring) for ``grasps`` on the finite cloud ``points`` (M, 3), metres."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if opening_margin < 0 or margin < 0 or mu <= 0 or k < 3:
        raise ValueError(f"need opening_margin >= 0, margin >= 0, mu > 0 and k >= 3; got {opening_margin}, "
                         f"{margin}, {mu}, {k}")
    n = len(grasps)
    clear, opening = np.zeros(n, bool), np.full(n, np.nan)
    if n == 0 or len(points) < k:
        return CloudChecks(clear, opening, np.zeros(n, bool))
    tree = cKDTree(points)
    commanded = np.clip(grasps.widths + opening_margin, 0.0, gripper.MAX_OPENING)
    centres = grasps.X[:, :3, 3] + _REACH_Z * grasps.X[:, :3, 2]
    near = tree.query_ball_point(centres, _REACH + np.sqrt(3.0) * margin)  # boxes grown by margin
    for i in range(n):
        R, t = grasps.X[i, :3, :3], grasps.X[i, :3, 3]
        p_G = (points[near[i]] - t) @ R
        for o in (commanded[i], gripper.MAX_OPENING):
            if not gripper.points_in_hand(p_G, o, margin).any():
                clear[i], opening[i] = True, o
                break
            if o >= gripper.MAX_OPENING:
                break
    normals = pca_normals(points, tree.query(grasps.contacts, k=k)[1])
    friction = np.abs(np.einsum("ni,ni->n", normals, grasps.X[:, :3, 1])) >= np.cos(np.arctan(mu))
    return CloudChecks(clear, opening, friction)
