"""Joint-space motion planning for the Panda on a PlanningScene.

Free-space motions (`plan_joint_motion`): Drake's KinematicTrajectoryOptimization (a B-spline q(s),
s in [0, 1], and its duration T) with the URDF's position, velocity and acceleration
(`drake:acceleration`) limits, zero velocity at both ends, minimum duration + path length cost, solved by
SNOPT in rounds:

1. without collision constraints (fast), then a dense check of the result;
2. if the dense check fails: MinimumDistanceLowerBoundConstraint (on the scene's
   SceneGraphCollisionChecker, so checker-only shapes count) at `collision_samples` values of s, bound
   `min_clearance + collision_margin`, warm-started; after each solve the dense check adds constraints
   at the s values where the clearance was too small, up to `max_refinements` rounds;
3. the same from a second initial guess (through the nominal configuration);
4. fallback: RRT-Connect over the collision checker (padding = min_clearance + 2 mm) with shortcutting,
   then the trajectory optimisation seeded with that path, else the path itself timed as joint-space
   line segments with cubic (zero end velocity) timing.

Within 10 % of the duration from either end the clearance bound drops to that end's own clearance
(minus 1 mm), so that an end next to an object (a pre-grasp) is allowed, but never approached closer.
Time: each initial guess gets at most `kto_attempt_time` (and 40 % / 50 % of what is left), the RRT the
rest. SNOPT is stopped at the deadline by a zero cost that raises (Drake turns the exception into a
termination), so a query overruns `time_limit` only by the final dense check. Budgets are CPU seconds of
this process (`time.process_time`), not wall-clock: other jobs on the machine do not shorten a query, so
the same seed gives the same plan however loaded the machine is.

Straight-line Cartesian motions (`plan_cartesian_line`): IK at poses every `cartesian_step` along the
line, each seeded from the previous solution with a joint-distance cost (continuity), a cubic spline
through them timed with a minimum-jerk profile and scaled to the velocity/acceleration limits.

Every returned trajectory is checked densely (`validate_trajectory`): joint steps <= check_joint_step and
hand travel <= check_cartesian_step between samples; clearance, position, velocity and acceleration
limits. Unreachable goals return a PlanResult with success False and a reason; nothing raises for them,
and each query stops within `time_limit`.

`plan_pick` chains: current -> pre-grasp (free), pre-grasp -> grasp (line), grasp -> lift (line),
lift -> drop above the bin (free) into one time-parametrised trajectory (a CompositeTrajectory whose
derivative is q'(t)), to feed `TrajectorySource(traj, output_derivative_order=1)` into the station's
`arm.desired_state`. The observed scene enters the free motions as checker-only boxes (columns of the
cloud per segment, `planning_scene.segment_columns`), without the target's for the transport, which
carries the held object as a box on the hand (`held_object_box`).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import BsplineBasis, RigidTransform, RotationMatrix
from pydrake.multibody.inverse_kinematics import MinimumDistanceLowerBoundConstraint
from pydrake.planning import KinematicTrajectoryOptimization
from pydrake.solvers import SnoptSolver, SolverOptions
from pydrake.systems.framework import LeafSystem
from pydrake.trajectories import BsplineTrajectory, CompositeTrajectory, PiecewisePolynomial

from pickplace.feasibility import FilterOutput, GraspCandidate, solve_ik
from pickplace.planning_scene import PlanningScene, segment_columns
from pickplace.scenario import PlannerConfig

LIMIT_TOLERANCE = 1e-6  # relative slack when validating velocity / acceleration limits
_DEADLINE_MESSAGE = "pickplace planner: time limit reached"


# ------------------------------------------------------------------------------------------------
# Results.


@dataclass
class PlanResult:
    """One planning query. `trajectory` is q(t) (7 rows) when `success`; `reason` says why not."""
    success: bool
    reason: str  # "ok" or e.g. start_in_collision, goal_in_collision, goal_out_of_limits, ik_failed, ...
    trajectory: object = None  # pydrake Trajectory (BsplineTrajectory / PiecewisePolynomial), t from 0
    method: str = ""  # kto | kto_retry | rrt_connect+kto | rrt_connect | cartesian | none
    timings: dict[str, float] = field(default_factory=dict)  # [s]
    min_clearance: float = float("nan")  # [m] smallest clearance over the dense check
    attempts: list[str] = field(default_factory=list)  # what was tried, in order

    @property
    def duration(self) -> float:
        return 0.0 if self.trajectory is None else self.trajectory.end_time() - self.trajectory.start_time()


@dataclass
class Validation:
    ok: bool
    reason: str
    min_clearance: float
    samples: int
    bad_s: np.ndarray  # normalised times (t / T) of the samples that failed the clearance check


@dataclass
class PickPlan:
    """current -> pre-grasp -> grasp -> lift -> drop; `trajectory` is all of it, t from 0."""
    success: bool
    reason: str
    segments: dict[str, PlanResult] = field(default_factory=dict)  # transit, approach, lift, transport
    trajectory: object = None  # CompositeTrajectory
    segment_times: dict[str, tuple[float, float]] = field(default_factory=dict)  # [s] start, end
    timings: dict[str, float] = field(default_factory=dict)  # [s] per stage
    q_drop: np.ndarray | None = None


class _Deadline:
    """A budget of CPU seconds of this process (see the module docstring: load-independent)."""

    def __init__(self, seconds: float):
        self.t_end = time.process_time() + seconds

    @property
    def left(self) -> float:
        return self.t_end - time.process_time()

    @property
    def expired(self) -> bool:
        return self.left <= 0


# ------------------------------------------------------------------------------------------------
# Dense validation.


def _limits(scene: PlanningScene, config: PlannerConfig):
    return (scene.q_lower, scene.q_upper, scene.v_limit * config.velocity_scale,
            scene.a_limit * config.acceleration_scale)


def sample_times(scene: PlanningScene, traj, joint_step: float = 0.01, cartesian_step: float = 0.01) -> np.ndarray:
    """Times at which consecutive samples differ by <= joint_step [rad] in every joint and the hand
    travels <= cartesian_step [m]."""
    t0, t1 = traj.start_time(), traj.end_time()
    if t1 <= t0:
        return np.array([t0])
    ts = np.linspace(t0, t1, 64)
    for _ in range(12):
        Q = np.column_stack([traj.value(t).ravel() for t in ts])
        P = np.column_stack([scene.X_WG(Q[:, k]).translation() for k in range(Q.shape[1])])
        dq = np.max(np.abs(np.diff(Q, axis=1)), axis=0)
        dp = np.linalg.norm(np.diff(P, axis=1), axis=0)
        # Margin: the step bounds must hold between the checked samples, so refine to ~60 % of them.
        factor = np.maximum(dq / (0.6 * joint_step), dp / (0.6 * cartesian_step))
        if np.all(factor <= 1.0):
            return ts
        new = [ts[:1]]
        for k, f in enumerate(factor):
            n = max(1, int(np.ceil(f)))
            new.append(np.linspace(ts[k], ts[k + 1], n + 1)[1:])
        ts = np.concatenate(new)
    return ts


def validate_trajectory(scene: PlanningScene, traj, config: PlannerConfig | None = None,
                        min_clearance: float | None = None, end_relief: float = 0.0,
                        q_start=None, q_goal=None) -> Validation:
    """Dense check of q(t): clearance >= min_clearance (default config.min_clearance) everywhere,
    position, velocity and acceleration limits, and the end points (to 1e-3 rad) when given.

    `end_relief` (a fraction of the duration): within that much of either end the clearance bound is
    lowered to the end configuration's own clearance (minus 1 mm), for ends that sit close to the scene
    by design (a pre-grasp next to other objects).
    """
    config = config or PlannerConfig()
    bound = config.min_clearance if min_clearance is None else min_clearance
    lo, hi, vmax, amax = _limits(scene, config)
    ts = sample_times(scene, traj, config.check_joint_step, config.check_cartesian_step)
    T0, T = traj.start_time(), max(traj.end_time() - traj.start_time(), 1e-9)
    Q = np.column_stack([traj.value(t).ravel() for t in ts])
    if q_start is not None and np.max(np.abs(Q[:, 0] - q_start)) > 1e-3:
        return Validation(False, "start_mismatch", float("nan"), len(ts), np.zeros(0))
    if q_goal is not None and np.max(np.abs(Q[:, -1] - q_goal)) > 1e-3:
        return Validation(False, "goal_mismatch", float("nan"), len(ts), np.zeros(0))
    if np.any(Q < lo[:, None] - 1e-6) or np.any(Q > hi[:, None] + 1e-6):
        return Validation(False, "position_limit", float("nan"), len(ts), np.zeros(0))
    vdot = traj.MakeDerivative()
    adot = vdot.MakeDerivative()
    # Limits on a finer uniform grid too: the dense samples are spaced by joint travel, not time.
    tv = np.union1d(ts, np.linspace(T0, T0 + T, 400))
    V = np.column_stack([vdot.value(t).ravel() for t in tv])
    A = np.column_stack([adot.value(t).ravel() for t in tv])
    if np.any(np.abs(V) > vmax[:, None] * (1 + LIMIT_TOLERANCE) + 1e-9):
        return Validation(False, "velocity_limit", float("nan"), len(ts), np.zeros(0))
    if np.any(np.abs(A) > amax[:, None] * (1 + LIMIT_TOLERANCE) + 1e-9):
        return Validation(False, "acceleration_limit", float("nan"), len(ts), np.zeros(0))
    d = np.array([scene.clearance(Q[:, k], influence=max(0.05, bound + 0.02)) for k in range(Q.shape[1])])
    bounds = np.full(len(ts), bound)
    if end_relief > 0:
        s = (ts - T0) / T
        bounds[s <= end_relief] = min(bound, d[0] - 1e-3)
        bounds[s >= 1.0 - end_relief] = np.minimum(bounds[s >= 1.0 - end_relief], d[-1] - 1e-3)
    bad = d < bounds
    if np.any(bad):
        return Validation(False, "collision", float(d.min()), len(ts), (ts[bad] - T0) / T)
    return Validation(True, "ok", float(d.min()), len(ts), np.zeros(0))


# ------------------------------------------------------------------------------------------------
# Free-space motion: trajectory optimisation, retries, RRT-Connect fallback.


def _path_guess(basis: BsplineBasis, waypoints: list[np.ndarray], duration: float) -> BsplineTrajectory:
    """B-spline whose control points follow the piecewise-linear path through `waypoints` evenly."""
    W = np.column_stack(waypoints)
    seg = np.linalg.norm(np.diff(W, axis=1), axis=0)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    n = basis.num_basis_functions()
    u = np.linspace(0.0, arc[-1], n) if arc[-1] > 0 else np.zeros(n)
    cps = np.column_stack([[np.interp(x, arc, W[j]) for j in range(W.shape[0])] for x in u])
    knots = np.asarray(basis.knots()) * duration
    return BsplineTrajectory(BsplineBasis(basis.order(), knots), [cps[:, [k]] for k in range(n)])


def _duration_estimate(scene: PlanningScene, config: PlannerConfig, waypoints) -> float:
    _, _, vmax, amax = _limits(scene, config)
    W = np.column_stack(waypoints)
    dq = np.abs(np.diff(W, axis=1)).sum(axis=1)
    return float(max(0.3, np.max(np.maximum(1.5 * dq / vmax, np.sqrt(6 * dq / amax)))))


def _solve_kto(scene: PlanningScene, q_start, q_goal, config: PlannerConfig, guess_waypoints,
               deadline: _Deadline, attempts: list[str], end_relief: float):
    """Rounds of KTO (see module doc). Returns (trajectory or None, validation or None)."""
    ncp, order = config.num_control_points, config.spline_order
    trajopt = KinematicTrajectoryOptimization(len(q_start), ncp, order)
    prog = trajopt.get_mutable_prog()
    lo, hi, vmax, amax = _limits(scene, config)
    trajopt.AddDurationCost(1.0)
    trajopt.AddPathLengthCost(1.0)
    trajopt.AddPositionBounds(lo, hi)
    trajopt.AddVelocityBounds(-vmax, vmax)
    trajopt.AddAccelerationBounds(-amax, amax)
    trajopt.AddDurationConstraint(0.05, config.max_duration)
    # Exact end points: equality on the first / last control point (clamped B-spline).
    cps = trajopt.control_points()
    prog.AddLinearEqualityConstraint(np.eye(len(q_start)), q_start, cps[:, 0])
    prog.AddLinearEqualityConstraint(np.eye(len(q_start)), q_goal, cps[:, -1])
    zero = np.zeros(len(q_start))
    trajopt.AddPathVelocityConstraint(zero, zero, 0.0)
    trajopt.AddPathVelocityConstraint(zero, zero, 1.0)
    duration = _duration_estimate(scene, config, guess_waypoints)
    trajopt.SetInitialGuess(_path_guess(trajopt.basis(), guess_waypoints, duration))

    # A zero cost evaluated with every function evaluation: it stops SNOPT at the deadline (Drake turns
    # the exception into a termination request), so no single solve can overrun the time limit.
    def deadline_check(v):
        if deadline.expired:
            raise TimeoutError(_DEADLINE_MESSAGE)
        return 0.0 * v[0]

    prog.AddCost(deadline_check, [trajopt.duration()])
    solver = SnoptSolver()
    bound = config.min_clearance + config.collision_margin
    context = scene.checker.MakeStandaloneModelContext()
    # Near the ends the bound is relaxed to the end configuration's own clearance (see validate_trajectory).
    d_ends = (scene.clearance(q_start, influence=bound + 0.01) - 0.002,
              scene.clearance(q_goal, influence=bound + 0.01) - 0.002)
    constraints: dict[float, MinimumDistanceLowerBoundConstraint] = {}

    def constraint_at(s: float) -> MinimumDistanceLowerBoundConstraint:
        b = bound
        if s <= end_relief:
            b = min(b, d_ends[0])
        if s >= 1.0 - end_relief:
            b = min(b, d_ends[1])
        b = round(max(b, 0.0), 4)
        if b not in constraints:
            constraints[b] = MinimumDistanceLowerBoundConstraint(scene.checker, b, context, None,
                                                                 config.influence_distance)
        return constraints[b]

    constrained_s: list[float] = []
    last_traj, last_val = None, None
    for round_ in range(config.max_refinements + 2):
        if deadline.expired:
            attempts.append("time_limit")
            break
        options = SolverOptions()
        options.SetOption(solver.id(), "Major iterations limit", config.max_major_iterations)
        options.SetOption(solver.id(), "Iterations limit", config.max_minor_iterations)
        options.SetOption(solver.id(), "Major feasibility tolerance", 1e-5)
        options.SetOption(solver.id(), "Major optimality tolerance", config.optimality_tolerance)
        label = f"kto round {round_} ({len(constrained_s)} distance constraints)"
        try:
            result = solver.Solve(prog, None, options)
        except RuntimeError as e:
            if _DEADLINE_MESSAGE not in str(e):
                raise
            attempts.append(f"{label}: stopped at the time limit")
            break
        if not result.is_success():
            attempts.append(f"{label}: {result.get_solution_result().name}")
            if last_traj is None and round_ == 0:
                return None, None  # even without obstacles: infeasible (limits)
            break
        traj = trajopt.ReconstructTrajectory(result)
        val = validate_trajectory(scene, traj, config, end_relief=end_relief, q_start=q_start, q_goal=q_goal)
        attempts.append(f"{label}: {val.reason} (min clearance {val.min_clearance:.4f} m)")
        last_traj, last_val = traj, val
        if val.ok:
            return traj, val
        if val.reason != "collision":
            break
        # Warm start from this solution and constrain the clearance where it failed.
        trajopt.SetInitialGuess(traj)
        if not constrained_s:
            new_s = list(np.linspace(0.0, 1.0, config.collision_samples + 2)[1:-1])
        else:
            new_s = []
        bad = val.bad_s
        if len(bad) > 8:  # a few per round, spread over the failing samples
            bad = bad[np.linspace(0, len(bad) - 1, 8).round().astype(int)]
        for s in bad:
            if all(abs(s - c) > 0.004 for c in constrained_s + new_s):
                new_s.append(float(s))
        if not new_s:
            new_s = [float(s) for s in val.bad_s[:3]]
        for s in new_s:
            trajopt.AddPathPositionConstraint(constraint_at(s), s)
        constrained_s += new_s
    return None, last_val


def _rrt_connect(scene: PlanningScene, q_start, q_goal, config: PlannerConfig, deadline: _Deadline,
                 rng: np.random.Generator):
    """RRT-Connect in joint space; edges checked by the collision checker at its edge step size with the
    environment padded by min_clearance. Returns a list of waypoints or None."""
    checker = scene.checker
    lo, hi = scene.q_lower, scene.q_upper
    step = config.rrt_step
    trees = [([np.asarray(q_start, float)], [-1]), ([np.asarray(q_goal, float)], [-1])]

    def nearest(tree, q):
        nodes = np.asarray(tree[0])
        return int(np.argmin(np.linalg.norm(nodes - q, axis=1)))

    def steer(q_from, q_to):
        d = np.linalg.norm(q_to - q_from)
        return q_to if d <= step else q_from + (q_to - q_from) * (step / d)

    def extend(tree, q_target):
        i = nearest(tree, q_target)
        q_new = steer(tree[0][i], q_target)
        if checker.CheckEdgeCollisionFree(tree[0][i], q_new):
            tree[0].append(q_new)
            tree[1].append(i)
            return ("reached" if np.allclose(q_new, q_target) else "advanced"), len(tree[0]) - 1
        return "trapped", -1

    def connect(tree, q_target):
        while True:
            status, k = extend(tree, q_target)
            if status != "advanced":
                return status, k

    def branch(tree, k):
        out = []
        while k >= 0:
            out.append(tree[0][k])
            k = tree[1][k]
        return out[::-1]

    a, b = 0, 1
    for _ in range(config.rrt_max_iterations):
        if deadline.expired:
            return None
        q_rand = rng.uniform(lo, hi) if rng.random() > 0.1 else trees[b][0][0]
        status, k = extend(trees[a], q_rand)
        if status != "trapped":
            status_b, kb = connect(trees[b], trees[a][0][k])
            if status_b == "reached":
                pa, pb = branch(trees[a], k), branch(trees[b], kb)
                path = pa + pb[::-1][1:] if a == 0 else pb + pa[::-1][1:]
                return path
        a, b = b, a
    return None


def _shortcut(scene: PlanningScene, path: list[np.ndarray], iterations: int, rng: np.random.Generator,
              deadline: _Deadline) -> list[np.ndarray]:
    path = list(path)
    for _ in range(iterations):
        if len(path) <= 2 or deadline.expired:
            break
        i, j = sorted(rng.choice(len(path), 2, replace=False))
        if j - i < 2:
            continue
        if scene.checker.CheckEdgeCollisionFree(path[i], path[j]):
            path = path[:i + 1] + path[j:]
    return path


def time_waypoints(scene: PlanningScene, waypoints: list[np.ndarray], config: PlannerConfig) -> PiecewisePolynomial:
    """Joint-space line segments through `waypoints`, each with cubic timing (stops at every waypoint),
    each segment as short as the velocity and acceleration limits allow."""
    _, _, vmax, amax = _limits(scene, config)
    W = np.column_stack(waypoints)
    times = [0.0]
    for k in range(W.shape[1] - 1):
        dq = np.abs(W[:, k + 1] - W[:, k])
        T = max(1e-3, float(np.max(np.maximum(1.5 * dq / vmax, np.sqrt(6 * dq / amax)))) * 1.02)
        times.append(times[-1] + T)
    return PiecewisePolynomial.CubicHermite(times, W, np.zeros_like(W))


def plan_joint_motion(scene: PlanningScene, q_start, q_goal, config: PlannerConfig | None = None, *,
                      time_limit: float | None = None, seed: int = 0, end_relief: float = 0.1) -> PlanResult:
    """Collision-free, limit-respecting trajectory q(t) from q_start to q_goal (both at rest)."""
    config = config or PlannerConfig()
    t_start = time.perf_counter()
    deadline = _Deadline(config.time_limit if time_limit is None else time_limit)
    q_start, q_goal = np.asarray(q_start, float), np.asarray(q_goal, float)
    attempts: list[str] = []
    timings: dict[str, float] = {}

    def fail(reason, method="none"):
        timings["total"] = time.perf_counter() - t_start
        return PlanResult(False, reason, None, method, timings, float("nan"), attempts)

    for name, q in (("start", q_start), ("goal", q_goal)):
        if q.shape != (scene.plant.num_positions(),) or not np.all(np.isfinite(q)):
            return fail(f"{name}_invalid")
        if not scene.within_limits(q):
            return fail(f"{name}_out_of_limits")
        if scene.clearance(q) < 0.0:
            return fail(f"{name}_in_collision")
    if np.max(np.abs(q_goal - q_start)) < 1e-9:
        traj = PiecewisePolynomial.CubicHermite([0.0, 1e-3], np.column_stack([q_start, q_start]),
                                                np.zeros((len(q_start), 2)))
        timings["total"] = time.perf_counter() - t_start
        return PlanResult(True, "ok", traj, "none", timings, scene.clearance(q_start), ["already at goal"])

    # 1. KTO from the straight line, 2. KTO through the nominal configuration.
    t0 = time.perf_counter()
    guesses = [("kto", [q_start, q_goal])]
    q_mid = scene.q_nominal
    if min(np.linalg.norm(q_mid - q_start), np.linalg.norm(q_mid - q_goal)) > 0.2:
        guesses.append(("kto_retry", [q_start, q_mid, q_goal]))
    else:
        rng = np.random.default_rng(seed)
        mid = 0.5 * (q_start + q_goal) + rng.normal(0, 0.4, len(q_start))
        guesses.append(("kto_retry", [q_start, np.clip(mid, scene.q_lower, scene.q_upper), q_goal]))
    # Time budget: the first guess may use 40 % of the limit, the second half of what is left (each at most
    # kto_attempt_time), so that the sampling-based fallback always gets a share.
    for (method, waypoints), share in zip(guesses, (0.4, 0.5)):
        attempt_deadline = _Deadline(min(share * deadline.left, config.kto_attempt_time))
        traj, val = _solve_kto(scene, q_start, q_goal, config, waypoints, attempt_deadline, attempts, end_relief)
        if traj is not None:
            timings["kto"] = time.perf_counter() - t0
            timings["total"] = time.perf_counter() - t_start
            return PlanResult(True, "ok", traj, method, timings, val.min_clearance, attempts)
        if deadline.expired:
            break
    timings["kto"] = time.perf_counter() - t0

    # 3. RRT-Connect with the environment padded by min_clearance, shortcut, then KTO or plain timing.
    if deadline.expired:
        return fail("time_limit")
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    checker = scene.checker
    padding = config.min_clearance + 0.002
    checker.SetPaddingAllRobotEnvironmentPairs(padding)
    checker.SetPaddingAllRobotRobotPairs(padding)
    try:
        if not (checker.CheckConfigCollisionFree(q_start) and checker.CheckConfigCollisionFree(q_goal)):
            # An end closer than that to something: plan unpadded (the dense check still applies).
            checker.SetPaddingAllRobotEnvironmentPairs(0.0)
            checker.SetPaddingAllRobotRobotPairs(0.0)
        path = _rrt_connect(scene, q_start, q_goal, config, deadline, rng)
        if path is not None:
            path = _shortcut(scene, path, config.shortcut_iterations, rng, deadline)
    finally:
        checker.SetPaddingAllRobotEnvironmentPairs(0.0)
        checker.SetPaddingAllRobotRobotPairs(0.0)
    timings["rrt"] = time.perf_counter() - t0
    if path is None:
        attempts.append("rrt_connect: no path" + (" (time limit)" if deadline.expired else ""))
        return fail("time_limit" if deadline.expired else "no_path_found", "rrt_connect")
    attempts.append(f"rrt_connect: {len(path)} waypoints after shortcutting")
    t0 = time.perf_counter()
    if not deadline.expired:
        traj, val = _solve_kto(scene, q_start, q_goal, config, path,
                               _Deadline(min(deadline.left, config.kto_attempt_time)), attempts, end_relief)
        if traj is not None:
            timings["kto_from_rrt"] = time.perf_counter() - t0
            timings["total"] = time.perf_counter() - t_start
            return PlanResult(True, "ok", traj, "rrt_connect+kto", timings, val.min_clearance, attempts)
    traj = time_waypoints(scene, path, config)
    val = validate_trajectory(scene, traj, config, end_relief=end_relief, q_start=q_start, q_goal=q_goal)
    attempts.append(f"rrt_connect timed path: {val.reason} (min clearance {val.min_clearance:.4f} m)")
    timings["total"] = time.perf_counter() - t_start
    if not val.ok:
        return fail(f"validation_failed: {val.reason}", "rrt_connect")
    return PlanResult(True, "ok", traj, "rrt_connect", timings, val.min_clearance, attempts)


def plan_to_pose(scene: PlanningScene, q_start, X_WG, config: PlannerConfig | None = None, **kwargs) -> PlanResult:
    """IK of the gripper to X_WG (seeded from q_start and the nominal configuration), then a free motion."""
    config = config or PlannerConfig()
    t0, cpu0 = time.perf_counter(), time.process_time()
    ik = solve_ik(scene, X_WG, [q_start, scene.q_nominal], q_reference=q_start,
                  position_tolerance=config.ik_position_tolerance,
                  orientation_tolerance=config.ik_orientation_tolerance)
    if not ik.success:
        return PlanResult(False, "ik_failed", None, "none", {"ik": ik.solve_time, "total": time.perf_counter() - t0},
                          float("nan"), ["ik: no solution within joint limits"])
    kwargs.setdefault("time_limit", config.time_limit - (time.process_time() - cpu0))
    result = plan_joint_motion(scene, q_start, ik.q, config, **kwargs)
    result.timings["ik"] = ik.solve_time
    result.timings["total"] = time.perf_counter() - t0
    return result


# ------------------------------------------------------------------------------------------------
# Straight-line Cartesian motion.


def _min_jerk_inverse(u: np.ndarray) -> np.ndarray:
    """tau in [0, 1] with s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 = u."""
    tau = np.linspace(0.0, 1.0, 2001)
    s = 10 * tau ** 3 - 15 * tau ** 4 + 6 * tau ** 5
    return np.interp(u, s, tau)


def plan_cartesian_line(scene: PlanningScene, q_start, X_WG_goal, config: PlannerConfig | None = None, *,
                        min_clearance: float | None = None, q_goal=None, time_limit: float | None = None,
                        cloud_check=None) -> PlanResult:
    """The gripper moves on the straight line (orientation slerped) from its pose at q_start to X_WG_goal.

    `q_goal` (optional) pins the final configuration (e.g. the feasibility filter's IK solution) when it
    is within max_joint_step of the last waypoint's solution. `min_clearance` defaults to
    config.contact_clearance (the hand is near the table or the object here). `cloud_check(q) -> bool`
    (optional) is called on each waypoint; False rejects the line (`collides_with_cloud`).
    """
    config = config or PlannerConfig()
    t_start = time.perf_counter()
    deadline = _Deadline(config.time_limit if time_limit is None else time_limit)
    q_start = np.asarray(q_start, float)
    X0 = scene.X_WG(q_start)
    X1 = X_WG_goal if isinstance(X_WG_goal, RigidTransform) else RigidTransform(np.asarray(X_WG_goal, float))
    length = float(np.linalg.norm(X1.translation() - X0.translation()))
    angle = float((X0.rotation().inverse() @ X1.rotation()).ToAngleAxis().angle())
    n = max(1, int(np.ceil(max(length / config.cartesian_step, angle / 0.05))))
    Q0, Q1 = X0.rotation().ToQuaternion(), X1.rotation().ToQuaternion()
    qs = [q_start]
    attempts = []
    timings = {}
    t0 = time.perf_counter()
    for k in range(1, n + 1):
        if deadline.expired:
            timings["ik"] = time.perf_counter() - t0
            timings["total"] = time.perf_counter() - t_start
            return PlanResult(False, "time_limit", None, "cartesian", timings, float("nan"), attempts)
        u = k / n
        X = RigidTransform(RotationMatrix(Q0.slerp(u, Q1)) if hasattr(Q0, "slerp") else _slerp(X0, X1, u),
                           (1 - u) * X0.translation() + u * X1.translation())
        ik = solve_ik(scene, X, [qs[-1]], q_reference=qs[-1], position_tolerance=config.ik_position_tolerance,
                      orientation_tolerance=config.ik_orientation_tolerance)
        if not ik.success or np.max(np.abs(ik.q - qs[-1])) > config.max_joint_step:
            attempts.append(f"waypoint {k}/{n}: " + ("no IK solution" if not ik.success else "joint jump"))
            timings["ik"] = time.perf_counter() - t0
            timings["total"] = time.perf_counter() - t_start
            return PlanResult(False, "ik_failed" if not ik.success else "discontinuous", None, "cartesian",
                              timings, float("nan"), attempts)
        qs.append(ik.q)
    if q_goal is not None and np.max(np.abs(np.asarray(q_goal) - qs[-1])) <= config.max_joint_step:
        qs[-1] = np.asarray(q_goal, float)
    timings["ik"] = time.perf_counter() - t0
    if cloud_check is not None and not all(cloud_check(q) for q in qs):
        timings["total"] = time.perf_counter() - t_start
        return PlanResult(False, "collides_with_cloud", None, "cartesian", timings, float("nan"), attempts)

    # Timing: waypoints at min-jerk times of a nominal duration, then uniformly scaled to the limits.
    _, _, vmax, amax = _limits(scene, config)
    T = max(0.2, 1.875 * length / config.cartesian_speed, 1.875 * angle / 0.5)
    tau = _min_jerk_inverse(np.linspace(0.0, 1.0, n + 1))
    W = np.column_stack(qs)
    traj = _cubic_through(T * tau, W)
    for _ in range(5):
        ts = np.linspace(0.0, traj.end_time(), 300)
        v = np.max(np.abs(np.column_stack([traj.EvalDerivative(t, 1).ravel() for t in ts])), axis=1)
        a = np.max(np.abs(np.column_stack([traj.EvalDerivative(t, 2).ravel() for t in ts])), axis=1)
        k = max(1.0, float(np.max(v / (0.9 * vmax))), float(np.sqrt(np.max(a / (0.9 * amax)))))
        if k <= 1.0:
            break
        T *= k * 1.02
        traj = _cubic_through(T * tau, W)
    t1 = time.perf_counter()
    val = validate_trajectory(scene, traj, config,
                              min_clearance=config.contact_clearance if min_clearance is None else min_clearance,
                              q_start=q_start)
    timings["check"] = time.perf_counter() - t1
    timings["total"] = time.perf_counter() - t_start
    attempts.append(f"cartesian: {n} waypoints, {val.reason}")
    if not val.ok:
        return PlanResult(False, f"validation_failed: {val.reason}", None, "cartesian", timings,
                          val.min_clearance, attempts)
    return PlanResult(True, "ok", traj, "cartesian", timings, val.min_clearance, attempts)


def _slerp(X0: RigidTransform, X1: RigidTransform, u: float) -> RotationMatrix:
    from pydrake.common.eigen_geometry import AngleAxis
    R01 = X0.rotation().inverse() @ X1.rotation()
    aa = R01.ToAngleAxis()
    return X0.rotation() @ RotationMatrix(AngleAxis(aa.angle() * u, aa.axis()))


def _cubic_through(times: np.ndarray, W: np.ndarray) -> PiecewisePolynomial:
    """C2 cubic spline through the columns of W at `times`, at rest at both ends."""
    zero = np.zeros((W.shape[0], 1))
    if W.shape[1] == 2:
        return PiecewisePolynomial.CubicHermite(times, W, np.zeros_like(W))
    return PiecewisePolynomial.CubicWithContinuousSecondDerivatives(times, W, zero, zero)


# ------------------------------------------------------------------------------------------------
# A whole pick.


def drop_pose(scene: PlanningScene, config: PlannerConfig | None = None, yaw: float = 0.0) -> RigidTransform:
    """Gripper pointing straight down above the bin centre, drop_height above its rim."""
    config = config or PlannerConfig()
    b = scene.bin_config
    if b is None:
        raise ValueError("the planning scene has no bin")
    X_WB = b.X_WB.GetDeterministicValue()
    rim = X_WB.translation()[2] + b.inner_size[2] + b.wall_thickness
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])  # z down, x = (cos, sin, 0)
    return RigidTransform(RotationMatrix(R), X_WB.translation() + [0.0, 0.0, rim + config.drop_height + 0.1034])


def _shifted(traj, dt: float):
    if isinstance(traj, BsplineTrajectory):
        basis = traj.basis()
        return BsplineTrajectory(BsplineBasis(basis.order(), np.asarray(basis.knots()) + dt), traj.control_points())
    out = traj.Clone()
    out.shiftRight(dt)
    return out


def concatenate(trajectories: list) -> CompositeTrajectory:
    """One trajectory of segments played one after the other (each re-timed to start where the last ended)."""
    segments, t = [], 0.0
    for traj in trajectories:
        segments.append(_shifted(traj, t - traj.start_time()))
        t = segments[-1].end_time()
    return CompositeTrajectory(segments)


def held_object_box(points_W: np.ndarray, X_WG, margin: float = 0.005):
    """(size, X_GO) of a box around an object's observed points (N, 3) held by the hand at X_WG: symmetric
    about the grasp axis in G's x and y (the unseen back side is assumed like the seen front), the z
    range of the points; grown by `margin` [m]."""
    X_WG = X_WG.GetAsMatrix4() if isinstance(X_WG, RigidTransform) else np.asarray(X_WG, float)
    p_G = (np.asarray(points_W, float).reshape(-1, 3) - X_WG[:3, 3]) @ X_WG[:3, :3]
    if len(p_G) == 0:
        return None
    hx = float(np.max(np.abs(p_G[:, 0]))) + margin
    hy = float(np.max(np.abs(p_G[:, 1]))) + margin
    z0, z1 = float(p_G[:, 2].min()) - margin, float(p_G[:, 2].max()) + margin
    return (2 * hx, 2 * hy, z1 - z0), RigidTransform([0.0, 0.0, (z0 + z1) / 2])


def plan_pick(scene: PlanningScene, q_current, grasp: GraspCandidate, config: PlannerConfig | None = None, *,
              X_WG_drop=None, q_drop=None, cloud_obstacles: dict | None = None, held_box=None,
              cloud_check=None, time_limit: float | None = None) -> PickPlan:
    """current -> pre-grasp (free), -> grasp (line), -> lift (line), -> drop (free), for a feasible grasp
    from `pickplace.feasibility.filter_grasps` (its IK solutions are used as goals).

    `cloud_obstacles` {segment id: [BoxObstacle]} (e.g. `segment_columns` of the observed cloud) are added
    to the collision checker for the free motions: all of them for the transit, all but the target's
    segment (which is in the hand) for the transport. The approach and the lift are checked against the
    static scene only (their cloud check is the filter's swept-hand check). `held_box` = (size, X_GO) is
    attached to the hand for the transport (see `held_object_box`).
    """
    config = config or PlannerConfig()
    t_start = time.perf_counter()
    deadline = _Deadline(config.time_limit if time_limit is None else time_limit)
    timings: dict[str, float] = {}
    segments: dict[str, PlanResult] = {}

    groups = {seg: f"cloud_{seg}" for seg in (cloud_obstacles or {})}

    def clear():
        for group in groups.values():
            scene.clear_extra_obstacles(group)
        scene.checker.RemoveAllAddedCollisionShapes("held")

    def done(success, reason, traj=None, q_d=None):
        clear()
        timings["total"] = time.perf_counter() - t_start
        times = {}
        if traj is not None:
            t = 0.0
            for name, seg in segments.items():
                times[name] = (t, t + seg.duration)
                t += seg.duration
        return PickPlan(success, reason, segments, traj, times, timings, q_d)

    if grasp.q_pregrasp is None or grasp.q_grasp is None or grasp.q_lift is None:
        return done(False, "grasp_not_feasible")
    q_current = np.asarray(q_current, float)

    # Order of planning (not of execution): approach and lift first (they only need the filter's IK
    # solutions and the static scene), then the transport with the other objects' columns and the held
    # object, then the transit with the target's columns added: every obstacle shape is added once.
    try:
        approach = plan_cartesian_line(scene, grasp.q_pregrasp, grasp.X_WG, config, q_goal=grasp.q_grasp,
                                       cloud_check=cloud_check, time_limit=max(deadline.left, 0.0))
        timings["approach"] = approach.timings.get("total", 0.0)
        if not approach.success:
            segments["approach"] = approach
            return done(False, f"approach: {approach.reason}")
        q_grasp = approach.trajectory.value(approach.trajectory.end_time()).ravel()
        lift = plan_cartesian_line(scene, q_grasp, grasp.X_WG_lift, config, q_goal=grasp.q_lift,
                                   time_limit=max(deadline.left, 0.0))
        timings["lift"] = lift.timings.get("total", 0.0)
        if not lift.success:
            segments.update(approach=approach, lift=lift)
            return done(False, f"lift: {lift.reason}")
        q_lift = lift.trajectory.value(lift.trajectory.end_time()).ravel()

        t0 = time.perf_counter()
        if q_drop is None:
            X_drop = X_WG_drop if X_WG_drop is not None else drop_pose(scene, config)
            ik = solve_ik(scene, X_drop, [q_lift, scene.q_nominal], q_reference=q_lift,
                          position_tolerance=config.ik_position_tolerance,
                          orientation_tolerance=config.ik_orientation_tolerance)
            timings["drop_ik"] = time.perf_counter() - t0
            if not ik.success:
                segments.update(approach=approach, lift=lift)
                return done(False, "drop: ik_failed")
            q_drop = ik.q
        t0 = time.perf_counter()
        for seg, group in groups.items():
            if seg != grasp.segment_id:
                scene.set_extra_obstacles(cloud_obstacles[seg], group)
        timings["obstacles"] = time.perf_counter() - t0
        if held_box is not None:
            scene.attach_box_to_hand(*held_box, group="held")
        transport = plan_joint_motion(scene, q_lift, q_drop, config, time_limit=max(deadline.left, 0.0))
        timings["transport"] = transport.timings.get("total", 0.0)
        if not transport.success:
            segments.update(approach=approach, lift=lift, transport=transport)
            return done(False, f"transport: {transport.reason}")

        scene.checker.RemoveAllAddedCollisionShapes("held")
        t0 = time.perf_counter()
        if grasp.segment_id in groups:
            scene.set_extra_obstacles(cloud_obstacles[grasp.segment_id], groups[grasp.segment_id])
        timings["obstacles"] += time.perf_counter() - t0
        transit = plan_joint_motion(scene, q_current, grasp.q_pregrasp, config, time_limit=max(deadline.left, 0.0))
        timings["transit"] = transit.timings.get("total", 0.0)
        segments.update(transit=transit, approach=approach, lift=lift, transport=transport)
        if not transit.success:
            return done(False, f"transit: {transit.reason}")
        traj = concatenate([transit.trajectory, approach.trajectory, lift.trajectory, transport.trajectory])
        return done(True, "ok", traj, q_drop)
    finally:
        clear()


@dataclass
class PlannerOutput:
    """What PickPlannerSystem planned: the first feasible grasp (in rank order) with a whole pick plan."""
    candidate: GraspCandidate | None = None  # the grasp planned for; None when no plan was found
    plan: PickPlan | None = None  # its plan (None: nothing to plan for)
    tried: int = 0  # grasps planned for
    failures: list[str] = field(default_factory=list)  # PickPlan.reason of each failed one, in order

    @property
    def success(self) -> bool:
        return self.plan is not None and self.plan.success


class PickPlannerSystem(LeafSystem):
    """The pick planner as a Drake system, evaluated when read: plan_pick for the filter's feasible grasps
    in rank order, at most ``max_plans`` of them, until one succeeds.

    Ports: inputs ``feasible`` (pickplace.feasibility.FilterOutput: the ranked grasps and the observed cloud
    in W, segment 0 the target) and ``arm.state`` (14: q [rad], v); output ``plan`` (PlannerOutput). The
    observed objects are obstacles of the free motions (segment_columns of the cloud; the target's columns
    leave with it) and the target's observed points size the held box (held_object_box)."""

    def __init__(self, scene: PlanningScene, config: PlannerConfig | None = None, max_plans: int = 5):
        super().__init__()
        self._scene, self._config, self._max_plans = scene, config or PlannerConfig(), max_plans
        self.DeclareAbstractInputPort("feasible", AbstractValue.Make(FilterOutput.empty()))
        self.DeclareVectorInputPort("arm.state", 14)
        self.DeclareAbstractOutputPort("plan", lambda: AbstractValue.Make(PlannerOutput()), self._calc)

    def _calc(self, context, output) -> None:
        found: FilterOutput = self.GetInputPort("feasible").Eval(context)
        q = self.GetInputPort("arm.state").Eval(context)[:7]
        out = PlannerOutput()
        feasible = found.result.feasible if found.result is not None else []
        if feasible:
            cloud = found.cloud_W
            columns = segment_columns(cloud.points_W, cloud.segments, floor_z=self._scene.table_top_z)
            target_points = cloud.points_W[cloud.segments == 0]
            for candidate in feasible[:self._max_plans]:
                out.tried += 1
                plan = plan_pick(self._scene, q, candidate, self._config, cloud_obstacles=columns,
                                 held_box=held_object_box(target_points, candidate.X_WG))
                out.plan = plan
                if plan.success:
                    out.candidate = candidate
                    break
                out.failures.append(plan.reason)
        output.set_value(out)
