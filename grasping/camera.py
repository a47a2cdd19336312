"""Depth images from a real or simulated camera -> a segmented point cloud in the camera frame C.

Conventions (those of RealSense, Azure Kinect and Drake's ``RgbdSensor``): C has z along the optical axis
(forward), x right and y down in the image; pixel (u, v) is column u, row v, counted from the top-left
pixel's centre, so a point at depth z lies at x = (u - cx) z / fx, y = (v - cy) z / fy (metres; fx, fy,
cx, cy in pixels). Depth is the distance along z, not along the ray; 0 marks a pixel with no return.

Files: depth as a 16-bit single-channel PNG (millimetres by default: ``depth_scale`` 0.001, the RealSense
convention) or a ``.npy`` array (float metres, or unsigned integers times ``depth_scale``); a mask as an
8- or 16-bit single-channel PNG or an integer ``.npy``, 0 = background, any other value the id of an
object (the grasps' ``segment_id``); an optional RGB image (PNG or JPEG) of the same size colours the
cloud. Every reader raises :class:`InputError`, naming the input (``field``) and what was expected.
"""

from __future__ import annotations

import io
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

MAX_SIDE = 4096
"""Largest image width or height accepted (pixels)."""
MAX_DEPTH = 100.0
"""Largest depth accepted after scaling (m): beyond it the scale is surely wrong."""
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
PNG_END = b"\x00\x00\x00\x00IEND\xaeB`\x82"
NPY_MAGIC = b"\x93NUMPY"


class InputError(ValueError):
    """Bad camera input: ``field`` names the input or key at fault; the message says what was expected."""

    def __init__(self, field: str, message: str):
        super().__init__(f"{field}: {message}")
        self.field = field


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels (no distortion: rectify first); ``width`` and ``height`` (pixels) are
    checked against the image when given."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int | None = None
    height: int | None = None

    def __post_init__(self) -> None:
        for key in ("fx", "fy"):
            value = getattr(self, key)
            if not _finite_number(value) or value <= 0:
                raise InputError(f"intrinsics.{key}", f"expected a finite number > 0 (pixels), got {value!r}")
        for key in ("cx", "cy"):
            if not _finite_number(getattr(self, key)):
                raise InputError(f"intrinsics.{key}", f"expected a finite number (pixels), got {getattr(self, key)!r}")
        for key in ("width", "height"):
            value = getattr(self, key)
            if value is not None and (isinstance(value, bool) or not isinstance(value, int)
                                      or not 0 < value <= MAX_SIDE):
                raise InputError(f"intrinsics.{key}", f"expected an integer in [1, {MAX_SIDE}] (pixels), got {value!r}")
        object.__setattr__(self, "fx", float(self.fx))
        object.__setattr__(self, "fy", float(self.fy))
        object.__setattr__(self, "cx", float(self.cx))
        object.__setattr__(self, "cy", float(self.cy))

    @property
    def K(self) -> np.ndarray:
        """The 3x3 camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def to_dict(self) -> dict:
        out = {"fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy}
        if self.width is not None:
            out["width"] = self.width
        if self.height is not None:
            out["height"] = self.height
        return out

    @classmethod
    def from_dict(cls, data, field: str = "intrinsics") -> Intrinsics:
        """From ``{"fx", "fy", "cx", "cy"[, "width", "height"]}`` or ``{"K": 3x3 nested list[, "width",
        "height"]}`` (Drake's ``CameraInfo`` and ROS ``CameraInfo.k`` flattened to 9 numbers also fit "K")."""
        if not isinstance(data, dict):
            raise InputError(field, f"expected an object with fx, fy, cx, cy (or K), got {type(data).__name__}")
        allowed = {"fx", "fy", "cx", "cy", "width", "height", "K"}
        unknown = sorted(set(data) - allowed)
        if unknown:
            raise InputError(f"{field}.{unknown[0]}", f"unknown key; expected some of {sorted(allowed)}")
        values = {k: data[k] for k in ("width", "height") if k in data}
        if "K" in data:
            if any(k in data for k in ("fx", "fy", "cx", "cy")):
                raise InputError(f"{field}.K", "give either K or fx, fy, cx, cy, not both")
            K = np.asarray(data["K"], dtype=object).reshape(-1)
            if K.size != 9 or not all(_finite_number(v) for v in K):
                raise InputError(f"{field}.K", f"expected 3x3 finite numbers, got {data['K']!r}")
            K = K.astype(np.float64).reshape(3, 3)
            if K[0, 1] != 0 or K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0 or K[2, 2] != 1:
                raise InputError(f"{field}.K", f"expected [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], got {K.tolist()}")
            values.update(fx=K[0, 0], fy=K[1, 1], cx=K[0, 2], cy=K[1, 2])
        else:
            for k in ("fx", "fy", "cx", "cy"):
                if k not in data:
                    raise InputError(f"{field}.{k}", "missing; expected fx, fy, cx, cy in pixels (or K)")
                values[k] = data[k]
        try:
            return cls(**values)
        except InputError as e:
            raise InputError(e.field.replace("intrinsics", field, 1), str(e).split(": ", 1)[1]) from None

    def check_image(self, shape: tuple[int, int], field: str = "depth") -> None:
        """Raise unless an image of ``shape`` (height, width) fits these intrinsics."""
        h, w = shape
        if self.width is not None and self.width != w or self.height is not None and self.height != h:
            raise InputError(field, f"image is {w}x{h} pixels, the intrinsics say {self.width}x{self.height}")
        if not (-w <= self.cx <= 2 * w and -h <= self.cy <= 2 * h):
            raise InputError("intrinsics.cx", f"principal point ({self.cx}, {self.cy}) lies far outside the "
                             f"{w}x{h} image; expected pixels of this image")


def read_intrinsics(path: str | Path) -> Intrinsics:
    """Intrinsics from a JSON file (see :meth:`Intrinsics.from_dict`)."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except OSError as e:
        raise InputError(str(path), f"cannot read the intrinsics file ({e.strerror})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise InputError(str(path), f"expected a JSON object with fx, fy, cx, cy ({e})") from None
    return Intrinsics.from_dict(data, field=str(path))


def decode_depth(data: bytes, depth_scale: float | None = None, field: str = "depth") -> np.ndarray:
    """(H, W) float64 depth in metres (0 = no return) from the bytes of a 16-bit PNG or a ``.npy`` file.

    ``depth_scale`` (m per unit) applies to integer data (None: 0.001, millimetres); float ``.npy`` data are
    metres (None or 1.0). NaN, inf and negative depths are refused (mark missing pixels 0).
    """
    if depth_scale is not None and (not _finite_number(depth_scale) or depth_scale <= 0):
        raise InputError("depth_scale", f"expected a finite number > 0 (metres per unit), got {depth_scale!r}")
    raw = _decode_array(data, field)
    if raw.ndim == 3 and raw.shape[2] == 1:
        raw = raw[:, :, 0]
    if raw.ndim != 2:
        raise InputError(field, f"expected a single-channel (H, W) depth image, got shape {raw.shape}")
    if np.issubdtype(raw.dtype, np.floating):
        if depth_scale not in (None, 1.0):
            raise InputError("depth_scale", f"float depth is metres already; got depth_scale {depth_scale} "
                             "(leave it out, or send integer depth)")
        depth = raw.astype(np.float64)
    elif np.issubdtype(raw.dtype, np.unsignedinteger) and raw.dtype.itemsize == 2 or raw.dtype == np.uint32:
        depth = raw.astype(np.float64) * (0.001 if depth_scale is None else float(depth_scale))
    else:
        raise InputError(field, f"expected 16-bit unsigned (PNG or .npy) or float metres (.npy), got dtype {raw.dtype}")
    bad = ~np.isfinite(depth)
    if bad.any():
        v, u = np.argwhere(bad)[0]
        raise InputError(field, f"{int(bad.sum())} pixels are NaN or inf (first at row {v}, column {u}); "
                         "expected finite depths, 0 where there is no return")
    if (depth < 0).any():
        raise InputError(field, f"negative depth {depth.min()} m; expected depths >= 0, 0 where there is no return")
    if depth.max(initial=0.0) > MAX_DEPTH:
        raise InputError(field, f"depth up to {depth.max():.4g} m after scaling; expected <= {MAX_DEPTH} m "
                         "(check depth_scale: PNG depth is millimetres by default)")
    if not (depth > 0).any():
        raise InputError(field, "no pixel has a depth > 0")
    return depth


def decode_mask(data: bytes, shape: tuple[int, int], field: str = "mask") -> np.ndarray:
    """(H, W) int64 object ids (0 = background) from a single-channel PNG or an integer ``.npy``."""
    raw = _decode_array(data, field)
    if raw.ndim == 3 and raw.shape[2] == 1:
        raw = raw[:, :, 0]
    if raw.ndim != 2:
        raise InputError(field, f"expected a single-channel (H, W) label image, got shape {raw.shape}")
    if raw.dtype == bool:
        raw = raw.astype(np.uint8)
    if not np.issubdtype(raw.dtype, np.integer):
        raise InputError(field, f"expected integer object ids, got dtype {raw.dtype}")
    if raw.shape != tuple(shape):
        raise InputError(field, f"mask is {raw.shape[1]}x{raw.shape[0]} pixels, the depth image "
                         f"{shape[1]}x{shape[0]}; expected the same size")
    if raw.size and (raw.min() < 0 or raw.max() > 65535):
        raise InputError(field, f"ids range over [{raw.min()}, {raw.max()}]; expected 0 (background) to 65535")
    return raw.astype(np.int64)


def decode_rgb(data: bytes, shape: tuple[int, int], field: str = "rgb") -> np.ndarray:
    """(H, W, 3) uint8 colours from a PNG or JPEG of the depth image's size."""
    from PIL import Image

    image = _open_image(data, field)
    if image.mode not in ("RGB", "RGBA", "L", "P"):
        raise InputError(field, f"expected an 8-bit RGB image, got mode {image.mode}")
    rgb = np.asarray(image.convert("RGB"))
    Image.Image.close(image)
    if rgb.shape[:2] != tuple(shape):
        raise InputError(field, f"image is {rgb.shape[1]}x{rgb.shape[0]} pixels, the depth image "
                         f"{shape[1]}x{shape[0]}; expected the same size")
    return rgb


def read_file(path: str | Path, field: str) -> bytes:
    try:
        return Path(path).read_bytes()
    except OSError as e:
        raise InputError(field, f"cannot read {path} ({e.strerror})") from None


@dataclass(frozen=True)
class CameraCloud:
    """The cloud of one depth image: points_C (N, 3) m, segments (N,) (mask id, -1 where the mask is 0 or
    absent; None without a mask), colours (N, 3) uint8 or None, pixels (N, 2) as (row, column)."""

    points_C: np.ndarray
    segments: np.ndarray | None
    colors: np.ndarray | None
    pixels: np.ndarray


def depth_to_cloud(depth: np.ndarray, K: Intrinsics, mask: np.ndarray | None = None, rgb: np.ndarray | None = None,
                   depth_range: tuple[float, float] | None = None) -> CameraCloud:
    """Back-project every pixel with a depth > 0 (and within ``depth_range`` (min, max) m, if given)."""
    depth = np.asarray(depth, dtype=np.float64)
    K.check_image(depth.shape)
    valid = depth > 0
    if depth_range is not None:
        lo, hi = depth_range
        if not (_finite_number(lo) and _finite_number(hi) and 0 <= lo < hi):
            raise InputError("depth_range", f"expected [min, max] metres with 0 <= min < max, got {list(depth_range)}")
        valid &= (depth >= lo) & (depth <= hi)
    v, u = np.nonzero(valid)
    z = depth[v, u]
    points = np.column_stack([(u - K.cx) * z / K.fx, (v - K.cy) * z / K.fy, z])
    segments = None
    if mask is not None:
        ids = mask[v, u]
        segments = np.where(ids > 0, ids, -1).astype(np.int64)
    colors = None if rgb is None else rgb[v, u].astype(np.uint8)
    return CameraCloud(points, segments, colors, np.column_stack([v, u]))


def encode_depth_png(depth_m: np.ndarray, depth_scale: float = 0.001) -> bytes:
    """A 16-bit PNG of ``depth_m`` (finite metres >= 0, 0 = no return) in units of ``depth_scale``."""
    from PIL import Image

    d = np.asarray(depth_m, dtype=np.float64)
    if not np.isfinite(d).all() or (d < 0).any():
        raise ValueError("depth_m must be finite and >= 0 (0 where there is no return; Drake marks pixels "
                         "beyond its range inf: set them to 0 first)")
    units = np.round(d / depth_scale)
    if units.max(initial=0) > 65535:
        raise ValueError(f"depth {d.max()} m does not fit 16 bits at depth_scale {depth_scale}")
    buffer = io.BytesIO()
    Image.fromarray(np.clip(units, 0, 65535).astype(np.uint16)).save(buffer, format="PNG")
    return buffer.getvalue()


def encode_png(image: np.ndarray) -> bytes:
    """A PNG of an (H, W) uint8/uint16 label image or an (H, W, 3) uint8 colour image."""
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(np.asarray(image)).save(buffer, format="PNG")
    return buffer.getvalue()


def _decode_array(data: bytes, field: str) -> np.ndarray:
    if not isinstance(data, (bytes, bytearray)) or not data:
        raise InputError(field, "empty; expected the bytes of a PNG or .npy file")
    if data[:6] == NPY_MAGIC:
        try:
            array = np.load(io.BytesIO(data), allow_pickle=False)
        except (ValueError, OSError, EOFError) as e:
            raise InputError(field, f"not a readable .npy array ({e})") from None
        if array.ndim >= 2 and max(array.shape[:2]) > MAX_SIDE:
            raise InputError(field, f"image is {array.shape[1]}x{array.shape[0]} pixels; at most {MAX_SIDE} a side")
        return array
    image = _open_image(data, field)
    try:
        array = np.asarray(image)
    except (OSError, ValueError, SyntaxError) as e:
        raise InputError(field, f"truncated or corrupt image ({e})") from None
    finally:
        image.close()
    if image.mode in ("I;16", "I;16B", "I;16L") and array.dtype != np.uint16:
        array = array.astype(np.uint16)
    return array


def _open_image(data: bytes, field: str):
    from PIL import Image, UnidentifiedImageError

    if not isinstance(data, (bytes, bytearray)) or not data:
        raise InputError(field, "empty; expected the bytes of an image file")
    try:
        image = Image.open(io.BytesIO(data))
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError) as e:
        if data[:8] == PNG_MAGIC:
            raise InputError(field, f"truncated or corrupt PNG ({type(e).__name__})") from None
        raise InputError(field, f"not a PNG, JPEG or .npy file ({type(e).__name__})") from None
    if data[:8] == PNG_MAGIC and not data.endswith(PNG_END):
        raise InputError(field, "truncated PNG (it does not end with the IEND chunk)")
    w, h = image.size
    if max(w, h) > MAX_SIDE:
        raise InputError(field, f"image is {w}x{h} pixels; at most {MAX_SIDE} a side")
    try:
        image.load()
    except (OSError, ValueError, SyntaxError) as e:
        raise InputError(field, f"truncated or corrupt image ({e})") from None
    return image


def _finite_number(value) -> bool:
    return (isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))
            and math.isfinite(float(value)))
