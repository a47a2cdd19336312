"""Tests of the object library (models/objects) and of resolve_object_model on users' meshes."""

import csv
import math

import numpy as np
import pytest
import trimesh
from pydrake.geometry import (
    ClippingRange,
    ColorRenderCamera,
    Convex,
    MakeRenderEngineVtk,
    RenderCameraCore,
    RenderEngineVtkParams,
)
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.sensors import CameraInfo

from pickplace import objects
from pickplace.objects import (
    OBJECTS_DIR,
    library_object,
    library_object_names,
    resolve_object_model,
)

BBOX_TOLERANCE_M = 0.005
MAX_PIECE_VERTICES = 64


def _index_rows():
    with open(OBJECTS_DIR / "index.csv", newline="") as f:
        return list(csv.DictReader(f))


def _load_plant(*sdf_paths):
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=0.001)
    parser = Parser(plant)
    parser.SetAutoRenaming(True)
    for path in sdf_paths:
        parser.AddModels(str(path))
    plant.Finalize()
    return builder, plant, scene_graph


def _check_body(plant, scene_graph, name, mass_kg, lo, hi):
    """Mass, inertia, COM and collision geometry of the body ``name`` against the bounds lo..hi."""
    body = plant.GetBodyByName(name)
    assert body.default_mass() == pytest.approx(mass_kg, rel=1e-6)
    assert body.default_mass() > 0
    M_BBo = body.default_spatial_inertia()
    com = M_BBo.get_com()
    assert np.all(com >= lo) and np.all(com <= hi), (com, lo, hi)
    I_Bcm = M_BBo.Shift(com).CalcRotationalInertia()
    assert I_Bcm.CouldBePhysicallyValid()
    assert np.linalg.eigvalsh(I_Bcm.CopyToFullMatrix3()).min() > 0
    geometry_ids = plant.GetCollisionGeometriesForBody(body)
    assert len(geometry_ids) >= 1
    inspector = scene_graph.model_inspector()
    for geometry_id in geometry_ids:
        assert isinstance(inspector.GetShape(geometry_id), Convex)
    return len(geometry_ids)


def _check_pieces(sdf_dir, lo, hi):
    pieces = sorted((sdf_dir / "collision").glob("piece_*.obj"))
    assert pieces
    for path in pieces:
        piece = trimesh.load(path, force="mesh")
        assert piece.is_watertight and piece.is_convex, path
        assert len(piece.vertices) <= MAX_PIECE_VERTICES, path
        assert np.all(piece.bounds[0] >= lo - BBOX_TOLERANCE_M), path
        assert np.all(piece.bounds[1] <= hi + BBOX_TOLERANCE_M), path
    return len(pieces)


def test_library_names_match_index():
    names = [row["name"] for row in _index_rows()]
    assert len(names) == 33
    assert library_object_names() == names


@pytest.mark.parametrize("name", [row["name"] for row in _index_rows()])
def test_library_object_model(name):
    info = library_object(name)
    row = next(r for r in _index_rows() if r["name"] == name)
    assert info.mass_kg == float(row["mass_guess_kg"])
    assert info.extents_m.shape == (3,)
    assert info.license == row["license"]
    folder = OBJECTS_DIR / name
    assert info.sdf == folder / f"{name}.sdf"
    assert (folder / "source.txt").is_file()
    assert resolve_object_model(name) == info.sdf

    visual = trimesh.load(folder / "visual.obj", process=False)
    lo, hi = visual.bounds
    np.testing.assert_allclose(hi - lo, info.extents_m, atol=2e-4)
    _, plant, scene_graph = _load_plant(info.sdf)
    n_geometries = _check_body(plant, scene_graph, name, info.mass_kg, lo, hi)
    assert n_geometries == _check_pieces(folder, lo, hi)


def _l_shape(path):
    """An L-shaped prism (metres; 10 x 6 x 3 cm, 2 cm thick legs) written as an STL."""
    outline = np.array([[0, 0], [0.10, 0], [0.10, 0.02], [0.02, 0.02], [0.02, 0.06], [0, 0.06]])
    triangles = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 5], [3, 4, 5]])
    mesh = trimesh.creation.extrude_triangulation(outline, triangles, height=0.03)
    assert mesh.is_watertight
    mesh.export(path)
    return mesh


@pytest.fixture
def counted_decomposition(monkeypatch):
    calls = []
    original = objects.convex_decomposition

    def counting(mesh, params):
        calls.append(params)
        return original(mesh, params)

    monkeypatch.setattr(objects, "convex_decomposition", counting)
    return calls


def test_user_mesh_is_decomposed_once_and_cached(tmp_path, counted_decomposition):
    mesh = _l_shape(tmp_path / "ell.stl")
    cache = tmp_path / "cache"
    sdf = resolve_object_model("ell.stl", base_dir=tmp_path, cache_dir=cache, mass_kg=0.25)
    assert counted_decomposition == [objects.USER_MESH_PARAMS]
    assert sdf.is_file() and sdf.parent.parent == cache
    mtime = sdf.stat().st_mtime_ns

    again = resolve_object_model(str(tmp_path / "ell.stl"), cache_dir=cache, mass_kg=0.25)
    assert again == sdf
    assert len(counted_decomposition) == 1
    assert sdf.stat().st_mtime_ns == mtime

    lo, hi = mesh.bounds
    n_pieces = _check_pieces(sdf.parent, lo, hi)
    assert n_pieces >= 2  # an L is not convex
    _, plant, scene_graph = _load_plant(sdf)
    assert _check_body(plant, scene_graph, "ell", 0.25, lo, hi) == n_pieces
    assert "vn " in (sdf.parent / "visual.obj").read_text()


def test_user_mesh_default_density(tmp_path):
    mesh = trimesh.creation.capsule(height=0.04, radius=0.02, count=[32, 32])
    mesh.export(tmp_path / "capsule.ply")
    sdf = resolve_object_model(str(tmp_path / "capsule.ply"), cache_dir=tmp_path / "cache")
    _, plant, _ = _load_plant(sdf)
    mass = plant.GetBodyByName("capsule").default_mass()
    assert mass == pytest.approx(objects.DEFAULT_DENSITY_KG_M3 * mesh.volume, rel=1e-3)


def test_open_mesh_uses_convex_hull(tmp_path):
    box = trimesh.creation.box(extents=[0.05, 0.04, 0.03])
    open_box = trimesh.Trimesh(box.vertices, box.faces[:-2])  # one side missing
    open_box.export(tmp_path / "open_box.obj")
    with pytest.warns(UserWarning, match="open_box.obj is not watertight"):
        sdf = resolve_object_model("open_box.obj", base_dir=tmp_path, cache_dir=tmp_path / "cache")
    _, plant, _ = _load_plant(sdf)
    assert plant.GetBodyByName("open_box").default_mass() == pytest.approx(
        objects.DEFAULT_DENSITY_KG_M3 * 0.05 * 0.04 * 0.03, rel=1e-3
    )


def test_models_render_in_vtk(tmp_path):
    _l_shape(tmp_path / "ell.obj")
    user_sdf = resolve_object_model("ell.obj", base_dir=tmp_path, cache_dir=tmp_path / "cache", mass_kg=0.1)
    builder, plant, scene_graph = _load_plant(library_object("mug").sdf, user_sdf)
    scene_graph.AddRenderer("vtk", MakeRenderEngineVtk(RenderEngineVtkParams()))
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyContextFromRoot(context)
    plant.SetFreeBodyPose(plant_context, plant.GetBodyByName("mug"), RigidTransform([-0.06, 0, 0]))
    plant.SetFreeBodyPose(plant_context, plant.GetBodyByName("ell"), RigidTransform([0.02, -0.03, 0]))
    camera = ColorRenderCamera(
        RenderCameraCore("vtk", CameraInfo(160, 120, math.pi / 3), ClippingRange(0.01, 10), RigidTransform()),
        False,
    )
    X_WC = RigidTransform(RollPitchYaw(math.pi, 0, 0), [0, 0, 0.4])  # looking down
    query = scene_graph.get_query_output_port().Eval(scene_graph.GetMyContextFromRoot(context))
    image = query.RenderColorImage(camera, scene_graph.world_frame_id(), X_WC).data[:, :, :3].astype(int)
    mug_red = (image[:, :, 0] > 120) & (image[:, :, 1] < 80)
    grey = (np.abs(image[:, :, 0] - image[:, :, 2]) < 10) & (image[:, :, 0] > 60) & (image[:, :, 0] < 220)
    assert mug_red.sum() > 100
    assert grey.sum() > 100


def test_model_files_pass_through(tmp_path):
    sdf = library_object("apple").sdf
    assert resolve_object_model(str(sdf)) == sdf
    (tmp_path / "thing.urdf").write_text("<robot name='thing'/>")
    assert resolve_object_model("thing.urdf", base_dir=tmp_path) == tmp_path / "thing.urdf"


def test_mass_only_for_meshes():
    with pytest.raises(ValueError, match="'mug'"):
        resolve_object_model("mug", mass_kg=0.2)


def test_unknown_library_name():
    with pytest.raises(ValueError, match="'mugg'.*'mug'.*Available: cracker_box"):
        resolve_object_model("mugg")
    with pytest.raises(ValueError, match="'no_such_thing'"):
        library_object("no_such_thing")


def test_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="missing.obj"):
        resolve_object_model("missing.obj", base_dir=tmp_path)
    with pytest.raises(FileNotFoundError, match="missing.sdf"):
        resolve_object_model(str(tmp_path / "missing.sdf"))


def test_unsupported_extension(tmp_path):
    (tmp_path / "thing.dae").write_text("")
    with pytest.raises(ValueError, match=r"'thing\.dae'.*\.sdf, \.urdf, \.obj, \.stl, \.ply"):
        resolve_object_model("thing.dae", base_dir=tmp_path)
