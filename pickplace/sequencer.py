"""The pick sequencer: a Drake system that is only the state machine of one pick attempt.

perceive -> approach -> close the hand -> lift and transport to the bin -> release -> return home -> done.

At PERCEIVE it reads, in turn, the stages wired to its inputs (each a system that computes when read, see
pickplace.experiment.make_pick_diagram): the target's segments (PerceptionSystem), the generated grasps
(grasping.system.GraspGeneratorSystem), the feasible ones (pickplace.feasibility.GraspFilterSystem) and the
plan (pickplace.planner.PickPlannerSystem), stopping at the first stage that gives nothing; so perceiving and
planning take wall time but no simulated time, and each stage's wall time is recorded. The outcome of the
attempt (`AttemptRecord`) says where it stopped; whether the object ended in the bin is judged by the
experiment runner from the plant state.

Ports: inputs `arm.state` (14), `hand.state` (2), `observation` (pickplace.perception.Observation, for the
observer), `segments` (np.ndarray: the target's points 0), `grasps_W` (GraspSet in W), `feasible`
(FilterOutput), `plan` (PlannerOutput); outputs `arm.desired_state` (14) and `hand.width` (1), which connect
to the station's ports of the same names, and `record` (AttemptRecord).
"""
from __future__ import annotations

import dataclasses
import enum
import importlib
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, LeafSystem

from grasping.types import GraspSet
from pickplace.feasibility import FilterOutput
from pickplace.perception import Observation
from pickplace.planner import PlannerOutput, concatenate, plan_joint_motion
from pickplace.planning_scene import PlanningScene
from pickplace.reasoning import Decision
from pickplace.scenario import GraspGeneratorConfig, PlannerConfig, check_generator_name

OPEN_WIDTH = 0.08  # [m]
CLOSE_TIME = 1.0  # [s] of simulated time given to the fingers to close
RELEASE_TIME = 0.6  # [s] to open the hand over the bin
EMPTY_HAND_WIDTH = 0.004  # [m] fingers closer than this hold nothing
SETTLE_TIME = 0.05  # [s] before perceiving


class Mode(enum.IntEnum):
    PERCEIVE = 0
    TO_GRASP = 1
    CLOSE = 2
    TRANSPORT = 3
    RELEASE = 4
    RETURN = 5
    DONE = 6


class Cause(str, enum.Enum):
    """Where an attempt ended. EXECUTED: the whole motion ran; the runner decides success."""
    EXECUTED = "executed"
    NO_GRASP_ON_TARGET = "no_grasp_on_target"
    NONE_FEASIBLE = "none_feasible"
    PLANNING_FAILED = "planning_failed"
    MISSED = "missed"
    NOT_VISIBLE = "target_not_visible"


@dataclass
class AttemptRecord:
    """What the sequencer did in one attempt; times are wall seconds unless named sim_."""
    target: str
    cause: str = ""
    visible_points: int = 0
    grasps: int = 0  # generated on the target
    feasible: int = 0
    plans_tried: int = 0
    grasp: dict = field(default_factory=dict)  # the executed grasp: score, width, X_WG (4x4 list)
    hand_width_after_close: float = float("nan")  # [m]
    hand_width_after_lift: float = float("nan")  # [m]
    lift_height: float = float("nan")  # [m] used for this attempt
    timings: dict[str, float] = field(default_factory=dict)  # perceive, generate, filter, plan, return_plan
    sim_times: dict[str, float] = field(default_factory=dict)  # simulated time at which each mode began
    reasons: dict[str, int] = field(default_factory=dict)  # filter rejections by reason
    plan_failures: list[str] = field(default_factory=list)

    def to_json(self) -> dict:
        return dataclasses.asdict(self)


@dataclass
class _State:
    mode: Mode = Mode.PERCEIVE
    mode_start: float = 0.0
    trajectory: object = None  # q(t) played from `trajectory_start`
    trajectory_start: float = 0.0
    second: object = None  # lift + transport, played after CLOSE
    lift_end: float = 0.0  # [s] into `second` where the lift ends
    hand: float = OPEN_WIDTH
    q_hold: np.ndarray | None = None
    record: AttemptRecord | None = None


def make_grasp_generator(config: GraspGeneratorConfig, kind: str | None = None):
    """A generator with ``predict(points_C, segments, seed=, up_C=) -> GraspSet`` for `kind` (default
    config.kind): contact_graspnet (the shipped or configured checkpoint), antipodal, or ``module:Name``:
    ``Name()`` from the importable ``module`` (no arguments; it must have a ``predict`` method)."""
    kind = check_generator_name(kind or config.kind)
    if kind == "antipodal":
        from grasping.antipodal import AntipodalGenerator
        return AntipodalGenerator(max_grasps=config.max_grasps)
    if kind == "contact_graspnet":
        from grasping.contact_graspnet.inference import ContactGraspNetGenerator
        from grasping.rescore import GraspRescorer
        rescorer = GraspRescorer.from_checkpoint(config.rescorer or None) if config.rescore else None
        return ContactGraspNetGenerator.from_checkpoint(config.checkpoint or None, rescorer=rescorer,
                                                        **config.inference.given())
    module_name, name = kind.split(":")
    try:
        factory = getattr(importlib.import_module(module_name), name)
    except ImportError as exc:
        raise ValueError(f"grasp generator {kind!r}: cannot import module {module_name!r} ({exc}; is it installed "
                         "or on PYTHONPATH?)") from exc
    except AttributeError as exc:
        raise ValueError(f"grasp generator {kind!r}: module {module_name!r} has no {name!r}") from exc
    generator = factory()
    if not callable(getattr(generator, "predict", None)):
        raise ValueError(f"grasp generator {kind!r}: {name}() returned a {type(generator).__name__} without a "
                         "predict(points_C, segments, seed, up_C) method")
    return generator


class PickSequencer(LeafSystem):
    """Drives one pick of `target` from the stages wired to its inputs (see the module docstring)."""

    def __init__(self, scene: PlanningScene, target: str, q_home, planner: PlannerConfig | None = None,
                 period: float = 0.01, min_visible_points: int = 30,
                 observer: Callable[[Decision], None] | None = None):
        """`scene`, `planner`: for the motion home after the attempt. `observer`: called with the attempt's
        Decision (pickplace.reasoning) once it has perceived and planned or given up; None: no Decision is
        made (and the observation is not read for it)."""
        super().__init__()
        self._scene, self._planner = scene, planner or PlannerConfig()
        self._target, self._q_home = target, np.asarray(q_home, float)
        self._min_visible = min_visible_points
        self._observer = observer
        self.DeclareVectorInputPort("arm.state", 14)
        self.DeclareVectorInputPort("hand.state", 2)
        self.DeclareAbstractInputPort("observation", AbstractValue.Make(
            Observation(np.zeros((0, 3)), np.zeros((0, 3), np.uint8), np.zeros(0, np.int64), [], RigidTransform())))
        self.DeclareAbstractInputPort("segments", AbstractValue.Make(np.zeros(0, np.int64)))
        self.DeclareAbstractInputPort("grasps_W", AbstractValue.Make(GraspSet.empty("W")))
        self.DeclareAbstractInputPort("feasible", AbstractValue.Make(FilterOutput.empty()))
        self.DeclareAbstractInputPort("plan", AbstractValue.Make(PlannerOutput()))
        self._state_index = self.DeclareAbstractState(AbstractValue.Make(_State(record=AttemptRecord(target))))
        deps = {self.time_ticket(), self.abstract_state_ticket(self._state_index)}
        self.DeclareVectorOutputPort("arm.desired_state", 14, self._calc_arm, prerequisites_of_calc=deps)
        self.DeclareVectorOutputPort("hand.width", 1, self._calc_hand, prerequisites_of_calc=deps)
        self.DeclareAbstractOutputPort("record", lambda: AbstractValue.Make(AttemptRecord(target)),
                                       self._calc_record, prerequisites_of_calc=deps)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)

    # -- outputs ------------------------------------------------------------------------------

    def _state(self, context) -> _State:
        return context.get_abstract_state(self._state_index).get_value()

    def _calc_arm(self, context, output: BasicVector):
        s = self._state(context)
        if s.trajectory is not None:
            t = np.clip(context.get_time() - s.trajectory_start, s.trajectory.start_time(), s.trajectory.end_time())
            q = s.trajectory.value(t).ravel()
            v = s.trajectory.EvalDerivative(t, 1).ravel() if t < s.trajectory.end_time() else np.zeros(7)
            output.SetFromVector(np.concatenate([q, v]))
        else:
            q = s.q_hold if s.q_hold is not None else self.get_input_port(0).Eval(context)[:7]
            output.SetFromVector(np.concatenate([q, np.zeros(7)]))

    def _calc_hand(self, context, output: BasicVector):
        output.SetFromVector([self._state(context).hand])

    def _calc_record(self, context, output):
        output.set_value(self._state(context).record)

    def is_done(self, context) -> bool:
        return self._state(context).mode == Mode.DONE

    # -- the state machine -------------------------------------------------------------------------

    def _update(self, context, state):
        s = dataclasses.replace(self._state(context))
        s.record = dataclasses.replace(s.record)
        t = context.get_time()
        q = self.get_input_port(0).Eval(context)[:7]
        width = self.get_input_port(1).Eval(context)[0]
        if s.q_hold is None:
            s.q_hold = q.copy()
        trajectory_done = s.trajectory is not None and t - s.trajectory_start >= s.trajectory.end_time()

        if s.mode == Mode.PERCEIVE and t - s.mode_start >= SETTLE_TIME:
            self._perceive_and_plan(context, s, q, t)
        elif s.mode == Mode.TO_GRASP and trajectory_done:
            self._enter(s, Mode.CLOSE, t, hold=s.trajectory)
            s.hand = 0.0
        elif s.mode == Mode.CLOSE and t - s.mode_start >= CLOSE_TIME:
            s.record.hand_width_after_close = float(width)
            if width < EMPTY_HAND_WIDTH:
                s.record.cause = Cause.MISSED.value
                s.hand = OPEN_WIDTH
                self._go_home(s, q, t)
            else:
                self._enter(s, Mode.TRANSPORT, t)
                s.trajectory, s.trajectory_start = s.second, t
        elif s.mode == Mode.TRANSPORT:
            if np.isnan(s.record.hand_width_after_lift) and t - s.trajectory_start >= s.lift_end:
                s.record.hand_width_after_lift = float(width)
            if trajectory_done:
                self._enter(s, Mode.RELEASE, t, hold=s.trajectory)
                s.hand = OPEN_WIDTH
        elif s.mode == Mode.RELEASE and t - s.mode_start >= RELEASE_TIME:
            s.record.cause = s.record.cause or Cause.EXECUTED.value
            self._go_home(s, q, t)
        elif s.mode == Mode.RETURN and (s.trajectory is None or trajectory_done):
            self._enter(s, Mode.DONE, t, hold=s.trajectory)
        state.get_mutable_abstract_state(self._state_index).set_value(s)

    def _enter(self, s: _State, mode: Mode, t: float, hold=None):
        if hold is not None:
            s.q_hold = hold.value(hold.end_time()).ravel()
            s.trajectory = None
        s.mode, s.mode_start = mode, t
        s.record.sim_times[mode.name.lower()] = round(t, 4)

    def _go_home(self, s: _State, q, t):
        t0 = time.perf_counter()
        home = plan_joint_motion(self._scene, q, self._q_home, self._planner)
        s.record.timings["return_plan"] = time.perf_counter() - t0
        self._enter(s, Mode.RETURN, t)
        s.q_hold = q.copy()
        s.trajectory = home.trajectory if home.success else None
        s.trajectory_start = t

    def _finish(self, s: _State, cause: Cause, t: float, q):
        s.record.cause = cause.value
        s.q_hold = q.copy()
        self._enter(s, Mode.DONE, t)

    def _read(self, context, port: str, record: AttemptRecord, timing: str):
        """Reads input `port` (its stage computes now) and records the wall time it took under `timing`."""
        t0 = time.perf_counter()
        value = self.GetInputPort(port).Eval(context)
        record.timings[timing] = time.perf_counter() - t0
        return value

    def _perceive_and_plan(self, context, s: _State, q, t):
        record = s.record
        segments = self._read(context, "segments", record, "perceive")
        record.visible_points = int((segments == 0).sum())
        if record.visible_points < self._min_visible:
            return self._finish(s, Cause.NOT_VISIBLE, t, q)

        grasps_W: GraspSet = self._read(context, "grasps_W", record, "generate")
        grasps_W = grasps_W.select(grasps_W.segment_ids == 0)
        record.grasps = len(grasps_W)
        if len(grasps_W) == 0:
            self._observe(context, t, segments)
            return self._finish(s, Cause.NO_GRASP_ON_TARGET, t, q)

        found: FilterOutput = self._read(context, "feasible", record, "filter")
        record.lift_height = found.config.lift_height
        record.feasible = len(found.result.feasible)
        record.reasons = found.result.counts()
        if not found.result.feasible:
            self._observe(context, t, segments, grasps_W)
            return self._finish(s, Cause.NONE_FEASIBLE, t, q)

        planned: PlannerOutput = self._read(context, "plan", record, "plan")
        record.plans_tried = planned.tried
        record.plan_failures = list(planned.failures)
        if not planned.success:
            self._observe(context, t, segments, grasps_W)
            return self._finish(s, Cause.PLANNING_FAILED, t, q)

        candidate, parts = planned.candidate, planned.plan.segments
        record.grasp = {"score": candidate.score, "width": candidate.width, "twin": candidate.twin,
                        "X_WG": np.asarray(candidate.X_WG).round(5).tolist()}
        s.trajectory = concatenate([parts["transit"].trajectory, parts["approach"].trajectory])
        s.second = concatenate([parts["lift"].trajectory, parts["transport"].trajectory])
        s.lift_end = parts["lift"].duration
        s.trajectory_start = t
        s.hand = candidate.opening  # the opening the filter checked
        self._observe(context, t, segments, grasps_W, candidate, (s.trajectory, s.second))
        self._enter(s, Mode.TO_GRASP, t)

    def _observe(self, context, t, segments, grasps_W: GraspSet | None = None, candidate=None,
                 trajectories=None) -> None:
        """Hand the observer (if any) what this attempt saw and chose, in W; the hand's path sampled every 0.1 s
        of the planned trajectories."""
        if self._observer is None:
            return
        seen: Observation = self.GetInputPort("observation").Eval(context)
        paths = [None, None]
        plant, ctx = self._scene.plant, self._scene.plant_context
        q_kept = plant.GetPositions(ctx)  # the planners' kinematics context is left as it was
        for i, traj in enumerate(trajectories or ()):
            times = np.linspace(traj.start_time(), traj.end_time(), max(2, int(traj.end_time() * 10) + 1))
            paths[i] = np.array([self._scene.X_WG(traj.value(u).ravel()).translation() for u in times])
        plant.SetPositions(ctx, q_kept)
        self._observer(Decision(
            time=t, points_W=seen.points_W, segments=np.where(segments == 0, 0, -1), grasps_W=grasps_W,
            X_WG=None if candidate is None else np.asarray(candidate.X_WG), opening=0.0 if candidate is None
            else candidate.opening, approach_W=paths[0], carry_W=paths[1]))
