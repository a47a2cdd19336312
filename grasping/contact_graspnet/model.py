"""Contact-GraspNet network: a PointNet++ multi-scale-grouping U-net with four per-point heads.

Input: points (B, N, 3) in metres, in any frame (inference centres the cloud at its mean first).
Output, for the M farthest points of the first set-abstraction level: a grasp-success logit, two
direction vectors z1 (baseline) and z2 (approach), both in the input frame, and 10 width-bin logits.

CPU inference path (eval mode without autograd): batch norm is folded into the linear layers, each grouped
MLP's first layer is evaluated once per point before grouping (it is linear in [offset, feature], so
W [p_j - c, f_j] = (W_p p_j + W_f f_j) - W_p c), and the grouped rows run through the remaining layers in
cache-sized blocks with max-pooling per block, spread over worker threads, optionally in bfloat16. The
training path evaluates the same function unfused.

Batch-norm statistics at inference (``forward(statistics=...)``): "running", the running averages training
kept (the paper's eval mode), or "view": each cloud of the batch normalised by its own statistics, as
training with one cloud per batch (``cpu_small``'s batch_size 1) normalised every cloud it learned from.
A network trained so has learned per-cloud statistics, which differ much between a single object on a table
and a cluttered one; the running averages sit between them (model card: "view" statistics on the
procedural held-out views). "view" runs the unfused path one cloud at a time; "first" normalises every cloud of
the batch by the first one's own statistics, on the fused path (one unfused pass to measure them): for several
draws of points from one cloud, whose statistics barely differ, at about the cost of "running".
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import nn

from grasping.contact_graspnet import ops
from grasping.contact_graspnet.checkpoint import load_checkpoint

Tensor = torch.Tensor

N_WIDTH_BINS = 10
STATISTICS = ("running", "view", "first")
"""Batch-norm statistics at inference (module docstring)."""


@dataclass(frozen=True)
class SetAbstractionConfig:
    """One multi-scale set-abstraction level: centroids, and per branch a radius (m), a sample count, an MLP."""

    n_centroids: int
    radii: tuple[float, ...]
    n_samples: tuple[int, ...]
    mlps: tuple[tuple[int, ...], ...]


PAPER_SET_ABSTRACTION = (
    SetAbstractionConfig(2048, (0.02, 0.04, 0.08), (32, 64, 128), ((32, 32, 64), (64, 64, 128), (64, 96, 128))),
    SetAbstractionConfig(512, (0.04, 0.08, 0.16), (64, 64, 128), ((64, 64, 128), (128, 128, 256), (128, 128, 256))),
    SetAbstractionConfig(128, (0.08, 0.16, 0.32), (64, 64, 128), ((64, 64, 128), (128, 128, 256), (128, 128, 256))),
)


@dataclass(frozen=True)
class ContactGraspNetConfig:
    """Network shape; the defaults are the paper's configuration.

    ``fp_mlps`` run coarse to fine, one per set-abstraction level (the first merges the global feature).
    """

    n_points: int = 20000
    set_abstraction: tuple[SetAbstractionConfig, ...] = PAPER_SET_ABSTRACTION
    global_mlp: tuple[int, ...] = (256, 512, 1024)
    fp_mlps: tuple[tuple[int, ...], ...] = ((256, 256), (256, 128), (128, 128, 128))
    head_hidden: int = 128
    head_dropout: float = 0.3

    def __post_init__(self) -> None:
        levels = self.set_abstraction
        if not levels:
            raise ValueError("ContactGraspNetConfig needs at least one set-abstraction level")
        previous = self.n_points
        for i, level in enumerate(levels):
            if not 1 <= level.n_centroids <= previous:
                raise ValueError(f"set_abstraction[{i}].n_centroids={level.n_centroids} must lie in [1, {previous}]")
            previous = level.n_centroids
            if not (len(level.radii) == len(level.n_samples) == len(level.mlps) >= 1):
                raise ValueError(f"set_abstraction[{i}] needs as many radii, n_samples and mlps (>= 1)")
            if any(r <= 0 for r in level.radii) or any(k < 1 for k in level.n_samples):
                raise ValueError(f"set_abstraction[{i}]: radii must be > 0 and n_samples >= 1")
            if any(not mlp or min(mlp) < 1 for mlp in level.mlps):
                raise ValueError(f"set_abstraction[{i}]: every MLP needs >= 1 layer of width >= 1")
        if len(self.fp_mlps) != len(levels):
            raise ValueError(f"need one fp_mlps entry per set-abstraction level ({len(levels)}), "
                             f"got {len(self.fp_mlps)}")
        if not self.global_mlp or any(not mlp for mlp in self.fp_mlps) or self.head_hidden < 1:
            raise ValueError("global_mlp, every fp_mlps entry and head_hidden must be non-empty / positive")
        if not 0.0 <= self.head_dropout < 1.0:
            raise ValueError(f"head_dropout must lie in [0, 1), got {self.head_dropout}")

    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict/list/number form (stored in checkpoints)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ContactGraspNetConfig:
        """Inverse of :meth:`to_dict`; unknown or missing keys, non-integer counts and sizes beyond
        ``MAX_POINTS`` / ``MAX_WIDTH`` raise ValueError naming them."""
        _check_keys(data, cls, "config")
        levels = []
        for i, level in enumerate(_sequence(data["set_abstraction"], "config.set_abstraction")):
            where = f"config.set_abstraction[{i}]"
            _check_keys(level, SetAbstractionConfig, where)
            levels.append(SetAbstractionConfig(
                _count(level["n_centroids"], f"{where}.n_centroids", MAX_POINTS),
                tuple(_radius(r, f"{where}.radii") for r in _sequence(level["radii"], f"{where}.radii")),
                tuple(_count(k, f"{where}.n_samples", MAX_POINTS) for k in _sequence(level["n_samples"], f"{where}.n_samples")),
                _widths(level["mlps"], f"{where}.mlps")))
        dropout = data["head_dropout"]
        if isinstance(dropout, bool) or not isinstance(dropout, (int, float)) or not math.isfinite(dropout):
            raise ValueError(f"config.head_dropout: expected a number in [0, 1), got {dropout!r}")
        return cls(
            n_points=_count(data["n_points"], "config.n_points", MAX_POINTS), set_abstraction=tuple(levels),
            global_mlp=tuple(_count(c, "config.global_mlp", MAX_WIDTH) for c in _sequence(data["global_mlp"], "config.global_mlp")),
            fp_mlps=_widths(data["fp_mlps"], "config.fp_mlps"),
            head_hidden=_count(data["head_hidden"], "config.head_hidden", MAX_WIDTH), head_dropout=float(dropout))


MAX_POINTS = 1_000_000
"""Largest point, centroid or sample count a config may ask for."""
MAX_WIDTH = 4096
"""Widest layer a config may ask for."""


def _sequence(value: Any, where: str) -> list:
    if not isinstance(value, (list, tuple)):
        raise ValueError(f"{where}: expected a list, got {value!r}")
    return list(value)


def _count(value: Any, where: str, most: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= most:
        raise ValueError(f"{where}: expected an integer in [1, {most}], got {value!r}")
    return value


def _radius(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 < value <= 2.0:
        raise ValueError(f"{where}: expected a radius in (0, 2] m, got {value!r}")
    return float(value)


def _widths(value: Any, where: str) -> tuple[tuple[int, ...], ...]:
    return tuple(tuple(_count(c, where, MAX_WIDTH) for c in _sequence(m, where)) for m in _sequence(value, where))


def _check_keys(data: Any, cls: type, where: str) -> None:
    if not isinstance(data, dict):
        raise ValueError(f"{where} must be a dict, got {type(data).__name__}")
    expected = {f.name for f in dataclasses.fields(cls)}
    if set(data) != expected:
        missing, extra = sorted(expected - set(data)), sorted(set(data) - expected)
        raise ValueError(f"{where}: missing keys {missing}, unexpected keys {extra}")


@dataclass
class Geometry:
    """Sampling and grouping of one forward pass (no learned parameters).

    xyz[0] is the input (B, N, 3); xyz[i] (B, M_i, 3) are the centroids of level i, ``centroid_index[i-1]``
    their indices into level i-1. ``groups[i-1][j]`` (B, M_i, K_j) are branch j's neighbour indices into
    level i-1. ``interpolation[i-1]`` (idx, weight) maps level i+1 features onto level i (i = 1..L-1) and
    the last entry maps the single global feature onto level L.
    """

    xyz: list[Tensor]
    centroid_index: list[Tensor]
    groups: list[list[Tensor]] = field(default_factory=list)
    interpolation: list[tuple[Tensor, Tensor]] = field(default_factory=list)


@dataclass
class ContactGraspNetOutput:
    """Per-point predictions at the M contact candidates (first-level centroids), input frame.

    points (B, M, 3) m; indices (B, M) into the input cloud; score_logits (B, M); z1, z2 (B, M, 3)
    unnormalised baseline / approach directions; width_logits (B, M, 10).
    """

    points: Tensor
    indices: Tensor
    score_logits: Tensor
    z1: Tensor
    z2: Tensor
    width_logits: Tensor

    @classmethod
    def cat(cls, outputs: list[ContactGraspNetOutput]) -> ContactGraspNetOutput:
        """The outputs of several batches as one, in order."""
        return cls(*(torch.cat([getattr(o, f.name) for o in outputs]) for f in dataclasses.fields(cls)))


class PointMLP(nn.Module):
    """Shared per-point MLP on rows (R, C): (Linear without bias -> BatchNorm1d -> ReLU) per layer."""

    def __init__(self, c_in: int, widths: tuple[int, ...]):
        super().__init__()
        dims = (c_in, *widths)
        self.linears = nn.ModuleList(nn.Linear(a, b, bias=False) for a, b in zip(dims[:-1], dims[1:]))
        self.norms = nn.ModuleList(nn.BatchNorm1d(b) for b in widths)

    def forward(self, x: Tensor) -> Tensor:
        for linear, norm in zip(self.linears, self.norms, strict=True):
            x = torch.relu(norm(linear(x)))
        return x

    def folded(self) -> list[tuple[Tensor, Tensor]]:
        """(W, b) per layer with batch norm's running statistics folded in: relu(x W^T + b)."""
        layers = []
        for linear, norm in zip(self.linears, self.norms, strict=True):
            scale = norm.weight / torch.sqrt(norm.running_var + norm.eps)
            layers.append((linear.weight * scale[:, None], norm.bias - norm.running_mean * scale))
        return layers


class GroupedMLP(PointMLP):
    """PointNet++ grouped MLP: input rows [p_j - c, f_j] for each neighbour j of centroid c, max-pooled."""

    def __init__(self, c_feat: int, widths: tuple[int, ...]):
        super().__init__(3 + c_feat, widths)

    def forward(self, xyz: Tensor, feats: Tensor | None, centroids: Tensor, idx: Tensor,
                blocks: Blocks | None = None) -> Tensor:
        """xyz (B, N, 3), feats (B, N, C) or None, centroids (B, M, 3), idx (B, M, K) -> (B, M, C_out).

        ``blocks`` selects the fused inference path (folded batch norm, eval statistics, no autograd).
        """
        b, m, k = idx.shape
        flat = ops.flat_index(idx, xyz.shape[1]).reshape(b * m, k)
        if blocks is not None:
            return self._fused(xyz, feats, centroids, flat, blocks).view(b, m, -1)
        w = self.linears[0].weight
        per_point = xyz.reshape(-1, 3) @ w[:, :3].T
        if feats is not None:
            per_point = per_point + feats.reshape(-1, feats.shape[-1]) @ w[:, 3:].T
        x = per_point[flat] - (centroids.reshape(-1, 3) @ w[:, :3].T)[:, None]
        x = torch.relu(self.norms[0](x.view(b * m * k, -1)))
        for linear, norm in zip(self.linears[1:], self.norms[1:], strict=True):
            x = torch.relu(norm(linear(x)))
        return x.view(b, m, k, -1).amax(2)

    def _fused(self, xyz: Tensor, feats: Tensor | None, centroids: Tensor, flat: Tensor, blocks: Blocks) -> Tensor:
        layers = self.folded()
        (w0, b0), (w_last, b_last) = layers[0], layers[-1]
        per_point = xyz.reshape(-1, 3) @ w0[:, :3].T
        if feats is not None:
            per_point.addmm_(feats.reshape(-1, feats.shape[-1]), w0[:, 3:].T)
        if len(layers) > 1:
            per_point.add_(b0)
        per_centroid = centroids.reshape(-1, 3) @ w0[:, :3].T
        mids = [(w.T.contiguous().to(blocks.dtype), b.to(blocks.dtype)) for w, b in layers[1:-1]]
        last_t = w_last.T.contiguous().to(blocks.dtype)
        n_groups, k = flat.shape
        out = torch.empty(n_groups, w_last.shape[0], dtype=xyz.dtype, device=xyz.device)
        step = max(1, blocks.rows // k)

        def block(s: int) -> None:
            e = min(s + step, n_groups)
            x = per_point.index_select(0, flat[s:e].reshape(-1)).view(e - s, k, -1)
            x.sub_(per_centroid[s:e, None])
            if len(layers) > 1:
                x = x.relu_().view((e - s) * k, -1).to(blocks.dtype)
                for w_t, bias in mids:
                    x = torch.addmm(bias, x, w_t).relu_()
                x = (x @ last_t).view(e - s, k, -1)
            out[s:e] = x.amax(dim=1)

        blocks.run(block, range(0, n_groups, step))
        return out.add_(b_last).relu_()


@dataclass(frozen=True)
class Blocks:
    """How the fused inference path splits grouped rows: about ``rows`` rows per block, spread over
    ``workers`` threads (see :func:`ops.parallel_map`), the layers after the first computed in ``dtype``."""

    rows: int
    workers: int = 1
    dtype: torch.dtype = torch.float32

    def run(self, block: Callable[[int], None], starts: range) -> None:
        """Call ``block(start)`` for every start; the blocks write disjoint outputs."""
        ops.parallel_map(block, starts, self.workers)


class Head(nn.Module):
    """Per-point head: Linear -> BatchNorm -> ReLU -> Dropout -> Linear (with bias) on rows (R, C)."""

    def __init__(self, c_in: int, hidden: int, c_out: int, dropout: float):
        super().__init__()
        self.hidden = PointMLP(c_in, (hidden,))
        self.dropout = nn.Dropout(dropout)
        self.out = nn.Linear(hidden, c_out)

    def forward(self, x: Tensor) -> Tensor:
        return self.out(self.dropout(self.hidden(x)))


class ContactGraspNet(nn.Module):
    """Contact-GraspNet (Sundermeyer et al., ICRA 2021) in PyTorch; see the module docstring."""

    Config = ContactGraspNetConfig

    def __init__(self, config: ContactGraspNetConfig | None = None):
        super().__init__()
        self.config = config or ContactGraspNetConfig()
        cfg = self.config
        self.set_abstraction = nn.ModuleList()
        level_channels = []
        c_feat = 0
        for level in cfg.set_abstraction:
            self.set_abstraction.append(nn.ModuleList(GroupedMLP(c_feat, mlp) for mlp in level.mlps))
            c_feat = sum(mlp[-1] for mlp in level.mlps)
            level_channels.append(c_feat)
        self.global_abstraction = GroupedMLP(c_feat, cfg.global_mlp)
        self.feature_propagation = nn.ModuleList()
        coarse = cfg.global_mlp[-1]
        for fine, mlp in zip(reversed(level_channels), cfg.fp_mlps, strict=True):
            self.feature_propagation.append(PointMLP(fine + coarse, mlp))
            coarse = mlp[-1]
        self.score_head = Head(coarse, cfg.head_hidden, 1, cfg.head_dropout)
        self.z1_head = Head(coarse, cfg.head_hidden, 3, cfg.head_dropout)
        self.z2_head = Head(coarse, cfg.head_hidden, 3, cfg.head_dropout)
        self.width_head = Head(coarse, cfg.head_hidden, N_WIDTH_BINS, cfg.head_dropout)

    @classmethod
    def from_checkpoint(cls, path: str | Path | None = None, map_location: str | torch.device = "cpu"
                        ) -> ContactGraspNet:
        """Load a network saved by :func:`~grasping.contact_graspnet.checkpoint.save_checkpoint`, in eval mode.

        ``path=None`` loads the shipped default checkpoint (FileNotFoundError while none is shipped).
        """
        return load_checkpoint(cls, path, map_location)

    def forward(self, points: Tensor, block_dtype: torch.dtype = torch.float32, statistics: str = "running"
                ) -> ContactGraspNetOutput:
        """points (B, N, 3) -> predictions at the first level's farthest points (see ContactGraspNetOutput).

        ``block_dtype``: see :meth:`encode`. ``statistics``: the batch-norm statistics in eval mode (module
        docstring); "view" runs each cloud alone through the unfused path, "first" every cloud with the first
        cloud's statistics (:meth:`statistics_of`); running statistics stay untouched. In training mode batch
        norm always uses the batch's own statistics.
        """
        if statistics not in STATISTICS:
            raise ValueError(f"statistics: expected one of {', '.join(STATISTICS)}, got {statistics!r}")
        if statistics == "first" and not self.training:
            first, measured = self.measured_statistics(points[:1])   # the first cloud: its "view" output
            if points.shape[0] == 1:
                return first
            with self._normalised_by(measured):
                return ContactGraspNetOutput.cat([first, self.forward(points[1:], block_dtype, "running")])
        if statistics == "view" and not self.training:
            if points.dim() == 3 and points.shape[0] > 1:
                return ContactGraspNetOutput.cat([self.forward(points[i:i + 1], block_dtype, statistics)
                                                  for i in range(points.shape[0])])
            return self.measured_statistics(points)[0]
        geometry = self.group(self.sample(points))
        return self.predict_heads(geometry, self.encode(geometry, block_dtype=block_dtype))

    def measured_statistics(self, points: Tensor) -> tuple[ContactGraspNetOutput, dict]:
        """The output of the cloud ``points`` (1, N, 3) with its own batch-norm statistics (``statistics="view"``)
        and those statistics, {batch norm: (mean, biased variance)} of its input there. Batch norm computes them
        anyway: with momentum 1 its running buffers take them (the variance unbiased, over the input's rows),
        and come back afterwards."""
        if points.dim() != 3 or points.shape[0] != 1:
            raise ValueError(f"statistics_of: expected one cloud (1, N, 3), got {tuple(points.shape)}")
        norms = self._norms()
        saved = [(m.training, m.track_running_stats, m.momentum, {k: v.clone() for k, v in m.named_buffers()})
                 for m in norms]
        rows = {}
        hooks = [m.register_forward_hook(lambda m, inputs, _out: rows.__setitem__(m, inputs[0].shape[0]))
                 for m in norms]
        try:
            for m in norms:
                m.training, m.track_running_stats, m.momentum = True, True, 1.0
            with torch.no_grad():
                geometry = self.group(self.sample(points))
                out = self.predict_heads(geometry, self.encode(geometry, fused=False))
                measured = {m: (m.running_mean.clone(), m.running_var * ((rows[m] - 1) / rows[m])) for m in norms}
        finally:
            for h in hooks:
                h.remove()
            with torch.no_grad():
                for m, (training, track, momentum, buffers) in zip(norms, saved, strict=True):
                    m.training, m.track_running_stats, m.momentum = training, track, momentum
                    for k, v in buffers.items():
                        getattr(m, k).copy_(v)
        return out, measured

    @contextlib.contextmanager
    def statistics_of(self, points: Tensor):
        """Context in which every batch norm normalises, as in eval mode, by the statistics (mean, biased
        variance) its input had when the cloud ``points`` (1, N, 3) ran alone with its own statistics; the
        running statistics come back on exit. A cloud then gives the output of ``statistics="view"``."""
        with self._normalised_by(self.measured_statistics(points)[1]):
            yield

    @contextlib.contextmanager
    def _normalised_by(self, statistics: dict):
        norms = self._norms()
        saved = [(m.running_mean.clone(), m.running_var.clone()) for m in norms]
        try:
            with torch.no_grad():
                for m in norms:
                    m.running_mean.copy_(statistics[m][0])
                    m.running_var.copy_(statistics[m][1])
            yield
        finally:
            with torch.no_grad():
                for m, (mean, var) in zip(norms, saved, strict=True):
                    m.running_mean.copy_(mean)
                    m.running_var.copy_(var)

    def _norms(self) -> list[nn.Module]:
        return [m for m in self.modules() if isinstance(m, nn.modules.batchnorm._BatchNorm)]

    def sample(self, points: Tensor) -> Geometry:
        """Farthest point sampling of the centroids of every level."""
        if points.dim() != 3 or points.shape[-1] != 3:
            raise ValueError(f"points must have shape (B, N, 3), got {tuple(points.shape)}")
        first = self.config.set_abstraction[0].n_centroids
        if points.shape[1] < first:
            raise ValueError(f"the network needs at least {first} points per cloud, got {points.shape[1]}")
        with torch.no_grad():
            geometry = Geometry(xyz=[points], centroid_index=[])
            for level in self.config.set_abstraction:
                idx = ops.farthest_point_sample(geometry.xyz[-1], level.n_centroids)
                geometry.centroid_index.append(idx)
                geometry.xyz.append(ops.gather(geometry.xyz[-1], idx))
        return geometry

    def group(self, geometry: Geometry) -> Geometry:
        """Ball queries of every level and the three-NN interpolation weights of feature propagation."""
        with torch.no_grad(), ops.cpu_workers() as workers:
            xyz = geometry.xyz
            geometry.groups = [ops.ball_query(xyz[i], xyz[i + 1], level.radii, level.n_samples, workers)
                               for i, level in enumerate(self.config.set_abstraction)]
            geometry.interpolation = [ops.three_nn(xyz[i], xyz[i + 1], workers) for i in range(1, len(xyz) - 1)]
            last = xyz[-1]
            zeros = torch.zeros(last.shape[0], last.shape[1], 1, dtype=torch.long, device=last.device)
            geometry.interpolation.append((zeros, torch.ones(zeros.shape, dtype=last.dtype, device=last.device)))
        return geometry

    def encode(self, geometry: Geometry, fused: bool | None = None, block_dtype: torch.dtype = torch.float32
               ) -> Tensor:
        """Set abstraction, global feature and feature propagation -> (B, M_1, C) features of level 1.

        ``fused`` (default: eval mode without autograd) selects the folded, blocked inference path; on the
        CPU its blocks run on ``torch.get_num_threads()`` single-threaded workers (:func:`ops.cpu_workers`).
        ``block_dtype`` is the precision of the fused path's grouped layers after the first (bfloat16 runs
        them on AMX/AVX-512 bf16 units; inputs, pooled outputs and everything else stay float32).
        """
        if fused is None:
            fused = not self.training and not torch.is_grad_enabled()
        if not fused:
            return self._encode(geometry, None)
        if geometry.xyz[0].device.type != "cpu":
            return self._encode(geometry, Blocks(rows=1 << 22, dtype=block_dtype))
        with ops.cpu_workers() as workers:
            return self._encode(geometry, Blocks(rows=4096, workers=workers, dtype=block_dtype))

    def _encode(self, geometry: Geometry, blocks: Blocks | None) -> Tensor:
        xyz = geometry.xyz
        feats: Tensor | None = None
        level_feats = []
        for i, branches in enumerate(self.set_abstraction):
            feats = torch.cat([mlp(xyz[i], feats, xyz[i + 1], idx, blocks)
                               for mlp, idx in zip(branches, geometry.groups[i], strict=True)], dim=-1)
            level_feats.append(feats)
        last = xyz[-1]
        b, m, _ = last.shape
        everything = torch.arange(m, device=last.device).expand(b, 1, m)
        coarse = self.global_abstraction(last, feats, torch.zeros(b, 1, 3, dtype=last.dtype, device=last.device),
                                         everything, blocks)
        for fp, fine, (idx, weight) in zip(self.feature_propagation, reversed(level_feats),
                                           reversed(geometry.interpolation), strict=True):
            x = torch.cat([fine, ops.interpolate(coarse, idx, weight)], dim=-1)
            coarse = fp(x.reshape(-1, x.shape[-1])).view(*x.shape[:2], -1)
        return coarse

    def predict_heads(self, geometry: Geometry, features: Tensor) -> ContactGraspNetOutput:
        """Apply the four heads to level-1 features (B, M, C)."""
        b, m, c = features.shape
        rows = features.reshape(b * m, c)
        if not self.training and not torch.is_grad_enabled() and features.device.type == "cpu":
            with ops.cpu_workers():          # small ops: one thread beats a stalling OpenMP team
                return self._heads(geometry, rows, b, m)
        return self._heads(geometry, rows, b, m)

    def _heads(self, geometry: Geometry, rows: Tensor, b: int, m: int) -> ContactGraspNetOutput:
        return ContactGraspNetOutput(
            points=geometry.xyz[1], indices=geometry.centroid_index[0],
            score_logits=self.score_head(rows).view(b, m),
            z1=self.z1_head(rows).view(b, m, 3), z2=self.z2_head(rows).view(b, m, 3),
            width_logits=self.width_head(rows).view(b, m, N_WIDTH_BINS))
