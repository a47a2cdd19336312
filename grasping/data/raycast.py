"""Vectorised ray / triangle-mesh queries in numpy (no embree or rtree needed).

Triangles are (F, 3, 3) arrays in one frame, rays are origins (R, 3) and unit directions (R, 3), metres.
Möller-Trumbore against every triangle, in blocks of rays, with a bounding-box cull per block.
"""

from __future__ import annotations

import numpy as np

_BLOCK_PAIRS = 1 << 21
_EPS = 1e-9


def first_hits(triangles: np.ndarray, origins: np.ndarray, directions: np.ndarray, t_min: float = 1e-7,
               t_max: np.ndarray | float = np.inf) -> tuple[np.ndarray, np.ndarray]:
    """Nearest hit of each ray with t in (t_min, t_max): (t (R,), face (R,)); misses: t = inf, face = -1."""
    tri = np.asarray(triangles, dtype=np.float64)
    o = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
    d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    n_rays = len(o)
    t_best = np.full(n_rays, np.inf)
    f_best = np.full(n_rays, -1, dtype=np.int64)
    if n_rays == 0 or len(tri) == 0:
        return t_best, f_best
    t_max = np.broadcast_to(np.asarray(t_max, dtype=np.float64), (n_rays,))
    v0 = tri[:, 0]
    e1 = tri[:, 1] - v0
    e2 = tri[:, 2] - v0
    lo, hi = tri.min(axis=1), tri.max(axis=1)
    block = max(1, _BLOCK_PAIRS // len(tri))
    for s in range(0, n_rays, block):
        ob, db, tm = o[s:s + block], d[s:s + block], t_max[s:s + block]
        # cull triangles outside the bounding box of the block's (finite) segments
        far = np.where(np.isfinite(tm), tm, 10.0)
        ends = ob + db * far[:, None]
        seg_lo = np.minimum(ob, ends).min(axis=0) - 1e-6
        seg_hi = np.maximum(ob, ends).max(axis=0) + 1e-6
        keep = np.flatnonzero(np.all((hi >= seg_lo) & (lo <= seg_hi), axis=1))
        if len(keep) == 0:
            continue
        t, f = _mt(ob, db, v0[keep], e1[keep], e2[keep], t_min, tm)
        hit = f >= 0
        t_best[s:s + block][hit] = t[hit]
        f_best[s:s + block][hit] = keep[f[hit]]
    return t_best, f_best


def _mt(o, d, v0, e1, e2, t_min, t_max):
    p = np.cross(d[:, None, :], e2[None])  # (r, f, 3)
    det = np.einsum("fk,rfk->rf", e1, p)
    ok = np.abs(det) > _EPS * 1e-3
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = o[:, None, :] - v0[None]
    u = np.einsum("rfk,rfk->rf", s, p) * inv
    q = np.cross(s, e1[None])
    v = np.einsum("rk,rfk->rf", d, q) * inv
    t = np.einsum("fk,rfk->rf", e2, q) * inv
    valid = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > t_min) & (t < t_max[:, None])
    t = np.where(valid, t, np.inf)
    f = t.argmin(axis=1)
    tb = t[np.arange(len(o)), f]
    return tb, np.where(np.isfinite(tb), f, -1)


def hit_counts(triangles: np.ndarray, origins: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """Number of crossings of each ray (R,) with the triangles (parity gives inside / outside)."""
    tri = np.asarray(triangles, dtype=np.float64)
    o = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
    d = np.broadcast_to(np.asarray(direction, dtype=np.float64), o.shape)
    counts = np.zeros(len(o), dtype=np.int64)
    if len(o) == 0 or len(tri) == 0:
        return counts
    v0 = tri[:, 0]
    e1 = tri[:, 1] - v0
    e2 = tri[:, 2] - v0
    block = max(1, _BLOCK_PAIRS // len(tri))
    for s in range(0, len(o), block):
        ob, db = o[s:s + block], d[s:s + block]
        p = np.cross(db[:, None, :], e2[None])
        det = np.einsum("fk,rfk->rf", e1, p)
        ok = np.abs(det) > 1e-15
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        sv = ob[:, None, :] - v0[None]
        u = np.einsum("rfk,rfk->rf", sv, p) * inv
        q = np.cross(sv, e1[None])
        v = np.einsum("rk,rfk->rf", db, q) * inv
        t = np.einsum("fk,rfk->rf", e2, q) * inv
        counts[s:s + block] = (ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)).sum(axis=1)
    return counts


def contains(parts_triangles: list[np.ndarray], points: np.ndarray) -> np.ndarray:
    """(N,) mask of points inside any of the closed parts (ray parity along a fixed skew direction)."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    inside = np.zeros(len(points), dtype=bool)
    direction = np.array([0.5773, 0.5774, 0.5773])
    direction /= np.linalg.norm(direction)
    for tri in parts_triangles:
        lo, hi = tri.reshape(-1, 3).min(0), tri.reshape(-1, 3).max(0)
        cand = np.flatnonzero(~inside & np.all((points >= lo) & (points <= hi), axis=1))
        if len(cand):
            inside[cand] |= hit_counts(tri, points[cand], direction) % 2 == 1
    return inside
