"""Procedural training objects: deterministic, watertight, household-sized, stable, disjoint from evaluation."""

from pathlib import Path

import numpy as np
import pytest
import trimesh
import yaml
from scipy.spatial import Delaunay

from grasping.data.objects import (
    KINDS,
    fingerprint,
    make_object,
    mesh_digest,
    object_by_id,
    object_id,
    stable_poses,
)

REPO = Path(__file__).resolve().parents[2]
N_TRAIN, N_HELDOUT = 1200, 150


def test_same_seed_same_mesh_and_ids_round_trip():
    for i in (0, 7, 123):
        a, b = make_object("train", i), make_object("train", i)
        assert mesh_digest(a.mesh) == mesh_digest(b.mesh)
        assert object_by_id(a.object_id).object_id == a.object_id
        assert a.object_id == object_id("train", i)
    assert mesh_digest(make_object("train", 0).mesh) != mesh_digest(make_object("heldout", 0).mesh)


def test_objects_are_watertight_sized_and_rest_stably():
    kinds = set()
    for i in range(120):
        obj = make_object("train", i)
        kinds.add(obj.kind)
        mesh = obj.mesh
        assert mesh.is_watertight, obj.object_id
        for part in obj.parts:
            assert part.is_watertight and part.is_winding_consistent and part.volume > 0, obj.object_id
        ext = mesh.extents
        assert 0.005 <= ext.min() and ext.max() <= 0.31, (obj.object_id, ext)
        lo, hi = mesh.bounds
        assert abs(lo[2]) < 1e-9 and np.allclose((lo[:2] + hi[:2]) / 2, 0, atol=1e-9)
        # canonical pose: the centre of mass lies above the support polygon (or on a rolling line/point)
        com = sum(p.center_mass * p.volume for p in obj.parts) / sum(p.volume for p in obj.parts)
        low = mesh.vertices[mesh.vertices[:, 2] < 0.002][:, :2]
        assert _above_support(low, com[:2]), obj.object_id
    assert kinds == set(KINDS)


def _above_support(low, p, tol=0.005):
    try:
        return Delaunay(low).find_simplex(p) >= 0
    except Exception:  # degenerate support: a line (lying capsule) or a point (sphere)
        c = low.mean(axis=0)
        _, _, axes = np.linalg.svd(low - c)
        along = (low - c) @ axes[0]
        s = (p - c) @ axes[0]
        return along.min() - tol <= s <= along.max() + tol and abs((p - c) @ axes[1]) < tol


def test_stable_poses_rest_on_the_plane():
    obj = make_object("train", 4)
    poses, probs = stable_poses(obj)
    assert np.allclose(poses[0], np.eye(4)) and abs(probs.sum() - 1) < 1e-9
    for X in poses:
        v = obj.mesh.vertices @ X[:3, :3].T + X[:3, 3]
        assert abs(v[:, 2].min()) < 1e-6


@pytest.mark.slow
def test_at_least_1000_distinct_objects():
    prints = np.array([fingerprint(make_object("train", i).mesh) for i in range(1000)])
    rounded = {tuple(np.round(p[:3], 4)) + (round(p[3] * 1e6, 1),) for p in prints}
    assert len(rounded) == 1000


def _evaluation_meshes():
    """The simulator's evaluation objects: models/objects/* and every object the scenarios use."""
    names = {}
    for folder in sorted((REPO / "models" / "objects").iterdir()):
        mesh_file = folder / "visual.obj"
        if mesh_file.is_file():
            names[folder.name] = mesh_file
    for scenario in sorted((REPO / "scenarios").rglob("*.yaml")):
        data = yaml.safe_load(scenario.read_text().replace("!Rpy", "").replace("!FocalLength", ""))
        for entry in (data or {}).get("objects", []) or []:
            model = str(entry.get("model", ""))
            if model and model not in names:
                path = (scenario.parent / model)
                names[model] = path if path.suffix in (".obj", ".stl", ".ply") and path.is_file() else None
    return names


@pytest.mark.slow
def test_training_objects_are_disjoint_from_evaluation_objects():
    evaluation = _evaluation_meshes()
    if not evaluation:
        pytest.skip("no evaluation objects in models/objects")
    train = [make_object("train", i) for i in range(N_TRAIN)]
    heldout = [make_object("heldout", i) for i in range(N_HELDOUT)]
    # by name
    proc_names = {o.object_id for o in train + heldout}
    assert not proc_names & set(evaluation)
    # by geometric fingerprint (extents within 2 mm, hull volume and area within 3 %)
    prints = np.array([o.fingerprint() for o in train + heldout])

    def close(a, b):
        return (np.all(np.abs(a[..., :3] - b[:3]) < 0.002, axis=-1)
                & (np.abs(a[..., 3] - b[3]) < 0.03 * b[3]) & (np.abs(a[..., 4] - b[4]) < 0.03 * b[4]))

    checked = 0
    for name, path in evaluation.items():
        if path is None:
            continue
        mesh = trimesh.load(path, force="mesh")
        assert not close(prints, fingerprint(mesh)).any(), f"a procedural object matches evaluation object {name}"
        checked += 1
    assert checked >= 1
    # train and held-out procedural sets share no seed (ids differ); simple primitives drawn from continuous
    # ranges can come close by chance, but only rarely
    train_prints = prints[:N_TRAIN]
    near = sum(bool(close(train_prints, p).any()) for p in prints[N_TRAIN:])
    assert near <= 0.03 * N_HELDOUT, f"{near} held-out objects nearly duplicate a training object"
