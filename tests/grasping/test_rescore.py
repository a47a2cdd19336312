"""The learned grasp re-scorer: crops in the gripper frame, strict checkpoints, training, the generator step."""

import numpy as np
import pytest
import torch

from grasping import rescore as R
from grasping import rescore_train as RT
from grasping.contact_graspnet.inference import ContactGraspNetGenerator
from grasping.contact_graspnet.model import ContactGraspNet
from grasping.types import GraspSet


def _grasp(X, width=0.04, score=0.5, segment=0) -> GraspSet:
    X = np.asarray(X, float)[None]
    return GraspSet(X, np.array([width]), np.array([score]), X[:, :3, 3], np.array([segment]), "C")


def test_crops_are_the_points_inside_the_hand_box_in_the_gripper_frame():
    """A hand turned 90 deg about x at (0.3, 0, 0.5): a point 10 cm along its approach and 2 cm along its
    closing axis lands at (0, 0.2, 1.0) dm; a point past the fingertips and one beside the hand do not."""
    X = np.eye(4)
    X[:3, :3] = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]  # G's y = C's z, G's z = C's -y
    X[:3, 3] = [0.3, 0.0, 0.5]
    inside = X[:3, 3] + 0.10 * X[:3, 2] + 0.02 * X[:3, 1]
    past = X[:3, 3] + 0.20 * X[:3, 2]
    beside = X[:3, 3] + 0.10 * X[:3, 2] + 0.07 * X[:3, 0]
    points = np.stack([inside, past, beside])
    up = np.array([0.0, 1.0, 0.0])  # the approach points straight down
    crops, scalars = R.grasp_features(points, np.array([0, 0, 0]), _grasp(X, width=0.03, score=0.4), up,
                                      crop_points=8)
    assert crops.shape == (1, 8, 4) and scalars.shape == (1, R.N_SCALARS)
    np.testing.assert_allclose(crops[0, :, :3], np.tile([0.0, 0.2, 1.0], (8, 1)), atol=1e-6)
    assert np.all(crops[0, :, 3] == 1.0)  # on the grasp's own segment
    np.testing.assert_allclose(scalars[0], [0.4, 0.3, -1.0, np.log(2.0) / 5], rtol=1e-6)
    other, _ = R.grasp_features(points, np.array([3, 0, 0]), _grasp(X), up, crop_points=8)
    assert np.all(other[0, :, 3] == 0.0)
    empty, s = R.grasp_features(points[1:], None, _grasp(X), None, crop_points=8)
    assert not empty.any() and s[0, 2] == 0.0 and s[0, 3] == 0.0


def test_checkpoints_round_trip_and_load_strictly(tmp_path):
    model = R.GraspRescorer(R.RescorerConfig(point_widths=(8, 16), head_widths=(8,), score_weight=0.25))
    path = model.save(tmp_path / "r.pt", {"note": "test"})
    back = R.GraspRescorer.from_checkpoint(path)
    crops = np.random.default_rng(0).normal(size=(5, 128, 4)).astype(np.float32)
    scalars = np.random.default_rng(1).normal(size=(5, 4)).astype(np.float32)
    np.testing.assert_array_equal(model.logits(crops, scalars), back.logits(crops, scalars))
    assert back.config.score_weight == 0.25 and back.metadata == {"note": "test"}
    data = torch.load(path, weights_only=True)
    data["state_dict"]["head.0.weight"] = torch.zeros(3, 3)
    torch.save(data, tmp_path / "bad.pt")
    with pytest.raises(ValueError, match="bad.pt.*do not match"):
        R.GraspRescorer.from_checkpoint(tmp_path / "bad.pt")
    data = torch.load(path, weights_only=True)
    data["config"]["extra"] = 1
    torch.save(data, tmp_path / "cfg.pt")
    with pytest.raises(ValueError, match="cfg.pt.*extra"):
        R.GraspRescorer.from_checkpoint(tmp_path / "cfg.pt")
    torch.save({"weights": 1}, tmp_path / "foreign.pt")
    with pytest.raises(ValueError, match="not a grasp re-scorer"):
        R.GraspRescorer.from_checkpoint(tmp_path / "foreign.pt")
    with pytest.raises(FileNotFoundError, match="missing.pt"):
        R.GraspRescorer.from_checkpoint(tmp_path / "missing.pt")
    for bad in ({"crop_points": 0}, {"point_widths": ()}, {"head_widths": (0,)}, {"score_weight": -1.0}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            R.RescorerConfig(**bad)


def _synthetic(n_groups, rng):
    """Groups of 8 grasps whose label is 'a point of the crop lies between the pads' (|y| < 0.3 dm at
    z ~ 1 dm) and whose generator score is noise."""
    n = n_groups * 8
    pts = np.zeros((n, 32, 4), np.float32)
    pts[..., :3] = rng.uniform(-1, 1, size=(n, 32, 3)) * [0.5, 0.8, 0.0] + [0, 0, 0.5]
    y = rng.random(n) < 0.4
    pts[y, :4, :3] = [0.0, 0.1, 1.0]
    scal = np.stack([rng.random(n), np.full(n, 0.4), np.full(n, -1.0), np.full(n, 0.5)], 1).astype(np.float32)
    groups = np.arange(n) // 8
    return {"pts": pts, "scal": scal, "y": y, "seg": groups % 10, "view": np.zeros(n, int),
            "n_gt": np.ones(n, int), "scene": groups // 10}


def test_training_learns_what_the_score_does_not_know():
    rng = np.random.default_rng(0)
    data, val = _synthetic(300, rng), _synthetic(60, rng)
    lines = []
    model = RT.train_rescorer(data, epochs=6, batch=32, val=val, log=lines.append,
                             config=R.RescorerConfig(crop_points=32, point_widths=(16, 32), head_widths=(16,),
                                                     score_weight=0.0))
    before = RT.top1_precision(val, val["scal"][:, 0])
    after = RT.top1_precision(val, model.combine(val["scal"][:, 0].astype(float),
                                                model.logits(val["pts"], val["scal"])))
    assert before < 0.85 and after > 0.95
    assert len(lines) == 2 + 6 and "val top-1" in lines[-1]


def test_top1_precision_takes_the_best_scored_example_of_each_group():
    d = {"scene": np.array([0, 0, 0, 1, 1]), "view": np.zeros(5, int), "seg": np.array([0, 0, 1, 0, 0]),
         "y": np.array([False, True, True, True, False])}
    assert RT.top1_precision(d, np.array([0.9, 0.1, 0.5, 0.2, 0.3])) == pytest.approx(1 / 3)
    assert RT.top1_precision(d, np.array([0.1, 0.9, 0.5, 0.3, 0.2])) == 1.0


def test_the_generator_applies_the_rescorer_last(small_config, scene_cloud):
    net = ContactGraspNet(small_config())
    rescorer = R.GraspRescorer(R.RescorerConfig(crop_points=16, point_widths=(8,), head_widths=(8,)))
    with torch.no_grad():  # pooled point features 0: the logit depends on the scalars, not on which points
        rescorer.point[-1].weight.zero_()  # a crop happens to draw (the draws follow the grasps' order)
        rescorer.point[-1].bias.zero_()
    segs = scene_cloud.segments
    kwargs = {"cloud_check": False, "seat_depth": 0.0, "reorient_deg": 0.0}
    plain = ContactGraspNetGenerator(net, **kwargs).predict(scene_cloud.points_C, segs, seed=3)
    new = ContactGraspNetGenerator(net, rescorer=rescorer, **kwargs).predict(scene_cloud.points_C, segs, seed=3)
    assert len(plain) == len(new) > 0 and np.all(np.diff(new.scores) <= 0)
    crops, scalars = R.grasp_features(scene_cloud.points_C, segs, plain, None, crop_points=16)
    expected = np.sort(rescorer.combine(plain.scores, rescorer.logits(crops, scalars)))[::-1]
    np.testing.assert_allclose(new.scores, expected, rtol=1e-5)
    with pytest.raises(ValueError, match="rescorer"):
        ContactGraspNetGenerator(net, rescorer="models/contact_graspnet/rescorer.pt")


def test_data_command_writes_labelled_crops_and_resumes(tmp_path, small_config):
    from grasping.contact_graspnet.checkpoint import save_checkpoint
    from grasping.data.tiny import make_tiny_dataset

    ds = make_tiny_dataset(tmp_path / "ds", tmp_path / "cache", n_objects=6, n_scenes=1, n_views=1, n_store=4096)
    ck = save_checkpoint(ContactGraspNet(small_config()), tmp_path / "net.pt")
    n = RT.make_data(ds, tmp_path / "rs", passes=1, checkpoint=str(ck), executor="serial", cache=tmp_path / "cache",
                    progress=False)
    d = RT.load_data(tmp_path / "rs")
    assert n == len(d["y"]) > 0 and d["pts"].shape == (n, 128, 4) and d["scal"].shape == (n, R.N_SCALARS)
    assert d["y"].dtype == bool and set(np.unique(d["scene"])) == {0}
    assert RT.make_data(ds, tmp_path / "rs", passes=1, checkpoint=str(ck), executor="serial",
                       cache=tmp_path / "cache", progress=False) == 0  # already written: resumed, nothing redone
    # a view without any grasp (no finite point) still gets its file, so that a resumed run skips it
    blind = tmp_path / "blind"
    blind.mkdir()
    for f in ds.glob("scene_*.npz"):
        arrays = dict(np.load(f))
        arrays["points"] = np.full_like(arrays["points"], np.nan)
        np.savez(blind / f.name, **arrays)
    assert RT.make_data(blind, tmp_path / "rs_blind", passes=1, checkpoint=str(ck), executor="serial",
                       cache=tmp_path / "cache", progress=False) == 0
    empty = RT.load_data(tmp_path / "rs_blind")
    assert len(empty["y"]) == 0 and empty["scal"].shape == (0, R.N_SCALARS)
    (written,) = (tmp_path / "rs_blind").iterdir()
    stamp = written.stat().st_mtime_ns
    RT.make_data(blind, tmp_path / "rs_blind", passes=1, checkpoint=str(ck), executor="serial",
                cache=tmp_path / "cache", progress=False)
    assert written.stat().st_mtime_ns == stamp  # skipped, not redone
