"""Depth rendering of triangle scenes with the simulated station's camera (numpy z-buffer rasteriser).

Camera frame C (Drake's convention): z along the optical axis, x right, y down in the image. Pixel (u, v)
has its centre at integer coordinates; a pixel back-projects to ((u - cx) z / fx, (v - cy) z / fy, z).
Depth is the z coordinate (as Drake's depth image), noisy (Gaussian sigma, clipped), valid in
[z_near, z_far]; invalid pixels are NaN.

The rasteriser enumerates, for each triangle, the pixel centres in its screen bounding box, keeps those
inside it (barycentric test), interpolates 1/z (perspective-correct), and keeps the nearest per pixel.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics and depth range; defaults = the station camera (scenarios/demo.yaml)."""

    width: int = 640
    height: int = 480
    fx: float = 615.0
    fy: float = 615.0
    cx: float = 319.5
    cy: float = 239.5
    z_near: float = 0.2
    z_far: float = 2.5
    depth_noise_sigma: float = 0.001
    depth_noise_clip: float = 0.005


STATION_CAMERA = CameraIntrinsics()


def rasterize(triangles_C: np.ndarray, labels: np.ndarray, camera: CameraIntrinsics = STATION_CAMERA,
              max_pairs: int = 1 << 22) -> tuple[np.ndarray, np.ndarray]:
    """Noise-free depth (H, W) (inf where nothing) and label (H, W) (-1 where nothing) images of triangles
    (F, 3, 3) in C with per-triangle integer ``labels`` (F,)."""
    w, h = camera.width, camera.height
    depth = np.full(h * w, np.inf)
    label = np.full(h * w, -1, dtype=np.int64)
    tri = np.asarray(triangles_C, dtype=np.float64)
    labels = np.asarray(labels)
    front = np.all(tri[:, :, 2] > 0.05, axis=1)
    tri, labels = tri[front], labels[front]
    if len(tri) == 0:
        return depth.reshape(h, w), label.reshape(h, w)
    z = tri[:, :, 2]
    u = camera.fx * tri[:, :, 0] / z + camera.cx
    v = camera.fy * tri[:, :, 1] / z + camera.cy
    u0 = np.clip(np.ceil(u.min(1)), 0, w).astype(np.int64)
    u1 = np.clip(np.floor(u.max(1)), -1, w - 1).astype(np.int64)
    v0 = np.clip(np.ceil(v.min(1)), 0, h).astype(np.int64)
    v1 = np.clip(np.floor(v.max(1)), -1, h - 1).astype(np.int64)
    nu, nv = u1 - u0 + 1, v1 - v0 + 1
    ok = (nu > 0) & (nv > 0)
    # screen-space edge functions of each triangle
    area = (u[:, 1] - u[:, 0]) * (v[:, 2] - v[:, 0]) - (u[:, 2] - u[:, 0]) * (v[:, 1] - v[:, 0])
    ok &= np.abs(area) > 1e-12
    idx = np.flatnonzero(ok)
    counts = (nu * nv)[idx]
    # process triangles in groups that fit max_pairs
    order_start = 0
    cum = np.cumsum(counts)
    while order_start < len(idx):
        base = cum[order_start - 1] if order_start else 0
        stop = int(np.searchsorted(cum, base + max_pairs, side="right"))
        stop = max(stop, order_start + 1)
        sel = idx[order_start:stop]
        c = counts[order_start:stop]
        t = np.repeat(sel, c)
        k = np.arange(c.sum()) - np.repeat(np.cumsum(c) - c, c)
        pu = u0[t] + k % nu[t]
        pv = v0[t] + k // nu[t]
        l0 = ((u[t, 1] - pu) * (v[t, 2] - pv) - (u[t, 2] - pu) * (v[t, 1] - pv)) / area[t]
        l1 = ((u[t, 2] - pu) * (v[t, 0] - pv) - (u[t, 0] - pu) * (v[t, 2] - pv)) / area[t]
        l2 = 1.0 - l0 - l1
        inside = (l0 >= -1e-9) & (l1 >= -1e-9) & (l2 >= -1e-9)
        t, pu, pv, l0, l1, l2 = t[inside], pu[inside], pv[inside], l0[inside], l1[inside], l2[inside]
        zz = 1.0 / (l0 / z[t, 0] + l1 / z[t, 1] + l2 / z[t, 2])
        pix = pv * w + pu
        order = np.lexsort((zz, pix))
        pix, zz, t = pix[order], zz[order], t[order]
        first = np.ones(len(pix), dtype=bool)
        first[1:] = pix[1:] != pix[:-1]
        pix, zz, t = pix[first], zz[first], t[first]
        closer = zz < depth[pix]
        depth[pix[closer]] = zz[closer]
        label[pix[closer]] = labels[t[closer]]
        order_start = stop
    return depth.reshape(h, w), label.reshape(h, w)


def noisy_depth(depth: np.ndarray, rng: np.random.Generator, camera: CameraIntrinsics = STATION_CAMERA
                ) -> np.ndarray:
    """Depth with clipped Gaussian noise, NaN outside [z_near, z_far] or where nothing was hit."""
    d = depth.copy()
    if camera.depth_noise_sigma > 0:
        noise = rng.normal(0.0, camera.depth_noise_sigma, d.shape)
        d = d + np.clip(noise, -camera.depth_noise_clip, camera.depth_noise_clip)
    d[~np.isfinite(depth) | (d < camera.z_near) | (d > camera.z_far)] = np.nan
    return d


def backproject(depth: np.ndarray, camera: CameraIntrinsics = STATION_CAMERA) -> tuple[np.ndarray, np.ndarray]:
    """Points (N, 3) in C of the valid pixels of ``depth`` and their flat pixel indices (N,)."""
    h, w = depth.shape
    flat = depth.reshape(-1)
    pix = np.flatnonzero(np.isfinite(flat))
    z = flat[pix]
    u, v = pix % w, pix // w
    pts = np.stack([(u - camera.cx) * z / camera.fx, (v - camera.cy) * z / camera.fy, z], axis=1)
    return pts, pix


def look_at(eye_W: np.ndarray, target_W: np.ndarray) -> np.ndarray:
    """X_WC of a camera at ``eye_W`` looking at ``target_W``, image x horizontal (y down-ish)."""
    z = np.asarray(target_W, float) - np.asarray(eye_W, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    if np.linalg.norm(x) < 1e-6:
        x = np.array([0.0, -1.0, 0.0])
    x /= np.linalg.norm(x)
    X = np.eye(4)
    X[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    X[:3, 3] = eye_W
    return X


def sample_view(rng: np.random.Generator, target_W: np.ndarray, elevation_deg=(30.0, 150.0),
                distance=(0.9, 1.3)) -> np.ndarray:
    """X_WC of a random view as in the paper's data: the polar angle theta in [30, 150] deg is measured in
    the vertical plane of a random azimuth (theta > 90 deg looks from the opposite side, so the camera is
    30-90 deg above the table plane from any direction), distance 0.9-1.3 m, looking at the target."""
    az = rng.uniform(0, 2 * np.pi)
    theta = np.radians(rng.uniform(*elevation_deg))
    dist = rng.uniform(*distance)
    direction = np.array([np.cos(theta) * np.cos(az), np.cos(theta) * np.sin(az), np.sin(theta)])
    return look_at(np.asarray(target_W) + dist * direction, target_W)
