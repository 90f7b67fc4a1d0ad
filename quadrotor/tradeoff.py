"""The MPC's window against its iterations per step: part 2's disturbed run repeated for
every pair of `part2.tradeoff_horizons` and `part2.tradeoff_iterations`, each scored by
its final error and its time per step (what a longer window or more iterations buy and
what they cost). Each pair runs `part2.tradeoff_repeats` times, the pairs taking turns,
so that a slow spell of the machine falls on all of them: its times are the median of
its runs' medians, with their range; its errors are its first run's (the runs differ
only in their timings)."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from . import mpc
from .config import Config


@dataclass
class TradeoffRow:
    """One run of the trade-off (summary.json's part2.tradeoff entries)."""

    horizon: int
    iterations: int
    final_position_error_m: float
    step_p50_ms: float                  # the median over the repeats of each run's median
    step_p99_ms: float                  # ... and of each run's 99th percentile
    replan_failures: int
    diverged_at_s: float | None
    step_p50_runs_ms: list = None       # every repeat's median time per re-plan


def run(config: Config, problem, plan, main: mpc.MPCSummary) -> list[TradeoffRow]:
    """The rows, in the order of the settings; `main` is the first run of part 2's own pair."""
    c, N = config.part2, plan.U.shape[0]
    pairs = [(H, it) for H in c.tradeoff_horizons for it in c.tradeoff_iterations]
    runs = {p: [] for p in pairs}
    for repeat in range(c.tradeoff_repeats):
        for H, it in pairs:
            if (H, it) == (c.horizon, c.iterations) and repeat == 0:
                runs[H, it].append(main)
                continue
            cfg = replace(config, part2=replace(c, horizon=H, iterations=it))
            runs[H, it].append(mpc.run_mpc(cfg, problem, plan, progress=False)
                               .summary(cfg, problem.goal, N))
    rows = []
    for (H, it), done in runs.items():
        s, p50 = done[0], [r.step_time_ms["p50"] for r in done]
        rows.append(TradeoffRow(H, it, s.final_position_error_m, float(np.median(p50)),
                                float(np.median([r.step_time_ms["p99"] for r in done])),
                                s.replan_failures, s.diverged_at_s, p50))
    return rows
