"""The training config of :mod:`grasping.train`: one typed dataclass per section, read from YAML (or JSON) with
Drake's ``yaml_load_typed`` (unknown keys and wrong types are errors that name the key), each section checking
its own values in ``__post_init__``.

No ``from __future__ import annotations`` here: ``yaml_load_typed`` reads the annotations as types.
"""

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar, Dict, List, Optional

from pydrake.common.yaml import yaml_load_typed

from grasping.contact_graspnet.losses import LossWeights
from grasping.contact_graspnet.model import MAX_POINTS, MAX_WIDTH
from grasping.ranges import Range, check_ranges, non_finite


def _require(ok: bool, key: str, expected: str, value) -> None:
    if not ok:
        raise ValueError(f"{key}: expected {expected}, got {value!r}")


BIG = 10**9
"""Upper bound of the counts that have no natural one (iterations, steps between logs, ...)."""


@dataclass
class ModelSection:
    """The network: a preset of grasping.train.PRESETS and optional overrides of its scalar fields."""
    RANGES: ClassVar[Dict[str, Range]] = {"n_points": Range(1, MAX_POINTS), "head_hidden": Range(1, MAX_WIDTH),
                                          "head_dropout": Range(0.0, 1.0)}
    preset: str = "cpu_small"
    n_points: Optional[int] = None  # input points per forward pass
    head_hidden: Optional[int] = None  # width of the heads' hidden layer
    head_dropout: Optional[float] = None  # dropout before the heads' last layer

    def __post_init__(self):
        check_ranges(self, "model.")
        _require(self.head_dropout is None or self.head_dropout < 1, "model.head_dropout", "a number in [0, 1)",
                 self.head_dropout)  # half-open: a dropout of 1 zeroes every feature


@dataclass
class DataSection:
    """Dataset folders (grasping.data.scenes), relative to the repository or absolute."""
    RANGES: ClassVar[Dict[str, Range]] = {"val_views": Range(1, BIG), "max_open_files": Range(1, 100_000),
                                          "roll_deg": Range(0.0, 180.0, "degrees")}
    train: List[str] = field(default_factory=lambda: [".cache/grasping/datasets/train"])  # one or more
    val: Optional[str] = None  # None: no validation
    val_views: int = 16  # validation views, drawn once
    max_open_files: int = 64  # scene files kept open
    roll_deg: float = 0.0  # training views turned by up to this about the optical axis (grasping.train.make_batch)

    def __post_init__(self):
        _require(len(self.train) >= 1 and all(isinstance(f, str) and f for f in self.train), "data.train",
                 "one or more dataset folders", self.train)
        check_ranges(self, "data.")


@dataclass
class OptimSection:
    """Adam with a learning rate constant for the first ``decay_start`` fraction of the iterations, then
    decaying exponentially to ``lr_final``; ``lr`` 0 (and ``lr_final`` 0): no step changes the weights."""
    RANGES: ClassVar[Dict[str, Range]] = {
        "batch_size": Range(1, 4096), "iterations": Range(1, BIG), "lr": Range(0.0, 1.0), "lr_final": Range(0.0, 1.0),
        "decay_start": Range(0.0, 1.0), "weight_decay": Range(0.0, 1.0), "grad_clip": Range(0.0, 1e6)}
    batch_size: int = 1
    iterations: int = 10000
    lr: float = 1e-3
    lr_final: float = 1e-4
    decay_start: float = 0.1
    weight_decay: float = 0.0
    grad_clip: float = 10.0  # gradient norm clip, 0: none

    def __post_init__(self):
        check_ranges(self, "optim.")
        if self.lr == 0:  # no steps at all (the weights stay as they start)
            _require(self.lr_final == 0, "optim.lr_final", "0 when optim.lr is 0", self.lr_final)
        else:  # an exponential decay cannot reach 0
            _require(self.lr_final > 0, "optim.lr_final", "> 0 when optim.lr is > 0", self.lr_final)


@dataclass
class TrainConfig:
    """A training run (grasping/configs/*.yaml)."""
    RANGES: ClassVar[Dict[str, Range]] = {
        "seed": Range(0, 2**32 - 1), "threads": Range(0, 1024), "log_every": Range(1, BIG), "val_every": Range(1, BIG),
        "checkpoint_every": Range(1, BIG), "keep_every": Range(0, BIG)}
    name: str = "run"
    seed: int = 0
    device: str = "auto"  # cpu, cuda, cuda:N or auto
    threads: int = 0  # torch threads, 0: torch's default
    model: ModelSection = field(default_factory=ModelSection)
    init: Optional[str] = None  # checkpoint to start from (fine-tuning); the same network, loaded strictly
    data: DataSection = field(default_factory=DataSection)
    optim: OptimSection = field(default_factory=OptimSection)
    loss: LossWeights = field(default_factory=LossWeights)
    log_every: int = 10  # steps between log rows
    val_every: int = 500  # steps between validations
    checkpoint_every: int = 200  # steps between checkpoint_last.pt / train_state.pt
    keep_every: int = 2000  # steps between kept checkpoint_<step>.pt, 0: none
    out: str = ".cache/grasping/runs/{name}"  # output folder; {name} is replaced

    def __post_init__(self):
        # Drake's loader sets the sections field by field after construction: check them again as built.
        for name in ("model", "data", "optim", "loss"):
            setattr(self, name, dataclasses.replace(getattr(self, name)))
        _require(bool(self.name), "name", "a non-empty run name", self.name)
        _require(self.device == "auto" or self.device == "cpu" or self.device.startswith("cuda"), "device",
                 "auto, cpu or cuda[:N]", self.device)
        check_ranges(self)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def _loaded(data: dict, where: str) -> TrainConfig:
    """A TrainConfig from a plain mapping, through the typed loader; errors name ``where`` and the key."""
    if not isinstance(data, dict):
        raise ValueError(f"{where}: expected a mapping of config sections, got {type(data).__name__}")
    section = data.get("data")
    if isinstance(section, dict) and isinstance(section.get("train"), str):
        data = {**data, "data": {**section, "train": [section["train"]]}}  # one folder: a list of one
    try:
        errors = non_finite(data)
        if errors:
            raise ValueError(errors[0])
        loaded = yaml_load_typed(schema=TrainConfig, data=json.dumps(data, allow_nan=False))
        return dataclasses.replace(loaded)  # __post_init__ on the loaded values
    except (RuntimeError, ValueError, TypeError) as exc:
        raise ValueError(f"{where}: {exc}") from None


def load_train_config(path: str | Path | None, overrides: dict | None = None) -> TrainConfig:
    """The config of the file ``path`` (YAML or JSON; None: the defaults) with the sections and keys of
    ``overrides`` (a nested mapping, e.g. {"optim": {"iterations": 10}}) on top; ``out`` has {name} filled in."""
    import yaml

    data: dict = {}
    where = "training config"
    if path is not None:
        where = str(path)
        data = yaml.safe_load(Path(path).read_text()) or {}
        if not isinstance(data, dict):
            raise ValueError(f"{where}: expected a mapping of config sections, got {type(data).__name__}")
    for key, value in (overrides or {}).items():
        data[key] = {**data[key], **value} if isinstance(value, dict) and isinstance(data.get(key), dict) else value
    config = _loaded(data, where)
    return dataclasses.replace(config, out=config.out.format(name=config.name))


def checked_train_config(cfg: dict | TrainConfig, where: str = "training config") -> TrainConfig:
    """``cfg`` (a TrainConfig, or its dict form as load_config gives and callers may have edited) checked."""
    return dataclasses.replace(cfg) if isinstance(cfg, TrainConfig) else _loaded(cfg, where)
