"""Part 2: recursive MPC (the course's Algorithm 1) on a disturbed plant, against
the part-1 plan applied open loop and with its DDP feedback gains.

Each step t: measure x_hat_t, re-plan with DDP over a window of `horizon`
steps from it (warm started from the previous plan shifted by one step, with
its feedback policy, `iterations` DDP iterations), apply the first control
(`quadrotor.mpc`). The plant is the model with a heavier body, a wind and
noisy measurements (`[part2]` of the config).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from appkit.results import PartResult
from appkit.settings import as_dict
from core_ddp import check_memory

from . import mpc, plots
from .config import Config
from .part1 import Part1Result, final_errors, reading


@dataclass
class RunSummary:
    """A controller's final errors (at its last valid state if it diverged)."""

    final_position_error_m: float
    final_speed_mps: float
    diverged_at_s: float | None


@dataclass
class Disturbances:
    enabled: bool
    mass_scale: float
    inertia_scale: float
    wind_N: list
    noise_std: list
    seed: int


@dataclass
class Part2Summary:
    """summary.json's part2 entry."""

    open_loop: RunSummary
    feedback: RunSummary
    mpc: mpc.MPCSummary
    disturbances: Disturbances
    horizon: int
    iterations: int
    shrink: bool


def check(config: Config):
    """Everything of part 2 that can be refused before any work, naming the key."""
    c, N = config.part2, config.part1.N
    if not c.shrink and c.horizon > N:
        raise ValueError(f"part2.horizon = {c.horizon} is longer than part1.N = {N}: with "
                         f"part2.shrink = false every window would reach past tf by more "
                         f"than the whole part-1 plan that warm-starts it; use a horizon of "
                         f"at most {N}, or part2.shrink = true")
    check_memory(c.horizon, 12, 4, "part2.horizon")


def run(config: Config, part1: Part1Result, progress=True) -> PartResult:
    """The three controllers on the same disturbed plant (same noise seed)."""
    prob, plan = part1.problem, part1.plan
    N, dt = plan.U.shape[0], config.model.dt
    runs, ends = {}, {}
    for name, controller in (("open_loop", mpc.OpenLoop(plan)),
                             ("feedback", mpc.PlanFeedback(plan))):
        X, U, diverged_at = mpc.simulate(controller, mpc.make_plant(config), prob.x0, N)
        runs[name] = (X, U)
        e = final_errors(X, prob.goal)
        ends[name] = RunSummary(e.final_position_error_m, e.final_speed_mps,
                                None if diverged_at is None else diverged_at * dt)
    m = mpc.run_mpc(config, prob, plan, progress)
    runs["mpc"] = (m.X, m.U)
    c = config.part2
    s = Part2Summary(ends["open_loop"], ends["feedback"], m.summary(config, prob.goal, N),
                     Disturbances(c.disturbances, c.mass_scale, c.inertia_scale, list(c.wind),
                                  list(c.noise_std), c.seed), c.horizon, c.iterations, c.shrink)
    arrays = {"t": prob.t, "X_plan": plan.X, "U_plan": plan.U}
    for k, (X, U) in runs.items():
        arrays[f"X_{k}"], arrays[f"U_{k}"] = X, U
    arrays["mpc_step_time_s"] = np.array(m.controller.stats.step_time_s)
    settings = as_dict(config)
    failure = m.failure(config, "part 2")
    return PartResult("part2", "Part 2", {"part2": s},
                      figures(config, part1, runs, s, m.controller.stats),
                      {"trajectory_part2.npz": arrays},
                      {k: settings[k] for k in ("model", "part1", "part2")}, lines(s),
                      errors=[failure] if failure else [])


def lines(s: Part2Summary) -> list[str]:
    out = ["part 2 (disturbed plant)        final error (cm)   final speed (cm/s)   note"]
    for k in ("open_loop", "feedback", "mpc"):
        r = getattr(s, k)
        note = f"diverged at {r.diverged_at_s:.2f} s" if r.diverged_at_s is not None else ""
        out.append(f"  {plots.LABELS[k]:<28} {r.final_position_error_m * 100:>16.3f} "
                   f"{r.final_speed_mps * 100:>20.3f}   {note}")
    t = s.mpc.step_time_ms
    out.append(f"  MPC step time p50 {t['p50']:.2f} ms, p99 {t['p99']:.2f} ms, max "
               f"{t['max']:.2f} ms; real-time factor {s.mpc.realtime_factor:.2f}; "
               f"re-plan failures {s.mpc.replan_failures}")
    return out


def figures(config, part1, runs, s: Part2Summary, stats):
    prob, plan = part1.problem, part1.plan
    t = prob.t
    d = s.disturbances
    tag = (f"Plant: mass x{d.mass_scale}, inertia x{d.inertia_scale}, wind {d.wind_N} N, "
           f"noise std {d.noise_std}, seed {d.seed} (disturbances "
           f"{'on' if d.enabled else 'off'}); MPC horizon {s.horizon} steps, "
           f"{s.iterations} iteration(s) per step, shrink {s.shrink}; {reading(config)}.")
    errs = ", ".join(
        f"{plots.LABELS[k]} {getattr(s, k).final_position_error_m * 100:.2f} cm"
        + (f" (diverged at {getattr(s, k).diverged_at_s:.2f} s)"
           if getattr(s, k).diverged_at_s is not None else "")
        for k in runs)
    paths = {"part-1 plan": (plan.X, {"color": plots.COLORS["plan"], "lw": 3, "alpha": 0.5})}
    paths.update({plots.LABELS[k]: (X, {"color": plots.COLORS[k]}) for k, (X, _) in runs.items()})
    return [
        plots.path3d(paths, prob.x0, prob.goal, "Part 2: paths on the disturbed plant",
                     "part2_path3d",
                     f"3D paths of the three controllers. Final errors: {errs}. {tag}",
                     zoom_on=plan.X),
        plots.compare_positions(t, runs, plan.X, "Part 2: positions against time",
                                "part2_positions",
                                f"x, y, z of each controller and the plan. {tag}"),
        plots.tracking_error(t, runs, plan.X, prob.goal, "Part 2: tracking error",
                             "part2_tracking_error",
                             f"Distance of the true position to the part-1 plan and to the "
                             f"goal. {tag}"),
        plots.compare_controls(t, runs, prob.params.hover_thrust, "Part 2: controls",
                               "part2_controls",
                               f"Rotor thrusts applied by each controller. {tag}"),
        plots.step_times(stats.step_time_s, config.model.dt, "Part 2: MPC planning time per step",
                         "part2_step_times",
                         f"Wall time of each re-plan (estimate, warm start, DDP, first control); "
                         f"real-time factor {s.mpc.realtime_factor:.2f}. {tag}"),
    ]
