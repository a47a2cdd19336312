"""Synthetic table-top point clouds, ray-cast analytically from a pinhole camera (benchmarks and tests).

World frame W: table top is the plane z = 0, z up. Camera frame C follows Drake's convention: z along the
optical axis, x right, y down in the image. Points and normals are returned in C, metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Primitive:
    """A box (``size`` = full edge lengths, 3) or a cylinder (``size`` = (radius, length), axis = its z)
    standing at pose X_WO."""

    kind: str
    X_WO: np.ndarray
    size: tuple[float, ...]


@dataclass(frozen=True)
class RenderedCloud:
    """points_C (N, 3), outward unit normals_C (N, 3), segments (N,) (0 = table, k = primitive k-1), X_WC."""

    points_C: np.ndarray
    normals_C: np.ndarray
    segments: np.ndarray
    X_WC: np.ndarray


def pose(xyz: tuple[float, float, float], yaw: float = 0.0) -> np.ndarray:
    """X_WO of a frame at ``xyz`` turned by ``yaw`` (rad) about the world z axis."""
    c, s = np.cos(yaw), np.sin(yaw)
    X = np.eye(4)
    X[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    X[:3, 3] = xyz
    return X


def look_at(eye_W: np.ndarray, target_W: np.ndarray) -> np.ndarray:
    """X_WC of a camera at ``eye_W`` whose optical axis (C's z) points at ``target_W``, image y down-ish."""
    z = np.asarray(target_W, float) - np.asarray(eye_W, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    if np.linalg.norm(x) < 1e-9:
        x = np.array([1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    X = np.eye(4)
    X[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    X[:3, 3] = eye_W
    return X


def table_top_primitives() -> list[Primitive]:
    """A fixed clutter of three boxes and two cylinders standing on the table."""
    return [
        Primitive("box", pose((0.0, 0.0, 0.05), 0.3), (0.05, 0.12, 0.10)),
        Primitive("box", pose((0.15, 0.12, 0.03), -0.5), (0.16, 0.04, 0.06)),
        Primitive("box", pose((-0.16, 0.10, 0.04), 1.1), (0.07, 0.07, 0.08)),
        Primitive("cylinder", pose((0.12, -0.14, 0.06)), (0.03, 0.12)),
        Primitive("cylinder", pose((-0.12, -0.12, 0.045)), (0.045, 0.09)),
    ]


def render(primitives: list[Primitive], X_WC: np.ndarray, resolution: tuple[int, int] = (640, 480),
           fov_y: float = np.radians(45.0), table_half_extent: tuple[float, float] = (0.5, 0.4),
           depth_noise: float = 0.0, seed: int = 0) -> RenderedCloud:
    """Ray-cast the table plane (a rectangle of the given half extents, m) and the primitives.

    ``depth_noise`` is the standard deviation (m) of Gaussian noise along each ray, clipped at 5 sigma.
    """
    rays_C, best_t, normals_W, segments = _cast(primitives, X_WC, resolution, fov_y, table_half_extent)
    valid = np.isfinite(best_t)
    depth = best_t[valid]
    if depth_noise > 0:
        noise = np.random.default_rng(seed).normal(0.0, depth_noise, depth.shape)
        depth = depth + np.clip(noise, -5 * depth_noise, 5 * depth_noise)
    points_C = rays_C[valid] * depth[:, None]
    return RenderedCloud(points_C, normals_W[valid] @ X_WC[:3, :3], segments[valid], X_WC)


def depth_image(primitives: list[Primitive], X_WC: np.ndarray, resolution: tuple[int, int] = (640, 480),
                fov_y: float = np.radians(45.0), table_half_extent: tuple[float, float] = (0.5, 0.4)
                ) -> tuple[np.ndarray, np.ndarray, dict]:
    """The scene as a camera delivers it: depth (H, W) along the optical axis in metres (0 = no return),
    labels (H, W) (0 = nothing, 1 = table, k + 1 = primitive k) and the intrinsics {fx, fy, cx, cy, width,
    height} in pixels (pixel centres at integer coordinates)."""
    w, h = resolution
    rays_C, best_t, _, segments = _cast(primitives, X_WC, resolution, fov_y, table_half_extent)
    depth = np.where(np.isfinite(best_t), best_t * rays_C[:, 2], 0.0).reshape(h, w)
    f = (h / 2) / np.tan(fov_y / 2)
    K = {"fx": f, "fy": f, "cx": w / 2 - 0.5, "cy": h / 2 - 0.5, "width": w, "height": h}
    return depth, (segments + 1).reshape(h, w), K


def _cast(primitives, X_WC, resolution, fov_y, table_half_extent):
    """Unit rays (H W, 3) in C, row-major from the top-left pixel, their first hit distance (inf: none), the
    hit's normal in W and its segment (-1 none, 0 table, k primitive k-1)."""
    w, h = resolution
    f = (h / 2) / np.tan(fov_y / 2)
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    rays_C = np.stack([(u - w / 2) / f, (v - h / 2) / f, np.ones_like(u)], -1).reshape(-1, 3)
    rays_C /= np.linalg.norm(rays_C, axis=1, keepdims=True)
    R_WC, p_WC = X_WC[:3, :3], X_WC[:3, 3]
    rays_W = rays_C @ R_WC.T
    best_t = np.full(len(rays_W), np.inf)
    normals_W = np.zeros_like(rays_W)
    segments = np.full(len(rays_W), -1, dtype=np.int64)

    with np.errstate(divide="ignore", invalid="ignore"):
        t = -p_WC[2] / rays_W[:, 2]
    hit = p_WC[:2] + t[:, None] * rays_W[:, :2]
    ok = (t > 0) & (np.abs(hit[:, 0]) <= table_half_extent[0]) & (np.abs(hit[:, 1]) <= table_half_extent[1])
    best_t[ok], normals_W[ok], segments[ok] = t[ok], [0.0, 0.0, 1.0], 0

    for k, prim in enumerate(primitives, start=1):
        R, p = prim.X_WO[:3, :3], prim.X_WO[:3, 3]
        origin_O, rays_O = R.T @ (p_WC - p), rays_W @ R
        if prim.kind == "box":
            t, n_O = _box_hits(origin_O, rays_O, np.asarray(prim.size) / 2)
        elif prim.kind == "cylinder":
            t, n_O = _cylinder_hits(origin_O, rays_O, prim.size[0], prim.size[1] / 2)
        else:
            raise ValueError(f"unknown primitive kind {prim.kind!r}")
        closer = t < best_t
        best_t[closer], normals_W[closer], segments[closer] = t[closer], n_O[closer] @ R.T, k
    return rays_C, best_t, normals_W, segments


def table_top_cloud(n_points: int = 20000, seed: int = 0, distance: float = 1.0,
                    elevation: float = np.radians(55.0), depth_noise: float = 0.001) -> RenderedCloud:
    """The standard benchmark scene: :func:`table_top_primitives` seen from ``distance`` m at ``elevation``,
    randomly subsampled (seeded) to ``n_points`` points."""
    eye = distance * np.array([-np.cos(elevation), 0.0, np.sin(elevation)])
    cloud = render(table_top_primitives(), look_at(eye, np.zeros(3)), depth_noise=depth_noise, seed=seed)
    keep = np.sort(np.random.default_rng(seed).choice(len(cloud.points_C), n_points, replace=False))
    return RenderedCloud(cloud.points_C[keep], cloud.normals_C[keep], cloud.segments[keep], cloud.X_WC)


def _box_hits(origin: np.ndarray, rays: np.ndarray, half: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-half - origin) / rays
        t2 = (half - origin) / rays
    t_near, t_far = np.minimum(t1, t2), np.maximum(t1, t2)
    t_near = np.where(np.isnan(t_near), -np.inf, t_near)
    t_far = np.where(np.isnan(t_far), np.inf, t_far)
    axis = t_near.argmax(1)
    enter, leave = t_near.max(1), t_far.min(1)
    hit = (enter <= leave) & (enter > 0)
    normals = np.zeros_like(rays)
    rows = np.arange(len(rays))
    normals[rows, axis] = -np.sign(rays[rows, axis])
    return np.where(hit, enter, np.inf), normals


def _cylinder_hits(origin: np.ndarray, rays: np.ndarray, radius: float, half_length: float
                   ) -> tuple[np.ndarray, np.ndarray]:
    a = rays[:, 0] ** 2 + rays[:, 1] ** 2
    b = 2 * (origin[0] * rays[:, 0] + origin[1] * rays[:, 1])
    c = origin[0] ** 2 + origin[1] ** 2 - radius ** 2
    disc = b * b - 4 * a * c
    with np.errstate(divide="ignore", invalid="ignore"):
        t_side = (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a)
        t_cap = (np.sign(origin[2]) * half_length - origin[2]) / rays[:, 2]
    z_side = origin[2] + t_side * rays[:, 2]
    side_ok = (disc >= 0) & (a > 1e-12) & (t_side > 0) & (np.abs(z_side) <= half_length)
    cap_xy = origin[:2] + t_cap[:, None] * rays[:, :2]
    cap_ok = (np.abs(origin[2]) > half_length) & (t_cap > 0) & ((cap_xy ** 2).sum(1) <= radius ** 2)
    t = np.where(side_ok, t_side, np.inf)
    use_cap = cap_ok & (t_cap < t)
    t = np.where(use_cap, t_cap, t)
    p = origin + t[:, None] * rays
    normals = np.zeros_like(rays)
    normals[:, :2] = p[:, :2] / radius
    normals[use_cap] = [0.0, 0.0, np.sign(origin[2])]
    normals[~np.isfinite(t)] = 0.0
    return t, normals
