"""The evaluation script: analytic scene labels, coverage, summary and plots on a tiny held-out dataset."""

import json

import numpy as np
import pytest

from grasping import evaluate as E
from grasping import gripper
from grasping import train as T
from grasping.antipodal import AntipodalGenerator
from grasping.data import scenes as S
from grasping.data.tiny import make_tiny_dataset


@pytest.fixture(scope="module")
def heldout(tmp_path_factory):
    root = tmp_path_factory.mktemp("heldout")
    return make_tiny_dataset(root / "ds", root / "cache", n_objects=12, n_scenes=1, n_views=1, n_store=4096,
                             split="heldout")


def test_scene_labels_agree_with_the_scene_grasps(heldout):
    data = S.load_scene(heldout / "scene_000000.npz")
    scene = S.scene_from_file(data)
    geo = E.SceneGeometry(scene)
    idx = np.random.default_rng(0).choice(len(scene.X_WG), 60, replace=False)
    lab = E.scene_labels(geo, scene.X_WG[idx], scene.widths[idx])
    assert lab["positive"].mean() > 0.9  # the scene's own (analytic, collision-filtered) grasps
    assert np.array_equal(lab["object"][lab["positive"]], scene.grasp_object[idx][lab["positive"]])
    # the same grasps lowered by 30 cm all collide (table or objects)
    low = scene.X_WG[idx].copy()
    low[:, 2, 3] -= 0.3
    assert not E.scene_labels(geo, low, scene.widths[idx])["positive"].any()


def test_scene_labels_check_the_commanded_opening(heldout):
    """A width underestimated by 6 mm puts the fingers inside the object at width + 5 mm; the default
    10 mm margin clears it, and the fully-open retry clears it even without a margin."""
    data = S.load_scene(heldout / "scene_000000.npz")
    scene = S.scene_from_file(data)
    geo = E.SceneGeometry(scene)
    idx = np.random.default_rng(1).choice(len(scene.X_WG), 60, replace=False)
    X, w = scene.X_WG[idx], scene.widths[idx]
    keep = E.scene_labels(geo, X, w, margin=gripper.EXTRA_OPENING, open_wide_retry=False)["positive"] & (w > 0.01)
    assert keep.sum() >= 10
    X, w = X[keep], w[keep] - 0.006
    tight = E.scene_labels(geo, X, w, margin=gripper.EXTRA_OPENING, open_wide_retry=False)
    assert tight["positive"].mean() < 0.2 and np.allclose(tight["opening"], w + 0.005)
    default = E.scene_labels(geo, X, w)
    assert default["positive"].mean() > 0.8
    at_margin = np.isclose(default["opening"], np.minimum(w + 0.01, 0.08))
    # most are clear at the margin, the rest fully open (the tiny scene's objects are mostly small)
    assert np.all(at_margin | (default["opening"] == 0.08)) and at_margin[default["positive"]].mean() > 0.6
    wide = E.scene_labels(geo, X, w, margin=0.0)
    assert wide["positive"].mean() > tight["positive"].mean()
    assert np.all(wide["opening"][wide["positive"]] == 0.08)
    with pytest.raises(ValueError, match="margin"):
        E.scene_labels(geo, X, w, margin=-0.001)


def test_evaluate_cli_writes_summary_and_plots(heldout, tmp_path):
    run = tmp_path / "run"
    cfg = T.load_config(T.REPO / "grasping" / "configs" / "tiny.yaml", {"out": str(run)})
    cfg["data"]["train"] = str(heldout)  # any dataset will do for a checkpoint to load
    cfg["optim"]["iterations"] = 2
    T.train(cfg, progress=False)
    out = tmp_path / "eval"
    assert E.main(["--checkpoint", str(run / "checkpoint_last.pt"), "--data", str(heldout), "--out", str(out),
                   "--no-physics"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    gens = summary["generators"]
    assert set(gens) == {"contact_graspnet", "antipodal"}
    for s in gens.values():
        assert s["n_objects"] >= 1 and 0.0 <= s["top1_analytic"] <= 1.0
        assert all(0.0 <= p["coverage"] <= 1.0 for p in s["curve"])
    assert (out / "success_coverage.png").stat().st_size > 1000 and (out / "precision.png").is_file()
    # each object's count of ground-truth grasps clear of the scene is the scene file's
    scene = S.scene_from_file(S.load_scene(heldout / "scene_000000.npz"))
    objects = json.loads((out / "records.json").read_text())["contact_graspnet"]["objects"]
    for o in objects:
        assert o["n_gt"] == int((scene.grasp_object == scene.object_ids.index(o["object"])).sum())
    assert gens["contact_graspnet"]["graspable"]["n_objects"] == sum(o["n_gt"] > 0 for o in objects)
    for s in gens.values():  # each top-1 rate within its Wilson interval
        lo, hi = s["ci95"]["top1_analytic"]
        assert 0.0 <= lo <= s["top1_analytic"] <= hi <= 1.0 and hi > lo
        assert "top1_physics" not in s["ci95"]  # --no-physics: nothing measured, no interval
        # a perfect ranking of the same proposals is never worse than the generator's own top-1
        best = s["best_of_proposals"]
        assert best["all"]["physics"] is None and best["graspable"]["physics"] is None
        assert s["top1_analytic"] <= best["all"]["analytic"] <= 1.0
    for o in objects:
        assert o["best_analytic"] >= o["top1_analytic"] and o["best_physics"] is None
        assert o["best_analytic"] <= (o["n_grasps"] > 0)
    # the two generators of this run, paired object by object
    from grasping import compare

    assert compare.main([str(out), "--against", "antipodal", "--json", str(tmp_path / "cmp.json")]) == 0
    cmp = json.loads((tmp_path / "cmp.json").read_text())
    row = cmp["all"]["top1_analytic"]
    assert row["n"] == gens["contact_graspnet"]["n_objects"]
    assert row["a"] == pytest.approx(gens["contact_graspnet"]["top1_analytic"])
    assert row["b"] == pytest.approx(gens["antipodal"]["top1_analytic"])
    assert "top1_physics" not in cmp["all"]
    # the network alone beside it: one pass of the same network, scored without the open-wide retry
    alone = tmp_path / "alone"
    assert E.main(["--checkpoint", str(run / "checkpoint_last.pt"), "--data", str(heldout), "--out", str(alone),
                   "--no-physics", "--network-alone", "--no-baseline"]) == 0
    summary = json.loads((alone / "summary.json").read_text())
    assert set(summary["generators"]) == {"contact_graspnet", "network_alone"}
    assert summary["open_wide_retry"] == {"contact_graspnet": True, "network_alone": False, "ground_truth": True}
    assert summary["generators"]["network_alone"]["n_objects"] == gens["contact_graspnet"]["n_objects"]
    records = json.loads((alone / "records.json").read_text())
    assert records["contact_graspnet"]["objects"] == objects   # the pipeline row is unchanged by it


def test_worker_processes_give_the_records_of_one_process(heldout, tmp_path):
    """Scenes evaluated two at a time in spawned workers: the same records, merged in scene order."""
    data = tmp_path / "two"
    S.generate_dataset(data, split="heldout", n_objects=12, n_scenes=2, n_views=1, cache=heldout.parent / "cache",
                       executor="serial", workers=1, n_store=4096)
    cfg = T.load_config(T.REPO / "grasping" / "configs" / "tiny.yaml", {"out": str(tmp_path / "run")})
    cfg["data"]["train"] = str(heldout)
    cfg["optim"]["iterations"] = 2
    T.train(cfg, progress=False)
    gens = E.load_generators(str(tmp_path / "run" / "checkpoint_last.pt"), baseline=False)
    kwargs = {"physics": False, "progress": False, "cache": heldout.parent / "cache"}
    one = E.evaluate(gens, data, **kwargs)
    two = E.evaluate(gens, data, executor="local", workers=2, **kwargs)
    assert set(two) == {"contact_graspnet"}
    assert {o["scene"] for o in one["contact_graspnet"]["objects"]} == {0, 1}
    assert json.dumps(_without_timings(two), sort_keys=True) == json.dumps(_without_timings(one), sort_keys=True)
    with pytest.raises(SystemExit, match="--workers must be >= 1, got 0"):
        E.main(["--data", str(data), "--out", str(tmp_path / "e"), "--workers", "0"])


def test_ground_truth_row_is_the_ceiling_of_the_scenes(heldout):
    """The scenes' own ground-truth grasps, checked as a generator's: mostly analytic positives (clear of
    the scene by construction), at most 10 per object, none for an object without any; physics-checked;
    the same draw again; refused as a generator's name."""
    kwargs = {"progress": False, "cache": heldout.parent / "cache", "ground_truth": True}
    records = E.evaluate({}, heldout, **kwargs)
    rows = records[E.GROUND_TRUTH]["objects"]
    assert len(rows) >= 3
    for o in rows:
        assert o["n_grasps"] == min(10, o["n_gt"])
        assert o["best_analytic"] >= o["top1_analytic"]
        if o["n_gt"] == 0:
            assert not o["top1_physics"] and not o["best_physics"] and o["top10_analytic"] == 0.0
    graspable = [o for o in rows if o["n_gt"] > 0]
    assert np.mean([o["top1_analytic"] for o in graspable]) > 0.8
    assert len(graspable) >= 2 and any(o["top1_physics"] for o in graspable)
    assert all(isinstance(o["top1_physics"], bool) for o in rows)
    s = E.summarize(records)[E.GROUND_TRUTH]
    assert s["curve"] == [] and s["coverage_all"] is None
    again = E.evaluate({}, heldout, physics=False, **kwargs)
    assert [o["top1_analytic"] for o in again[E.GROUND_TRUTH]["objects"]] == [o["top1_analytic"] for o in rows]
    with pytest.raises(ValueError, match="ground_truth"):
        E.evaluate({E.GROUND_TRUTH: None}, heldout, **kwargs)


def test_refuses_training_data(tmp_path):
    (tmp_path / "dataset.json").write_text(json.dumps({"split": "train"}))
    with pytest.raises(SystemExit):
        E.main(["--data", str(tmp_path), "--out", str(tmp_path / "o")])


def test_curve_points_need_enough_grasps():
    """The best-scored grasp alone (a failure here) is not a point of the curve; 40 grasps make 2 points."""
    scores = np.linspace(1.0, 0.0, 40)
    grasps = [{"scene": 0, "view": 0, "score": float(s), "segment": 0, "positive": i > 0} for i, s in enumerate(scores)]
    rec = {"g": {"grasps": grasps, "objects": [{"top1_analytic": False, "top10_analytic": 0.9, "top1_physics": None,
                                               "n_grasps": 40, "n_gt": 4}],
                 "coverage": [{"scores": scores.tolist(), "gt_near": [0, 5, 39, -1], "n_gt": 4, "seconds": 0.1}]}}
    curve = E.summarize(rec)["g"]["curve"]
    assert all(p["success"] > 0.9 for p in curve)          # never the lone failing top grasp
    assert curve[-1]["coverage"] == 0.75 and curve[-1]["success"] == 39 / 40


def test_graspable_precision_leaves_out_objects_without_a_ground_truth_grasp():
    """Three visible objects; the one with no ground-truth grasp clear of its scene fails its top-1 and is
    left out of the graspable figures only."""
    objects = [{"top1_analytic": True, "top10_analytic": 0.8, "top1_physics": True, "n_grasps": 30, "n_gt": 120},
               {"top1_analytic": False, "top10_analytic": 0.4, "top1_physics": True, "n_grasps": 20, "n_gt": 3},
               {"top1_analytic": False, "top10_analytic": 0.0, "top1_physics": False, "n_grasps": 40, "n_gt": 0}]
    grasps = [{"scene": 0, "view": 0, "score": 0.5, "segment": 0, "positive": True}]
    rec = {"g": {"grasps": grasps, "objects": objects,
                 "coverage": [{"scores": [0.5], "gt_near": [0], "n_gt": 1, "seconds": 0.1}]}}
    s = E.summarize(rec)["g"]
    assert s["top1_analytic"] == pytest.approx(1 / 3) and s["top1_physics"] == pytest.approx(2 / 3)
    g = s["graspable"]
    assert g["n_objects"] == 2
    assert g["top1_analytic"] == 0.5 and g["top1_physics"] == 1.0 and g["top10_analytic"] == pytest.approx(0.6)
    # records written before best_of_proposals existed: no figure rather than a wrong one
    assert s["best_of_proposals"] == {"all": {"analytic": None, "physics": None},
                                      "graspable": {"analytic": None, "physics": None}}


def test_best_of_proposals_is_the_rate_a_perfect_ranking_reaches():
    """Four objects: top-1 right; top-1 wrong with a held positive further down; a positive that the
    physics check drops; no positive at all."""
    rows = [(True, True, True, True, 200), (False, False, True, True, 40), (False, False, True, False, 0),
            (False, False, False, False, 9)]
    objects = [{"top1_analytic": a, "top10_analytic": float(a), "top1_physics": p, "best_analytic": ba,
                "best_physics": bp, "n_grasps": 10, "n_gt": n} for a, p, ba, bp, n in rows]
    grasps = [{"scene": 0, "view": 0, "score": 0.5, "segment": 0, "positive": True}]
    rec = {"g": {"grasps": grasps, "objects": objects,
                 "coverage": [{"scores": [0.5], "gt_near": [0], "n_gt": 1, "seconds": 0.1}]}}
    s = E.summarize(rec)["g"]
    assert s["top1_physics"] == 0.25
    assert s["best_of_proposals"]["all"] == {"analytic": 0.75, "physics": 0.5}
    assert s["best_of_proposals"]["graspable"] == {"analytic": pytest.approx(2 / 3), "physics": pytest.approx(2 / 3)}


class _CountingAntipodal(AntipodalGenerator):
    """The baseline, counting its predict calls (one per view)."""

    calls = 0

    def predict(self, *args, **kwargs):
        type(self).calls += 1
        return super().predict(*args, **kwargs)


def _without_timings(records: dict) -> dict:
    for rec in records.values():
        for row in rec["coverage"]:
            assert row.pop("seconds") >= 0.0
    return records


def test_a_journal_resumes_a_run_where_it_stopped(heldout, tmp_path):
    """Each scene's records reach the journal as it finishes; a rerun reads them back, evaluates only the scenes
    missing (a torn last line among them), and gives the records of an uninterrupted run."""
    data = tmp_path / "three"
    S.generate_dataset(data, split="heldout", n_objects=12, n_scenes=3, n_views=1, cache=heldout.parent / "cache",
                       executor="serial", workers=1, n_store=4096)
    journal = tmp_path / "out" / "scenes.jsonl"
    kwargs = {"physics": False, "progress": False, "cache": heldout.parent / "cache", "journal": journal}
    full = E.evaluate({"antipodal": _CountingAntipodal()}, data, **kwargs)
    lines = journal.read_text().splitlines()
    assert len(lines) == 4 and json.loads(lines[0])["run"]["scenes"] == ["scene_000000.npz", "scene_000001.npz",
                                                                         "scene_000002.npz"]
    journal.write_text("\n".join(lines[:3]) + "\n" + lines[3][:40])  # killed while writing the third scene
    _CountingAntipodal.calls = 0
    resumed = E.evaluate({"antipodal": _CountingAntipodal()}, data, **kwargs)
    assert _CountingAntipodal.calls == 1
    assert len(journal.read_text().splitlines()) == 4
    assert json.dumps(_without_timings(resumed), sort_keys=True) == json.dumps(_without_timings(full), sort_keys=True)
    with pytest.raises(ValueError, match=r"scenes.jsonl: a journal of another run \(it differs in seed\)"):
        E.evaluate({"antipodal": _CountingAntipodal()}, data, seed=1, **kwargs)
    with pytest.raises(ValueError, match=r"differs in generators"):
        E.evaluate({"antipodal": _CountingAntipodal(max_grasps=10)}, data, **kwargs)
