"""Grasp generation for the Franka Panda hand: Contact-GraspNet (PyTorch) and an antipodal baseline.

Every generator maps a point cloud ``points_C`` (metres, in a camera frame C) and optional per-point
segment ids to a :class:`~grasping.types.GraspSet` of gripper poses ``X_CG`` (G = Drake's ``panda_hand``
body frame). This package never imports ``pickplace``.
"""

from grasping.types import GraspSet

__all__ = ["GraspSet"]
