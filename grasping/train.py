"""Train Contact-GraspNet on a pre-generated dataset folder (``grasping.data.scenes``).

    python -m grasping.train --config grasping/configs/cpu_small.yaml [--out DIR] [--iterations N]

The config (YAML or JSON) names the network (a preset ``paper`` / ``cpu_small`` / ``tiny`` plus field
overrides), the datasets, the optimiser, the loss weights and the logging intervals; see
``grasping/configs/*.yaml``. Output folder: ``checkpoint_last.pt`` (the network and its config through
:func:`grasping.contact_graspnet.checkpoint.save_checkpoint`; metadata: step, train config, losses),
``checkpoint_<step>.pt`` every ``keep_every`` steps, ``train_state.pt`` (optimiser, RNG states, step),
``log.csv`` / ``log.jsonl`` (every loss term), ``config.json``. A run resumes from ``train_state.pt`` when
it exists (``--restart`` ignores it); a new run starts from random weights, or from those of the checkpoint
``init`` (``--init``: fine-tuning, e.g. the shipped network on your own objects). CPU by default; CUDA
when available (``device: auto``).

    python -m grasping.train --config CFG --evaluate CHECKPOINT [--val-views N]
    python -m grasping.train --config CFG --compare CHECKPOINT_A CHECKPOINT_B [--val-views N]

train nothing: the loss terms of one checkpoint on the config's validation views, or of two on the same views
and sampled points, paired (:func:`compare_checkpoints`).
"""

from __future__ import annotations

import argparse
import copy
import csv
import dataclasses
import json
import sys
import time
from collections import OrderedDict
from pathlib import Path
from typing import Any

import numpy as np
import torch

from grasping.contact_graspnet.checkpoint import load_checkpoint, save_checkpoint
from grasping.contact_graspnet.losses import GraspTargets, LossWeights, contact_graspnet_loss
from grasping.contact_graspnet.model import (
    PAPER_SET_ABSTRACTION,
    ContactGraspNet,
    ContactGraspNetConfig,
    SetAbstractionConfig,
)
from grasping.contact_graspnet.settings import InferenceConfig
from grasping.files import replace_atomically
from grasping.train_config import checked_train_config, load_train_config

REPO = Path(__file__).resolve().parents[1]

# Half-width MLPs, 8192 input points, 1024 contact candidates, [16, 32, 64] samples per branch.
_CPU_SMALL = ContactGraspNetConfig(
    n_points=8192,
    set_abstraction=(
        SetAbstractionConfig(1024, (0.02, 0.04, 0.08), (16, 32, 64),
                             ((16, 16, 32), (32, 32, 64), (32, 48, 64))),
        SetAbstractionConfig(256, (0.04, 0.08, 0.16), (16, 32, 64),
                             ((32, 32, 64), (64, 64, 128), (64, 64, 128))),
        SetAbstractionConfig(64, (0.08, 0.16, 0.32), (16, 32, 64),
                             ((32, 32, 64), (64, 64, 128), (64, 64, 128))),
    ),
    global_mlp=(128, 256, 512), fp_mlps=((128, 128), (128, 64), (64, 64, 64)), head_hidden=64,
    head_dropout=0.3)
PRESETS: dict[str, dict[str, Any]] = {
    "paper": ContactGraspNetConfig().to_dict(),
    "cpu_small": _CPU_SMALL.to_dict(),
    # The paper's MLP widths (2.3 M parameters) at cpu_small's point counts, centroids and samples.
    "cpu_medium": dataclasses.replace(
        ContactGraspNetConfig(), n_points=_CPU_SMALL.n_points,
        set_abstraction=tuple(dataclasses.replace(paper, n_centroids=small.n_centroids, n_samples=small.n_samples)
                              for paper, small in zip(PAPER_SET_ABSTRACTION, _CPU_SMALL.set_abstraction))).to_dict(),
    # For tests: a few thousand parameters, 1024 points.
    "tiny": ContactGraspNetConfig(
        n_points=1024,
        set_abstraction=(
            SetAbstractionConfig(256, (0.02, 0.04, 0.08), (8, 16, 16), ((16, 32), (16, 32), (32, 32))),
            SetAbstractionConfig(64, (0.04, 0.08, 0.16), (8, 16, 16), ((32, 64), (32, 64), (32, 64))),
            SetAbstractionConfig(16, (0.08, 0.16, 0.32), (8, 8, 16), ((64,), (64,), (64,))),
        ),
        global_mlp=(64, 128), fp_mlps=((64,), (64,), (64, 64)), head_hidden=32, head_dropout=0.0).to_dict(),
}

# ----------------------------------------------------------------------------------------------
# config


def load_config(path: str | Path | None, overrides: dict | None = None) -> dict:
    """The full training config (:class:`grasping.train_config.TrainConfig`: the file, YAML or JSON, over the
    defaults, and ``overrides`` over both), checked, in its dict form."""
    return load_train_config(path, overrides).to_dict()


def model_config(spec: dict | str) -> ContactGraspNetConfig:
    """``{"preset": name, **field overrides}`` (or a preset name) -> ContactGraspNetConfig."""
    if isinstance(spec, str):
        spec = {"preset": spec}
    spec = dict(spec)
    preset = spec.pop("preset", "paper")
    if preset not in PRESETS:
        raise ValueError(f"unknown model preset {preset!r}; expected one of {sorted(PRESETS)}")
    base = copy.deepcopy(PRESETS[preset])
    for k, v in spec.items():
        if v is None:  # a TrainConfig model field left unset: the preset's value
            continue
        if k not in base:
            raise ValueError(f"unknown model field {k!r}")
        base[k] = v
    return ContactGraspNetConfig.from_dict(base)


# ----------------------------------------------------------------------------------------------
# data


class SceneViews:
    """Random access to the (scene, view) samples of one dataset folder or of several (their scenes in the
    order given, folder by folder), with a small file cache."""

    def __init__(self, folder: str | Path | list, max_open: int = 64):
        folders = [folder] if isinstance(folder, (str, Path)) else list(folder)
        if not folders:
            raise ValueError("data.train: expected a dataset folder or a list of them, got an empty list")
        self.folders = [Path(f) if Path(f).is_absolute() or Path(f).exists() else REPO / f for f in folders]
        views = set()
        for f in self.folders:
            if not self._glob(f):
                raise FileNotFoundError(f"no scene files in {f}: generate them with "
                                        "python -m grasping.data.generate scenes ...")
            views.add(int(json.loads((f / "dataset.json").read_text())["n_views"]))
        if len(views) != 1:
            raise ValueError(f"datasets {', '.join(map(str, self.folders))} have different views per scene "
                             f"({sorted(views)}); use datasets made with the same --views")
        self.n_views = views.pop()
        self.files = [p for f in self.folders for p in self._glob(f)]
        self.max_open = max_open
        self._cache: OrderedDict[Path, dict] = OrderedDict()

    @staticmethod
    def _glob(folder: Path) -> list[Path]:
        return sorted(p for p in folder.glob("scene_*.npz") if ".tmp" not in p.name)

    def __len__(self) -> int:
        return len(self.files) * self.n_views

    def refresh(self) -> None:
        """Pick up scene files written since (a generator running alongside)."""
        files = [p for f in self.folders for p in self._glob(f)]
        if len(files) > len(self.files):
            self.files = files

    def scene(self, i: int) -> dict:
        path = self.files[i]  # cached by file: a refresh may move a later folder's scenes to new indices
        if path in self._cache:
            self._cache.move_to_end(path)
            return self._cache[path]
        with np.load(path) as d:
            data = {k: d[k] for k in ("points", "segments", "X_WC", "pos_index", "pos_offsets", "pos_X",
                                      "pos_width")}
        self._cache[path] = data
        if len(self._cache) > self.max_open:
            self._cache.popitem(last=False)
        return data

    def view(self, index: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(points (N, 3), positive (N,), X (N, 4, 4) label grasps (identity at negatives), widths (N,))."""
        s, v = divmod(index, self.n_views)
        d = self.scene(s)
        pts = d["points"][v]
        n = len(pts)
        a, b = d["pos_offsets"][v], d["pos_offsets"][v + 1]
        idx = d["pos_index"][a:b]
        positive = np.zeros(n, dtype=bool)
        positive[idx] = True
        X = np.tile(np.eye(4, dtype=np.float32), (n, 1, 1))
        X[idx, :3, :] = d["pos_X"][a:b]
        w = np.zeros(n, dtype=np.float32)
        w[idx] = d["pos_width"][a:b]
        return pts, positive, X, w


def roll_about_optical_axis(angle: float) -> np.ndarray:
    """R (3, 3) turning the camera frame C by ``angle`` rad about its optical axis (+z)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], dtype=np.float32)


def make_batch(views: SceneViews, indices: list[int], n_points: int, rng: np.random.Generator,
               device: torch.device, roll_deg: float = 0.0
               ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Input clouds (B, n, 3) centred at their mean, and per-point labels in the same centred frame.
    ``roll_deg``: each view seen by a camera rolled about its optical axis by an angle drawn from
    [-roll_deg, roll_deg] (points and label grasps turned alike: a tripod that is not level)."""
    xs, ps, Xs, ws = [], [], [], []
    for i in indices:
        pts, positive, X, w = views.view(i)
        sel = rng.choice(len(pts), n_points, replace=len(pts) < n_points)
        p = pts[sel].astype(np.float32)
        Xc = X[sel].copy()
        if roll_deg > 0:
            R = roll_about_optical_axis(np.radians(rng.uniform(-roll_deg, roll_deg)))
            p = p @ R.T
            Xc[:, :3, :] = np.einsum("ij,njk->nik", R, Xc[:, :3, :])
        mean = p.mean(axis=0)
        Xc[:, :3, 3] -= mean
        xs.append(p - mean)
        ps.append(positive[sel])
        Xs.append(Xc)
        ws.append(w[sel])
    def to(a):
        return torch.from_numpy(np.stack(a)).to(device)

    return to(xs), to(ps), to(Xs), to(ws)


# ----------------------------------------------------------------------------------------------
# training


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def learning_rate(cfg: dict, step: int) -> float:
    """Constant for the first ``decay_start`` fraction, then exponential decay to ``lr_final``."""
    o = cfg["optim"]
    start = o["decay_start"] * o["iterations"]
    if step <= start or o["lr"] == 0:
        return o["lr"]
    frac = min(1.0, (step - start) / max(1.0, o["iterations"] - start))
    return o["lr"] * (o["lr_final"] / o["lr"]) ** frac


def loss_weights(cfg: dict) -> LossWeights:
    return LossWeights(**cfg["loss"])


def inference_statistics(cfg: dict) -> str:
    """The batch-norm statistics a network trained by ``cfg`` runs with (ContactGraspNet.forward): "view" after
    training on one cloud per batch, which normalised every cloud it learned from by its own statistics,
    "running" after larger batches."""
    return "view" if cfg["optim"]["batch_size"] == 1 else "running"


def evaluate_views(model: ContactGraspNet, views: SceneViews, indices: list[int], cfg: dict,
                   device: torch.device, seed: int = 12345) -> list[dict[str, float]]:
    """The loss terms of each of the fixed views ``indices``, eval mode with the statistics the network runs
    with (:func:`inference_statistics`), no gradients; the points sampled from each view depend on ``seed``
    and the network's input size only, so two networks of one size see the same."""
    was_training = model.training
    model.eval()
    rng = np.random.default_rng(seed)
    rows = []
    with torch.no_grad():
        for i in indices:
            x, pos, X, w = make_batch(views, [i], model.config.n_points, rng, device)
            out = model(x, statistics=inference_statistics(cfg))
            terms = contact_graspnet_loss(out, GraspTargets.at_points(pos, X, w, out.indices), loss_weights(cfg),
                                          cloud=x)
            rows.append({k: float(v) for k, v in terms.items()})
    model.train(was_training)
    return rows


def evaluate_loss(model: ContactGraspNet, views: SceneViews, indices: list[int], cfg: dict,
                  device: torch.device, seed: int = 12345) -> dict[str, float]:
    """Mean loss terms over fixed views (:func:`evaluate_views`)."""
    rows = evaluate_views(model, views, indices, cfg, device, seed)
    return {k: sum(r[k] for r in rows) / max(1, len(rows)) for k in (rows[0] if rows else {})}


def validation_views(cfg: dict) -> tuple[SceneViews, list[int]]:
    """The validation data of ``cfg`` and the ``data.val_views`` views of it that training validates on (drawn
    once, seeded: the same views for every run and checkpoint)."""
    views = SceneViews(cfg["data"]["val"], cfg["data"]["max_open_files"])
    vr = np.random.default_rng(777)
    return views, sorted(vr.choice(len(views), min(cfg["data"]["val_views"], len(views)), replace=False))


def _validation_model(checkpoint: str | Path, cfg: dict) -> tuple[ContactGraspNet, torch.device]:
    if not cfg["data"].get("val"):
        raise ValueError("data.val: expected a validation dataset folder to evaluate on, got none")
    device = resolve_device(cfg["device"])
    if cfg["threads"]:
        torch.set_num_threads(int(cfg["threads"]))
    return load_checkpoint(ContactGraspNet, Path(checkpoint), map_location=device), device


def validate(checkpoint: str | Path, cfg: dict) -> dict:
    """The loss terms (evaluate_loss, with cfg's loss settings) of the network in ``checkpoint`` on cfg's
    validation views, with the checkpoint's step and the number of views."""
    cfg = checked_train_config(cfg).to_dict()
    model, device = _validation_model(checkpoint, cfg)
    views, idx = validation_views(cfg)
    terms = evaluate_loss(model, views, idx, cfg, device)
    return {"checkpoint": str(checkpoint), "step": loaded_step(Path(checkpoint)), "views": len(idx), **terms}


BINARY_TERMS = ("top1_good", "top1_clear")
"""Loss terms that are 0 or 1 per view (the highest-scored point's grasp is good / clear or not)."""


def compare_checkpoints(a: str | Path, b: str | Path, cfg: dict) -> dict:
    """Two checkpoints on the same validation views and sampled points (cfg's, as :func:`validate`), paired:
    per term the means of ``a`` and ``b``; for the 0/1 terms (BINARY_TERMS) the views gained and lost and
    McNemar's exact p, for the others the mean difference b - a with its 95 % t-interval. Both networks must
    take the same number of input points (ValueError otherwise)."""
    from grasping.compare import paired_binary, paired_fraction

    cfg = checked_train_config(cfg).to_dict()
    views, idx = validation_views(cfg)
    models = [_validation_model(path, cfg) for path in (a, b)]
    sizes = [model.config.n_points for model, _ in models]
    if sizes[0] != sizes[1]:
        raise ValueError(f"compare: {a} takes {sizes[0]} input points and {b} {sizes[1]}; paired views need "
                         "one input size (the sampled points depend on it)")
    rows = [evaluate_views(model, views, idx, cfg, device) for model, device in models]
    terms = {}
    for key in rows[0][0] if idx else ():
        x, y = (np.array([r[key] for r in rs]) for rs in rows)
        terms[key] = paired_binary(x > 0.5, y > 0.5) if key in BINARY_TERMS else paired_fraction(x, y)
    return {"a": {"checkpoint": str(a), "step": loaded_step(Path(a))},
            "b": {"checkpoint": str(b), "step": loaded_step(Path(b))}, "views": len(idx), "terms": terms}


def train(cfg: dict, restart: bool = False, progress: bool = True, max_steps: int | None = None) -> dict:
    """Run (or resume) the training described by ``cfg`` (load_config's dict, or a TrainConfig); returns a
    summary dict."""
    cfg = checked_train_config(cfg).to_dict()
    out = Path(cfg["out"])
    if not out.is_absolute():
        out = REPO / out
    out.mkdir(parents=True, exist_ok=True)
    device = resolve_device(cfg["device"])
    if cfg["threads"]:
        torch.set_num_threads(int(cfg["threads"]))
    net_cfg = model_config(cfg["model"])
    torch.manual_seed(cfg["seed"])
    rng = np.random.default_rng(cfg["seed"])
    model = ContactGraspNet(net_cfg).to(device)
    optimiser = torch.optim.Adam(model.parameters(), lr=cfg["optim"]["lr"], weight_decay=cfg["optim"]["weight_decay"])
    step = 0
    state_path, last_path = out / "train_state.pt", out / "checkpoint_last.pt"
    if state_path.is_file() and last_path.is_file() and not restart:
        state = torch.load(state_path, map_location=device, weights_only=True)  # never unpickle code
        loaded = load_checkpoint(ContactGraspNet, last_path, map_location=device)
        if loaded.config != net_cfg:
            raise ValueError(f"{last_path} holds a different network config than {cfg['name']}; use --restart")
        if state["step"] != loaded_step(last_path):
            raise ValueError(f"{state_path} (step {state['step']}) does not match {last_path}")
        model.load_state_dict(loaded.state_dict())
        optimiser.load_state_dict(state["optimiser"])
        rng.bit_generator.state = state["numpy_rng"]
        torch.set_rng_state(state["torch_rng"])
        step = int(state["step"])
        print(f"resuming {out} at step {step}", file=sys.stderr)
    elif cfg["init"]:
        model.load_state_dict(initial_weights(cfg["init"], net_cfg, device))
        print(f"starting {out} from the weights of {cfg['init']}", file=sys.stderr)
    (out / "config.json").write_text(json.dumps({**cfg, "model_config": net_cfg.to_dict()}, indent=1))
    model.train()

    views = SceneViews(cfg["data"]["train"], cfg["data"]["max_open_files"])
    val_views, val_idx = None, []
    if cfg["data"].get("val"):
        val_views, val_idx = validation_views(cfg)
    weights = loss_weights(cfg)
    roll_deg = float(cfg["data"]["roll_deg"])
    total = cfg["optim"]["iterations"] if max_steps is None else min(cfg["optim"]["iterations"], step + max_steps)
    bs = cfg["optim"]["batch_size"]

    csv_path = out / "log.csv"
    fields = ["step", "time", "wall_s", "lr", "total", "score", "add_s", "width", "direction", "positives",
              "it_per_s", "val_total", "val_score", "val_add_s", "val_width", "good", "val_good", "clear", "val_clear",
              "top1_good", "val_top1_good", "top1_clear", "val_top1_clear", "rank", "val_rank"]
    new_csv = not csv_path.is_file() or csv_path.stat().st_size == 0
    if not new_csv:  # a resumed run keeps the columns its log began with (log.jsonl holds every term)
        with open(csv_path, newline="") as f:
            fields = next(csv.reader(f))
    csv_file = open(csv_path, "a", newline="")
    writer = csv.DictWriter(csv_file, fieldnames=fields, extrasaction="ignore")
    if new_csv:
        writer.writeheader()
    jsonl = open(out / "log.jsonl", "a")

    from tqdm import tqdm

    bar = tqdm(total=total, initial=step, desc=cfg["name"], file=sys.stderr, disable=not progress,
               dynamic_ncols=True)
    running: dict[str, float] = {}
    n_running = 0
    t_start = time.perf_counter()
    t_window, steps_window = time.perf_counter(), 0
    last_terms: dict[str, float] = {}
    try:
        while step < total:
            if step % 500 == 0:
                views.refresh()
            lr = learning_rate(cfg, step)
            for g in optimiser.param_groups:
                g["lr"] = lr
            idx = [int(i) for i in rng.integers(0, len(views), bs)]
            x, pos, X, w = make_batch(views, idx, net_cfg.n_points, rng, device, roll_deg=roll_deg)
            out_net = model(x)
            terms = contact_graspnet_loss(out_net, GraspTargets.at_points(pos, X, w, out_net.indices), weights,
                                          cloud=x)
            optimiser.zero_grad(set_to_none=True)
            terms["total"].backward()
            if cfg["optim"]["grad_clip"]:
                torch.nn.utils.clip_grad_norm_(model.parameters(), cfg["optim"]["grad_clip"])
            optimiser.step()
            step += 1
            steps_window += 1
            bar.update(1)
            n_pos = float(GraspTargets.at_points(pos, X, w, out_net.indices).positive.float().sum()) / bs
            for k, v in terms.items():
                running[k] = running.get(k, 0.0) + float(v.detach())
            running["positives"] = running.get("positives", 0.0) + n_pos
            n_running += 1
            row = None
            if step % cfg["log_every"] == 0 or step == total:
                now = time.perf_counter()
                row = {k: v / n_running for k, v in running.items()}
                row.update(step=step, time=time.time(), wall_s=now - t_start, lr=lr,
                           it_per_s=steps_window / max(1e-9, now - t_window))
                t_window, steps_window = now, 0
                running, n_running = {}, 0
                last_terms = row
                bar.set_postfix(loss=f"{row['total']:.3f}", adds=f"{row['add_s']:.4f}", it_s=f"{row['it_per_s']:.2f}")
            if val_views is not None and (step % cfg["val_every"] == 0 or step == total):
                val = evaluate_loss(model, val_views, val_idx, cfg, device)
                row = row or {"step": step, "time": time.time(), "wall_s": time.perf_counter() - t_start, "lr": lr}
                row.update({f"val_{k}": v for k, v in val.items()})
            if row is not None:
                writer.writerow(row)
                csv_file.flush()
                # log.jsonl also says which batch-norm statistics the validation ran with
                jsonl.write(json.dumps({**row, "val_statistics": inference_statistics(cfg)} if "val_total" in row
                                       else row) + "\n")
                jsonl.flush()
            if step % cfg["checkpoint_every"] == 0 or step == total:
                _checkpoint(model, optimiser, rng, step, cfg, last_terms, out)
                if cfg["keep_every"] and step % cfg["keep_every"] == 0:
                    save_checkpoint(model, out / f"checkpoint_{step:07d}.pt", _metadata(step, cfg, last_terms))
    except KeyboardInterrupt:
        print(f"interrupted at step {step}; checkpointing", file=sys.stderr)
        _checkpoint(model, optimiser, rng, step, cfg, last_terms, out)
        raise
    finally:
        bar.close()
        csv_file.close()
        jsonl.close()
    return {"step": step, "out": str(out), "last": last_terms}


def _metadata(step: int, cfg: dict, terms: dict) -> dict:
    """What a training checkpoint carries besides its weights; its inference settings are the defaults with the
    batch-norm statistics of its training (:func:`inference_statistics`) until :mod:`grasping.calibrate`
    replaces its score thresholds."""
    return {"step": step, "train_config": json.loads(json.dumps(cfg)),
            "losses": {k: float(v) for k, v in terms.items() if isinstance(v, (int, float))},
            "inference": InferenceConfig(norm_statistics=inference_statistics(cfg)).to_dict()}


def _checkpoint(model, optimiser, rng, step, cfg, terms, out: Path) -> None:
    metadata = _metadata(step, cfg, terms)
    replace_atomically(out / "checkpoint_last.pt", lambda tmp: save_checkpoint(model, tmp, metadata))
    state = {"step": step, "optimiser": optimiser.state_dict(), "numpy_rng": rng.bit_generator.state,
             "torch_rng": torch.get_rng_state()}
    replace_atomically(out / "train_state.pt", lambda tmp: torch.save(state, tmp))


def initial_weights(path: str | Path, net_cfg: ContactGraspNetConfig, device: torch.device) -> dict:
    """The state dict of checkpoint ``path`` (config ``init``), which must hold the network ``net_cfg``."""
    path = Path(path)
    if not path.is_absolute() and not path.exists():
        path = REPO / path
    if not path.is_file():
        raise FileNotFoundError(f"config key init: no checkpoint at {path}")
    loaded = load_checkpoint(ContactGraspNet, path, map_location=device)
    if loaded.config != net_cfg:
        diff = sorted(k for k, v in net_cfg.to_dict().items() if loaded.config.to_dict().get(k) != v)
        raise ValueError(f"config key init: {path} holds a different network than the config's model "
                         f"(fields {diff} differ)")
    return loaded.state_dict()


def loaded_step(path: Path) -> int:
    from grasping.contact_graspnet.checkpoint import read_checkpoint

    return int(read_checkpoint(path)["metadata"].get("step", -1))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m grasping.train", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", required=True, help="YAML or JSON training config (grasping/configs/)")
    p.add_argument("--out", help="output folder (overrides the config)")
    p.add_argument("--iterations", type=int, help="total iterations (overrides the config)")
    p.add_argument("--max-steps", type=int, help="stop after this many steps in this invocation")
    p.add_argument("--device", help="cpu, cuda, auto (overrides the config)")
    p.add_argument("--train-data", help="training dataset folder (overrides data.train)")
    p.add_argument("--val-data", help="validation dataset folder (overrides data.val; 'none' disables)")
    p.add_argument("--threads", type=int, help="torch threads (overrides the config)")
    p.add_argument("--restart", action="store_true", help="ignore an existing train_state.pt")
    p.add_argument("--init", help="start from this checkpoint's weights, e.g. to fine-tune the shipped network "
                                  "on your objects (overrides the config's init)")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--evaluate", metavar="CHECKPOINT",
                   help="train nothing: print the config's loss terms of CHECKPOINT (network in eval mode) on "
                        "--val-views views of the validation data, as JSON")
    p.add_argument("--compare", nargs=2, metavar=("A", "B"),
                   help="train nothing: the loss terms of checkpoints A and B on the same --val-views views, paired "
                        "(mean differences with 95 %% intervals; views gained / lost and McNemar's p for the "
                        "top-1 terms), as JSON")
    p.add_argument("--val-views", type=int, help="validation views (overrides data.val_views)")
    a = p.parse_args(argv)
    over: dict[str, Any] = {}
    if a.out:
        over["out"] = a.out
    if a.device:
        over["device"] = a.device
    cfg = load_config(a.config, over)
    if a.iterations:
        cfg["optim"]["iterations"] = a.iterations
    if a.threads:
        cfg["threads"] = a.threads
    if a.train_data:
        cfg["data"]["train"] = a.train_data
    if a.val_data:
        cfg["data"]["val"] = None if a.val_data == "none" else a.val_data
    if a.init:
        cfg["init"] = a.init
    if a.val_views is not None:
        cfg["data"]["val_views"] = a.val_views
    if a.evaluate:
        print(json.dumps(validate(a.evaluate, cfg), indent=1))
        return 0
    if a.compare:
        print(json.dumps(compare_checkpoints(*a.compare, cfg), indent=1))
        return 0
    summary = train(cfg, restart=a.restart, progress=not a.no_progress, max_steps=a.max_steps)
    print(json.dumps(summary, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
