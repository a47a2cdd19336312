"""Scenes, rendering and labels: 8-12 objects resting apart on the table, scene-collision-free grasps, views
with the station camera's intrinsics and noise, per-point labels within the 5 mm contact radius."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from grasping import gripper
from grasping.data import raycast, render
from grasping.data import scenes as S
from grasping.data.annotate import MeshQuery
from grasping.data.tiny import make_tiny_dataset

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("tiny")
    out = make_tiny_dataset(root / "ds", root / "cache", n_objects=12, n_scenes=1, n_views=2, n_store=4096)
    return out, root / "cache"


def test_camera_is_the_station_camera():
    text = (REPO / "scenarios" / "demo.yaml").read_text()
    cam = yaml.safe_load(text.replace("!FocalLength", "").replace("!Rpy", ""))["cameras"][0]
    c, cfg = render.STATION_CAMERA, cam["config"]
    assert (c.width, c.height, c.cx, c.cy, c.z_near, c.z_far) == (cfg["width"], cfg["height"], cfg["center_x"],
                                                                  cfg["center_y"], cfg["z_near"], cfg["z_far"])
    assert (c.fx, c.fy) == (cfg["focal"]["x"], cfg["focal"]["y"])
    assert (c.depth_noise_sigma, c.depth_noise_clip) == (cam["depth_noise"]["sigma"], cam["depth_noise"]["clip"])


def test_views_follow_the_paper_ranges():
    rng = np.random.default_rng(0)
    for _ in range(200):
        X = render.sample_view(rng, np.zeros(3))
        eye = X[:3, 3]
        assert 0.9 - 1e-9 <= np.linalg.norm(eye) <= 1.3 + 1e-9
        assert 30 - 1e-6 <= np.degrees(np.arcsin(eye[2] / np.linalg.norm(eye))) <= 90 + 1e-6
        assert np.allclose(X[:3, 2], -eye / np.linalg.norm(eye))  # looks at the target


def test_rasteriser_matches_ray_casting(tiny):
    _, cache = tiny
    pool = S.dataset_pool("train", 12, cache)
    scene = S.sample_scene(pool, np.random.default_rng(3), cache)
    tris_W, labels = S.scene_triangles(scene)
    X_WC = render.look_at([0.6, 0.3, 0.8], [0, 0, 0])
    X_CW = np.linalg.inv(X_WC)
    tris_C = tris_W @ X_CW[:3, :3].T + X_CW[:3, 3]
    depth, label = render.rasterize(tris_C, labels)
    cam = render.STATION_CAMERA
    rng = np.random.default_rng(0)
    u, v = rng.integers(0, cam.width, 400), rng.integers(0, cam.height, 400)
    rays = np.stack([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, np.ones(400)], 1)
    t, f = raycast.first_hits(tris_C, np.zeros((400, 3)), rays / np.linalg.norm(rays, axis=1, keepdims=True))
    z_ray = np.where(f >= 0, t / np.linalg.norm(rays, axis=1), np.inf)
    z_img = depth[v, u]
    both = np.isfinite(z_ray) & np.isfinite(z_img)
    assert np.mean(np.isfinite(z_ray) == np.isfinite(z_img)) > 0.99
    assert np.mean(np.abs(z_ray[both] - z_img[both]) < 1e-6) > 0.99
    assert np.mean(labels[f[both]] == label[v, u][both]) > 0.99


def test_scene_objects_rest_apart_and_grasps_are_free(tiny):
    _, cache = tiny
    pool = S.dataset_pool("train", 12, cache)
    scene = S.sample_scene(pool, np.random.default_rng(1), cache)
    assert 8 <= len(scene.object_ids) <= 12 and len(set(scene.object_ids)) == len(scene.object_ids)
    feet = []
    for oid, X in zip(scene.object_ids, scene.X_WO):
        v = S._object_data(oid)[0].mesh.vertices @ X[:3, :3].T + X[:3, 3]
        assert abs(v[:, 2].min()) < 1e-6
        assert np.all(np.abs(v[:, :2]) <= S.PLACEMENT_HALF + 1e-6)
        feet.append(S._footprint(v))
    for i in range(len(feet)):
        for j in range(i):
            assert not S._polygons_overlap(feet[i], feet[j], gap=0.0)
    assert len(scene.X_WG) > 100
    queries = [MeshQuery.from_parts(S._object_data(o)[0].parts, seed=9, spacing=0.003, transform=X)
               for o, X in zip(scene.object_ids, scene.X_WO)]
    rng = np.random.default_rng(0)
    for g in rng.choice(len(scene.X_WG), 40, replace=False):
        X, opening = scene.X_WG[g], float(scene.openings[g])
        corners = [b.center + s * b.size / 2 for b in gripper.hand_boxes(opening)
                   for s in np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T]
        assert (np.array(corners) @ X[:3, :3].T + X[:3, 3])[:, 2].min() >= 0.0, "above the table"
        for k, q in enumerate(queries):
            if k == scene.grasp_object[g]:
                continue
            local = (q.surface_points - X[:3, 3]) @ X[:3, :3]
            assert not gripper.points_in_hand(local, opening, margin=-0.001).any(), "clear of other objects"


def test_dataset_views_and_labels(tiny):
    out, _ = tiny
    data = S.load_scene(out / "scene_000000.npz")
    assert data["points"].shape == (2, 4096, 3) and data["segments"].shape == (2, 4096)
    contacts_W = data["grasp_contacts_W"].reshape(-1, 3).astype(float)
    for v in range(2):
        pts = data["points"][v].astype(float)
        X_WC = data["X_WC"][v]
        z = pts[:, 2]
        assert np.all((z >= 0.2) & (z <= 2.5))
        a, b = data["pos_offsets"][v], data["pos_offsets"][v + 1]
        idx = data["pos_index"][a:b]
        assert len(idx) > 10
        pts_W = pts @ X_WC[:3, :3].T + X_WC[:3, 3]
        d = np.linalg.norm(pts_W[:, None] - contacts_W[None], axis=-1).min(axis=1)
        positive = np.zeros(len(pts), bool)
        positive[idx] = True
        assert np.all(d[positive] < 0.005 + 1e-6) and np.all(d[~positive] >= 0.005 - 1e-6)
        # label grasps are re-anchored at their point: t = p + (w/2) b - d a, b = +-y
        Xl, w = data["pos_X"][a:b].astype(float), data["pos_width"][a:b].astype(float)
        b_dir, a_dir = Xl[:, :, 1], Xl[:, :, 2]
        t = pts[idx] + w[:, None] / 2 * b_dir - gripper.BASELINE_DEPTH * a_dir
        assert np.allclose(t, Xl[:, :, 3], atol=1e-5)
        assert np.all(data["segments"][v][idx] > 0), "contacts lie on objects, not the table"


def test_the_views_do_not_depend_on_the_annotations_grasp_counts(tiny, monkeypatch):
    """The annotations' subsampling draws on a stream of its own: with fewer grasps kept per object the
    scene has the same objects and poses, and the generator draws the same views after it."""
    _, cache = tiny
    pool = S.dataset_pool("train", 12, cache)
    rng = np.random.default_rng(5)
    full = S.sample_scene(pool, rng, cache)
    after_full = rng.random(8)
    monkeypatch.setattr(S, "MAX_GRASPS_PER_OBJECT", 40)
    rng = np.random.default_rng(5)
    few = S.sample_scene(pool, rng, cache)
    assert few.object_ids == full.object_ids and np.array_equal(few.X_WO, full.X_WO)
    assert 0 < len(few.X_WG) < len(full.X_WG)
    assert np.array_equal(rng.random(8), after_full)


def test_a_dataset_of_another_scene_version_is_not_resumed(tiny, tmp_path):
    out, cache = tiny
    meta = json.loads((out / "dataset.json").read_text())
    assert meta["version"] == S.SCENE_VERSION and meta["annotation_version"] == S.ANNOTATION_VERSION
    meta["version"] = S.SCENE_VERSION - 1
    out = tmp_path / "old"
    out.mkdir()
    (out / "dataset.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match=f"generated with version={S.SCENE_VERSION - 1}, not {S.SCENE_VERSION}"):
        S.generate_dataset(out, "train", n_objects=12, n_scenes=1, n_views=2, n_store=4096, cache=cache)


def test_mixed_layout_has_single_objects_near_views_and_region_crops(tiny, tmp_path):
    """The mixed layout: some scenes of one object, cameras 0.6-1.3 m from an object, and stored views drawn
    from one object's local region."""
    _, cache = tiny
    pool = S.dataset_pool("train", 12, cache)
    counts, crops, distances = [], 0, []
    for i in range(12):
        path = tmp_path / f"scene_{i:06d}.npz"
        S.make_scene_file(path, pool, (0, 11, i), 2, 2048, cache, layout="mixed")
        data = S.load_scene(path)
        counts.append(len(data["object_ids"]))
        for v in range(2):
            pts = data["points"][v]
            X_WC = data["X_WC"][v]
            # the optical axis meets the table plane at the aim point, that far from the camera
            distances.append(-X_WC[2, 3] / X_WC[2, 2])
            # a crop fits in the largest local-region cube (0.6 m); a whole frame of the 1.6 m table does not
            crops += bool(np.ptp(pts, axis=0).max() <= 0.6 + 1e-6)
    assert 1 in counts and max(counts) >= 8
    assert crops >= 3
    assert S.MIXED_DISTANCE[0] - 1e-9 <= min(distances) and max(distances) <= S.MIXED_DISTANCE[1] + 1e-9
    with pytest.raises(ValueError, match="layout must be one of"):
        S.make_scene_file(tmp_path / "x.npz", pool, (0, 11, 0), 1, 256, cache, layout="packed")


def test_a_dataset_of_another_layout_is_not_resumed(tiny, tmp_path):
    _, cache = tiny
    S.generate_dataset(tmp_path, "train", n_objects=12, n_scenes=1, n_views=1, n_store=1024, cache=cache,
                       layout="mixed")
    assert json.loads((tmp_path / "dataset.json").read_text())["layout"] == "mixed"
    with pytest.raises(ValueError, match="layout='mixed', not 'clutter'"):
        S.generate_dataset(tmp_path, "train", n_objects=12, n_scenes=1, n_views=1, n_store=1024, cache=cache)


def test_scenes_annotate_missing_objects_and_match_annotating_first(tmp_path):
    """`scenes --annotate-missing` in an empty cache annotates what its scenes use and writes the same scene as
    annotating the whole pool first; without the flag an unannotated pool is an error."""
    from grasping.data.annotate import annotate_cached, annotation_path
    from grasping.data.objects import object_id

    lazy_cache, eager_cache = tmp_path / "lazy", tmp_path / "eager"
    with pytest.raises(RuntimeError, match="annotate --split train --count 3"):
        S.generate_dataset(tmp_path / "refused", n_objects=3, n_scenes=1, cache=lazy_cache, executor="serial",
                           n_store=2048, layout="mixed")
    S.generate_dataset(tmp_path / "a", n_objects=3, n_scenes=1, n_views=1, cache=lazy_cache, executor="serial",
                       n_store=2048, layout="mixed", annotate_missing=True)
    made = [i for i in range(3) if annotation_path(object_id("train", i), lazy_cache).is_file()]
    assert made  # the scene's objects, annotated on the way
    shutil.copytree(lazy_cache, eager_cache)  # the same annotations; the objects no scene used are made now
    for i in range(3):
        annotate_cached(object_id("train", i), eager_cache)
    S.generate_dataset(tmp_path / "b", n_objects=3, n_scenes=1, n_views=1, cache=eager_cache, executor="serial",
                       n_store=2048, layout="mixed")
    a, b = np.load(tmp_path / "a" / "scene_000000.npz"), np.load(tmp_path / "b" / "scene_000000.npz")
    assert sorted(a.files) == sorted(b.files)
    for key in a.files:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_label_width_stats_count_every_positive_point_by_family(tiny, capsys):
    from grasping.data.generate import main as generate
    from grasping.data.scenes import label_width_stats

    folder = tiny[0]
    stats = label_width_stats(folder)
    with np.load(sorted(folder.glob("scene_*.npz"))[0]) as d:
        on_objects = (d["segments"][np.repeat(np.arange(len(d["points"])), np.diff(d["pos_offsets"])),
                                    d["pos_index"]] >= 1)
        widths = d["pos_width"][on_objects]
        families = {str(o).rsplit("-", 1)[-1] for o in d["object_ids"]}
    assert stats["scenes"] == 1 and stats["all"]["positives"] == len(widths) > 0
    assert sum(f["positives"] for f in stats["families"].values()) == len(widths)
    assert set(stats["families"]) <= families
    assert sum(stats["all"]["bin_fraction"]) == pytest.approx(1.0, abs=1e-3)
    assert stats["all"]["bin_fraction"][0] == pytest.approx((widths < gripper.WIDTH_BIN_EDGES[1]).mean(), abs=1e-4)
    assert stats["all"]["median_width"] == pytest.approx(float(np.median(widths)))
    assert generate(["label-stats", "--data", str(folder)]) == 0
    assert "first bin" in capsys.readouterr().out
    with pytest.raises(FileNotFoundError, match="no scene files"):
        label_width_stats(folder / "missing")
