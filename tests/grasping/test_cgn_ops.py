import numpy as np
import pytest
import torch

from grasping.contact_graspnet import ops


def _cloud(b=2, n=600, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(b, n, 3, generator=g) * torch.tensor([0.3, 0.2, 0.1])


def _brute_fps(p: np.ndarray, m: int) -> np.ndarray:
    idx, d = [0], np.full(len(p), np.inf)
    for _ in range(m - 1):
        d = np.minimum(d, ((p - p[idx[-1]]) ** 2).sum(1))
        idx.append(int(d.argmax()))
    return np.array(idx)


def _covering_radius(p, idx):
    return np.sqrt(((p[:, None] - p[idx][None]) ** 2).sum(-1).min(1).max())


def test_fps_torch_matches_brute_force():
    pts = _cloud()
    idx = ops.fps_torch(pts, 64)
    for b in range(2):
        np.testing.assert_array_equal(idx[b].numpy(), _brute_fps(pts[b].numpy(), 64))


def test_fps_cpu_is_a_farthest_point_cover():
    pts = _cloud(n=2000)
    idx = ops.farthest_point_sample(pts, 128)
    assert idx.shape == (2, 128) and idx.dtype == torch.long
    for b in range(2):
        p, i = pts[b].numpy(), idx[b].numpy()
        assert len(set(i.tolist())) == 128
        reference = _covering_radius(p, _brute_fps(p, 128))
        assert _covering_radius(p, i) <= 1.1 * reference
    # all points requested -> all points
    assert sorted(ops.farthest_point_sample(pts[:, :50], 50)[0].tolist()) == list(range(50))
    with pytest.raises(ValueError, match="cannot sample"):
        ops.farthest_point_sample(pts[:, :10], 11)


def _brute_ball(p, q, r, k):
    d = np.sqrt(((q[:, None] - p[None]) ** 2).sum(-1))
    out = np.empty((len(q), k), dtype=np.int64)
    for i in range(len(q)):
        order = np.argsort(d[i], kind="stable")
        inside = order[d[i, order] < r][:k]
        first = inside[0] if len(inside) else order[0]
        out[i] = np.concatenate([inside, np.full(k - len(inside), first)])
    return out


@pytest.mark.parametrize("device_impl", ["cpu", "torch"])
def test_ball_query_matches_brute_force(device_impl, monkeypatch):
    if device_impl == "torch":
        monkeypatch.setattr(ops, "knn_cpu", lambda p, q, k, r, workers: ops.knn_torch(p, q, k, r))
    pts = _cloud(n=500)
    queries = torch.cat([ops.gather(pts, torch.arange(0, 500, 25).expand(2, -1)),
                         torch.full((2, 1, 3), 5.0)], dim=1)   # last query far from every point
    radii, ks = (0.02, 0.05, 0.1), (4, 16, 40)
    groups = ops.ball_query(pts, queries, radii, ks)
    for (r, k), idx in zip(zip(radii, ks), groups):
        assert idx.shape == (2, 21, k)
        for b in range(2):
            np.testing.assert_array_equal(idx[b].numpy(), _brute_ball(pts[b].numpy(), queries[b].numpy(), r, k))


def test_knn_handles_k_larger_than_cloud():
    pts = _cloud(b=1, n=5)
    for impl in (ops.knn_cpu, ops.knn_torch):
        dist, idx = impl(pts, pts[:, :2], 8, 1.0)
        assert idx.shape == (1, 2, 8) and (idx[0, :, 5:] == -1).all() and torch.isinf(dist[0, :, 5:]).all()
        assert idx[0, 0, 0] == 0 and dist[0, 0, 0] == 0


def test_gather_and_flat_index():
    values = torch.arange(2 * 4 * 2, dtype=torch.float32).view(2, 4, 2)
    idx = torch.tensor([[[3, 0]], [[1, 1]]])
    out = ops.gather(values, idx)
    assert out.shape == (2, 1, 2, 2)
    torch.testing.assert_close(out[1, 0, 0], values[1, 1])
    torch.testing.assert_close(out[0, 0, 0], values[0, 3])
    assert ops.flat_index(idx, 4)[1, 0, 0] == 5


@pytest.mark.parametrize("use_torch", [False, True])
def test_three_nn_interpolation_matches_brute_force(use_torch, monkeypatch):
    if use_torch:
        monkeypatch.setattr(ops, "knn_cpu", lambda p, q, k, r, workers: ops.knn_torch(p, q, k, r))
    fine, coarse = _cloud(n=100, seed=1), _cloud(n=20, seed=2)
    feats = torch.randn(2, 20, 5, generator=torch.Generator().manual_seed(3))
    idx, weight = ops.three_nn(fine, coarse)
    out = ops.interpolate(feats, idx, weight)
    for b in range(2):
        d2 = ((fine[b, :, None] - coarse[b, None]) ** 2).sum(-1).numpy()
        nn3 = np.argsort(d2, axis=1)[:, :3]
        w = 1 / np.take_along_axis(d2, nn3, 1)
        w /= w.sum(1, keepdims=True)
        expected = (feats[b].numpy()[nn3] * w[..., None]).sum(1)
        np.testing.assert_allclose(out[b].numpy(), expected, rtol=1e-4, atol=1e-5)
    # a coarse level of one point broadcasts its feature
    idx1, w1 = ops.three_nn(fine, coarse[:, :1])
    torch.testing.assert_close(ops.interpolate(feats[:, :1], idx1, w1), feats[:, :1].expand(-1, 100, -1))


def test_bad_shapes_are_value_errors():
    with pytest.raises(ValueError, match=r"\(B, N, 3\)"):
        ops.knn(torch.zeros(10, 3), torch.zeros(1, 2, 3), 2, 1.0)
    with pytest.raises(ValueError, match="batch sizes"):
        ops.knn(torch.zeros(2, 10, 3), torch.zeros(1, 2, 3), 2, 1.0)
    with pytest.raises(ValueError, match="one sample count per radius"):
        ops.ball_query(torch.zeros(1, 10, 3), torch.zeros(1, 2, 3), (0.1,), (2, 3))


def test_knn_on_worker_threads_equals_inline():
    pts, queries = _cloud(b=1, n=3000), _cloud(b=1, n=700, seed=5)
    d1, i1 = ops.knn(pts, queries, 16, 0.05)
    d2, i2 = ops.knn(pts, queries, 16, 0.05, workers=2)
    assert torch.equal(i1, i2) and torch.equal(d1, d2)


def test_parallel_map_keeps_order_and_modes():
    with torch.inference_mode():
        out = ops.parallel_map(lambda x: (x, torch.is_inference_mode_enabled()), list(range(20)), 2)
    assert out == [(x, True) for x in range(20)]
    with ops.cpu_workers() as workers:
        assert torch.get_num_threads() == 1 and workers >= 1
