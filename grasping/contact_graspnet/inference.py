"""Contact-GraspNet as a grasp generator: point cloud (camera frame C) -> GraspSet of X_CG.

Pipeline (paper, Sec. IV-A): drop non-finite points, optionally crop a local region around each segment
(a cube of edge clip(2 x largest extent, 0.3, 0.6) m about its centroid), resample (seeded) to the
network's point count, centre at the mean, run the network in eval mode, rebuild 6-DoF grasps. With
segments, a grasp belongs to the segment of its contact point, and grasps on no segment (id < 0) are
dropped. Then the paper's selection: contacts with score > 0.23 (0.19 for a segment with fewer than
``min_grasps``), farthest-point-sampled down to at most 150 per segment (or per scene); a segment with
fewer than ``min_grasps`` even then keeps its ``keep_best`` (20) best contacts whatever their score (not
in the paper: the filter downstream gets candidates on an object the network is unsure of). Steps not
in the paper follow, all on by default: ``refine_widths`` widens and re-centres along its closing axis a
grasp whose object's observed points would stay inside a finger even with the hand fully open
(:func:`grasping.refine.refine_widths`), and ``cloud_check`` ranks down the grasps that the observed cloud
rules out (:func:`grasping.verify.check_grasps`: hand boxes not clear of it, nor of the space hidden behind
it up to ``shadow_depth`` / ``own_shadow_depth``, at the commanded opening nor fully open; the contact's
observed surface outside the friction cone): each failed check multiplies the
score by ``CHECK_PENALTY``, so they stay available after the grasps that pass. Given the direction ``up_C``
(against gravity, in C), a third step prefers grasps from above as the antipodal baseline does: each score
is multiplied by (1 + w max(0, <approach, -up>)) / (1 + w), w = ``top_down_weight``. With ``reorient_deg`` > 0
(default 60 deg) and ``up_C``, each selected grasp also gets a copy turned about its closing axis through
its pad centre towards an approach from above (:func:`tilted_towards`), before the checks: the same
finger line, reached from above, where the network's approach along the camera's view direction is out
of the arm's reach (with ``level_deg`` > 0, a second copy is first levelled: :func:`levelled`).
With ``seat_depth`` > 0 (default 15 mm), a grasp whose pads would sit on the edge of its object (the rim
of a can seen from above) slides along its approach until they reach that far past it, where the hand
stays clear of the cloud (:func:`grasping.refine.seat_grasps`), before the checks. Last, a ``rescorer``
(:class:`grasping.rescore.GraspRescorer`, a small network that reads the observed cloud around each grasp)
replaces each score by its own probability times the score so far to the power ``score_weight``.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import torch
from scipy.spatial import cKDTree

from grasping import gripper
from grasping.cloud import checked_cloud, checked_seed, has_distinct, unit_vector, voxel_downsample
from grasping.contact_graspnet import ops
from grasping.contact_graspnet import representation as rep
from grasping.contact_graspnet.model import ContactGraspNet, ContactGraspNetOutput
from grasping.contact_graspnet.settings import InferenceConfig, checkpoint_inference
from grasping.refine import refine_widths, seat_grasps
from grasping.types import GraspSet
from grasping.verify import check_grasps

CHECK_REACH = 0.15
"""With local regions, the cloud beyond each region's cube is kept this far (m) for the checks of its grasps
(a hand reaches about 0.12 m from its pad centre)."""
CHECK_PENALTY = 0.3
"""Factor on the score of a selected grasp per cloud check it fails (clear of the cloud, friction cone)."""


class ContactGraspNetGenerator:
    """Grasp generator around a trained :class:`ContactGraspNet` (see the module docstring), run with the
    settings of its ``config`` (:class:`InferenceConfig`), which are:

    ``precision`` of the network's grouped MLP blocks: "float32", "bfloat16", or "auto" = bfloat16 on CPUs
    with AMX (about twice as fast there; scores move by < 0.01 and confident grasp directions by < 0.1
    degree), float32 elsewhere.

    ``norm_statistics``: "running" normalises with batch norm's running statistics (the paper's eval mode),
    "view" each region's cloud by its own, as a network trained on one cloud per batch learned to
    (:mod:`grasping.contact_graspnet.model`): the statistics of its first pass (one unfused pass), which the
    region's other passes, draws from the same cloud, share on the fused path.

    ``region_edge``: (min, max) edge of the local-region cube (the paper's 0.3, 0.6 m).

    ``local_regions``: where segments >= 0 are given, run the network on each segment's local region (the
    paper's cube, :func:`region_cube`) instead of the whole cloud; every later step sees only the cloud
    within ``CHECK_REACH`` of those cubes. ``predict(local_regions=...)`` overrides it per call.

    ``width_quantile``: None reads each grasp's width off its most confident width bin (the paper); a value
    in (0, 1) reads the upper quantile of the width bins' belief (:func:`representation.widths_from_logits`).

    ``voxel`` (m): the steps after the network (width refinement, seating, cloud check; not the re-scorer) read the
    cloud (after any local-region crop) reduced to the centroid of each occupied voxel per segment, so that
    their cost is bounded by the surface in view, not by the camera's resolution; 0 keeps every point. 3 mm by
    default: on the tune split's 48 single-object views the top-1 outcome of every view is the same as with
    every point, on 150 objects of the procedural held-out mixed scenes 2 gained / 2 lost (analytic top-1 50.0 %
    both), at 2-3x less time on full frames (model card, BENCHMARKS "predict() end to end").

    ``forward_passes`` (the public release's option of the same name): the network runs on that many
    independent resamplings of the cloud in one batch and the raw predictions are pooled before selection,
    so that more contact candidates land on each object (most useful on a whole scene, where a small
    object receives few of the network's contact candidates).

    ``refine_widths``: correct the width and centre of grasps that the cloud of their segment contradicts
    (:mod:`grasping.refine`); off gives the network's own widths.

    ``cloud_check``: rank down grasps whose hand would collide with the observed cloud or whose contact's
    observed normal lies outside the friction cone (:func:`grasping.verify.check_grasps`); off keeps the
    network's scores.

    ``shadow_depth``, ``own_shadow_depth`` (m): with ``cloud_check``, the hand must also clear the space
    hidden behind the observed points of other segments up to ``shadow_depth`` along the camera ray, and
    behind its own segment's up to ``own_shadow_depth`` (:func:`grasping.verify.check_grasps`); 0 and 0
    check the observed points alone. Chosen on the validation split (4 cm and 1 cm: top-1 analytic 63.6 %
    against 60.1 %; see the model card).

    ``top_down_weight``: w of the top-down preference (module docstring), applied when ``predict`` is
    given ``up_C``; 0 turns it off. On a validation split of held-out scenes, w = 2 raised the top-1
    analytic success from 54.8 % to 57.7 % (w = 0.5-1: 57.2 %, w = 4: 57.7 %); see the model card.

    ``keep_best``: how many of its best contacts, whatever their score, a segment (or a scene without
    segments) keeps when fewer than ``min_grasps`` pass ``fallback_threshold``; 0 keeps only those (the
    paper).

    ``seat_depth``: slide a grasp along its approach (by up to 2 cm, where the hand stays clear of the
    cloud) until its pads reach this far (m) past the nearest observed point of its object between the
    fingers (:func:`grasping.refine.seat_grasps`); 0 keeps the network's depth.

    ``seat_depth`` and ``keep_best`` were chosen on replays of the pick experiment's first attempts (15 mm
    and 20: 41 picks of 51 against 35 without; 25 mm: 40); see the model card.

    ``level_deg``: with ``reorient_deg``, a second copy of each grasp whose closing axis is first turned towards
    the horizontal, by at most this angle (degrees; :func:`levelled`), then turned as the first copy, so that a
    grasp whose fingers close on a slant (a tool lying flat) can also come from straight above; 0 makes
    no second copy. 30 deg by default: on the held-out test scenes top-1 physics +2.2 points, top-10 +3.2;
    in two full runs of the experiment 2 fewer attempts each, the picks -1 and equal (model card).

    ``reorient_deg``: the largest turn (degrees, <= 90) of the copies made towards an approach from above
    (module docstring), applied when ``predict`` is given ``up_C``; 0 makes none. At 60 deg (the default)
    the held-out top-10 analytic success rose from 53.2 % to 56.9 % and coverage from 41.6 % to 44.9 %,
    and the experiment's success rate from 64.7 % to 72.5 %; see the model card.
    """

    def __init__(self, model: ContactGraspNet, device: str | torch.device = "cpu",
                 config: InferenceConfig | None = None, rescorer=None, **settings):
        """``config`` (default: InferenceConfig()) with any of its fields replaced by ``settings``."""
        self.config = InferenceConfig.from_dict(settings, base=config)
        if rescorer is not None and not callable(getattr(rescorer, "rescore", None)):
            raise ValueError(f"rescorer must be a grasping.rescore.GraspRescorer or None, got {type(rescorer).__name__}")
        self.rescorer = rescorer
        self.device = torch.device(device)
        self.model = model.to(self.device).eval()
        precision = self.config.precision
        if precision == "auto":
            precision = "bfloat16" if self.device.type == "cpu" and _has_amx() else "float32"
        self.block_dtype = getattr(torch, precision)

    @classmethod
    def from_checkpoint(cls, path: str | Path | None = None, device: str | torch.device = "cpu",
                        config: InferenceConfig | None = None, rescorer=None,
                        **settings) -> ContactGraspNetGenerator:
        """A generator around ``ContactGraspNet.from_checkpoint(path)`` (None: the shipped default) with the
        settings the checkpoint carries (:func:`checkpoint_inference`; ``config`` instead, when given), any of
        their fields replaced by ``settings``."""
        model = ContactGraspNet.from_checkpoint(path, map_location=device)
        base = config if config is not None else checkpoint_inference(getattr(model, "metadata", {}),
                                                                       where=f"{path or 'shipped'}: inference.")
        return cls(model, device, config=base, rescorer=rescorer, **settings)

    def network_alone(self) -> ContactGraspNetGenerator:
        """The same network and settings without the steps after its selection (InferenceConfig.network_alone)."""
        return ContactGraspNetGenerator(self.model, self.device, config=self.config.network_alone())

    def predict(self, points_C: np.ndarray, segments: np.ndarray | None = None, local_regions: bool | None = None,
                seed: int = 0, frame: str = "C", up_C: np.ndarray | None = None) -> GraspSet:
        """Grasps X_CG for a cloud ``points_C`` (N, 3) in metres; ``segments`` (N,) integer ids: grasps are made
        for ids >= 0; ids <= -2 are objects not to grasp, whose hidden space the cloud check still counts;
        -1 = none (table, background).

        Non-finite points are ignored; a cloud with fewer than ``min_points`` finite points gives an empty
        set. ``local_regions`` (None: the generator's setting) runs the network on each segment's local region
        (all regions in one batch); it needs segments, and without segments >= 0 the whole cloud is used.
        ``up_C`` (3,): the upward direction (against gravity) in C, for the top-down preference; None
        leaves it out. The result is sorted by score, highest first.
        """
        up = None if up_C is None else unit_vector(up_C, "up_C")
        seed = checked_seed(seed)
        points, segs = checked_cloud(points_C, segments)
        local = self.config.local_regions if local_regions is None else bool(local_regions)
        if local_regions and segs is None:
            raise ValueError("local_regions=True needs per-point segments")
        local = local and segs is not None and bool((segs >= 0).any())
        if local:
            # One cheap pass over the cloud: the targets' cubes for the network, grown by CHECK_REACH for the
            # checks; whatever lies beyond them never reaches a later step.
            targets = [int(s) for s in np.unique(segs[segs >= 0])]
            cubes = [region_cube(points[segs == s], self.config.region_edge) for s in targets]
            near = np.zeros(len(points), bool)
            for centre, half in cubes:
                near |= np.all(np.abs(points - centre) <= half + CHECK_REACH, axis=1)
            points, segs = points[near], segs[near]
        if not has_distinct(points, self.config.min_points):
            return GraspSet.empty(frame)
        if segs is None or not local:
            grasps, idx, _ = self.run_network(points, seed)
            on = np.full(len(idx), -1) if segs is None else segs[idx]
            raw = [self.candidates(grasps, on, segs is not None, frame)]
        else:
            regions = [np.flatnonzero(np.all(np.abs(points - centre) <= half, axis=1)) for centre, half in cubes]
            keep = [k for k, r in enumerate(regions) if len(r) >= self.config.min_points]
            if not keep:
                return GraspSet.empty(frame)
            grasps, idx, region = self.run_network(points, seed, [regions[k] for k in keep])
            own = np.array([targets[k] for k in keep])[region]
            raw = [self.candidates(grasps, np.where(segs[idx] == own, own, -1), True, frame)]
        seen, seen_segs = points, segs  # the re-scorer reads every point, as it was trained
        if self.config.voxel > 0:  # the network sampled the points as seen; the steps after it read a voxel grid
            points, segs, _ = voxel_downsample(points, self.config.voxel, segs)
        raw = [r for r in raw if len(r)]
        if not raw:
            return GraspSet.empty(frame)
        cand = GraspSet.concatenate(raw)
        grasps = GraspSet.concatenate([self.select(cand, s) for s in np.unique(cand.segment_ids)])
        if self.config.refine_widths:
            grasps = refine_widths(grasps, points, segs)
        reorient, level = np.radians(self.config.reorient_deg), np.radians(self.config.level_deg)
        if up is not None and reorient > 0 and len(grasps):
            extra = [tilted_towards(levelled(grasps, up, level), -up, reorient)] if level > 0 else []
            grasps = GraspSet.concatenate([grasps, tilted_towards(grasps, -up, reorient), *extra])
        tree = cKDTree(points) if (self.config.seat_depth > 0 or self.config.cloud_check) and len(grasps) else None
        if self.config.seat_depth > 0:
            grasps = seat_grasps(grasps, points, segs, seat=self.config.seat_depth, tree=tree)
        if self.config.cloud_check and len(grasps):
            checks = check_grasps(grasps, points, segments=segs, shadow_depth=self.config.shadow_depth,
                                  own_shadow_depth=self.config.own_shadow_depth, tree=tree)
            failed = (~checks.clear).astype(int) + (~checks.friction).astype(int)
            grasps = dataclasses.replace(grasps, scores=grasps.scores * CHECK_PENALTY ** failed)
        if up is not None and self.config.top_down_weight > 0 and len(grasps):
            down = np.clip(-(grasps.X[:, :3, 2] @ up), 0.0, None)
            w = self.config.top_down_weight
            grasps = dataclasses.replace(grasps, scores=grasps.scores * (1 + w * down) / (1 + w))
        if self.rescorer is not None:
            grasps = self.rescorer.rescore(grasps, seen, seen_segs, up)
        return grasps.sorted_by_score()

    def run_network(self, points: np.ndarray, seed: int, regions: list[np.ndarray] | None = None
                    ) -> tuple[GraspSet, np.ndarray, np.ndarray]:
        """All raw predictions (M per forward pass) for finite ``points`` (N, 3), each contact's index into
        ``points``, and the index of the region each came from. ``regions``: index arrays into ``points``,
        run as one batch of ceil(forward_passes / len(regions)) passes each (about the cost of
        ``forward_passes`` passes over the whole cloud); None: the whole cloud, ``forward_passes`` passes."""
        rng = np.random.default_rng(seed)
        n = self.model.config.n_points
        regions = [np.arange(len(points))] if regions is None else regions
        passes = -(-self.config.forward_passes // len(regions))
        chosen, region = [], []
        for k, members in enumerate(regions):
            for _ in range(passes):
                if len(members) >= n:
                    chosen.append(members[rng.choice(len(members), n, replace=False)])
                else:
                    chosen.append(members[np.concatenate([rng.permutation(len(members)),
                                                          rng.choice(len(members), n - len(members))])])
                region.append(k)
        chosen = np.stack(chosen)                     # (P, n)
        sample = points[chosen]                       # (P, n, 3)
        mean = sample.mean(axis=1, keepdims=True)     # each pass centred at its own mean
        x = torch.from_numpy((sample - mean).astype(np.float32)).to(self.device)
        self.model.eval()
        with torch.inference_mode():
            out = self._forward(x, np.array(region))
            X, widths = rep.predicted_grasps(out.points, out.z1, out.z2, out.width_logits, self.config.width_quantile)
            scores = torch.sigmoid(out.score_logits)
        X = X.double().cpu().numpy()
        X[..., :3, 3] += mean
        contacts = out.points.double().cpu().numpy() + mean
        idx = np.take_along_axis(chosen, out.indices.cpu().numpy(), axis=1)
        grasps = GraspSet(X.reshape(-1, 4, 4), widths.double().cpu().numpy().reshape(-1),
                          scores.double().cpu().numpy().reshape(-1), contacts.reshape(-1, 3),
                          np.full(idx.size, -1), "C")
        return grasps, idx.reshape(-1), np.repeat(np.array(region), idx.shape[1])

    def _forward(self, x: torch.Tensor, region: np.ndarray) -> ContactGraspNetOutput:
        """The network on the passes x (P, n, 3), with running statistics or (``norm_statistics="view"``) each
        region's passes with the statistics of its first pass (``ContactGraspNet.forward(statistics="first")``)."""
        if self.config.norm_statistics == "running":
            return self.model(x, block_dtype=self.block_dtype)
        return ContactGraspNetOutput.cat([self.model(x[region == k], block_dtype=self.block_dtype, statistics="first")
                                          for k in dict.fromkeys(region.tolist())])

    def candidates(self, grasps: GraspSet, on_segment: np.ndarray, segmented: bool, frame: str) -> GraspSet:
        """Raw predictions that selection may keep, labelled with ``on_segment`` (the segment of each contact),
        in ``frame``: score above the fallback threshold (any, with ``keep_best``) and, if ``segmented``,
        contact on a segment (>= 0)."""
        keep = grasps.scores > self.config.fallback_threshold if self.config.keep_best == 0 else np.ones(len(grasps), bool)
        if segmented:
            keep &= on_segment >= 0
        chosen = grasps.select(keep)
        return GraspSet(chosen.X, chosen.widths, chosen.scores, chosen.contacts, on_segment[keep], frame)

    def select(self, grasps: GraspSet, segment: int) -> GraspSet:
        """The paper's selection among the candidates of ``segment`` (-1: no segments): score above the
        threshold (the fallback one if fewer than min_grasps; else the keep_best best),
        farthest-point-sampled to max_grasps starting from the best."""
        member = grasps.segment_ids == segment
        keep = member & (grasps.scores > self.config.score_threshold)
        if keep.sum() < self.config.min_grasps:
            keep = member & (grasps.scores > self.config.fallback_threshold)
        idx = np.flatnonzero(keep)
        n = len(idx)
        if n < self.config.min_grasps and self.config.keep_best > 0:
            idx, n = np.flatnonzero(member), max(self.config.keep_best, n)
        idx = idx[np.argsort(-grasps.scores[idx], kind="stable")][:n]
        if len(idx) > self.config.max_grasps:
            contacts = torch.from_numpy(grasps.contacts[idx])[None]
            idx = idx[ops.fps_torch(contacts, self.config.max_grasps)[0].numpy()]
        return grasps.select(idx)


def tilted_towards(grasps: GraspSet, direction: np.ndarray, max_angle: float) -> GraspSet:
    """Each grasp turned about its closing axis (y_G) through its pad centre, by at most ``max_angle`` rad,
    so that its approach (z_G) comes as close as it can to the unit ``direction``: the fingers close on
    the same line, from another side. Widths, scores, contacts and segments are kept."""
    X = grasps.X.copy()
    b, a = X[:, :3, 1], X[:, :3, 2]
    target = direction[None] - (b @ direction)[:, None] * b            # direction in the plane normal to b
    norm = np.linalg.norm(target, axis=1)
    target = np.where(norm[:, None] > 1e-9, target / np.maximum(norm, 1e-9)[:, None], a)
    angle = np.arctan2(np.einsum("ni,ni->n", np.cross(a, target), b), np.einsum("ni,ni->n", a, target))
    angle = np.clip(angle, -max_angle, max_angle)
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    x = X[:, :3, 0]
    pad_centre = X[:, :3, 3] + gripper.BASELINE_DEPTH * a
    a_new = c * a + s * np.cross(b, a)                                 # Rodrigues about b (a is normal to b)
    x_new = c * x + s * np.cross(b, x)
    X[:, :3, 0], X[:, :3, 2] = x_new, a_new
    X[:, :3, 3] = pad_centre - gripper.BASELINE_DEPTH * a_new
    return dataclasses.replace(grasps, X=X)


def levelled(grasps: GraspSet, up: np.ndarray, max_angle: float) -> GraspSet:
    """Each grasp turned about a horizontal axis through its pad centre (normal to its closing axis y_G and
    to the unit ``up``), by at most ``max_angle`` rad, so that its closing axis comes as close to horizontal
    as it can. A closing axis along ``up`` has no horizontal direction to turn to and stays. Widths, scores,
    contacts and segments are kept."""
    X = grasps.X.copy()
    b = X[:, :3, 1]
    axis = np.cross(b, up[None])                                       # horizontal, normal to b
    norm = np.linalg.norm(axis, axis=1)
    ok = norm > 1e-9
    axis = np.where(ok[:, None], axis / np.maximum(norm, 1e-9)[:, None], 0.0)
    tilt = np.arcsin(np.clip(b @ up, -1.0, 1.0))                       # elevation of b above the horizontal
    angle = np.where(ok, -np.clip(tilt, -max_angle, max_angle), 0.0)
    # Rodrigues about `axis` by `angle`: a positive angle about b x up turns b towards up.
    pad_centre = X[:, :3, 3] + gripper.BASELINE_DEPTH * X[:, :3, 2]
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    for j in range(3):
        v = X[:, :3, j]
        X[:, :3, j] = c * v + s * np.cross(axis, v) + (1 - c) * np.einsum("ni,ni->n", axis, v)[:, None] * axis
    X[:, :3, 3] = pad_centre - gripper.BASELINE_DEPTH * X[:, :3, 2]
    return dataclasses.replace(grasps, X=X)


def _has_amx() -> bool:
    """Whether torch sees AMX tiles (Intel Sapphire Rapids and later), where bfloat16 matmuls are fast."""
    return bool(getattr(torch.cpu, "_is_amx_tile_supported", lambda: False)())


def region_cube(segment_points: np.ndarray, edge: tuple[float, float] = (0.3, 0.6)) -> tuple[np.ndarray, float]:
    """(centre (3,), half edge) of the axis-aligned cube of edge clip(2 x extent, *edge) m centred on the
    segment's centroid (extent = largest side of the segment's bounding box): the paper's local region."""
    extent = (segment_points.max(axis=0) - segment_points.min(axis=0)).max()
    return segment_points.mean(axis=0), float(np.clip(2 * extent, edge[0], edge[1]) / 2)


def local_region_mask(points: np.ndarray, segment_points: np.ndarray,
                      edge: tuple[float, float] = (0.3, 0.6)) -> np.ndarray:
    """(N,) mask of ``points`` inside the segment's local region (:func:`region_cube`)."""
    centre, half = region_cube(segment_points, edge)
    return np.all(np.abs(points - centre) <= half, axis=1)

