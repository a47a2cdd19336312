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

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from grasping import gripper
from grasping.cloud import in_frames, pairs_within, pca_normals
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
GRASP_BLOCK = 64
"""Grasps checked together: their (grasp, nearby point) pairs are tested as one array (a few MB)."""
CELL = 0.015
"""[m] edge of the cubic cells that bin the cloud: the cells near a hand are tested before their points."""


class _Grid:
    """Points (N, 3) binned in cubic cells of edge CELL, each cell with its centre and its points."""

    HALF_DIAGONAL = np.sqrt(3.0) / 2 * CELL
    """[m] every point of a cell lies within this distance of the cell's centre (so on every axis of any frame)."""

    def __init__(self, points: np.ndarray):
        self.points = points
        keys = np.floor(points / CELL).astype(np.int64)
        low = keys.min(axis=0)
        span = keys.max(axis=0) - low + 1
        flat = ((keys[:, 0] - low[0]) * span[1] + keys[:, 1] - low[1]) * span[2] + keys[:, 2] - low[2]
        self.order = np.argsort(flat, kind="stable")
        _, self.starts, self.counts = np.unique(flat[self.order], return_index=True, return_counts=True)
        self.centres = (keys[self.order[self.starts]] + 0.5) * CELL
        self.tree = cKDTree(self.centres)

    def near(self, centres: np.ndarray, radius: float, X: np.ndarray,
             may_hold: Callable[[np.ndarray, np.ndarray, float], np.ndarray]) -> tuple[np.ndarray, ...]:
        """The points that may matter to each grasp (centre i (G, 3), pose X[i]): those of the cells
        within ``radius`` (m) of its centre that ``may_hold(g, c_G, grow)`` keeps (the cells' centres c_G in the
        grasp frames X[g], every point of a cell within ``grow`` of its centre). Returns, by grasp, the
        grasp index (P,) ascending, the point in that grasp's frame G (P, 3) and the point's index (P,)."""
        g, c = pairs_within(centres, self.tree, radius + self.HALF_DIAGONAL)
        keep = may_hold(g, in_frames(self.centres[c], g, X, translate=True), self.HALF_DIAGONAL)
        g, c = g[keep], c[keep]
        counts = self.counts[c]
        g = np.repeat(g, counts)
        j = self.order[np.repeat(self.starts[c] - np.cumsum(counts) + counts, counts) + np.arange(len(g))]
        return g, in_frames(self.points[j], g, X, translate=True), j


def check_grasps(grasps: GraspSet, points: np.ndarray, opening_margin: float = gripper.COMMAND_MARGIN,
                 margin: float = 0.003, mu: float = FRICTION, k: int = 16, segments: np.ndarray | None = None,
                 shadow_depth: float = 0.0, own_shadow_depth: float = 0.0, tree: cKDTree | None = None
                 ) -> CloudChecks:
    """Run both checks (module docstring) for ``grasps`` on the finite cloud ``points`` (M, 3), metres.

    ``segments`` (M,): integer ids, -1 = none (no shadow); the grasps' ``segment_ids`` say which is their own.
    Without segments every point counts as the grasp's own (``own_shadow_depth``). Depths in metres.
    ``tree``: a ``cKDTree(points)`` the caller already has (several checks of one cloud build it once)."""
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
    if tree is None:
        tree = cKDTree(points)
    elif tree.n != len(points):
        raise ValueError(f"tree holds {tree.n} points, the cloud {len(points)}")
    commanded = np.clip(grasps.widths + opening_margin, 0.0, gripper.MAX_OPENING)
    centres = grasps.X[:, :3, 3] + _REACH_Z * grasps.X[:, :3, 2]
    labels = np.zeros(len(points), np.int64) if segments is None else np.asarray(segments).astype(np.int64)
    deepest = max(shadow_depth, own_shadow_depth)
    # A point in a box lies within _REACH (+ the margin) of the hand's centre, and a hidden point within
    # ``deepest`` behind the observed one it stands behind: the cells within that reach whose points may lie
    # in the hand's bounds (_HandTest.near) hold every point that can matter.
    reach = _REACH + np.sqrt(3.0) * margin
    steps = np.arange(1, int(np.floor(deepest / SHADOW_STEP + 1e-9)) + 1) * SHADOW_STEP
    sources = np.flatnonzero(labels != -1) if len(steps) else np.zeros(0, np.int64)
    if len(sources):  # only the points of segments hide space behind them (not the table's, id -1)
        rays = points[sources] / np.maximum(np.linalg.norm(points[sources], axis=1, keepdims=True), 1e-300)
        source_grid = _Grid(points[sources])
    grid, hand = _Grid(points), _HandTest(margin)
    own = grasps.segment_ids
    for s in range(0, n, GRASP_BLOCK):
        block = np.arange(s, min(s + GRASP_BLOCK, n))
        g, p_G, _ = grid.near(centres[block], reach, grasps.X[block],
                              lambda g, c_G, grow: hand.near(c_G, commanded[block][g], grow=grow))
        keep = hand.near(p_G, commanded[block][g])
        found = [(g[keep], p_G[keep])]
        if len(sources):
            # the hidden space behind each observed point of a segment: samples every SHADOW_STEP along its
            # camera ray, as deep as its segment allows (the grasp's own segment or another one)
            g, s_G, j = source_grid.near(
                centres[block], reach + deepest, grasps.X[block],
                lambda g, c_G, grow: hand.near(c_G, commanded[block][g], grow=grow + deepest))
            if segments is None:
                depth = np.full(len(g), own_shadow_depth)
            else:
                depth = np.where(labels[sources[j]] == own[block][g], own_shadow_depth, shadow_depth)
            keep = np.flatnonzero((depth > 0) & hand.near(s_G, commanded[block][g], grow=depth))
            g, s_G, depth = g[keep], s_G[keep], depth[keep]
            u_G = in_frames(rays[j[keep]], g, grasps.X[block], translate=False)
            for step in steps:
                deep = np.flatnonzero(depth >= step - 1e-9)
                if not len(deep):
                    break
                q = s_G[deep] + step * u_G[deep]
                inside = hand.near(q, commanded[block][g[deep]])
                found.append((g[deep][inside], q[inside]))
        opening[block] = hand.clear_openings(np.concatenate([f[1] for f in found]),
                                             np.concatenate([f[0] for f in found]), commanded[block])
    clear = ~np.isnan(opening)
    normals = pca_normals(points, tree.query(grasps.contacts, k=k)[1])
    friction = np.abs(np.einsum("ni,ni->n", normals, grasps.X[:, :3, 1])) >= np.cos(np.arctan(mu))
    return CloudChecks(clear, opening, friction)


class _HandTest:
    """Point-in-hand tests in G for openings from a grasp's commanded one up to MAX_OPENING, boxes grown by
    ``margin``. ``near`` is a cheap superset of the points any such box can hold (the palm's bounding box, and
    the band the fingers sweep between the commanded opening and fully open), so that the exact box tests run
    on few points: the object between the fingers and the space around the hand drop out first."""

    def __init__(self, margin: float):
        fully_open = gripper.hand_boxes(gripper.MAX_OPENING)
        palm = [b for b in fully_open if b.name.startswith("palm")]
        closed = [b for b in gripper.hand_boxes(0.0) if not b.name.startswith("palm")]
        fingers = [b for b in fully_open if not b.name.startswith("palm")]
        self.palm_lo = np.min([b.center - b.size / 2 for b in palm], axis=0) - margin
        self.palm_hi = np.max([b.center + b.size / 2 for b in palm], axis=0) + margin
        self.finger_x = max(abs(b.center[0]) + b.size[0] / 2 for b in fingers) + margin
        self.finger_z = (min(b.center[2] - b.size[2] / 2 for b in fingers) - margin,
                         max(b.center[2] + b.size[2] / 2 for b in fingers) + margin)
        self.inner = min(abs(b.center[1]) - b.size[1] / 2 for b in closed) - margin  # at opening 0
        self.outer = max(abs(b.center[1]) + b.size[1] / 2 for b in fingers) + margin  # fully open
        self.margin = margin
        self.palm_boxes = palm
        self.fingers = closed

    def near(self, p_G: np.ndarray, opening: float, grow: np.ndarray | float = 0.0) -> np.ndarray:
        """(...,) mask of the points (..., 3) that a box may hold at an opening in [opening, MAX_OPENING], each
        point's bounds grown by ``grow`` (a scalar or one value per point)."""
        g = np.asarray(grow, dtype=np.float64)
        x, y, z = p_G[..., 0], p_G[..., 1], p_G[..., 2]
        lo, hi = self.palm_lo, self.palm_hi
        in_palm = ((x >= lo[0] - g) & (x <= hi[0] + g) & (y >= lo[1] - g) & (y <= hi[1] + g)
                   & (z >= lo[2] - g) & (z <= hi[2] + g))
        ax, ay = np.abs(x), np.abs(y)
        finger = ((ax <= self.finger_x + g) & (z >= self.finger_z[0] - g) & (z <= self.finger_z[1] + g)
                  & (ay >= self.inner + opening / 2 - g) & (ay <= self.outer + g))
        return in_palm | finger

    def clear_openings(self, p_G: np.ndarray, g: np.ndarray, commanded: np.ndarray) -> np.ndarray:
        """(G,) per grasp i: its commanded opening ``commanded[i]`` if no point of ``p_G`` (P, 3) that belongs to
        it (``g`` (P,) grasp indices) lies inside the hand there, else MAX_OPENING if none lies inside the fully
        open hand, else NaN. The palm does not move with the fingers; boxes grown by the margin."""
        palm = np.zeros(len(commanded), bool)
        for box in self.palm_boxes:
            palm[g[self._inside(p_G, box.center, box.size)]] = True
        opening = np.where(palm, np.nan, commanded)
        test = ~palm                                # grasps whose fingers are tested at the next opening
        fully_open = np.full(len(commanded), gripper.MAX_OPENING)
        for o, blocked_to in ((commanded, gripper.MAX_OPENING), (fully_open, np.nan)):
            mine = test[g]
            p, owner = p_G[mine], g[mine]
            hit = np.zeros(len(commanded), bool)
            for box in self.fingers:                # at opening 0; the pads' inner faces move out by o / 2
                centre = np.broadcast_to(box.center, (len(p), 3)).copy()
                centre[:, 1] = np.sign(box.center[1]) * (o[owner] / 2 + abs(box.center[1]))
                hit[owner[self._inside(p, centre, box.size)]] = True
            opening[hit] = blocked_to
            test = hit
        return opening

    def _inside(self, p: np.ndarray, centre: np.ndarray, size: np.ndarray) -> np.ndarray:
        """(P,) mask of the points p (P, 3) inside the box(es) ``centre`` (3,) or (P, 3), ``size`` (3,), grown by
        the margin (as :meth:`gripper.Box.contains`)."""
        return np.all(np.abs(p - centre) <= size / 2 + self.margin, axis=-1)
