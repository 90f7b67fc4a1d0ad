"""The two planners of several robots side by side on the default layout: the joint plan
(one problem with a barrier state per pair of robots: the reference) and the consensus
(one small DDP per robot, `onboard.consensus`), planning only. Both are scored by the
same measure: the sum of every robot's own cost (what the consensus minimises; the
joint plan's pair barriers left out)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core_ddp import BarrierDynamics
from core_ddp.consensus import in_process
from robotarium_app.onboard.consensus import costs
from robotarium_app.onboard.fleet import layout
from robotarium_app.onboard.model import WheelUnicycle, wrap
from robotarium_app.onboard.planner import Arena, Plan, safety_functions
from robotarium_app.onboard.session import PLANNERS

SIZES = (4, 8)          # robots compared (at most the session's); the joint plan of 8 takes s


@dataclass(frozen=True)
class PlannerRow:
    """One plan: its robots and planner, plan time (s), the robots' own costs summed, the
    closest pair (m), DDP iterations and (consensus) consensus iterations."""

    robots: int
    planner: str
    plan_time_s: float
    own_cost: float
    min_pair_distance_m: float
    iterations: int
    consensus_iterations: int | None = None


def compare(cfg, M: int, arena: Arena, dt: float, executor=in_process, say=print) -> list:
    """PlannerRows of both planners for each size of SIZES up to M (M itself when smaller)."""
    rows = []
    for size in sorted({min(s, M) for s in SIZES}):
        starts, goals = layout(size)
        for name in ("joint", "consensus"):
            p = PLANNERS[name](starts, goals, cfg.plan, arena, dt, cfg.plan.N, cfg.fleet.margin,
                               executor, "plan.N")
            rows.append(PlannerRow(size, name, p.plan_time_s,
                                   own_cost(p, goals, cfg, arena, dt), p.min_pair_distance(),
                                   p.iterations,
                                   p.consensus["iterations"] if p.consensus else None))
            say(f"compared planners: {size} robots {name}, {p.plan_time_s:.2f} s, own cost "
                f"{rows[-1].own_cost:.1f}")
    return rows


def own_cost(p: Plan, goals, cfg, arena: Arena, dt: float) -> float:
    """The sum over the robots of each one's own cost along the plan p (goals [M, 3])."""
    g = BarrierDynamics(WheelUnicycle(dt), safety_functions(cfg.plan, arena), goals[0],
                        cfg.plan.barrier, "product")
    Z = np.stack([np.stack([g.lift(x) for x in p.X[:, 3 * r: 3 * r + 3]])
                  for r in range(p.M)])
    U = np.stack([p.U[:, 2 * r: 2 * r + 2] for r in range(p.M)])
    goals = np.array(goals, dtype=float)
    goals[:, 2] = Z[:, 0, 2] + wrap(goals[:, 2] - Z[:, 0, 2])    # the shorter turn, as planned
    zg = np.stack([g.lift(s) for s in goals])
    return float(costs(cfg.plan, zg, p.U.shape[0]).totals(Z, U).sum())
