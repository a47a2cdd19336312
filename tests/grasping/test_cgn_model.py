import dataclasses

import pytest
import torch

from grasping.contact_graspnet.model import (
    Blocks,
    ContactGraspNet,
    ContactGraspNetConfig,
    GroupedMLP,
    SetAbstractionConfig,
)


def _shapes(module):
    return [tuple(layer.weight.shape) for layer in module.linears]


def test_default_config_is_the_paper_network():
    cfg = ContactGraspNetConfig()
    assert cfg.n_points == 20000
    assert [lvl.n_centroids for lvl in cfg.set_abstraction] == [2048, 512, 128]
    assert [lvl.radii for lvl in cfg.set_abstraction] == [(0.02, 0.04, 0.08), (0.04, 0.08, 0.16), (0.08, 0.16, 0.32)]
    assert [lvl.n_samples for lvl in cfg.set_abstraction] == [(32, 64, 128), (64, 64, 128), (64, 64, 128)]
    net = ContactGraspNet(cfg)
    sa1, sa2, sa3 = net.set_abstraction
    assert [_shapes(m) for m in sa1] == [[(32, 3), (32, 32), (64, 32)], [(64, 3), (64, 64), (128, 64)],
                                         [(64, 3), (96, 64), (128, 96)]]
    assert [_shapes(m) for m in sa2] == [[(64, 323), (64, 64), (128, 64)], [(128, 323), (128, 128), (256, 128)],
                                         [(128, 323), (128, 128), (256, 128)]]
    assert [_shapes(m)[0] for m in sa3] == [(64, 643), (128, 643), (128, 643)]
    assert _shapes(net.global_abstraction) == [(256, 643), (512, 256), (1024, 512)]
    assert [_shapes(m) for m in net.feature_propagation] == [
        [(256, 640 + 1024), (256, 256)], [(256, 640 + 256), (128, 256)], [(128, 320 + 128), (128, 128), (128, 128)]]
    for head, c_out in ((net.score_head, 1), (net.z1_head, 3), (net.z2_head, 3), (net.width_head, 10)):
        assert _shapes(head.hidden) == [(128, 128)] and tuple(head.out.weight.shape) == (c_out, 128)
        assert head.dropout.p == cfg.head_dropout and isinstance(head.hidden.norms[0], torch.nn.BatchNorm1d)


def test_paper_config_output_shapes():
    net = ContactGraspNet().eval()
    pts = torch.rand(1, 20000, 3) * torch.tensor([0.6, 0.5, 0.3])
    with torch.no_grad():
        out = net(pts)
    assert out.points.shape == (1, 2048, 3) and out.indices.shape == (1, 2048)
    assert out.score_logits.shape == (1, 2048) and out.z1.shape == out.z2.shape == (1, 2048, 3)
    assert out.width_logits.shape == (1, 2048, 10)
    torch.testing.assert_close(out.points[0], pts[0, out.indices[0]])
    assert len(set(out.indices[0].tolist())) == 2048


def test_fused_inference_equals_the_training_path_in_eval_mode(small_config, randomise_batch_norm):
    net = ContactGraspNet(small_config())
    randomise_batch_norm(net)
    net.eval()
    pts = torch.rand(2, 1024, 3) * 0.3
    geometry = net.group(net.sample(pts))
    threads = torch.get_num_threads()
    torch.set_num_threads(2)           # the fused path then runs its blocks on two worker threads
    try:
        with torch.inference_mode():
            fused = net.encode(geometry)
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(threads)
    with torch.no_grad():
        inline = net.encode(geometry)
        reference = net.encode(geometry, fused=False)
    torch.testing.assert_close(fused, reference, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(inline, fused, rtol=0, atol=0)
    assert fused.abs().max() > 0.01


def test_grouped_mlp_single_layer_fused_path(randomise_batch_norm):
    mlp = GroupedMLP(4, (8,))
    randomise_batch_norm(mlp)
    mlp.eval()
    xyz, feats = torch.rand(1, 30, 3), torch.randn(1, 30, 4)
    idx = torch.randint(0, 30, (1, 5, 6))
    centroids = xyz[:, :5]
    with torch.no_grad():
        reference = mlp(xyz, feats, centroids, idx)
        for blocks in (Blocks(rows=7), Blocks(rows=7, workers=2), Blocks(rows=1000)):
            torch.testing.assert_close(mlp(xyz, feats, centroids, idx, blocks), reference, rtol=1e-5, atol=1e-6)


def test_batched_forward_treats_clouds_independently(small_config, randomise_batch_norm):
    net = ContactGraspNet(small_config()).eval()
    randomise_batch_norm(net)
    pts = torch.rand(2, 1024, 3) * 0.3
    with torch.no_grad():
        both = net(pts)
        second = net(pts[1:])
    torch.testing.assert_close(both.score_logits[1:], second.score_logits, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(both.z2[1:], second.z2, rtol=1e-4, atol=1e-5)


def test_view_statistics_are_what_one_cloud_per_batch_training_normalises_with(small_config, randomise_batch_norm):
    """statistics="view" in eval mode: each cloud through batch norm with its own statistics (the training
    path of a batch of one, without dropout), the running statistics untouched, each cloud of a batch alone."""
    net = ContactGraspNet(small_config(head_dropout=0.5))
    randomise_batch_norm(net)
    before = {k: v.clone() for k, v in net.state_dict().items()}
    pts = torch.rand(2, 1024, 3) * 0.3
    net.train()
    for m in net.modules():
        if isinstance(m, torch.nn.Dropout):
            m.eval()
    with torch.no_grad():
        trained = [net(pts[i:i + 1]) for i in range(2)]
    net.load_state_dict(before)  # training mode moved the running statistics
    net.eval()
    with torch.inference_mode():
        view = net(pts, statistics="view")
        running = net(pts)
    for i in range(2):
        torch.testing.assert_close(view.score_logits[i:i + 1], trained[i].score_logits, rtol=1e-4, atol=1e-5)
        torch.testing.assert_close(view.z1[i:i + 1], trained[i].z1, rtol=1e-4, atol=1e-5)
        torch.testing.assert_close(view.width_logits[i:i + 1], trained[i].width_logits, rtol=1e-4, atol=1e-5)
    assert (view.score_logits - running.score_logits).abs().max() > 0.01   # the statistics do differ
    for k, v in net.state_dict().items():
        torch.testing.assert_close(v, before[k], rtol=0, atol=0)
    assert not net.training and all(not m.training for m in net.modules())
    with pytest.raises(ValueError, match="statistics: expected one of running, view, first, got 'batch'"):
        net(pts, statistics="batch")


def test_first_statistics_normalise_the_batch_by_the_first_cloud(small_config, randomise_batch_norm):
    """statistics="first": the first cloud comes out as with its own ("view") statistics, every other cloud
    with those same statistics on the fused path; the running statistics come back, also after an error."""
    net = ContactGraspNet(small_config())
    randomise_batch_norm(net)
    net.eval()
    before = {k: v.clone() for k, v in net.state_dict().items()}
    a, b = torch.rand(1, 1024, 3) * 0.3, torch.rand(1, 1024, 3) * 0.2
    with torch.inference_mode():
        first = net(torch.cat([a, b]), statistics="first")
        view = net(torch.cat([a, b]), statistics="view")
        twice = net(torch.cat([a, a]), statistics="first")
        with net.statistics_of(a):
            b_unfused = net.predict_heads(*(lambda g: (g, net.encode(g, fused=False)))(net.group(net.sample(b))))
    for out in (first, twice):
        torch.testing.assert_close(out.score_logits[:1], view.score_logits[:1], rtol=1e-3, atol=2e-4)
        torch.testing.assert_close(out.z2[:1], view.z2[:1], rtol=1e-3, atol=2e-4)
    torch.testing.assert_close(twice.width_logits[1:], view.width_logits[:1], rtol=1e-3, atol=2e-4)
    torch.testing.assert_close(first.score_logits[1:], b_unfused.score_logits, rtol=1e-3, atol=2e-4)
    assert (first.score_logits[1:] - view.score_logits[1:]).abs().max() > 1e-3   # b's own statistics differ
    with pytest.raises(RuntimeError, match="inside"):
        with net.statistics_of(a):
            raise RuntimeError("inside")
    for k, v in net.state_dict().items():
        torch.testing.assert_close(v, before[k], rtol=0, atol=0)
    with pytest.raises(ValueError, match=r"statistics_of: expected one cloud \(1, N, 3\), got \(2, 1024, 3\)"):
        with net.statistics_of(torch.cat([a, a])):
            pass


def test_training_mode_backpropagates_to_all_parameters(small_config):
    net = ContactGraspNet(small_config(head_dropout=0.3)).train()
    out = net(torch.rand(2, 1024, 3) * 0.3)
    (out.score_logits.sum() + out.z1.sum() + out.z2.sum() + out.width_logits.sum()).backward()
    for name, p in net.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name


def test_bad_points_raise(small_config):
    net = ContactGraspNet(small_config())
    with pytest.raises(ValueError, match=r"\(B, N, 3\)"):
        net(torch.zeros(1024, 3))
    with pytest.raises(ValueError, match="at least 256 points"):
        net(torch.zeros(1, 100, 3))


def test_config_validation_and_round_trip(small_config):
    cfg = small_config()
    assert ContactGraspNetConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match="unexpected keys"):
        ContactGraspNetConfig.from_dict({**cfg.to_dict(), "depth": 3})
    with pytest.raises(ValueError, match="n_centroids"):
        ContactGraspNetConfig(n_points=100)
    with pytest.raises(ValueError, match="fp_mlps"):
        dataclasses.replace(cfg, fp_mlps=((64,),))
    with pytest.raises(ValueError, match="as many radii"):
        SA = SetAbstractionConfig(16, (0.1, 0.2), (8,), ((8,),))
        dataclasses.replace(cfg, set_abstraction=(SA,), fp_mlps=((8,),))


def test_bfloat16_blocks_stay_close_to_float32(small_config, randomise_batch_norm):
    net = ContactGraspNet(small_config())
    randomise_batch_norm(net)
    net.eval()
    pts = torch.rand(1, 1024, 3) * 0.3
    with torch.no_grad():
        a = net(pts)
        b = net(pts, block_dtype=torch.bfloat16)
    assert b.score_logits.dtype == torch.float32
    torch.testing.assert_close(b.score_logits, a.score_logits, rtol=0.05, atol=0.02)
    torch.testing.assert_close(b.z1, a.z1, rtol=0.05, atol=0.02)
