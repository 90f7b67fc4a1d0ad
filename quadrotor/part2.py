"""Part 2: recursive MPC (the course's Algorithm 1) on a disturbed plant, against
the part-1 plan applied open loop and with its DDP feedback gains.

Each step t: measure x_hat_t, re-plan with DDP over a window of `horizon`
steps from it (warm started from the previous plan shifted by one step, with
its feedback policy, `iterations` DDP iterations), apply the first control
(`quadrotor.mpc`). The plant is the model with a heavier body, a wind and
noisy measurements (`[part2]` of the config).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from appkit.document import Table
from appkit.fields import as_dict
from appkit.results import PartResult
from core_ddp import check_memory

from . import animation, mpc, plots, tradeoff
from . import model as quad
from .config import Config
from .part1 import BY_BLOCKS, STATE_WEIGHT_UNITS, Part1Result, final_errors, missed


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
    forgetting: float = 1.0     # the estimator's forgetting factor gamma
    residual_noise_mps2: float = None   # the std of each residual component from the
    #                                     velocity noise differenced, sqrt(2) sigma_v / dt
    memory_steps: float = None  # the steps the forgetting averages over, 1 / (1 - gamma)


@dataclass
class Spread:
    """The offset-free MPC over `count` seeds of the noise, from `first`: each metric's
    {"mean", "sd", "median", "min", "max"} (sd: the sample standard deviation), and the
    runs' totals."""

    count: int
    first: int
    last: int
    final_position_error_m: dict
    final_speed_mps: dict
    step_time_p50_ms: dict
    replan_failures: int           # over every run
    diverged: int                  # runs


START_S = 0.5               # s: the start-up over which the MPC's thrust after step 0 is read


def start_thrust(U, dt: float) -> dict | None:
    """The mean rotor thrust (N) of the MPC's first control U[0] (no residual measured yet:
    the estimate is the prior) and over the next START_S; None for a run that short."""
    n = int(round(START_S / dt))
    if len(U) <= n or not np.all(np.isfinite(U[: n + 1])):
        return None
    return {"first_N": float(U[0].mean()), "next_N": float(U[1: n + 1].mean())}


def short_windows(step_time_s, horizon: int) -> dict | None:
    """Fig. 11's fast re-plans: those of the last `horizon` steps (the window shrinking)
    faster than every re-plan before it; their count, the first step among them and the
    window it had, their median time and the others' (ms); and a line fitted to the times
    of the last `horizon` re-plans against their windows' lengths: its time at no step
    (fixed_ms) and per step (per_step_us). None without such re-plans."""
    ms = 1e3 * np.asarray(step_time_s)
    start = len(ms) - horizon
    if start < 1:
        return None
    fast = start + np.flatnonzero(ms[start:] < ms[:start].min())
    if fast.size < 5:
        return None
    rest = np.setdiff1d(np.arange(len(ms)), fast)
    # the shrinking windows' times against their lengths (H down to 1): a fixed part per
    # re-plan and a part per step of the window, fitted as a line
    per_step, fixed = np.polyfit(len(ms) - np.arange(start, len(ms)), ms[start:], 1)
    return {"shrink_from": int(start), "count": int(fast.size), "first": int(fast[0]),
            "window": int(len(ms) - fast[0]), "median_ms": float(np.median(ms[fast])),
            "rest_median_ms": float(np.median(ms[rest])), "fixed_ms": float(fixed),
            "per_step_us": float(1e3 * per_step)}


LEAN_HELD_S = (1.0, 3.0)     # s: where the MPC's lean into the wind is read (settled)
LEAN_START_S = 1.0           # s: the start-up, where it first leans


def lean(X, plan_X, dt: float, rotation: str, wind, mass: float, g: float) -> dict | None:
    """The angle (rad) between the thrust directions of the run X [T+1, 12] and of the plan:
    its median over LEAN_HELD_S ("held"), its largest over the first LEAN_START_S ("peak"),
    and the tilt that holds the wind's horizontal force on the plant's weight, atan(|F_xy|
    / (m g)) ("needed"); None without a horizontal wind or before LEAN_HELD_S ends."""
    n = int(round(LEAN_HELD_S[1] / dt)) + 1
    if np.hypot(wind[0], wind[1]) == 0 or len(X) < n or not np.all(np.isfinite(X[:n])):
        return None
    b, c = (np.array([quad.thrust_direction(x, rotation) for x in Y[:n]]) for Y in (X, plan_X))
    angle = np.arccos(np.clip(np.einsum("ti,ti->t", b, c), -1.0, 1.0))
    t = np.arange(n) * dt
    held = angle[(t >= LEAN_HELD_S[0]) & (t <= LEAN_HELD_S[1])]
    return {"held": float(np.median(held)), "peak": float(angle[t <= LEAN_START_S].max()),
            "needed": float(np.arctan(np.hypot(wind[0], wind[1]) / (mass * g)))}


def repeat_medians(main: mpc.MPCRun, seeded: list, seed: int) -> list | None:
    """The median re-plan times (ms) of `main` and of its repeat in `seeded` (the same seed,
    the same states), each run timed once, as every other run is; None without a repeat."""
    again = next((r for k, r in seeded if k == seed), None)
    if again is None or not np.array_equal(again.X, main.X, equal_nan=True):
        return None
    return [1e3 * float(np.median(r.controller.stats.step_time_s)) for r in (main, again)]


def seed_runs(config: Config, problem, plan) -> list:
    """`config.part2.seeds` runs of the offset-free MPC from the part-1 `plan` of `problem`,
    one per seed from part2.seed on (the closed loop a sweep's part2 run is: `mpc.run_mpc`),
    as (seed, MPCRun); none when part2.seeds is 0 or the plant is not disturbed."""
    c = config.part2
    if c.seeds == 0 or not c.disturbances:
        return []
    return [(k, mpc.run_mpc(replace(config, part2=replace(c, seed=k)), problem, plan,
                            progress=False)) for k in range(c.seed, c.seed + c.seeds)]


def spread(config: Config, problem, plan, runs=None) -> Spread | None:
    """The statistics of `seed_runs` (given, or run here): each metric's mean, sample
    standard deviation and worst; None when there are none."""
    runs = seed_runs(config, problem, plan) if runs is None else runs
    if not runs:
        return None
    N = plan.U.shape[0]
    rows = []
    for k, m in runs:
        seeded = replace(config, part2=replace(config.part2, seed=k))
        r = m.summary(seeded, problem.goal, N)
        rows.append({"final_position_error_m": r.final_position_error_m,
                     "final_speed_mps": r.final_speed_mps, "step_time_p50_ms":
                     r.step_time_ms["p50"], "replan_failures": r.replan_failures,
                     "diverged": r.diverged_at_s is not None})
    seeds = [k for k, _ in runs]

    def stats(key):
        v = np.array([r[key] for r in rows], dtype=float)
        return {"mean": float(v.mean()), "sd": float(v.std(ddof=1)) if len(v) > 1 else 0.0,
                "median": float(np.median(v)), "min": float(v.min()), "max": float(v.max())}
    return Spread(len(rows), seeds[0], seeds[-1], stats("final_position_error_m"),
                  stats("final_speed_mps"), stats("step_time_p50_ms"),
                  int(sum(r["replan_failures"] for r in rows)),
                  int(sum(r["diverged"] for r in rows)))


@dataclass
class Part2Summary:
    """summary.json's part2 entry. diverged_at_s: when the plant left the model's domain
    (a non-finite state or |theta| past theta_max; null: it did not)."""

    open_loop: RunSummary
    feedback: RunSummary
    mpc: mpc.MPCSummary
    disturbances: Disturbances
    horizon: int
    iterations: int
    shrink: bool
    mpc_nominal: mpc.MPCSummary = None      # the same MPC on the undisturbed plant
    mpc_plain: mpc.MPCSummary = None        # the MPC without the disturbance estimate
    tradeoff: list = None                   # [TradeoffRow]: windows against iterations
    spread: Spread = None                   # the offset-free MPC over seeds of the noise
    mpc_cold: mpc.MPCSummary = None         # the same MPC started cold at every step
    tracking_lqr: RunSummary = None         # the plan with time-varying LQR gains (Q > 0)
    tracking_Q: list = None                 # their state weights
    lean: dict = None                       # the MPC's tilt off the plan's into the wind
    timed_twice_ms: list = None             # median re-plan times (ms) of mpc and of its
    #                                         repeat as the spread's first seed
    mpc_goal: mpc.MPCSummary = None         # the same MPC aimed at the goal, window to t_f
    short_windows: dict = None              # Fig. 11's fast re-plans, in the shrunk windows
    mpc_rk4_plant: mpc.MPCSummary = None    # the same MPC on a plant stepped by RK4
    start_thrust: dict = None               # the MPC's mean thrust at step 0 and after
    mpc_cold_converged: mpc.MPCSummary = None   # started cold, each re-plan run to convergence
    cold_iterations: int = None             # its iteration limit per re-plan


def check(config: Config):
    """Everything of part 2 that can be refused before any work, naming the key."""
    c, N = config.part2, config.part1.N
    if not c.shrink and c.horizon > N:
        raise ValueError(f"part2.horizon = {c.horizon} is longer than part1.N = {N}: with "
                         f"part2.shrink = false every window would reach past tf by more "
                         f"than the whole part-1 plan that warm-starts it; use a horizon of "
                         f"at most {N}, or part2.shrink = true")
    check_memory(c.horizon, 12, 4, "part2.horizon")
    for H in c.tradeoff_horizons:
        if not c.shrink and H > N:
            raise ValueError(f"part2.tradeoff_horizons holds {H}, longer than part1.N = {N} "
                             f"with part2.shrink = false")
        check_memory(H, 12, 4, "part2.tradeoff_horizons")


def run(config: Config, part1: Part1Result, progress=True) -> PartResult:
    """The three controllers on the same disturbed plant (same noise seed), and the MPC on
    the undisturbed plant."""
    prob, plan = part1.problem, part1.plan
    N, dt = plan.U.shape[0], config.model.dt
    runs, ends = {}, {}
    c1, c = config.part1, config.part2
    for name, controller in (("open_loop", mpc.OpenLoop(plan)),
                             ("feedback", mpc.PlanFeedback(plan)),
                             ("tracking_lqr", mpc.TrackingLQR(prob, plan, c.tracking_Q, c1.R,
                                                              c1.Qf))):
        X, U, diverged_at = mpc.simulate(controller, mpc.make_plant(config), prob.x0, N)
        runs[name] = (X, U)
        e = final_errors(X, prob.goal)
        ends[name] = RunSummary(e.final_position_error_m, e.final_speed_mps,
                                None if diverged_at is None else diverged_at * dt)
    m = mpc.run_mpc(config, prob, plan, progress)
    runs["mpc"] = (m.X, m.U)
    nominal = replace(config, part2=replace(config.part2, disturbances=False))
    m0 = mpc.run_mpc(nominal, prob, plan, progress)
    runs["mpc_nominal"] = (m0.X, m0.U)
    plain = mpc.run_mpc(config, prob, plan, progress, estimate=False)
    runs["mpc_plain"] = (plain.X, plain.U)
    cold = mpc.run_mpc(config, prob, plan, progress, warm=False)
    converge = replace(config, part2=replace(c, iterations=c.cold_iterations))
    cold_full = mpc.run_mpc(converge, prob, plan, progress, warm=False)
    to_goal = replace(config, part2=replace(c, horizon=N, shrink=True))
    goal = mpc.run_mpc(to_goal, prob, plan, progress)
    runs["mpc_goal"] = (goal.X, goal.U)
    rk4 = None if config.model.integrator == "rk4" else \
        mpc.run_mpc(config, prob, plan, progress, plant_integrator="rk4")
    seeded = seed_runs(config, prob, plan)
    repeated = repeat_medians(m, seeded, c.seed)
    main = m.summary(config, prob.goal, N)
    s = Part2Summary(ends["open_loop"], ends["feedback"], main,
                     Disturbances(c.disturbances, c.mass_scale, c.inertia_scale, list(c.wind),
                                  list(c.noise_std), c.seed, c.estimator_forgetting,
                                  float(np.sqrt(2.0) * c.noise_std[1] / dt),
                                  1.0 / (1.0 - c.estimator_forgetting)
                                  if c.estimator_forgetting < 1 else None),
                     c.horizon, c.iterations, c.shrink,
                     m0.summary(nominal, prob.goal, N), plain.summary(config, prob.goal, N),
                     tradeoff.run(config, prob, plan, main), spread(config, prob, plan, seeded),
                     cold.summary(config, prob.goal, N), ends["tracking_lqr"],
                     list(c.tracking_Q),
                     lean(m.X, plan.X, dt, config.model.rotation, c.wind,
                          prob.params.m * c.mass_scale, prob.params.g) if c.disturbances
                     else None, repeated, goal.summary(to_goal, prob.goal, N),
                     short_windows(m.controller.stats.step_time_s, c.horizon),
                     None if rk4 is None else rk4.summary(config, prob.goal, N),
                     start_thrust(m.U, dt),
                     mpc_cold_converged=cold_full.summary(converge, prob.goal, N),
                     cold_iterations=c.cold_iterations)
    arrays = {"t": prob.t, "X_plan": plan.X, "U_plan": plan.U}
    for k, (X, U) in runs.items():
        arrays[f"X_{k}"], arrays[f"U_{k}"] = X, U
    arrays["mpc_step_time_s"] = np.array(m.controller.stats.step_time_s)
    if seeded:       # every seed's closed loop [seeds, N+1, 12] (NaN after a divergence)
        arrays["seeds"] = np.array([k for k, _ in seeded])
        arrays["X_mpc_seeds"] = np.stack([np.vstack([r.X, np.full((N + 1 - len(r.X), 12),
                                                                  np.nan)]) for _, r in seeded])
    settings = as_dict(config)
    failures = [f for f in (m.failure(config, "part 2"),
                            m0.failure(nominal, "part 2, undisturbed")) if f]
    for what, r in (("the MPC of part 2", s.mpc), ("the MPC of part 2, undisturbed",
                                                    s.mpc_nominal)):
        if r.diverged_at_s is not None:
            failures.append(f"{what} diverged at {r.diverged_at_s:.2f} s")
        else:
            failures += missed(what, config, True, "", r.final_position_error_m,
                               r.final_speed_mps)
    return PartResult("part2", "Part 2: recursive MPC", {"part2": s},
                      figures(config, part1, runs, s, m.controller.stats,
                              arrays.get("X_mpc_seeds")),
                      {"trajectory_part2.npz": arrays},
                      {k: settings[k] for k in ("model", "part1", "part2")}, lines(s),
                      errors=failures, text=TEXT,
                      tables=tables(s),
                      answers=answers(s),
                      parameters=PARAMETERS, limits=LIMITS,
                      discussion=[t.replace("WIND ", WIND if c.disturbances and any(c.wind)
                                            else "") for t in DISCUSSION]
                      + lqr_discussion(s) + main_discussion(s, dt)
                      + estimate_discussion(s, prob.params.m, prob.params.g)
                      + start_discussion(s, prob.params.hover_thrust)
                      + lean_discussion(s)
                      + warm_discussion(s)
                      + goal_discussion(s, dt)
                      + short_window_discussion(s)
                      + rk4_plant_discussion(s)
                      + (SPREAD_DISCUSSION if s.spread else [])
                      + (tradeoff_discussion(s) if s.tradeoff else []),
                      videos={"quadrotor_part2.mp4": lambda path: animation.animate(
                          path, prob.t, m.X, "mpc", "Part 2: recursive MPC on the disturbed "
                          "plant", others={"plan": plan.X}, rotation=config.model.rotation,
                          params=prob.params)}, position=20)


def lines(s: Part2Summary) -> list[str]:
    out = ["part 2 (disturbed plant)        final error (cm)   final speed (cm/s)   note"]
    for k in ("open_loop", "feedback", "mpc"):
        r = getattr(s, k)
        note = f"diverged at {r.diverged_at_s:.2f} s" if r.diverged_at_s is not None else ""
        out.append(f"  {LINE_LABELS[k]:<28} {r.final_position_error_m * 100:>16.3f} "
                   f"{r.final_speed_mps * 100:>20.3f}   {note}")
    t = s.mpc.step_time_ms
    out.append(f"  MPC step time p50 {t['p50']:.2f} ms, p99 {t['p99']:.2f} ms, max "
               f"{t['max']:.2f} ms; real-time factor {s.mpc.realtime_factor:.2f}; "
               f"re-plan failures {s.mpc.replan_failures}")
    out.append(f"  recursive MPC, undisturbed plant: final error "
               f"{s.mpc_nominal.final_position_error_m * 100:.3f} cm; without the "
               f"disturbance estimate: {s.mpc_plain.final_position_error_m * 100:.3f} cm")
    if s.tradeoff:
        out.append("  trade-off (window, iterations: final error, p50 step): " + "; ".join(
            f"{r.horizon}, {r.iterations}: {r.final_position_error_m * 100:.2f} cm, "
            f"{r.step_p50_ms:.2f} ms" for r in s.tradeoff))
    return out


LINE_LABELS = {"open_loop": "open loop", "feedback": "plan + DDP feedback",
               "mpc": "recursive MPC"}

def answers(s: Part2Summary) -> list:
    """The report's Conclusion row of part 2: the sheet's task, what was found (a run that
    diverged said so, not given a final error)."""
    def run(key, words):
        if getattr(s, key).diverged_at_s is not None:
            return f"{words} diverges at {{part2.{key}.diverged_at_s:.2f}} s"
        return f"{words} ends {{part2.{key}.final_position_error_m:.3length}} from the goal"
    return [("2. Part 1's task by recursive MPC",
             "On the disturbed plant the offset-free MPC ends "
             "{part2.mpc.final_position_error_m:.2cm} from the goal. " + (
                 "Over {part2.spread.count:#draw} of the noise, its re-plans take "
                 "{part2.spread.step_time_p50_ms.median:.2f} ms at the median. "
                 if s.spread else "Its re-plans take {part2.mpc.step_time_ms.p50:.2f} ms at "
                 "the median. ") + "The plan flown "
             + run("open_loop", "open loop") + ". " + run("feedback", "With its own gains it")
             + ".")]


LIMITS = [   # what part 2's results do not show, for the Conclusion
    "The MPC is tried on one disturbed plant, with one added mass, one constant wind and "
    "one level of measurement noise. A wind that changes, other "
    "inertias and delays are not tried. Each window of H steps aims at the part-1 plan's "
    "state at its end. A plant driven far off the plan therefore re-plans back towards the "
    "plan. Aimed at the goal with the window to $t_f$, the same MPC needs more time per "
    "re-plan.",
]

PARAMETERS = [   # Appendix A's rows of part 2
    ["$H$", "MPC window", "{part2.horizon}", "steps"],
    ["$W_{lqr}$", "state weights of the time-varying LQR baseline (with part 1's $W_u$, $W_N$"
     + BY_BLOCKS + ")",
     "{part2.tracking_Q}", STATE_WEIGHT_UNITS],
    ["$n_{it}$", "DDP iterations per re-plan", "{part2.iterations}", "-"],
    ["", "iteration limit per re-plan of the cold start run to convergence",
     "{part2.cold_iterations}", "-"],
    ["", "plant mass over the model's", "{part2.disturbances.mass_scale}", "-"],
    ["", "constant wind force", "({part2.disturbances.wind_N})", "N"],
    ["", "measurement noise (standard deviation) of position, velocity, angles, rates",
     "({part2.disturbances.noise_std})", "m, m/s, rad, rad/s"],
    ["", "seed of the noise", "{part2.disturbances.seed}", "-"],
    ["$\\gamma$", "forgetting factor of the disturbance estimate",
     "{part2.disturbances.forgetting}", "-"],
]

TEXT = [
    "Part 2 flies part 1's task again with recursive MPC, the sheet's Algorithm 1. The "
    "controller re-plans at every step $t$. It measures the state $\\hat x_t$ and solves "
    "part 1's DDP problem from that state over a window of H = {part2.horizon} steps. It "
    "applies the first control of that plan, and repeats:",
    "$$(\\bar u^t_0, \\ldots, \\bar u^t_{H_t-1}) = \\mathrm{DDP}_{n_{it}}(\\hat x_t;\\ "
    "\\bar u^{t-1}_1, \\ldots, \\bar u^{t-1}_{H_t}), \\qquad H_t = \\min(H, N - t), "
    "\\qquad u_t = \\bar u^t_0, \\qquad \\bar u^{t-1}_{H_{t-1}} := \\bar u^{t-1}_{H_{t-1}-1}$$ "
    "#mpc",
    "The last definition pads the previous plan, whose controls run from 0 to $H_{t-1} - 1$: "
    "where the window keeps its length ($H_t = H_{t-1}$), the control and gains of its last "
    "step are repeated.",
    "Each re-plan runs $n_{it}$ = {part2.iterations:#DDP iteration}. An iteration is one "
    "backward pass and the line search [#linesearch]. The re-plan is warm started from the "
    "previous window's plan, shifted by one step, with its feedback gains. If its gains would take "
    "the warm start out of the model's domain within the window, the re-plan starts from its "
    "controls alone, applied open loop. "
    "The window covers the next $H_t$ steps. Its terminal cost pulls the window's end softly "
    "towards the part-1 plan's state at that time, with the weight $W_N$. From that state "
    "on, the rest of the part-1 plan is optimal for part 1's problem, on the model it was "
    "planned on. On the heavier plant in the wind it is not, and the pull is a choice: "
    "each short window aims at a path known to reach the goal. The MPC aimed at the goal, "
    "in the results, drops that choice and solves the sheet's problem from every "
    "measured state. Over the last H steps "
    "the window shrinks, and its end is the goal at "
    "$t_f$. Let $x^\\star_t$ be the part-1 plan's state at step t < N, the $\\bar x_t$ of "
    "its feedback law below, and $x^\\star_t = x_g$ from t = N on. The window's own "
    "step j = 0, ..., $H_t$ is the plant's step t + j. Its states and controls are "
    "$x^t_j$ and $u^t_j$, and its first state is the measured $x^t_0 = \\hat x_t$. With "
    "part 1's weights, the window minimizes",
    "$$J_t = \\sum_{j=0}^{H_t-1} \\left[\\frac{1}{2}\\|u^t_j - \\hat u_h \\mathbf{1}\\|^2_{W_u} + "
    "\\frac{1}{2}\\|x^t_j - x^\\star_{t+H_t}\\|^2_{W_x}\\right] + \\frac{1}{2}\\|x^t_{H_t} - "
    "x^\\star_{t+H_t}\\|^2_{W_N}, \\qquad x^t_0 = \\hat x_t$$ #mpccost",
    "The window's model uses the estimated mass $\\hat m$ and force $\\hat f_e$ defined "
    "below. Its thrusts are weighed about that model's hover thrust, $\\hat u_h = "
    "(\\hat m g - \\hat f_{e,z}) / 4$.",
    "The plant differs from the model. Its mass is {part2.disturbances.mass_scale} times the "
    "model's, and a constant wind of ({part2.disturbances.wind_N}) N pushes it. The "
    "measured state carries Gaussian noise. Its standard deviations are "
    "({part2.disturbances.noise_std}) in position (m), velocity (m/s), angles (rad) and "
    "rates (rad/s). The MPC is offset-free, which means it removes the steady error that a "
    "constant model error would leave. To do so, it fits the measured velocity's residual "
    "against the model at every step, by recursive least squares with forgetting factor "
    "$\\gamma$ = {part2.disturbances.forgetting}. The fit models the residual as",
    "$$\\frac{\\hat v_t - \\hat v_{t-1}}{\\Delta t} - \\left(\\frac{u_{\\Sigma,t-1}}{m} "
    "b_{t-1} - g\\,e_3\\right) = \\beta\\,u_{\\Sigma,t-1} b_{t-1} + a, \\qquad u_\\Sigma = "
    "\\sum_i u_i, \\quad b = R\\,e_3$$ #residual",
    "Here $\\hat v_t$ is the measured velocity at step t, and $b_{t-1}$ the thrust direction "
    "at the measured angles of step t-1. The fit estimates the error $\\beta$ of $1/m$ and "
    "a constant acceleration $a$. Together they form $d = (\\beta, a)$. Row $i$ of "
    "[#residual] reads $\\eta_i = \\chi_i d$, with $\\eta_i$ the left-hand side's "
    "component $i$ and $\\chi_i = (u_{\\Sigma,t-1} b_{t-1,i},\\ e_i^T)$. The estimate "
    "starts at $d = 0$ with a diagonal $P$, whose prior standard deviations are "
    f"{mpc.PRIOR_INV_MASS_SHARE:.0%} of $1/m$ on $\\beta$ and {mpc.PRIOR_ACCEL_MPS2:g} m/s$^2$ on "
    "each component of $a$. Each row in turn updates the estimate and $P$:",
    "$$\\kappa = \\frac{P \\chi_i^T}{\\gamma + \\chi_i P \\chi_i^T}, \\qquad "
    "d \\leftarrow d + \\kappa\\,(\\eta_i - \\chi_i d), \\qquad "
    "P \\leftarrow P - \\kappa\\,\\chi_i P$$ #rls",
    "Once the three rows are in, $P$ is divided by $\\gamma$. Differencing the measured "
    "velocity makes each residual noisy, with a standard deviation of about "
    "{part2.disturbances.residual_noise_mps2:.2f} m/s$^2$ per component. The forgetting "
    "factor averages the residuals over about {part2.disturbances.memory_steps:.0f} steps. "
    "The next window then plans with the estimated mass and force",
    "$$\\hat m = \\frac{1}{1/m + \\beta}, \\qquad \\hat f_e = \\hat m\\,a$$ #estimated",
    "To tell re-planning and estimation apart, the same MPC runs twice more. It runs once "
    "without the estimate, on the nominal model, and once on the undisturbed plant: the "
    "nominal mass, no wind and no measurement noise. For "
    "comparison, the part-1 plan is flown on the same plant with the same noise. It is flown "
    "open loop, and with its own DDP gains, $u_t = \\bar u_t + K_t (x_t - \\bar x_t)$. A "
    "third fixed law about the plan is the time-varying LQR. It is the same law with gains "
    "$K^{lqr}_t$ from a Riccati recursion. The recursion uses the model linearized along the "
    "plan, with $f_x$ and $f_u$ taken at $(\\bar x_t, \\bar u_t)$. It weighs the deviation "
    "from the plan by $W_{lqr}$ at every step, the thrusts by part 1's $W_u$, and the final "
    "state by $W_N$:",
    "$$S_N = W_N, \\qquad K^{lqr}_t = -(W_u + f_u^T S_{t+1} f_u)^{-1} f_u^T S_{t+1} f_x, "
    "\\qquad S_t = W_{lqr} + f_x^T S_{t+1} (f_x + f_u K^{lqr}_t)$$ #lqr",
]

TABLES = [
    Table("The final errors of the controllers at $t_f$, or at the last valid state of a run "
          "that diverged. Every run is on the disturbed plant except the one marked "
          "undisturbed (nominal mass, no wind, no measurement noise).",
          ["controller", "final position error", "final speed",
                           "diverged at"], [
        ["part-1 plan, open loop", "{part2.open_loop.final_position_error_m:.3length}",
         "{part2.open_loop.final_speed_mps:.3length}/s", "{part2.open_loop.diverged_at_s:.2s}"],
        ["plan with its DDP gains", "{part2.feedback.final_position_error_m:.3length}",
         "{part2.feedback.final_speed_mps:.3length}/s", "{part2.feedback.diverged_at_s:.2s}"],
        ["plan with time-varying LQR gains",
         "{part2.tracking_lqr.final_position_error_m:.3length}",
         "{part2.tracking_lqr.final_speed_mps:.3length}/s",
         "{part2.tracking_lqr.diverged_at_s:.2s}"],
        ["MPC without the disturbance estimate",
         "{part2.mpc_plain.final_position_error_m:.3length}",
         "{part2.mpc_plain.final_speed_mps:.3length}/s", "{part2.mpc_plain.diverged_at_s:.2s}"],
        ["offset-free MPC", "{part2.mpc.final_position_error_m:.3length}",
         "{part2.mpc.final_speed_mps:.3length}/s", "{part2.mpc.diverged_at_s:.2s}"],
        ["offset-free MPC, undisturbed plant",
         "{part2.mpc_nominal.final_position_error_m:.3length}",
         "{part2.mpc_nominal.final_speed_mps:.3length}/s", "{part2.mpc_nominal.diverged_at_s:.2s}"],
        ["offset-free MPC, plant stepped by RK4",
         "{part2.mpc_rk4_plant.final_position_error_m:.3length}",
         "{part2.mpc_rk4_plant.final_speed_mps:.3length}/s",
         "{part2.mpc_rk4_plant.diverged_at_s:.2s}"],
        ["offset-free MPC aimed at the goal, window to $t_f$",
         "{part2.mpc_goal.final_position_error_m:.3length}",
         "{part2.mpc_goal.final_speed_mps:.3length}/s", "{part2.mpc_goal.diverged_at_s:.2s}"],
        ["offset-free MPC, cold start from hover at every step",
         "{part2.mpc_cold.final_position_error_m:.3length}",
         "{part2.mpc_cold.final_speed_mps:.3length}/s", "{part2.mpc_cold.diverged_at_s:.2s}"]],
          label="part2_runs"),
    Table("The offset-free MPC in numbers. The real-time factor is the simulated time over "
          "the wall time of the whole loop, which holds the re-plans, the estimator, the plant "
          "simulation and the bookkeeping. A failed re-plan keeps the previous policy. The "
          "last two rows are the same MPC started cold at every step, each re-plan iterated "
          "until it converges.",
          ["quantity", "value"], [
        ["time per re-plan", "median {part2.mpc.step_time_ms.p50:.2f} ms, 99th percentile "
         "{part2.mpc.step_time_ms.p99:.2f} ms, largest {part2.mpc.step_time_ms.max:.2f} ms"],
        ["real-time factor", "{part2.mpc.realtime_factor:.1f}"],
        ["failed re-plans", "{part2.mpc.replan_failures}"],
        ["estimated mass", "{part2.mpc.estimated_mass_kg:.4f} kg"],
        ["estimated force", "({part2.mpc.estimated_force_N:.3f}) N"],
        ["cold started, run to convergence: iterations per re-plan",
         "median {part2.mpc_cold_converged.iterations.p50:.3g}, largest "
         "{part2.mpc_cold_converged.iterations.max}"],
        ["cold started, run to convergence: time per re-plan",
         "median {part2.mpc_cold_converged.step_time_ms.p50:.2f} ms, 99th percentile "
         "{part2.mpc_cold_converged.step_time_ms.p99:.2f} ms, largest "
         "{part2.mpc_cold_converged.step_time_ms.max:.2f} ms"]], label="mpc_numbers"),
]

def tables(s: Part2Summary) -> list:
    """The part's tables, the spread's caption saying where its first seed's timing moved."""
    absent = [] if s.mpc_rk4_plant is not None else ["part2.mpc_rk4_plant."]   # rk4 model
    out = [replace(t, rows=[r for r in t.rows if not any(a in c for a in absent for c in r)])
           for t in TABLES]
    medians = s.timed_twice_ms
    repeat = (" Its re-plans took {part2.timed_twice_ms.0:.2f} ms at the median the first "
              "time and {part2.timed_twice_ms.1:.2f} ms the second, as the machine's load "
              "varied." if medians and abs(medians[0] / medians[1] - 1) > 0.1 else "")
    spread_table = replace(SPREAD_TABLE, caption=SPREAD_TABLE.caption.replace("REPEAT", repeat))
    return out + ([spread_table] if s.spread else [])


SPREAD_TABLE = Table(
    "The mean, the median, the sample standard deviation, the best and the worst run of the "
    "offset-free MPC over {part2.spread.count:#draw} of the measurement noise. The first "
    "draw is the run of "
    "[#tab:part2_runs], run again. Its errors are the same, and its timings are measured "
    "anew.REPEAT",
    ["", "mean", "median", "standard deviation", "best", "worst"], [
        [name, *(f"{{part2.spread.{key}.{stat}:{spec}}}{unit}"
                 for stat in ("mean", "median", "sd", "min", "max"))]
        for name, key, spec, unit in (
            ("final position error", "final_position_error_m", ".3cm", ""),
            ("final speed", "final_speed_mps", ".3cm", "/s"),
            ("median re-plan time", "step_time_p50_ms", ".3f", " ms"))], label="part2_spread")

SPREAD_DISCUSSION = [
    "One draw of the noise is one sample. [#tab:part2_spread] repeats the offset-free MPC "
    "over {part2.spread.count:#seed} of the noise, with the mean, the spread and the worst "
    "of its final errors. Over all the seeds the runs have "
    "{part2.spread.replan_failures:#failed re-plan|failed re-plans|no failed re-plan} and "
    "{part2.spread.diverged:#diverged run|diverged runs|no diverged run}.",
]

WIND = "The wind pushes it sideways. "      # said where the plant has a wind
DISCUSSION = [
    "[#tab:part2_runs] gives the final errors of every run. Open loop, the plan's thrust is "
    "sized for the model's mass. On the heavier plant it sinks. WIND It ends "
    "{part2.open_loop.final_position_error_m:.3length} from the goal ([#fig:part2_path3d] and "
    "[#fig:part2_positions]).",
    "The plan's own DDP gains do not save it. With $W_x = 0$ the running cost does not "
    "penalize leaving the path. So the gains are weak until the terminal cost takes over "
    "near $t_f$ ([#fig:part1_gains]). They are also the gains of the nominal model, "
    "linearized along a path that the disturbed plant leaves. The run tilts. The correction "
    "comes late and is too large. Its pitch $|\\theta|$ passes $\\theta_{max}$, out of the "
    "model's domain, at {part2.feedback.diverged_at_s:.2f} s.",
]


def main_discussion(s: Part2Summary, dt: float) -> list:
    """The offset-free MPC's own results: its errors, its distance to the plan, its time per
    re-plan against the real-time budget of one step (dt, s)."""
    return ["With the estimate, the offset goes. The offset-free MPC ends "
            "{part2.mpc.final_position_error_m:.3cm} from the goal on the disturbed plant, "
            "and {part2.mpc_nominal.final_position_error_m:.3cm} on the undisturbed one. Along "
            "the way it strays up to {part2.mpc.max_plan_distance_m:.2cm} from the part-1 "
            "plan, and up to {part2.mpc_nominal.max_plan_distance_m:.3cm} on the undisturbed "
            "plant ([#fig:part2_tracking_error]). The MPC pulls only each window's end "
            "towards the plan. In between, the path of the heavier plant in the wind departs "
            "from the plan. " + TIMING[s.spread is not None].replace("BUDGET", f"{1e3 * dt:g}")
            + " [#tab:mpc_numbers] gives more of its timings and its estimates. Its states and "
            "thrusts are in [#fig:part2_states] and [#fig:part2_thrusts]."]


TIMING = {   # the re-plan time: over the seeds where they ran (one run is one sample)
    True: "Over {part2.spread.count:#draw} of the noise, a re-plan takes "
          "{part2.spread.step_time_p50_ms.median:.2f} ms at the median, the median of the "
          "draws' own medians. Those range from {part2.spread.step_time_p50_ms.min:.2f} to "
          "{part2.spread.step_time_p50_ms.max:.2f} ms, against a real-time budget of BUDGET "
          "ms for one step. The run of the figures is one sample, timed on its own "
          "([#fig:part2_step_times]).",
    False: "A re-plan takes {part2.mpc.step_time_ms.p50:.2f} ms at the median, against a "
           "real-time budget of BUDGET ms for one step ([#fig:part2_step_times]).",
}


def lqr_discussion(s: Part2Summary) -> list:
    """The tracking LQR and the MPC without the estimate against each other, worded from
    the runs: what a tracking cost does, and what re-planning adds to it."""
    lqr, plain = s.tracking_lqr, s.mpc_plain
    if lqr.diverged_at_s is not None:
        first = ("A tracking cost alone does not save a fixed law. The time-varying LQR about "
                 "the plan weighs the deviation from it by $W_{lqr} > 0$, listed with the "
                 "parameters. It diverges too, at {part2.tracking_lqr.diverged_at_s:.2f} s.")
    else:
        first = ("A tracking cost changes that. The time-varying LQR [#lqr] weighs the "
                 "deviation from the plan by $W_{lqr} > 0$. It stays in the model's domain and "
                 "ends {part2.tracking_lqr.final_position_error_m:.2cm} from the goal. Its gains "
                 "are fixed too, and they come from the same nominal model. So the DDP gains do "
                 "not fail because they are fixed. They fail because of their cost, which puts "
                 "no weight on the path.")
    if plain.diverged_at_s is not None or lqr.diverged_at_s is not None:
        return [first]
    ratio = plain.final_position_error_m / lqr.final_position_error_m
    near = 0.5 <= ratio <= 2.0
    second = (" Re-planning without the disturbance estimate ends "
              "{part2.mpc_plain.final_position_error_m:.2cm} from the goal, "
              + ("about where the LQR ends. " if near else
                 "farther than the LQR. " if ratio > 2 else "closer than the LQR. ")
              + "Both correct deviations with a model that lacks the plant's extra weight and "
              "the wind. Neither removes the steady offset that this leaves.")
    return [first + second]


def lean_discussion(s: Part2Summary) -> list:
    """The start of the offset-free MPC's states (Fig. 9): its lean into the wind, against
    the tilt that holds the wind."""
    w = s.lean
    if not w or abs(w["held"] / w["needed"] - 1) > 0.25:
        return []
    return [f"The offset-free MPC's states start off the plan's ([#fig:part2_tracking_error]), "
            f"because the MPC leans into the wind. From {LEAN_HELD_S[0]:g} to "
            f"{LEAN_HELD_S[1]:g} s its thrust leans "
            "{part2.lean.held:.3f} rad from the plan's, about the {part2.lean.needed:.3f} rad "
            "at which the plant's thrust holds the wind's sideways force. It reaches that lean "
            f"within the first {LEAN_START_S:g} s, overshooting to "
            "{part2.lean.peak:.3f} rad on the way."]


def start_discussion(s: Part2Summary, hover: float) -> list:
    """The jump of Fig. 10's thrusts at the start: the first re-plan has no residual yet and
    flies the model's weight; from the next step the estimate carries the plant's."""
    w, plant = s.start_thrust, hover * s.disturbances.mass_scale
    if not w or not s.disturbances.enabled or abs(w["first_N"] - hover) > abs(w["next_N"] - hover) \
            or abs(w["next_N"] / plant - 1) > 0.05:
        return []
    return ["The thrusts jump after the first step ([#fig:part2_thrusts]). The first re-plan "
            "has no measured residual to estimate from, so it plans with the model's mass. "
            "Its thrusts average {part2.start_thrust.first_N:.3f} N, near the model's hover "
            f"thrust of {hover:.4f} N. From the second step on, the estimate carries the "
            f"heavier plant. Over the next {START_S:g} s the thrusts average "
            "{part2.start_thrust.next_N:.3f} N, near the plant's hover thrust of "
            f"{plant:.4f} N."]


def estimate_discussion(s: Part2Summary, model_mass: float, g: float) -> list:
    """Where the estimate puts the plant's extra weight, from the final estimate: the mass
    it misses, when the vertical force it finds makes up that weight."""
    plant = model_mass * s.disturbances.mass_scale
    missing = -(plant - s.mpc.estimated_mass_kg) * g           # N, upward positive
    fz = s.mpc.estimated_force_N[2]
    if abs(missing) < 1e-3 or abs(fz - missing) > 0.3 * abs(missing):
        return []
    return [f"The estimate splits the plant's extra weight between its two terms "
            f"([#tab:mpc_numbers]). Its mass is {{part2.mpc.estimated_mass_kg:.4f}} kg, "
            f"against the plant's {plant:.4f} kg. Its vertical force is "
            f"{{part2.mpc.estimated_force_N.2:.3f}} N, close to the weight of the missing "
            f"mass, {missing:.3f} N. Near hover, a heavier body and a downward force ask for "
            f"the same extra thrust. So the residual [#residual] tells them apart only through "
            f"the maneuvers, and the plan needs only their sum."]


def rk4_plant_discussion(s: Part2Summary) -> list:
    """The MPC on a plant the model's Euler steps do not describe: RK4 steps of the same
    continuous dynamics (outside the estimate's model too)."""
    r, m = s.mpc_rk4_plant, s.mpc
    if r is None or r.diverged_at_s is not None or m.diverged_at_s is not None:
        return []
    close = r.final_position_error_m <= 2 * m.final_position_error_m
    return ["So far the plant steps like the model, by explicit Euler. The Euler model only "
            "approximates the continuous dynamics. A plant stepped by RK4 stands for those "
            "dynamics. On it, the same "
            "offset-free MPC ends {part2.mpc_rk4_plant.final_position_error_m:.3cm} from the "
            f"goal, {r.final_position_error_m / m.final_position_error_m:.2f} times its miss on "
            "the Euler plant." + (" The estimate takes up the discretization's error along "
                                  "with the mass and the wind." if close else "")]


def short_window_discussion(s: Part2Summary) -> list:
    """Fig. 11's fast re-plans, where the last steps' shrunk windows make them, and why
    they are faster by little: the fixed part of a re-plan's time."""
    w = s.short_windows
    if not w:
        return []
    return ["The fast re-plans at the left of [#fig:part2_step_times] are the last ones. The "
            "window starts to shrink at step {part2.short_windows.shrink_from}. From that step on, "
            "{part2.short_windows.count} re-plans are faster than every re-plan before step "
            "{part2.short_windows.shrink_from}. "
            "They come from step {part2.short_windows.first} on, where the window has at most "
            "{part2.short_windows.window} steps. They take {part2.short_windows.median_ms:.2f} "
            "ms at the median, against {part2.short_windows.rest_median_ms:.2f} ms for the "
            "others. Over the last H steps, a line through the re-plan times against the "
            "window's length gives {part2.short_windows.fixed_ms:.2f} ms per re-plan plus "
            "{part2.short_windows.per_step_us:.1f} µs per step of the window. "
            + ("So most of a re-plan's time does not depend on its window." if fixed_share(s)
               > 0.5 else "So most of a re-plan's time grows with its window.")]


def fixed_share(s: Part2Summary) -> float:
    """The share of a full window's re-plan time that the line of `short_windows` gives
    its fixed part."""
    w = s.short_windows
    return w["fixed_ms"] / (w["fixed_ms"] + 1e-3 * w["per_step_us"] * s.horizon)


def goal_discussion(s: Part2Summary, dt: float) -> list:
    """The MPC aimed at the goal with its window to t_f (part 1's problem from every
    measured state) against the one aimed at the plan, worded from the two runs."""
    g, m = s.mpc_goal, s.mpc
    if g is None or g.diverged_at_s is not None or m.diverged_at_s is not None:
        return []
    close = g.final_position_error_m <= 2 * m.final_position_error_m
    budget = 1e3 * dt
    return ["Aimed at the goal instead, the MPC takes its window to $t_f$. Then H = N and "
            "$H_t$ = N - t, so each re-plan solves part 1's problem from the measured state. "
            "This way, the same MPC ends {part2.mpc_goal.final_position_error_m:.3cm} "
            "from the goal, "
            + ("as close as" if close else "farther than") + " the window of H aimed at the "
            "plan. It takes {part2.mpc_goal.step_time_ms.p50:.2f} ms per re-plan at the median, "
            f"{g.step_time_ms['p50'] / warm_ms(s)[0]:.1f} times the window of H's "
            f"{warm_ms(s)[1]}. "
            "Its slowest re-plan takes "
            "{part2.mpc_goal.step_time_ms.max:.2f} ms"
            + (f", over the {budget:g} ms budget" if g.step_time_ms["max"] > budget else "")
            + "." + (" It has {part2.mpc_goal.replan_failures:#failed re-plan}."
                     if g.replan_failures else "")
            + " It strays up to {part2.mpc_goal.max_plan_distance_m:.3gcm} from the part-1 "
            "plan. Each of its re-plans finds its own way to the goal from where the plant is. "
            "The window of H instead returns towards the plan. Its states and thrusts are "
            "drawn beside the window of H's in [#fig:part2_states] and [#fig:part2_thrusts]."
            + settling_words(g)]


def warm_ms(s: Part2Summary) -> tuple:
    """The warm one-iteration re-plan's median time (ms) that other runs are compared
    with, and where it comes from: the median over the draws of the noise where there are
    some (a single run's timing moves with the machine's load and its first runs' warm-up),
    else the offset-free MPC's own run."""
    if s.spread is not None:
        return (s.spread.step_time_p50_ms["median"],
                "(the median over the draws, [#tab:part2_spread])")
    return s.mpc.step_time_ms["p50"], "([#tab:mpc_numbers])"


def warm_discussion(s: Part2Summary) -> list:
    """Warm against cold start, worded from the two runs: the outcome, the cold run's
    failed re-plans, and whether a cold re-plan costs more time."""
    warm, cold = s.mpc, s.mpc_cold
    if cold.diverged_at_s is not None:
        what = "diverges at {part2.mpc_cold.diverged_at_s:.2f} s"
    else:
        what = "ends {part2.mpc_cold.final_position_error_m:.3cm} from the goal"
    helps = cold.diverged_at_s is not None or \
        cold.final_position_error_m > 10 * warm.final_position_error_m
    said = [("Warm starting is what lets one iteration per step keep up." if helps else
             "Warm starting matters little here.") + " Started cold at every step, from part "
            f"1's hover guess and with no policy, the same MPC {what}."]
    if cold.replan_failures:
        blown = "not finite" in " ".join(cold.replan_failure_examples[:1])
        said.append("Its re-plans start to fail at {part2.mpc_cold.first_replan_failure_s:.2f} "
                    "s, and it has {part2.mpc_cold.replan_failures:#failed re-plan} in all. "
                    "Each failed re-plan keeps the previous plan."
                    + (" The hover guess, flown from the measured state, leaves the model's "
                       "domain within the window." if blown else ""))
    p_cold, p_warm = cold.step_time_ms["p50"], warm.step_time_ms["p50"]
    said.append("A cold re-plan of one iteration takes about as long as a warm one, "
                "{part2.mpc_cold.step_time_ms.p50:.2f} ms at the median."
                if abs(p_cold - p_warm) <= 0.2 * p_warm else
                "A cold re-plan of one iteration takes {part2.mpc_cold.step_time_ms.p50:.2f} ms "
                "at the median.")
    full = s.mpc_cold_converged
    if full is not None:
        share = full.converged_share
        said.append(
            "A fair comparison runs each cold re-plan to convergence instead, with up to "
            "{part2.cold_iterations:#iteration}. "
            + ("Every one converges" if share == 1 else
               f"{100 * share:.0f} % of them converge")
            + " in a median of {part2.mpc_cold_converged.iterations.p50:.3g} "
            + ("iteration" if full.iterations["p50"] == 1 else "iterations")
            + " and at most {part2.mpc_cold_converged.iterations.max}.")
        if full.diverged_at_s is not None:
            said.append("This MPC still diverges, at "
                        "{part2.mpc_cold_converged.diverged_at_s:.2f} s.")
        else:
            close = full.final_position_error_m <= 1.1 * warm.final_position_error_m
            said.append("This MPC ends {part2.mpc_cold_converged.final_position_error_m:.3cm} from "
                        "the goal, " + ("as close as" if close else "against")
                        + " the warm start's {part2.mpc.final_position_error_m:.3cm}.")
        ratio = full.step_time_ms["p50"] / warm_ms(s)[0]
        said.append("Its re-plans take {part2.mpc_cold_converged.step_time_ms.p50:.2f} ms at "
                    f"the median, {ratio:.1f} times as long as a warm re-plan of one "
                    f"iteration {warm_ms(s)[1]}. So the warm start saves "
                    + ("the iterations a cold re-plan needs to converge, and their time."
                       if ratio > 1.2 else "little time here."))
    return [" ".join(said)]


def settling_words(g) -> str:
    """How long the goal-aimed MPC's re-plans take to settle (`mpc.settling`), where they
    do so after the first steps."""
    w = g.window_cost or {}
    if w.get("settled_s") is None or w.get("peak") is None or w["settled_s"] < 0.1:
        return ""
    return (" Its first warm start is the part-1 plan, made for the nominal model. Flown on "
            "the estimated model, which already holds part of the extra mass and the wind, "
            "the rest of that plan ends far from the goal: the window's cost peaks at "
            "{part2.mpc_goal.window_cost.peak:.2g} at "
            "{part2.mpc_goal.window_cost.peak_s:.2f} s. At {part2.iterations:#iteration} per "
            "re-plan, the window's plan then settles by "
            "{part2.mpc_goal.window_cost.settled_s:.2f} s. "
            f"That is the last time in the first half of the flight that its cost halves "
            f"within {mpc.SETTLE_STEPS} re-plans, from "
            "{part2.mpc_goal.window_cost.settled_from:.3g} to "
            "{part2.mpc_goal.window_cost.settled_to:.3g}."
            + (" Its thrusts change most at about that time, at "
               "{part2.mpc_goal.window_cost.thrust_step_s:.2f} s."
               if abs(w.get("thrust_step_s", -1.0) - w["settled_s"]) <= 0.1 else ""))


def tradeoff_discussion(s: Part2Summary) -> list:
    """The trade-off's paragraph: the extremes of window and iterations, quoted; the most
    accurate run's window with fewer iterations; what more iterations buy and cost."""
    rows = s.tradeoff
    q = "{{part2.tradeoff.{}.{}}}"

    def pair(i):
        r = rows[i]
        return (f"a window of {r.horizon} steps with {r.iterations} "
                f"{'iteration' if r.iterations == 1 else 'iterations'} per step")

    def ends(i):
        return (" It ends " + q.format(i, "final_position_error_m:.2cm") + " from the goal at "
                + q.format(i, "step_p50_ms:.2f") + " ms per re-plan.")

    fast = min(range(len(rows)), key=lambda i: rows[i].step_p50_ms)
    best = min(range(len(rows)), key=lambda i: rows[i].final_position_error_m)
    timed = [r.step_p50_runs_ms or [r.step_p50_ms] for r in rows]
    repeats = min(len(t) for t in timed)
    text = (f"[#fig:part2_tradeoff] repeats the disturbed run for {len(rows)} pairs of window "
            f"and iterations per step." + (
                f" Each pair is timed {repeats} times, the pairs taking turns. Its time is the "
                f"median of those timings, and the figure draws their range. The load of the "
                f"shared machine moves the timings: the repeats of one pair differ by up to "
                f"{100 * max(max(t) / min(t) - 1 for t in timed):.0f} %." if repeats > 1
                else ""))
    # the runs whose timings reach below the fastest's slowest: not told apart from it
    tied = [i for i in range(len(rows)) if i != fast and min(timed[i]) <= max(timed[fast])]
    overlap = ("" if not tied else " Its timings overlap those of "
               + " and of ".join(pair(i) for i in tied)
               + (", so the two are not told apart by speed." if len(tied) == 1 else
                  ", so these are not told apart by speed."))
    if fast == best:
        text += (f" The fastest run is also the most accurate, {pair(fast)}." + ends(fast)
                 + overlap)
    else:
        text += (f" The fastest is {pair(fast)}." + ends(fast) + overlap
                 + f" The most accurate is {pair(best)}." + ends(best))
        # the most accurate run's window with its fewest iterations per step
        fewer = min((r.iterations, i) for i, r in enumerate(rows)
                    if r.horizon == rows[best].horizon)[1]
        if rows[fewer].iterations < rows[best].iterations:
            near = rows[fewer].final_position_error_m - rows[best].final_position_error_m \
                <= 0.05 * rows[best].final_position_error_m
            text += (f" With {rows[fewer].iterations} "
                     f"{'iteration' if rows[fewer].iterations == 1 else 'iterations'} per step, "
                     f"the same window takes " + q.format(fewer, "step_p50_ms:.2f")
                     + " ms per re-plan" + (", and it is almost as accurate." if near else
                                            ", and it ends " + q.format(
                                                fewer, "final_position_error_m:.2cm")
                                            + " from the goal."))
    # what more iterations per step buy: the same window with its fewest and most
    pairs = []
    for h in dict.fromkeys(r.horizon for r in rows):
        same = sorted((r.iterations, i) for i, r in enumerate(rows) if r.horizon == h)
        if len(same) > 1:
            pairs.append((same[0][1], same[-1][1]))
    if pairs:
        gain = max(abs(rows[a].final_position_error_m - rows[b].final_position_error_m)
                   for a, b in pairs)
        cost = min(rows[b].step_p50_ms / rows[a].step_p50_ms for a, b in pairs)
        errors = [r.final_position_error_m for r in rows]
        text += (f" At any window, more iterations per step change the final error by at most "
                 f"{gain * 1e6:.2g} µm. By the medians, they cost at least "
                 f"{math.floor(10 * cost) / 10:.1f} times the time per re-plan.")
        if max(errors) - min(errors) > 10 * gain:
            text += " The window is what moves the error."
    return [text + fitted_times(s)]


def fitted_times(s: Part2Summary) -> str:
    """The trade-off's times against the line of the shrinking windows (`short_windows`):
    what that line gives the shortest and the longest window at the run's iterations per
    step (the median over a run, its last windows shrunk), and how far the runs are off it."""
    w = s.short_windows
    if not w:
        return ""
    same = [r for r in s.tradeoff if r.iterations == s.iterations]
    if len(same) < 2:
        return ""
    N = w["shrink_from"] + s.horizon
    line = {r.horizon: fitted_median(w, r.horizon, N) for r in same}
    lo, hi = min(line), max(line)
    off = max(abs(r.step_p50_ms - line[r.horizon]) for r in same)
    m = s.timed_twice_ms
    shown = m is not None and abs(m[0] / m[1] - 1) > 0.1        # as `tables` says it
    word = "iteration" if s.iterations == 1 else "iterations"
    return (f" By the line of the shrinking windows, a re-plan with {s.iterations} {word} per "
            f"step takes {line[lo]:.2f} ms at the median over a window of {lo} steps, and "
            f"{line[hi]:.2f} ms over {hi} steps. The runs of [#fig:part2_tradeoff] with "
            f"{s.iterations} {word} per step are off that line by up to {off:.2f} ms."
            + (" The machine's load moves a timing as much: the offset-free MPC timed twice "
               "shows it ([#tab:part2_spread])." if shown else ""))


def fitted_median(w: dict, H: int, N: int) -> float:
    """The median re-plan time (ms) the line of `short_windows` gives a run of N steps
    whose window of H steps shrinks over its last H steps."""
    lengths = np.minimum(H, N - np.arange(N))
    return float(np.median(w["fixed_ms"] + 1e-3 * w["per_step_us"] * lengths))


BAND_SHARE = 0.02      # of the plan's extent: a run this close to the plan lies on its band


def on_plan_band(X: dict, plan_X) -> bool:
    """Whether the LQR run and the offset-free MPC runs in X stay within BAND_SHARE of the
    plan's largest extent from it at every step (too close to tell apart on Fig. 6's scale)."""
    keys = [k for k in ("tracking_lqr", "mpc", "mpc_nominal") if k in X]
    P = plan_X[:, :3]
    extent = np.ptp(P, axis=0).max()
    for k in keys:
        Y = X[k][:, :3]
        if len(Y) != len(P) or not np.all(np.isfinite(Y)):
            return False
        if np.linalg.norm(Y - P, axis=1).max() > BAND_SHARE * extent:
            return False
    return bool(keys)


SMOOTH_STEPS = 10       # the moving average of the MPC's thrusts in their figure


def figures(config, part1, runs, s: Part2Summary, stats, seeds_X=None):
    """Part 2's figures; seeds_X: the offset-free MPC's closed loops over the seeds [S, N+1,
    12] (its spread drawn as a band), or None."""
    prob, plan = part1.problem, part1.plan
    t = prob.t
    diverged = {k: getattr(s, k).diverged_at_s for k in ("open_loop", "feedback",
                                                          "tracking_lqr", "mpc", "mpc_plain",
                                                          "mpc_goal")}
    X = {k: X for k, (X, _) in runs.items()}
    drawn = dict(X)
    on_band = ("" if not on_plan_band(drawn, plan.X) else " The LQR run and the offset-free "
               "MPC runs lie on the plan's band and cannot be told apart at this scale. "
               "[#fig:part2_tracking_error] draws their distance to the plan.")
    out = [
        plots.paths({"plan": plan.X, **drawn}, prob.x0, prob.goal,
                    "Part 2: the controllers' paths", "part2_path3d",
                    "The paths of the controllers and of the plan, which is drawn wide and "
                    "light. The axes follow the plan and the MPC runs. The other runs are "
                    "clipped where they leave the axes." + on_band,
                    focus=["plan", "mpc", "mpc_nominal"], diverged=diverged,
                    margin=1.5),
        plots.compare_positions(t, drawn, plan.X, "Part 2: positions against time",
                                "part2_positions", "The position of each controller and of "
                                "the plan against time. The axes follow the plan with a 2 m "
                                "margin. A run that leaves them is clipped, with a marker.",
                                diverged=diverged),
        plots.tracking_error(t, {k: X[k] for k in ("tracking_lqr", "mpc_plain", "mpc",
                                                    "mpc_nominal", "mpc_goal")},
                             plan.X, prob.goal, "Part 2: distances to the plan and the goal",
                             "part2_tracking_error", "Distance of the true position to the "
                             "part-1 plan and to the goal, in m on a log scale. It is drawn "
                             "for the plan with time-varying LQR gains and for the MPC runs, "
                             "most of which lie on top of each other in the other figures."
                             + ("" if seeds_X is None else " The shaded band is the range of "
                                "the offset-free MPC over {part2.spread.count:#seed} of the "
                                "noise. The lowest panel draws each seed's distance to the "
                                f"goal over the last {plots.ZOOM_S:g} s, in "
                                "cm on a linear scale."), diverged=diverged,
                             bands=None if seeds_X is None else {"mpc": seeds_X}),
        plots.states(t, {"mpc": X["mpc"], "mpc_goal": X["mpc_goal"]},
                     "Part 2: the twelve states under offset-free MPC",
                     "part2_states", "The states of the offset-free MPC on the disturbed "
                     "plant, and of the same MPC aimed at the goal with its window to $t_f$. "
                     "Their distances to the plan and to the goal are in "
                     "[#fig:part2_tracking_error]."),
        plots.thrusts(t, {"mpc": runs["mpc"][1], "mpc_goal": runs["mpc_goal"][1],
                          "feedback": runs["feedback"][1]},
                      prob.params.hover_thrust, "Part 2: rotor thrusts", "part2_thrusts",
                      "The upper panel shows the thrusts the offset-free MPC applies on the "
                      "disturbed plant, and the middle one those of the same MPC aimed at the "
                      "goal. They stay above the model's hover thrust, in gray, to carry the "
                      "heavier body. The thin lines are every step's thrusts, and the "
                      "measurement noise passes through the re-plans into them. The bold "
                      f"lines are their {SMOOTH_STEPS * config.model.dt:.1f} s moving average. "
                      "The lower panel shows the thrusts of the plan with its DDP gains, until "
                      "it diverges.",
                      smooth={"mpc": SMOOTH_STEPS, "mpc_goal": SMOOTH_STEPS}),
        plots.step_times(stats.step_time_s, config.model.dt,
                         "Part 2: MPC planning time per step", "part2_step_times",
                         "Histogram of the wall time of each re-plan of the offset-free MPC, on "
                         "a log scale, against the real-time budget of one step. A re-plan's "
                         "time covers the estimate, the warm start, DDP and the first "
                         "control."),
    ]
    if s.tradeoff:
        out.append(plots.tradeoff(s.tradeoff, s.horizon, s.iterations,
                                  "Part 2: final distance against time per re-plan",
                                  "part2_tradeoff", "Final distance to the goal against the "
                                  "median time per re-plan, for the offset-free MPC on the "
                                  "disturbed plant. Each label gives the window in steps, and "
                                  "each marker the number of iterations per step. A bar spans "
                                  "the medians of a pair's repeated timings. The circle marks "
                                  "the pair of this part's own run, whose first timing is the "
                                  "one of [#tab:mpc_numbers]."))
    return out
