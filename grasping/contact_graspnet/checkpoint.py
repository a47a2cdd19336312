"""Saving and strictly loading Contact-GraspNet checkpoints.

A checkpoint is a ``torch.save`` dict: {"format", "version", "config" (ContactGraspNetConfig.to_dict()),
"state_dict", "metadata", "sha256"}. It is read with ``weights_only=True`` (a pickled payload executes nothing
and is refused). Loading never fills in or drops weights: a missing or unexpected key, a wrong shape or
dtype, a sparse or non-finite tensor, a wrong config, weights that do not match their ``sha256`` (a flipped
bit) or an unreadable file raise :class:`CheckpointError` naming the file and the offending key. Files
written before the digest existed (no ``sha256``) still load.
"""

from __future__ import annotations

import hashlib
import pickle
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


def tensor_digest(state_dict: dict[str, torch.Tensor]) -> str:
    """sha256 (hex) of a state dict: every key with its tensor's dtype, shape and bytes, in key order."""
    h = hashlib.sha256()
    for key in sorted(state_dict):
        value = state_dict[key]
        h.update(f"{key}\0{value.dtype}\0{tuple(value.shape)}\0".encode())
        h.update(value.detach().cpu().contiguous().reshape(-1).view(torch.uint8).numpy().tobytes())
    return h.hexdigest()


def checkpoint_dict(fmt: str, config: dict[str, Any], module: torch.nn.Module,
                    metadata: dict[str, Any] | None = None, version: int = VERSION) -> dict[str, Any]:
    """The dict a checkpoint file holds (module docstring) for ``module``'s weights, with their digest."""
    state = {k: v.detach().cpu().clone() for k, v in module.state_dict().items()}
    return {"format": fmt, "version": version, "config": config, "state_dict": state,
            "metadata": dict(metadata or {}), "sha256": tensor_digest(state)}


def save_checkpoint(model: ContactGraspNet, path: str | Path, metadata: dict[str, Any] | None = None) -> Path:
    """Write ``model``'s config and weights (and optional plain-data metadata) to ``path``; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(checkpoint_dict(FORMAT, model.config.to_dict(), model, metadata), path)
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
    except pickle.UnpicklingError:
        raise CheckpointError(f"{path}: not a readable checkpoint: it holds data other than tensors and plain "
                              "values, or is no torch file (refused without running any of it)") from None
    except Exception as exc:  # torch raises many types for truncated / foreign files
        reason = " ".join(str(exc).split())[:200]
        raise CheckpointError(f"{path}: not a readable checkpoint ({type(exc).__name__}: {reason})") from None
    if not isinstance(data, dict) or data.get("format") != fmt:
        raise CheckpointError(f"{path}: not a {kind} checkpoint (missing 'format': '{fmt}')")
    if data.get("version") != version:
        raise CheckpointError(f"{path}: checkpoint version {data.get('version')!r}, this code reads {version}")
    for key in ("config", "state_dict", "metadata"):
        if not isinstance(data.get(key), dict):
            raise CheckpointError(f"{path}: key '{key}' is missing or not a dict")
    for key, value in data["state_dict"].items():
        if not isinstance(value, torch.Tensor):
            raise CheckpointError(f"{path}: weight '{key}' is a {type(value).__name__}, not a tensor")
        if value.layout != torch.strided:
            raise CheckpointError(f"{path}: weight '{key}' is a {value.layout} tensor, expected a dense one")
    if "sha256" in data:
        if not isinstance(data["sha256"], str):
            raise CheckpointError(f"{path}: key 'sha256' is a {type(data['sha256']).__name__}, not a hex string")
        if tensor_digest(data["state_dict"]) != data["sha256"]:
            raise CheckpointError(f"{path}: the weights do not match the file's sha256 (the file is corrupted)")
    return data


def load_checkpoint(model_cls: type[ContactGraspNet], path: str | Path | None = None,
                    map_location: str | torch.device = "cpu") -> ContactGraspNet:
    """Build ``model_cls`` (a network class with a ``Config`` dataclass that has ``from_dict``) from a checkpoint's
    config, load its weights strictly, return it in eval mode."""
    if path is None:
        if not DEFAULT_CHECKPOINT.is_file():
            raise FileNotFoundError(
                f"no trained Contact-GraspNet checkpoint is shipped yet (expected {DEFAULT_CHECKPOINT}); "
                "pass the path of a checkpoint written by save_checkpoint()")
        path = DEFAULT_CHECKPOINT
    path = Path(path)
    data = read_checkpoint(path, map_location)
    try:
        config = model_cls.Config.from_dict(data["config"])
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
        if value.dtype != expected[key].dtype:
            raise CheckpointError(f"{path}: weight '{key}' is {value.dtype}, the network needs {expected[key].dtype}")
        if value.shape != expected[key].shape:
            raise CheckpointError(f"{path}: weight '{key}' has shape {tuple(value.shape)}, "
                                  f"the config needs {tuple(expected[key].shape)}")
        if value.is_floating_point() and not torch.isfinite(value).all():
            raise CheckpointError(f"{path}: weight '{key}' contains NaN or inf")
    model.load_state_dict(found, strict=True)
    model.metadata = data["metadata"]  # plain data: the step, the training config, calibrated inference settings
    return model.eval()
