"""Input checking and surface normals for point clouds (metres, any frame C)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


MAX_COORDINATE = 1000.0
"""Largest coordinate (m) a cloud may hold: beyond it the input is not metres from a camera."""
DISTINCT_RESOLUTION = 1e-4
"""Points closer than this (m, per axis) count as one when a generator counts the points it has."""


def checked_cloud(points_C: np.ndarray, segments: np.ndarray | None = None
                  ) -> tuple[np.ndarray, np.ndarray | None]:
    """Validate a cloud (N, 3) and optional integer segment ids (N,); return the finite points (float64)
    and their segments. Wrong shapes or types and coordinates beyond ``MAX_COORDINATE`` raise ValueError;
    NaN/inf points (missing depth) are dropped."""
    points = np.asarray(points_C)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points_C must have shape (N, 3), got {points.shape}")
    if not np.issubdtype(points.dtype, np.number) or np.iscomplexobj(points):
        raise ValueError(f"points_C must be real numbers, got dtype {points.dtype}")
    points = points.astype(np.float64)
    finite = np.isfinite(points).all(axis=1)
    if finite.any() and np.abs(points[finite]).max() > MAX_COORDINATE:
        raise ValueError(f"points_C holds coordinates up to {np.abs(points[finite]).max():.3g}; expected metres "
                         f"within {MAX_COORDINATE:g} m of the camera")
    if segments is None:
        return points[finite], None
    segs = np.asarray(segments)
    if segs.shape != (len(points),):
        raise ValueError(f"segments must have shape ({len(points)},) like points_C, got {segs.shape}")
    if len(segs) and not np.issubdtype(segs.dtype, np.integer):
        raise ValueError(f"segments must be integer ids, got dtype {segs.dtype}")
    return points[finite], segs.astype(np.int64)[finite]


def unit_vector(v, name: str) -> np.ndarray:
    """``v`` as a unit float64 vector (3,); anything but a finite non-zero 3-vector of numbers raises
    ValueError naming the argument ``name``."""
    try:
        a = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a finite non-zero 3-vector, got {v!r}") from None
    if a.shape != (3,) or not np.isfinite(a).all() or np.abs(a).max() < 1e-9:
        raise ValueError(f"{name} must be a finite non-zero 3-vector, got {v!r}")
    a = a / np.abs(a).max()  # no overflow in the norm of huge components
    return a / np.linalg.norm(a)


def checked_seed(seed) -> int:
    """``seed`` as an int; anything but an integer >= 0 raises ValueError naming ``seed``."""
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    return int(seed)


def has_distinct(points: np.ndarray, count: int, sample: int = 20000) -> bool:
    """Whether ``points`` (N, 3) hold at least ``count`` points that differ by ``DISTINCT_RESOLUTION`` or more
    (a seeded sample of ``sample`` is counted first; the whole cloud only when the sample falls short)."""
    if len(points) < count:
        return False
    subset = points
    if len(points) > sample:
        subset = points[np.random.default_rng(0).choice(len(points), sample, replace=False)]
    for cloud in (subset, points):
        if len(np.unique(np.floor(cloud / DISTINCT_RESOLUTION).astype(np.int64), axis=0)) >= count:
            return True
        if cloud is points:
            break
    return False


def up_in_camera(R_WC) -> np.ndarray:
    """World +z (against gravity) expressed in a camera frame C whose orientation in W is ``R_WC`` (3, 3)."""
    return np.asarray(R_WC, dtype=np.float64).T @ np.array([0.0, 0.0, 1.0])


def in_frames(v: np.ndarray, g: np.ndarray, X: np.ndarray, translate: bool) -> np.ndarray:
    """Rows v (P, 3) expressed in the frames X[g] ((F, 4, 4) poses; points if ``translate``, else directions),
    for grasp (frame) indices g (P,) in ascending order: one matrix product per frame."""
    out = np.empty_like(v)
    bounds = np.searchsorted(g, np.arange(len(X) + 1))
    for i in np.flatnonzero(np.diff(bounds)):
        s, e = bounds[i], bounds[i + 1]
        np.matmul(v[s:e] - X[i, :3, 3] if translate else v[s:e], X[i, :3, :3], out=out[s:e])
    return out


def pairs_within(centres: np.ndarray, tree: cKDTree, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Every pair (i, j) of a centre i (C, 3) and a point j of ``tree`` within ``radius`` (m) of each other,
    sorted by i: two index arrays (P,)."""
    pairs = cKDTree(centres).sparse_distance_matrix(tree, radius, output_type="ndarray")
    order = np.argsort(pairs["i"], kind="stable")
    return pairs["i"][order].astype(np.int64), pairs["j"][order].astype(np.int64)


def pca_normals(points: np.ndarray, neighbours: np.ndarray) -> np.ndarray:
    """Unoriented unit normals (M, 3): the direction of least spread of each row of ``neighbours`` (M, k),
    indices into ``points`` (N, 3)."""
    nb = points[neighbours] - points[neighbours].mean(axis=1, keepdims=True)
    return np.linalg.eigh(np.einsum("nki,nkj->nij", nb, nb))[1][:, :, 0]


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
    normals = pca_normals(points, idx)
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


def voxel_downsample(points: np.ndarray, voxel: float, labels: np.ndarray | None = None
                     ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """The centroid of the points in each occupied cube of edge ``voxel`` (m).

    With ``labels`` (N,) ints, points of different labels never share a voxel. Returns the centroids
    (M, 3), their labels (M,) (or None) and the number of points behind each (M,), in the order of
    increasing voxel key (deterministic).
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if voxel <= 0:
        raise ValueError(f"voxel must be > 0, got {voxel}")
    if len(points) == 0:
        return points.copy(), None if labels is None else np.zeros(0, np.int64), np.zeros(0, np.int64)
    ijk = np.floor(points / voxel).astype(np.int64)
    ijk -= ijk.min(axis=0)
    dims = ijk.max(axis=0) + 1
    key = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
    if labels is not None:
        lab = np.asarray(labels, dtype=np.int64)
        values, lab_idx = np.unique(lab, return_inverse=True)
        key = key * len(values) + lab_idx
    _, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    sums = np.stack([np.bincount(inverse, points[:, i], len(counts)) for i in range(3)], axis=1)
    centroids = sums / counts[:, None]
    out_labels = None
    if labels is not None:
        out_labels = np.empty(len(counts), np.int64)
        out_labels[inverse] = lab
    return centroids, out_labels, counts


def fit_plane(points: np.ndarray, threshold: float = 0.004, iterations: int = 200, seed: int = 0,
              accept=None) -> tuple[np.ndarray, float, np.ndarray] | None:
    """RANSAC plane through ``points`` (N, 3), refined by PCA of its inliers.

    Returns (unit normal n (3,), offset c, inlier mask (N,)) of the plane n.x = c with the most points
    within ``threshold`` (m), or None for fewer than 3 points. ``accept(normals (K, 3), offsets (K,))``
    may veto hypotheses (returns a (K,) bool mask); the sign of n is that of the hypothesis.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(points) < 3:
        return None
    rng = np.random.default_rng(seed)
    tri = points[rng.integers(0, len(points), (iterations, 3))]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(normals, axis=1)
    ok = norm > 1e-12
    normals, tri = normals[ok] / norm[ok, None], tri[ok]
    if len(normals) == 0:
        return None
    offsets = np.einsum("ki,ki->k", normals, tri[:, 0])
    if accept is not None:
        keep = np.asarray(accept(normals, offsets), dtype=bool)
        normals, offsets = normals[keep], offsets[keep]
        if len(normals) == 0:
            return None
    counts = np.zeros(len(normals), np.int64)
    for start in range(0, len(normals), 32):       # (32, N) distance blocks
        block = np.abs(points @ normals[start:start + 32].T - offsets[start:start + 32])
        counts[start:start + 32] = (block < threshold).sum(axis=0)
    best = int(counts.argmax())
    n, c = normals[best], offsets[best]
    inliers = np.abs(points @ n - c) < threshold
    if inliers.sum() >= 3:
        centre = points[inliers].mean(axis=0)
        _, vectors = np.linalg.eigh(np.cov((points[inliers] - centre).T))
        refined = vectors[:, 0] * np.sign(vectors[:, 0] @ n or 1.0)
        n, c = refined, float(refined @ centre)
        inliers = np.abs(points @ n - c) < threshold
    return n, float(c), inliers
