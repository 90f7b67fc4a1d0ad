"""Every robot planned as if it were alone: what planning robot by robot gives, the
comparison that shows why several robots are planned jointly."""

from __future__ import annotations

import numpy as np

from robotarium_app.onboard.config import PlanConfig
from robotarium_app.onboard.model import TIME_STEP
from robotarium_app.onboard.planner import Arena, Plan, checked_poses, plan


def plan_alone(starts, goals, cfg: PlanConfig, arena: Arena = Arena(), dt: float = TIME_STEP,
               N: int | None = None, margin: float | None = None, executor=None,
               key: str | None = None) -> Plan:
    """The independent `Planner`: `plan` of each robot from starts [M, 3] to goals [M, 3]
    as if it were alone (margin unused), side by side as one Plan (no robot reacts to
    another): what planning robot by robot gives."""
    starts, goals = checked_poses(starts, goals, cfg, arena, dt, cfg.N if N is None else N,
                                  key)
    plans = [plan(s, g, cfg, arena, dt, N, key=key) for s, g in zip(starts, goals)]
    return Plan(np.hstack([p.X for p in plans]), np.hstack([p.U for p in plans]),
                np.stack([p.K for p in plans], axis=1),
                float(sum(p.cost for p in plans)), sum(p.iterations for p in plans), True,
                "; ".join(sorted({p.reason for p in plans})),
                float(sum(p.plan_time_s for p in plans)),
                [h for p in plans for h in p.min_h],
                [f"robot {r + 1}: {n}" for r, p in enumerate(plans) for n in p.safety_names],
                ", ".join(sorted({p.guess for p in plans})), planner="independent")
