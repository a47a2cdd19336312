"""Per-point Contact-GraspNet labels of a rendered cloud (the paper's label propagation, r = 5 mm).

A point is positive if a ground-truth contact (either finger's contact of a scene-collision-free grasp)
lies within 5 mm; it inherits the nearest contact's grasp, re-anchored at the point
(:func:`grasping.contact_graspnet.representation.point_labels`).
"""

from __future__ import annotations

import numpy as np

from grasping.contact_graspnet import representation as rep

CONTACT_RADIUS = 0.005


def transform_points(X_AB: np.ndarray, p_B: np.ndarray) -> np.ndarray:
    return p_B @ X_AB[:3, :3].T + X_AB[:3, 3]


def view_labels(points_C: np.ndarray, X_WC: np.ndarray, X_WG: np.ndarray, widths: np.ndarray,
                contacts_W: np.ndarray, radius: float = CONTACT_RADIUS
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(positive (N,), X_CG (N, 4, 4) at each point, widths (N,)) for a cloud ``points_C`` (N, 3) seen from
    X_WC, given the scene's grasps X_WG (G, 4, 4), contact widths (G,) and contacts (G, 2, 3) in W."""
    X_CW = np.linalg.inv(X_WC)
    if len(X_WG) == 0:
        return rep.point_labels(points_C, np.zeros((0, 3)), np.zeros((0, 4, 4)), np.zeros(0), radius)
    contacts_C = transform_points(X_CW, contacts_W.reshape(-1, 3))
    X_CG = np.einsum("ij,gjk->gik", X_CW, X_WG)
    return rep.point_labels(points_C, contacts_C, np.repeat(X_CG, 2, axis=0), np.repeat(widths, 2), radius)
