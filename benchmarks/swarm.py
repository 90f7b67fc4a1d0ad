"""Several robots planned by consensus (`robotarium_app.onboard.consensus`): against the
joint plan on the Robotarium's default layout, the upload's numpy-only path for the
testbed's 20 robots, and swarms beyond the testbed on a larger arena (planning only, no
simulator), in this process and on a Dask LocalCluster."""

from __future__ import annotations

import math
import subprocess
import sys
import time

import numpy as np

from appkit.fields import apply

DASK_ROUNDS = 3   # plans of M robots on each cluster, the two taking turns; medians kept

# The upload's machine: numba absent (core_ddp then runs numpy only, as on the testbed).
NUMPY_ONLY = """
import sys, time, json
class NoNumba:
    def find_spec(self, name, path=None, target=None):
        if name == "numba" or name.startswith("numba."):
            raise ImportError("no numba here")
sys.meta_path.insert(0, NoNumba())
from appkit.fields import apply
from robotarium_app.local.config import AppConfig
from robotarium_app.onboard.consensus import plan_consensus
from robotarium_app.onboard.fleet import fleet
from robotarium_app.onboard.planner import Arena
cfg = apply(AppConfig(), {"fleet": {"robots": %d}})
f = fleet(cfg)
t0 = time.perf_counter()
p = plan_consensus(f.starts, f.goals, cfg.plan, Arena(), 0.033, cfg.plan.N, f.margin)
print(json.dumps({"plan_time_s": time.perf_counter() - t0, "numba": "numba" in sys.modules,
                  "consensus_iterations": p.consensus["iterations"]}))
"""


def grid_swap(M: int, spacing: float = 0.5):
    """M robots on a grid `spacing` apart, the robots of each row swapping places two by
    two (head on), in an arena that grows with M: (starts [M, 3], goals [M, 3], Arena)."""
    from robotarium_app.onboard.planner import Arena
    cols = 2 * math.ceil(math.sqrt(M) / 2)
    rows = math.ceil(M / cols)
    P = np.array([(c * spacing, r * spacing) for r in range(rows) for c in range(cols)][:M])
    P -= P.mean(axis=0)
    goals = P.copy()
    for i in range(0, M - 1, 2):
        goals[i], goals[i + 1] = P[i + 1], P[i]
    heading = np.where(goals[:, 0] > P[:, 0], 0.0, np.pi)
    half = np.abs(P).max(axis=0) + spacing
    return (np.c_[P, heading], np.c_[goals, heading],
            Arena(-half[0], half[0], -half[1], half[1]))


def _row(M, p, wall):
    c = p.consensus
    return {"M": M, "plan_time_s": wall, "consensus_iterations": c["iterations"],
            "pairs": c["pairs"], "per_iteration_s": (c["agent_step_s"] + c["pair_step_s"])
            / c["iterations"], "cost": p.cost, "min_pair_distance_m": p.min_pair_distance()}


def planners(runs, quick):
    """The default layout: the joint and the consensus plan of 4 and 8 robots (time, the
    robots' own costs, closest pair), consensus alone for 20; the upload's numpy-only
    consensus plan of 20 robots in a fresh process."""
    from robotarium_app.local.config import AppConfig
    from robotarium_app.local.planners import own_cost
    from robotarium_app.onboard import planner
    from robotarium_app.onboard.consensus import plan_consensus
    from robotarium_app.onboard.fleet import layout

    from .cases import measure, measure_in_turn
    cfg = AppConfig()
    arena, dt, N, margin = planner.Arena(), 0.033, cfg.plan.N, cfg.fleet.margin
    rows = []
    for M in (4,) if quick else (4, 8, 20):
        starts, goals = layout(M)
        reps = max(1, runs // 3)
        # the consensus and the Robotarium case's one-robot plan taking turns, so that their
        # ratio is of one spell of the machine (measured minutes apart it swung 21x to 47x)
        timed = measure_in_turn({
            "consensus": lambda: plan_consensus(starts, goals, cfg.plan, arena, dt, N, margin),
            "one_robot": lambda: planner.plan(cfg.plan.start, cfg.plan.goal, cfg.plan)}, reps)
        t, c = timed["consensus"]
        row = {"M": M, "consensus_s": t, "one_robot_s": timed["one_robot"][0],
               "consensus_cost": own_cost(c, goals, cfg, arena, dt),
               "consensus_iterations": c.consensus["iterations"],
               "consensus_min_pair_m": c.min_pair_distance()}
        if M <= 8:
            t, j = measure(lambda: planner.plan(starts, goals, cfg.plan, margin=margin), reps)
            row.update(joint_s=t, joint_cost=own_cost(j, goals, cfg, arena, dt),
                       joint_min_pair_m=j.min_pair_distance())
            row["cost_ratio"] = row["consensus_cost"] / row["joint_cost"]
        rows.append(row)
    out = {"N": N, "rows": rows}
    if not quick:
        proc = subprocess.run([sys.executable, "-c", NUMPY_ONLY % 20], capture_output=True,
                              text=True, timeout=1800)
        import json
        out["numpy_only_20"] = json.loads(proc.stdout.strip().splitlines()[-1]) \
            if proc.returncode == 0 else {"skipped": proc.stderr.strip()[-300:]}
    return out


def swarm(runs, quick):
    """Consensus plans of M robots on `grid_swap` (N = 200 steps), the time per consensus
    iteration against M with its fitted exponent, and the largest M on a Dask
    LocalCluster of 1 and of 2 workers."""
    from appkit.cluster import cluster, executor
    from robotarium_app.local.config import AppConfig
    from robotarium_app.onboard.consensus import plan_consensus
    N, margin = 200, 0.2
    cfg = apply(AppConfig(), {"plan": {"obstacles": [], "N": N}})
    sizes = (8, 20) if quick else (8, 20, 50, 100, 200)
    rows = []
    for M in sizes:
        starts, goals, arena = grid_swap(M)
        t0 = time.perf_counter()
        p = plan_consensus(starts, goals, cfg.plan, arena, 0.033, N, margin)
        rows.append(_row(M, p, time.perf_counter() - t0))
    x = np.log([r["M"] for r in rows])
    y = np.log([r["per_iteration_s"] for r in rows])
    out = {"N": N, "rows": rows, "per_iteration_exponent": float(np.polyfit(x, y, 1)[0])}
    if quick:
        out["dask"] = {"skipped": "quick run"}
        return out
    M = sizes[-1]
    starts, goals, arena = grid_swap(M)
    rows = {1: [], 2: []}
    with cluster(workers=1) as one, cluster(workers=2) as two:
        engines = {1: executor(one), 2: executor(two)}
        for ex in engines.values():                                              # warm
            plan_consensus(starts, goals, cfg.plan, arena, 0.033, N, margin, ex)
        for _ in range(DASK_ROUNDS):      # taking turns, so that a slow spell falls on both
            for workers, ex in engines.items():
                t0 = time.perf_counter()
                p = plan_consensus(starts, goals, cfg.plan, arena, 0.033, N, margin, ex)
                rows[workers].append(_row(M, p, time.perf_counter() - t0))
    dask = {w: {**r[-1], "plan_time_s": float(np.median([x["plan_time_s"] for x in r])),
                "per_iteration_s": float(np.median([x["per_iteration_s"] for x in r])),
                "plan_times_s": [x["plan_time_s"] for x in r]} for w, r in rows.items()}
    out["dask"] = {"M": M, "rounds": DASK_ROUNDS, "workers_1": dask[1], "workers_2": dask[2],
                   "speedup_2_workers": dask[1]["plan_time_s"] / dask[2]["plan_time_s"]}
    return out

