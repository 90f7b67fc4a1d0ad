"""Plan a unicycle path with core_ddp: wheel-speed box limits, barrier states for
the arena walls and the floor obstacles."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from core_ddp import Ball, HalfSpace, QuadraticCost, barrier_problem, check_memory, solve

from .config import AppConfig, PlanConfig
from .model import (
    ROBOT_RADIUS,
    TIME_STEP,
    WHEEL_LIMIT,
    WHEEL_RADIUS,
    WheelUnicycle,
    wheels_to_unicycle,
    wrap,
)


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
    """X [N+1, 3] poses, U [N, 2] wheel speeds, K [N, 2, 3] feedback gains."""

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

    @property
    def V(self):
        """Planned body velocities (v, omega) [N, 2]."""
        return wheels_to_unicycle(self.U)


def safety_functions(cfg: PlanConfig, arena: Arena):
    """Walls at the robot radius plus clearance, and the discs grown by the robot radius."""
    m = ROBOT_RADIUS + cfg.wall_clearance
    walls = [HalfSpace([1.0, 0, 0], arena.xmin + m, "left wall"),
             HalfSpace([-1.0, 0, 0], -(arena.xmax - m), "right wall"),
             HalfSpace([0, 1.0, 0], arena.ymin + m, "bottom wall"),
             HalfSpace([0, -1.0, 0], -(arena.ymax - m), "top wall")]
    discs = [Ball((x, y), r + ROBOT_RADIUS + cfg.obstacle_clearance, (0, 1), 3,
                  f"obstacle {i + 1}") for i, (x, y, r) in enumerate(cfg.obstacles)]
    return walls + discs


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


def check_settings(cfg: AppConfig, arena: Arena = Arena(), dt: float = TIME_STEP):
    """Everything that can be checked before a robot exists: start and goal safe, both
    horizons long enough (the drive back of mode "both" too). ValueError naming the key."""
    start = check_pose(cfg.plan.start, "plan.start", cfg.plan, arena)
    goal = check_pose(cfg.plan.goal, "plan.goal", cfg.plan, arena)
    check_horizon(start, goal, cfg.plan.N, cfg.plan, dt)
    n = 3 + len(safety_functions(cfg.plan, arena))        # the pose and its barrier states
    check_memory(cfg.plan.N, n, 2, "plan.N")
    if cfg.experiment.mode == "both":
        check_horizon(goal, start, cfg.experiment.return_N, cfg.plan, dt, "experiment.return_N")
        check_memory(cfg.experiment.return_N, n, 2, "experiment.return_N")


def plan(start, goal, cfg: PlanConfig, arena: Arena = Arena(), dt: float = TIME_STEP,
         N: int | None = None, verbose=False) -> Plan:
    """DDP from `start` to `goal` (poses [3]); raises ValueError or PlanError before any motion."""
    N = cfg.N if N is None else N
    start = check_pose(start, "start", cfg, arena)
    goal = check_pose(goal, "goal", cfg, arena)
    check_horizon(start, goal, N, cfg, dt, "horizon N")
    goal = goal.copy()
    goal[2] = start[2] + wrap(goal[2] - start[2])   # the shorter turn
    dyn = WheelUnicycle(dt)
    safety = safety_functions(cfg, arena)
    limit = cfg.wheel_margin * WHEEL_LIMIT
    t0 = time.perf_counter()
    compile_s = 0.0          # numba's one-time compilation (in the first solve), not clocked
    # Warm-up: Gauss-Newton on a softer terminal cost finds the way around the
    # obstacles robustly; DDP then converges on the full cost from there.
    guess = np.zeros((N, 2))
    iterations_total = 0
    stages = [(cfg.warmup_scale, "ilqr", cfg.warmup_iterations), (1.0, "hybrid", cfg.max_iter)]
    for scale, method, iterations in stages:
        if iterations == 0:
            continue
        cost = QuadraticCost(np.diag(cfg.Q), np.diag(cfg.R), scale * np.diag(cfg.Qf), x_ref=goal)
        g, total, z0 = barrier_problem(dyn, cost, safety, start, goal, cfg.alpha,
                                       barrier=cfg.barrier, combine="each")
        res = solve(g, total, z0, guess, control_bounds=(-limit, limit), max_iter=iterations,
                    method=method, regularization="state", verbose=verbose)
        guess = res.policy
        iterations_total += res.iterations
        compile_s += res.timings["compile"]
    elapsed = time.perf_counter() - t0 - compile_s
    X = res.X[:, :3]
    err = np.hypot(*(X[-1, :2] - goal[:2]))
    p = Plan(X, res.U, g.gains_on_x(res.K, res.X), res.cost, iterations_total, res.converged,
             res.reason, elapsed, res.info["min_h"], [s.name for s in safety])
    if not res.converged or err > 0.02 or abs(wrap(X[-1, 2] - goal[2])) > 0.05:
        raise PlanError(f"the plan did not reach the goal (converged {res.converged}: "
                        f"{res.reason}; final error {err * 100:.1f} cm, "
                        f"{abs(wrap(X[-1, 2] - goal[2])):.3f} rad)")
    return p
