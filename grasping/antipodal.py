"""Heuristic single-view grasp sampler for the Panda hand, in the spirit of GPD (ten Pas et al. 2017).

The non-learned baseline the experiments compare Contact-GraspNet against. For each target segment of a
cloud in the camera frame C (ids >= 0; without segments every point off the support plane is one target):

1. Crop the cloud to a ball around the target (its bounding radius + ``crop_margin``) and voxel-
   downsample it (``voxel``, per label). Non-target voxels are obstacles.
2. Support plane: RANSAC on the non-target voxels (the table), normal towards the camera, target above
   it, extending beyond the target's footprint (so a face of the target is none); given the upward
   direction ``up_C``, its normal must also be within ``MAX_SUPPORT_TILT`` of it. Its inliers leave
   the obstacle set; the hand must stay ``table_clearance`` above it instead.
3. Normals by PCA of the target voxels, oriented towards the camera (``viewpoint``).
4. Single-view completion (the unseen back): the target is assumed mirror-symmetric about a vertical
   plane (normal = horizontal viewing direction) through its centre, estimated as the farther of (a) the
   middle of its visible depth extent and (b) the mean depth of its two lateral extremes (exact for
   centrally symmetric footprints: boxes, cylinders, spheres). Mirrored points that would lie in space
   the camera saw through (in front of the observed surface along their ray) are dropped. The mirrored
   points widen the closing extent and block the fingers like the seen ones, but never count as
   contact evidence.
5. Candidate hand frames at farthest-point samples p of the target (``n_samples``):
   side: approach = -normal, closing axis = the local curvature axis (minor principal direction of the
   normals within 1.5 cm; on flat patches an edge of the target's outline seen along the approach)
   rotated by 0/45/90/135 deg about the approach, each approach tilted by ``tilts`` about the closing axis;
   top-down: approach = -support normal through the highest target voxel within 1 cm of p (horizontally),
   closing along the target's horizontal principal axes and the two diagonals. For top-down frames the
   target is assumed to fill the space below its seen surface down to the table (2.5-D: walls below a
   seen rim), so every target point above the pads counts as contact evidence.
6. Slide: the pad centre line is tried at ``offsets`` (m) along the approach beyond the reference point.
   At each offset the closing extent is that of the target points between the fingers (|x| <= finger
   half-width, from the palm to the finger tips), clustered along the closing axis around the reference
   (gaps < 1 cm merge); the hand is centred on it, width = its extent, and must stay <= ``max_width``.
   Rejected: any cloud point (obstacle, target outside that cluster, mirrored) inside a hand box of
   ``gripper.hand_boxes(min(width + open_extra, MAX_OPENING))`` grown by ``collision_margin``, or an
   obstacle point between the fingers; a hand box below the support plane + ``table_clearance``; fewer
   than ``min_contact_points`` seen target voxels between the pads. The deepest valid offset is kept.
   Then a contact whose surface is seen slanted (see a_side in step 7: 0.17 = sin 10 deg <= |a_side| <
   cos atan(mu), or a_side <= -0.17, the finger on the wrong side) rejects the grasp; with
   ``viewpoint=None`` both contacts must lie inside the friction cone.
7. Score in [0, 1] = (w_a * antipodality + w_n * support + w_t * top-down) / (w_a + w_n + w_t), with
   (w_a, w_n, w_t) = ``weights`` (default 0.4, 0.2, 0.4; without a support plane the top-down term and
   w_t are left out):
   antipodality: the best-aligned normal n among the points within 3 mm of each end of the closing
   extent (seen or mirrored), a_side = <n, outward closing axis>; (min(a_-, a_+) - cos atan(mu)) /
   (1 - cos atan(mu)) clipped to [0, 1] (mu = ``friction_coefficient``): 1 = both contacts observed
   inside the friction cone; 0 for contacts never seen (e.g. the side faces of a box seen head-on);
   support: min(1, seen voxels between the pads / ``full_support``);
   top-down: max(0, <approach, -support normal>).
8. Near-duplicates (pad centres within 5 mm and axes within 10 deg, up to the hand's symmetry) are
   dropped, the rest sorted by score, at most ``max_grasps``. Poses X_CG in the cloud's frame.

``viewpoint=None`` (complete, multi-view clouds): normals point away from the segment's centroid and
there is no completion (step 4). Deterministic for a seed (it picks the samples; the plane fit is
seeded separately so the support plane is a property of the cloud).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull, cKDTree

from grasping import gripper
from grasping.cloud import (checked_cloud, checked_seed, estimate_normals, fit_plane, has_distinct, unit_vector,
                            voxel_downsample)
from grasping.types import GraspSet

_D = gripper.BASELINE_DEPTH
_BOXES = gripper.hand_boxes(0.0)
_FIXED = [(b.center, b.size / 2) for b in _BOXES if b.center[1] == 0.0]      # palm, palm_upper
_SIDED = [(b.center, b.size / 2) for b in _BOXES if b.center[1] > 0.0]       # left pad, left finger
_PAD = next(b for b in _BOXES if b.name == "left_pad")
_PAD_HALF_X, _PAD_HALF_Z = _PAD.size[0] / 2, _PAD.size[2] / 2
_FINGER_HALF_X = max(h[0] for _, h in _SIDED)
_PALM_TOP = max(c[2] + h[2] for c, h in _FIXED)          # the fingers' free length starts here (z in G)
_TIP = max(c[2] + h[2] for c, h in _SIDED)                # finger tips
_HAND_HALF_X = max(h[0] for _, h in _FIXED + _SIDED)
_HAND_HALF_Y = max(h[1] for _, h in _FIXED)
_HAND_BOTTOM = min(c[2] - h[2] for c, h in _FIXED)        # back of the palm
_WINDOW = gripper.MAX_OPENING                             # closing-axis window (m) for the extent
_BIN = 0.0025                                             # closing-axis bin (m) of the clustering
_GAP_BINS = 2                                             # gaps below 2 * 2 bins (1 cm) merge
MAX_SUPPORT_TILT = np.radians(30.0)
"""Largest angle (rad) between the support plane's normal and the given upward direction."""
_EDGE_ON = np.sin(np.radians(10.0))      # |<n, closing axis>| below this: the contact face is seen edge-on


class AntipodalGenerator:
    """Single-view heuristic grasp sampler with the generator interface ``predict(points_C, segments, seed,
    up_C)`` (see the module docstring)."""

    def __init__(self, n_samples: int = 64, friction_coefficient: float = 0.5, max_grasps: int = 150,
                 voxel: float = 0.004, crop_margin: float = 0.2, normal_neighbours: int = 12,
                 viewpoint: np.ndarray | None = np.zeros(3), min_points: int = 50,
                 min_contact_points: int = 6,
                 full_support: int = 40, collision_margin: float = 0.003, table_clearance: float = 0.004,
                 open_extra: float = gripper.COMMAND_MARGIN,
                 max_width: float = gripper.MAX_GRASP_WIDTH - 0.003,
                 offsets: tuple[float, ...] = tuple(np.round(np.arange(-0.005, 0.0351, 0.005), 4)),
                 tilts: tuple[float, ...] = (0.0, np.radians(30.0), -np.radians(30.0)),
                 closing_angles: int = 4, weights: tuple[float, float, float] = (0.4, 0.2, 0.4),
                 mirror: bool = True, top_down: bool = True):
        if n_samples < 1 or max_grasps < 1 or min_points < 3 or closing_angles < 1 or min_contact_points < 1:
            raise ValueError("n_samples, max_grasps, closing_angles, min_contact_points must be >= 1 and "
                             "min_points >= 3")
        if friction_coefficient <= 0:
            raise ValueError(f"friction_coefficient must be > 0, got {friction_coefficient}")
        if voxel <= 0 or not 0 < max_width <= gripper.MAX_OPENING or not offsets:
            raise ValueError("voxel must be > 0, max_width in (0, MAX_OPENING], offsets non-empty")
        if len(weights) != 3 or min(weights) < 0 or weights[0] + weights[1] <= 0:
            raise ValueError(f"weights must be 3 values >= 0 with w_a + w_n > 0, got {weights}")
        self.n_samples = n_samples
        self.cos_cone = float(np.cos(np.arctan(friction_coefficient)))
        self.max_grasps = max_grasps
        self.voxel = voxel
        self.crop_margin = crop_margin
        self.normal_neighbours = normal_neighbours
        self.viewpoint = None if viewpoint is None else np.asarray(viewpoint, dtype=np.float64)
        self.min_points = min_points
        self.min_contact_points = min_contact_points
        self.full_support = full_support
        self.margin = collision_margin
        self.table_clearance = table_clearance
        self.open_extra = open_extra
        self.max_width = max_width
        self.offsets = np.sort(np.asarray(offsets, dtype=np.float64))
        self.tilts = np.asarray(tilts, dtype=np.float64)
        self.closing_angles = np.pi * np.arange(closing_angles) / closing_angles
        self.weights = np.asarray(weights, dtype=np.float64)
        self.mirror = mirror
        self.top_down = top_down

    # ------------------------------------------------------------------ interface

    def predict(self, points_C: np.ndarray, segments: np.ndarray | None = None, seed: int = 0,
                frame: str = "C", up_C: np.ndarray | None = None) -> GraspSet:
        """Grasps X_CG for ``points_C`` (N, 3) on each segment id >= 0 of ``segments`` (N,) (ids < 0 are
        obstacles and support only); without segments, on the points off the support plane. Sorted by
        score, at most ``max_grasps``. ``up_C`` (3,): the upward direction in C, if known (step 2)."""
        up = None if up_C is None else unit_vector(up_C, "up_C")
        seed = checked_seed(seed)
        points, segs = checked_cloud(points_C, segments)
        if not has_distinct(points, self.min_points):
            return GraspSet.empty(frame)
        rng = np.random.default_rng(seed)
        parts = []
        if segs is None:
            parts.append(self._predict_target(points, None, -1, rng, up))
        else:
            ids, counts = np.unique(segs[segs >= 0], return_counts=True)
            for sid in ids[counts >= self.min_points]:
                parts.append(self._predict_target(points, segs, int(sid), rng, up))
        parts = [p for p in parts if p is not None]
        if not parts:
            return GraspSet.empty(frame)
        X, widths, scores, contacts, ids = (np.concatenate(a) for a in zip(*parts))
        keep = _non_duplicates(X, scores, self.max_grasps)
        return GraspSet(X[keep], widths[keep], scores[keep], contacts[keep], ids[keep], frame)

    # ------------------------------------------------------------------ one target

    def _predict_target(self, points, segs, sid, rng, up):
        is_target = np.ones(len(points), bool) if segs is None else segs == sid
        target_raw = points[is_target]
        centre = target_raw.mean(axis=0)
        if segs is not None:           # crop: every point the hand can reach near the target
            radius = np.sqrt(((target_raw - centre) ** 2).sum(1).max()) + self.crop_margin
            near = ((points - centre) ** 2).sum(1) <= radius ** 2
            crop, crop_target = points[near], is_target[near]
        else:
            crop, crop_target = points, is_target
        vox, lab, _ = voxel_downsample(crop, self.voxel, crop_target.astype(np.int64))
        target, others = vox[lab == 1], vox[lab == 0]

        plane = self._support_plane(others if segs is not None else vox, target, centre, up)
        if plane is not None:
            n_s, c_s, _ = plane
            height = others @ n_s - c_s
            others = others[height > self.table_clearance]        # table inliers and what lies below
            if segs is None:                                      # no labels: the target = off the plane
                h = target @ n_s - c_s
                target = target[h > self.table_clearance]
        if len(target) < max(3, self.min_contact_points):
            return None
        normals = estimate_normals(target, self.normal_neighbours, self.viewpoint)
        if self.viewpoint is None:
            away = target - target.mean(axis=0)
            normals *= np.where((normals * away).sum(1) < 0, -1.0, 1.0)[:, None]

        mirrored, mirrored_normals = np.zeros((0, 3)), np.zeros((0, 3))
        if self.mirror and self.viewpoint is not None and plane is not None:
            mirrored, mirrored_normals = self._complete(target, normals, plane[0], crop)

        P = np.concatenate([target, mirrored, others])
        kind = np.concatenate([np.full(len(target), 0), np.full(len(mirrored), 1), np.full(len(others), 2)])
        nrm = np.concatenate([normals, mirrored_normals, np.zeros((len(others), 3))])
        target_tree = cKDTree(target)

        samples = _farthest_points(target, self.n_samples, rng)
        r, R, top = self._frames(target, normals, target_tree, samples, plane, mirrored)
        # frames sharing a reference point are evaluated together, on the points the hand can reach
        refs, group = np.unique(r, axis=0, return_inverse=True)
        reach = np.sqrt((_HAND_HALF_X + self.margin) ** 2
                        + (_HAND_HALF_Y + self.max_width / 2 + self.margin) ** 2
                        + (_D - _HAND_BOTTOM + max(-self.offsets[0], 0) + self.margin) ** 2)
        reach = max(reach, _TIP - _D + self.offsets[-1] + self.margin)
        tree = cKDTree(P)
        order = np.argsort(group.ravel(), kind="stable")
        bounds = np.searchsorted(group.ravel()[order], np.arange(len(refs) + 1))
        out = []
        for g, near in enumerate(tree.query_ball_point(refs, reach)):
            frames = order[bounds[g]:bounds[g + 1]]
            near = np.asarray(near, dtype=np.int64)
            res = self._evaluate(refs[g], R[frames], top[frames], P[near], kind[near], nrm[near], plane)
            if res is not None:
                out.append(res)
        if not out:
            return None
        X, widths, scores, contacts = (np.concatenate(a) for a in zip(*out))
        return X, widths, scores, contacts, np.full(len(X), sid, np.int64)

    def _support_plane(self, candidates, target, target_centre, up):
        """(n, c, inliers) of the support plane n.x = c below the target, n towards the camera, or None;
        with ``up`` (unit, or None) n within MAX_SUPPORT_TILT of it."""
        if len(candidates) < 50:
            return None
        view = self.viewpoint

        def accept(normals, offsets):
            if view is not None:                  # orient the hypotheses towards the camera
                flip = normals @ view - offsets < 0
            else:                                 # ... or towards the target
                flip = normals @ target_centre - offsets < 0
            normals[flip] *= -1
            offsets[flip] *= -1
            h = target @ normals.T - offsets     # (M, K) target heights
            ok = (h < -0.01).mean(axis=0) <= 0.05
            if up is not None:
                ok &= normals @ up >= np.cos(MAX_SUPPORT_TILT)
            return ok

        fit = fit_plane(candidates, threshold=self.table_clearance, iterations=150, seed=0, accept=accept)
        if fit is None:
            return None
        n, c, inliers = fit
        ref = view if view is not None else target_centre
        if n @ ref - c < 0:
            n, c = -n, -c
        if inliers.sum() < 50 or (target @ n - c < -0.01).mean() > 0.05:
            return None
        # a support extends beyond what stands on it (a face of the target itself does not)
        above = target[target @ n - c > self.table_clearance]
        e1 = _any_perpendicular(n)
        basis = np.stack([e1, np.cross(n, e1)], axis=1)
        if len(above):
            beyond, _ = cKDTree(above @ basis).query(candidates[inliers] @ basis)
            if (beyond > 0.02).sum() < 20:
                return None
        return n, c, inliers

    def _complete(self, target, normals, n_s, crop):
        """The target's unseen back (points and normals), see step 4 of the module docstring."""
        v = target.mean(axis=0) - self.viewpoint
        v_h = v - (v @ n_s) * n_s
        if np.linalg.norm(v_h) < 0.2 * np.linalg.norm(v):    # looking nearly straight down: no back side
            return np.zeros((0, 3)), np.zeros((0, 3))
        v_h /= np.linalg.norm(v_h)
        u = np.cross(n_s, v_h)
        depth, lateral = target @ v_h, target @ u
        lo, hi = np.percentile(depth, [1, 99])
        l_lo, l_hi = np.percentile(lateral, [1, 99])
        k = max(1, int(0.03 * len(target)))
        order = np.argsort(lateral)
        m_lat = 0.5 * (depth[order[:k]].mean() + depth[order[-k:]].mean())
        m = float(np.clip(max(0.5 * (lo + hi), m_lat), lo, hi))
        axis_point = m * v_h + 0.5 * (l_lo + l_hi) * u
        front = depth < m - self.voxel / 2
        flip = np.eye(3) - 2 * np.outer(v_h, v_h) - 2 * np.outer(u, u)      # half turn about n_s
        back = (target[front] - axis_point) @ flip + axis_point
        back_normals = normals[front] @ flip
        seen_through = _in_front_of_surface(back - self.viewpoint, crop - self.viewpoint, self.voxel)
        return back[~seen_through], back_normals[~seen_through]

    # ------------------------------------------------------------------ candidate frames

    def _frames(self, target, normals, target_tree, samples, plane, completed):
        """Candidate frames of all samples: reference points (F, 3), rotations R_CG (F, 3, 3) and
        top-down flags (F,), see step 5 of the module docstring."""
        p, a0 = target[samples], -normals[samples]
        # curvature axis: minor principal direction of the normals around each sample
        nbs = target_tree.query_ball_point(p, 0.015)
        lens = np.array([len(n) for n in nbs])
        flat_idx = np.concatenate(nbs).astype(np.int64)
        outer = np.einsum("ki,kj->kij", normals[flat_idx], normals[flat_idx])
        cov = np.add.reduceat(outer, np.concatenate([[0], np.cumsum(lens)[:-1]]), axis=0)
        w, vec = np.linalg.eigh(cov)
        curved = w[:, 1] > 0.02 * np.maximum(w[:, 2], 1e-12)
        axis = vec[:, :, 0].copy()
        flat = np.flatnonzero(~curved)         # flat patches: an edge of the target's outline seen along a0
        if len(flat):
            keys, inverse = np.unique(np.round(a0[flat] / 0.02), axis=0, return_inverse=True)
            outline = [_footprint_axis(target, a0[flat[np.flatnonzero(inverse.ravel() == i)[0]]])
                       for i in range(len(keys))]
            axis[flat] = np.asarray(outline)[inverse.ravel()]
        e = axis - np.einsum("ni,ni->n", axis, a0)[:, None] * a0
        weak = np.linalg.norm(e, axis=1) < 1e-3
        e[weak] = np.cross(a0[weak], np.where(np.abs(a0[weak, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]]))
        e /= np.linalg.norm(e, axis=1, keepdims=True)
        f = np.cross(a0, e)
        th = self.closing_angles[None, :, None]
        y = np.cos(th) * e[:, None] + np.sin(th) * f[:, None]                      # (n, C, 3)
        ph = self.tilts[None, None, :, None]
        a = np.cos(ph) * a0[:, None, None] + np.sin(ph) * np.cross(y, a0[:, None])[:, :, None]
        y = np.broadcast_to(y[:, :, None], a.shape)
        refs = [np.broadcast_to(p[:, None, None], a.shape).reshape(-1, 3)]
        ys, zs = [y.reshape(-1, 3)], [a.reshape(-1, 3)]
        if plane is not None and self.top_down:
            n_s = plane[0]
            e1 = _footprint_axis(np.concatenate([target, completed]), n_s)
            e2 = np.cross(n_s, e1)
            top_axes = np.stack([e1, e2, _unit(e1 + e2), _unit(e1 - e2)])
            basis = np.stack([e1, e2], axis=1)
            heights = target @ n_s
            close = cKDTree(target @ basis).query_ball_point(p @ basis, 0.01)
            top_ref = target[[c[int(np.argmax(heights[c]))] for c in close]]          # highest nearby
            refs.append(np.repeat(top_ref, len(top_axes), axis=0))
            ys.append(np.tile(top_axes, (len(p), 1)))
            zs.append(np.broadcast_to(-n_s, (len(p) * len(top_axes), 3)))
        ys, zs = np.concatenate(ys), np.concatenate(zs)
        R = np.stack([np.cross(ys, zs), ys, zs], axis=2)
        top = np.zeros(len(R), bool)
        top[len(refs[0]):] = True
        return np.concatenate(refs), R, top

    # ------------------------------------------------------------------ evaluation of frames

    def _evaluate(self, r, R, top, P, kind, nrm, plane):
        """Slides each frame along its approach (see step 6); returns (X, widths, scores, contacts) of the
        valid ones, or None."""
        F, S, m = len(R), self.offsets, self.margin
        nS = len(S)
        Q = (P - r) @ np.ascontiguousarray(R.transpose(1, 2, 0).reshape(3, 3 * F))     # one BLAS call
        Qx, Qy, Qz = Q[:, :F], Q[:, F:2 * F], Q[:, 2 * F:]                  # R^T (P - r), (K, F) each
        col_x = _FINGER_HALF_X + m
        y_half = _HAND_HALF_Y + self.max_width / 2 + m
        ax_ = np.abs(Qx)
        reach = (ax_ <= _HAND_HALF_X + m) & (np.abs(Qy) <= y_half) & (Qz >= S[0] - _D + _HAND_BOTTOM - m)
        near_a = reach & (ax_ <= col_x) & (Qz <= S[-1] - _D + _TIP + m)              # near the fingers
        near_b = reach & (ax_ > col_x) & (Qz <= S[-1] - _D + _PALM_TOP + m)           # the palm's outer parts
        fb, kb = np.nonzero(near_b.T)                                     # pairs (frame, point), by frame
        qb = np.stack([Qx[kb, fb], Qy[kb, fb], Qz[kb, fb]], axis=1)
        fi, ki = np.nonzero(near_a.T)
        if len(fi) == 0:
            return None
        q = np.stack([Qx[ki, fi], Qy[ki, fi], Qz[ki, fi]], axis=1)
        qx, qy = np.abs(q[:, 0]), q[:, 1]
        t = kind[ki]
        zG = q[:, 2:3] - S[None] + _D                                      # (P, S): z of the point in G
        per_frame = _Segments(fi, F)

        # the closing extent: target points between the fingers, clustered along y around the reference
        col = ((t <= 1) & (np.abs(qy) < _WINDOW))[:, None] & (zG >= _PALM_TOP + m) & (zG <= _TIP + m)
        B = int(round(2 * _WINDOW / _BIN))
        b = np.clip(((qy + _WINDOW) / _BIN).astype(np.int64), 0, B - 1)
        pi, si = np.nonzero(col)
        occ = np.bincount((fi[pi] * nS + si) * B + b[pi], minlength=F * nS * B).reshape(F, nS, B) > 0
        bins = np.arange(B)
        cum = np.concatenate([np.zeros((F, nS, 1), np.int64), np.cumsum(occ, axis=2)], axis=2)
        occ_d = cum[..., np.minimum(bins + _GAP_BINS + 1, B)] > cum[..., np.maximum(bins - _GAP_BINS, 0)]
        c = B // 2
        left = np.where(~occ_d & (bins <= c), bins, -1).max(axis=2) + 1
        right = np.where(~occ_d & (bins >= c), bins, B).min(axis=2) - 1
        has_run = occ_d[..., c]
        in_run = col & (b[:, None] >= left[fi]) & (b[:, None] <= right[fi]) & has_run[fi]
        lo = per_frame(np.minimum, np.where(in_run, qy[:, None], np.inf), np.inf)
        hi = per_frame(np.maximum, np.where(in_run, qy[:, None], -np.inf), -np.inf)
        ok = has_run & np.isfinite(lo) & (hi - lo <= self.max_width)
        lo, hi = np.where(ok, lo, 0.0), np.where(ok, hi, 0.0)
        yc, width = 0.5 * (lo + hi), hi - lo
        half_o = 0.5 * np.minimum(width + self.open_extra, gripper.MAX_OPENING)
        alive = ok.any(axis=1)
        if not alive.any():
            return None
        if not alive.all():                                               # drop hopeless frames early
            keep = alive[fi]
            fi, ki, q, t, qx, qy, zG, in_run = (a[keep] for a in (fi, ki, q, t, qx, qy, zG, in_run))
            fb, qb = fb[alive[fb]], qb[alive[fb]]
            per_frame = _Segments(fi, F)

        # collisions of the hand at each offset (points of the cluster are what it closes on)
        y = np.abs(qy[:, None] - yc[fi])
        side = y - half_o[fi]
        hit = np.zeros(zG.shape, bool)
        for cen, h in _FIXED:
            hit |= (qx <= h[0] + m)[:, None] & (y <= h[1] + m) & (np.abs(zG - cen[2]) <= h[2] + m)
        for cen, h in _SIDED:
            hit |= ((qx <= h[0] + m)[:, None] & (side >= cen[1] - h[1] - m) & (side <= cen[1] + h[1] + m)
                    & (np.abs(zG - cen[2]) <= h[2] + m))
        hit |= (side < m) & (zG >= _PALM_TOP) & (zG <= _TIP + m)        # between the fingers
        hit &= ~in_run
        collide = per_frame(np.logical_or, hit, False)
        if len(fb):                                                       # the palm's outer parts
            xb, zb = np.abs(qb[:, 0]), qb[:, 2:3] - S[None] + _D
            yb = np.abs(qb[:, 1:2] - yc[fb])
            hit_b = np.zeros(zb.shape, bool)
            for cen, h in _FIXED:
                hit_b |= (xb <= h[0] + m)[:, None] & (yb <= h[1] + m) & (np.abs(zb - cen[2]) <= h[2] + m)
            collide |= _Segments(fb, F)(np.logical_or, hit_b, False)

        # contact evidence: seen target points between the pads (top-down: anywhere above the pad bottom)
        pad_z = np.where(top[fi][:, None], zG <= _D + _PAD_HALF_Z, np.abs(zG - _D) <= _PAD_HALF_Z)
        contact = in_run & (t == 0)[:, None] & (qx <= _PAD_HALF_X)[:, None] & pad_z
        support = per_frame(np.add, contact.astype(np.int64), 0)

        valid = ok & ~collide & (support >= self.min_contact_points)
        if plane is not None:
            n_s, c_s, _ = plane
            nu = np.einsum("fji,j->fi", R, n_s)                           # support normal in G
            ax, ay, az = np.abs(nu[:, 0:1]), np.abs(nu[:, 1:2]), nu[:, 2:3]
            base = (r @ n_s - c_s) + nu[:, 1:2] * yc + az * (S[None] - _D)
            lowest = np.full((F, nS), np.inf)
            for cen, h in _FIXED:
                lowest = np.minimum(lowest, az * cen[2] - ax * h[0] - ay * h[1] - np.abs(az) * h[2])
            for cen, h in _SIDED:
                lowest = np.minimum(lowest, az * cen[2] - ay * (half_o + cen[1]) - ax * h[0] - ay * h[1]
                                    - np.abs(az) * h[2])
            valid &= base + lowest >= self.table_clearance
        chosen = np.flatnonzero(valid.any(axis=1))
        if len(chosen) == 0:
            return None
        s_idx = nS - 1 - np.argmax(valid[:, ::-1], axis=1)                # deepest valid offset

        # antipodality at the chosen offsets: best normal near each end of the extent
        pair_s = s_idx[fi]
        run_now = in_run[np.arange(len(fi)), pair_s]
        ny = np.einsum("pi,pi->p", nrm[ki], R[fi, :, 1])
        tol = 0.003
        lo_f, hi_f = lo[fi, pair_s], hi[fi, pair_s]
        a_lo = per_frame(np.maximum, np.where(run_now & (qy - lo_f <= tol), -ny, -1.0), -1.0)
        a_hi = per_frame(np.maximum, np.where(run_now & (hi_f - qy <= tol), ny, -1.0), -1.0)
        antipodal = np.clip((np.minimum(a_lo, a_hi) - self.cos_cone) / (1 - self.cos_cone), 0.0, 1.0)
        if self.viewpoint is None:         # complete cloud: both contacts observed, both must hold
            grip = antipodal > 0
        else:                              # single view: a seen slanted contact slips, an unseen one may not
            grip = ((a_lo >= self.cos_cone) | (np.abs(a_lo) < _EDGE_ON)) & ((a_hi >= self.cos_cone)
                                                                          | (np.abs(a_hi) < _EDGE_ON))
        chosen = chosen[grip[chosen]]
        if len(chosen) == 0:
            return None
        rows = np.arange(F)
        n_support = support[rows, s_idx]
        w_a, w_n, w_t = self.weights
        score = w_a * antipodal + w_n * np.minimum(1.0, n_support / self.full_support)
        if plane is None:                  # no support plane: no top-down term
            score /= w_a + w_n
        else:
            score = (score + w_t * np.clip(-(R[:, :, 2] @ plane[0]), 0.0, 1.0)) / (w_a + w_n + w_t)

        f = chosen
        s_f, yc_f, w_f = S[s_idx[f]], yc[f, s_idx[f]], width[f, s_idx[f]]
        Rf = R[f]
        pad_centre = r + Rf[:, :, 1] * yc_f[:, None] + Rf[:, :, 2] * s_f[:, None]
        X = np.tile(np.eye(4), (len(f), 1, 1))
        X[:, :3, :3] = Rf
        X[:, :3, 3] = pad_centre - _D * Rf[:, :, 2]
        contacts = pad_centre - 0.5 * w_f[:, None] * Rf[:, :, 1]
        return X, w_f, np.clip(score[f], 0.0, 1.0), contacts


# ---------------------------------------------------------------------- helpers

class _Segments:
    """Reductions of per-pair values over the pairs of each frame (``frames`` sorted, F frames)."""

    def __init__(self, frames: np.ndarray, F: int):
        self.F = F
        self.present = np.bincount(frames, minlength=F) > 0
        self.starts = np.searchsorted(frames, np.arange(F))[self.present]

    def __call__(self, ufunc, values: np.ndarray, empty) -> np.ndarray:
        out = np.full((self.F,) + values.shape[1:], empty, dtype=values.dtype)
        out[self.present] = ufunc.reduceat(values, self.starts, axis=0)
        return out


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _any_perpendicular(a: np.ndarray) -> np.ndarray:
    return _unit(np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0]))


def _footprint_axis(points: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Direction (unit, perpendicular to n) of an edge of the smallest-area rectangle around the points
    projected onto the plane of normal n (a box's edge; arbitrary for round footprints)."""
    e1 = _any_perpendicular(n)
    e2 = np.cross(n, e1)
    flat = points @ np.stack([e1, e2], axis=1)
    try:
        hull = flat[ConvexHull(flat).vertices]
    except Exception:            # degenerate footprint (a line): its direction
        d = flat.max(0) - flat.min(0)
        return _unit(e1 * d[0] + e2 * d[1]) if np.linalg.norm(d) > 0 else e1
    edges = np.roll(hull, -1, axis=0) - hull
    angles = np.mod(np.arctan2(edges[:, 1], edges[:, 0]), np.pi / 2)
    c, s = np.cos(angles), np.sin(angles)
    a = hull @ np.stack([c, s])            # (H, E) coordinates along each candidate direction
    b = hull @ np.stack([-s, c])
    area = (a.max(0) - a.min(0)) * (b.max(0) - b.min(0))
    best = int(area.argmin())
    return _unit(c[best] * e1 + s[best] * e2)


def _farthest_points(points: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of k farthest-point samples of ``points``, starting at a random (seeded) point."""
    k = min(k, len(points))
    chosen = np.empty(k, np.int64)
    chosen[0] = rng.integers(len(points))
    dist = ((points - points[chosen[0]]) ** 2).sum(1)
    for i in range(1, k):
        chosen[i] = int(dist.argmax())
        dist = np.minimum(dist, ((points - points[chosen[i]]) ** 2).sum(1))
    return chosen


def _in_front_of_surface(query: np.ndarray, observed: np.ndarray, tolerance: float) -> np.ndarray:
    """(N,) mask of the query points (camera-centred, z forward) the camera saw through: the observed
    surface along their ray (angular bins of about one voxel at 1 m) lies farther than them + tolerance."""
    if len(query) == 0 or len(observed) == 0:
        return np.zeros(len(query), bool)
    step = tolerance                                   # rad: ~ one voxel at 1 m

    def keys(p):
        z = np.maximum(p[:, 2], 1e-6)
        u, v = (np.floor(p[:, i] / z / step).astype(np.int64) for i in (0, 1))
        return u * 1_000_003 + v

    ok = observed[:, 2] > 0
    k_obs, z_obs = keys(observed[ok]), observed[ok, 2]
    order = np.lexsort((z_obs, k_obs))
    k_sorted, z_sorted = k_obs[order], z_obs[order]
    first = np.concatenate([[True], k_sorted[1:] != k_sorted[:-1]])
    k_unique, z_near = k_sorted[first], z_sorted[first]             # nearest observed depth per bin
    k_q = keys(query)
    pos = np.clip(np.searchsorted(k_unique, k_q), 0, len(k_unique) - 1)
    found = (k_unique[pos] == k_q) & (query[:, 2] > 0)
    return found & (query[:, 2] < z_near[pos] - tolerance)


def _non_duplicates(X: np.ndarray, scores: np.ndarray, limit: int) -> np.ndarray:
    """Indices, best score first, of grasps that are no near-duplicate (pad centres within 5 mm, approach
    and closing axes within 10 deg up to the hand's symmetry) of a better one; at most ``limit``."""
    order = np.argsort(-scores, kind="stable")
    centres = X[:, :3, 3] + _D * X[:, :3, 2]
    cos_tol = np.cos(np.radians(10.0))
    kept: list[int] = []
    for i in order:
        if kept:
            k = np.array(kept)
            close = np.linalg.norm(centres[k] - centres[i], axis=1) < 0.005
            same = ((X[k, :3, 2] @ X[i, :3, 2]) > cos_tol) & (np.abs(X[k, :3, 1] @ X[i, :3, 1]) > cos_tol)
            if np.any(close & same):
                continue
        kept.append(int(i))
        if len(kept) >= limit:
            break
    return np.array(kept, dtype=np.int64)
