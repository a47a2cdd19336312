"""Grasps from a depth image: the one code path that the CLI (``grasping predict``), the service
(``grasping serve``) and the Python client share, and the JSON schema of their answer.

Frames (monogram notation, 4x4 homogeneous matrices in metres): C is the camera's optical frame (z forward,
x right, y down; :mod:`grasping.camera`); G is the Franka Panda hand's base frame, Drake's ``panda_hand``
body (z = approach, from the hand's base towards the fingertips; y = closing direction, the fingers slide
along +-y; the pads' centre line, the tool centre point, lies ``tcp_offset_m`` = 0.1034 m along z). A grasp
is X_CG (the hand's pose in C), its contact width (m, the distance between the two finger contacts) and the
opening to command (width + 1 cm, at most 8 cm). Given the camera's pose X_BC in the robot's base frame B,
every grasp also carries X_BG = X_BC X_CG (:meth:`grasping.types.GraspSet.transformed` does the same).

Answer document (``schema`` "grasping.grasps/1"), grasps best first::

    {"schema": "grasping.grasps/1", "frame": "C", "generator": "contact_graspnet",
     "model": {"checkpoint": file name, "sha256": hex, "step": training step} | null,
     "gripper": {"name": "franka_panda_hand", "approach_axis": "z", "closing_axis": "y", "tcp_offset_m": ...,
                 "max_opening_m": 0.08, "command_margin_m": 0.01},
     "seed": 0, "n_points": 51234, "n_segments": 3, "X_BC": 4x4 | null,
     "grasps": [{"X_CG": 4x4, "X_BG": 4x4 | null, "width": m, "opening": m, "score": float,
                 "contact_C": [x, y, z], "segment_id": int (mask id, -1 = none)}, ...],
     "timing_s": {"decode": s, "predict": s}}
"""

from __future__ import annotations

import hashlib
import importlib
import inspect
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from grasping import gripper
from grasping.camera import CameraCloud, InputError, Intrinsics, decode_depth, decode_mask, decode_rgb, depth_to_cloud
from grasping.cloud import up_in_camera
from grasping.types import GraspSet

SCHEMA = "grasping.grasps/1"
GRIPPER = {"name": "franka_panda_hand", "approach_axis": "z", "closing_axis": "y",
           "tcp_offset_m": gripper.BASELINE_DEPTH, "max_opening_m": gripper.MAX_OPENING,
           "command_margin_m": gripper.COMMAND_MARGIN}
GENERATORS = ("contact_graspnet", "antipodal")
"""Built-in generator names; ``module:Name`` names any class or factory with a ``predict`` method."""


class PredictOptions(BaseModel):
    """Per-request settings (JSON types are checked strictly: ``"3"`` is not a number)."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)

    seed: int = Field(0, ge=0, le=2**31 - 1, description="Seed of the generator's sampling.")
    max_grasps: int = Field(100, ge=1, le=10000, description="Grasps returned at most, best first.")
    local_regions: bool = Field(False, description="Run Contact-GraspNet on a cube around each masked object "
                                "(needs a mask); other generators ignore it.")
    depth_scale: float | None = Field(None, gt=0, le=1.0, description="Metres per unit of integer depth "
                                      "(default 0.001, millimetres); float .npy depth is metres.")
    depth_range: list[float] | None = Field(None, min_length=2, max_length=2, description="[min, max] depth "
                                            "kept (m); pixels outside are dropped before the generator.")
    X_BC: list[list[float]] | None = Field(None, description="Camera pose in the robot base frame B (4x4): "
                                           "grasps then carry X_BG, and up = B's +z (against gravity).")
    up_C: list[float] | None = Field(None, min_length=3, max_length=3, description="Upward direction in C "
                                     "(against gravity), for a preference for grasps from above; from X_BC "
                                     "when that is given.")

    @field_validator("X_BC")
    @classmethod
    def _rigid(cls, X):
        if X is None:
            return X
        A = np.asarray(X, dtype=np.float64)
        if A.shape != (4, 4):
            raise ValueError(f"expected a 4x4 matrix, got shape {A.shape}")
        R = A[:3, :3]
        if not np.allclose(A[3], [0, 0, 0, 1]) or not np.allclose(R.T @ R, np.eye(3), atol=1e-5) \
                or abs(np.linalg.det(R) - 1) > 1e-5:
            raise ValueError("expected a rigid transform: orthonormal rotation with det +1, last row [0, 0, 0, 1]")
        return X

    @field_validator("up_C")
    @classmethod
    def _nonzero(cls, v):
        if v is not None and np.linalg.norm(v) < 1e-9:
            raise ValueError("expected a non-zero 3-vector")
        return v

    @field_validator("depth_range")
    @classmethod
    def _range(cls, v):
        if v is not None and not 0 <= v[0] < v[1]:
            raise ValueError(f"expected [min, max] with 0 <= min < max, got {v}")
        return v


def checked_options(data: Any, field: str = "options") -> PredictOptions:
    """PredictOptions from a dict (or a JSON string); errors become one :class:`InputError` naming the key."""
    try:
        if isinstance(data, (str, bytes)):
            return PredictOptions.model_validate_json(data)
        return PredictOptions.model_validate(data if data is not None else {})
    except ValidationError as e:
        raise input_error(e, field) from None


def input_error(error: ValidationError, field: str) -> InputError:
    """The first problem of a pydantic ValidationError as an InputError naming ``field.key``."""
    first = error.errors()[0]
    loc = ".".join(str(p) for p in (field, *first["loc"]))
    got = first.get("input")
    got = "" if isinstance(got, dict) else f", got {got!r}"[:120]
    return InputError(loc, f"{first['msg'][0].lower()}{first['msg'][1:]}{got}")


@dataclass(frozen=True)
class Prediction:
    """A generator's answer to one depth image: grasps X_CG (best first), the cloud it saw, the options."""

    grasps: GraspSet
    cloud: CameraCloud
    options: PredictOptions
    timing_s: dict


def predict_depth(generator: Any, depth_m: np.ndarray, K: Intrinsics, mask: np.ndarray | None = None,
                  rgb: np.ndarray | None = None, options: PredictOptions | None = None) -> Prediction:
    """Back-project ``depth_m`` (H, W metres, 0 = no return) with ``K``, segment it by ``mask`` (0 =
    background) and run ``generator.predict``; keeps the ``max_grasps`` best."""
    options = options or PredictOptions()
    start = time.perf_counter()
    cloud = depth_to_cloud(depth_m, K, mask, rgb, options.depth_range)
    if len(cloud.points_C) == 0:
        raise InputError("depth", "no pixel has a depth inside depth_range")
    up_C = None
    if options.X_BC is not None:
        up_C = up_in_camera(np.asarray(options.X_BC)[:3, :3])
    elif options.up_C is not None:
        up_C = np.asarray(options.up_C, dtype=np.float64)
    kwargs = {"seed": options.seed, "up_C": up_C}
    if options.local_regions:
        if mask is None:
            raise InputError("options.local_regions", "needs a mask (the regions are cut around masked objects)")
        if "local_regions" in inspect.signature(generator.predict).parameters:
            kwargs["local_regions"] = True  # generators without local regions (the antipodal baseline) ignore it
    grasps = generator.predict(cloud.points_C, cloud.segments, **kwargs)
    grasps = grasps.sorted_by_score().select(np.arange(min(len(grasps), options.max_grasps)))
    return Prediction(grasps, cloud, options, {"predict": time.perf_counter() - start})


def predict_bytes(generator: Any, depth: bytes, K: Intrinsics, mask: bytes | None = None, rgb: bytes | None = None,
                  options: PredictOptions | None = None) -> Prediction:
    """:func:`predict_depth` on the bytes of the files (depth PNG/.npy, mask PNG/.npy, RGB PNG/JPEG)."""
    options = options or PredictOptions()
    start = time.perf_counter()
    depth_m = decode_depth(depth, options.depth_scale)
    K.check_image(depth_m.shape)
    mask_ids = None if mask is None else decode_mask(mask, depth_m.shape)
    colours = None if rgb is None else decode_rgb(rgb, depth_m.shape)
    decoded = time.perf_counter() - start
    out = predict_depth(generator, depth_m, K, mask_ids, colours, options)
    return Prediction(out.grasps, out.cloud, out.options, {"decode": decoded, **out.timing_s})


def document(prediction: Prediction, generator_name: str, model: dict | None = None) -> dict:
    """The answer document (module docstring) of a prediction."""
    g, opts = prediction.grasps, prediction.options
    X_BG = None if opts.X_BC is None else np.asarray(opts.X_BC) @ g.X
    openings = np.minimum(g.widths + gripper.COMMAND_MARGIN, gripper.MAX_OPENING)
    segs = prediction.cloud.segments
    return {
        "schema": SCHEMA, "frame": "C", "generator": generator_name, "gripper": dict(GRIPPER),
        "model": None if model is None else {k: model[k] for k in ("checkpoint", "sha256", "step") if k in model},
        "seed": opts.seed, "n_points": len(prediction.cloud.points_C),
        "n_segments": 0 if segs is None else len(np.unique(segs[segs >= 0])), "X_BC": opts.X_BC,
        "grasps": [{"X_CG": g.X[i].tolist(), "X_BG": None if X_BG is None else X_BG[i].tolist(),
                    "width": float(g.widths[i]), "opening": float(openings[i]), "score": float(g.scores[i]),
                    "contact_C": g.contacts[i].tolist(), "segment_id": int(g.segment_ids[i])} for i in range(len(g))],
        "timing_s": dict(prediction.timing_s),
    }


def grasps_from_document(doc: dict) -> GraspSet:
    """The GraspSet (frame "C") of an answer document."""
    if not isinstance(doc, dict) or doc.get("schema") != SCHEMA:
        raise ValueError(f"not a {SCHEMA} document (its 'schema' is {doc.get('schema') if isinstance(doc, dict) else doc!r})")
    rows = doc["grasps"]
    if not rows:
        return GraspSet.empty("C")
    return GraspSet(np.array([r["X_CG"] for r in rows], dtype=np.float64), [r["width"] for r in rows],
                    [r["score"] for r in rows], [r["contact_C"] for r in rows],
                    np.array([r["segment_id"] for r in rows], dtype=np.int64), "C")


def make_generator(spec: str, checkpoint: str | Path | None = None, device: str = "cpu") -> tuple[Any, dict | None]:
    """A generator and its model metadata from a name: "contact_graspnet" (the network with the product's
    default inference settings, from ``checkpoint`` or the shipped one), "antipodal" (the baseline) or
    "module:Name" (a class or factory, called without arguments, whose result has ``predict``)."""
    if spec == "contact_graspnet":
        from grasping.contact_graspnet.checkpoint import DEFAULT_CHECKPOINT, read_checkpoint
        from grasping.contact_graspnet.inference import ContactGraspNetGenerator

        path = Path(checkpoint) if checkpoint is not None else DEFAULT_CHECKPOINT
        generator = ContactGraspNetGenerator.from_checkpoint(path, device)
        data = read_checkpoint(path)
        model = {"checkpoint": path.name, "sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
                 "config": json.loads(json.dumps(data["config"])), "step": data["metadata"].get("step"),
                 "model_card": "models/contact_graspnet/MODEL_CARD.md"}
        return generator, model
    if checkpoint is not None:
        raise InputError("checkpoint", f"only the contact_graspnet generator reads a checkpoint, not {spec!r}")
    if spec == "antipodal":
        from grasping.antipodal import AntipodalGenerator

        return AntipodalGenerator(), None
    module_name, sep, attr = spec.partition(":")
    if not sep or not module_name or not attr:
        raise InputError("generator", f"expected one of {', '.join(GENERATORS)} or module:Name, got {spec!r}")
    try:
        factory = getattr(importlib.import_module(module_name), attr)
    except ImportError as e:
        raise InputError("generator", f"cannot import module {module_name!r} ({e})") from None
    except AttributeError:
        raise InputError("generator", f"module {module_name!r} has no attribute {attr!r}") from None
    generator = factory()
    if not callable(getattr(generator, "predict", None)):
        raise InputError("generator", f"{spec} made a {type(generator).__name__}, which has no predict() method")
    return generator, None
