"""Perception: a station camera's depth and label images -> a segmented point cloud (the Drake system
:class:`PerceptionSystem`, or :func:`observe` on a station's context).

The depth camera's point cloud has one point per pixel (row-major), so the label
image gives each point the label of the body it belongs to. The station's labels
are body indices (Drake's default perception label), which map to object names.
Invalid pixels (no return, out of the depth range) are dropped.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.perception import PointCloud
from pydrake.systems.framework import Context, LeafSystem
from pydrake.systems.sensors import ImageLabel16I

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


def segment_cloud(cloud: PointCloud, label_image: ImageLabel16I, X_WC: RigidTransform, names: list[str],
                  labels: list[int]) -> Observation:
    """The one label-to-segments step: the camera's cloud (one point per pixel, row-major) without invalid
    points, each point the segment ``names.index(name)`` of the object whose label value (``labels``, in the
    order of ``names``) its pixel shows, NO_SEGMENT elsewhere."""
    xyz = cloud.xyzs().T
    valid = np.isfinite(xyz).all(axis=1)
    seen = label_image.data[:, :, 0].reshape(-1)[valid]
    segments = np.full(int(valid.sum()), NO_SEGMENT, dtype=np.int64)
    for segment, label in enumerate(labels):
        segments[seen == label] = segment
    colors = cloud.rgbs().T[valid].copy() if cloud.has_rgbs() else np.zeros((int(valid.sum()), 3), np.uint8)
    return Observation(points_C=xyz[valid].astype(np.float64), colors=colors, segments=segments,
                       segment_names=list(names), X_WC=RigidTransform(X_WC))


def target_segments(observation: Observation, target: str | None) -> np.ndarray:
    """(N,) segment ids for a grasp generator: ``target``'s points 0, every other object's points -2, -3, ...
    (in segment order: objects not to grasp), the rest -1; without a target each object its own id >= 0."""
    if target is None:
        return observation.segments.copy()
    out = np.full(len(observation.segments), NO_SEGMENT, dtype=np.int64)
    others = (i for i, name in enumerate(observation.segment_names) if name != target)
    for k, other in enumerate(others):
        out[observation.segments == other] = -2 - k
    if target in observation.segment_names:
        out[observation.segments == observation.segment_id(target)] = 0
    return out


class PerceptionSystem(LeafSystem):
    """A camera's cloud and label image -> the segmented cloud, evaluated when read.

    Ports: inputs ``point_cloud_C`` (PointCloud), ``label_image`` (ImageLabel16I), ``X_WC`` (RigidTransform);
    outputs ``observation`` (Observation), and for a grasp generator (grasping.system.GraspGeneratorSystem)
    ``point_cloud`` (PointCloud in C of the observation's points, invalid pixels dropped), ``segments``
    (np.ndarray (N,) of :func:`target_segments` for ``target``) and ``X_WC``. ``names``: the objects, in
    segment order; ``labels``: their label values in the image (the station labels each body with its body
    index: :func:`object_labels`); ``target``: the object to grasp (None: every object)."""

    def __init__(self, names: list[str], labels: list[int], target: str | None = None):
        super().__init__()
        if len(names) != len(labels) or len(set(labels)) != len(labels):
            raise ValueError(f"need one distinct label per object, got names {names} and labels {labels}")
        if target is not None and target not in names:
            raise ValueError(f"target {target!r} is not one of the objects {names}")
        self._names, self._labels, self._target = list(names), [int(v) for v in labels], target
        self.DeclareAbstractInputPort("point_cloud_C", AbstractValue.Make(PointCloud()))
        self.DeclareAbstractInputPort("label_image", AbstractValue.Make(ImageLabel16I()))
        self.DeclareAbstractInputPort("X_WC", AbstractValue.Make(RigidTransform()))
        empty = Observation(np.zeros((0, 3)), np.zeros((0, 3), np.uint8), np.zeros(0, np.int64), self._names,
                            RigidTransform())
        observation = self.DeclareAbstractOutputPort("observation", lambda: AbstractValue.Make(empty), self._calc)
        after = {observation.cache_entry().ticket()}
        self.DeclareAbstractOutputPort("point_cloud", lambda: AbstractValue.Make(PointCloud()), self._calc_cloud,
                                       prerequisites_of_calc=after)
        self.DeclareAbstractOutputPort("segments", lambda: AbstractValue.Make(np.zeros(0, np.int64)),
                                       self._calc_segments, prerequisites_of_calc=after)
        self.DeclareAbstractOutputPort("X_WC", lambda: AbstractValue.Make(RigidTransform()),
                                       lambda context, output: output.set_value(self._seen(context).X_WC),
                                       prerequisites_of_calc=after)

    @classmethod
    def for_station(cls, station: Station, target: str | None = None) -> PerceptionSystem:
        names = list(station.objects)
        return cls(names, [int(station.object_body(name).index()) for name in names], target)

    def _seen(self, context) -> Observation:
        return self.GetOutputPort("observation").Eval(context)

    def _calc(self, context, output) -> None:
        output.set_value(segment_cloud(self.get_input_port(0).Eval(context), self.get_input_port(1).Eval(context),
                                       self.get_input_port(2).Eval(context), self._names, self._labels))

    def _calc_cloud(self, context, output) -> None:
        points_C = self._seen(context).points_C
        cloud = PointCloud(len(points_C))
        cloud.mutable_xyzs()[:] = points_C.T  # float32: the camera's own values
        output.set_value(cloud)

    def _calc_segments(self, context, output) -> None:
        output.set_value(target_segments(self._seen(context), self._target))


def observe(station: Station, context: Context, camera: str | None = None) -> Observation:
    """Renders `camera` (default: the first) in the station's `context` and segments its cloud.

    `context` is the station diagram's context (use diagram.GetMyContextFromRoot for a larger diagram).
    """
    camera = camera or station.camera_names[0]
    diagram = station.diagram
    names = list(station.objects)
    return segment_cloud(diagram.GetOutputPort(f"{camera}.point_cloud_C").Eval(context),
                         diagram.GetOutputPort(f"{camera}.label_image").Eval(context),
                         diagram.GetOutputPort(f"{camera}.X_WC").Eval(context), names,
                         [int(station.object_body(name).index()) for name in names])
