"""Plan unicycle paths with core_ddp: wheel-speed box limits, barrier states for the arena
walls and the floor obstacles, and for several robots, planned jointly, one barrier state
per pair on their squared centre distance."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Callable, Protocol

import numpy as np

from core_ddp import (
    Ball,
    HalfSpace,
    Policy,
    QuadraticCost,
    Separation,
    Stacked,
    barrier_problem,
    check_memory,
    solve,
)

from .config import PlanConfig
from .fleet import Fleet, check_reachable, fleet, min_pair_distance
from .model import (
    COMMAND_LIMIT,
    ROBOT_RADIUS,
    TIME_STEP,
    WHEEL_LIMIT,
    WHEEL_RADIUS,
    WheelUnicycle,
    body_velocities,
    pose_difference,
    wrap,
)

# The initial guess of a joint plan: every robot turning slowly counter-clockwise on the spot
# (wheel speeds -ROUNDABOUT, +ROUNDABOUT rad/s). From standing still, robots placed
# symmetrically (the default layout) push on each other's barrier states equally from both
# sides and DDP stalls (mu_max); a common sense of turning breaks the tie, and the plans go
# round the centre like a roundabout. One robot, or robots planned without the pair
# constraint (margin None), start from standing still.
ROUNDABOUT = 0.2


class PlanError(RuntimeError):
    """The plan did not converge or is unsafe: the run must not start."""


@dataclass(frozen=True)
class Arena:
    """x in [xmin, xmax], y in [ymin, ymax] (m)."""

    xmin: float = -1.6
    xmax: float = 1.6
    ymin: float = -1.0
    ymax: float = 1.0


@dataclass
class Plan:
    """A joint plan of M robots: X [N+1, 3 M] poses, U [N, 2 M] wheel speeds (robot r at
    columns 3 r.. and 2 r..), K the feedback gains on the poses: [N, 2 M, 3 M], or [N, M,
    2, 3] for robots that do not react to each other (a `Policy`'s block gains)."""

    X: np.ndarray
    U: np.ndarray
    K: np.ndarray
    cost: float
    iterations: int
    converged: bool
    reason: str
    plan_time_s: float
    min_h: list
    safety_names: list
    guess: str = "standing still"     # the initial guess that converged ("roundabout")
    planner: str = "joint"            # "single" (one robot), "consensus", "independent"
    consensus: dict | None = None     # the consensus: iterations, pairs, residuals, times

    @property
    def M(self) -> int:
        return self.X.shape[1] // 3

    @property
    def V(self):
        """Planned body velocities (v, omega) [N, 2 M]."""
        return body_velocities(self.U)

    @property
    def policy(self) -> Policy:
        """The plan as the robots' controller: u = U_k + K_k (x - X_k), headings wrapped,
        wheel speeds clipped at COMMAND_LIMIT."""
        return Policy(self.X, self.U, self.K, difference=pose_difference,
                      bounds=(-COMMAND_LIMIT, COMMAND_LIMIT))

    def min_pair_distance(self) -> float | None:
        """The smallest distance between two robots' centres along the plan (None: M = 1)."""
        return min_pair_distance(self.X)


def safety_functions(cfg: PlanConfig, arena: Arena, M: int = 1, margin: float | None = None):
    """Walls at the robot radius plus clearance and the discs grown by the robot radius, for
    each of M robots of the joint state [3 M], and with `margin` one separation per pair
    of robots (their centres more than `margin` apart)."""
    m, n = ROBOT_RADIUS + cfg.wall_clearance, 3 * M
    out = []
    for r in range(M):
        x, y = 3 * r, 3 * r + 1
        who = "" if M == 1 else f"robot {r + 1}: "

        def unit(i, sign):
            return np.where(np.arange(n) == i, sign, 0.0)
        out += [HalfSpace(unit(x, 1.0), arena.xmin + m, f"{who}left wall"),
                HalfSpace(unit(x, -1.0), -(arena.xmax - m), f"{who}right wall"),
                HalfSpace(unit(y, 1.0), arena.ymin + m, f"{who}bottom wall"),
                HalfSpace(unit(y, -1.0), -(arena.ymax - m), f"{who}top wall")]
        out += [Ball((cx, cy), rad + ROBOT_RADIUS + cfg.obstacle_clearance, (x, y), n,
                     f"{who}obstacle {i + 1}") for i, (cx, cy, rad) in enumerate(cfg.obstacles)]
    if margin is not None:
        out += [Separation((3 * i, 3 * i + 1), (3 * j, 3 * j + 1), margin, n,
                           f"robots {i + 1} and {j + 1}")
                for i in range(M) for j in range(i + 1, M)]
    return out


def barrier_groups(M: int, obstacles: int, p: int):
    """How the safety functions of `safety_functions` share barrier states: one robot
    alone, one state each; several, one state on the product of each robot's walls and
    obstacles, and one per pair of robots (fewer states: a cheaper backward pass)."""
    if M == 1:
        return "each"
    own = 4 + obstacles
    return [list(range(r * own, (r + 1) * own)) for r in range(M)] + \
        [[i] for i in range(M * own, p)]


def fit_clearances(cfg: PlanConfig, poses, arena: Arena) -> tuple[PlanConfig, list]:
    """cfg with plan.wall_clearance and plan.obstacle_clearance lowered to what the robots
    at poses [M, 3] have, less a millimetre, where one stands inside them (after a
    feed-forward run, say): a plan from where the robots are keeps what they have. Returns
    (cfg, the lines that say what was lowered); PlanError for a robot over a wall or a
    disc."""
    P = np.asarray(poses, dtype=float).reshape(-1, 3)[:, :2]
    M = len(P)
    edge = np.stack([P[:, 0] - arena.xmin, arena.xmax - P[:, 0], P[:, 1] - arena.ymin,
                     arena.ymax - P[:, 1]]).min(axis=0) - ROBOT_RADIUS
    off = np.array([min((float(np.hypot(*(p - (cx, cy)))) - r - ROBOT_RADIUS
                         for cx, cy, r in cfg.obstacles), default=np.inf) for p in P])
    notes, changes = [], {}
    for key, what, have in (("wall_clearance", "a wall", edge), ("obstacle_clearance",
                                                                  "an obstacle", off)):
        r = int(np.argmin(have))
        who = "the robot" if M == 1 else f"robot {r + 1}"
        if have[r] <= 0:
            raise PlanError(f"{who} stands over {what} ({-have[r]:.3f} m), where no plan "
                            f"starts: move it off before the next experiment")
        if have[r] <= getattr(cfg, key):
            changes[key] = max(float(have[r]) - 1e-3, 0.0)
            notes.append(f"{who} starts {have[r]:.3f} m from {what} (edge to edge), inside "
                         f"plan.{key} = {getattr(cfg, key)} m: this plan keeps "
                         f"{changes[key]:.3f} m")
    return (replace(cfg, **changes) if changes else cfg), notes


def check_pose(pose, name, cfg: PlanConfig, arena: Arena) -> np.ndarray:
    """A finite pose [3] strictly inside the safe set, or a ValueError naming it."""
    pose = np.asarray(pose, dtype=float)
    if pose.shape != (3,) or not np.all(np.isfinite(pose)):
        raise ValueError(f"{name} must be 3 finite numbers (x, y, theta), got {pose!r}")
    for s in safety_functions(cfg, arena):
        h = float(s.h(pose[None])[0])
        if h <= 0:
            raise ValueError(f"{name} ({pose[0]:.3f}, {pose[1]:.3f}) is not safe: {s.name} "
                             f"(h = {h:.4f}; keep the robot radius {ROBOT_RADIUS} m plus the "
                             f"clearance away)")
    return pose


def check_horizon(start, goal, N, cfg: PlanConfig, dt: float = TIME_STEP, name="plan.N"):
    """Refuse a horizon of N steps too short to cover start -> goal at the planning speed."""
    v_max = cfg.wheel_margin * WHEEL_LIMIT * WHEEL_RADIUS
    distance = float(np.hypot(goal[0] - start[0], goal[1] - start[1]))
    if distance > v_max * N * dt:
        raise ValueError(f"{name} = {N} ({N * dt:.1f} s) is too short: {distance:.2f} m at "
                         f"most {v_max:.3f} m/s needs at least "
                         f"{math.ceil(distance / v_max / dt)} steps")


MAX_SESSION_S = 600.0   # s driven in one session at most: this project's bound (the rps
                        # package states no limit; a testbed slot is shared), ten minutes


def check_settings(cfg, arena: Arena = Arena(), dt: float = TIME_STEP) -> Fleet:
    """Everything that can be checked before a robot exists (cfg: a config with [plan],
    [fleet] and [experiment]): every start and goal safe and
    apart by fleet.margin, the horizons long enough for every robot (the drive back of
    mode "both" too), starts the testbed's initializer can reach (`fleet.check_reachable`),
    the memory. ValueError naming the key; returns the fleet, with its warning."""
    f = check_reachable(fleet(cfg))
    steps = cfg.plan.N if cfg.experiment.mode != "both" else \
        2 * cfg.plan.N + cfg.experiment.return_steps(cfg.plan.N, f.M)
    if steps * dt > MAX_SESSION_S:
        key = "plan.N" if cfg.experiment.mode != "both" else "plan.N and experiment.return_N"
        raise ValueError(f"{key}: the session would drive for {steps * dt / 60:.1f} minutes "
                         f"({steps} steps of {dt} s), longer than {MAX_SESSION_S / 60:.0f} "
                         f"minutes; a shorter horizon keeps it on the testbed's schedule")
    for i in range(f.M):
        start = check_pose(f.starts[i], f.key("start", i), cfg.plan, arena)
        goal = check_pose(f.goals[i], f.key("goal", i), cfg.plan, arena)
        check_horizon(start, goal, cfg.plan.N, cfg.plan, dt)
        if cfg.experiment.mode == "both":
            check_horizon(goal, start, cfg.experiment.return_steps(cfg.plan.N, f.M), cfg.plan,
                          dt, "experiment.return_N")
    n = 3 * f.M + len(safety_functions(cfg.plan, arena, f.M, f.margin if f.M > 1 else None))
    check_memory(cfg.plan.N, n, 2 * f.M, "plan.N")
    if cfg.experiment.mode == "both":
        check_memory(cfg.experiment.return_steps(cfg.plan.N, f.M), n, 2 * f.M,
                     "experiment.return_N")
    return f


def checked_poses(start, goal, cfg: PlanConfig, arena: Arena, dt: float, N: int,
                  key: str | None = None):
    """(starts [M, 3], goals [M, 3]) of poses [M, 3] (a pose [3]: one robot), each safe,
    the horizon long enough (key: the setting an error names, default "horizon N"), every
    goal heading the shorter turn from its start; ValueError otherwise."""
    starts = np.atleast_2d(np.asarray(start, dtype=float))
    goals = np.atleast_2d(np.asarray(goal, dtype=float)).copy()
    M = starts.shape[0]
    if goals.shape != starts.shape:
        raise ValueError(f"start and goal must both be [3] or [M, 3], got {starts.shape} and "
                         f"{goals.shape}")
    for r in range(M):
        who = "" if M == 1 else f" of robot {r + 1}"
        check_pose(starts[r], f"start{who}", cfg, arena)
        check_pose(goals[r], f"goal{who}", cfg, arena)
        check_horizon(starts[r], goals[r], N, cfg, dt, key or "horizon N")
        goals[r, 2] = starts[r, 2] + wrap(goals[r, 2] - starts[r, 2])   # the shorter turn
    return starts, goals


class Planner(Protocol):
    """Every planner of the app (`plan`, `consensus.plan_consensus`, on the laptop each robot
    alone): M robots from starts [M, 3] (one robot: M = 1) to goals [M, 3] in N steps of dt,
    pairs kept `margin` apart (None: not), as one Plan; executor: where work per robot
    runs; key: the setting of N an error names. ValueError, or PlanError before motion."""

    def __call__(self, starts, goals, cfg: PlanConfig, arena: Arena, dt: float, N: int,
                 margin: float | None, executor: Callable, key: str | None) -> Plan: ...


def plan(starts, goals, cfg: PlanConfig, arena: Arena = Arena(), dt: float = TIME_STEP,
         N: int | None = None, margin: float | None = None, executor=None,
         key: str | None = None, verbose=False) -> Plan:
    """The single and joint `Planner`: DDP from `starts` to `goals`, poses [M, 3] (a pose
    [3]: one robot) planned as one problem, kept `margin` apart (None: M independent plans
    in one problem); executor: unused (one problem runs here). A plan from standing still
    that stalls (a robot aimed straight at an obstacle's centre is a saddle) is tried once
    more from the roundabout guess."""
    N = cfg.N if N is None else N
    starts, goals = checked_poses(starts, goals, cfg, arena, dt, N, key)
    M = starts.shape[0]
    dyn = WheelUnicycle(dt) if M == 1 else Stacked(WheelUnicycle(dt), M)
    safety = safety_functions(cfg, arena, M, margin if M > 1 else None)
    combine = barrier_groups(M, len(cfg.obstacles), len(safety))
    guesses = ("roundabout",) if margin is not None and M > 1 else \
        ("standing still", "roundabout")
    spent = 0.0
    for guess in guesses:
        p, failure = _attempt(dyn, safety, combine, starts, goals, guess, cfg, N, verbose)
        spent += p.plan_time_s
        if failure is None:
            p.plan_time_s = spent
            return p
    raise PlanError(failure)


GOAL_POSITION, GOAL_HEADING = 0.02, 0.05    # m, rad: a plan ending within these has arrived
REGULARIZATION = "state"     # every planner's: mu on V'_xx in Q_uu and Q_ux (eqs. 21-22)


def stages(cfg: PlanConfig, iterations: int) -> list:
    """Every planner's stages (terminal weights' scale, method, iterations at most): Gauss-
    Newton on a softer terminal cost finds the way around the obstacles, then DDP."""
    return [(cfg.warmup_scale, "ilqr", cfg.warmup_iterations), (1.0, "hybrid", iterations)]


def misses(ends, goals):
    """How far the plans' ends [M, >= 3] are from goals [M, >= 3]: (distance [M], turn [M])."""
    return np.hypot(*(ends[:, :2] - goals[:, :2]).T), np.abs(wrap(ends[:, 2] - goals[:, 2]))


def reached(err, turn):
    """[M]: which robots' plans arrive (`misses` within GOAL_POSITION and GOAL_HEADING)."""
    return (err <= GOAL_POSITION) & (turn <= GOAL_HEADING)


def _attempt(dyn, safety, combine, starts, goals, guess, cfg, N, verbose):
    """One solve from the `guess` ("standing still" or "roundabout"): (Plan, None) or
    (Plan, why it did not reach the goal)."""
    M = starts.shape[0]
    x0, x_goal = starts.reshape(-1), goals.reshape(-1)
    limit = cfg.wheel_margin * WHEEL_LIMIT
    eye = np.eye(M)
    t0 = time.perf_counter()
    compile_s = 0.0          # numba's one-time compilation (in the first solve), not clocked
    U0 = np.zeros((N, 2 * M))
    if guess == "roundabout":
        U0[:, 0::2], U0[:, 1::2] = -ROUNDABOUT, ROUNDABOUT
    iterations_total = 0
    for scale, method, iterations in stages(cfg, cfg.max_iter):
        if iterations == 0:
            continue
        cost = QuadraticCost(np.kron(eye, np.diag(cfg.Q)), np.kron(eye, np.diag(cfg.R)),
                             scale * np.kron(eye, np.diag(cfg.Qf)), x_ref=x_goal)
        g, total, z0 = barrier_problem(dyn, cost, safety, x0, x_goal, cfg.alpha,
                                       barrier=cfg.barrier, combine=combine)
        res = solve(g, total, z0, U0, control_bounds=(-limit, limit), max_iter=iterations,
                    method=method, regularization=REGULARIZATION, verbose=verbose)
        U0 = res.policy
        iterations_total += res.iterations
        compile_s += res.timings["compile"]
    elapsed = time.perf_counter() - t0 - compile_s
    X = res.X[:, : 3 * M]
    p = Plan(X, res.U, g.gains_on_x(res.K, res.X), res.cost, iterations_total, res.converged,
             res.reason, elapsed, res.info["min_h"], [s.name for s in safety], guess,
             "single" if M == 1 else "joint")
    err, turn = misses(X[-1].reshape(M, 3), goals)
    if not res.converged or not reached(err, turn).all():
        r = int(np.argmax(err))
        return p, (f"the plan did not reach the goal (converged {res.converged}: "
                   f"{res.reason}; final error {err[r] * 100:.1f} cm, "
                   f"{turn[r]:.3f} rad" + ("" if M == 1 else f", robot {r + 1}") + ")")
    return p, None
