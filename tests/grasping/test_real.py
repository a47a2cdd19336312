"""Real-object evaluation: the split file, the tripod views, the datasets and the evaluation's outputs."""

import json
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from grasping.data import real
from grasping.data import scenes as S


def test_split_covers_every_household_object_once_and_every_category_in_each_split():
    split = real.load_split()
    on_disk = {p.name for p in real.OBJECTS_DIR.iterdir() if (p / "visual.obj").is_file()}
    assert set(split) == on_disk
    test, tune = real.object_names("test"), real.object_names("tune")
    assert len(test) >= 12 and len(tune) >= 12 and not set(test) & set(tune)
    for name in ("test", "tune"):
        cats = Counter(r["category"] for r in split.values() if r["split"] == name)
        assert {"box", "can", "fruit", "bowl_mug", "thin_tool"} <= set(cats), (name, cats)


def test_split_file_errors_name_the_line(tmp_path):
    bad = tmp_path / "split.csv"
    bad.write_text("name,split,category\nmug,train,bowl_mug\n")
    with pytest.raises(ValueError, match=r"split.csv:2: split 'train'"):
        real.load_split(bad)
    with pytest.raises(ValueError, match="split must be one of"):
        real.object_names("val")


def test_tripod_views_are_within_the_stated_distance_and_elevation():
    rng = np.random.default_rng(0)
    target = np.array([0.02, -0.01, 0.04])
    for _ in range(200):
        X_WC = real.tripod_view(rng, target)
        eye = X_WC[:3, 3]
        d = eye - target
        assert real.TRIPOD_DISTANCE[0] - real.AIM_JITTER <= np.linalg.norm(d) <= real.TRIPOD_DISTANCE[1] + 0.05
        el = np.degrees(np.arcsin(d[2] / np.linalg.norm(d)))
        assert real.TRIPOD_ELEVATION_DEG[0] - 3 <= el <= real.TRIPOD_ELEVATION_DEG[1] + 3
        # the optical axis (z_C) points at the aim point, within the jitter of the target
        ray = X_WC[:3, 2]
        miss = np.linalg.norm(np.cross(target - eye, ray))
        assert miss <= np.sqrt(2) * real.AIM_JITTER + 1e-9


@pytest.fixture(scope="module")
def lemon_cache(tmp_path_factory):
    cache = tmp_path_factory.mktemp("real_cache")
    real.prepare(cache, names=["lemon"])
    return cache


def test_single_object_view_is_a_full_frame_with_the_object_and_its_ground_truth(lemon_cache, tmp_path):
    out = tmp_path / "s.npz"
    summary = real.make_real_scene(out, "single", ["mesh-lemon"], 0, 2, 0, str(lemon_cache))
    assert summary["objects"] == ["lemon"] and summary["grasps"] > 50
    data = S.load_scene(out)
    for v in range(2):
        finite = np.isfinite(data["points"][v]).all(1)
        assert finite.sum() > 150_000                       # the table fills most of the 640 x 480 frame
        on_lemon = (data["segments"][v] == 1) & finite
        assert 300 < on_lemon.sum() < 20_000
        depth = data["points"][v][finite, 2]
        assert depth.min() > 0.3 and np.median(depth) < 1.6
    assert len(data["pos_index"]) > 0                       # labelled contact points on the lemon
    assert np.isin(data["segments"][np.repeat(np.arange(2), np.diff(data["pos_offsets"])), data["pos_index"]],
                   [1]).all()


@pytest.fixture(scope="module")
def flat_cache(tmp_path_factory):
    """A plate (no graspable resting pose) and a pudding box (its most probable pose, lying flat, holds no grasp
    clear of the table; standing on an edge it does)."""
    cache = tmp_path_factory.mktemp("real_flat")
    real.prepare(cache, names=["plate", "pudding_box"])
    return cache


def test_single_objects_rest_in_a_pose_that_holds_a_grasp(flat_cache):
    cache = str(flat_cache)
    _, stable, probs = S._object_data("mesh-pudding_box", cache)
    flat = stable[int(np.argmax(probs))]
    assert len(S._scene_grasps(["mesh-pudding_box"], flat[None], cache, np.random.default_rng(0)).X_WG) == 0
    for seed in range(4):
        scene = real._single_scene("mesh-pudding_box", np.random.default_rng([seed, 1, 0]), cache)
        assert len(scene.X_WG) > 0
    assert real.graspable_on_table("mesh-pudding_box", cache)
    assert not real.graspable_on_table("mesh-plate", cache)
    assert real._single_scene("mesh-plate", np.random.default_rng(0), cache) is None


def test_objects_without_a_graspable_pose_get_no_single_views(flat_cache, tmp_path, monkeypatch):
    monkeypatch.setattr(real, "object_ids", lambda split: ["mesh-plate", "mesh-pudding_box"])
    out = tmp_path / "d"
    meta = real.generate(out, "tune", "single", n_views=1, cache=flat_cache)
    assert meta["not_graspable"] == ["plate"]
    assert sorted(p.name for p in out.glob("scene_*.npz")) == ["scene_000001.npz"]   # scene i stays object i
    assert json.loads((out / "dataset.json").read_text())["not_graspable"] == ["plate"]
    with pytest.raises(ValueError, match="object 'plate': no stable pose on a table holds an annotated grasp"):
        real.make_real_scene(tmp_path / "p.npz", "single", ["mesh-plate"], 0, 1, 0, str(flat_cache))


def test_datasets_resume_and_refuse_another_setting(lemon_cache, tmp_path, monkeypatch):
    monkeypatch.setattr(real, "object_ids", lambda split: ["mesh-lemon"])
    out = tmp_path / "d"
    real.generate(out, "tune", "single", 1, 1, cache=lemon_cache)
    first = (out / "scene_000000.npz").stat().st_mtime_ns
    real.generate(out, "tune", "single", 1, 1, cache=lemon_cache)
    assert (out / "scene_000000.npz").stat().st_mtime_ns == first
    with pytest.raises(ValueError, match="n_views is 1, not 2"):
        real.generate(out, "tune", "single", 1, 2, cache=lemon_cache)


def test_evaluate_real_writes_rows_paired_with_the_baseline(lemon_cache, tmp_path, monkeypatch):
    from grasping import evaluate_real as ER

    monkeypatch.setattr(real, "object_ids", lambda split: ["mesh-lemon"])
    monkeypatch.setattr(real, "object_names", lambda split: ["lemon"])
    gens = ER.make_generators(rows=("antipodal", "network_alone"))
    assert list(gens) == ["network_alone", "antipodal"]
    c = gens["network_alone"].config
    assert c.forward_passes == 1 and not c.refine_widths and not c.cloud_check and c.keep_best == 0
    assert c.top_down_weight == c.reorient_deg == c.level_deg == c.seat_depth == 0.0
    # the network's own input and outputs as the checkpoint runs it: the same regions, statistics and widths
    full = ER.make_generators(rows=("pipeline",))["pipeline"].config
    assert full.forward_passes == 8 and full.refine_widths and full.cloud_check
    for name in ("local_regions", "region_edge", "norm_statistics", "width_quantile", "score_threshold"):
        assert getattr(c, name) == getattr(full, name), name
    res = ER.run("tune", None, tmp_path / "out", views=2, kinds=("single",), data_root=tmp_path / "data",
                 cache=lemon_cache, generators=gens, physics=False)
    rows = res["datasets"]["single"]["rows"]
    assert set(rows) == {"network_alone", "antipodal", "ground_truth"}
    for name in ("network_alone", "antipodal"):
        assert res[name]["n_views"] == 2 and res[name]["clutter"] is None
        assert 0.0 <= res[name]["top1_analytic"] <= 1.0
    assert 0.0 <= res["network_alone"]["p_vs_antipodal"] <= 1.0
    assert res["antipodal"]["p_vs_antipodal"] is None
    assert res["datasets"]["single"]["per_object"]["lemon"]["antipodal"][1] == 2
    written = json.loads((tmp_path / "out" / "tune" / "evaluation_real.json").read_text())
    assert written["network_alone"]["n_views"] == 2
    report = (tmp_path / "out" / "tune" / "report.md").read_text()
    assert "| lemon |" in report and "network_alone" in report
    assert Path(tmp_path / "out" / "tune" / "single" / "success_coverage.png").is_file()


def test_evaluate_real_generators_take_the_network_settings():
    from grasping import evaluate_real as ER

    gens = ER.make_generators(rows=("network_alone", "pipeline"), local_regions=True, width_quantile=0.9)
    assert all(g.config.local_regions and g.config.width_quantile == 0.9 for g in gens.values())
    assert gens["pipeline"].config.forward_passes == 8 and gens["pipeline"].config.cloud_check
    with pytest.raises(ValueError, match=r"rows: unknown row names \['oracle'\]"):
        ER.make_generators(rows=("oracle",))


def test_table_in_tiles_fills_the_frame_of_a_camera_standing_over_it():
    from grasping.data import render

    empty = S.Scene([], np.zeros((0, 4, 4)), np.zeros((0, 4, 4)), np.zeros(0), np.zeros(0), np.zeros((0, 2, 3)),
                    np.zeros(0, int))
    X_WC = render.look_at([-0.5, -0.5, 0.4], [0.0, 0.0, 0.0])
    rng = np.random.default_rng(0)
    whole = S.scene_triangles(empty, table_size=real.REAL_TABLE_SIZE)
    tiled = S.scene_triangles(empty, table_size=real.REAL_TABLE_SIZE, table_tiles=real.REAL_TABLE_TILES)
    assert len(S.render_view(empty, X_WC, rng, triangles=whole)[0]) == 0   # a corner behind the camera
    assert len(S.render_view(empty, X_WC, rng, triangles=tiled)[0]) > 0.75 * 640 * 480
