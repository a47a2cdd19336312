"""Contact-GraspNet's inference settings (:class:`InferenceConfig`), the one place they are declared: the
generator (:mod:`grasping.contact_graspnet.inference`) runs with them, checkpoints carry them, scenarios,
evaluation and the service override single fields. No torch here: a scenario file is checked without it."""

from __future__ import annotations

import argparse
import dataclasses
import typing

from grasping.ranges import Range, check_ranges

PRECISIONS = ("auto", "float32", "bfloat16")
NORM_STATISTICS = ("running", "view")  # ContactGraspNet.forward(statistics=...); no torch here


@dataclasses.dataclass
class InferenceConfig:
    """Every setting of :class:`ContactGraspNetGenerator` (the module docstring says what each step does; the
    generator's docstring why each default). Units: m, degrees. A checkpoint carries the settings it is meant
    to run with in its metadata (``inference``, :func:`checkpoint_inference`); ``from_checkpoint`` starts
    from them, a scenario's ``grasp_generator.inference`` and keyword arguments override single fields."""
    RANGES: typing.ClassVar[dict[str, Range]] = {
        "score_threshold": Range(0.0, 1.0), "fallback_threshold": Range(0.0, 1.0), "max_grasps": Range(1, 10**6),
        "min_grasps": Range(0, 10000), "min_points": Range(1, 10**6), "keep_best": Range(0, 10000),
        "forward_passes": Range(1, 64), "region_edge": Range(0.0, 5.0, "m", open_lo=True),
        "width_quantile": Range(0.0, 1.0, open_lo=True), "voxel": Range(0.0, 0.02, "m"),
        "shadow_depth": Range(0.0, 0.2, "m"), "own_shadow_depth": Range(0.0, 0.2, "m"),
        "top_down_weight": Range(0.0, 100.0), "reorient_deg": Range(0.0, 90.0, "deg"),
        "level_deg": Range(0.0, 90.0, "deg"), "seat_depth": Range(0.0, 0.05, "m")}
    # The paper's selection: contacts scoring above score_threshold, above fallback_threshold for an object
    # with fewer than min_grasps; at most max_grasps per object (farthest-point sampled).
    score_threshold: float = 0.23
    fallback_threshold: float = 0.19
    max_grasps: int = 150
    min_grasps: int = 5
    # Fewer distinct finite points than this (per local region): no grasps.
    min_points: int = 50
    # An object with fewer than min_grasps above fallback_threshold keeps this many best contacts (0: the paper).
    keep_best: int = 20
    # Grouped MLP blocks: auto = bfloat16 on CPUs with AMX, float32 elsewhere.
    precision: str = "auto"
    # Batch-norm statistics: the running ones (the paper's eval mode) or each cloud's own ("view"), as a network
    # trained on one cloud per batch learned them (the network's module docstring).
    norm_statistics: str = "running"
    # Resamplings of the cloud run as one batch and pooled.
    forward_passes: int = 1
    # Run the network on each known segment's cube (the paper's local regions) instead of the whole cloud.
    local_regions: bool = False
    region_edge: list[float] = dataclasses.field(default_factory=lambda: [0.3, 0.6])  # [m] min, max cube edge
    # None: each width from its most confident bin (the paper); q in (0, 1): the bins' upper q-quantile.
    width_quantile: typing.Optional[float] = None
    # [m] voxel grid of the cloud that the steps after the network read (0: every point).
    voxel: float = 0.003
    refine_widths: bool = True
    cloud_check: bool = True
    shadow_depth: float = 0.04  # [m]
    own_shadow_depth: float = 0.01  # [m]
    top_down_weight: float = 2.0
    reorient_deg: float = 60.0
    level_deg: float = 30.0
    seat_depth: float = 0.015  # [m]

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value, kind = getattr(self, f.name), _KINDS[f.name]
            if kind is bool and not isinstance(value, bool):
                raise ValueError(f"{f.name}: expected true or false, got {value!r}")
            if kind is int and (isinstance(value, bool) or not isinstance(value, int)):
                raise ValueError(f"{f.name}: expected an integer, got {value!r}")
            if kind is str and not isinstance(value, str):
                raise ValueError(f"{f.name}: expected a string, got {value!r}")
            if kind is float and value is None and f.name not in _OPTIONAL:  # numbers: check_ranges below
                raise ValueError(f"{f.name}: expected a finite number, got None")
        if not isinstance(self.region_edge, (list, tuple)) or len(self.region_edge) != 2:
            raise ValueError(f"region_edge: expected [min, max] in m, got {self.region_edge!r}")
        self.region_edge = [float(x) if isinstance(x, (int, float)) and not isinstance(x, bool) else x
                            for x in self.region_edge]
        check_ranges(self)
        if self.width_quantile is not None and not self.width_quantile < 1:
            raise ValueError(f"width_quantile: expected null or > 0 and < 1, got {self.width_quantile}")
        if self.fallback_threshold > self.score_threshold:
            raise ValueError(f"fallback_threshold: expected <= score_threshold ({self.score_threshold}), got "
                             f"{self.fallback_threshold}")
        if self.region_edge[0] > self.region_edge[1]:
            raise ValueError(f"region_edge: expected [min, max] with min <= max [m], got {self.region_edge}")
        if self.precision not in PRECISIONS:
            raise ValueError(f"precision: expected one of {', '.join(PRECISIONS)}, got {self.precision!r}")
        if self.norm_statistics not in NORM_STATISTICS:
            raise ValueError(f"norm_statistics: expected one of {', '.join(NORM_STATISTICS)}, got "
                             f"{self.norm_statistics!r}")

    def network_alone(self) -> InferenceConfig:
        """These settings without any step after the network's own selection: one pass, its own widths, no
        cloud check, top-down preference, turned copies, seating or best-contacts fallback (the paper)."""
        return dataclasses.replace(self, forward_passes=1, keep_best=0, refine_widths=False, cloud_check=False,
                                   top_down_weight=0.0, reorient_deg=0.0, level_deg=0.0, seat_depth=0.0)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, values: dict, base: InferenceConfig | None = None, where: str = "") -> InferenceConfig:
        """``base`` (default: the class defaults) with the fields of ``values`` replaced; unknown names and bad
        values are a ValueError naming ``where`` and the field."""
        if not isinstance(values, dict):
            raise ValueError(f"{where or 'inference'}: expected a mapping of settings, got {type(values).__name__}")
        unknown = sorted(set(values) - set(_KINDS))
        if unknown:
            raise ValueError(f"{where}{unknown[0]}: not an inference setting (known: {', '.join(_KINDS)})")
        try:
            return dataclasses.replace(base or cls(), **values)
        except ValueError as e:
            raise ValueError(f"{where}{e}") from None


_HINTS = {name: hint for name, hint in typing.get_type_hints(InferenceConfig).items() if name != "RANGES"}
_OPTIONAL = {name for name, hint in _HINTS.items() if type(None) in typing.get_args(hint)}
_KINDS = {name: float if name in _OPTIONAL else hint if hint in (bool, int, float, str) else None
          for name, hint in _HINTS.items()}

InferenceOverrides = dataclasses.make_dataclass(
    "InferenceOverrides",
    [(name, typing.Optional[hint], dataclasses.field(default=None)) for name, hint in _HINTS.items()],
    namespace={"RANGES": InferenceConfig.RANGES,
               "given": lambda self: {k: v for k, v in dataclasses.asdict(self).items() if v is not None},
               "__doc__": "InferenceConfig's fields, each None (= the checkpoint's setting) unless given: what a "
                          "scenario's grasp_generator.inference holds. given() -> the fields set."})
InferenceOverrides.__module__ = __name__


def checkpoint_inference(metadata: dict, where: str = "") -> InferenceConfig:
    """The settings a checkpoint carries (its ``metadata["inference"]``, fields not given at their defaults);
    the class defaults for a checkpoint without them (trained before they were stored, never calibrated)."""
    return InferenceConfig.from_dict(metadata.get("inference", {}), where=where)


def add_inference_arguments(parser) -> None:
    """One command-line option per InferenceConfig field (``--forward-passes 8``, ``--no-cloud-check``, ...),
    each unset by default (= the checkpoint's setting); :func:`inference_arguments` collects those given."""
    group = parser.add_argument_group("Contact-GraspNet inference settings (default: the checkpoint's; "
                                      "grasping.contact_graspnet.settings.InferenceConfig)")
    for name, hint in _HINTS.items():
        flag, dest = "--" + name.replace("_", "-"), f"inference_{name}"
        if hint is bool:
            group.add_argument(flag, dest=dest, action=argparse.BooleanOptionalAction, default=None)
        elif name == "region_edge":
            group.add_argument(flag, dest=dest, type=float, nargs=2, metavar=("MIN", "MAX"), default=None)
        elif name in ("precision", "norm_statistics"):
            group.add_argument(flag, dest=dest, choices=PRECISIONS if name == "precision" else NORM_STATISTICS,
                               default=None)
        else:
            group.add_argument(flag, dest=dest, type=int if hint is int else float, default=None)


def inference_arguments(args) -> dict:
    """The inference settings given on the command line (see :func:`add_inference_arguments`)."""
    return {k[len("inference_"):]: (list(v) if isinstance(v, (list, tuple)) else v)
            for k, v in vars(args).items() if k.startswith("inference_") and v is not None}
