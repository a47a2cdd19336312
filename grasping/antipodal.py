"""Heuristic antipodal grasp sampler for the Panda hand: a non-learned baseline generator.

For sampled contact points p (normal n from PCA), opposite points q within the hand's reach are searched
whose baseline u = (q - p)/|q - p| lies inside both friction cones (angle(u, -n_p) and angle(u, n_q) at
most atan(mu)); around each pair, approach directions perpendicular to u are tried and grasps whose hand
boxes (grasping.gripper) contain cloud points are rejected. Score = antipodality in [0, 1]:
(min(<u, -n_p>, <u, n_q>) - cos atan(mu)) / (1 - cos atan(mu)). Poses X_CG in the cloud's frame C.

Both contacts must be observed, so single views yield grasps mainly on curved silhouettes and thin
parts; fused multi-view clouds (with ``viewpoint=None``) expose opposite faces.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from grasping import gripper
from grasping.cloud import checked_cloud, estimate_normals
from grasping.types import GraspSet

_HAND_REACH = 0.16
"""Radius (m) around the grasp centre that contains every hand box at any opening."""


class AntipodalGenerator:
    """Antipodal grasp sampler with the generator interface ``predict(points_C, segments, seed)``."""

    def __init__(self, n_contacts: int = 400, friction_coefficient: float = 0.5, n_approaches: int = 12,
                 max_grasps: int = 150, min_width: float = 0.005, normal_neighbours: int = 16,
                 viewpoint: np.ndarray | None = np.zeros(3), min_points: int = 50):
        if n_contacts < 1 or n_approaches < 1 or max_grasps < 1 or min_points < 3:
            raise ValueError("n_contacts, n_approaches, max_grasps must be >= 1 and min_points >= 3")
        if friction_coefficient <= 0:
            raise ValueError(f"friction_coefficient must be > 0, got {friction_coefficient}")
        self.n_contacts = n_contacts
        self.cos_cone = float(np.cos(np.arctan(friction_coefficient)))
        self.n_approaches = n_approaches
        self.max_grasps = max_grasps
        self.min_width = min_width
        self.normal_neighbours = normal_neighbours
        self.viewpoint = None if viewpoint is None else np.asarray(viewpoint, dtype=np.float64)
        self.min_points = min_points

    def predict(self, points_C: np.ndarray, segments: np.ndarray | None = None, seed: int = 0,
                frame: str = "C") -> GraspSet:
        """Grasps X_CG for ``points_C`` (N, 3); with ``segments`` (N,) both contacts lie on one segment
        (ids < 0 are obstacles only). Sorted by score, at most ``max_grasps``."""
        points, segs = checked_cloud(points_C, segments)
        if len(points) < self.min_points:
            return GraspSet.empty(frame)
        normals = estimate_normals(points, self.normal_neighbours, self.viewpoint, segs)
        eligible = np.flatnonzero(segs >= 0) if segs is not None else np.arange(len(points))
        if len(eligible) == 0:
            return GraspSet.empty(frame)
        rng = np.random.default_rng(seed)
        contacts = rng.choice(eligible, min(self.n_contacts, len(eligible)), replace=False)
        tree = cKDTree(points)
        pairs = []
        for i, neighbours in zip(contacts, tree.query_ball_point(points[contacts], gripper.MAX_GRASP_WIDTH)):
            pair = self._best_opposite(points, normals, segs, i, np.asarray(neighbours, dtype=np.int64))
            if pair is not None:
                pairs.append((i, *pair))
        pairs.sort(key=lambda pair: -pair[2])
        X, widths, scores, contact_idx = [], [], [], []
        for i, j, score in pairs:      # best pairs first: stop once max_grasps collision-free grasps exist
            if len(X) >= self.max_grasps:
                break
            poses = self._free_hand_poses(points, tree, points[i], points[j])
            X += poses
            widths += [np.linalg.norm(points[j] - points[i])] * len(poses)
            scores += [score] * len(poses)
            contact_idx += [i] * len(poses)
        if not X:
            return GraspSet.empty(frame)
        contact_idx = np.array(contact_idx)
        ids = segs[contact_idx] if segs is not None else np.full(len(contact_idx), -1)
        grasps = GraspSet(np.array(X), np.array(widths), np.array(scores), points[contact_idx], ids, frame)
        return grasps.select(np.arange(min(self.max_grasps, len(grasps))))

    def _best_opposite(self, points, normals, segs, i, candidates) -> tuple[int, float] | None:
        """The most antipodal partner of point i among ``candidates`` and its score, or None."""
        if segs is not None:
            candidates = candidates[segs[candidates] == segs[i]]
        d = points[candidates] - points[i]
        w = np.linalg.norm(d, axis=1)
        ok = w >= self.min_width
        if not ok.any():
            return None
        candidates, u = candidates[ok], d[ok] / w[ok, None]
        quality = np.minimum(u @ -normals[i], (u * normals[candidates]).sum(axis=1))
        best = int(quality.argmax())
        if quality[best] < self.cos_cone:
            return None
        return int(candidates[best]), float((quality[best] - self.cos_cone) / (1 - self.cos_cone))

    def _free_hand_poses(self, points, tree, p, q) -> list[np.ndarray]:
        """Collision-free X_CG with the fingers closing on p and q, approaches spread around the baseline."""
        width = np.linalg.norm(q - p)
        b = (q - p) / width
        e1 = np.cross(b, [1.0, 0.0, 0.0] if abs(b[0]) < 0.9 else [0.0, 1.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(b, e1)
        angles = 2 * np.pi * np.arange(self.n_approaches) / self.n_approaches
        approaches = np.cos(angles)[:, None] * e1 + np.sin(angles)[:, None] * e2
        centre = (p + q) / 2
        if self.viewpoint is not None:
            approaches = approaches[approaches @ (centre - self.viewpoint) > 0]
        near = points[tree.query_ball_point(centre, _HAND_REACH)]
        R = np.stack([np.cross(b, approaches), np.broadcast_to(b, approaches.shape), approaches], axis=-1)
        t = centre - gripper.BASELINE_DEPTH * approaches
        near_G = np.einsum("aki,aij->akj", near[None] - t[:, None], R)   # (A, K, 3): R^T (p - t)
        hit = gripper.points_in_hand(near_G.reshape(-1, 3), float(gripper.opening_for_width(width)))
        free = ~hit.reshape(len(approaches), -1).any(axis=1)
        X_CG = np.tile(np.eye(4), (int(free.sum()), 1, 1))
        X_CG[:, :3, :3], X_CG[:, :3, 3] = R[free], t[free]
        return list(X_CG)
