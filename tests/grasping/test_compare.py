"""Paired comparison of evaluation runs: Wilson intervals, McNemar's exact test, matching of objects."""

import json

import numpy as np
import pytest

from grasping import compare as C


def _run(path, outcomes, generator="contact_graspnet", physics=None, n_gt=None, top10=None):
    """An evaluation folder whose records hold one object per outcome (scene i, view 0)."""
    objects = []
    for i, ok in enumerate(outcomes):
        o = {"scene": i, "view": 0, "object": f"obj-{i}", "n_grasps": 10, "top1_analytic": bool(ok),
             "top10_analytic": float(top10[i]) if top10 is not None else float(ok),
             "top1_physics": None if physics is None else bool(physics[i])}
        if n_gt is not None:
            o["n_gt"] = int(n_gt[i])
        objects.append(o)
    path.mkdir(parents=True, exist_ok=True)
    (path / "records.json").write_text(json.dumps({generator: {"grasps": [], "coverage": [], "objects": objects}}))
    return path


def test_wilson_interval_known_values():
    assert C.wilson(5, 10) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    lo, hi = C.wilson(0, 10)
    assert lo == pytest.approx(0.0, abs=1e-12) and hi == pytest.approx(0.2775, abs=1e-4)
    lo, hi = C.wilson(280, 401)  # the shipped network's 69.8 % over 401 objects
    assert lo == pytest.approx(0.652, abs=1e-3) and hi == pytest.approx(0.741, abs=1e-3)
    with pytest.raises(ValueError, match="n = 0"):
        C.wilson(0, 0)


def test_mcnemar_counts_only_discordant_pairs():
    assert C.mcnemar_p(10, 0) == pytest.approx(2 * 0.5 ** 10)
    assert C.mcnemar_p(3, 3) == 1.0 and C.mcnemar_p(0, 0) == 1.0
    assert C.mcnemar_p(18, 7) == pytest.approx(0.0433, abs=1e-4)
    # 100 objects both succeed on do not change the test
    a = np.array([True] * 100 + [False] * 10)
    b = np.array([True] * 100 + [True] * 10)
    assert C.paired_binary(a, b)["p_value"] == C.mcnemar_p(10, 0)


def test_compare_two_runs(tmp_path):
    # A: 6 of 10; B gains objects 6, 7, 8 and loses object 0 -> 8 of 10
    a_out = [1, 1, 1, 1, 1, 1, 0, 0, 0, 0]
    b_out = [0, 1, 1, 1, 1, 1, 1, 1, 1, 0]
    n_gt = [5, 5, 5, 5, 5, 5, 5, 5, 5, 0]
    top10_a = np.full(10, 0.5)
    top10_b = top10_a + np.linspace(0.0, 0.2, 10)
    ra = _run(tmp_path / "a", a_out, physics=a_out, n_gt=n_gt, top10=top10_a)
    rb = _run(tmp_path / "b", b_out, physics=b_out, n_gt=n_gt, top10=top10_b)
    res = C.compare(C.load_objects(ra, "contact_graspnet"), C.load_objects(rb / "records.json", "contact_graspnet"))
    r = res["all"]["top1_analytic"]
    assert (r["n"], r["a"], r["b"], r["gained"], r["lost"]) == (10, 0.6, 0.8, 3, 1)
    assert r["p_value"] == pytest.approx(0.625)  # 3 vs 1 discordant pairs: no evidence
    assert r["gained_objects"] == [[6, 0, "obj-6"], [7, 0, "obj-7"], [8, 0, "obj-8"]]
    assert r["lost_objects"] == [[0, 0, "obj-0"]]
    assert res["all"]["top1_physics"]["gained"] == 3
    t = res["all"]["top10_analytic"]
    assert t["difference"] == pytest.approx(0.1)
    lo, hi = t["difference_ci"]
    assert lo < 0.1 < hi and lo > 0.0  # every pair improves but one: the interval excludes 0
    g = res["graspable"]["top1_analytic"]  # object 9 (no ground-truth grasp) left out
    assert g["n"] == 9 and g["b"] == pytest.approx(8 / 9)
    md = C.table(res, ("A", "B"))
    assert "| all (10) | top1_analytic | 60.0 % [" in md and "| 3 / 1 | 0.625 |" in md


def test_compare_needs_the_same_objects(tmp_path):
    ra = _run(tmp_path / "a", [1, 0, 1])
    rb = _run(tmp_path / "b", [1, 0])
    with pytest.raises(ValueError, match=r"do not cover the same objects \(3 and 2; only in A: \[\(2, 0, 'obj-2'\)\]"):
        C.compare(C.load_objects(ra, "contact_graspnet"), C.load_objects(rb, "contact_graspnet"))
    other = _run(tmp_path / "c", [1, 0, 1], n_gt=[4, 0, 9])
    again = _run(tmp_path / "d", [1, 0, 1], n_gt=[4, 2, 9])
    with pytest.raises(ValueError, match=r"not the same scenes: 1 of 3 objects .*at most 20%.* \(1, 0, 'obj-1'\): 0 "
                                         r"and 2"):
        C.compare(C.load_objects(other, "contact_graspnet"), C.load_objects(again, "contact_graspnet"))
    with pytest.raises(KeyError, match=r"no generator 'antipodal'; it has \['contact_graspnet'\]"):
        C.load_objects(ra, "antipodal")
    with pytest.raises(FileNotFoundError, match="no such evaluation records"):
        C.load_objects(tmp_path / "missing", "contact_graspnet")


def test_a_dataset_remade_on_another_machine_is_paired(tmp_path, capsys):
    """1 of 10 objects with another ground-truth count (floating-point rounding of another CPU): paired,
    with a note; the object graspable in one run only is left out of the graspable rows."""
    n_gt = [5] * 10
    remade = [0] + [5] * 9
    ra = _run(tmp_path / "a", [1] * 10, physics=[1] * 10, n_gt=n_gt)
    rb = _run(tmp_path / "b", [0] + [1] * 9, physics=[0] + [1] * 9, n_gt=remade)
    res = C.compare(C.load_objects(ra, "contact_graspnet"), C.load_objects(rb, "contact_graspnet"))
    assert res["all"]["top1_physics"]["n"] == 10 and res["all"]["top1_physics"]["lost"] == 1
    assert res["graspable"]["top1_physics"]["n"] == 9 and res["graspable"]["top1_physics"]["lost"] == 0
    assert C.main([str(ra), str(rb), "--json", str(tmp_path / "c.json")]) == 0
    assert "note: 1 of 10 objects have other ground-truth grasp counts" in capsys.readouterr().out
    assert json.loads((tmp_path / "c.json").read_text())["n_gt_differs"] == 1
    rc = _run(tmp_path / "c", [1] * 10, n_gt=[0, 0, 0] + [5] * 7)  # 3 of 10: another dataset
    with pytest.raises(SystemExit, match="3 of 10 objects have other ground-truth grasp counts"):
        C.main([str(ra), str(rc)])


def test_command_line(tmp_path, capsys):
    ra = _run(tmp_path / "a", [1, 1, 0, 0], physics=[1, 0, 0, 0])
    rb = _run(tmp_path / "b", [1, 1, 1, 0])  # made with --no-physics: no physics row
    assert C.main([str(ra), str(rb), "--json", str(tmp_path / "c.json"), "--list"]) == 0
    out = capsys.readouterr().out
    assert "| all (4) | top1_analytic | 50.0 % [" in out and "gained [[2, 0, 'obj-2']]" in out
    res = json.loads((tmp_path / "c.json").read_text())
    assert set(res["all"]) == {"top1_analytic", "top10_analytic"} and "graspable" not in res
    with pytest.raises(SystemExit, match="--against"):
        C.main([str(ra)])
    with pytest.raises(SystemExit, match="one or two"):
        C.main([str(ra), str(rb), str(rb)])
    with pytest.raises(SystemExit, match="no generator 'antipodal'"):
        C.main([str(ra), "--against", "antipodal"])


def test_shipped_records_match_the_model_cards_figures():
    """models/contact_graspnet/evaluation_records.json is the run behind evaluation.json, object by object."""
    root = C.Path(__file__).resolve().parents[2] / "models" / "contact_graspnet"
    figures = json.loads((root / "evaluation.json").read_text())["generators"]
    for gen in ("contact_graspnet", "network_alone", "antipodal", "ground_truth"):
        objects = C.load_objects(root / "evaluation_records.json", gen)
        s = figures[gen]
        assert len(objects) == s["n_objects"] == 395
        for m in ("top1_analytic", "top1_physics", "top10_analytic"):
            assert np.mean([o[m] for o in objects.values()]) == pytest.approx(s[m], abs=1e-12)
        graspable = [o for o in objects.values() if o["n_gt"] > 0]
        assert len(graspable) == s["graspable"]["n_objects"] == 356
        assert np.mean([o["top1_physics"] for o in graspable]) == pytest.approx(s["graspable"]["top1_physics"])
        lo, hi = s["ci95"]["top1_physics"]
        assert (lo, hi) == pytest.approx(C.wilson(sum(o["top1_physics"] for o in objects.values()), 395))
        # held (in the gripper after the pulls) includes firm (and still: moved less than 2 cm)
        assert all(o["top1_physics"] >= o["top1_physics_firm"] for o in objects.values())
        assert np.mean([o["top1_physics_firm"] for o in objects.values()]) == pytest.approx(s["top1_physics_firm"])
    # the ground truth bounds the generators: above both on the physics check
    assert figures["ground_truth"]["top1_physics"] > figures["contact_graspnet"]["top1_physics"] > \
        figures["antipodal"]["top1_physics"]
