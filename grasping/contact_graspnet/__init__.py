"""Contact-GraspNet (Sundermeyer et al., ICRA 2021) in PyTorch.

``model`` (network), ``ops`` (PointNet++ point operations), ``representation`` (contact grasps <-> X_CG),
``losses``, ``checkpoint`` (strict save/load) and ``inference`` (the grasp generator).
"""

from grasping.contact_graspnet.checkpoint import CheckpointError, save_checkpoint
from grasping.contact_graspnet.inference import ContactGraspNetGenerator
from grasping.contact_graspnet.model import ContactGraspNet, ContactGraspNetConfig, SetAbstractionConfig

__all__ = ["CheckpointError", "ContactGraspNet", "ContactGraspNetConfig", "ContactGraspNetGenerator",
           "SetAbstractionConfig", "save_checkpoint"]
