"""A user's own meshes as training objects: import (scale, closedness, size checks), annotate, scenes."""

import json

import numpy as np
import pytest
import trimesh

from grasping.data import generate
from grasping.data import scenes as S
from grasping.data.annotate import Annotation, annotation_path, cached_object, mesh_dir
from grasping.data.objects import import_mesh, imported_mesh_ids, mesh_digest, object_by_id


def _write(folder, name, mesh):
    folder.mkdir(parents=True, exist_ok=True)
    mesh.export(folder / name)
    return folder / name


def test_import_scales_rests_and_round_trips(tmp_path):
    # a 60 x 40 x 120 mm box written in millimetres, standing on its small face
    box = trimesh.creation.box([60.0, 40.0, 120.0])
    box.apply_translation([500.0, 0, 0])
    path = _write(tmp_path / "in", "Tall box.stl", box)
    obj = import_mesh(path, tmp_path / "meshes", scale=0.001)
    assert obj.object_id == "mesh-Tall_box" and obj.kind == "mesh"
    np.testing.assert_allclose(np.sort(obj.extents), [0.04, 0.06, 0.12], atol=1e-9)
    assert obj.extents[2] == pytest.approx(0.04)  # turned onto its most probable resting face (the largest)
    lo, hi = obj.mesh.bounds
    assert abs(lo[2]) < 1e-9 and np.allclose((lo[:2] + hi[:2]) / 2, 0, atol=1e-9)
    again = object_by_id("mesh-Tall_box", tmp_path / "meshes")
    assert mesh_digest(again.mesh) == mesh_digest(obj.mesh) and again.params["scale"] == 0.001
    assert imported_mesh_ids(tmp_path / "meshes") == ["mesh-Tall_box"]
    with pytest.raises(ValueError, match="imported mesh"):
        object_by_id("mesh-Tall_box")
    with pytest.raises(FileNotFoundError, match="import-meshes"):
        object_by_id("mesh-nothing", tmp_path / "meshes")


def test_import_rejects_open_oversized_and_unreadable_meshes(tmp_path):
    sphere = trimesh.creation.icosphere(2, radius=0.04)
    open_mesh = trimesh.Trimesh(sphere.vertices, sphere.faces[:-5])
    with pytest.raises(ValueError, match=r"open\.obj: connected component 0 is not closed"):
        import_mesh(_write(tmp_path, "open.obj", open_mesh), tmp_path / "m")
    with pytest.raises(ValueError, match=r"big\.stl: longest side 80 m .*--scale 0\.001"):
        import_mesh(_write(tmp_path, "big.stl", trimesh.creation.box([80.0, 40.0, 40.0])), tmp_path / "m")
    (tmp_path / "junk.obj").write_text("this is not a mesh\n")
    with pytest.raises(ValueError, match="junk.obj"):
        import_mesh(tmp_path / "junk.obj", tmp_path / "m")
    with pytest.raises(ValueError, match="scale"):
        import_mesh(tmp_path / "big.stl", tmp_path / "m", scale=0.0)
    assert imported_mesh_ids(tmp_path / "m") == []


def test_cli_imports_annotates_and_builds_scenes_from_user_meshes(tmp_path, capsys):
    src, cache = tmp_path / "my_meshes", tmp_path / "cache"
    _write(src, "can.obj", trimesh.creation.cylinder(radius=0.033, height=0.12, sections=32))
    _write(src / "sub", "block.ply", trimesh.creation.box([0.05, 0.07, 0.04]))
    sphere = trimesh.creation.icosphere(2, radius=0.03)
    _write(src, "broken.stl", trimesh.Trimesh(sphere.vertices, sphere.faces[:-3]))
    # one bad file: the others are imported, the command fails and says which file and why
    assert generate.main(["import-meshes", str(src), "--cache", str(cache)]) == 1
    err = capsys.readouterr().err
    assert "broken.stl: connected component 0 is not closed" in err and "imported 2 of 3" in err
    assert imported_mesh_ids(mesh_dir(cache)) == ["mesh-block", "mesh-can"]
    with pytest.raises(RuntimeError, match="annotate --meshes"):
        S.generate_dataset(tmp_path / "early", n_objects=0, n_scenes=1, cache=cache, executor="serial",
                           meshes=True)
    assert generate.main(["annotate", "--meshes", "--cache", str(cache), "--executor", "serial"]) == 0
    for oid in ("mesh-block", "mesh-can"):
        ann = Annotation.load(annotation_path(oid, cache))
        assert ann.positive.sum() >= 100, oid  # hundreds of grasps on a can and a block
        assert ann.mesh_digest == mesh_digest(cached_object(oid, cache).mesh)
    out = tmp_path / "ds"
    assert generate.main(["scenes", "--meshes", "--count", "1", "--views", "1", "--points", "4096", "--out",
                          str(out), "--cache", str(cache), "--executor", "serial"]) == 0
    meta = json.loads((out / "dataset.json").read_text())
    assert meta["meshes"] == ["mesh-block", "mesh-can"] and meta["n_objects"] == 0
    data = S.load_scene(out / "scene_000000.npz")
    assert set(map(str, data["object_ids"])) == {"mesh-block", "mesh-can"}
    # labelled contact points on the rendered user objects, all on them (18 of 4096 in this view, scene version 2)
    assert len(data["pos_index"]) >= 10
    assert np.all(data["segments"][0][data["pos_index"]] > 0)


def test_cli_refuses_files_that_become_the_same_object(tmp_path):
    """'a b.obj' and 'a_b.stl' would both be stored as mesh-a_b: refused before anything is written."""
    _write(tmp_path / "in", "a b.obj", trimesh.creation.box([0.05, 0.05, 0.05]))
    _write(tmp_path / "in" / "sub", "a_b.stl", trimesh.creation.box([0.06, 0.05, 0.05]))
    with pytest.raises(SystemExit, match="become object 'a_b'"):
        generate.main(["import-meshes", str(tmp_path / "in"), "--cache", str(tmp_path / "cache")])
    assert imported_mesh_ids(mesh_dir(tmp_path / "cache")) == []
