"""Procedural household-sized training objects (a few cm to ~30 cm), deterministic from a seed.

Every object is a list of closed, consistently oriented triangle meshes ("parts"; a mug is its body and its
handle, a union of primitives is its primitives) whose concatenation is :attr:`ProceduralObject.mesh`
(watertight: every edge in exactly two faces). Parts may overlap; nothing here needs a boolean engine.
Frame O of an object: metres, +z up in its canonical resting pose, the bottom of the bounding box at z = 0,
the box centred on the z axis. The canonical pose is stable (flat or wide bottom, lowest centre of mass);
:func:`stable_poses` gives the others that scenes sample from.

Object ids are ``<split>-<index:05d>-<kind>``; the seed is derived from (split, index) so the train and
held-out ("heldout") splits never share a seed. Evaluation objects of the simulator (``models/objects``)
are never generated here (a test checks names and geometric fingerprints).
"""

from __future__ import annotations

import functools
import hashlib
import re
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import trimesh

SPLITS = {"train": 1, "heldout": 2, "test": 3}
"""Seed namespaces: the object seed is SeedSequence([code, index])."""

KINDS = {
    "box": 1.0, "cylinder": 1.0, "bottle": 1.2, "revolved": 1.0, "mug": 1.0, "cup": 0.8, "bowl": 0.6,
    "cone": 0.5, "capsule": 0.7, "ellipsoid": 0.7, "superquadric": 1.2, "extrusion": 1.0, "union": 1.3,
    "rounded_box": 1.2, "blob": 1.0, "tool": 1.2, "lidded": 0.8,
}
"""Kinds and their relative frequencies."""

N_SEGMENTS = 32
"""Angular resolution of revolved shapes."""

MESH_PREFIX = "mesh"
"""Ids of imported meshes: ``mesh-<name>``."""
MESH_EXTENT_RANGE = (0.01, 0.35)
"""Smallest and largest allowed bounding-box side (m) of the longest side of an imported mesh."""


@dataclass
class ProceduralObject:
    """A training object: ``parts`` (closed meshes in O), its kind ("mesh" for an imported mesh), id, seed."""

    object_id: str
    kind: str
    seed: int
    parts: list[trimesh.Trimesh]
    params: dict = field(default_factory=dict)

    @cached_property
    def mesh(self) -> trimesh.Trimesh:
        """All parts in one mesh (watertight: each part is closed)."""
        return trimesh.util.concatenate(self.parts) if len(self.parts) > 1 else self.parts[0].copy()

    @property
    def extents(self) -> np.ndarray:
        return self.mesh.extents

    @cached_property
    def volume(self) -> float:
        """Sum of the part volumes (overlaps counted twice: a slight overestimate for unions)."""
        return float(sum(p.volume for p in self.parts))

    def fingerprint(self) -> np.ndarray:
        """See :func:`fingerprint`."""
        return fingerprint(self.mesh)


def fingerprint(mesh: trimesh.Trimesh) -> np.ndarray:
    """Pose-invariant geometric signature: sorted principal extents (m), hull volume (m^3), area (m^2)."""
    v = np.asarray(mesh.vertices, dtype=np.float64)
    c = v - v.mean(axis=0)
    _, _, axes = np.linalg.svd(c, full_matrices=False)
    proj = c @ axes.T
    ext = np.sort(proj.max(axis=0) - proj.min(axis=0))
    return np.array([*ext, mesh.convex_hull.volume, mesh.area])


def object_seed(split: str, index: int) -> int:
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; expected one of {sorted(SPLITS)}")
    return int(np.random.SeedSequence([SPLITS[split], int(index)]).generate_state(1)[0])


def object_id(split: str, index: int) -> str:
    return f"{split}-{index:05d}-{_kind_for(object_seed(split, index))}"


def parse_object_id(oid: str) -> tuple[str, int]:
    try:
        split, index, _ = oid.split("-", 2)
        return split, int(index)
    except ValueError:
        raise ValueError(f"object id {oid!r} is neither <split>-<index>-<kind> nor {MESH_PREFIX}-<name>") from None


def _kind_for(seed: int) -> str:
    rng = np.random.default_rng([seed, 0])
    names = list(KINDS)
    p = np.array([KINDS[k] for k in names])
    return names[rng.choice(len(names), p=p / p.sum())]


def make_object(split: str, index: int) -> ProceduralObject:
    """The object ``index`` of ``split`` (same arguments, same mesh). A draw that matches an evaluation object
    by geometry (:func:`matches_evaluation`) is drawn again from the same stream."""
    seed = object_seed(split, index)
    kind = _kind_for(seed)
    rng = np.random.default_rng([seed, 1])
    for _ in range(MAX_REDRAWS):
        parts, params = _BUILDERS[kind](rng)
        parts = _canonical([_clean(p) for p in parts])
        obj = ProceduralObject(f"{split}-{index:05d}-{kind}", kind, seed, parts, params)
        if not matches_evaluation(obj.fingerprint()):
            return obj
    raise RuntimeError(f"object {split} {index} ({kind}): {MAX_REDRAWS} draws all match an evaluation object")


MAX_REDRAWS = 20
EVALUATION_OBJECTS = Path(__file__).resolve().parents[2] / "models" / "objects"
"""The household objects of the evaluation (``*/visual.obj``): never to be made as training objects."""


def matches_evaluation(print_: np.ndarray) -> bool:
    """Whether a :func:`fingerprint` is that of an evaluation object: principal extents within 2 mm, hull volume
    and area within 3 %."""
    ev = evaluation_fingerprints()
    if not len(ev):
        return False
    return bool(np.any(np.all(np.abs(ev[:, :3] - print_[:3]) < 0.002, axis=1)
                       & (np.abs(ev[:, 3] - print_[3]) < 0.03 * ev[:, 3])
                       & (np.abs(ev[:, 4] - print_[4]) < 0.03 * ev[:, 4])))


@functools.lru_cache(maxsize=1)
def evaluation_fingerprints() -> np.ndarray:
    """(E, 5) fingerprints of the evaluation objects (none where the folder is absent), computed once."""
    files = sorted(EVALUATION_OBJECTS.glob("*/visual.obj"))
    return np.array([fingerprint(trimesh.load(f, force="mesh")) for f in files]).reshape(-1, 5)


def object_by_id(oid: str, mesh_dir: str | Path | None = None) -> ProceduralObject:
    """The object of a procedural id (``<split>-<index>-<kind>``) or of an imported mesh (``mesh-<name>``,
    read from ``mesh_dir``, see :func:`import_mesh`)."""
    if oid.startswith(MESH_PREFIX + "-"):
        if mesh_dir is None:
            raise ValueError(f"object {oid!r} is an imported mesh: give the folder it was imported into")
        return load_mesh_object(oid, mesh_dir)
    split, index = parse_object_id(oid)
    obj = make_object(split, index)
    if obj.object_id != oid:
        raise ValueError(f"object id {oid!r} does not match its seed (got {obj.object_id!r})")
    return obj


def stable_poses(obj: ProceduralObject, max_poses: int = 6, min_probability: float = 0.03
                 ) -> tuple[np.ndarray, np.ndarray]:
    """(X (P, 4, 4), probabilities (P,)) resting poses of ``obj`` on the plane z = 0 (quasi-static drop
    onto hull faces, trimesh); the canonical pose is first. Each X maps O to a frame whose z = 0 is the
    support plane, the object centred at the origin in x, y."""
    mesh = obj.mesh
    transforms, probs = trimesh.poses.compute_stable_poses(mesh, center_mass=mesh.center_mass, n_samples=1)
    out, p = [np.eye(4)], [1.0]
    for X, pr in zip(transforms, probs, strict=True):
        if pr < min_probability or len(out) >= max_poses:
            continue
        if np.allclose(X[:3, 2] @ np.array([0, 0, 1.0]), 1.0, atol=1e-3) and abs(X[2, 3]) < 1e-3:
            continue  # the canonical pose again
        v = mesh.vertices @ X[:3, :3].T + X[:3, 3]
        X = X.copy()
        X[:3, 3] -= [(v[:, 0].max() + v[:, 0].min()) / 2, (v[:, 1].max() + v[:, 1].min()) / 2, v[:, 2].min()]
        out.append(X)
        p.append(float(pr))
    p = np.array(p)
    return np.array(out), p / p.sum()


# ----------------------------------------------------------------------------------------------
# a user's own meshes as training objects


def mesh_name(path: str | Path) -> str:
    """Object name of a mesh file: its stem with every character outside [A-Za-z0-9_] replaced by '_'."""
    return re.sub(r"[^A-Za-z0-9_]", "_", Path(path).stem)


def import_mesh(path: str | Path, mesh_dir: str | Path, scale: float = 1.0, name: str | None = None
                ) -> ProceduralObject:
    """Make a training object of a mesh file (anything trimesh reads: OBJ, STL, PLY, GLB...) and store it in
    ``mesh_dir`` as ``<name>.npz``; its id is ``mesh-<name>``.

    Vertices are multiplied by ``scale`` (0.001 for a file in millimetres). Each connected component becomes
    a part and must be closed after merging duplicate vertices (the annotation's inside tests need closed
    surfaces; components of fewer than 4 triangles, which bound nothing, are dropped); the longest side must
    lie in MESH_EXTENT_RANGE. The object is turned onto its most probable
    resting face and placed as in frame O (bottom at z = 0, bounding box centred on the z axis).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"mesh file {path} does not exist")
    if not scale > 0:
        raise ValueError(f"scale must be > 0, got {scale}")
    name = name or mesh_name(path)
    if not re.fullmatch(r"[A-Za-z0-9_]+", name):
        raise ValueError(f"mesh name {name!r} (from {path}) may only contain letters, digits and '_'")
    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as e:  # trimesh raises many types for unreadable files
        raise ValueError(f"{path}: not a mesh trimesh can read ({e})") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError(f"{path}: no triangles")
    mesh = trimesh.Trimesh(np.asarray(mesh.vertices, dtype=np.float64) * scale, mesh.faces, process=True)
    parts = []
    for k, part in enumerate(mesh.split(only_watertight=False)):
        if len(part.faces) < 4:
            continue  # stray slivers of a scan (a pair of coincident triangles): no surface to grasp
        part = _clean(part)
        if not part.is_watertight:
            raise ValueError(f"{path}: connected component {k} is not closed ({len(part.faces)} faces; every edge "
                             "must be shared by exactly two faces); repair the mesh first")
        if part.volume <= 0:
            raise ValueError(f"{path}: connected component {k} has no volume")
        parts.append(part)
    if not parts:
        raise ValueError(f"{path}: no connected component of 4 or more triangles")
    ext = float(np.ptp(mesh.vertices, axis=0).max())
    lo, hi = MESH_EXTENT_RANGE
    if not lo <= ext <= hi:
        raise ValueError(f"{path}: longest side {ext:.4g} m after scale {scale:g}, expected {lo:g}..{hi:g} m "
                         "(household size; use --scale 0.001 for a file in millimetres)")
    parts = _canonical(_rest_on_most_probable_face(parts))
    out = Path(mesh_dir)
    out.mkdir(parents=True, exist_ok=True)
    arrays = {}
    for k, p in enumerate(parts):
        arrays[f"vertices_{k}"], arrays[f"faces_{k}"] = np.asarray(p.vertices), np.asarray(p.faces)
    tmp = out / f"{name}.tmp.npz"
    np.savez_compressed(tmp, n_parts=len(parts), source=str(path.resolve()), scale=scale, **arrays)
    tmp.replace(out / f"{name}.npz")
    return load_mesh_object(f"{MESH_PREFIX}-{name}", out)


def imported_mesh_ids(mesh_dir: str | Path) -> list[str]:
    """Ids of the meshes imported into ``mesh_dir``, sorted."""
    files = sorted(f for f in Path(mesh_dir).glob("*.npz") if ".tmp" not in f.name)
    return [f"{MESH_PREFIX}-{f.stem}" for f in files]


def load_mesh_object(oid: str, mesh_dir: str | Path) -> ProceduralObject:
    """The imported mesh ``mesh-<name>`` stored in ``mesh_dir``."""
    name = oid[len(MESH_PREFIX) + 1:]
    path = Path(mesh_dir) / f"{name}.npz"
    if not path.is_file():
        raise FileNotFoundError(f"object {oid!r}: {path} does not exist; import the mesh first "
                                "(python -m grasping.data.generate import-meshes DIR)")
    with np.load(path) as d:
        parts = [trimesh.Trimesh(d[f"vertices_{k}"], d[f"faces_{k}"], process=False) for k in range(int(d["n_parts"]))]
        params = {"source": str(d["source"]), "scale": float(d["scale"])}
    seed = int.from_bytes(hashlib.sha1(name.encode()).digest()[:4], "little")
    return ProceduralObject(oid, "mesh", seed, parts, params)


# ----------------------------------------------------------------------------------------------
# mesh construction


def revolve(profile_rz: np.ndarray, n_segments: int = N_SEGMENTS) -> trimesh.Trimesh:
    """Closed solid of revolution about z from a profile polyline (K, 2) of (r, z) that starts and ends on
    the axis (r = 0) and has r > 0 in between (the polygon it closes with the axis must be simple)."""
    prof = np.asarray(profile_rz, dtype=np.float64)
    if prof[0, 0] != 0 or prof[-1, 0] != 0 or np.any(prof[1:-1, 0] <= 0):
        raise ValueError("profile must start and end on the axis with r > 0 in between")
    inner = prof[1:-1]
    k = len(inner)
    ang = np.linspace(0, 2 * np.pi, n_segments, endpoint=False)
    ring = np.stack([inner[:, :1] * np.cos(ang), inner[:, :1] * np.sin(ang),
                     np.repeat(inner[:, 1:], n_segments, axis=1)], axis=-1).reshape(-1, 3)
    bottom, top = k * n_segments, k * n_segments + 1
    verts = np.vstack([ring, [0, 0, prof[0, 1]], [0, 0, prof[-1, 1]]])
    j = np.arange(n_segments)
    jn = (j + 1) % n_segments
    faces = [np.stack([np.full(n_segments, bottom), jn, j], axis=1)]
    for i in range(k - 1):
        a, b = i * n_segments + j, i * n_segments + jn
        c, d = (i + 1) * n_segments + j, (i + 1) * n_segments + jn
        faces += [np.stack([a, b, d], 1), np.stack([a, d, c], 1)]
    last = (k - 1) * n_segments
    faces.append(np.stack([np.full(n_segments, top), last + j, last + jn], axis=1))
    mesh = trimesh.Trimesh(verts, np.vstack(faces), process=False)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def tube(path: np.ndarray, radius: float, n_around: int = 12) -> trimesh.Trimesh:
    """Closed tube of circular section swept along a polyline (K, 3), capped at both ends."""
    path = np.asarray(path, dtype=np.float64)
    k = len(path)
    tangents = np.gradient(path, axis=0)
    tangents /= np.linalg.norm(tangents, axis=1, keepdims=True)
    ref = np.array([0.0, 1.0, 0.0]) if abs(tangents[0, 1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    rings = []
    ang = np.linspace(0, 2 * np.pi, n_around, endpoint=False)
    for p, t in zip(path, tangents, strict=True):
        u = np.cross(t, ref)
        u /= np.linalg.norm(u)
        v = np.cross(t, u)
        rings.append(p + radius * (np.cos(ang)[:, None] * u + np.sin(ang)[:, None] * v))
    verts = np.vstack(rings + [path[:1], path[-1:]])
    j = np.arange(n_around)
    jn = (j + 1) % n_around
    faces = []
    for i in range(k - 1):
        a, b = i * n_around + j, i * n_around + jn
        c, d = a + n_around, b + n_around
        faces += [np.stack([a, b, d], 1), np.stack([a, d, c], 1)]
    s, e = k * n_around, k * n_around + 1
    faces.append(np.stack([np.full(n_around, s), jn, j], 1))
    last = (k - 1) * n_around
    faces.append(np.stack([np.full(n_around, e), last + j, last + jn], 1))
    mesh = trimesh.Trimesh(verts, np.vstack(faces), process=False)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def superquadric(a: float, b: float, c: float, e1: float, e2: float, subdivisions: int = 3) -> trimesh.Trimesh:
    """Superellipsoid with semi-axes a, b, c and exponents e1 (vertical), e2 (horizontal), as a radially
    mapped icosphere (closed, star-shaped; convex for e1, e2 <= 2)."""
    sphere = trimesh.creation.icosphere(subdivisions)
    d = sphere.vertices
    with np.errstate(divide="ignore"):
        f = ((np.abs(d[:, 0] / a) ** (2 / e2) + np.abs(d[:, 1] / b) ** (2 / e2)) ** (e2 / e1)
             + np.abs(d[:, 2] / c) ** (2 / e1))
    r = f ** (-e1 / 2)
    return trimesh.Trimesh(d * r[:, None], sphere.faces.copy(), process=False)


def extrude(polygon_xy: np.ndarray, height: float) -> trimesh.Trimesh:
    """Closed prism of a simple polygon (K, 2) (counter-clockwise or not) from z = 0 to z = height."""
    poly = np.asarray(polygon_xy, dtype=np.float64)
    if _signed_area(poly) < 0:
        poly = poly[::-1]
    tris = _ear_clip(poly)
    k = len(poly)
    verts = np.vstack([np.c_[poly, np.zeros(k)], np.c_[poly, np.full(k, height)]])
    faces = [tris[:, ::-1], tris + k]
    i = np.arange(k)
    n = (i + 1) % k
    faces += [np.stack([i, n, n + k], 1), np.stack([i, n + k, i + k], 1)]
    mesh = trimesh.Trimesh(verts, np.vstack(faces), process=False)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def _signed_area(p: np.ndarray) -> float:
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _ear_clip(poly: np.ndarray) -> np.ndarray:
    """Triangles (K-2, 3) of a counter-clockwise simple polygon, by ear clipping."""
    idx = list(range(len(poly)))
    tris = []
    guard = 0
    while len(idx) > 3 and guard < 10000:
        guard += 1
        for m in range(len(idx)):
            i0, i1, i2 = idx[m - 1], idx[m], idx[(m + 1) % len(idx)]
            a, b, c = poly[i0], poly[i1], poly[i2]
            if (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]) <= 1e-12:
                continue  # reflex or degenerate
            others = [poly[j] for j in idx if j not in (i0, i1, i2)]
            if any(_in_triangle(p, a, b, c) for p in others):
                continue
            tris.append((i0, i1, i2))
            idx.pop(m)
            break
        else:
            raise ValueError("polygon is not simple")
    tris.append(tuple(idx))
    return np.array(tris)


def _in_triangle(p, a, b, c) -> bool:
    def cross(o, u, v):
        return (u[0] - o[0]) * (v[1] - o[1]) - (u[1] - o[1]) * (v[0] - o[0])
    d1, d2, d3 = cross(a, b, p), cross(b, c, p), cross(c, a, p)
    return d1 > 1e-12 and d2 > 1e-12 and d3 > 1e-12


def _clean(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    mesh = trimesh.Trimesh(mesh.vertices, mesh.faces, process=True)  # merges duplicate vertices
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.remove_unreferenced_vertices()
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def _rest_on_most_probable_face(parts: list[trimesh.Trimesh]) -> list[trimesh.Trimesh]:
    """The parts turned (in place) onto the most probable resting face of their union (quasi-static drop
    onto its hull faces, trimesh), the centre of mass from the part volumes."""
    whole = trimesh.util.concatenate(parts)
    com = sum(p.center_mass * p.volume for p in parts) / sum(p.volume for p in parts)
    transforms, probs = trimesh.poses.compute_stable_poses(whole, center_mass=com, n_samples=1)
    R = transforms[int(np.argmax(probs))]
    for p in parts:
        p.apply_transform(R)
    return parts


def _canonical(parts: list[trimesh.Trimesh]) -> list[trimesh.Trimesh]:
    v = np.vstack([p.vertices for p in parts])
    lo, hi = v.min(axis=0), v.max(axis=0)
    shift = -np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])
    out = []
    for p in parts:
        q = p.copy()
        q.apply_translation(shift)
        out.append(q)
    return out


# ----------------------------------------------------------------------------------------------
# the kinds. Lengths in metres; ``u(lo, hi)`` draws uniformly.


def _graspable(rng, lo=0.02, hi=0.075) -> float:
    """A dimension the hand can span (most objects get at least one)."""
    return float(rng.uniform(lo, hi))


def _box(rng):
    a = _graspable(rng, 0.02, 0.08)
    b = float(rng.uniform(0.03, 0.2))
    c = float(rng.uniform(0.02, 0.3)) if rng.random() < 0.5 else float(rng.uniform(0.02, 0.1))
    dims = rng.permutation([a, b, c])
    dims[2] = min(dims[2], max(dims[0], dims[1]) * 1.8)  # tall boxes stand if not too slender
    mesh = trimesh.creation.box(dims)
    mesh.apply_translation([0, 0, dims[2] / 2])
    return [mesh], {"size": dims.tolist()}


def _cylinder(rng):
    r = _graspable(rng, 0.015, 0.075) / 2 if rng.random() < 0.8 else float(rng.uniform(0.04, 0.1))
    h = float(rng.uniform(0.02, 0.25))
    bevel = float(rng.uniform(0, min(r, h) * 0.2))
    prof = [(0, 0), (r - bevel, 0), (r, bevel), (r, h - bevel), (r - bevel, h), (0, h)]
    return [revolve(_dedupe(prof))], {"radius": r, "height": h}


def _bottle(rng):
    r = _graspable(rng, 0.03, 0.09) / 2
    hb = float(rng.uniform(0.06, 0.2))
    rn = float(rng.uniform(0.008, max(0.009, r * 0.6)))
    sh = float(rng.uniform(0.01, 0.05))
    hn = float(rng.uniform(0.015, 0.06))
    rc = rn * float(rng.uniform(1.0, 1.3))
    hc = float(rng.uniform(0.0, 0.025))
    z = [0, hb, hb + sh, hb + sh + hn]
    prof = [(0, 0), (r * 0.95, 0), (r, 0.005), (r, z[1]), (rn, z[2]), (rn, z[3])]
    if hc > 0.004:
        prof += [(rc, z[3]), (rc, z[3] + hc), (0, z[3] + hc)]
    else:
        prof += [(0, z[3])]
    return [revolve(_dedupe(prof))], {"radius": r, "height": prof[-1][1]}


def _revolved(rng):
    h = float(rng.uniform(0.04, 0.28))
    n = int(rng.integers(4, 8))
    base = _graspable(rng, 0.02, 0.09) / 2
    radii = np.clip(base * (1 + 0.45 * rng.standard_normal(n)), 0.006, 0.07)
    zs = np.linspace(0, h, n)
    zf = np.linspace(0, h, 16)
    rf = np.interp(zf, zs, radii)
    rf = np.convolve(np.pad(rf, 1, mode="edge"), [0.25, 0.5, 0.25], mode="valid")
    prof = [(0, 0)] + [(float(r), float(z)) for r, z in zip(rf, zf, strict=True)] + [(0, h)]
    return [revolve(prof)], {"height": h}


def _cup_profile(r_bot, r_top, h, wall, bottom):
    return [(0, 0), (r_bot, 0), (r_top, h), (r_top - wall, h), (r_bot - wall, bottom), (0, bottom)]


def _cup(rng):
    r_top = float(rng.uniform(0.025, 0.06))
    r_bot = r_top * float(rng.uniform(0.6, 1.0))
    h = float(rng.uniform(0.05, 0.14))
    wall = float(rng.uniform(0.002, 0.006))
    return [revolve(_cup_profile(r_bot, r_top, h, wall, wall * 1.5))], {"radius": r_top, "height": h}


def _mug(rng):
    r = float(rng.uniform(0.03, 0.05))
    h = float(rng.uniform(0.07, 0.12))
    wall = float(rng.uniform(0.003, 0.007))
    body = revolve(_cup_profile(r, r, h, wall, 0.008))
    tr = float(rng.uniform(0.004, 0.008))
    reach = float(rng.uniform(0.02, 0.035))
    z0, z1 = h * float(rng.uniform(0.15, 0.3)), h * float(rng.uniform(0.7, 0.9))
    t = np.linspace(-np.pi / 2, np.pi / 2, 14)
    zc, hz = (z0 + z1) / 2, (z1 - z0) / 2
    path = np.stack([r - wall / 2 + reach * np.cos(t), np.zeros_like(t), zc + hz * np.sin(t)], axis=1)
    path[0, 0] = path[-1, 0] = r - wall / 2  # ends buried in the wall
    return [body, tube(path, tr)], {"radius": r, "height": h}


def _bowl(rng):
    r = float(rng.uniform(0.05, 0.12))
    h = float(rng.uniform(0.035, min(0.09, r)))
    wall = float(rng.uniform(0.003, 0.007))
    foot = r * float(rng.uniform(0.3, 0.55))
    s = np.linspace(0, 1, 10)
    outer = [(foot + (r - foot) * np.sin(si * np.pi / 2), h * si ** 1.3) for si in s]
    inner = [(max(rr - wall, 0.002), z + wall if i == 0 else z) for i, (rr, z) in enumerate(outer)][::-1]
    inner[0] = (outer[-1][0] - wall, h)
    prof = [(0, 0)] + outer + inner[:-1] + [(inner[-1][0], wall), (0, wall)]
    return [revolve(_dedupe(prof))], {"radius": r, "height": h}


def _cone(rng):
    r = float(rng.uniform(0.02, 0.07))
    h = float(rng.uniform(0.04, 0.2))
    rt = float(rng.uniform(0.003, r * 0.6))
    return [revolve([(0, 0), (r, 0), (rt, h), (0, h)])], {"radius": r, "height": h}


def _capsule(rng):
    r = _graspable(rng, 0.02, 0.075) / 2
    length = float(rng.uniform(0.02, 0.2))
    mesh = trimesh.creation.capsule(height=length, radius=r, count=[N_SEGMENTS, N_SEGMENTS // 2])
    if rng.random() < 0.7:  # lying down
        mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
    return [mesh], {"radius": r, "length": length}


def _ellipsoid(rng):
    axes = np.sort([_graspable(rng, 0.025, 0.08) / 2, rng.uniform(0.015, 0.08), rng.uniform(0.015, 0.12)])
    a, b, c = axes[2], axes[1], axes[0]  # shortest axis vertical: the stable rest
    return [superquadric(a, b, c, 1.0, 1.0)], {"axes": [a, b, c]}


def _superquadric(rng):
    dims = [_graspable(rng, 0.02, 0.08) / 2, rng.uniform(0.015, 0.1), rng.uniform(0.015, 0.12)]
    dims = rng.permutation(dims)
    e1, e2 = float(rng.uniform(0.2, 1.6)), float(rng.uniform(0.2, 1.6))
    return [superquadric(dims[0], dims[1], dims[2], e1, e2)], {"semi_axes": list(map(float, dims)), "e": [e1, e2]}


def _extrusion(rng):
    shape = str(rng.choice(["L", "T", "U"]))
    w = _graspable(rng, 0.015, 0.05)
    a, b = float(rng.uniform(0.06, 0.25)), float(rng.uniform(0.05, 0.2))
    if shape == "L":
        poly = [(0, 0), (a, 0), (a, w), (w, w), (w, b), (0, b)]
    elif shape == "T":
        poly = [(0, b - w), ((a - w) / 2, b - w), ((a - w) / 2, 0), ((a + w) / 2, 0), ((a + w) / 2, b - w),
                (a, b - w), (a, b), (0, b)]
    else:
        b = max(b, 2 * w + 0.02)
        poly = [(0, 0), (a, 0), (a, b), (a - w, b), (a - w, w), (w, w), (w, b), (0, b)]
    thickness = _graspable(rng, 0.012, 0.07)
    mesh = extrude(np.array(poly), thickness)
    return [mesh], {"shape": shape, "width": w, "thickness": thickness}


def _primitive(rng, size_scale=1.0):
    kind = str(rng.choice(["box", "cylinder", "sphere", "capsule"]))
    if kind == "box":
        m = trimesh.creation.box(rng.uniform(0.015, 0.12, 3) * size_scale)
    elif kind == "cylinder":
        m = trimesh.creation.cylinder(radius=rng.uniform(0.008, 0.04) * size_scale,
                                      height=rng.uniform(0.02, 0.2) * size_scale, sections=N_SEGMENTS)
    elif kind == "sphere":
        m = trimesh.creation.icosphere(2, radius=rng.uniform(0.01, 0.045) * size_scale)
    else:
        m = trimesh.creation.capsule(height=rng.uniform(0.01, 0.12) * size_scale,
                                     radius=rng.uniform(0.008, 0.035) * size_scale, count=[16, 8])
    return m


def _union(rng):
    n = int(rng.integers(2, 5))
    parts = [_primitive(rng)]
    for _ in range(n - 1):
        m = _primitive(rng, 0.8)
        m.apply_transform(trimesh.transformations.random_rotation_matrix(rng.random(3)))
        anchor = parts[int(rng.integers(len(parts)))]
        # attach on the anchor's surface so that the parts overlap
        pts = anchor.vertices[int(rng.integers(len(anchor.vertices)))]
        m.apply_translation(pts - m.centroid + 0.3 * (anchor.centroid - pts))
        parts.append(m)
    parts = _rest_on_most_probable_face(parts)
    ext = np.ptp(np.vstack([p.vertices for p in parts]), axis=0)
    if ext.max() > 0.3:
        s = 0.3 / ext.max()
        for p in parts:
            p.apply_scale(s)
    return parts, {"n_parts": n}


def _rounded_box(rng):
    """A box with rounded edges and corners (food packs, soap, phones): the hull of 8 corner spheres."""
    a = _graspable(rng, 0.025, 0.075)
    dims = rng.permutation([a, float(rng.uniform(0.04, 0.18)), float(rng.uniform(0.02, 0.2))])
    dims[2] = min(dims[2], max(dims[0], dims[1]) * 1.8)
    r = float(rng.uniform(0.002, 0.35 * dims.min()))
    ball = trimesh.creation.icosphere(2, radius=r)
    corners = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T * (dims / 2 - r)
    mesh = trimesh.convex.convex_hull(np.vstack([ball.vertices + c for c in corners]))
    mesh.apply_translation([0, 0, dims[2] / 2])
    return [mesh], {"size": dims.tolist(), "radius": r}


def _blob(rng):
    """A fruit-like body: a sphere with low-order bumps, elongated and tapered (apples, pears, peppers)."""
    sphere = trimesh.creation.icosphere(3)
    v = sphere.vertices
    r = 1.0 + sum(float(rng.normal(0, 0.06)) * np.cos(k * np.arctan2(v[:, 1], v[:, 0]) + rng.uniform(0, 6.3))
                  * (1 - v[:, 2] ** 2) for k in (2, 3, 5))
    r = r + float(rng.uniform(-0.25, 0.25)) * v[:, 2]              # taper: pear or apple
    size = _graspable(rng, 0.035, 0.09) / 2
    scale = size * np.array([1.0, float(rng.uniform(0.7, 1.0)), float(rng.uniform(0.7, 1.6))])
    mesh = trimesh.Trimesh(v * np.clip(r, 0.6, 1.6)[:, None] * scale, sphere.faces, process=True)
    return [mesh], {"size": scale.tolist()}


def _tool(rng):
    """A tool lying flat: a long handle (rod or bar) with a head at one end (hammers, spatulas, brushes)."""
    length = float(rng.uniform(0.1, 0.25))
    d = _graspable(rng, 0.012, 0.035)
    if rng.random() < 0.5:
        handle = trimesh.creation.capsule(height=length, radius=d / 2, count=[16, 8])
        handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
    else:
        handle = trimesh.creation.box([length, d, d * float(rng.uniform(0.4, 1.0))])
    head_dims = [float(rng.uniform(0.015, 0.05)), float(rng.uniform(0.03, 0.12)), float(rng.uniform(0.004, 0.04))]
    head = trimesh.creation.box(head_dims)
    head.apply_translation([length / 2 + head_dims[0] / 2 - 0.005, 0, 0])
    return _rest_on_most_probable_face([handle, head]), {"length": length, "handle": d, "head": head_dims}


def _lidded(rng):
    """A container with a lid (jars, tins): a body of revolution under a slightly wider lid."""
    r = _graspable(rng, 0.03, 0.085) / 2
    h = float(rng.uniform(0.03, 0.16))
    lip = float(rng.uniform(0.001, 0.005))
    lid = float(rng.uniform(0.006, 0.02))
    prof = [(0, 0), (r, 0), (r, h - lid), (r + lip, h - lid), (r + lip, h), (0, h)]
    return [revolve(_dedupe(prof))], {"radius": r, "height": h}


def _dedupe(prof):
    out = [prof[0]]
    for p in prof[1:]:
        if abs(p[0] - out[-1][0]) > 1e-7 or abs(p[1] - out[-1][1]) > 1e-7:
            out.append(p)
    return out


_BUILDERS = {
    "box": _box, "cylinder": _cylinder, "bottle": _bottle, "revolved": _revolved, "mug": _mug, "cup": _cup,
    "bowl": _bowl, "cone": _cone, "capsule": _capsule, "ellipsoid": _ellipsoid, "superquadric": _superquadric,
    "extrusion": _extrusion, "union": _union, "rounded_box": _rounded_box, "blob": _blob, "tool": _tool,
    "lidded": _lidded,
}
assert set(_BUILDERS) == set(KINDS)


def mesh_digest(mesh: trimesh.Trimesh) -> str:
    """Hash of the vertex and face arrays (determinism checks)."""
    h = hashlib.sha1()
    h.update(np.ascontiguousarray(np.round(mesh.vertices, 9)).tobytes())
    h.update(np.ascontiguousarray(mesh.faces).tobytes())
    return h.hexdigest()
