import math

import numpy as np
import pytest
import torch

from grasping.contact_graspnet import checkpoint
from grasping import gripper
from grasping.contact_graspnet.inference import (
    CHECK_PENALTY,
    ContactGraspNetGenerator,
    levelled,
    local_region_mask,
    tilted_towards,
)
from grasping.types import GraspSet
from grasping.contact_graspnet.model import ContactGraspNet
from grasping.verify import check_grasps


@pytest.fixture
def net(small_config, randomise_batch_norm):
    model = ContactGraspNet(small_config(head_dropout=0.5))
    randomise_batch_norm(model)
    return model


def _gen(net, **kwargs):
    """A generator whose selection acts on the raw predictions (a random network fails the cloud checks),
    at the network's own depth."""
    return ContactGraspNetGenerator(net, cloud_check=False, **{"seat_depth": 0.0, **kwargs})


def _constant_scores(model, p):
    with torch.no_grad():
        model.score_head.out.weight.zero_()
        model.score_head.out.bias.fill_(math.log(p / (1 - p)))


def test_predict_returns_sorted_grasps_on_input_points(net, scene_cloud):
    gen = _gen(net, score_threshold=0.0, fallback_threshold=0.0)
    g = gen.predict(scene_cloud.points_C, seed=1)
    assert g.frame == "C" and 0 < len(g) <= 150
    assert np.all(np.diff(g.scores) <= 0) and np.all((g.scores >= 0) & (g.scores <= 1))
    d = np.linalg.norm(scene_cloud.points_C[None] - g.contacts[:, None], axis=-1).min(1)
    assert d.max() < 1e-6
    R = g.X[:, :3, :3]
    np.testing.assert_allclose(np.einsum("nji,njk->nik", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-5)
    assert np.all(g.widths <= 0.075 + 1e-7) and np.all(g.segment_ids == -1)


def test_train_mode_model_is_run_in_eval_mode_and_seeds_reproduce(net, scene_cloud):
    net.train()
    gen = _gen(net, score_threshold=0.0, fallback_threshold=0.0)
    a, b = gen.predict(scene_cloud.points_C, seed=3), gen.predict(scene_cloud.points_C, seed=3)
    np.testing.assert_array_equal(a.X, b.X)
    np.testing.assert_array_equal(a.scores, b.scores)
    c = gen.predict(scene_cloud.points_C, seed=4)
    assert not np.array_equal(np.sort(c.contacts, 0), np.sort(a.contacts, 0))


def test_forward_passes_pool_independent_resamplings(net, scene_cloud):
    """P passes run as one batch; pass 0 is the single-pass run (same seed), the others add contacts."""
    one = _gen(net, precision="float32")
    three = _gen(net, precision="float32", forward_passes=3)
    pts = scene_cloud.points_C
    g1, i1, _ = one.run_network(pts, seed=5)
    g3, i3, _ = three.run_network(pts, seed=5)
    m = len(g1)
    assert len(g3) == 3 * m and len(i3) == 3 * m
    np.testing.assert_array_equal(i3[:m], i1)
    np.testing.assert_allclose(g3.X[:m], g1.X, atol=1e-5)
    np.testing.assert_allclose(g3.scores[:m], g1.scores, atol=1e-5)
    np.testing.assert_allclose(g3.contacts, pts[i3], atol=1e-6)  # every contact is its input point
    assert len(np.unique(i3)) > 1.5 * len(np.unique(i1))
    sel = _gen(net, score_threshold=0.0, fallback_threshold=0.0, max_grasps=10 ** 6,
                                   forward_passes=3).predict(pts, seed=5)
    assert len(sel) == 3 * m
    with pytest.raises(ValueError, match="forward_passes"):
        _gen(net, forward_passes=0)
    with pytest.raises(ValueError, match="region_edge"):
        _gen(net, region_edge=[0.6, 0.3])


def test_translating_the_cloud_translates_the_grasps(net, scene_cloud):
    gen = _gen(net, score_threshold=0.0, fallback_threshold=0.0)
    shift = np.array([0.3, -0.2, 0.5])
    a = gen.predict(scene_cloud.points_C, seed=0)
    b = gen.predict(scene_cloud.points_C + shift, seed=0)
    np.testing.assert_allclose(b.contacts, a.contacts + shift, atol=1e-5)
    np.testing.assert_allclose(b.X[:, :3, 3], a.X[:, :3, 3] + shift, atol=1e-5)
    np.testing.assert_allclose(b.X[:, :3, :3], a.X[:, :3, :3], atol=1e-5)


def test_thresholds_fallback_and_farthest_point_selection(net, scene_cloud):
    gen = _gen(net)
    _constant_scores(net, 0.9)
    g = gen.predict(scene_cloud.points_C)
    assert len(g) == 150
    spacing = np.linalg.norm(g.contacts[:, None] - g.contacts[None], axis=-1) + np.eye(150)
    assert spacing.min() > 0.02       # spread over the scene, not clustered
    _constant_scores(net, 0.21)       # below 0.23: the 0.19 fallback applies
    assert len(gen.predict(scene_cloud.points_C)) == 150
    assert len(_gen(net, min_grasps=0).predict(scene_cloud.points_C)) == 0
    _constant_scores(net, 0.18)
    assert len(_gen(net, keep_best=0).predict(scene_cloud.points_C)) == 0   # the paper: nothing below 0.19
    assert len(gen.predict(scene_cloud.points_C)) == 20                     # the default keeps the best 20


def test_segments_assign_grasps_by_contact_point(net, scene_cloud):
    _constant_scores(net, 0.9)
    segs = scene_cloud.segments.copy()
    segs[segs == 0] = -1              # the table is no segment
    g = _gen(net).predict(scene_cloud.points_C, segments=segs)
    assert len(g) > 0 and set(np.unique(g.segment_ids)) <= set(range(1, 6))
    nearest = np.linalg.norm(scene_cloud.points_C[None] - g.contacts[:, None], axis=-1).argmin(1)
    np.testing.assert_array_equal(segs[nearest], g.segment_ids)


def test_refinement_only_widens_and_moves_along_the_closing_axis(net, scene_cloud):
    _constant_scores(net, 0.9)
    with torch.no_grad():  # every width in the 8-16 mm bin: too narrow for most of the scene's objects
        net.width_head.out.weight.zero_()
        net.width_head.out.bias.copy_(torch.arange(10) == 1)
    segs = scene_cloud.segments.copy()
    segs[segs == 0] = -1
    raw = _gen(net, refine_widths=False).predict(scene_cloud.points_C, segments=segs, seed=2)
    wide = _gen(net).predict(scene_cloud.points_C, segments=segs, seed=2)
    np.testing.assert_allclose(raw.contacts, wide.contacts)
    np.testing.assert_allclose(raw.X[:, :3, :3], wide.X[:, :3, :3])
    assert np.all(wide.widths >= raw.widths) and np.any(wide.widths > raw.widths + 0.005)
    assert np.all(wide.widths <= 0.075 + 1e-9)
    move = np.einsum("nij,ni->nj", raw.X[:, :3, :3], wide.X[:, :3, 3] - raw.X[:, :3, 3])  # in G
    np.testing.assert_allclose(move[:, [0, 2]], 0.0, atol=1e-7)
    changed = wide.widths > raw.widths
    assert np.all(np.abs(move[changed, 1]) > 0) and np.all(move[~changed, 1] == 0)


def test_local_regions_run_one_crop_per_segment(net, scene_cloud):
    _constant_scores(net, 0.9)
    segs = scene_cloud.segments.copy()
    segs[segs == 0] = -1
    gen = _gen(net)
    g = gen.predict(scene_cloud.points_C, segments=segs, local_regions=True)
    assert set(np.unique(g.segment_ids)) == {1, 2, 3, 4, 5}
    for s in range(1, 6):
        mine = g.select(g.segment_ids == s)
        assert 0 < len(mine) <= 150
        on = scene_cloud.points_C[segs == s]
        assert np.linalg.norm(on[None] - mine.contacts[:, None], axis=-1).min(1).max() < 1e-6
    with pytest.raises(ValueError, match="local_regions=True needs"):
        gen.predict(scene_cloud.points_C, local_regions=True)


def test_local_region_cube():
    seg = np.array([[0.0, 0, 0], [0.1, 0.02, 0.0]])        # extent 0.1 -> edge 0.3 (lower clip)
    pts = np.array([[0.05, 0.01, 0.0], [0.05 + 0.149, 0, 0], [0.05 + 0.151, 0, 0]])
    assert local_region_mask(pts, seg).tolist() == [True, True, False]
    big = np.array([[0.0, 0, 0], [0.5, 0, 0]])              # extent 0.5 -> edge 0.6 (upper clip)
    assert local_region_mask(np.array([[0.25 + 0.29, 0, 0], [0.25 + 0.31, 0, 0]]), big).tolist() == [True, False]
    # a fixed 0.8 m cube (edge range (0.8, 0.8)) whatever the segment's extent
    assert local_region_mask(pts, seg, (0.8, 0.8)).tolist() == [True, True, True]
    assert local_region_mask(np.array([[0.05 + 0.39, 0, 0], [0.05 + 0.41, 0, 0]]), seg, (0.8, 0.8)).tolist() == [
        True, False]


def test_bad_input(net, scene_cloud):
    gen = _gen(net, score_threshold=0.0, fallback_threshold=0.0)
    with pytest.raises(ValueError, match=r"shape \(N, 3\)"):
        gen.predict(np.zeros((3, 100, 3)))
    with pytest.raises(ValueError, match=r"shape \(N, 3\)"):
        gen.predict(scene_cloud.points_C.T)
    with pytest.raises(ValueError, match="real numbers"):
        gen.predict(np.array([["a", "b", "c"]]))
    with pytest.raises(ValueError, match="segments must have shape"):
        gen.predict(scene_cloud.points_C, segments=np.zeros(5, int))
    with pytest.raises(ValueError, match="integer ids"):
        gen.predict(scene_cloud.points_C, segments=np.zeros(len(scene_cloud.points_C)))
    assert len(gen.predict(np.zeros((0, 3)))) == 0
    assert len(gen.predict(np.full((500, 3), np.nan))) == 0
    assert len(gen.predict(scene_cloud.points_C[:10])) == 0
    noisy = scene_cloud.points_C.copy()
    noisy[::7] = np.inf
    noisy[1::7] = np.nan
    g = gen.predict(noisy, segments=scene_cloud.segments)
    assert len(g) > 0 and np.isfinite(g.X).all() and np.isfinite(g.contacts).all()
    small = gen.predict(scene_cloud.points_C[:300])        # fewer points than the network takes
    assert len(small) > 0 and np.isfinite(small.X).all()
    with pytest.raises(ValueError, match="fallback_threshold"):
        _gen(net, score_threshold=0.1, fallback_threshold=0.2)


def test_generator_from_missing_default_checkpoint(tmp_path, monkeypatch):
    monkeypatch.setattr(checkpoint, "DEFAULT_CHECKPOINT", tmp_path / "contact_graspnet.pt")
    with pytest.raises(FileNotFoundError, match="no trained Contact-GraspNet checkpoint is shipped yet"):
        ContactGraspNetGenerator.from_checkpoint()


def test_cloud_check_ranks_down_the_grasps_the_cloud_rules_out(scene_cloud):
    net = ContactGraspNet.from_checkpoint()  # the shipped network: a random one fails every check
    segs = scene_cloud.segments.copy()
    segs[segs == 0] = -1
    raw = _gen(net, voxel=0.0).predict(scene_cloud.points_C, segments=segs, seed=2)  # widths refined on every point
    checked = ContactGraspNetGenerator(net, seat_depth=0.0, voxel=0.0).predict(  # the check on every point
        scene_cloud.points_C, segments=segs, seed=2)
    gen = ContactGraspNetGenerator(net, seat_depth=0.0)
    r = check_grasps(raw, scene_cloud.points_C, segments=segs, shadow_depth=gen.config.shadow_depth,
                     own_shadow_depth=gen.config.own_shadow_depth)
    assert 0 < r.passed.sum() < len(raw) and (~r.clear).any() and (~r.friction).any()
    seen_only = check_grasps(raw, scene_cloud.points_C)      # the hidden space rules out more grasps
    assert (seen_only.clear & ~r.clear).any() and not (r.clear & ~seen_only.clear).any()
    expected = raw.scores * CHECK_PENALTY ** ((~r.clear).astype(int) + (~r.friction).astype(int))
    order = np.argsort(-expected, kind="stable")
    np.testing.assert_allclose(checked.scores, expected[order])
    np.testing.assert_allclose(checked.X, raw.X[order])
    np.testing.assert_array_equal(checked.segment_ids, raw.segment_ids[order])


def test_top_down_preference_given_the_upward_direction(scene_cloud):
    net = ContactGraspNet.from_checkpoint()
    segs = scene_cloud.segments.copy()
    segs[segs == 0] = -1
    plain = ContactGraspNetGenerator(net, top_down_weight=0.0).predict(scene_cloud.points_C, segs, seed=2)
    up_C = scene_cloud.X_WC[:3, :3].T @ [0.0, 0.0, 1.0]
    for w in (2.0, 5.0):
        gen = ContactGraspNetGenerator(net, top_down_weight=w, reorient_deg=0.0)
        np.testing.assert_allclose(gen.predict(scene_cloud.points_C, segs, seed=2).scores, plain.scores)  # no up
        ranked = gen.predict(scene_cloud.points_C, segs, seed=2, up_C=3.0 * up_C)  # any length
        down = np.clip(-(plain.X[:, :3, 2] @ up_C), 0.0, None)
        assert down.min() < 0.5 and down.max() > 0.95
        expected = plain.scores * (1 + w * down) / (1 + w)
        order = np.argsort(-expected, kind="stable")
        assert (order != np.arange(len(order))).any()                       # the ranking changes
        np.testing.assert_allclose(ranked.scores, expected[order])
        np.testing.assert_allclose(ranked.X, plain.X[order])
    # grasps from above move up the ranking: the score-weighted share of downward approach rises
    top = ContactGraspNetGenerator(net, reorient_deg=0.0).predict(scene_cloud.points_C, segs, seed=2, up_C=up_C)
    assert np.average(-(top.X[:, :3, 2] @ up_C), weights=top.scores) > \
        np.average(-(plain.X[:, :3, 2] @ up_C), weights=plain.scores)
    gen = ContactGraspNetGenerator(net)
    for bad in ([0.0, 0.0, 0.0], [0.0, 1.0], [np.nan, 0.0, 1.0]):
        with pytest.raises(ValueError, match="up_C must be a finite non-zero 3-vector"):
            gen.predict(scene_cloud.points_C, segs, up_C=bad)
    with pytest.raises(ValueError, match="top_down_weight: expected >= 0 and <= 100, got -1.0"):
        ContactGraspNetGenerator(net, top_down_weight=-1.0)


def test_tilted_towards_turns_about_the_closing_axis_through_the_pads():
    side = np.eye(4)
    side[:3, :3] = np.column_stack([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])  # approach +x
    side[:3, 3] = [0.5, 0.0, 0.2]
    upright = np.eye(4)
    upright[:3, :3] = np.column_stack([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])  # closing along z
    g = GraspSet(np.stack([side, upright]), [0.03, 0.04], [0.5, 0.4], np.zeros((2, 3)), [0, 1], "W")
    down = np.array([0.0, 0.0, -1.0])
    for limit, approach in ((np.pi / 2, [0.0, 0.0, -1.0]), (np.radians(30), [np.cos(np.pi / 6), 0.0, -0.5])):
        t = tilted_towards(g, down, limit)
        np.testing.assert_allclose(t.X[0, :3, 2], approach, atol=1e-12)
        np.testing.assert_allclose(t.X[:, :3, 1], g.X[:, :3, 1])                         # same closing axis
        pads = lambda s: s.X[:, :3, 3] + gripper.BASELINE_DEPTH * s.X[:, :3, 2]  # noqa: E731
        np.testing.assert_allclose(pads(t), pads(g), atol=1e-12)                          # same finger line
        np.testing.assert_allclose(np.linalg.det(t.X[:, :3, :3]), 1.0)
        np.testing.assert_allclose(t.X[1], upright)         # closing axis vertical: nothing to turn towards
        assert t.widths.tolist() == g.widths.tolist() and t.scores.tolist() == g.scores.tolist()


def test_reorient_adds_turned_copies(scene_cloud):
    net = ContactGraspNet.from_checkpoint()
    segs = scene_cloud.segments.copy()
    segs[segs == 0] = -1
    up_C = scene_cloud.X_WC[:3, :3].T @ [0.0, 0.0, 1.0]
    plain = ContactGraspNetGenerator(net, cloud_check=False, top_down_weight=0.0, reorient_deg=0.0,
                                     seat_depth=0.0).predict(scene_cloud.points_C, segs, seed=2, up_C=up_C)
    more = ContactGraspNetGenerator(net, cloud_check=False, top_down_weight=0.0, reorient_deg=45.0,
                                    seat_depth=0.0, level_deg=0.0).predict(scene_cloud.points_C, segs, seed=2, up_C=up_C)
    assert len(more) == 2 * len(plain)
    expected = GraspSet.concatenate([plain, tilted_towards(plain, -up_C, np.radians(45))])
    key = lambda s: sorted(map(tuple, np.round(s.X.reshape(len(s), -1), 9)))  # noqa: E731
    assert key(more) == key(expected)
    assert len(ContactGraspNetGenerator(net, reorient_deg=57.0).predict(scene_cloud.points_C, segs, seed=2)) == \
        len(ContactGraspNetGenerator(net).predict(scene_cloud.points_C, segs, seed=2))   # no up_C: no copies
    assert ContactGraspNetGenerator(net).config.reorient_deg == 60.0      # the defaults
    assert ContactGraspNetGenerator(net).config.level_deg == 30.0
    level = ContactGraspNetGenerator(net, cloud_check=False, top_down_weight=0.0, reorient_deg=45.0,
                                     seat_depth=0.0, level_deg=30.0).predict(scene_cloud.points_C, segs,
                                                                                   seed=2, up_C=up_C)
    assert len(level) == 3 * len(plain)
    expected = GraspSet.concatenate([expected, tilted_towards(levelled(plain, up_C, np.radians(30)), -up_C,
                                                              np.radians(45))])
    assert key(level) == key(expected)
    with pytest.raises(ValueError, match=r"level_deg: expected >= 0 and <= 90 deg, got -1.0"):
        ContactGraspNetGenerator(net, level_deg=-1.0)
    with pytest.raises(ValueError, match=r"reorient_deg: expected >= 0 and <= 90 deg, got 120.0"):
        ContactGraspNetGenerator(net, reorient_deg=120.0)


def test_keep_best_gives_an_unsure_segment_its_best_contacts(net, scene_cloud):
    segs = scene_cloud.segments.copy()
    segs[segs == 0] = -1
    _constant_scores(net, 0.9)                                   # every segment passes: nothing changes
    np.testing.assert_array_equal(_gen(net, keep_best=7).predict(scene_cloud.points_C, segs).X,
                                  _gen(net).predict(scene_cloud.points_C, segs).X)
    _constant_scores(net, 0.1)                                   # below both thresholds
    assert len(_gen(net, keep_best=0).predict(scene_cloud.points_C, segs)) == 0
    g = _gen(net, keep_best=7).predict(scene_cloud.points_C, segs)
    every = _gen(net, score_threshold=0.0, fallback_threshold=0.0, max_grasps=10**6).predict(scene_cloud.points_C,
                                                                                            segs)
    ids, counts = np.unique(g.segment_ids, return_counts=True)
    assert ids.tolist() == [1, 2, 3, 4, 5] and 7 in counts
    assert counts.tolist() == [min(7, int((every.segment_ids == s).sum())) for s in ids]
    # the shipped network: those kept are the segment's highest-scoring contacts
    shipped = ContactGraspNet.from_checkpoint()
    every = _gen(shipped, score_threshold=0.0, fallback_threshold=0.0, max_grasps=10**6, refine_widths=False)
    every = every.predict(scene_cloud.points_C, segs, seed=5)
    unsure = _gen(shipped, score_threshold=0.999, fallback_threshold=0.999, keep_best=7, refine_widths=False)
    kept = unsure.predict(scene_cloud.points_C, segs, seed=5)
    for s in range(1, 6):
        np.testing.assert_allclose(np.sort(kept.scores[kept.segment_ids == s])[::-1],
                                   np.sort(every.scores[every.segment_ids == s])[::-1][:7])
    with pytest.raises(ValueError, match="keep_best: expected >= 0 and <= 10000, got -1"):
        _gen(net, keep_best=-1)


def test_seat_depth_slides_grasps_along_their_approach_only(scene_cloud):
    net = ContactGraspNet.from_checkpoint()
    segs = scene_cloud.segments.copy()
    segs[segs == 0] = -1
    plain = ContactGraspNetGenerator(net, cloud_check=False, seat_depth=0.0).predict(scene_cloud.points_C, segs,
                                                                                      seed=2)
    seated = ContactGraspNetGenerator(net, cloud_check=False, seat_depth=0.015).predict(scene_cloud.points_C, segs,
                                                                                        seed=2)
    assert len(seated) == len(plain)
    np.testing.assert_allclose(seated.X[:, :3, :3], plain.X[:, :3, :3])
    np.testing.assert_allclose(seated.widths, plain.widths)
    slide = np.einsum("ni,ni->n", seated.X[:, :3, 3] - plain.X[:, :3, 3], plain.X[:, :3, 2])
    np.testing.assert_allclose(seated.X[:, :3, 3], plain.X[:, :3, 3] + slide[:, None] * plain.X[:, :3, 2], atol=1e-12)
    assert slide.min() >= 0 and slide.max() <= 0.02 + 1e-12 and (slide > 0).sum() > len(plain) // 10
    with pytest.raises(ValueError, match=r"seat_depth: expected >= 0 and <= 0.05 m, got 0.1"):
        ContactGraspNetGenerator(net, seat_depth=0.1)


def test_levelled_turns_the_closing_axis_towards_the_horizontal_about_the_pads():
    from scipy.spatial.transform import Rotation
    up = np.array([0.0, 0.0, 1.0])
    X = np.tile(np.eye(4), (3, 1, 1))
    X[0, :3, :3] = Rotation.from_rotvec([0.3, -0.5, 0.2]).as_matrix()   # closing axis 13.5 deg above level
    X[1, :3, :3] = Rotation.from_rotvec([-0.9, 0.0, 0.4]).as_matrix()
    X[2, :3, :3] = Rotation.from_rotvec([np.pi / 2, 0.0, 0.0]).as_matrix()  # closing axis straight up
    X[:, :3, 3] = [[0.1, 0.2, 0.3], [0.0, -0.1, 0.5], [0.2, 0.0, 0.1]]
    g = GraspSet(X, np.full(3, 0.03), np.array([0.5, 0.4, 0.3]), X[:, :3, 3], np.arange(3), "C")
    elevation = lambda s: np.degrees(np.arcsin(s.X[:, :3, 1] @ up))
    pads = lambda s: s.X[:, :3, 3] + gripper.BASELINE_DEPTH * s.X[:, :3, 2]
    before = elevation(g)
    assert abs(before[0]) > 10 and abs(before[1]) > 10
    full = levelled(g, up, np.pi / 2)
    np.testing.assert_allclose(elevation(full)[:2], 0.0, atol=1e-9)
    np.testing.assert_allclose(full.X[2], X[2])                                   # nothing to level to
    part = levelled(g, up, np.radians(5))
    np.testing.assert_allclose(np.abs(elevation(part)[:2]), np.abs(before[:2]) - 5, atol=1e-9)
    for s in (full, part):
        np.testing.assert_allclose(pads(s), pads(g), atol=1e-12)                   # same pad centres
        np.testing.assert_allclose(np.einsum("nji,njk->nik", s.X[:, :3, :3], s.X[:, :3, :3]),
                                   np.broadcast_to(np.eye(3), (3, 3, 3)), atol=1e-12)
        np.testing.assert_allclose(np.linalg.det(s.X[:, :3, :3]), 1.0)
        assert s.widths.tolist() == g.widths.tolist() and s.scores.tolist() == g.scores.tolist()


def test_view_statistics_normalise_each_region_by_its_first_pass(net, scene_cloud):
    """norm_statistics="view": each region's passes run with the statistics of its first pass, which comes out
    as the network gives that pass alone with its own statistics; running statistics give other scores."""
    pts = scene_cloud.points_C
    regions = [np.flatnonzero(pts[:, 0] < np.median(pts[:, 0])), np.flatnonzero(pts[:, 0] >= np.median(pts[:, 0]))]
    view = _gen(net, precision="float32", forward_passes=4, norm_statistics="view")
    running = _gen(net, precision="float32", forward_passes=4)
    got, idx, region = view.run_network(pts, 0, regions)
    ran, idx_running, _ = running.run_network(pts, 0, regions)
    np.testing.assert_array_equal(idx, idx_running)         # the same draws of points
    m = net.config.set_abstraction[0].n_centroids
    assert len(got) == 4 * m and np.array_equal(region, np.repeat([0, 0, 1, 1], m))
    n = net.config.n_points
    assert min(len(r) for r in regions) >= n
    rng = np.random.default_rng(0)                         # the draws run_network makes for seed 0
    first = [regions[0][rng.choice(len(regions[0]), n, replace=False)]]
    rng.choice(len(regions[0]), n, replace=False)
    first.append(regions[1][rng.choice(len(regions[1]), n, replace=False)])
    for k, chosen in zip((0, 2), first):
        x = torch.from_numpy((pts[chosen] - pts[chosen].mean(0)).astype(np.float32))[None]
        with torch.inference_mode():
            alone = torch.sigmoid(net.eval()(x, statistics="view").score_logits[0]).double().numpy()
        np.testing.assert_allclose(got.scores[k * m:(k + 1) * m], alone, atol=2e-4)
    assert np.abs(got.scores - ran.scores).max() > 1e-3


def test_local_regions_setting_batches_every_region_and_the_call_overrides_it(net, scene_cloud):
    _constant_scores(net, 0.9)
    segs = scene_cloud.segments.copy()
    segs[segs == 0] = -1
    gen = _gen(net, local_regions=True, forward_passes=4)
    g = gen.predict(scene_cloud.points_C, segments=segs)
    assert set(np.unique(g.segment_ids)) == {1, 2, 3, 4, 5}
    regions = [np.flatnonzero(local_region_mask(scene_cloud.points_C, scene_cloud.points_C[segs == s]))
               for s in range(1, 6)]
    grasps, idx, region = gen.run_network(scene_cloud.points_C, 0, regions)
    # 5 regions, ceil(4 / 5) = 1 pass each, every contact from its own region
    assert len(grasps) == 5 * net.config.set_abstraction[0].n_centroids
    for k in range(5):
        assert np.isin(idx[region == k], regions[k]).all()
    whole = gen.predict(scene_cloud.points_C, segments=segs, local_regions=False)
    assert not np.array_equal(np.sort(whole.contacts, 0), np.sort(g.contacts, 0))
    # without targets (every id < 0) the whole cloud is used, as without local regions
    none = np.full(len(segs), -1)
    np.testing.assert_array_equal(gen.predict(scene_cloud.points_C, segments=none).X,
                                  gen.predict(scene_cloud.points_C, segments=none, local_regions=False).X)


def test_voxel_grid_feeds_the_steps_after_the_network(net, scene_cloud):
    _constant_scores(net, 0.9)
    gen = ContactGraspNetGenerator(net, voxel=0.004, seat_depth=0.0)
    plain = ContactGraspNetGenerator(net, seat_depth=0.0)
    a = gen.predict(scene_cloud.points_C, seed=2)
    b = plain.predict(scene_cloud.points_C, seed=2)
    # the network sampled the same points; only the checks' cloud differs
    np.testing.assert_array_equal(np.sort(a.contacts, 0), np.sort(b.contacts, 0))
    for bad in (-0.001, 0.05):
        with pytest.raises(ValueError, match="voxel"):
            ContactGraspNetGenerator(net, voxel=bad)
    for bad in (0.0, 1.0):
        with pytest.raises(ValueError, match="width_quantile"):
            ContactGraspNetGenerator(net, width_quantile=bad)
