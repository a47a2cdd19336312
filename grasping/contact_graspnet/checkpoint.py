"""Saving and strictly loading Contact-GraspNet checkpoints.

A checkpoint is a ``torch.save`` dict: {"format", "version", "config" (ContactGraspNetConfig.to_dict()),
"state_dict", "metadata"}. Loading never fills in or drops weights: a missing or unexpected key, a
wrong shape, a wrong config or an unreadable file raises :class:`CheckpointError` naming the file and the
offending key.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch

if TYPE_CHECKING:
    from grasping.contact_graspnet.model import ContactGraspNet

FORMAT = "pickplace.contact_graspnet"
VERSION = 1
DEFAULT_CHECKPOINT = Path(__file__).resolve().parents[2] / "models" / "contact_graspnet" / "contact_graspnet.pt"
"""Where the trained network is shipped (repository ``models/contact_graspnet/``)."""


class CheckpointError(ValueError):
    """A checkpoint file that cannot be used for the network it is loaded into."""


def save_checkpoint(model: ContactGraspNet, path: str | Path, metadata: dict[str, Any] | None = None) -> Path:
    """Write ``model``'s config and weights (and optional plain-data metadata) to ``path``; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}
    torch.save({"format": FORMAT, "version": VERSION, "config": model.config.to_dict(), "state_dict": state,
                "metadata": dict(metadata or {})}, path)
    return path


def read_checkpoint(path: str | Path, map_location: str | torch.device = "cpu", fmt: str = FORMAT,
                    version: int = VERSION, kind: str = "Contact-GraspNet") -> dict[str, Any]:
    """The validated top-level dict of a checkpoint file (weights not yet matched to a network). ``fmt``,
    ``version`` and ``kind`` (its name in errors) let other networks of the project (``grasping.rescore``)
    share the layout."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{kind} checkpoint {path} does not exist")
    try:
        data = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # torch raises many types for truncated / foreign files
        raise CheckpointError(f"{path}: not a readable checkpoint ({type(exc).__name__}: {exc})") from exc
    if not isinstance(data, dict) or data.get("format") != fmt:
        raise CheckpointError(f"{path}: not a {kind} checkpoint (missing 'format': '{fmt}')")
    if data.get("version") != version:
        raise CheckpointError(f"{path}: checkpoint version {data.get('version')!r}, this code reads {version}")
    for key in ("config", "state_dict", "metadata"):
        if not isinstance(data.get(key), dict):
            raise CheckpointError(f"{path}: key '{key}' is missing or not a dict")
    return data


def load_checkpoint(model_cls: type[ContactGraspNet], path: str | Path | None = None,
                    map_location: str | torch.device = "cpu") -> ContactGraspNet:
    """Build ``model_cls`` from a checkpoint's config, load its weights strictly, return it in eval mode."""
    from grasping.contact_graspnet.model import ContactGraspNetConfig

    if path is None:
        if not DEFAULT_CHECKPOINT.is_file():
            raise FileNotFoundError(
                f"no trained Contact-GraspNet checkpoint is shipped yet (expected {DEFAULT_CHECKPOINT}); "
                "pass the path of a checkpoint written by save_checkpoint()")
        path = DEFAULT_CHECKPOINT
    path = Path(path)
    data = read_checkpoint(path, map_location)
    try:
        config = ContactGraspNetConfig.from_dict(data["config"])
    except (ValueError, TypeError, KeyError) as exc:
        raise CheckpointError(f"{path}: invalid 'config': {exc}") from exc
    model = model_cls(config)
    expected, found = model.state_dict(), data["state_dict"]
    missing = sorted(set(expected) - set(found))
    unexpected = sorted(set(found) - set(expected))
    if missing or unexpected:
        raise CheckpointError(f"{path}: weights do not match the config: missing keys {missing[:5]}"
                              f"{' ...' if len(missing) > 5 else ''}, unexpected keys {unexpected[:5]}"
                              f"{' ...' if len(unexpected) > 5 else ''}")
    for key, value in found.items():
        if not isinstance(value, torch.Tensor):
            raise CheckpointError(f"{path}: weight '{key}' is a {type(value).__name__}, not a tensor")
        if value.shape != expected[key].shape:
            raise CheckpointError(f"{path}: weight '{key}' has shape {tuple(value.shape)}, "
                                  f"the config needs {tuple(expected[key].shape)}")
        if value.is_floating_point() and not torch.isfinite(value).all():
            raise CheckpointError(f"{path}: weight '{key}' contains NaN or inf")
    model.load_state_dict(found, strict=True)
    return model.eval()
