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
from dataclasses import replace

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
    GOAL_HEADING,
    GOAL_POSITION,
    REGULARIZATION,
    ROUNDABOUT,
    Arena,
    Plan,
    PlanError,
    checked_poses,
    misses,
    reached,
    safety_functions,
    stages,
)

FREE_SPACE_MARGIN = 0.01     # m: the copies stay this far inside the robots' free space
FINISH_STEPS = 150           # steps (5 s) of the second stage of a crossing
ALONE_ITERATIONS = 10        # DDP iterations of the plans alone after the warm-up (the
                             # consensus's agent steps carry them on)


def plan_consensus(starts, goals, cfg: PlanConfig, arena: Arena, dt: float, N: int,
                   margin: float, executor=in_process, key: str | None = "plan.N",
                   consensus: ConsensusOptions = ConsensusOptions(), stages: int = 2) -> Plan:
    """The consensus `Planner`: M robots from starts [M, 3] to goals [M, 3], kept `margin`
    apart; executor: where the robots' DDP runs, consensus: its settings (`core_ddp.
    consensus`). Robots that a crossing leaves short of their goals after N steps get there
    in a second stage, a consensus of FINISH_STEPS from where the first ends (`stages`: how
    many at most). key: the setting of N that an error advises to lengthen (None: no
    advice). Raises ValueError for a bad pose or horizon and PlanError before any motion
    when a robot's plan or the consensus fails."""
    t_start = time.perf_counter()
    starts, goals = checked_poses(starts, goals, cfg, arena, dt, N, key)
    M = len(starts)
    safety = safety_functions(cfg, arena)
    g = BarrierDynamics(WheelUnicycle(dt), safety, goals[0], cfg.barrier, "product")
    z0 = np.stack([g.lift(s, f"start of robot {r + 1}") for r, s in enumerate(starts)])
    zg = np.stack([g.lift(s, f"goal of robot {r + 1}") for r, s in enumerate(goals)])
    limit = cfg.wheel_margin * WHEEL_LIMIT
    bounds = (-limit, limit)
    longer = f", or give a longer {key}" if key else ""
    X, U, K, iterations = _alone(g, costs(cfg, zg, N, cfg.warmup_scale), costs(cfg, zg, N),
                                 z0, zg, bounds, cfg, executor, consensus.group_size, longer)
    speed = cfg.wheel_margin * WHEEL_LIMIT * WHEEL_RADIUS
    pairs = reachable_pairs(starts[:, :2], goals[:, :2], speed, N * dt, margin)
    res, c, tried = _consensus(g, costs(cfg, zg, N), z0, Policy(X, U, K), pairs, margin,
                               bounds, consensus, executor, free_space(cfg, arena),
                               opening(cfg, dt, N))
    if res is None:
        raise PlanError(f"{'; then '.join(tried)}: the robots' paths cross too densely for "
                        f"{N} steps; spread the starts or the goals out{longer}, or plan fewer "
                        f"robots")
    a = res.agents
    Xs = a.X[:, :, :3].transpose(1, 0, 2).reshape(N + 1, 3 * M)
    Us = a.U.transpose(1, 0, 2).reshape(N, 2 * M)
    Ks = np.stack([g.gains_on_x(a.K[r], a.X[r]) for r in range(M)], axis=1)  # [N, M, 2, 3]
    p = Plan(Xs, Us, Ks, float(costs(cfg, zg, N).totals(a.X, a.U).sum()),
             int(iterations + res.iterations * c.inner_iter), True, res.reason, 0.0,
             [float(h) for r in range(M) for h in g.min_h(a.X[r])],
             [f"robot {r + 1}: {s.name}" for r in range(M) for s in safety], "roundabout",
             planner="consensus",
             consensus={"iterations": res.iterations, "pairs": int(len(pairs)),
                        "primal_m": res.log[-1].primal, "dual_m": res.log[-1].dual,
                        "rho": res.log[-1].rho, "agent_step_s": res.timings["agents"],
                        "pair_step_s": res.timings["pairs"], "note": None})
    err, turn = misses(a.X[:, -1], zg)
    late = np.flatnonzero(~reached(err, turn))
    if late.size and stages > 1:             # a crossing that needs longer: a second stage
        try:
            rest = plan_consensus(a.X[:, -1, :3], goals, cfg, arena, dt, FINISH_STEPS, margin,
                                  executor, None, consensus, stages - 1)
        except (PlanError, ValueError) as exc:
            raise PlanError(f"robot {late[0] + 1} ends {err[late[0]] * 100:.1f} cm from its "
                            f"goal after {N} steps, and a second stage of {FINISH_STEPS} "
                            f"steps fails ({exc}){longer.replace(', or', ':', 1)}") from None
        p = _in_turn(p, rest, f"robots {', '.join(str(r + 1) for r in late)} reach their "
                             f"goals in a second stage of {FINISH_STEPS} steps")
    elif late.size:
        r = int(late[0])
        raise PlanError(f"the consensus plan of robot {r + 1} ends {err[r] * 100:.1f} cm and "
                        f"{turn[r]:.3f} rad from its goal (at most {GOAL_POSITION * 100:.0f} "
                        f"cm and {GOAL_HEADING} rad)")
    p.plan_time_s = time.perf_counter() - t_start
    return p


def _in_turn(first: Plan, then: Plan, note: str) -> Plan:
    """The plan `first` followed by `then`, which starts where it ends."""
    c = dict(first.consensus, note=note)
    for k in ("iterations", "agent_step_s", "pair_step_s"):
        c[k] += then.consensus[k]
    return Plan(np.concatenate([first.X, then.X[1:]]), np.concatenate([first.U, then.U]),
                np.concatenate([first.K, then.K]), first.cost + then.cost,
                first.iterations + then.iterations, True, then.reason, 0.0,
                list(np.minimum(first.min_h, then.min_h)), first.safety_names, first.guess,
                planner="consensus", consensus=c)


def _consensus(g, own, z0, warm, pairs, margin, bounds, consensus, executor, free, gap):
    """The consensus, tried once more with twice the DDP iterations a round where it does
    not converge or its plan breaks the margin. Returns (ConsensusResult or None, the
    ConsensusOptions of the last try, what failed)."""
    tried = []
    every = np.stack(np.triu_indices(len(z0), 1), axis=1)      # every pair, coupled or not
    for c in (consensus, replace(consensus, inner_iter=2 * consensus.inner_iter)):
        try:
            res = solve_consensus(g, own, z0, warm, pairs, (0, 1), margin,
                                  control_bounds=bounds,
                                  options=Options(method="ilqr", regularization=REGULARIZATION),
                                  consensus=c, executor=executor, free=free, opening=gap)
        except ConsensusError as exc:
            tried.append(f"{exc} ({c.inner_iter} DDP iterations a round)")
            continue
        broken = shortfall(res.agents.X[:, :, :2], every, margin, gap, c)
        if not broken:
            return res, c, tried
        tried.append(f"the consensus plan does not keep fleet.margin = {margin} m: "
                     f"{broken.replace('agents', 'robots', 1)}")
    return None, c, tried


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


def _alone(g, soft, full, z0, zg, bounds, cfg: PlanConfig, executor, size, longer=""):
    """Every robot planned alone, group by group as the consensus's agent steps: (X, U, K,
    iterations). A robot that has not reached its goal after ALONE_ITERATIONS goes on for
    plan.max_iter from its plan, then from standing still; PlanError naming it if none
    arrives."""
    M, N = soft.shape[0], soft.shape[1]
    U0 = np.zeros((M, N, 2))
    U0[:, :, 0], U0[:, :, 1] = -ROUNDABOUT, ROUNDABOUT
    X, U, K, iterations = _stages(g, soft, full, z0, U0, bounds, cfg, executor, size,
                                  min(cfg.max_iter, ALONE_ITERATIONS))
    for guess in ("its plan", "standing still"):
        late = np.flatnonzero(~reached(*misses(X[:, -1], zg)))
        if late.size == 0:
            break
        start = Policy(X[late], U[late], K[late]) if guess == "its plan" else \
            np.zeros((late.size, N, 2))
        Xb, Ub, Kb, more = _stages(g, None if guess == "its plan" else soft.select(late),
                                   full.select(late), z0[late], start, bounds, cfg, executor,
                                   size, cfg.max_iter)
        X[late], U[late], K[late] = Xb, Ub, Kb
        iterations += more
    err, turn = misses(X[:, -1], zg)
    late = np.flatnonzero(~reached(err, turn))
    if late.size:
        r = int(late[0])
        raise PlanError(f"the plan of robot {r + 1} alone does not reach its goal (final error "
                        f"{err[r] * 100:.1f} cm, {turn[r]:.3f} rad after {iterations} "
                        f"iterations): move its start or goal{longer}")
    return X, U, K, iterations


def _stages(g, soft, full, z0, start, bounds, cfg: PlanConfig, executor, size, count):
    """The planner's two stages from `start` (controls [A, N, 2] or a Policy): Gauss-Newton
    on the softer terminal cost `soft` (None: skipped), then at most `count` DDP iterations;
    each stage one task per group of `size` robots."""
    A = len(z0)
    groups = [np.arange(s, min(s + size, A)) for s in range(0, A, size)]
    X = U = K = None
    iterations = 0
    for cost, (_, method, most) in zip((soft, full), stages(cfg, count)):
        if most == 0 or cost is None:
            continue
        opts = Options(method=method, regularization=REGULARIZATION, max_iter=most)
        warm = start if X is None else Policy(X, U, K)      # controls [A, N, 2] or a Policy
        tasks = [(g, cost.select(grp), z0[grp], Policy(warm.X[grp], warm.U[grp], warm.K[grp])
                  if isinstance(warm, Policy) else warm[grp], bounds, opts) for grp in groups]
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
        np.clip(P[..., 0], arena.xmin + wall, arena.xmax - wall, out=P[..., 0])
        np.clip(P[..., 1], arena.ymin + wall, arena.ymax - wall, out=P[..., 1])
        for c, R in discs:            # the points inside a disc onto its circle
            v = P - c
            n = np.hypot(v[..., 0], v[..., 1])
            inside = n < R
            if inside.any():
                P[inside] = c + R * v[inside] / np.where(n[inside] > 1e-12, n[inside],
                                                         1.0)[:, None]
        return P
    return project
