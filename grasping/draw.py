"""Meshcat drawings of what a generator saw and chose: the point cloud and grasps as gripper outlines.

Everything is drawn in the frame of the cloud (C, or W when the caller passes world points) under one
Meshcat path, with ``X_VC`` placing that frame in the viewer (default: the camera frame turned so that its
image "up" (-y) points up the viewer's z).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat, MeshcatParams, Rgba
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.perception import BaseField, Fields, PointCloud

from grasping import gripper
from grasping.types import GraspSet

CAMERA_TO_VIEWER = RigidTransform(RollPitchYaw(-np.pi / 2, 0.0, 0.0), np.zeros(3))
"""X_VC for a camera frame C (z forward, y down) seen in a z-up viewer V."""
SEGMENT_COLOURS = np.array([[230, 25, 75], [60, 180, 75], [255, 225, 25], [0, 130, 200], [245, 130, 48],
                            [145, 30, 180], [70, 240, 240], [240, 50, 230], [210, 245, 60], [250, 190, 212]],
                           dtype=np.uint8)
"""Colours of segments 0, 1, ... (cycled); points on no segment are grey."""


def outline_G(opening: float) -> tuple[np.ndarray, np.ndarray]:
    """Line segments (start (K, 3), end (K, 3)) in G of a Panda hand opened to ``opening`` m: the stem from
    the hand's base, the bar between the fingers and the two fingers to their tips."""
    q = float(np.clip(opening, 0.0, gripper.MAX_OPENING)) / 2
    bar, tip = 0.066, gripper.BASELINE_DEPTH + 0.009
    start = np.array([[0, 0, 0], [0, -q, bar], [0, -q, bar], [0, q, bar]], dtype=np.float64)
    end = np.array([[0, 0, bar], [0, q, bar], [0, -q, tip], [0, q, tip]], dtype=np.float64)
    return start, end


def draw_cloud(meshcat: Meshcat, path: str, points: np.ndarray, colors: np.ndarray | None = None,
               segments: np.ndarray | None = None, point_size: float = 0.003) -> None:
    """The cloud (N, 3) coloured by ``colors`` (N, 3) uint8, else by segment, else grey."""
    points = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    if colors is None:
        colors = np.full((len(points), 3), 150, np.uint8)
        if segments is not None:
            on = segments >= 0
            colors[on] = SEGMENT_COLOURS[segments[on] % len(SEGMENT_COLOURS)]
    cloud = PointCloud(len(points), Fields(BaseField.kXYZs | BaseField.kRGBs))
    cloud.mutable_xyzs()[:] = points.T
    cloud.mutable_rgbs()[:] = np.asarray(colors, np.uint8).T
    meshcat.SetObject(path, cloud, point_size=point_size)


def draw_grasps(meshcat: Meshcat, path: str, grasps: GraspSet, count: int = 20, line_width: float = 2.0,
                chosen: int | None = 0) -> None:
    """The ``count`` best grasps as gripper outlines at their commanded opening, coloured by score (viridis:
    dark = low, yellow = high); the grasp at index ``chosen`` of the sorted set (None: none) is drawn thick
    and red."""
    from matplotlib import colormaps

    meshcat.Delete(path)
    g = grasps.sorted_by_score()
    n = min(count, len(g))
    if n == 0:
        return
    lo, hi = g.scores[:n].min(), g.scores[:n].max()
    cmap = colormaps["viridis"]
    for i in range(n):
        start, end = outline_G(min(g.widths[i] + gripper.COMMAND_MARGIN, gripper.MAX_OPENING))
        X = g.X[i]
        start, end = start @ X[:3, :3].T + X[:3, 3], end @ X[:3, :3].T + X[:3, 3]
        if chosen is not None and i == chosen:
            rgba, width = Rgba(1.0, 0.1, 0.1, 1.0), 3 * line_width
        else:
            r, gr, b, _ = cmap(0.5 if hi == lo else (g.scores[i] - lo) / (hi - lo))
            rgba, width = Rgba(r, gr, b, 1.0), line_width
        meshcat.SetLineSegments(f"{path}/{i:03d}", start.T, end.T, width, rgba)


def write_html(path: str | Path, points: np.ndarray, grasps: GraspSet, colors: np.ndarray | None = None,
               segments: np.ndarray | None = None, X_VC: RigidTransform | None = None, count: int = 20,
               max_points: int = 60000) -> Path:
    """A self-contained HTML page (opens offline) of the cloud (a seeded random ``max_points`` of it) and the
    best grasps, both in the same frame C placed in the viewer by ``X_VC`` (default :data:`CAMERA_TO_VIEWER`;
    pass X_BC to see them in the robot's base frame), seen from just behind the camera. The Meshcat server it
    uses listens on localhost only and closes when done."""
    if len(points) > max_points:
        keep = np.sort(np.random.default_rng(0).choice(len(points), max_points, replace=False))
        points = np.asarray(points)[keep]
        colors = None if colors is None else np.asarray(colors)[keep]
        segments = None if segments is None else np.asarray(segments)[keep]
    meshcat = Meshcat(MeshcatParams(host="localhost"))
    if X_VC is None:
        X_VC = CAMERA_TO_VIEWER
        meshcat.SetProperty("/Grid", "visible", False)  # the viewer's floor means nothing in the camera frame
        meshcat.SetProperty("/Axes", "visible", False)
    meshcat.SetTransform("/grasps", X_VC)
    draw_cloud(meshcat, "/grasps/cloud", points, colors, segments)
    draw_grasps(meshcat, "/grasps/candidates", grasps, count)
    # Look from 0.3 m behind the camera at the cloud's median point: the camera's own view, a little wider.
    if len(points):
        target = X_VC.multiply(np.median(np.asarray(points, dtype=np.float64), axis=0))
        eye = X_VC.multiply(np.array([0.0, 0.0, -0.3]))
        meshcat.SetCameraPose(eye, target)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(meshcat.StaticHtml())
    return path
