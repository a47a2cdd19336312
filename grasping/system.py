"""Drake system wrapping a grasp generator: point cloud in camera frame C -> GraspSet in world frame W.

Input ports: ``point_cloud`` (abstract drake PointCloud, points in C, metres; NaN/inf points are
ignored), ``X_WC`` (abstract RigidTransform, camera pose in W) and the optional ``segments`` (abstract
np.ndarray (N,) of integer segment ids in the cloud's point order: >= 0 objects to grasp, <= -2 objects
not to grasp (obstacles the generator may reason about), -1 = none; unconnected = no segments).
Output port: ``grasps_W`` (abstract GraspSet of X_WG, frame "W"). The output is cached and recomputed
only when an input changes. The generator is also given the upward direction of W (+z, against
gravity) in C, ``up_C`` = R_CW [0, 0, 1].
"""

from __future__ import annotations

from typing import Any

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.perception import PointCloud
from pydrake.systems.framework import Context, LeafSystem

from grasping.cloud import up_in_camera
from grasping.types import GraspSet


class GraspGeneratorSystem(LeafSystem):
    """Runs ``generator.predict(points_C, segments, seed=seed, up_C=up_C)`` (Contact-GraspNet or the
    antipodal sampler; any object with that method returning a GraspSet in C) and re-expresses the result
    in W.
    ``local_regions=True`` is passed on to generators that support it (Contact-GraspNet)."""

    def __init__(self, generator: Any, seed: int = 0, local_regions: bool = False):
        super().__init__()
        self._generator = generator
        self._seed = seed
        self._options = {"local_regions": True} if local_regions else {}
        self._cloud_port = self.DeclareAbstractInputPort("point_cloud", AbstractValue.Make(PointCloud()))
        self._pose_port = self.DeclareAbstractInputPort("X_WC", AbstractValue.Make(RigidTransform()))
        self._segments_port = self.DeclareAbstractInputPort("segments", AbstractValue.Make(np.zeros(0, np.int64)))
        inputs = (self._cloud_port, self._pose_port, self._segments_port)
        self.DeclareAbstractOutputPort(
            "grasps_W", lambda: AbstractValue.Make(GraspSet.empty("W")), self._calc_grasps,
            prerequisites_of_calc={self.input_port_ticket(port.get_index()) for port in inputs})

    def _calc_grasps(self, context: Context, output: AbstractValue) -> None:
        cloud: PointCloud = self._cloud_port.Eval(context)
        X_WC: RigidTransform = self._pose_port.Eval(context)
        segments = self._segments_port.Eval(context) if self._segments_port.HasValue(context) else None
        points_C = np.array(cloud.xyzs(), dtype=np.float64).T
        if segments is not None:
            segments = np.asarray(segments)
            if segments.shape != (len(points_C),):
                raise ValueError(f"GraspGeneratorSystem: 'segments' has shape {segments.shape}, "
                                 f"the point cloud has {len(points_C)} points")
        grasps_C = self._generator.predict(points_C, segments, seed=self._seed,
                                           up_C=up_in_camera(X_WC.rotation().matrix()), **self._options)
        output.set_value(grasps_C.transformed(X_WC.GetAsMatrix4(), "W"))
