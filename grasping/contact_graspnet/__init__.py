"""Contact-GraspNet (Sundermeyer et al., ICRA 2021) in PyTorch.

``model`` (network), ``ops`` (PointNet++ point operations), ``representation`` (contact grasps <-> X_CG),
``losses``, ``checkpoint`` (strict save/load), ``settings`` (the inference settings) and ``inference`` (the
grasp generator). The names below are imported when first used, so that reading ``settings`` (a scenario
file's check) does not load torch.
"""

import importlib

_WHERE = {"CheckpointError": "checkpoint", "save_checkpoint": "checkpoint", "ContactGraspNetGenerator": "inference",
          "ContactGraspNet": "model", "ContactGraspNetConfig": "model", "SetAbstractionConfig": "model",
          "InferenceConfig": "settings"}
__all__ = sorted(_WHERE)


def __getattr__(name: str):
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{_WHERE[name]}"), name)
