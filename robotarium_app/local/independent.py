"""Every robot planned as if it were alone: what planning robot by robot gives, the
comparison that shows why several robots are planned jointly."""

from __future__ import annotations

import numpy as np

from robotarium_app.onboard.config import PlanConfig
from robotarium_app.onboard.model import TIME_STEP
from robotarium_app.onboard.planner import Arena, Plan, plan, side_by_side


def plan_alone(starts, goals, cfg: PlanConfig, arena: Arena = Arena(),
               dt: float = TIME_STEP, N: int | None = None) -> Plan:
    """`plan` of each start [M, 3] to its goal [M, 3], side by side as one Plan of M robots
    (block-diagonal gains: no robot reacts to another)."""
    plans = [plan(s, g, cfg, arena, dt, N) for s, g in zip(starts, goals)]
    return Plan(np.hstack([p.X for p in plans]), np.hstack([p.U for p in plans]),
                side_by_side([p.K for p in plans]),
                float(sum(p.cost for p in plans)), sum(p.iterations for p in plans), True,
                "; ".join(sorted({p.reason for p in plans})),
                float(sum(p.plan_time_s for p in plans)),
                [h for p in plans for h in p.min_h],
                [f"robot {r + 1}: {n}" for r, p in enumerate(plans) for n in p.safety_names],
                ", ".join(sorted({p.guess for p in plans})))


def plan_from_here(robot, goals, cfg, N, say) -> Plan:
    """Every robot planned alone from the poses measured now to goals [M, 3]."""
    here = robot.pose().reshape(-1, 3)
    p = plan_alone(here, goals, cfg.plan, robot.arena, robot.time_step, N)
    say(f"planned {len(here)} robots each alone in {p.plan_time_s:.2f} s: {p.iterations} "
        f"iterations, cost {p.cost:.4g}, {N} steps ({N * robot.time_step:.1f} s)"
        + ("" if p.guess == "standing still" else f"; from the guess: {p.guess}"))
    return p
