"""Several robots planned by consensus (`core_ddp.consensus`): one small DDP per robot (its
pose, one barrier state on the product of its walls and obstacles), coordinated by ADMM
on the pairs of robots that can meet, so that the work grows about linearly with the
number of robots (the joint planner's state grows with the number of pairs).

First every robot is planned alone, all in one batch (`core_ddp.agents.solve_agents`),
as the joint planner is: a softer terminal cost for the first Gauss-Newton iterations,
then DDP on the full cost, from the roundabout guess (a common sense of turning keeps
the robots' paths from meeting head-on), a robot that stalls tried again from standing
still. Then the consensus keeps every coupled pair fleet.margin apart, the copies of the
robots' positions kept inside the arena and off the obstacles. The plan is checked
against every pair's margin on the robots' trajectories before any robot moves.
"""

from __future__ import annotations

import time

import numpy as np

from core_ddp import BarrierDynamics, Options, Policy
from core_ddp.agents import AgentCosts
from core_ddp.consensus import (
    ConsensusError,
    ConsensusOptions,
    agent_step,
    in_process,
    reachable_pairs,
    shortfall,
    solve_consensus,
)

from .config import PlanConfig
from .model import AXLE_LENGTH, ROBOT_RADIUS, WHEEL_LIMIT, WHEEL_RADIUS, WheelUnicycle
from .planner import (
    ROUNDABOUT,
    Arena,
    Plan,
    PlanError,
    checked_poses,
    misses,
    reached,
    safety_functions,
)

FREE_SPACE_MARGIN = 0.01     # m: the copies stay this far inside the robots' free space
ALONE_ITERATIONS = 10        # DDP iterations of the plans alone after the warm-up (the
                             # consensus's agent steps carry them on: 20 robots plan in
                             # 45 s rather than 54 s in numpy, at 2 % more cost)


def plan_consensus(start, goal, cfg: PlanConfig, arena: Arena, dt: float, N: int,
                   margin: float, executor=in_process,
                   consensus: ConsensusOptions = ConsensusOptions()) -> Plan:
    """M robots from starts [M, 3] to goals [M, 3], kept `margin` apart; executor: where
    the robots' DDP runs, consensus: its settings (`core_ddp.consensus`). Raises ValueError
    for a bad pose or horizon and PlanError before any motion when a robot's plan or the
    consensus fails."""
    t_start = time.perf_counter()
    starts, goals = checked_poses(start, goal, cfg, arena, dt, N)
    M = len(starts)
    safety = safety_functions(cfg, arena)
    g = BarrierDynamics(WheelUnicycle(dt), safety, goals[0], cfg.barrier, "product")
    z0 = np.stack([g.lift(s, f"start of robot {r + 1}") for r, s in enumerate(starts)])
    zg = np.stack([g.lift(s, f"goal of robot {r + 1}") for r, s in enumerate(goals)])
    limit = cfg.wheel_margin * WHEEL_LIMIT
    bounds = (-limit, limit)
    X, U, K, iterations = _alone(g, costs(cfg, zg, N, cfg.warmup_scale), costs(cfg, zg, N),
                                 z0, zg, bounds, cfg, executor, consensus.group_size)
    speed = cfg.wheel_margin * WHEEL_LIMIT * WHEEL_RADIUS
    pairs = reachable_pairs(starts[:, :2], goals[:, :2], speed, N * dt, margin)
    try:
        res = solve_consensus(g, costs(cfg, zg, N), z0, Policy(X, U, K), pairs, (0, 1), margin,
                              control_bounds=bounds,
                              options=Options(method="ilqr", regularization="state"),
                              consensus=consensus, executor=executor,
                              free=free_space(cfg, arena), opening=opening(cfg, dt, N))
    except ConsensusError as exc:
        raise PlanError(str(exc)) from None
    a = res.agents
    own = costs(cfg, zg, N).totals(a.X, a.U)
    Xs = a.X[:, :, :3].transpose(1, 0, 2).reshape(N + 1, 3 * M)
    Us = a.U.transpose(1, 0, 2).reshape(N, 2 * M)
    Ks = np.zeros((N, 2 * M, 3 * M))
    for r in range(M):
        Ks[:, 2 * r: 2 * r + 2, 3 * r: 3 * r + 3] = g.gains_on_x(a.K[r], a.X[r])
    every = np.stack(np.triu_indices(M, 1), axis=1)       # every pair, coupled or not
    broken = shortfall(a.X[:, :, :2], every, margin, opening(cfg, dt, N), consensus)
    if broken:
        raise PlanError(f"the consensus plan does not keep fleet.margin = {margin} m: {broken}")
    err, turn = misses(a.X[:, -1], zg)
    late = np.flatnonzero(~reached(err, turn))
    if late.size:
        r = int(late[0])
        raise PlanError(f"the consensus plan of robot {r + 1} ends {err[r] * 100:.1f} cm and "
                        f"{turn[r]:.3f} rad from its goal (at most 2 cm and 0.05 rad): the "
                        f"robots need more than {N} steps to pass each other")
    min_h = [float(h) for r in range(M) for h in g.min_h(a.X[r])]
    last = res.log[-1]
    return Plan(Xs, Us, Ks, float(own.sum()), int(iterations + res.iterations *
                                                    consensus.inner_iter),
                True, res.reason, time.perf_counter() - t_start, min_h,
                [f"robot {r + 1}: {s.name}" for r in range(M) for s in safety], "roundabout",
                planner="consensus",
                consensus={"iterations": res.iterations, "pairs": int(len(pairs)),
                           "primal_m": last.primal, "dual_m": last.dual, "rho": last.rho,
                           "agent_step_s": res.timings["agents"],
                           "pair_step_s": res.timings["pairs"]})


def opening(cfg: PlanConfig, dt: float, N: int) -> np.ndarray:
    """[N+1]: how far two robots that start too close can have moved apart by each step:
    one robot's top speed, after a quarter turn on the spot at the wheel limit (a robot
    facing across the gap turns before it can open it)."""
    limit = cfg.wheel_margin * WHEEL_LIMIT
    turn = (np.pi / 2) / (2 * WHEEL_RADIUS * limit / AXLE_LENGTH) / dt
    return limit * WHEEL_RADIUS * dt * np.maximum(np.arange(N + 1) - turn, 0.0)


def costs(cfg: PlanConfig, zg, N: int, scale: float = 1.0) -> AgentCosts:
    """Every robot's own cost: weights Q on x - goal, R on the wheel speeds, scale Qf on
    the final x - goal, alpha on its barrier state's distance from the goal's."""
    M, n = zg.shape
    q = np.zeros((M, N + 1, n))
    q[:, :N, :3] = cfg.Q
    q[:, N, :3] = scale * np.asarray(cfg.Qf)
    q[:, :, 3:] = 2.0 * cfg.alpha
    return AgentCosts(q, np.repeat(zg[:, None], N + 1, axis=1), np.diag(cfg.R))


def _alone(g, soft, full, z0, zg, bounds, cfg: PlanConfig, executor, size):
    """Every robot planned alone, group by group as the consensus's agent steps: (X, U, K,
    iterations); a robot that does not reach its goal from the roundabout guess is tried
    from standing still."""
    M, N = soft.shape[0], soft.shape[1]
    U0 = np.zeros((M, N, 2))
    U0[:, :, 0], U0[:, :, 1] = -ROUNDABOUT, ROUNDABOUT
    X, U, K, iterations = _stages(g, soft, full, z0, U0, bounds, cfg, executor, size)
    late = np.flatnonzero(~reached(*misses(X[:, -1], zg)))
    if late.size:
        Xb, Ub, Kb, more = _stages(g, soft.select(late), full.select(late), z0[late],
                                   np.zeros((late.size, N, 2)), bounds, cfg, executor, size)
        X[late], U[late], K[late] = Xb, Ub, Kb
        iterations += more
    err, turn = misses(X[:, -1], zg)
    late = np.flatnonzero(~reached(err, turn))
    if late.size:
        r = int(late[0])
        raise PlanError(f"the plan of robot {r + 1} alone did not reach its goal (final error "
                        f"{err[r] * 100:.1f} cm)")
    return X, U, K, iterations


def _stages(g, soft, full, z0, U0, bounds, cfg: PlanConfig, executor, size):
    """The planner's two stages: Gauss-Newton on the softer terminal cost, then at most
    ALONE_ITERATIONS of DDP; each stage one task per group of `size` robots."""
    A = len(z0)
    groups = [np.arange(s, min(s + size, A)) for s in range(0, A, size)]
    X, U, K, iterations = None, U0, None, 0
    for cost, method, count in ((soft, "ilqr", cfg.warmup_iterations),
                                (full, "hybrid", min(cfg.max_iter, ALONE_ITERATIONS))):
        if count == 0:
            continue
        opts = Options(method=method, regularization="state", max_iter=count)
        tasks = [(g, cost.select(grp), z0[grp],
                  U[grp] if X is None else Policy(X[grp], U[grp], K[grp]), bounds, opts)
                 for grp in groups]
        parts = executor(agent_step, tasks)
        X, U, K = (np.concatenate([getattr(p, a) for p in parts]) for a in "XUK")
        iterations += max(int(p.iterations.max()) for p in parts)
    return X, U, K, iterations


def free_space(cfg: PlanConfig, arena: Arena):
    """The projection of points [..., 2] into where a robot's centre may be: inside the
    walls and off the obstacles, each with the robot radius, the clearance and
    FREE_SPACE_MARGIN."""
    wall = ROBOT_RADIUS + cfg.wall_clearance + FREE_SPACE_MARGIN
    discs = [(np.array([x, y]), r + ROBOT_RADIUS + cfg.obstacle_clearance + FREE_SPACE_MARGIN)
             for x, y, r in cfg.obstacles]

    def project(P):
        P = P.copy()
        P[..., 0] = np.clip(P[..., 0], arena.xmin + wall, arena.xmax - wall)
        P[..., 1] = np.clip(P[..., 1], arena.ymin + wall, arena.ymax - wall)
        for c, R in discs:
            v = P - c
            n = np.linalg.norm(v, axis=-1, keepdims=True)
            P = np.where(n < R, c + R * v / np.where(n > 1e-12, n, 1.0), P)
        return P
    return project
