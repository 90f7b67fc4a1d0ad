"""Agents coupled by pairwise separation, one small DDP per agent coordinated by consensus
(ADMM; the structure of Saravanos, Aoyama, Zhu and Theodorou, "Distributed Differential
Dynamic Programming Architectures for Large-Scale Multi-Agent Control", IEEE T-RO 2023).

Every agent a has its own dynamics, cost and barrier states; a pair (a, b) must keep the
points p_a = x_a[P], p_b = x_b[P] (P: the position indices) at least d apart at every
step. The pair holds its own copies (c_a, c_b) of the two trajectories, kept d + slack
apart, and ADMM splits the problem into (scaled form, dual y per copy):

1. the agent step: every agent solves its own problem plus, for every pair it is in
   and every step where the pair is near, (rho / 2) |p_a - (c - y)|^2 (a quadratic pull
   towards the copies, `AgentCosts.with_pull`), a few DDP iterations warm started from
   its last plan (`core_ddp.agents.solve_agents`, all agents of a group in one batch);
2. the pair step: each pair's copies are the projection of (p_a + y_a, p_b + y_b) onto
   (c_a - c_b) . n >= d + slack, n the direction from b to a: the separation
   linearised about the agents' arrangement (a convex set; the circle |c_a - c_b| >=
   d itself made the copies swap sides from one iteration to the next), and into the
   agents' free space when given;
3. the dual step: y += p - c.

It stops when the primal residual max |p - c| and the dual residual max |c - c_prev|
(both in the positions' units) are below their tolerances, and then checks every
pair's distance on the agents' actual trajectories against d. Only pairs that can come
within d of each other over the horizon are coupled (`reachable_pairs`: a bound from
the starts, the goals and the largest speed), so the work per agent stays bounded as
the number of agents grows. The agent step runs group by group (fixed groups, so the
result does not depend on where they run): in this process, or on a Dask cluster
through `executor` (any function mapping a function over argument tuples).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, fields

import numpy as np

from ._reduce import reduce_last
from .agents import AgentCosts, AgentsResult, solve_agents
from .options import Options, _integer
from .policy import Policy


class ConsensusError(RuntimeError):
    """The consensus did not converge, or its plan breaks a pair's margin: nothing moves."""


@dataclass(frozen=True)
class ConsensusOptions:
    """The thresholds of `solve_consensus`, each with its default."""

    rho: float = 50.0              # initial penalty of the pull towards the copies
    rho_factor: float = 2.0        # residual balancing: rho times or divided by this ...
    rho_balance: float = 10.0      # ... when one residual is this many times the other
    rho_max: float = 1e5           # rho is kept at most this
    max_iter: int = 300            # consensus iterations at most
    inner_iter: int = 1            # DDP iterations of each agent step (docs/robotarium.md)
    tol_primal: float = 5e-3       # converged: max |p - c| below this (position units) ...
    tol_dual: float = 5e-3         # ... and max |c - c_prev| below this
    slack: float = 0.02            # the copies are kept d + slack apart
    near: float = 0.3              # a pair pulls at the steps where it is closer than d + this,
    prox: float = 0.1              # ... with rho, or with prox rho where its constraint holds
    relax: float = 1.3             # over-relaxation of the pair step, in [1, 2)
    stall: int = 20                # rho times rho_factor when the larger residual has not
                                   # fallen by a tenth in this many iterations
    group_size: int = 25           # agents per agent-step task

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in ("max_iter", "inner_iter", "group_size", "stall"):
                if not _integer(v) or v < 1:
                    raise ValueError(f"consensus {f.name} must be a positive integer, got {v!r}")
            elif not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"consensus {f.name} must be a positive number, got {v!r}")
        if self.rho_factor <= 1 or self.rho_balance <= 1:
            raise ValueError("consensus rho_factor and rho_balance must be > 1")
        if self.slack <= 2 * self.tol_primal:
            raise ValueError(f"consensus slack ({self.slack}) must exceed twice tol_primal "
                             f"({self.tol_primal}): the margin then holds on the trajectories")


@dataclass
class ConsensusRecord:
    """One consensus iteration: residuals (position units), rho, near (pair, step) entries,
    wall time since the start."""

    iteration: int
    primal: float
    dual: float
    rho: float
    near: int
    time_s: float


@dataclass
class ConsensusResult:
    """The agents' plans (`agents`: an `AgentsResult` of the last agent step, with the pull
    in its costs), the iterations, whether the residuals fell below their tolerances, why
    it stopped, the log (`ConsensusRecord` per iteration), the coupled pairs [E, 2], the
    closest distance of any pair on the agents' trajectories, and the timings (s: 'agents',
    'pairs', 'total')."""

    agents: AgentsResult
    iterations: int
    converged: bool
    reason: str
    log: list
    pairs: np.ndarray
    min_distance: float
    timings: dict = field(default_factory=dict)


def reachable_pairs(starts, goals, speed: float, horizon: float, distance: float) -> np.ndarray:
    """The pairs (a, b), a < b, of agents that can come within `distance` of each other at
    some time of the horizon: [E, 2]. starts, goals: [A, 2] positions; an agent moving at
    most `speed` is within speed t of its start and speed (horizon - t) of its goal at
    time t, so two agents can meet only if, at some t, the two bounds allow it for both
    discs around the starts, both around the goals and both crossings."""
    starts, goals = np.asarray(starts, float), np.asarray(goals, float)
    A = len(starts)
    a, b = np.triu_indices(A, 1)
    if a.size == 0:
        return np.zeros((0, 2), dtype=int)
    t = np.linspace(0.0, horizon, 41)[None, :]
    ss, gg, sg, gs = (np.sqrt(reduce_last((p[a] - q[b]) ** 2))[:, None] for p, q in
                      ((starts, starts), (goals, goals), (starts, goals), (goals, starts)))
    go = speed * (horizon - t)
    meet = (ss <= 2 * speed * t + distance) & (gg <= 2 * go + distance) & \
        (sg <= speed * t + go + distance) & (gs <= go + speed * t + distance)
    keep = meet.any(axis=1)
    return np.stack([a[keep], b[keep]], axis=1)


def in_process(fn, tasks):
    """The executor that runs every task here, in order."""
    return [fn(*task) for task in tasks]


def solve_consensus(dynamics, costs: AgentCosts, x0, warm: Policy, pairs, positions,
                    distance: float, *, control_bounds=None, options: Options | None = None,
                    consensus: ConsensusOptions | None = None, executor=in_process,
                    free=None, opening=None, callback=None) -> ConsensusResult:
    """Plan A agents kept `distance` apart (see the module docstring).

    dynamics: the agents' model; costs: their own costs (`AgentCosts`); x0: [A, n]; warm:
    every agent's initial plan, a `Policy` with the agent axis first (X [A, N+1, n], U, K):
    their plans alone, say; pairs: [E, 2] the coupled pairs (`reachable_pairs`); positions:
    the indices P of the agent state kept apart; options: the DDP options of the agent steps
    (max_iter is consensus.inner_iter); executor(fn, tasks) -> results: where the agent
    steps run (`in_process`, or a Dask client's map and gather); free: the agents' free
    space as a projection of points [..., k] into it (walls and obstacles), so that the
    copies stay where the agents can go (None: everywhere); opening: [N+1], by how much a
    pair that starts closer than `distance` (after a run that drifted) can have opened its
    gap by each step (what the agents' speed allows, after they turn; None: the gap is asked
    for at once); callback: called with each `ConsensusRecord`. Raises ConsensusError when
    the residuals do not fall below their tolerances within max_iter, or when a pair is
    closer than `distance` (or its opening gap) on the final plans.
    """
    c = consensus or ConsensusOptions()
    opts = (options or Options()).updated(max_iter=c.inner_iter)
    t_start = time.perf_counter()
    A, N, n, m = costs.shape
    P = np.asarray(positions, dtype=int)
    pairs = np.asarray(pairs, dtype=int).reshape(-1, 2)
    if not (np.isfinite(distance) and distance > 0):
        raise ValueError(f"distance must be positive, got {distance!r}")
    X, U, K = (np.array(a, dtype=float) for a in (warm.X, warm.U, warm.K))
    groups = [np.arange(s, min(s + c.group_size, A)) for s in range(0, A, c.group_size)]
    E = len(pairs)
    ia, ib = pairs[:, 0], pairs[:, 1]
    y = np.zeros((E, N + 1, 2, len(P)))       # scaled duals of the copies of a and b
    rho = c.rho
    pa, pb = X[ia][:, :, P], X[ib][:, :, P]
    d, _ = gaps(X[:, 0][:, P], pairs, N, distance, opening, c, X[:, N][:, P])
    near = _near(pa, pb, y, distance + c.near)
    copies = np.stack([pa, pb], axis=2)       # a far pair's copies are its agents' points
    e, t = np.nonzero(near)
    copies[e, t] = _project(pa[e, t], pb[e, t], y[e, t], d[e, t],
                            _first_sides(pa, pb, distance + c.slack)[e, t], t == 0, free)
    log, timings = [], {"agents": 0.0, "pairs": 0.0}
    converged, reason = False, f"max_iter: the residuals stayed above their tolerances after " \
        f"{c.max_iter} iterations"
    result, best, since = None, math.inf, 0
    for it in range(1, c.max_iter + 1):
        # 1. the agent step: every agent's problem with its pull towards the copies
        weight, target = _pull(A, N, P, pairs, copies, y, near, rho, c.prox)
        t0 = time.perf_counter()
        pulled = costs.with_pull(weight, target, P)
        tasks = [(dynamics, pulled.select(g), x0[g], Policy(X[g], U[g], K[g]), control_bounds,
                  opts) for g in groups]
        parts = executor(agent_step, tasks)
        opts = opts.updated(check=False)   # the derivatives scanned in the first round only
        timings["agents"] += time.perf_counter() - t0
        result = _joined(parts, A)
        X, U, K = result.X, result.U, result.K
        # 2. the pair step and 3. the dual step, on the near (pair, step) entries
        t0 = time.perf_counter()
        XP = X[:, :, P]                            # the agents' points [A, N+1, k]
        pa, pb = XP[ia], XP[ib]
        near = _near(pa, pb, y, distance + c.near)
        e, t = np.nonzero(near)
        points = np.stack([pa[e, t], pb[e, t]], axis=1)            # [K, 2, k]
        dual_near, old = y[e, t], copies[e, t]
        # over-relaxation (Boyd et al. 2011, 3.4.3): the step projects a point between the
        # agents' and their last copies', relax of the way past the copies
        relaxed = c.relax * points + (1.0 - c.relax) * old
        new = _project(relaxed[:, 0], relaxed[:, 1], dual_near, d[e, t], _sides(old), t == 0,
                       free)
        y[e, t] = dual_near + relaxed - new        # (every other entry's dual is 0)
        primal = _largest(points - new)
        dual = _largest(new - old)
        copies = np.stack([pa, pb], axis=2)
        copies[e, t] = new
        timings["pairs"] += time.perf_counter() - t0
        record = ConsensusRecord(it, primal, dual, rho, int(near.sum()),
                                 time.perf_counter() - t_start)
        log.append(record)
        if callback is not None:
            callback(record)
        if primal <= c.tol_primal and dual <= c.tol_dual:
            converged, reason = True, "residuals: primal and dual residuals below tolerance"
            break
        # residual balancing (Boyd et al. 2011, 3.4.1), and a stiffer pull when the
        # residuals stall (the problem is not convex); the scaled duals follow rho
        worst = max(primal, dual)
        best, since = (worst, 0) if worst < 0.9 * best else (best, since + 1)
        if since >= c.stall and rho * c.rho_factor <= c.rho_max:
            rho *= c.rho_factor
            y /= c.rho_factor
            best, since = worst, 0
        elif primal > c.rho_balance * dual and rho * c.rho_factor <= c.rho_max:
            rho *= c.rho_factor
            y /= c.rho_factor
        elif dual > c.rho_balance * primal:
            rho /= c.rho_factor
            y *= c.rho_factor
    closest = min_distance(result.X[:, :, P], pairs)
    timings["total"] = time.perf_counter() - t_start
    out = ConsensusResult(result, len(log), converged, reason, log, pairs, closest, timings)
    if not converged:
        raise ConsensusError(f"the consensus did not converge: {reason} (primal "
                             f"{log[-1].primal:.3g}, dual {log[-1].dual:.3g})")
    broken = shortfall(result.X[:, :, P], pairs, distance, opening, c)
    if broken:
        raise ConsensusError(f"the consensus plan breaks the margin: {broken}")
    return out


def gaps(points0, pairs, N: int, distance: float, opening=None, c=ConsensusOptions(),
         points_N=None):
    """What every (pair, step) is asked [E, N+1] of the copies and of the plan: d + slack
    and d. A pair that starts closer (points0 [A, k], the agents at step 0) is asked for
    the gap it has plus opening[t] (see `solve_consensus`), and of the plan no less than
    the gap it has until then (opening None: d + slack at once). A pair whose ends
    (points_N [A, k], where the warm plans end at step N) are closer than d + slack
    asks its copies, towards the end, for no more than d + 2 tol_primal or the ends'
    gap, plus opening[N - t] (so that the agents can reach their ends and still keep
    d)."""
    pairs = np.asarray(pairs, dtype=int).reshape(-1, 2)
    gap0 = np.linalg.norm(points0[pairs[:, 0]] - points0[pairs[:, 1]], axis=1)[:, None]
    if opening is None:
        ramp = np.full((len(pairs), N + 1), np.inf)
    else:
        opening = np.asarray(opening, dtype=float).reshape(1, N + 1)
        ramp = gap0 + opening
    copies = np.minimum(distance + c.slack, ramp)
    if points_N is not None and opening is not None:
        gapN = np.linalg.norm(points_N[pairs[:, 0]] - points_N[pairs[:, 1]], axis=1)[:, None]
        end = np.maximum(gapN, distance + 2 * c.tol_primal) + opening[:, ::-1]
        copies = np.minimum(copies, end)
    plan = np.where(ramp >= distance + c.slack, distance,
                    np.minimum(gap0, distance) - 2 * c.tol_primal)
    return copies, plan


def shortfall(points, pairs, distance: float, opening=None, c=ConsensusOptions()) -> str:
    """"" when every pair of agents keeps what `gaps` asks of the plan along points [A, T,
    k], else where it first does not, in words (agents numbered from 1)."""
    pairs = np.asarray(pairs, dtype=int).reshape(-1, 2)
    if len(pairs) == 0:
        return ""
    _, plan = gaps(points[:, 0], pairs, points.shape[1] - 1, distance, opening, c)
    gap = np.sqrt(reduce_last((points[pairs[:, 0]] - points[pairs[:, 1]]) ** 2))
    short = gap - plan
    if short.min() >= 0:
        return ""
    i, k = np.unravel_index(np.argmin(short), short.shape)
    return (f"agents {pairs[i, 0] + 1} and {pairs[i, 1] + 1} come {gap[i, k]:.4g} apart at "
            f"step {k}, less than {plan[i, k]:.4g}")


def agent_step(dynamics, costs: AgentCosts, x0, warm: Policy, control_bounds, options):
    """One group's agent step (a task of the executor): its agents' DDP from their plans."""
    return solve_agents(dynamics, costs, x0, warm, control_bounds=control_bounds,
                        options=options)


def min_distance(points, pairs) -> float:
    """The smallest distance between the two agents of any pair: points [A, T, d]."""
    if len(pairs) == 0:
        return math.inf
    pairs = np.asarray(pairs)
    d = np.sqrt(reduce_last((points[pairs[:, 0]] - points[pairs[:, 1]]) ** 2))
    return float(d.min())


def _project(pa, pb, y, d, side, start, free=None, rounds=3):
    """The copies [K, 2, k] of K (pair, step) entries: (pa + y_a, pb + y_b) (pa, pb: [K,
    k], y: [K, 2, k]) on the half-space (c_a - c_b) . n >= d [K], n the direction from b to a
    where the agents are apart (more than d / 2) and `side` [K, k] (the direction the
    copies had) where they are not: the separation constraint linearised about the
    agents' arrangement, so that the copies never ask two agents to pass through each
    other, and the projection is convex (a shift of the two along n by half the
    shortfall each). With `free`, the copies are also kept in the agents' free space,
    alternating the two projections `rounds` times. Entries at the fixed start (`start`
    [K]) keep the agents' points."""
    d = np.asarray(d, dtype=float).reshape(-1, 1)
    gap = pa - pb
    g = np.sqrt(reduce_last(gap ** 2))[:, None]
    n = np.where(g > 0.5 * d, gap / np.where(g > 1e-12, g, 1.0), side)
    out = np.empty((len(pa), 2, pa.shape[1]))
    np.add(pa, y[:, 0], out=out[:, 0])
    np.add(pb, y[:, 1], out=out[:, 1])
    for _ in range(rounds if free is not None else 1):
        # half the shortfall of (c_a - c_b) . n below d each way along n (in place)
        half = d - reduce_last((out[:, 0] - out[:, 1]) * n)[:, None]
        np.maximum(half, 0.0, out=half)
        half *= 0.5
        half = half * n
        out[:, 0] += half
        out[:, 1] -= half
        if free is not None:
            out = free(out)
    out[start, 0], out[start, 1] = pa[start], pb[start]
    return out


def _first_sides(pa, pb, d):
    """The side each (pair, step) starts with [E, T, k]: where the two points are closer
    than d, the two pass each other with their relative velocity on the left (head-on,
    side by side, not one after the other); elsewhere the direction from b to a."""
    v = pa - pb
    n = np.sqrt(reduce_last(v ** 2))[..., None]
    away, tie = v / np.where(n > 1e-12, n, 1.0), np.eye(v.shape[-1])[0]   # tie: the first axis
    rel = np.gradient(v, axis=1)
    if v.shape[2] == 2:
        left = np.stack([rel[..., 1], -rel[..., 0]], axis=2)
        ln = np.sqrt(reduce_last(left ** 2))[..., None]
        left = np.where(ln > 1e-12, left / np.where(ln > 1e-12, ln, 1.0), tie)
    else:
        left = tie
    return np.where((n < d) | (n <= 1e-12), left, away)


def _sides(copies):
    """The side of each entry: the direction from b's copy to a's, copies [..., 2, k]."""
    v = copies[..., 0, :] - copies[..., 1, :]
    n = np.sqrt(reduce_last(v ** 2))[..., None]
    tie = np.eye(v.shape[-1])[0]         # two copies at one point: the first axis separates
    return np.where(n > 1e-12, v / np.where(n > 1e-12, n, 1.0), tie)


def _near(pa, pb, y, radius):
    """[E, T]: the (pair, step) entries that pull: closer than `radius`, or a dual left."""
    dual = reduce_last(np.abs(y).reshape(*y.shape[:2], -1) > 1e-12, np.logical_or)
    return (np.sqrt(reduce_last((pa - pb) ** 2)) < radius) | dual


def _pull(A, N, P, pairs, copies, y, near, rho, prox):
    """Every agent's pull: weight [A, N+1] and target [A, N+1, k], the weighted mean of its
    copies minus their duals over its near pairs; a pair whose constraint holds (no dual)
    pulls with prox rho only, one that pushes with rho (so that a robot near several
    robots follows the one that needs it to move, not the mean of all)."""
    T, k = N + 1, len(P)
    weight = np.zeros(A * T)
    total = np.zeros((A * T, k))
    e, t = np.nonzero(near)
    for end in (0, 1):
        dual = y[e, t, end]                                      # [K, k]
        w = np.where(reduce_last(np.abs(dual) > 1e-12, np.logical_or), rho, prox * rho)
        row = pairs[e, end] * T + t
        weight += np.bincount(row, w, A * T)
        for j in range(k):
            total[:, j] += np.bincount(row, w * (copies[e, t, end, j] - dual[:, j]), A * T)
    weight, total = weight.reshape(A, T), total.reshape(A, T, k)
    weight[:, 0] = 0.0                     # the start is fixed
    with np.errstate(invalid="ignore", divide="ignore"):
        target = np.where(weight[:, :, None] > 0, total / weight[:, :, None], 0.0)
    return weight, target


def _largest(diff) -> float:
    """The largest norm over the last axis (0 for no entries)."""
    return float(np.sqrt(reduce_last(diff * diff).max())) if diff.size else 0.0


def _joined(parts, A) -> AgentsResult:
    """The groups' results as one, agents in order."""
    cat = np.concatenate
    return AgentsResult(cat([p.X for p in parts]), cat([p.U for p in parts]),
                        cat([p.K for p in parts]), cat([p.k for p in parts]),
                        cat([p.cost for p in parts]), cat([p.iterations for p in parts]),
                        cat([p.converged for p in parts]),
                        [r for p in parts for r in p.reasons],
                        {k: sum(p.timings.get(k, 0.0) for p in parts)
                         for k in ("derivatives", "backward", "rollout", "total")})
