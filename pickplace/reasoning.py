"""Meshcat pictures of what the robot saw and chose in each attempt: the observed cloud (the target's points
in colour, the rest grey), the generator's best grasps as gripper outlines coloured by score, the grasp the
filter and planner chose (thick, red) and the planned path of the hand (the approach, then the lift and the
transport to the bin), all in the world frame W.

:class:`PickSequencer` hands a :class:`Decision` to its ``observer`` when it has perceived and planned (or
given up); :class:`ReasoningDrawer` draws it under ``/reasoning/<attempt>`` and, in a recording, shows it from
that moment to the end of the attempt. A scenario switches each picture with ``reasoning`` (ReasoningConfig);
with no Meshcat, or every picture off, no observer is made and the sequencer computes nothing for it.
"""

import typing
from dataclasses import dataclass

import numpy as np
from pydrake.geometry import Meshcat, Rgba

from grasping.draw import draw_cloud, draw_grasps
from grasping.gripper import COMMAND_MARGIN
from grasping.ranges import Range
from grasping.types import GraspSet

PREFIX = "/reasoning"


@dataclass
class ReasoningConfig:
    """What Meshcat shows of each attempt's decision (live and in recorded playbacks)."""
    RANGES: typing.ClassVar[dict[str, Range]] = {"candidates": Range(0, 200), "max_points": Range(0, 10**6),
                                                  "point_size": Range(0.0, 0.05, "m", open_lo=True)}
    # The observed cloud, at most max_points of it (a seeded draw), target in colour.
    cloud: bool = True
    max_points: int = 20000
    point_size: float = 0.004  # [m]
    # The generator's best grasps on the target as gripper outlines at their opening, coloured by score
    # (viridis: yellow = best); 0: none.
    candidates: int = 10
    # The chosen grasp (thick, red).
    chosen: bool = True
    # The hand's planned path: the approach (red) and the lift and transport (green).
    path: bool = True

    def any(self) -> bool:
        return self.cloud or self.candidates > 0 or self.chosen or self.path


@dataclass
class Decision:
    """What one attempt perceived and chose, in W, at simulated time ``time`` [s]. ``grasps_W``: the
    generator's grasps on the target, best first; ``X_WG``: the chosen grasp (None: none was planned);
    ``opening`` [m]: the hand's commanded opening for it; ``approach_W`` (K, 3) and ``carry_W`` (M, 3): hand
    positions along the planned approach and along the lift and transport."""
    time: float
    points_W: np.ndarray
    segments: np.ndarray
    grasps_W: GraspSet | None = None
    X_WG: np.ndarray | None = None
    opening: float = 0.0
    approach_W: np.ndarray | None = None
    carry_W: np.ndarray | None = None


def make_observer(meshcat: Meshcat | None, config: ReasoningConfig, name: str) -> "ReasoningDrawer | None":
    """The sequencer's observer for the attempt ``name``, or None (no Meshcat, or nothing to show)."""
    return ReasoningDrawer(meshcat, config, name) if meshcat is not None and config.any() else None


class ReasoningDrawer:
    """The ``observer`` of a PickSequencer: draws each Decision under ``/reasoning/<name>``; :meth:`hide`
    ends it (at ``time`` in a recording)."""

    def __init__(self, meshcat: Meshcat, config: ReasoningConfig, name: str):
        self.meshcat, self.config, self.path = meshcat, config, f"{PREFIX}/{name}"

    def __call__(self, decision: Decision) -> None:
        c, m, path = self.config, self.meshcat, self.path
        m.Delete(path)
        if c.cloud and len(decision.points_W):
            points, segments = decision.points_W, decision.segments
            if len(points) > c.max_points:
                keep = np.sort(np.random.default_rng(0).choice(len(points), c.max_points, replace=False))
                points, segments = points[keep], segments[keep]
            draw_cloud(m, f"{path}/cloud", points, segments=np.where(segments == 0, 0, -1),
                       point_size=c.point_size)
        grasps = decision.grasps_W
        if c.candidates > 0 and grasps is not None and len(grasps):
            draw_grasps(m, f"{path}/candidates", grasps, count=c.candidates, chosen=None)
        if c.chosen and decision.X_WG is not None:  # drawn at the opening the hand was commanded
            chosen = GraspSet(np.asarray(decision.X_WG)[None], [max(decision.opening - COMMAND_MARGIN, 0.0)], [1.0],
                              np.asarray(decision.X_WG)[None, :3, 3], [0], "W")
            draw_grasps(m, f"{path}/chosen", chosen, count=1, chosen=0)
        if c.path:
            for part, points, rgba in (("approach", decision.approach_W, Rgba(0.9, 0.2, 0.2, 1.0)),
                                       ("carry", decision.carry_W, Rgba(0.2, 0.8, 0.3, 1.0))):
                if points is not None and len(points) > 1:
                    m.SetLine(f"{path}/path/{part}", np.asarray(points, float).T, 3.0, rgba)
        m.SetProperty(path, "visible", False, 0.0)  # in a playback: hidden until this attempt decided
        m.SetProperty(path, "visible", True, decision.time)

    def hide(self, time: float) -> None:
        self.meshcat.SetProperty(self.path, "visible", False, time)
