"""Python client of the grasp service (``grasping serve``): ``GraspClient(url).predict(depth, K)`` -> GraspSet.

The client sends the depth image as a 16-bit PNG in millimetres when it is given in metres as floats (the
service's default depth_scale), or as a ``.npy`` when ``lossless=True``; the mask as a 16-bit PNG.
"""

from __future__ import annotations

import io
from typing import Any

import httpx
import numpy as np

from grasping.api import grasps_from_document
from grasping.camera import Intrinsics, encode_depth_png, encode_png
from grasping.types import GraspSet


class GraspServiceError(RuntimeError):
    """The service refused a request: ``status`` (HTTP), ``field`` (the input at fault, if named)."""

    def __init__(self, status: int, detail: str, field: str | None = None):
        super().__init__(f"grasp service answered {status}: {detail}")
        self.status, self.detail, self.field = status, detail, field


class GraspClient:
    """Talks to a running service at ``url`` (e.g. ``http://127.0.0.1:8000``)."""

    def __init__(self, url: str = "http://127.0.0.1:8000", timeout: float = 120.0):
        self.url = url.rstrip("/")
        self._http = httpx.Client(base_url=self.url, timeout=timeout)

    def close(self) -> None:
        self._http.close()

    def __enter__(self) -> GraspClient:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def health(self) -> dict:
        return self._get("/v1/health")

    def model(self) -> dict:
        return self._get("/v1/model")

    def predict(self, depth: np.ndarray, K: Intrinsics | dict | np.ndarray, mask: np.ndarray | None = None,
                rgb: np.ndarray | None = None, lossless: bool = False, **options: Any) -> GraspSet:
        """Grasps X_CG for ``depth`` (H, W): float metres (0 = no return) or uint16 millimetres. ``K``: an
        :class:`~grasping.camera.Intrinsics`, a dict of fx, fy, cx, cy or a 3x3 matrix. ``options``: the
        fields of :class:`grasping.api.PredictOptions` (seed, max_grasps, local_regions, X_BC, ...)."""
        return grasps_from_document(self.predict_document(depth, K, mask, rgb, lossless, **options))

    def predict_document(self, depth: np.ndarray, K, mask: np.ndarray | None = None, rgb: np.ndarray | None = None,
                         lossless: bool = False, **options: Any) -> dict:
        """As :meth:`predict`, but the service's whole answer document (:mod:`grasping.api`)."""
        import json

        files = {"depth": ("depth.npy" if lossless else "depth.png", _depth_bytes(depth, lossless))}
        if mask is not None:
            files["mask"] = ("mask.png", encode_png(np.asarray(mask).astype(np.uint16)))
        if rgb is not None:
            files["rgb"] = ("rgb.png", encode_png(np.asarray(rgb, dtype=np.uint8)))
        options = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in options.items()}
        data = {"intrinsics": json.dumps(_intrinsics(K)), "options": json.dumps(options)}
        response = self._http.post("/v1/grasps", files=files, data=data)
        return self._answer(response)

    def _get(self, path: str) -> dict:
        return self._answer(self._http.get(path))

    @staticmethod
    def _answer(response: httpx.Response) -> dict:
        if response.status_code != 200:
            try:
                body = response.json()
                raise GraspServiceError(response.status_code, body.get("detail", response.text), body.get("field"))
            except ValueError:
                raise GraspServiceError(response.status_code, response.text) from None
        return response.json()


def _intrinsics(K) -> dict:
    if isinstance(K, Intrinsics):
        return K.to_dict()
    if isinstance(K, dict):
        return dict(K)
    return {"K": np.asarray(K, dtype=np.float64).reshape(3, 3).tolist()}


def _depth_bytes(depth: np.ndarray, lossless: bool) -> bytes:
    depth = np.asarray(depth)
    if lossless:
        buffer = io.BytesIO()
        np.save(buffer, depth, allow_pickle=False)
        return buffer.getvalue()
    return encode_png(depth) if depth.dtype == np.uint16 else encode_depth_png(depth)
