"""Dense analytic grasp annotation of one object for the Panda hand (object frame O, metres).

Candidates (antipodal sampling by ray casting): surface points p with outward normal n (area-weighted,
seeded); a closing direction b drawn inside the friction cone around -n; the ray p -> b leaves the solid
at q; the width |q - p| must fit the hand. The pad-centre line passes through the midpoint m; the approach
a turns about b (``n_approach`` angles, random offset). Pose: R_OG = [b x a, b, a], t = m - d a (the frame
of :mod:`grasping.gripper`).

Label of any pose (also used to score predicted grasps), as in the facts file:
- contacts: rays from the two finger-pad centres (inner pad faces at y = +-opening/2, z = d) towards each
  other; both must hit a surface that faces the pad, within the opening;
- friction: at each contact the line to the other contact lies inside the friction cone of coefficient
  ``FRICTION`` (0.5, half-angle 26.6 deg: conservative against the simulator's pad/object friction of
  about 0.8-0.9, which leaves margin for pose error and the pads' finite size);
- collision: no object surface sample (and no part interior) inside the simulator's hand collision boxes
  :func:`grasping.gripper.hand_boxes` at that opening.

A candidate is labelled at the opening an executor commands, its width + ``gripper.COMMAND_MARGIN`` (10 mm:
``pickplace``'s planner, :mod:`grasping.evaluate`), and, where it is not positive there, again fully open
(the planner's retry; the release's open-gripper criterion). ``openings`` holds the opening its label is for.

Annotations are cached as ``<cache>/annotations/<object-id>.npz`` (all candidates with their flags).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from grasping import gripper
from grasping.data import raycast
from grasping.data.objects import ProceduralObject, mesh_digest

FRICTION = 0.5
"""Friction coefficient of the analytic cone test."""
SAMPLING_CONE = 0.35
"""Half-angle (rad, 20 deg) of the cone about the inward normal that candidate closing directions are drawn
from: narrower than the friction cone (26.6 deg) because a pad tilted much further against a flat face
overlaps it even 5 mm away, wide enough for a closing line square to the axis of a cone or tapered cup of
up to about 23 deg half-angle (0.2 rad left such objects without any positive)."""
ANNOTATION_VERSION = 3
"""3: labels at width + gripper.COMMAND_MARGIN or fully open (2: at width + 5 mm only)."""
DEFAULT_CACHE = Path(__file__).resolve().parents[2] / ".cache" / "grasping"


@dataclass
class Annotation:
    """Grasp candidates of one object in O. X (N, 4, 4) X_OG; widths (N,) contact width (m); openings (N,)
    commanded finger opening; contacts (N, 2, 3) left (+y pad) / right contact (NaN where missing);
    flags (N,) each; positive = contacts_ok & friction_ok & collision_free."""

    object_id: str
    mesh_digest: str
    X: np.ndarray
    widths: np.ndarray
    openings: np.ndarray
    contacts: np.ndarray
    contacts_ok: np.ndarray
    friction_ok: np.ndarray
    collision_free: np.ndarray
    positive: np.ndarray

    def __len__(self) -> int:
        return len(self.X)

    def select(self, mask) -> Annotation:
        kw = {f.name: getattr(self, f.name) for f in fields(self)}
        return Annotation(**{k: (v if isinstance(v, str) else v[mask]) for k, v in kw.items()})

    def positives(self) -> Annotation:
        return self.select(self.positive)

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f"{path.stem}.{os.getpid()}.tmp.npz")  # workers may annotate the same object
        np.savez_compressed(tmp, version=ANNOTATION_VERSION, **{f.name: getattr(self, f.name) for f in fields(self)})
        tmp.replace(path)
        return path

    @classmethod
    def load(cls, path: str | Path) -> Annotation:
        with np.load(path) as data:
            if int(data["version"]) != ANNOTATION_VERSION:
                raise ValueError(f"{path}: annotation version {int(data['version'])}, expected {ANNOTATION_VERSION}")
            kw = {f.name: data[f.name] for f in fields(cls)}
        kw["object_id"] = str(kw["object_id"])
        kw["mesh_digest"] = str(kw["mesh_digest"])
        return cls(**kw)


# ----------------------------------------------------------------------------------------------
# the hand's boxes for any opening


def _box_arrays():
    closed, open_ = gripper.hand_boxes(0.0), gripper.hand_boxes(gripper.MAX_OPENING)
    centre0 = np.array([b.center for b in closed])
    slope = (np.array([b.center for b in open_]) - centre0) / gripper.MAX_OPENING
    half = np.array([b.size for b in closed]) / 2
    return centre0, slope, half


_BOX_CENTRE0, _BOX_SLOPE, _BOX_HALF = _box_arrays()


def hand_collision(points: np.ndarray, X: np.ndarray, openings: np.ndarray, margin: float = 0.0,
                   coarse: int = 400) -> np.ndarray:
    """(N,) mask of the hand poses X (N, 4, 4) at finger ``openings`` (N,) that have any of ``points``
    (P, 3) (same frame) inside a hand collision box grown by ``margin``.

    Two passes: a subset of ``coarse`` points finds most collisions cheaply, then every point is tested for
    the poses still free."""
    X = np.asarray(X, dtype=np.float64).reshape(-1, 4, 4)
    openings = np.broadcast_to(np.asarray(openings, dtype=np.float64), (len(X),))
    pts = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    hit = np.zeros(len(X), dtype=bool)
    if len(pts) == 0 or len(X) == 0:
        return hit
    if len(pts) > 2 * coarse:
        sub = pts[np.linspace(0, len(pts) - 1, coarse).astype(np.int64)]
        hit = _hand_collision(sub, X, openings, margin)
    free = np.flatnonzero(~hit)
    hit[free] = _hand_collision(pts, X[free], openings[free], margin)
    return hit


def _hand_sphere():
    signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
    centre = np.array([0.0, 0.0, 0.05])
    corners = (_BOX_CENTRE0 + np.abs(_BOX_SLOPE) * gripper.MAX_OPENING)[:, None] + signs[None] * _BOX_HALF[:, None]
    return centre, float(np.linalg.norm(corners - centre, axis=-1).max())


_SPHERE_CENTRE, _SPHERE_RADIUS = _hand_sphere()


def _hand_collision(pts, X, openings, margin, block: int = 1 << 21):
    hit = np.zeros(len(X), dtype=bool)
    step = max(1, block // len(pts))
    half = (_BOX_HALF + margin).astype(np.float32)
    p2 = (pts.astype(np.float32) ** 2).sum(1)
    r2 = np.float32((_SPHERE_RADIUS + margin) ** 2)
    for s in range(0, len(X), step):
        e = min(s + step, len(X))
        R = X[s:e, :3, :3].astype(np.float32)                      # (g, 3, 3)
        t = X[s:e, :3, 3].astype(np.float32)
        # cull: points within the hand's bounding sphere, one GEMM for all (point, grasp) pairs
        c = t + R @ _SPHERE_CENTRE.astype(np.float32)
        near = (p2[:, None] - 2 * pts @ c.T + (c ** 2).sum(1)[None]) < r2   # (P, g)
        if near.mean() > 0.1:  # dense: most points are near most hands (the object itself)
            hit[s:e] = _dense_collision(pts, R, t, openings[s:e], half)
            continue
        pi, gi = np.nonzero(near)
        if len(pi) == 0:
            continue
        local = np.einsum("nk,nkj->nj", pts[pi] - t[gi], R[gi])     # R^T (p - t), (K, 3)
        inside = np.zeros(len(pi), dtype=bool)
        for b in range(len(half)):
            cb = (_BOX_CENTRE0[b][None] + _BOX_SLOPE[b][None] * openings[s + gi][:, None]).astype(np.float32)
            inside |= np.all(np.abs(local - cb) <= half[b], axis=1)
        hit[s + np.unique(gi[inside])] = True
    return hit


def _dense_collision(pts, R, t, openings, half):
    local = (pts @ R.transpose(1, 2, 0).reshape(3, -1)).reshape(len(pts), 3, -1)
    local -= np.einsum("gk,gki->ig", t, R)[None]               # (P, 3, g)
    h = np.zeros(len(R), dtype=bool)
    for b in range(len(half)):
        c = (_BOX_CENTRE0[b][:, None] + _BOX_SLOPE[b][:, None] * openings[None]).astype(np.float32)
        live = np.flatnonzero(~h)
        if len(live) == 0:
            break
        lb = local[:, :, live]
        inside = np.abs(lb[:, 0] - c[0, live]) <= half[b, 0]
        inside &= np.abs(lb[:, 1] - c[1, live]) <= half[b, 1]
        inside &= np.abs(lb[:, 2] - c[2, live]) <= half[b, 2]
        h[live] = inside.any(axis=0)
    return h


def pad_rays(X: np.ndarray, openings: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Origins (N, 2, 3) of the left (+y) and right pad-centre rays and their directions (N, 2, 3)."""
    R, t = X[:, :3, :3], X[:, :3, 3]
    y, z = R[:, :, 1], R[:, :, 2]
    q = (openings / 2)[:, None]
    centre = t + gripper.BASELINE_DEPTH * z
    origins = np.stack([centre + q * y, centre - q * y], axis=1)
    directions = np.stack([-y, y], axis=1)
    return origins, directions


def grasp_contacts(triangles: np.ndarray, face_normals: np.ndarray, X: np.ndarray, openings: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Pad-ray contacts of the poses X (N, 4, 4): (contacts (N, 2, 3), normals (N, 2, 3), ok (N,),
    widths (N,)). ok: both rays hit a surface facing them within the opening, in order."""
    X = np.asarray(X, dtype=np.float64).reshape(-1, 4, 4)
    openings = np.asarray(openings, dtype=np.float64).reshape(-1)
    o, d = pad_rays(X, openings)
    # poses turned about their closing line share their pad rays: cast each distinct ray once
    rays = np.concatenate([o.reshape(-1, 3), d.reshape(-1, 3), np.repeat(openings, 2)[:, None]], axis=1)
    unique, inverse = np.unique(np.round(rays, 9), axis=0, return_inverse=True)
    t, f = raycast.first_hits(triangles, unique[:, :3], unique[:, 3:6], t_min=0.0, t_max=unique[:, 6])
    t, f = t[inverse.reshape(-1)].reshape(-1, 2), f[inverse.reshape(-1)].reshape(-1, 2)
    contacts = o + d * np.where(np.isfinite(t), t, np.nan)[..., None]
    normals = np.where(f[..., None] >= 0, face_normals[np.maximum(f, 0)], np.nan)
    facing = np.einsum("nik,nik->ni", np.nan_to_num(normals), d) < 0
    ok = np.all(f >= 0, axis=1) & np.all(facing, axis=1) & (t.sum(axis=1) <= openings + 1e-9)
    widths = np.where(ok, openings - t.sum(axis=1), np.nan)
    return contacts, normals, ok, widths


def friction_ok(normals: np.ndarray, X: np.ndarray, mu: float = FRICTION) -> np.ndarray:
    """(N,) both contacts' closing lines inside the friction cones (normals (N, 2, 3) outward)."""
    y = X[:, :3, 1]
    cos_limit = np.cos(np.arctan(mu))
    left = np.einsum("nk,nk->n", np.nan_to_num(normals[:, 0]), y)     # inward normal . (-y) = n . y
    right = -np.einsum("nk,nk->n", np.nan_to_num(normals[:, 1]), y)
    return (left >= cos_limit) & (right >= cos_limit)


@dataclass
class MeshQuery:
    """Precomputed geometry of a set of closed parts in one frame: triangles, normals, surface samples."""

    triangles: np.ndarray
    face_normals: np.ndarray
    parts_triangles: list[np.ndarray]
    surface_points: np.ndarray

    @classmethod
    def from_object(cls, obj: ProceduralObject, seed: int = 0, spacing: float = 0.003,
                    max_points: int = 8000) -> MeshQuery:
        return cls.from_parts(obj.parts, seed, spacing, max_points)

    @classmethod
    def from_parts(cls, parts, seed: int = 0, spacing: float = 0.003, max_points: int = 8000,
                   transform: np.ndarray | None = None) -> MeshQuery:
        import trimesh

        parts = [p.copy() for p in parts]
        if transform is not None:
            for p in parts:
                p.apply_transform(transform)
        mesh = trimesh.util.concatenate(parts) if len(parts) > 1 else parts[0]
        n = int(np.clip(mesh.area / spacing ** 2, 500, max_points))
        samples, _ = trimesh.sample.sample_surface(mesh, n, seed=seed)
        pts = np.vstack([samples, mesh.vertices])
        return cls(np.asarray(mesh.triangles), np.asarray(mesh.face_normals),
                   [np.asarray(p.triangles) for p in parts], pts)


def label_poses(query: MeshQuery, X: np.ndarray, openings: np.ndarray, mu: float = FRICTION,
                margin: float = 0.0) -> dict[str, np.ndarray]:
    """The analytic label of arbitrary hand poses against one mesh set (see the module docstring)."""
    X = np.asarray(X, dtype=np.float64).reshape(-1, 4, 4)
    openings = np.asarray(openings, dtype=np.float64).reshape(-1)
    contacts, normals, ok, widths = grasp_contacts(query.triangles, query.face_normals, X, openings)
    fric = friction_ok(normals, X, mu) & ok
    free = np.zeros(len(X), dtype=bool)
    todo = np.flatnonzero(fric)
    if len(todo):
        coll = hand_collision(query.surface_points, X[todo], openings[todo], margin)
        # a hand box wholly inside a part has no surface point in it: test the box centres too
        cand = todo[~coll]
        if len(cand):
            c = _BOX_CENTRE0[None] + _BOX_SLOPE[None] * openings[cand, None, None]
            centres = np.einsum("nij,nbj->nbi", X[cand, :3, :3], c) + X[cand, None, :3, 3]
            inside = raycast.contains(query.parts_triangles, centres.reshape(-1, 3)).reshape(len(cand), -1)
            free[cand] = ~inside.any(axis=1)
    return {"contacts": contacts, "normals": normals, "widths": widths, "contacts_ok": ok,
            "friction_ok": fric, "collision_free": free, "positive": ok & fric & free}


def sample_candidates(query: MeshQuery, rng: np.random.Generator, n_samples: int = 1000, n_approach: int = 8,
                      cone: float = SAMPLING_CONE, mesh=None) -> tuple[np.ndarray, np.ndarray]:
    """Antipodal candidate poses (N, 4, 4) and their chord widths |q - p| (N,), see the module docstring."""
    import trimesh

    pts, faces = trimesh.sample.sample_surface(mesh, n_samples, seed=int(rng.integers(1 << 31)))
    n = mesh.face_normals[faces]
    b = _random_in_cone(-n, cone, rng)
    t, f = raycast.first_hits(query.triangles, pts, b, t_min=1e-6, t_max=gripper.MAX_GRASP_WIDTH)
    exiting = (f >= 0) & (np.einsum("nk,nk->n", query.face_normals[np.maximum(f, 0)], b) > 0)
    keep = exiting & (t >= 0.002)
    pts, b, w = pts[keep], b[keep], t[keep]
    m = pts + b * (w / 2)[:, None]
    u = _perpendicular(b)
    v = np.cross(b, u)
    theta = rng.uniform(0, 2 * np.pi, len(b))[:, None] + np.arange(n_approach)[None] * (2 * np.pi / n_approach)
    a = np.cos(theta)[..., None] * u[:, None] + np.sin(theta)[..., None] * v[:, None]  # (K, A, 3)
    bb = np.broadcast_to(b[:, None], a.shape)
    X = np.zeros((*a.shape[:2], 4, 4))
    X[..., :3, 0] = np.cross(bb, a)
    X[..., :3, 1] = bb
    X[..., :3, 2] = a
    X[..., :3, 3] = m[:, None] - gripper.BASELINE_DEPTH * a
    X[..., 3, 3] = 1.0
    widths = np.broadcast_to(w[:, None], a.shape[:2])
    return X.reshape(-1, 4, 4), widths.reshape(-1).copy()


def annotate_object(obj: ProceduralObject, n_samples: int = 1000, n_approach: int = 8, mu: float = FRICTION,
                    seed: int = 0) -> Annotation:
    """All candidates of ``obj`` with their analytic labels."""
    rng = np.random.default_rng([obj.seed, seed, 7])
    query = MeshQuery.from_object(obj, seed=int(rng.integers(1 << 31)))
    X, chords = sample_candidates(query, rng, n_samples, n_approach, mesh=obj.mesh)
    openings = np.minimum(chords + gripper.COMMAND_MARGIN, gripper.MAX_OPENING)
    lab = label_poses(query, X, openings, mu)
    retry = np.flatnonzero(~lab["positive"] & (openings < gripper.MAX_OPENING))
    if len(retry):
        wide = label_poses(query, X[retry], np.full(len(retry), gripper.MAX_OPENING), mu)
        better = wide["positive"]
        for key, value in wide.items():
            lab[key][retry[better]] = value[better]
        openings[retry[better]] = gripper.MAX_OPENING
    return Annotation(obj.object_id, mesh_digest(obj.mesh), X.astype(np.float32),
                      np.nan_to_num(lab["widths"]).astype(np.float32),
                      openings.astype(np.float32), lab["contacts"].astype(np.float32), lab["contacts_ok"],
                      lab["friction_ok"], lab["collision_free"], lab["positive"])


def mesh_dir(cache: str | Path = DEFAULT_CACHE) -> Path:
    """Where ``import-meshes`` stores a user's meshes (ids ``mesh-<name>``) inside a cache folder."""
    return Path(cache) / "meshes"


def cached_object(object_id: str, cache: str | Path = DEFAULT_CACHE) -> ProceduralObject:
    """The object of a procedural id or of a mesh imported into ``cache``."""
    from grasping.data.objects import object_by_id

    return object_by_id(object_id, mesh_dir(cache))


def annotation_path(object_id: str, cache: str | Path = DEFAULT_CACHE) -> Path:
    return Path(cache) / "annotations" / f"{object_id}.npz"


def is_current(object_id: str, cache: str | Path = DEFAULT_CACHE) -> bool:
    """Whether the cached annotation of ``object_id`` exists, has this ANNOTATION_VERSION and its mesh."""
    path = annotation_path(object_id, cache)
    if not path.is_file():
        return False
    try:
        with np.load(path) as data:
            return (int(data["version"]) == ANNOTATION_VERSION
                    and str(data["mesh_digest"]) == mesh_digest(cached_object(object_id, cache).mesh))
    except (KeyError, ValueError, OSError):
        return False


def annotate_cached(object_id: str, cache: str | Path = DEFAULT_CACHE, **kwargs) -> Path:
    """Annotate ``object_id`` unless its cache file is current (:func:`is_current`); returns the file (worker
    entry point)."""
    path = annotation_path(object_id, cache)
    if not is_current(object_id, cache):
        annotate_object(cached_object(object_id, cache), **kwargs).save(path)
    return path


def _random_in_cone(axis: np.ndarray, half_angle: float, rng: np.random.Generator) -> np.ndarray:
    """Unit vectors uniformly distributed (in solid angle) within ``half_angle`` of each axis (N, 3)."""
    cos_t = rng.uniform(np.cos(half_angle), 1.0, len(axis))
    phi = rng.uniform(0, 2 * np.pi, len(axis))
    sin_t = np.sqrt(1 - cos_t ** 2)
    u = _perpendicular(axis)
    v = np.cross(axis, u)
    d = cos_t[:, None] * axis + sin_t[:, None] * (np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def _perpendicular(v: np.ndarray) -> np.ndarray:
    ref = np.where(np.abs(v[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
    u = np.cross(v, ref)
    return u / np.linalg.norm(u, axis=1, keepdims=True)
