"""Perception: a station camera's depth and label images -> a segmented point cloud.

The depth camera's point cloud has one point per pixel (row-major), so the label
image gives each point the label of the body it belongs to. The station's labels
are body indices (Drake's default perception label), which map to object names.
Invalid pixels (no return, out of the depth range) are dropped.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform
from pydrake.systems.framework import Context

from pickplace.station import Station

NO_SEGMENT = -1


@dataclass
class Observation:
    """What one camera sees: points in its frame C, their colours and object segments."""
    points_C: np.ndarray  # (N, 3) [m]
    colors: np.ndarray  # (N, 3) uint8
    segments: np.ndarray  # (N,) int: index into `segment_names`, NO_SEGMENT for table, bin, robot
    segment_names: list[str]  # object name of each segment id
    X_WC: RigidTransform

    @property
    def points_W(self) -> np.ndarray:
        """(N, 3) points in world [m]."""
        return self.X_WC.multiply(self.points_C.T).T

    def segment_id(self, name: str) -> int:
        return self.segment_names.index(name)

    def visible_points(self, name: str) -> int:
        """Number of points of object `name` in the view (0 when it is hidden or not in the scene)."""
        return int((self.segments == self.segment_id(name)).sum()) if name in self.segment_names else 0


def object_labels(station: Station) -> dict[int, str]:
    """Label value -> object name: the station renders each body with its body index as label."""
    return {int(station.object_body(name).index()): name for name in station.objects}


def observe(station: Station, context: Context, camera: str | None = None) -> Observation:
    """Renders `camera` (default: the first) in the station's `context` and segments its cloud.

    `context` is the station diagram's context (use diagram.GetMyContextFromRoot for a larger diagram).
    """
    camera = camera or station.camera_names[0]
    diagram = station.diagram
    cloud = diagram.GetOutputPort(f"{camera}.point_cloud_C").Eval(context)
    labels = diagram.GetOutputPort(f"{camera}.label_image").Eval(context).data[:, :, 0].reshape(-1)
    X_WC = diagram.GetOutputPort(f"{camera}.X_WC").Eval(context)
    xyz = cloud.xyzs().T
    valid = np.isfinite(xyz).all(axis=1)
    names = list(station.objects)
    label_to_segment = {label: names.index(name) for label, name in object_labels(station).items()}
    segments = np.full(int(valid.sum()), NO_SEGMENT, dtype=np.int64)
    for label, segment in label_to_segment.items():
        segments[labels[valid] == label] = segment
    return Observation(points_C=xyz[valid].astype(np.float64), colors=cloud.rgbs().T[valid].copy(),
                       segments=segments, segment_names=names, X_WC=RigidTransform(X_WC))
