"""Input checking and surface normals for point clouds (metres, any frame C)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def checked_cloud(points_C: np.ndarray, segments: np.ndarray | None = None
                  ) -> tuple[np.ndarray, np.ndarray | None]:
    """Validate a cloud (N, 3) and optional integer segment ids (N,); return the finite points (float64)
    and their segments. Wrong shapes or types raise ValueError; NaN/inf points (missing depth) are dropped."""
    points = np.asarray(points_C)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points_C must have shape (N, 3), got {points.shape}")
    if not np.issubdtype(points.dtype, np.number) or np.iscomplexobj(points):
        raise ValueError(f"points_C must be real numbers, got dtype {points.dtype}")
    points = points.astype(np.float64)
    finite = np.isfinite(points).all(axis=1)
    if segments is None:
        return points[finite], None
    segs = np.asarray(segments)
    if segs.shape != (len(points),):
        raise ValueError(f"segments must have shape ({len(points)},) like points_C, got {segs.shape}")
    if len(segs) and not np.issubdtype(segs.dtype, np.integer):
        raise ValueError(f"segments must be integer ids, got dtype {segs.dtype}")
    return points[finite], segs.astype(np.int64)[finite]


def estimate_normals(points: np.ndarray, k: int = 16, viewpoint: np.ndarray | None = np.zeros(3),
                     segments: np.ndarray | None = None) -> np.ndarray:
    """Unit normals (N, 3) by PCA of each point's k nearest neighbours.

    Oriented towards ``viewpoint`` (the camera, for single-view clouds); with ``viewpoint=None``, away
    from the centroid of the point's segment (or of the whole cloud), which suits complete surfaces of
    convex objects.
    """
    n = len(points)
    if n < 3:
        raise ValueError(f"normals need at least 3 points, got {n}")
    _, idx = cKDTree(points).query(points, k=min(k, n), workers=-1)
    nb = points[idx] - points[idx].mean(axis=1, keepdims=True)
    _, vectors = np.linalg.eigh(np.einsum("nki,nkj->nij", nb, nb))
    normals = vectors[:, :, 0]
    if viewpoint is not None:
        towards = np.asarray(viewpoint, dtype=np.float64) - points
    else:
        towards = np.empty_like(points)
        groups = np.zeros(n, np.int64) if segments is None else segments
        for s in np.unique(groups):
            member = groups == s
            towards[member] = points[member] - points[member].mean(axis=0)
    flip = (normals * towards).sum(axis=1) < 0
    normals[flip] *= -1
    return normals
