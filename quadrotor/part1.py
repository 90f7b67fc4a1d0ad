"""Part 1: DDP from (-3, -2, -1) to (5, 3, 2) with zero velocity at tf = N dt.

Cost: sum_k 0.5 (u_k - u_h)^T R (u_k - u_h) + 0.5 (x_k - x_g)^T Q (x_k - x_g)
      + 0.5 (x_N - x_g)^T Qf (x_N - x_g), u_h = m g / 4; guess: hover thrust.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from appkit.document import Table
from appkit.fields import apply, as_dict
from appkit.results import PartResult
from core_ddp import Options, QuadraticCost, Result, check_memory, solve
from core_ddp.generated import GeneratedDynamics
from core_ddp.rollout import rollout
from core_ddp.solver import in_words

from . import animation, plots
from . import model as quad
from .config import Config
from .method import REFERENCES, tex
from .method import text as method_text
from .model import Params


def full_state(v, name) -> np.ndarray:
    """3 numbers (a position at rest) or 12 -> a state [12]."""
    x = np.zeros(12)
    v = np.asarray(v, dtype=float)
    if v.shape == (3,):
        x[:3] = v
    elif v.shape == (12,):
        x[:] = v
    else:
        raise ValueError(f"{name} must have 3 or 12 numbers, got {v.shape}")
    return x


def make_dynamics(config: Config, params: Params = Params(),
                  force=(0.0, 0.0, 0.0)) -> GeneratedDynamics:
    """The quadrotor of `config.model` (rotation, integrator, dt, theta_max)."""
    m = config.model
    return quad.dynamics(m.rotation, m.integrator, m.dt, params, force,
                         math.radians(m.theta_max_deg))


@dataclass
class Problem:
    """Everything `solve` needs, plus the goal: x0, goal [12]; U0 [N, 4]."""

    params: Params
    dynamics: GeneratedDynamics
    cost: QuadraticCost
    x0: np.ndarray
    goal: np.ndarray
    U0: np.ndarray
    dt: float

    @property
    def t(self) -> np.ndarray:
        return self.dt * np.arange(self.U0.shape[0] + 1)


def endpoints(config: Config) -> tuple[np.ndarray, np.ndarray]:
    """(x0, goal) [12] each; ValueError naming part1.x0 / part1.goal when unusable."""
    c = config.part1
    x0, goal = full_state(c.x0, "part1.x0"), full_state(c.goal, "part1.goal")
    theta_max = math.radians(config.model.theta_max_deg)
    quad.check_state(x0, "part1.x0", theta_max)
    quad.check_state(goal, "part1.goal", theta_max)
    return x0, goal


def check(config: Config):
    """Everything of part 1 that can be refused before any work, naming the key."""
    endpoints(config)
    check_memory(config.part1.N, 12, 4, "part1.N")
    check_guess(config)


def check_guess(config: Config):
    """The solver's first rollout, the hover guess from part1.x0 (in numpy: a few ms),
    refused naming the keys when it leaves the model's domain |theta| < theta_max (where
    eq. 10 is undefined, so the step is NaN) or overflows; the solver would only say that
    its initial rollout is not finite."""
    from core_ddp.rollout import rollout
    prob = build(config)
    X, _, finite = rollout(prob.dynamics, prob.x0, prob.U0, compiled=False)
    if finite:
        return
    bad = int(np.argmax(~np.isfinite(X).all(axis=1)))
    last, t = X[bad - 1], f"step {bad}, t = {bad * prob.dt:.2f} s"
    theta_max = math.radians(config.model.theta_max_deg)
    if abs(math.cos(last[7])) < math.cos(theta_max):
        raise ValueError(f"part1.x0: the hover guess from it (the solver's first rollout) "
                         f"pitches past model.theta_max_deg = {config.model.theta_max_deg:g} "
                         f"degrees (theta = {math.degrees(last[7]):.1f} at {t}), where the "
                         f"model is undefined; a start with less pitch or pitch rate "
                         f"(theta, q), or a larger model.theta_max_deg (at most 89.9)")
    raise ValueError(f"part1.x0: the hover guess from it (the solver's first rollout) is not "
                     f"finite from {t} (model.dt = {prob.dt:g}, model.integrator); a calmer "
                     f"start or a smaller model.dt")


def build(config: Config) -> Problem:
    """Part 1's problem; ValueError naming part1.x0 / part1.goal when they are unusable."""
    c = config.part1
    params = Params()
    x0, goal = endpoints(config)
    u_h = params.hover_thrust
    cost = QuadraticCost(np.diag(c.Q), np.diag(c.R), np.diag(c.Qf), x_ref=goal,
                         u_ref=np.full(4, u_h))
    U0 = np.full((c.N, 4), u_h)
    return Problem(params, make_dynamics(config), cost, x0, goal, U0, config.model.dt)


@dataclass
class FinalErrors:
    final_position_error_m: float
    final_speed_mps: float


def final_errors(X, goal) -> FinalErrors:
    """Distance of the last position to the goal (m) and the last speed (m/s)."""
    return FinalErrors(float(np.linalg.norm(X[-1, :3] - goal[:3])),
                       float(np.linalg.norm(X[-1, 3:6])))


@dataclass
class ProblemSummary:
    """What was solved: horizon, endpoints, weights (diagonals), model."""

    N: int
    dt: float
    tf_s: float
    x0: list
    goal: list
    Q: list
    R: list
    Qf: list
    hover_thrust_N: float
    rotation: str
    integrator: str
    params: dict          # the model's parameters in SI units (m kg, Ixx kg m^2, l m, ...)


@dataclass
class Part1Summary:
    """summary.json's part1 entry."""

    cost: float
    iterations: int
    converged: bool
    reason: str
    method: str
    solve_time_s: float
    compile_s: float
    generation_s: float
    final_state: list
    final_position_error_m: float
    final_speed_mps: float
    rotation: str
    integrator: str
    problem: ProblemSummary = None
    stop: str = ""                  # why the solver stopped, in words
    max_pitch_deg: float = 0.0      # the largest |theta| along the plan
    theta_max_deg: float = 0.0      # the model's guard on |theta| (eq. 10 singular at 90)
    convergence: dict = None        # `convergence_facts`: what the iterates show
    gains: dict = None              # `gain_facts`: how the feedback gains move in time
    ablations: list = None          # `ablations`: the solve without line search or
                                    # regularization, each method
    integrators: list = None        # `integrators`: the plan on each discretization, flown
    weights: list = None            # `weight_sweep`: the plan under other weights
    manoeuvre: dict = None          # `manoeuvre_facts`: when the plan tilts, against its thrust


STOP_SHORT = {"step": "step below tolerance", "cost": "cost change below tolerance",
              "mu_max": "regularization limit", "max_iter": "iteration limit"}


def stop_short(reason: str) -> str:
    """A solver's stop as the ablations' table says it; without regularization, which part
    failed: a backward pass (some Q_uu not positive definite) or the step (no decrease)."""
    key, _, rest = reason.partition(":")
    if key == "unregularized":
        return "a backward pass failed" if "Q_uu" in rest else "a step did not lower the cost"
    return STOP_SHORT.get(key, reason)
ABLATIONS = (("with both", {}), ("no line search", {"eps": (1.0,)}),     # every step full
             ("no regularization", {"regularization": "none"}),
             ("neither", {"eps": (1.0,), "regularization": "none"}))


def ablations(config: Config, prob: Problem, main: Result) -> list:
    """Part 1 solved again without the line search (every step the full one), without
    regularization (mu held at 0: a failed pass or step ends the solve) and without both,
    by part1.method and by full DDP: one row each, the main solve the first."""
    rows = []
    for method in dict.fromkeys((config.part1.method, "ddp")):
        for name, options in ABLATIONS:
            r = main if (method, name) == (config.part1.method, "with both") else solve(
                prob.dynamics, prob.cost, prob.x0, prob.U0, method=method,
                max_iter=config.part1.max_iter, **options)
            rows.append({"method": method, "variant": name, "iterations": r.iterations,
                         "rejected": sum(not rec.accepted for rec in r.log),
                         "cost": float(r.cost), "converged": bool(r.converged),
                         "final_position_error_m": final_errors(r.X, prob.goal)
                         .final_position_error_m, "stop": in_words(r.reason),
                         "stop_short": stop_short(r.reason)})
    return rows


def ablation_table(rows: list) -> Table:
    """The ablations' rows as a report table quoting summary.json."""
    cells = [[f"{METHOD_NAMES[r['method']]}, {r['variant']}",
              f"{{part1.ablations.{i}.iterations}}",
              f"{{part1.ablations.{i}.rejected}}", f"{{part1.ablations.{i}.cost:.4g}}",
              f"{{part1.ablations.{i}.final_position_error_m:.3length}}",
              f"{{part1.ablations.{i}.stop_short}}"] for i, r in enumerate(rows)]
    return Table("Part 1 without the line search (every step the full one), without "
                 "regularization ($\\mu$ held at 0) and without both, by each method: "
                 "iterations, rejected steps, the cost and final error reached, and why the "
                 "solve stopped", ["method, solve", "iterations", "rejected", "cost J",
                                   "final error", "stopped"], cells,
                 label="ablations")


INTEGRATOR_NAMES = {"euler": "explicit Euler", "semi-implicit": "semi-implicit Euler",
                    "rk4": "RK4"}
FLOWN_SUBSTEPS = 10    # the reference flight: RK4 at dt / 10, each thrust held over its step


def integrators(config: Config, prob: Problem, main: Result) -> list:
    """Part 1 planned on each discretization of eqs. 6-10 (explicit Euler, semi-implicit
    Euler, RK4; config.model's own the main solve), and each plan's thrusts flown on the
    reference, RK4 at dt / FLOWN_SUBSTEPS with each thrust held over its step (the
    continuous dynamics as closely as the plans need): one row each, iterations, solve
    time (and against explicit Euler's), cost, the final error on its own model and as flown,
    and the flight's largest distance from the planned path."""
    m = config.model
    flown_on = make_dynamics(apply(config, {"model": {"integrator": "rk4",
                                                      "dt": m.dt / FLOWN_SUBSTEPS}}), prob.params)
    rows = []
    for name in quad.INTEGRATORS:
        r = main if name == m.integrator else solve(
            make_dynamics(apply(config, {"model": {"integrator": name}}), prob.params),
            prob.cost, prob.x0, prob.U0, method=config.part1.method,
            max_iter=config.part1.max_iter)
        X, _, finite = rollout(flown_on, prob.x0, np.repeat(r.U, FLOWN_SUBSTEPS, axis=0))
        flown = X[::FLOWN_SUBSTEPS]                   # at the plan's times [N+1, 12]
        rows.append({"integrator": name, "name": INTEGRATOR_NAMES[name],
                     "iterations": r.iterations, "converged": bool(r.converged),
                     "solve_time_s": float(r.timings["total"]),
                     "cost": float(r.cost),
                     "final_position_error_m": final_errors(r.X, prob.goal)
                     .final_position_error_m,
                     "flown_final_error_m": final_errors(flown, prob.goal).final_position_error_m
                     if finite else None,
                     "flown_deviation_m": float(np.linalg.norm(flown[:, :3] - r.X[:, :3],
                                                               axis=1).max())
                     if finite else None})       # None: the flight diverged
    euler = next(r for r in rows if r["integrator"] == "euler")
    for row in rows:
        row["time_vs_euler"] = row["solve_time_s"] / euler["solve_time_s"]
    return rows


def integrator_table(rows: list) -> Table:
    """The integrators' rows as a report table quoting summary.json."""
    q = "{part1.integrators."
    cells = [[r["name"], f"{q}{i}.iterations}}", f"{q}{i}.solve_time_s:.3f}} s",
              f"{q}{i}.cost:.6g}}", f"{q}{i}.final_position_error_m:.3length}}",
              f"{q}{i}.flown_final_error_m:.3length}}", f"{q}{i}.flown_deviation_m:.3length}}"]
             for i, r in enumerate(rows)]
    return Table("Part 1 planned on each discretization of the model, and each plan's "
                 f"thrusts flown on RK4 at $\\Delta t$ / {FLOWN_SUBSTEPS}: iterations, solve "
                 "time, cost, the final error on the model planned on and as flown, and the "
                 "flight's largest distance from the planned path",
                 ["model", "iterations", "solve time", "cost J", "final error",
                  "flown: final error", "largest deviation"], cells, label="integrators")


def integrator_discussion(rows: list, main: str = "euler") -> list:
    """Euler against RK4 in words, from the rows (their numbers quoted); each scheme defined,
    the `main` one (config.model.integrator) by its equation in the method."""
    at = {r["integrator"]: i for i, r in enumerate(rows)}
    e, k = at["euler"], at["rk4"]

    def q(i, field):
        return f"{{part1.integrators.{i}.{field}}}"

    def cite(name):
        return " [#step]" if name == main else ""
    rk4 = [] if main == "rk4" else [
        "with the four stages",
        "$$F_1 = F(x_t, u_t), \\qquad F_2 = F(x_t + \\frac{\\Delta t}{2} F_1, u_t)$$ "
        "#rk4stages",
        "$$F_3 = F(x_t + \\frac{\\Delta t}{2} F_2, u_t), \\qquad F_4 = F(x_t + \\Delta t\\, "
        "F_3, u_t)$$ #rk4stages2",
        "and then their combination",
        "$$x_{t+1} = x_t + \\frac{\\Delta t}{6}(F_1 + 2F_2 + 2F_3 + F_4)$$ #rk4"]
    kept = ("" if main != "euler" else
            " The rest of this report still plans on explicit Euler. A flight on the "
            "continuous dynamics would plan on RK4, or leave the drift to feedback. Part 2's "
            "MPC does the latter, on a plant stepped by RK4 as well as on the Euler plant.")
    # RK4 at dt against RK4 at dt / FLOWN_SUBSTEPS: where they agree far more closely than
    # Euler's plan strays, the finer flight stands for the continuous dynamics
    close = rows[k]["flown_deviation_m"] < 0.01 * rows[e]["flown_deviation_m"]
    converged = (" That last distance is RK4 against itself at a step "
                 f"{FLOWN_SUBSTEPS} times finer. So RK4 at the finer step matches the "
                 "continuous dynamics to within far less than explicit Euler's plan "
                 "strays." if close else "")
    return [f"[#tab:integrators] plans part 1 again on three discretizations of $F$, each "
            f"holding the thrust over its step. The first is explicit Euler{cite('euler')}. "
            f"The second is semi-implicit Euler{cite('semi-implicit')}, which steps the "
            f"velocity and body rates first, and then the position and Euler angles from the "
            f"new ones. The third is the classical fourth-order Runge-Kutta method (RK4)"
            f"{cite('rk4')}" + ("," if rk4 else "."), *rk4,
            f"Each plan's thrusts are then flown on RK4 with a step {FLOWN_SUBSTEPS} times "
            f"finer. Flown so, explicit Euler's plan strays up to "
            f"{q(e, 'flown_deviation_m:.3gcm')} from the path it planned, and RK4's only "
            f"{q(k, 'flown_deviation_m:.3gcm')}, for {q(k, 'time_vs_euler:.1f')} times "
            f"Euler's solve time." + converged + kept]


WEIGHT_VARIANTS = (   # (label, W_N's factor, a running weight W_x on the position)
    ("part 1's weights", 1.0, 0.0), ("$W_N$ / 10", 0.1, 0.0), ("$W_N \\times$ 10", 10.0, 0.0),
    ("$W_x$ = $10^{-3}$ on the position", 1.0, 1e-3),
    ("$W_x$ = $10^{-2}$ on the position", 1.0, 1e-2))


def weight_sweep(config: Config, prob: Problem, main: Result) -> list:
    """Part 1 solved again under WEIGHT_VARIANTS' weights (the first: part 1's own, the
    main solve): per variant its iterations, final errors, thrust effort sum_t 1/2 |u_t -
    u_h|^2_{W_u} (the running part of J) and when it tilts (`manoeuvre_facts`)."""
    c = config.part1
    rows = []
    for label, scale, w in WEIGHT_VARIANTS:
        Q = np.array(c.Q, dtype=float)
        Q[:3] += w
        cfg = apply(config, {"part1": {"Q": Q.tolist(), "Qf": [scale * v for v in c.Qf]}})
        p = prob if (scale, w) == (1.0, 0.0) else build(cfg)
        r = main if p is prob else solve(p.dynamics, p.cost, p.x0, p.U0, method=c.method,
                                          max_iter=c.max_iter)
        e = final_errors(r.X, p.goal)
        m = manoeuvre_facts(p.t[:-1], r.X, r.U, p.params, config.model.rotation) or {}
        rows.append({"variant": label, "W_N_factor": scale, "W_x_position": w,
                     "iterations": r.iterations, "converged": bool(r.converged),
                     "final_position_error_m": e.final_position_error_m,
                     "final_speed_mps": e.final_speed_mps,
                     "effort": float(0.5 * np.einsum("ti,i,ti->", r.U - p.params.hover_thrust,
                                                     np.array(c.R), r.U - p.params.hover_thrust)),
                     "tilted_from_s": m.get("tilted_from_s"),
                     "tilt_peak_deg": m.get("tilt_peak_deg")})
    return rows


def weight_table(rows: list) -> Table:
    """The weight sweep's rows as a report table quoting summary.json."""
    q = "{part1.weights."
    cells = [[r["variant"], f"{q}{i}.iterations}}", f"{q}{i}.final_position_error_m:.3length}}",
              f"{q}{i}.final_speed_mps:.3length}}/s", f"{q}{i}.effort:.4g}}",
              f"{q}{i}.tilted_from_s:.2s}}", f"{q}{i}.tilt_peak_deg:.1f}}"]
             for i, r in enumerate(rows)]
    return Table("Part 1 under other weights: iterations, final errors, the thrust effort "
                 "$\\Sigma_t \\frac{1}{2}\\|u_t - u_h \\mathbf{1}\\|^2_{W_u}$ (the thrust term "
                 "of $J$ alone, without the running state term of the rows with a $W_x$), "
                 f"when the thrust first tilts more than {TILT_SAID_DEG:g} degrees and its "
                 "largest tilt", ["weights", "iterations", "final error", "final speed",
                                  "effort", "tilts from (s)", "largest tilt (deg)"], cells,
                 label="weights")


def weight_discussion(rows: list) -> list:
    """The weight sweep in words, from its rows; empty where a solve did not converge or
    the plans are too short to say it of (no effort, no tilt)."""
    if len(rows) != len(WEIGHT_VARIANTS) or not all(r["converged"] for r in rows) \
            or not rows[0]["effort"] > 0 or None in (rows[0]["tilted_from_s"],
                                                     rows[3]["tilted_from_s"]):
        return []
    main = rows[0]

    def q(i, field):
        return f"{{part1.weights.{i}.{field}}}"

    def pct(i):
        return abs(rows[i]["effort"] / main["effort"] - 1)
    less, more = ("less" if rows[i]["effort"] < main["effort"] else "more" for i in (1, 2))
    far = rows[1]["final_position_error_m"] / main["final_position_error_m"]
    near = main["final_position_error_m"] / max(rows[2]["final_position_error_m"], 1e-300)
    said = (f"[#tab:weights] solves part 1 under other weights. A tenth of $W_N$ ends "
            f"{far:.0f} times as far from the goal, for {pct(1):.1%} {less} thrust effort. Ten "
            f"times $W_N$ ends {near:.0f} times nearer, for {pct(2):.1%} {more}. So "
            f"$W_N$ sets the final error, at little cost in effort. A running weight $W_x$ on "
            f"the distance to the goal pulls the plan towards it from the start. With $W_x$ = "
            f"$10^{{-3}}$ on the position, the thrust tilts past {TILT_SAID_DEG:g} degrees at "
            f"{q(3, 'tilted_from_s:.2f')} s instead of {q(0, 'tilted_from_s:.2f')} s, and the "
            f"effort is {rows[3]['effort'] / main['effort']:.1f} times that of part 1's "
            f"weights. With $10^{{-2}}$ it is {rows[4]['effort'] / main['effort']:.0f} times. "
            "With $W_x$ = 0, as in part 1, the plan spends its thrust only on reaching the goal "
            "at rest, and $W_N$ sets how close.")
    return [said]


METHOD_NAMES = {"hybrid": "hybrid DDP", "ddp": "full DDP", "ilqr": "iLQR"}
VARIANT_WORDS = {"with both": "with both", "no line search": "without the line search",
                 "no regularization": "without regularization", "neither": "without either"}


def ablation_discussion(rows: list) -> list:
    """What breaks without them, worded from the rows (their numbers quoted)."""
    main = rows[0]

    def key(i, field):
        return f"{{part1.ablations.{i}.{field}}}"

    def name(i):
        return f"{METHOD_NAMES[rows[i]['method']]} {VARIANT_WORDS[rows[i]['variant']]}"
    same = [i for i, r in enumerate(rows) if i and r["converged"]
            and abs(r["cost"] - main["cost"]) <= 1e-6 * abs(main["cost"])]
    broke = [i for i, r in enumerate(rows) if i and not r["converged"]]
    said = [f"Of the {len(rows) - 1} other solves, {len(same)} reach the same optimum"]
    if len(same) > 1:
        fast, slow = (f(same, key=lambda i: rows[i]["iterations"]) for f in (min, max))
        said[0] += (f", in {key(fast, 'iterations')} to {key(slow, 'iterations')} iterations"
                    if rows[fast]["iterations"] != rows[slow]["iterations"] else
                    f", each in {key(fast, 'iterations:#iteration')}")
    if broke:
        stops = {rows[i]["stop_short"] for i in broke}
        why = f", each because {key(broke[0], 'stop_short')}" if len(stops) == 1 else ""
        first = [i for i in broke if rows[i]["iterations"] == 0]     # one stop, one cost
        first = [i for i in first if (rows[i]["stop_short"], rows[i]["cost"]) ==
                 (rows[first[0]]["stop_short"], rows[first[0]]["cost"])]
        parts = []
        if first:
            parts.append(" and ".join(name(i) for i in first)
                         + (" end at their" if len(first) > 1 else " ends at its")
                         + f" first pass, at the guess's cost {key(first[0], 'cost:.4g')}"
                         + ("" if why else f", because {key(first[0], 'stop_short')}"))
        parts += [f"{name(i)} stops after {key(i, 'iterations:#iteration')} at cost "
                  f"{key(i, 'cost:.4g')}" + ("" if why else f", because {key(i, 'stop_short')}")
                  for i in broke if i not in first]
        other = "The other " if len(same) + len(broke) == len(rows) - 1 else ""
        said.append(f"{other}{len(broke)} stop short of it{why}")
        said += [p[0].upper() + p[1:] for p in parts]
    return ["[#tab:ablations] solves part 1 again without the line search, without "
            "regularization and without both. " + ". ".join(said)
            + ". Without the line search, a rejected full step can only raise the "
            "regularization. Without regularization, $\\mu$ stays at 0. Full DDP then stops "
            "at the first $Q_{uu}$ that is not positive definite. Hybrid DDP redoes such a "
            "pass as a Gauss-Newton pass, while its fallback is allowed. It stops at a pass "
            "that fails even so. Either method stops where the line search accepts no step."]


def convergence_facts(res: Result) -> dict:
    """What the iterates show: the last reductions [<= 4] of the cost, J_{i-1} - J_i
    (measured between iterates, so no reference cost enters), the factors [<= 3] by which
    each is smaller than the one before, whether those factors grow (a linear rate keeps
    them about constant, a superlinear one makes them grow), the first iteration from which
    every step was accepted at eps = 1 and how many full steps that is, and how many
    Gauss-Newton passes and rejected steps there were."""
    gaps = np.asarray(res.costs[:-1]) - res.cost
    drops = -np.diff(np.asarray(res.costs))
    d = drops[drops > 1e-15 * max(abs(res.cost), 1.0)][-4:]
    factors = (d[:-1] / d[1:]).tolist()
    full = [r.eps == 1.0 for r in res.log]
    since = next((i + 1 for i in range(len(full)) if all(full[i:])), None)
    gn = [i for i, r in enumerate(res.log) if r.gauss_newton and r.accepted]
    slow = {}
    if len(gn) >= 2 and gn == list(range(gn[0], gn[-1] + 1)):    # consecutive passes
        slow = {"gauss_newton_gaps": [float(gaps[gn[0] + 1]), float(gaps[gn[-1] + 1])]
                if gn[-1] + 1 < len(gaps) else None,
                "gauss_newton_smallest_eps": float(min(res.log[i].eps for i in gn[1:])),
                "gauss_newton_span": [res.log[gn[1]].iteration, res.log[gn[-1]].iteration],
                "gauss_newton_model_share": [  # actual / expected reduction of their steps
                    float(min(res.log[i].actual / res.log[i].expected for i in gn[1:])),
                    float(max(res.log[i].actual / res.log[i].expected for i in gn[1:]))]}
    return {"reductions": d.tolist(), "factors": factors,
            "factors_grow": len(factors) >= 2 and all(b > a for a, b in zip(factors, factors[1:])),
            "full_steps_from": since, "full_steps": 0 if since is None else len(full) - since + 1,
            **slow,
            "gauss_newton_passes": sum(r.gauss_newton for r in res.log),
            "rejected_steps": sum(not r.accepted for r in res.log),
            "largest_mu": max((r.mu for r in res.log), default=0.0)}


def gain_facts(t, K) -> dict:
    """How the gains K [N, m, n] move along t [N], group by group of states as the gains
    figure shows them (`plots.GROUPS`: the norm of K's columns on the group): the early size
    (the median over the first half), when it first doubles, when it peaks and how many
    times the early size, and the last step's share of the peak; the first time any group
    has doubled, and the first and last of the peaks' times."""
    out = {}
    for name, idx, _, _ in plots.GROUPS:
        norm = np.linalg.norm(K[:, :, list(idx)], axis=(1, 2))
        early = float(np.median(norm[: max(1, len(norm) // 2)]))
        doubled = np.flatnonzero(norm > 2 * early)
        peak = int(np.argmax(norm))
        out[name.lower().replace(" ", "_")] = {      # ratios of zero gains: None
            "early": early, "doubled_s": float(t[doubled[0]]) if doubled.size else None,
            "peak_s": float(t[peak]),
            "peak_ratio": float(norm[peak] / early) if early > 0 else None,
            "end_share": float(norm[-1] / norm[peak]) if norm[peak] > 0 else None,
            "end_percent": float(100 * norm[-1] / norm[peak]) if norm[peak] > 0 else None}
    firsts = {k: g["doubled_s"] for k, g in out.items() if g["doubled_s"] is not None}
    peaks = [g["peak_s"] for g in out.values()]
    out["first_doubled_s"] = min(firsts.values()) if firsts else None
    out["last_doubled_s"] = max(firsts.values()) if firsts else None
    words = {n.lower().replace(" ", "_"): n if n.startswith("Euler") else n.lower()
             for n, _, _, _ in plots.GROUPS}
    out["first_doubled"] = words[min(firsts, key=firsts.get)] if firsts else None
    out["peaks_s"] = [min(peaks), max(peaks)]
    return out


TILT_SAID_DEG = 5.0    # deg: the tilt from which the plan's sideways manoeuvre is said to start
LAST_S = 0.5           # s: the end of the flight whose rotor spread is said
LINEAR_SHARE = 0.02    # the collective thrust is "linear" within this share of its range


def manoeuvre_facts(t, X, U, params: Params, rotation: str) -> dict:
    """When the plan X [N+1, 12], U [N, 4] on times t [N] tilts, against its collective
    thrust: sum(u) - m g at the first step and m g - sum(u) at the last (N), where it passes
    zero (s, None if it does not), the largest deviation of sum(u) - m g from its least-squares line
    (N), the first time the thrust direction b = R e3 tilts more than TILT_SAID_DEG from
    vertical (s, None if never), the largest tilt (deg) and its time (s), and the largest
    spread max(u) - min(u) of the rotors over the last LAST_S and before t_f / 2 (N); None
    for a plan too short to say it of (under 1 s) or not finite."""
    if t[-1] - t[0] < 1.0 or not (np.all(np.isfinite(X)) and np.all(np.isfinite(U))):
        return None
    excess = U.sum(axis=1) - params.m * params.g
    line = np.polyval(np.polyfit(t, excess, 1), t)
    b_z = np.array([quad.thrust_direction(x, rotation)[2] for x in X[:-1]])
    tilt = np.degrees(np.arccos(np.clip(b_z, -1.0, 1.0)))
    cross = np.flatnonzero(np.diff(np.sign(excess)) != 0)
    crosses_s = None
    if cross.size:
        i = int(cross[0])
        crosses_s = float(t[i] + (t[i + 1] - t[i]) * excess[i] / (excess[i] - excess[i + 1]))
    tilted = np.flatnonzero(tilt > TILT_SAID_DEG)
    spread = U.max(axis=1) - U.min(axis=1)
    return {"above_start_N": float(excess[0]), "below_end_N": float(-excess[-1]),
            "crosses_s": crosses_s, "line_residual_N": float(np.abs(excess - line).max()),
            "tilted_from_s": float(t[tilted[0]]) if tilted.size else None,
            "tilt_peak_deg": float(tilt.max()), "tilt_peak_s": float(t[np.argmax(tilt)]),
            "spread_last_N": float(spread[t >= t[-1] + (t[1] - t[0]) - LAST_S].max()),
            "spread_first_half_N": float(spread[t < t[-1] / 2].max())}


def manoeuvre_words(m: dict, tf: float) -> str:
    """Why the plan moves sideways late, where its facts (`manoeuvre_facts`) show it: the
    tilt starting in the second half, after the collective thrust has fallen from above the
    weight through it; empty otherwise (and without facts)."""
    if m is None or m["crosses_s"] is None or m["tilted_from_s"] is None \
            or m["above_start_N"] <= 0 or m["below_end_N"] <= 0 or m["tilted_from_s"] < tf / 2:
        return ""
    linear = m["line_residual_N"] <= LINEAR_SHARE * (m["above_start_N"] + m["below_end_N"])
    return (
        "Most of the plan's tilting comes late ([#fig:part1_states]). Its thrust tilts less "
        f"than {TILT_SAID_DEG:g} degrees from vertical until {{part1.manoeuvre.tilted_from_s:.2f}}"
        " s. On that small tilt the sideways speed builds slowly. The largest tilt, "
        "{part1.manoeuvre.tilt_peak_deg:.1f} degrees, comes at {part1.manoeuvre.tilt_peak_s:.2f}"
        " s, while braking. The reason is in the cost. It weighs each rotor's thrust against "
        "hover, so a sideways force costs only through the size of the thrust. A sideways "
        "thrust $T_h$ beside a vertical thrust $T_z$ raises the collective thrust "
        "$\\Sigma_i u_i$ by about $T_h^2 / (2 T_z)$. That changes the cost in proportion to "
        "$\\Sigma_i u_i - m g$. The plan's collective thrust falls "
        + ("linearly, " if linear else "")
        + "from {part1.manoeuvre.above_start_N:.3f} N above the weight at the start to "
        "{part1.manoeuvre.below_end_N:.3f} N below it at the end ([#fig:part1_thrusts]). It "
        "crosses the weight at {part1.manoeuvre.crosses_s:.2f} s. So the price of a tilt falls "
        "along the flight and reaches zero at that time. After it, a tilt even lowers the "
        "thrust term. The plan makes its large tilts, the last push and the braking, around "
        "and after that time. The differences between the rotors are torques. In the last "
        f"{LAST_S:g} s the thrusts part by up to {{part1.manoeuvre.spread_last_N:.3f}} N, to "
        "level the body and stop its rotation at the goal. In the first half they part by at "
        "most {part1.manoeuvre.spread_first_half_N:.3f} N, to set up the small early tilt.")


def gains_table(key: str = "part1", gains: dict = None):
    """The gains' facts (`gain_facts`), a row per group of states; `gains` (those facts)
    sets how each end share prints (`share_field`)."""
    from appkit.document import Table
    rows = []
    for name, _, _, _ in plots.GROUPS:
        group = name.lower().replace(" ", "_")
        g = f"{key}.gains.{group}"
        rows.append([name if name.startswith("Euler") else name.lower(),   # a proper name
                     f"{{{g}.early:.3sig}}", f"{{{g}.doubled_s:.2f}}",
                     f"{{{g}.peak_s:.2f}}", f"{{{g}.peak_ratio:.3sig}}",
                     share_field(g, (gains or {}).get(group, {}).get("end_share"))])
    return Table("The feedback gains by group of states (the norm of the gains on the "
                 "group, as in [#fig:part1_gains]; early size: its median over the first half "
                 "of the flight)",
                 ["gains on", "early size", "doubled at (s)", "peak at (s)",
                  "peak / early size", "last step / peak"], rows, label="gains")


@dataclass
class Part1Result(PartResult):
    problem: Problem = None
    plan: Result = None                # the DDP solution: X, U, K, k


def missed(what: str, config: Config, converged: bool, stop: str, error_m: float,
           speed_mps: float) -> list[str]:
    """The lines that make the command fail when a plan did not converge or ends off the
    goal by more than part1.goal_tolerance (m, m/s); [] when it did well."""
    tol_m, tol_v = config.part1.goal_tolerance
    out = [] if converged else [f"{what} did not converge: {stop}"]
    if not (error_m <= tol_m and speed_mps <= tol_v):          # NaN fails too
        far = f"{error_m:.3g} m" if error_m >= 1 else f"{error_m * 100:.3g} cm"
        out.append(f"{what} ends {far} from the goal at {speed_mps:.3g} m/s "
                   f"(part1.goal_tolerance: {tol_m * 100:g} cm, {tol_v:g} m/s)")
    return out


def problem_summary(config: Config, prob: Problem) -> ProblemSummary:
    c = config.part1
    return ProblemSummary(c.N, config.model.dt, c.N * config.model.dt, prob.x0[:3].tolist(),
                          prob.goal[:3].tolist(), list(c.Q), list(c.R), list(c.Qf),
                          prob.params.hover_thrust, config.model.rotation,
                          config.model.integrator, asdict(prob.params))


def run(config: Config, verbose=False) -> Part1Result:
    """Solve part 1: its summary, figures, trajectory, report text and printed lines."""
    prob = build(config)
    method = config.part1.method
    res = solve(prob.dynamics, prob.cost, prob.x0, prob.U0, method=method,
                max_iter=config.part1.max_iter, verbose=verbose)
    err = final_errors(res.X, prob.goal)
    s = Part1Summary(res.cost, res.iterations, res.converged, res.reason, method,
                     res.timings["total"], res.timings["compile"], prob.dynamics.generation_s,
                     res.X[-1].tolist(), err.final_position_error_m, err.final_speed_mps,
                     config.model.rotation, config.model.integrator,
                     problem_summary(config, prob), in_words(res.reason),
                     float(np.degrees(np.abs(res.X[:, 7]).max())), config.model.theta_max_deg,
                     convergence_facts(res), gain_facts(prob.t[:-1], res.K))
    s.manoeuvre = manoeuvre_facts(prob.t[:-1], res.X, res.U, prob.params,
                                  config.model.rotation)
    s.ablations = ablations(config, prob, res)
    s.integrators = integrators(config, prob, res)
    s.weights = weight_sweep(config, prob, res)
    settings = as_dict(config)
    lines = [f"part 1: {s.iterations} iterations, {s.solve_time_s:.3f} s, cost {s.cost:.6g}, "
             f"converged {s.converged} ({s.reason})"]
    if s.compile_s + s.generation_s > 0.5:
        lines.append(f"        (before that, once per machine: model code generated in "
                     f"{s.generation_s:.1f} s, compiled by numba in {s.compile_s:.1f} s; "
                     f"later runs load both from their caches)")
    lines.append(f"        final position error {s.final_position_error_m * 100:.3f} cm, "
                 f"final speed {s.final_speed_mps * 100:.3f} cm/s")
    return Part1Result(
        "part1", "Part 1: DDP to the goal", {"part1": s}, figures(config, prob, res, s),
        {"trajectory_part1.npz": dict(t=prob.t, X=res.X, U=res.U, K=res.K, k=res.k)},
        {"model": settings["model"], "part1": settings["part1"]}, lines,
        [], missed("part 1", config, s.converged, s.stop, s.final_position_error_m,
                   s.final_speed_mps),
        text=method_text(config),
        tables=tables("part1", config) + [gains_table("part1", s.gains),
                                          ablation_table(s.ablations),
                                          integrator_table(s.integrators),
                                          weight_table(s.weights)],
        discussion=discussion(s, config.model.integrator),
        videos={"quadrotor_part1.mp4": lambda path: animation.animate(
            path, prob.t, res.X, "plan", "Part 1: the DDP plan", rotation=config.model.rotation,
            params=prob.params)},
        position=10, references=REFERENCES, answers=answers(s), parameters=parameters(),
        limits=limits(config), problem=prob, plan=res)


def limits(config: Config) -> list:
    """What part 1's results do not show, for the Conclusion (quoting summary.json)."""
    i = quad.INTEGRATORS.index(config.model.integrator)
    return [f"The plan is made on {INTEGRATOR_NAMES[config.model.integrator]} steps of "
            "{part1.problem.dt} s: flown on the continuous dynamics its thrusts stray up to "
            f"{{part1.integrators.{i}.flown_deviation_m:.3gcm}} from the planned path, an "
            "error its feedback (or a re-plan) must take up."]


# the units of a state weight, block by block of the state (position, velocity, angles,
# rates), so that each term of the cost has none; plain text, so that a cell breaks between
# the units only
STATE_WEIGHT_UNITS = "1/m\u00b2, s\u00b2/m\u00b2, 1/rad\u00b2, s\u00b2/rad\u00b2"
BY_BLOCKS = "; the units by the state's blocks of three"


def parameters() -> list:
    """Appendix A's rows of part 1: the model, the task, the cost and the solver (its
    thresholds are core_ddp.Options' defaults, as the method states them)."""
    from core_ddp import Options
    o = Options()
    q = "{part1.problem.params."
    return [
        ["$m$", "mass", q + "m}", "kg"], ["$l$", "rotor arm", q + "l}", "m"],
        ["$I_{xx}, I_{yy}, I_{zz}$", "moments of inertia",
         q + "Ixx}, " + q + "Iyy}, " + q + "Izz}", "kg m$^2$"],
        ["$k_\\tau$", "rotor torque constant (the sheet's $k_t$)", q + "kt}", "m"],
        ["$g$", "gravity", q + "g}", "m/s$^2$"],
        ["$\\Delta t$", "time step", "{part1.problem.dt}", "s"],
        ["$N$, $t_f$", "steps, final time", "{part1.problem.N}, {part1.problem.tf_s}", "-, s"],
        ["$x_0$, $x_g$", "start and goal states, at rest: their positions (every other "
         "entry 0)",
         "({part1.problem.x0}), ({part1.problem.goal})", "m"],
        ["$W_x$", "running state weights (diagonal" + BY_BLOCKS + ")", "{part1.problem.Q}",
         STATE_WEIGHT_UNITS],
        ["$W_u$", "control weights (diagonal)", "{part1.problem.R}", "1/N$^2$"],
        ["$W_N$", "terminal state weights (diagonal" + BY_BLOCKS + ")", "{part1.problem.Qf}",
         STATE_WEIGHT_UNITS],
        ["$u_h$", "hover thrust per rotor", "{part1.problem.hover_thrust_N:.4f}", "N"],
        ["$\\underline{\\lambda}$", "smallest accepted eigenvalue of $Q^\\mu_{uu}$", tex(o.xi),
         "-"],
        ["$\\mu_0, \\delta_0$", "first regularization, its factor",
         f"{tex(o.mu_init)}, {tex(o.mu_factor)}", "-"],
        ["$\\mu_{min}, \\mu_{max}$", "regularization floor and limit",
         f"{tex(o.mu_min)}, {tex(o.mu_max)}", "-"],
        ["$\\epsilon$", "line-search step sizes",
         f"1, 1/2, ..., $2^{{-{round(-math.log2(o.eps[-1]))}}}$", "-"],
        ["", "accepted share of the expected reduction", tex(o.accept_ratio), "-"],
        ["", "tolerances on the step and the relative cost change",
         f"{tex(o.tol_step)}, {tex(o.tol_cost)}", "-"],
    ]


ANSWERS = [(   # the report's Conclusion: the sheet's task, what was found
    "1. DDP from ({part1.problem.x0}) to ({part1.problem.goal}) m at rest, $t_f$ = "
    "{part1.problem.tf_s} s, $\\Delta t$ = {part1.problem.dt} s, with line search and "
    "regularization; the states, the inputs and the 3D path plotted",
    "The plan ends {part1.final_position_error_m:.3length} from the goal at "
    "{part1.final_speed_mps:.3length}/s, found in {part1.iterations:#iteration} "
    "({part1.solve_time_s:.2f} s) by METHOD_NAME.FULL_DDP")]


DISCUSSION = [
    "[#tab:part1_result] sums up the solve. [#fig:part1_path3d] draws the plan's path, "
    "[#fig:part1_states] its states and [#fig:part1_thrusts] its thrusts. The plan does not "
    "reach the goal exactly. The goal enters only the terminal cost, so $W_N$ trades the last "
    "error against the thrust effort of the whole flight.",
    "[#fig:part1_convergence] shows how the solve converged. It took "
    "{part1.convergence.gauss_newton_passes:#Gauss-Newton pass|Gauss-Newton passes|no "
    "Gauss-Newton pass} and {part1.convergence.rejected_steps:#rejected iteration|rejected "
    "iterations|no rejected iteration}, an iteration being rejected when its line search "
    "accepts no step.SLOW_GN From iteration {part1.convergence.full_steps_from} on, every "
    "step is the full one, $\\epsilon = 1$. The last iterations lower the cost by "
    "{part1.convergence.reductions:.3g}. Each of these reductions $J_{i-1} - J_i$ is "
    "measured between two iterates, so no reference cost enters them. Each is "
    "{part1.convergence.factors:.3g} times smaller than the one before. RATE_WORDS MU_WORDS",
    "[#tab:gains] and [#fig:part1_gains] give the size of the plan's feedback gains $K_t$ "
    "in the law $u_t = \\bar u_t + K_t (x_t - \\bar x_t)$, group by group of states. The "
    "gains on {part1.gains.first_doubled} are the first to double, at "
    "{part1.gains.first_doubled_s:.1f} s, and the last group doubles at "
    "{part1.gains.last_doubled_s:.1f} s. All peak between {part1.gains.peaks_s.0:.2f} and "
    "{part1.gains.peaks_s.1:.2f} s. At the last step GAIN_ENDS. These are the gains the "
    "plan carries into part 2.",
    "The largest pitch along the plan is {part1.max_pitch_deg:.1f} degrees. The Euler "
    "rates of the sheet's eq. 10 are singular at $|\\theta| = 90$ degrees. As a guard, the model "
    "treats a pitch beyond $\\theta_{max}$ = {part1.theta_max_deg:.0f} degrees as leaving "
    "its domain. That is far from anything the plan needs.",
]


def answers(s: Part1Summary) -> list:
    """ANSWERS with the method that ran, and, where that is not full DDP, what full DDP
    alone does on the same problem (the ablations' "with both" row)."""
    full = next((i for i, r in enumerate(s.ablations or []) if r["method"] == "ddp"
                 and r["variant"] == "with both" and r["converged"]), None)
    same = full is not None and s.method != "ddp" and \
        abs(s.ablations[full]["cost"] - s.cost) <= 1e-6 * abs(s.cost)
    more = (f". Full DDP alone reaches the same cost in "
            f"{{part1.ablations.{full}.iterations:#iteration}}" if same else "")
    return [(task, text.replace("METHOD_NAME", METHOD_NAMES[s.method]).replace(
        ".FULL_DDP", more + ".")) for task, text in ANSWERS]


def discussion(s: Part1Summary, integrator: str) -> list:
    """Part 1's results in words: DISCUSSION's paragraphs, the sideways manoeuvre after the
    convergence, then the ablations and the integrators."""
    said = [t.replace("GAIN_ENDS", gain_ends(s.gains, integrator, s.problem.Qf))
             .replace("MU_WORDS", mu_words(s.convergence))
             .replace("SLOW_GN", slow_gauss_newton(s.convergence))
             .replace("RATE_WORDS", rate_words(s.convergence)) for t in DISCUSSION]
    late = manoeuvre_words(s.manoeuvre, s.problem.tf_s)
    return (said[:2] + ([late] if late else []) + said[2:] + ablation_discussion(s.ablations)
            + integrator_discussion(s.integrators, integrator) + weight_discussion(s.weights))


def rate_words(convergence: dict) -> str:
    """What the reductions' factors say of the rate (`convergence_facts`), and what they
    cannot: the order of a rate needs more full steps than a short solve makes."""
    c = convergence
    if len(c["factors"]) < 2:
        return "The solve is too short to read a rate from its reductions."
    if not c["factors_grow"]:
        return ("The factors do not grow from one iteration to the next, as under a linear "
                "rate.")
    return (f"The factors grow, as under a superlinear rate: a linear rate would shrink the "
            f"reductions by a roughly constant factor. The solve makes only {c['full_steps']} "
            f"full steps, too few to measure the order of the rate. Near a minimum, full DDP "
            f"converges "
            f"quadratically [@liao1991].")


def mu_words(convergence: dict) -> str:
    """How the regularization ran in part 1, in words: its kind (part 1 solves with
    core_ddp's default) and whether it acted."""
    from core_ddp import Options
    kind = "control regularization of the sheet's eq. 20" if \
        Options().regularization == "control" else \
        "state regularization of the sheet's eqs. 21 and 22"
    if convergence["largest_mu"] == 0 and convergence["gauss_newton_passes"]:
        return (f"The solve used the {kind}, but $\\mu$ never left 0. Where a full DDP pass "
                f"found a $Q_{{uu}}$ that was not positive definite, the hybrid method took a "
                f"Gauss-Newton pass instead. Part 3 shows the regularization at work.")
    if convergence["largest_mu"] == 0:
        return (f"The solve used the {kind}, but $\\mu$ never left 0: every $Q_{{uu}}$ was "
                f"positive definite without it. Part 3 shows it at work.")
    return (f"The solve used the {kind}, and $\\mu$ reached "
            "{part1.convergence.largest_mu:.3g}.")


def slow_gauss_newton(convergence: dict) -> str:
    """The plateau of the convergence figure, where the Gauss-Newton passes after the
    first one lower the gap less than tenfold in all: said with their smallest step."""
    gaps = convergence.get("gauss_newton_gaps")
    if not gaps or gaps[0] >= 10 * gaps[1]:
        return ""
    return (" The Gauss-Newton passes after the first lower the gap only from "
            "{part1.convergence.gauss_newton_gaps.0:.2g} to "
            "{part1.convergence.gauss_newton_gaps.1:.2g} (iterations "
            "{part1.convergence.gauss_newton_span.0} to {part1.convergence.gauss_newton_span.1}"
            "). Their line search cuts the steps to as little as $\\epsilon$ = "
            "{part1.convergence.gauss_newton_smallest_eps:g}. Without the second-order "
            "dynamics terms, their quadratic model predicts the reduction poorly here. At the "
            "steps they took, the cost fell by only "
            "{part1.convergence.gauss_newton_model_share.0:.0pct} to "
            "{part1.convergence.gauss_newton_model_share.1:.0pct} of what the model expected, "
            f"and none of the longer steps they tried lowered it by more than "
            f"{tex(Options().accept_ratio)} of the model's expectation.")


def share_text(share: float) -> str:
    """A gain group's end share as `share_field`'s template prints it."""
    return f"{100 * share:.2g}%" if 0 < share < 0.01 else f"{share:.0%}"


def share_field(key: str, share) -> str:
    """The template of a gain group's end share (`key`: its entry in the summary): whole
    percent, or two significant digits below 1%, so that a small share does not print 0%."""
    if share is not None and 0 < share < 0.01:
        return f"{{{key}.end_percent:.2g}}%"
    return f"{{{key}.end_share:.0%}}"


AT_PEAK, NEAR_ZERO = 0.995, 0.01   # a gain group's end share said "at its peak", "near zero"


def gain_ends(gains: dict, integrator: str = "euler", Qf=None) -> str:
    """Where each pair of gain groups ends against its peak, in words: "the gains on
    velocity and body rates are at 100% of their peaks, those on position and Euler angles
    at 0% and 3%" (a pair at one share said once), and why the position's is zero where it
    is on explicit Euler steps."""
    def pair(a, b):
        x, y = gains[a]["end_share"], gains[b]["end_share"]
        ka, kb = (share_field(f"part1.gains.{g}", v) for g, v in ((a, x), (b, y)))
        same = None not in (x, y) and share_text(x) == share_text(y)
        return ka if same else f"{ka} and {kb}"
    def share(g):
        return gains[g]["end_share"]
    said = ("the gains on velocity and body rates are at their peaks"
            if None not in (share("velocity"), share("body_rates"))
            and min(share("velocity"), share("body_rates")) >= AT_PEAK else
            f"the gains on velocity and body rates are at {pair('velocity', 'body_rates')} of "
            f"their peaks") + (
        ", and those on position and Euler angles near zero ([#tab:gains])"
        if None not in (share("position"), share("euler_angles"))
        and max(share("position"), share("euler_angles")) < NEAR_ZERO else
        f", and those on position and Euler angles at {pair('position', 'euler_angles')}")
    if integrator == "euler" and gains["position"]["end_share"] == 0:
        said += (". An explicit Euler step moves the position by the velocity of the step "
                 "before. So the last thrust reaches the final state only through the velocity "
                 "and the rates, and its gain on the position is zero")
        angles = gains["euler_angles"]["end_share"]
        if Qf is not None and angles is not None and angles < 0.01 \
                and len(set(Qf[3:6])) == 1:
            said += (". The last thrust moves the final velocity along the thrust direction "
                     "$R e_3$. The angles only turn $R e_3$, at right angles to itself. With "
                     "equal weights on the three velocities in $W_N$, that turn does not "
                     "change the terminal cost to first order. What is left of the gain on "
                     "the angles is the small second-order term $V'_x \\cdot f_{ux}$ of "
                     "[#quu]")
    return said


ROTATION_WORDS = {"transposed": "the sheet's matrix transposed, its typo fixed",
                  "printed": "the sheet's matrix as printed"}


def tables(key: str, config: Config):
    """Part 1's problem and what the solver did; the model and the method in words."""
    from .method import INTEGRATION_WORDS
    p = f"{key}.problem"
    m = config.model
    return [
        Table("The problem of part 1", ["quantity", "value"], [
            ["horizon", f"N = {{{p}.N}} steps of $\\Delta t$ = {{{p}.dt}} s, $t_f$ = "
                        f"{{{p}.tf_s}} s"],
            ["start, goal (m)", f"({{{p}.x0}}) to ({{{p}.goal}}), at rest"],
            ["$W_u$ (diagonal)", f"{{{p}.R}}"],
            ["$W_x$ (diagonal)", f"{{{p}.Q}}"],
            ["$W_N$ (diagonal)", f"{{{p}.Qf}}"],
            ["model", f"{INTEGRATION_WORDS[m.integrator]}; rotation: "
                      f"{ROTATION_WORDS[m.rotation]}"]]),
        Table("What the solver did", ["quantity", "value"], [
            ["method", METHOD_NAMES[config.part1.method]],
            ["iterations", f"{{{key}.iterations}} ({{{key}.stop}})"],
            ["cost J", f"{{{key}.cost:.6g}}"],
            ["solve time", f"{{{key}.solve_time_s:.3f}} s"],
            ["final position error", f"{{{key}.final_position_error_m:.3length}}"],
            ["final speed", f"{{{key}.final_speed_mps:.3length}}/s"]], label=f"{key}_result"),
    ]


def figures(config, prob, res, s: Part1Summary):
    t, X, U = prob.t, res.X, res.U
    return [
        plots.states(t, {"plan": X}, "Part 1: the twelve states of the DDP plan",
                     "part1_states",
                     "The states of the plan against time, the three components of each "
                     "group by line style."),
        plots.thrusts(t, {"plan": U}, prob.params.hover_thrust, "Part 1: rotor thrusts",
                      "part1_thrusts", "The four rotor thrusts of the plan (colors and line "
                      "styles) against time; the thin gray line is the hover thrust $m g / 4$."),
        plots.paths({"plan": X}, prob.x0, prob.goal, "Part 1: the path",
                    "part1_path3d", f"The plan's position from the start (circle) to the "
                    f"goal (star) in {t[-1]:.2f} s: in 3D, from the top and from the side."),
        plots.convergence({"plan": res}, "Part 1: convergence", "part1_convergence",
                          "Per iteration: the cost above the final cost $J^*$ and the "
                          "accepted step size $\\epsilon$; circles are full DDP passes, "
                          "crosses Gauss-Newton passes."),
        plots.gains(t[:-1], res.K, "Part 1: the DDP feedback gains", "part1_gains",
                    "The size of the plan's feedback gains $K_t$ against time, over the "
                    f"flight (left) and its last {plots.GAINS_ZOOM_S:g} s (right): the norm "
                    "of the columns acting on each group of states (position, velocity, "
                    "Euler angles, body rates); each group's marker sits on its last step, "
                    "where that is not zero."),
    ]
