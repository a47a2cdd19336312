"""Point-set operations of PointNet++: farthest point sampling, ball query, grouping, three-NN interpolation.

Points are (B, N, 3) float tensors in metres in any one frame; indices are int64 tensors. CPU tensors use
compiled libraries (``fpsample``, ``scipy.spatial.cKDTree``); other devices (CUDA) use the torch
implementations, which also run on the CPU and are tested against brute force there. CPU work is spread
over single-threaded worker threads (:func:`cpu_workers`, :func:`parallel_map`) rather than OpenMP teams.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from typing import Any

import fpsample
import numpy as np
import torch
from scipy.spatial import cKDTree

Tensor = torch.Tensor

_TORCH_CHUNK_ELEMENTS = 1 << 24
"""Largest query x point distance block the torch nearest-neighbour search builds at once."""
_KNN_BLOCK = 256
"""Queries per task of the CPU nearest-neighbour search."""

_POOL: tuple[int, ThreadPoolExecutor] | None = None
"""(size, pool) of the shared single-threaded worker threads."""
_POOL_LOCK = threading.Lock()


@contextmanager
def cpu_workers() -> Iterator[int]:
    """Run torch single-threaded in this thread for the block; yields the previous thread count, the
    number of worker threads :func:`parallel_map` should use instead.

    Many small ops with an OpenMP team each synchronise the team at every op, which stalls whenever
    another process takes a core; independent tasks on single-threaded workers do not.
    """
    threads = torch.get_num_threads()
    if threads == 1:
        yield 1
        return
    torch.set_num_threads(1)
    try:
        yield threads
    finally:
        torch.set_num_threads(threads)


def parallel_map(fn: Callable[[Any], Any], items: Sequence[Any], workers: int) -> list[Any]:
    """``[fn(x) for x in items]`` on ``workers`` single-threaded worker threads (inline for 1 worker).

    torch ops and scipy's KD-tree release the GIL; the caller's grad and inference modes carry over.
    """
    global _POOL
    if workers <= 1 or len(items) <= 1:
        return [fn(x) for x in items]
    inference, grad = torch.is_inference_mode_enabled(), torch.is_grad_enabled()

    def run(x: Any) -> Any:
        with torch.inference_mode(inference), torch.set_grad_enabled(grad and not inference):
            return fn(x)

    caller_threads = torch.get_num_threads()
    with _POOL_LOCK:
        if _POOL is None or _POOL[0] != workers:
            if _POOL is not None:
                _POOL[1].shutdown(wait=False)
            _POOL = (workers, ThreadPoolExecutor(workers, thread_name_prefix="grasping-ops",
                                                 initializer=torch.set_num_threads, initargs=(1,)))
        try:
            return list(_POOL[1].map(run, items))
        finally:   # a starting worker's set_num_threads(1) also changes process-wide defaults: restore them
            torch.set_num_threads(caller_threads)


def farthest_point_sample(points: Tensor, n_samples: int) -> Tensor:
    """(B, n_samples) indices of farthest points of each cloud in ``points`` (B, N, 3), N >= n_samples."""
    _check_points(points, "points")
    if not 1 <= n_samples <= points.shape[1]:
        raise ValueError(f"cannot sample {n_samples} farthest points from a cloud of {points.shape[1]}")
    if points.device.type == "cpu":
        return fps_cpu(points, n_samples)
    return fps_torch(points, n_samples)


def fps_cpu(points: Tensor, n_samples: int) -> Tensor:
    """Farthest point sampling with ``fpsample``'s bucket/KD-line algorithm (QuickFPS), per cloud."""
    n = points.shape[1]
    if n_samples == n:
        return torch.arange(n).expand(points.shape[0], n).clone()
    height = int(np.clip(np.floor(np.log2(n)) - 4, 1, 7))
    out = [torch.from_numpy(fpsample.bucket_fps_kdline_sampling(
        p.detach().numpy().astype(np.float32), n_samples, h=height, start_idx=0).astype(np.int64))
        for p in points]
    return torch.stack(out)


def fps_torch(points: Tensor, n_samples: int) -> Tensor:
    """Exact farthest point sampling in torch, starting at index 0 of each cloud."""
    b, n, _ = points.shape
    idx = torch.empty(b, n_samples, dtype=torch.long, device=points.device)
    min_d2 = torch.full((b, n), float("inf"), dtype=points.dtype, device=points.device)
    farthest = torch.zeros(b, dtype=torch.long, device=points.device)
    rows = torch.arange(b, device=points.device)
    for i in range(n_samples):
        idx[:, i] = farthest
        d2 = (points - points[rows, farthest][:, None]).square().sum(-1)
        min_d2 = torch.minimum(min_d2, d2)
        farthest = min_d2.argmax(-1)
    return idx


def knn(points: Tensor, queries: Tensor, k: int, max_distance: float, workers: int = 1
        ) -> tuple[Tensor, Tensor]:
    """The k nearest points of ``points`` (B, N, 3) to each of ``queries`` (B, M, 3) closer than max_distance.

    Returns (dist, idx), both (B, M, k), sorted by increasing distance; missing neighbours have
    dist = inf and idx = -1. ``workers``: CPU threads for the search (see :func:`parallel_map`).
    """
    _check_points(points, "points")
    _check_points(queries, "queries")
    if points.shape[0] != queries.shape[0]:
        raise ValueError(f"batch sizes differ: points {points.shape[0]}, queries {queries.shape[0]}")
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    if points.device.type == "cpu":
        return knn_cpu(points, queries, k, max_distance, workers)
    return knn_torch(points, queries, k, max_distance)


def knn_cpu(points: Tensor, queries: Tensor, k: int, max_distance: float, workers: int = 1
            ) -> tuple[Tensor, Tensor]:
    """:func:`knn` with one ``scipy.spatial.cKDTree`` per cloud, queried in blocks on ``workers`` threads."""
    dists, idxs = [], []
    for p, q in zip(points.detach().numpy(), queries.detach().numpy(), strict=True):
        tree = cKDTree(p)
        blocks = [q[s:s + _KNN_BLOCK] for s in range(0, len(q), _KNN_BLOCK)]
        found = parallel_map(lambda b: tree.query(b, k=k, distance_upper_bound=max_distance), blocks, workers)
        d = np.concatenate([f[0].reshape(-1, k) for f in found] or [np.zeros((0, k))])
        i = np.concatenate([f[1].reshape(-1, k) for f in found] or [np.zeros((0, k), np.int64)])
        missing = ~(d < max_distance)
        d[missing], i[missing] = np.inf, -1
        dists.append(torch.from_numpy(d.astype(np.float32)))
        idxs.append(torch.from_numpy(i.astype(np.int64)))
    return torch.stack(dists), torch.stack(idxs)


def knn_torch(points: Tensor, queries: Tensor, k: int, max_distance: float) -> tuple[Tensor, Tensor]:
    """:func:`knn` by exact pairwise distances and ``topk``, in blocks of queries."""
    b, n, _ = points.shape
    m = queries.shape[1]
    kk = min(k, n)
    dist = torch.full((b, m, k), float("inf"), dtype=points.dtype, device=points.device)
    idx = torch.full((b, m, k), -1, dtype=torch.long, device=points.device)
    block = max(1, _TORCH_CHUNK_ELEMENTS // max(n, 1))
    for s in range(0, m, block):
        d = torch.cdist(queries[:, s:s + block], points, compute_mode="donot_use_mm_for_euclid_dist")
        d, i = torch.topk(d, kk, dim=-1, largest=False, sorted=True)
        dist[:, s:s + block, :kk], idx[:, s:s + block, :kk] = d, i
    missing = ~(dist < max_distance)
    dist[missing] = float("inf")
    idx[missing] = -1
    return dist, idx


def ball_query(points: Tensor, queries: Tensor, radii: Sequence[float], n_samples: Sequence[int],
               workers: int = 1) -> list[Tensor]:
    """Neighbour indices (B, M, K_j) for each radius r_j with K_j samples, from one nearest-neighbour search.

    Each group holds the K_j nearest points strictly within r_j; empty slots repeat the group's first
    (nearest) neighbour, as PointNet++ pads; a query with no point within r_j gets its nearest point.
    The K_j nearest within r_j are a prefix of the max(K) nearest within max(r), so one search serves all.
    """
    if len(radii) != len(n_samples) or not radii:
        raise ValueError(f"need one sample count per radius, got radii {radii} and samples {n_samples}")
    dist, idx = knn(points, queries, max(n_samples), max(radii), workers)
    isolated = idx[..., 0] < 0
    if isolated.any():
        _, nearest = knn(points, queries, 1, float("inf"))
        idx[..., 0] = torch.where(isolated, nearest[..., 0], idx[..., 0])
    out = []
    for r, k in zip(radii, n_samples, strict=True):
        d, i = dist[..., :k], idx[..., :k]
        return_first = ~(d < r)
        out.append(torch.where(return_first, i[..., :1], i))
    return out


def flat_index(idx: Tensor, n: int) -> Tensor:
    """Indices (B, ...) into clouds of n points -> indices into the (B * n)-row flattening of the batch."""
    offsets = torch.arange(idx.shape[0], device=idx.device) * n
    return idx + offsets.view(-1, *([1] * (idx.dim() - 1)))


def gather(values: Tensor, idx: Tensor) -> Tensor:
    """Group per-point rows: values (B, N, C), idx (B, ...) -> (B, ..., C)."""
    b, n, c = values.shape
    flat = flat_index(idx, n).reshape(-1)
    return values.reshape(b * n, c).index_select(0, flat).view(*idx.shape, c)


def three_nn(fine: Tensor, coarse: Tensor, workers: int = 1) -> tuple[Tensor, Tensor]:
    """Interpolation weights of each fine point (B, n, 3) from its three nearest coarse points (B, m, 3).

    Returns (idx, weight), both (B, n, min(3, m)); weights are inverse squared distances summing to 1.
    """
    k = min(3, coarse.shape[1])
    dist, idx = knn(coarse, fine, k, float("inf"), workers)
    inv = 1.0 / dist.square().clamp_min(1e-10)
    return idx, inv / inv.sum(-1, keepdim=True)


def interpolate(values: Tensor, idx: Tensor, weight: Tensor) -> Tensor:
    """Weighted sum of coarse per-point values (B, m, C) at the fine points given by :func:`three_nn`."""
    return (gather(values, idx) * weight.unsqueeze(-1).to(values.dtype)).sum(-2)


def _check_points(points: Tensor, name: str) -> None:
    if not isinstance(points, torch.Tensor) or points.dim() != 3 or points.shape[-1] != 3:
        shape = tuple(points.shape) if isinstance(points, torch.Tensor) else type(points).__name__
        raise ValueError(f"{name} must be a (B, N, 3) tensor, got {shape}")
