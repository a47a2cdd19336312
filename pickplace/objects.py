"""Object models for the simulator: the committed library and users' own meshes.

The library (``models/objects/<name>/``) holds one Drake-parsable SDFormat model per object of
``models/objects/index.csv``: the visual mesh, rigid-hydroelastic convex collision pieces from a
convex decomposition (coacd, computed once by ``python -m pickplace.objects build`` and committed),
and an inertia from the watertight visual mesh at uniform density scaled to the index mass.

Conventions of every model written here: SI units (metres, kilograms, kg m^2); one model and one
link, both named after the object; the link frame is the mesh frame (for the library: +z up in the
resting pose, origin at the bottom centre of the bounding box).

``resolve_object_model`` turns a scenario's object entry (a library name, an SDF/URDF path or a
mesh path) into a file that ``pydrake.multibody.parsing.Parser`` loads without a package map;
meshes get a generated model, cached by content.
"""

from __future__ import annotations

import argparse
import csv
import difflib
import functools
import hashlib
import json
import logging
import os
import re
import shutil
import tempfile
import time
import warnings
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import trimesh
from scipy.spatial import ConvexHull

logger = logging.getLogger(__name__)

REPO_ROOT = Path(__file__).resolve().parents[1]
MODELS_DIR = REPO_ROOT / "models"
OBJECTS_DIR = MODELS_DIR / "objects"
DEFAULT_ASSETS_DIR = REPO_ROOT.parent / "shared" / "assets" / "objects"

MODEL_EXTENSIONS = (".sdf", ".urdf")
MESH_EXTENSIONS = (".obj", ".stl", ".ply")

# Contact parameters of every collision piece (Drake proximity properties).
MU_DYNAMIC = 0.7
MU_STATIC = 0.8
HUNT_CROSSLEY_DISSIPATION = 3.0  # s/m
# Density (kg/m^3) that gives a user's mesh its mass when no mass is given.
DEFAULT_DENSITY_KG_M3 = 500.0
DEFAULT_COLOR = (0.6, 0.6, 0.6, 1.0)
# Part of the cache key of users' meshes: bump it when the generated models change.
_CACHE_VERSION = 1
# Pieces below this volume (m^3, i.e. 1 mm^3) are decomposition slivers and are dropped.
MIN_PIECE_VOLUME_M3 = 1e-9


@dataclass(frozen=True)
class DecompositionParams:
    """Parameters of the convex decomposition: ``coacd.run_coacd`` arguments (the others keep
    coacd's defaults, ``decimate`` off) and ``max_hull_vertices``, the vertex budget of each piece
    after ``simplify_hull``."""

    threshold: float
    max_convex_hull: int
    preprocess_resolution: int
    mcts_iterations: int
    max_hull_vertices: int
    seed: int = 0


LIBRARY_PARAMS = DecompositionParams(
    threshold=0.1, max_convex_hull=16, preprocess_resolution=30, mcts_iterations=50, max_hull_vertices=48
)
# Thin-walled or strongly concave objects get the finer concavity threshold.
FINE_LIBRARY_PARAMS = replace(LIBRARY_PARAMS, threshold=0.05)
FINE_OBJECTS = frozenset({
    "mug", "bowl", "evo_bowl", "pitcher_base", "plate", "plate_8in",
    "scissors", "medium_clamp", "large_clamp",
})
# Faster settings for users' meshes, decomposed on first use.
USER_MESH_PARAMS = DecompositionParams(
    threshold=0.1, max_convex_hull=8, preprocess_resolution=20, mcts_iterations=30, max_hull_vertices=48
)

# Diffuse RGBA of the library objects (the meshes carry no textures).
OBJECT_COLORS: dict[str, tuple[float, float, float, float]] = {
    "cracker_box": (0.80, 0.15, 0.10, 1.0),
    "sugar_box": (0.95, 0.85, 0.35, 1.0),
    "pudding_box": (0.45, 0.28, 0.15, 1.0),
    "gelatin_box": (0.85, 0.20, 0.25, 1.0),
    "tomato_soup_can": (0.75, 0.12, 0.10, 1.0),
    "tuna_fish_can": (0.60, 0.65, 0.72, 1.0),
    "potted_meat_can": (0.20, 0.35, 0.65, 1.0),
    "mustard_bottle": (0.95, 0.80, 0.10, 1.0),
    "bleach_cleanser": (0.90, 0.90, 0.92, 1.0),
    "windex_bottle": (0.20, 0.50, 0.90, 1.0),
    "pitcher_base": (0.25, 0.45, 0.80, 1.0),
    "bowl": (0.80, 0.20, 0.15, 1.0),
    "mug": (0.75, 0.15, 0.15, 1.0),
    "plate": (0.80, 0.20, 0.20, 1.0),
    "spatula": (0.15, 0.15, 0.15, 1.0),
    "power_drill": (0.20, 0.20, 0.22, 1.0),
    "hammer": (0.55, 0.40, 0.25, 1.0),
    "phillips_screwdriver": (0.70, 0.15, 0.15, 1.0),
    "scissors": (0.30, 0.45, 0.70, 1.0),
    "medium_clamp": (0.95, 0.75, 0.10, 1.0),
    "large_clamp": (0.95, 0.75, 0.10, 1.0),
    "banana": (0.95, 0.85, 0.25, 1.0),
    "apple": (0.80, 0.10, 0.10, 1.0),
    "orange": (1.00, 0.55, 0.05, 1.0),
    "pear": (0.75, 0.80, 0.25, 1.0),
    "lemon": (1.00, 0.90, 0.20, 1.0),
    "baseball": (0.95, 0.95, 0.90, 1.0),
    "tennis_ball": (0.80, 0.90, 0.20, 1.0),
    "foam_brick": (0.80, 0.20, 0.20, 1.0),
    "rubiks_cube": (0.85, 0.35, 0.15, 1.0),
    "evo_bowl": (0.90, 0.88, 0.82, 1.0),
    "plate_8in": (0.92, 0.92, 0.90, 1.0),
    "yellow_bell_pepper": (0.98, 0.80, 0.10, 1.0),
}


@dataclass(frozen=True, eq=False)
class ObjectInfo:
    """One library object: ``sdf`` is its model file, ``extents_m`` the bounding-box size (x, y, z)
    in metres, ``mass_kg`` the mass in the model, ``source``/``license`` its provenance."""

    name: str
    sdf: Path
    mass_kg: float
    extents_m: np.ndarray
    source: str
    license: str


@functools.cache
def _index() -> dict[str, ObjectInfo]:
    with open(OBJECTS_DIR / "index.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return {
        row["name"]: ObjectInfo(
            name=row["name"],
            sdf=OBJECTS_DIR / row["name"] / f"{row['name']}.sdf",
            mass_kg=float(row["mass_guess_kg"]),
            extents_m=np.array([float(row[f"extents_{axis}_m"]) for axis in "xyz"]),
            source=row["source"],
            license=row["license"],
        )
        for row in rows
    }


def library_object_names() -> list[str]:
    """Names of the library objects, in the order of ``models/objects/index.csv``."""
    return list(_index())


def library_object(name: str) -> ObjectInfo:
    """The library object ``name``; raises ``ValueError`` (with close matches) if there is none."""
    index = _index()
    if name not in index:
        close = difflib.get_close_matches(name, list(index), n=3, cutoff=0.5)
        hint = f" Did you mean {', '.join(map(repr, close))}?" if close else ""
        raise ValueError(
            f"Unknown library object {name!r}.{hint} Available: {', '.join(index)}."
        )
    return index[name]


def load_mesh(path: Path) -> trimesh.Trimesh:
    """The triangle mesh in ``path`` (all parts concatenated), in the file's units, which must be
    metres. Duplicate vertices are merged only when the mesh as stored is not closed (e.g. an STL
    triangle soup): merging nearby vertices can break a closed scan."""
    mesh = trimesh.load(path, force="mesh", process=False)
    if not mesh.is_watertight:
        mesh.merge_vertices()
    if mesh.is_watertight and mesh.volume < 0:
        mesh.invert()
    return mesh


def simplify_hull(points: np.ndarray, max_vertices: int) -> tuple[trimesh.Trimesh, float]:
    """The convex hull of at most ``max_vertices`` of ``points`` (n x 3), and its error: the largest
    distance of a point outside it (same units).

    Greedy progressive hull: from a large tetrahedron, the point farthest outside the current hull
    is added until the budget is spent. The result lies inside the full hull and keeps flat
    supports flat (unlike coacd's own decimation, which can leave a bottle standing on a vertex).
    """
    points = points[ConvexHull(points).vertices]
    if len(points) <= max_vertices:
        return trimesh.convex.convex_hull(points), 0.0
    a = int(np.argmax(np.linalg.norm(points - points.mean(axis=0), axis=1)))
    b = int(np.argmax(np.linalg.norm(points - points[a], axis=1)))
    ab = (points[b] - points[a]) / np.linalg.norm(points[b] - points[a])
    rel = points - points[a]
    c = int(np.argmax(np.linalg.norm(rel - np.outer(rel @ ab, ab), axis=1)))
    normal = np.cross(ab, points[c] - points[a])
    d = int(np.argmax(np.abs(rel @ normal)))
    chosen = [a, b, c, d]
    tolerance = 1e-6 * np.ptp(points, axis=0).max()
    while True:
        hull = ConvexHull(points[chosen])
        outside = (points @ hull.equations[:, :3].T + hull.equations[:, 3]).max(axis=1)
        farthest = int(np.argmax(outside))
        if len(chosen) == max_vertices or outside[farthest] <= tolerance:
            return trimesh.convex.convex_hull(points[chosen]), max(float(outside[farthest]), 0.0)
        chosen.append(farthest)


def convex_decomposition(mesh: trimesh.Trimesh, params: DecompositionParams) -> list[trimesh.Trimesh]:
    """Convex pieces of ``mesh`` (coacd, then ``simplify_hull``), each a closed convex mesh in the
    mesh's frame and units. Each piece's ``metadata["simplification_error"]`` is the error of its
    simplification."""
    import coacd

    coacd.set_log_level("warn")
    parts = coacd.run_coacd(
        coacd.Mesh(np.asarray(mesh.vertices), np.asarray(mesh.faces)),
        threshold=params.threshold,
        max_convex_hull=params.max_convex_hull,
        preprocess_mode="auto",
        preprocess_resolution=params.preprocess_resolution,
        mcts_iterations=params.mcts_iterations,
        decimate=False,
        seed=params.seed,
    )
    hulls = [trimesh.convex.convex_hull(vertices) for vertices, _ in parts]
    hulls = [hull for hull in hulls if hull.volume > MIN_PIECE_VOLUME_M3] or [mesh.convex_hull]
    pieces = []
    for hull in hulls:
        piece, error = simplify_hull(np.asarray(hull.vertices), params.max_hull_vertices)
        piece.metadata["simplification_error"] = error
        pieces.append(piece)
    return pieces


def _mass_mesh(mesh: trimesh.Trimesh, source: Path) -> trimesh.Trimesh:
    """A closed mesh whose uniform-density mass properties stand for the object: ``mesh`` when it
    is watertight, else its convex hull (with a warning)."""
    if mesh.is_watertight:
        return mesh
    warnings.warn(
        f"{source} is not watertight: its convex hull gives the volume and inertia (an overestimate "
        "for concave shapes).",
        stacklevel=3,
    )
    return mesh.convex_hull


def _fmt(values) -> str:
    return " ".join(f"{float(v):.9g}" for v in np.atleast_1d(values))


def write_object_sdf(
    name: str,
    visual_mesh_path: Path,
    pieces: list[trimesh.Trimesh],
    out_dir: Path,
    mass_kg: float | None = None,
    color: tuple[float, float, float, float] = DEFAULT_COLOR,
    source: Path | None = None,
) -> Path:
    """Write ``out_dir/<name>.sdf`` (model and link ``name``) and ``out_dir/collision/piece_NN.obj``.

    ``visual_mesh_path`` is the visual (an OBJ with vertex normals, inside ``out_dir`` so that the
    URI is relative). The centre of mass and rotational inertia are those of the visual mesh at
    uniform density, scaled to ``mass_kg`` (kg; default: volume times
    ``DEFAULT_DENSITY_KG_M3``). Each piece becomes a ``drake:declare_convex`` rigid-hydroelastic
    collision with ``MU_DYNAMIC``/``MU_STATIC`` and ``HUNT_CROSSLEY_DISSIPATION``. ``source`` is the
    file that warnings name (default: the visual). Returns the SDF path.
    """
    out_dir = Path(out_dir)
    visual_mesh_path = Path(visual_mesh_path)
    solid = _mass_mesh(load_mesh(visual_mesh_path), source or visual_mesh_path)
    if mass_kg is None:
        mass_kg = DEFAULT_DENSITY_KG_M3 * solid.volume
    com = solid.center_mass
    inertia = solid.moment_inertia * (mass_kg / solid.mass)  # about the COM, link axes

    collision_dir = out_dir / "collision"
    if collision_dir.exists():
        shutil.rmtree(collision_dir)
    collision_dir.mkdir(parents=True)
    collisions = []
    for i, piece in enumerate(pieces):
        piece_file = collision_dir / f"piece_{i:02d}.obj"
        piece.export(piece_file, file_type="obj", include_normals=False, include_texture=False)
        collisions.append(f"""\
      <collision name="collision_{i:02d}">
        <geometry>
          <mesh>
            <uri>collision/{piece_file.name}</uri>
            <drake:declare_convex/>
          </mesh>
        </geometry>
        <drake:proximity_properties>
          <drake:rigid_hydroelastic/>
          <drake:mu_dynamic>{MU_DYNAMIC}</drake:mu_dynamic>
          <drake:mu_static>{MU_STATIC}</drake:mu_static>
          <drake:hunt_crossley_dissipation>{HUNT_CROSSLEY_DISSIPATION}</drake:hunt_crossley_dissipation>
        </drake:proximity_properties>
      </collision>
""")
    visual_uri = Path(os.path.relpath(visual_mesh_path, out_dir)).as_posix()
    sdf = f"""\
<?xml version="1.0"?>
<!-- Written by pickplace.objects.write_object_sdf. Units: m, kg, kg m^2. -->
<sdf version="1.9" xmlns:drake="http://drake.mit.edu">
  <model name="{name}">
    <link name="{name}">
      <inertial>
        <pose>{_fmt(com)} 0 0 0</pose>
        <mass>{mass_kg:.9g}</mass>
        <inertia>
          <ixx>{inertia[0, 0]:.9g}</ixx>
          <ixy>{inertia[0, 1]:.9g}</ixy>
          <ixz>{inertia[0, 2]:.9g}</ixz>
          <iyy>{inertia[1, 1]:.9g}</iyy>
          <iyz>{inertia[1, 2]:.9g}</iyz>
          <izz>{inertia[2, 2]:.9g}</izz>
        </inertia>
      </inertial>
      <visual name="visual">
        <geometry>
          <mesh>
            <uri>{visual_uri}</uri>
          </mesh>
        </geometry>
        <material>
          <diffuse>{_fmt(color)}</diffuse>
        </material>
      </visual>
{"".join(collisions)}    </link>
  </model>
</sdf>
"""
    sdf_path = out_dir / f"{name}.sdf"
    sdf_path.write_text(sdf)
    return sdf_path


def default_cache_dir() -> Path:
    """``$PICKPLACE_CACHE`` or ``~/.cache/pickplace/objects``: where models of users' meshes go."""
    env = os.environ.get("PICKPLACE_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "pickplace" / "objects"


def _model_from_mesh(mesh_path: Path, cache_dir: Path, mass_kg: float | None) -> Path:
    """The cached model of the mesh ``mesh_path``, generated on first use (see
    ``resolve_object_model``)."""
    key_data = json.dumps(
        {"params": asdict(USER_MESH_PARAMS), "mass_kg": mass_kg, "density": DEFAULT_DENSITY_KG_M3,
         "mu": [MU_DYNAMIC, MU_STATIC], "dissipation": HUNT_CROSSLEY_DISSIPATION, "version": _CACHE_VERSION},
        sort_keys=True,
    ).encode()
    digest = hashlib.sha256(mesh_path.read_bytes() + key_data).hexdigest()
    name = re.sub(r"\W", "_", mesh_path.stem) or "object"
    folder = cache_dir / f"{name}-{digest[:16]}"
    sdf_path = folder / f"{name}.sdf"
    if sdf_path.is_file():
        return sdf_path

    logger.info("Generating a collision model of %s (convex decomposition, seconds to a minute) in %s",
                mesh_path, folder)
    mesh = load_mesh(mesh_path)
    if mesh.extents.max() > 2.0:
        warnings.warn(f"{mesh_path} is {mesh.extents.max():.3g} units across; meshes must be in metres.",
                      stacklevel=3)
    pieces = convex_decomposition(mesh, USER_MESH_PARAMS)
    cache_dir.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{name}-", dir=cache_dir))
    try:
        mesh.export(tmp / "visual.obj", file_type="obj", include_normals=True, include_texture=False)
        write_object_sdf(name, tmp / "visual.obj", pieces, tmp, mass_kg=mass_kg, source=mesh_path)
        try:
            tmp.rename(folder)
        except OSError:  # another process cached it meanwhile
            if not sdf_path.is_file():
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return sdf_path


def resolve_object_model(
    model: str,
    base_dir: Path | None = None,
    cache_dir: Path | None = None,
    mass_kg: float | None = None,
) -> Path:
    """A model file (SDFormat or URDF) that Drake's ``Parser`` loads without a package map.

    ``model`` is a library object name (``"mug"``) or a file path, absolute or relative to
    ``base_dir`` (default: the working directory), typically the scenario file's folder:

    - ``.sdf``/``.urdf``: returned as is;
    - ``.obj``/``.stl``/``.ply`` (metres; the mesh frame becomes the body frame): a model with
      convex-decomposition collision pieces (``USER_MESH_PARAMS``) and uniform-density inertia of
      mass ``mass_kg`` (default: ``DEFAULT_DENSITY_KG_M3`` times the volume), generated once under
      ``cache_dir`` (default ``default_cache_dir()``) in a folder keyed by the sha256 of the mesh
      contents and the parameters.

    Raises ``ValueError`` for an unknown library name, an unsupported extension or a ``mass_kg``
    given for anything but a mesh, and ``FileNotFoundError`` for a missing file.
    """
    path = check_object_model(model, base_dir, mass_kg)
    if path is None:
        return library_object(model).sdf
    if path.suffix.lower() in MODEL_EXTENSIONS:
        return path
    return _model_from_mesh(path.resolve(), Path(cache_dir) if cache_dir else default_cache_dir(), mass_kg)


def check_object_model(model: str, base_dir: Path | None = None, mass_kg: float | None = None) -> Path | None:
    """Validates an object entry without building anything: None for a library name, else the
    existing file it names (relative paths against ``base_dir``). Raises ``ValueError`` (unknown
    name, unsupported extension, a mass for a non-mesh) or ``FileNotFoundError``, each naming the
    offending value."""
    suffix = Path(model).suffix.lower()
    if mass_kg is not None and suffix not in MESH_EXTENSIONS:
        raise ValueError(f"mass_kg applies to meshes only, not to {model!r} (its model sets the mass).")
    if not suffix:
        library_object(model)
        return None
    if suffix not in MODEL_EXTENSIONS + MESH_EXTENSIONS:
        raise ValueError(
            f"Unsupported object model {model!r}: expected a library name or a file ending in "
            f"{', '.join(MODEL_EXTENSIONS + MESH_EXTENSIONS)}."
        )
    path = Path(model).expanduser()
    if not path.is_absolute():
        path = Path(base_dir if base_dir is not None else Path.cwd()) / path
    if not path.is_file():
        raise FileNotFoundError(f"Object model file not found: {path}")
    check_model_file(path)
    return path


def check_model_file(path: Path) -> None:
    """Raises ``ValueError`` naming ``path`` unless it parses as what its extension claims: a mesh with
    triangles and finite vertices (.obj/.stl/.ply), or an XML file whose root is <sdf> / <robot>."""
    suffix = path.suffix.lower()
    if suffix in MESH_EXTENSIONS:
        try:
            mesh = trimesh.load(path, force="mesh", process=False)
        except Exception as exc:  # trimesh raises many types for foreign files
            raise ValueError(f"{path}: not a readable {suffix} mesh ({type(exc).__name__}: {exc})"[:300]) from None
        faces = getattr(mesh, "faces", None)
        if faces is None or len(faces) == 0:
            raise ValueError(f"{path}: not a {suffix} mesh: it holds no triangles")
        if not np.isfinite(mesh.vertices).all():
            raise ValueError(f"{path}: the mesh has non-finite vertex coordinates")
    elif suffix in MODEL_EXTENSIONS:
        root = {".sdf": "sdf", ".urdf": "robot"}[suffix]
        try:
            tag = ElementTree.parse(path).getroot().tag
        except (ElementTree.ParseError, UnicodeDecodeError) as exc:
            raise ValueError(f"{path}: not a readable {suffix} file (not XML: {exc})"[:300]) from None
        if tag != root:
            raise ValueError(f"{path}: not a {suffix} file: its root element is <{tag}>, expected <{root}>")


def build_library(assets_dir: Path, names: list[str] | None = None, force: bool = False) -> None:
    """Regenerate ``models/objects`` from the asset folder ``assets_dir``: copy the meshes, sources,
    licenses and index, decompose each object (skipped when already done unless ``force``) and write
    its SDF and ``collision/decomposition.json`` (parameters, piece count, timing), then the summary
    ``models/objects/decomposition.csv``."""
    from tqdm import tqdm

    assets_dir = Path(assets_dir)
    OBJECTS_DIR.mkdir(parents=True, exist_ok=True)
    shutil.copy2(assets_dir / "index.csv", OBJECTS_DIR / "index.csv")
    shutil.copytree(assets_dir / "LICENSES", OBJECTS_DIR / "LICENSES", dirs_exist_ok=True)
    _index.cache_clear()
    all_names = library_object_names()
    for name in names or []:
        library_object(name)  # raises for an unknown name
    todo = names or all_names
    # Coarse objects first: the fine (slow) ones come last.
    todo = sorted(todo, key=lambda n: n in FINE_OBJECTS)

    for name in (bar := tqdm(todo, desc="objects", unit="object")):
        bar.set_postfix_str(name)
        out_dir = OBJECTS_DIR / name
        report_path = out_dir / "collision" / "decomposition.json"
        if report_path.is_file() and (out_dir / f"{name}.sdf").is_file() and not force:
            continue
        out_dir.mkdir(exist_ok=True)
        for file in ("visual.obj", "source.txt"):
            shutil.copy2(assets_dir / name / file, out_dir / file)
        params = FINE_LIBRARY_PARAMS if name in FINE_OBJECTS else LIBRARY_PARAMS
        mesh = load_mesh(out_dir / "visual.obj")
        start = time.monotonic()
        pieces = convex_decomposition(mesh, params)
        seconds = time.monotonic() - start
        info = library_object(name)
        write_object_sdf(name, out_dir / "visual.obj", pieces, out_dir, mass_kg=info.mass_kg,
                         color=OBJECT_COLORS.get(name, DEFAULT_COLOR))
        volume = _mass_mesh(mesh, out_dir / "visual.obj").volume
        report = {
            "coacd": asdict(params),
            "pieces": len(pieces),
            "max_piece_vertices": max(len(p.vertices) for p in pieces),
            "max_simplification_error_mm": round(
                1000 * max(p.metadata["simplification_error"] for p in pieces), 2),
            "seconds": round(seconds, 1),
            "volume_cm3": round(volume * 1e6, 2),
            "mass_kg": info.mass_kg,
            "implied_density_kg_m3": round(info.mass_kg / volume, 1),
        }
        report_path.write_text(json.dumps(report, indent=2) + "\n")
        tqdm.write(f"{name}: {len(pieces)} pieces in {seconds:.0f} s")

    rows = []
    for name in all_names:
        report_path = OBJECTS_DIR / name / "collision" / "decomposition.json"
        if report_path.is_file():
            report = json.loads(report_path.read_text())
            rows.append({"name": name, "threshold": report["coacd"]["threshold"],
                         **{k: v for k, v in report.items() if k != "coacd"}})
    with open(OBJECTS_DIR / "decomposition.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def main(argv: list[str] | None = None) -> None:
    """Command line: ``python -m pickplace.objects build [--names ...] [--force] [--assets DIR]``."""
    parser = argparse.ArgumentParser(prog="python -m pickplace.objects", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    build = sub.add_parser("build", help="regenerate models/objects from the asset meshes")
    build.add_argument("--assets", type=Path, default=DEFAULT_ASSETS_DIR,
                       help=f"asset folder with index.csv (default: {DEFAULT_ASSETS_DIR})")
    build.add_argument("--names", nargs="+", help="only these objects (default: all)")
    build.add_argument("--force", action="store_true", help="redo objects that are already built")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    build_library(args.assets, names=args.names, force=args.force)


if __name__ == "__main__":
    main()
