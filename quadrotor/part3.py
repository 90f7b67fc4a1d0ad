"""Part 3: obstacle avoidance with discrete barrier states around the sheet's three spheres.

h1 = (x - 2.2)^2 + (y - 2.2)^2 + (z - 1)^2 - 1   (the sheet's "q_y" is y)
h2 = x^2 + (y + 0.2)^2 + z^2 - 1
h3 = (x - 3)^2 + y^2 + (z - 0.5)^2 - 1

Same start, goal, horizon and dt as part 1; cost: part 1's plus alpha ||w||^2.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from appkit.fields import as_dict
from appkit.results import PartResult, omit_if_none
from core_ddp import (
    Ball,
    BarrierDynamics,
    Result,
    barrier_problem,
    check_memory,
    solve,
    solve_constrained,
)
from core_ddp.backward import backward_pass
from core_ddp.barrier import BARRIERS, COMBINES
from core_ddp.options import ALOptions, Options
from core_ddp.rollout import rollout
from core_ddp.solver import _Mu, expand, in_words

from . import animation, mpc, plots
from .config import Config
from .part1 import Part1Result, Problem, build, endpoints, final_errors, missed

SPHERES = (((2.2, 2.2, 1.0), 1.0, "h1"), ((0.0, -0.2, 0.0), 1.0, "h2"),
           ((3.0, 0.0, 0.5), 1.0, "h3"))


def safety_functions():
    return [Ball(c, r, (0, 1, 2), 12, name) for c, r, name in SPHERES]


def clearance(X) -> list:
    """The smallest distance (m) from the positions of X [T, >=3] to each sphere's surface,
    ||p - c_i|| - r_i (negative: inside)."""
    return [float((np.linalg.norm(X[:, :3] - np.asarray(c), axis=1) - r).min())
            for c, r, _ in SPHERES]


def overshoot(X, t, goal) -> dict | None:
    """Where the path X [T, >=3] rises in y above the goal's by more than 5 cm: its
    highest y ("y_m") and when ("at_s"), with each sphere's time of closest approach
    ("closest_s"), and the sphere nearest the path there ("nearest", 0-based); None where
    it does not."""
    k = int(np.argmax(X[:, 1]))
    if X[k, 1] <= goal[1] + 0.05:
        return None
    closest = [float(t[np.argmin(np.linalg.norm(X[:, :3] - np.asarray(c), axis=1))])
               for c, _, _ in SPHERES]
    there = [float(np.linalg.norm(X[k, :3] - np.asarray(c)) - r) for c, r, _ in SPHERES]
    return {"y_m": float(X[k, 1]), "at_s": float(t[k]), "closest_s": closest,
            "nearest": int(np.argmin(there))}


def segment_clearance(X) -> list:
    """The smallest distance (m) from the straight segments between consecutive positions
    of X [T, >=3] to each sphere's surface: the path between its time steps, to first
    order (a segment can pass closer to a center than both its ends)."""
    P = X[:, :3]
    a, d = P[:-1], np.diff(P, axis=0)                                   # [T-1, 3] each
    out = []
    for c, r, _ in SPHERES:
        w = np.asarray(c) - a
        s = np.clip(np.einsum("ti,ti->t", w, d) / np.maximum(np.einsum("ti,ti->t", d, d),
                                                              1e-300), 0.0, 1.0)
        out.append(float((np.linalg.norm(w - s[:, None] * d, axis=1) - r).min()))
    return out


def min_h(X) -> list:
    """Minimum of h1, h2, h3 over the positions of X [T, >=3]."""
    return [float(s.h(X[:, :12] if X.shape[1] >= 12 else X).min()) for s in safety_functions()]


@dataclass
class BarrierSolve:
    """One solve of the barrier-state problem."""

    dynamics: BarrierDynamics     # the quadrotor augmented with its barrier states
    result: Result                # X [N+1, 12 + q] (states, then barrier states w), U, K, k
    solve_time_s: float           # of both solves when it was repeated
    regularization: str           # the one that gave `result`
    note: str = ""                # why it was repeated, if it was
    cost: object = None           # the problem's cost (part 1's lifted, plus the barrier states')
    z0: np.ndarray = None         # its initial state (x0 with its barrier states)


class Unguarded(BarrierDynamics):
    """The barrier states without their guard: B(h) evaluated inside the spheres too (finite
    for B = 1/h, away from h = 0), so that the line search rejects no rollout for entering
    a sphere. Part 3's ablation of the rejection (`unguarded`), stepped in numpy."""

    def _beta(self, X):
        with np.errstate(all="ignore"):
            return self.B(self._combined(self._h(X)))

    def step(self, z, u, t: int = 0):
        y = self.base.step(z[: self.nx], u, t)
        return np.concatenate([y, self._beta(y[None])[0] - self.beta_eq])

    def compiled_step(self):
        return None                          # the compiled step has the guard


def solve_barrier(config: Config, prob: Problem, combine=None, verbose=False,
                  barrier=None, callback=None, guarded=True) -> BarrierSolve:
    """Solve the barrier-state problem with part 3's settings (`combine` and `barrier`
    overriding its own); callback: the solver's, each iteration; guarded: False for the
    `Unguarded` barrier states.

    A solve that stops at mu_max (Q_uu not positive definite up to mu_max) is
    repeated once with the other regularization kind.
    """
    c = config.part3
    combine, barrier = combine or c.combine, barrier or c.barrier
    g, cost, z0 = barrier_problem(prob.dynamics, prob.cost, safety_functions(), prob.x0,
                                  prob.goal, c.alpha, barrier=barrier, combine=combine)
    if not guarded:
        g = Unguarded(prob.dynamics, safety_functions(), prob.goal, barrier, combine)
    regularization = c.regularization
    res = solve(g, cost, z0, prob.U0, method=c.method, regularization=regularization,
                max_iter=c.max_iter, verbose=verbose, callback=callback)
    elapsed, note = res.timings["total"], ""
    if res.reason.startswith("mu_max"):
        regularization = "state" if regularization == "control" else "control"
        note = (f"part 3 ({barrier}, {combine}): {res.reason}; repeating with "
                f"{regularization} regularization")
        res = solve(g, cost, z0, prob.U0, method=c.method, regularization=regularization,
                    max_iter=c.max_iter, verbose=verbose, callback=callback)
        elapsed += res.timings["total"]
    return BarrierSolve(g, res, elapsed, regularization, note, cost, z0)


@dataclass
class Variant:
    """One barrier function and way of combining the spheres, solved for the comparison."""

    barrier: str
    combine: str
    cost: float                  # with the barrier-state cost
    part1_cost: float            # part 1's cost of the same path
    iterations: int
    converged: bool
    reason: str
    solve_time_s: float
    regularization: str
    min_h: list
    final_position_error_m: float
    repeated: bool = False       # first stopped at mu_max, solved again (`solve_barrier`)


@dataclass
class Part3Summary:
    """summary.json's part3 entry."""

    cost: float
    iterations: int
    converged: bool
    reason: str
    solve_time_s: float
    final_state: list
    final_position_error_m: float
    final_speed_mps: float
    min_h: list
    strictly_safe: bool
    barrier: str
    combine: str
    alpha: float
    method: str
    regularization: str
    barrier_states: int
    part1_min_h: list
    part1_cost: float            # part 1's cost of this path
    part1_plan_cost: float       # part 1's optimum, through the spheres
    spheres: list                # [{"name", "center", "radius"}]
    clearance_m: list = None     # per sphere, the path's smallest distance to its surface
    part1_clearance_m: list = None
    stop: str = ""               # why the solver stopped, in words
    segment_clearance_m: list = None   # per sphere, between the time steps (`segment_clearance`)
    longest_step_m: float = None       # of the path: the longest of those segments
    mu_peak: float = None              # the largest regularization a pass ran at
    mu_rises: list = None              # the iterations (after the first) where mu rose
    mu_zero_from: int | None = None    # the iteration from which mu stays 0 (None: never)
    first_pass: dict = None            # the first backward pass at mu = 0 (`first_pass`)
    rejections: dict = None            # the line search's trials that entered a sphere
    unguarded: dict | None = None      # the solve without the rejection (`unguarded`)
    overshoot: dict = None             # where the path's y passes the goal's (`overshoot`)
    variants: list | None = omit_if_none()
    alphas: list | None = omit_if_none()     # [AlphaRow]: the weight's effect
    routes: list | None = omit_if_none()     # [Route]: barrier states against constraints
    constrained_options: dict | None = omit_if_none()   # the constrained solves' AL schedule


@dataclass
class Part3MPCSummary(mpc.MPCSummary):
    """summary.json's part3_mpc entry: recursive MPC with barrier states."""

    min_h: list = None
    strictly_safe: bool = None
    clearance_m: list = None


@dataclass
class Route:
    """Part 3 solved one way: the barrier states, or the constrained problem from a start."""

    route: str                   # "barrier states" | "constraints"
    start: str                   # "hover" | "the barrier-state path"
    part1_cost: float            # part 1's cost of the path
    clearance_m: list            # per sphere
    iterations: int              # DDP iterations (summed over the outer iterations)
    outer_iterations: int        # augmented-Lagrangian updates (0 for the barrier states)
    converged: bool
    solve_time_s: float


AL_OPTIONS = ALOptions()     # the constrained solves' outer loop: the solver's defaults
AL_QUOTED = ("rho_init", "rho_factor", "progress", "tol_violation", "max_outer")


def solve_routes(prob: Problem, main: BarrierSolve) -> tuple[list, Result]:
    """The constrained problem h_i(x_k) >= 0 (k = 1..N, no barrier) by the augmented-
    Lagrangian DDP, from hover and from the barrier-state path, beside the barrier-state
    solve: ([Route], the constrained result from hover)."""
    res = main.result
    X = res.X[:, :12]
    rows = [Route("barrier states", "hover", float(prob.cost.total(X, res.U)), clearance(X),
                  res.iterations, 0, res.converged, main.solve_time_s)]
    first = None
    for start, U0 in (("hover", prob.U0), ("the barrier-state path", res.U)):
        r = solve_constrained(prob.dynamics, prob.cost, prob.x0, U0,
                              state_constraints=safety_functions(), al=AL_OPTIONS)
        first = first or r
        touching = [0.0 if abs(v) < 1e-6 else v for v in clearance(r.X)]   # to tolerance
        rows.append(Route("constraints", start, float(r.cost), touching, r.iterations,
                          r.info["constraints"]["outer_iterations"], r.converged,
                          r.timings["total"]))
    return rows, first


@dataclass
class AlphaRow:
    """The main barrier solved with another weight alpha."""

    alpha: float
    part1_cost: float
    clearance_m: float           # the smallest over the spheres
    iterations: int
    converged: bool
    solve_time_s: float
    failed_passes: int = None    # of the solve that gave the path (`extra_work`)
    rejected_steps: int = None


def extra_work(log, regularization: str) -> tuple[int, int]:
    """The work of a solve that its iteration count leaves out, replayed from its log with the
    solver's mu schedule: (backward passes that failed, line-search step sizes rejected).
    Each record's mu is that of its pass that succeeded; every rise of mu below it is one
    failed pass. An accepted step at eps_j follows j rejected ones; a rejected iteration
    tried them all."""
    opts = Options(regularization=regularization)
    mu, failed, rejected = _Mu(opts), 0, 0
    for r in log:
        while float(mu) < r.mu:
            mu.increase(0)
            failed += 1
        if r.accepted:
            rejected += opts.eps.index(r.eps)
            mu.decrease(0)
        else:
            rejected += len(opts.eps)
            mu.increase(0)
    return failed, rejected


def check(config: Config):
    """Everything of part 3 that can be refused before any work: the start and the goal
    strictly outside the spheres (naming part1.x0 / part1.goal), the memory."""
    x0, goal = endpoints(config)
    for name, x in (("part1.x0", x0), ("part1.goal", goal)):
        for s in safety_functions():
            h = float(s.h(x[None])[0])
            if h <= 0:
                raise ValueError(f"{name} ({x[0]:g}, {x[1]:g}, {x[2]:g}) is inside sphere "
                                 f"{s.name} ({s.name} = {h:.4g}); part 3 needs it strictly "
                                 f"outside every sphere")
    q = len(SPHERES) if config.part3.combine == "each" else 1
    check_memory(config.part1.N, 12 + q, 4, "part1.N")


def run(config: Config, part1: Part1Result, verbose=False, progress=True) -> PartResult:
    """Part 3; with `compare`, every other barrier function and combination too; with
    `mpc`, recursive MPC with barrier states on part 2's disturbed plant."""
    c = config.part3
    prob = build(config)
    main = solve_barrier(config, prob, verbose=verbose)
    g, res = main.dynamics, main.result
    X = res.X[:, :12]
    err = final_errors(X, prob.goal)
    s = Part3Summary(res.cost, res.iterations, res.converged, res.reason, main.solve_time_s,
                     X[-1].tolist(), err.final_position_error_m, err.final_speed_mps,
                     res.info["min_h"], bool(min(res.info["min_h"]) > 0), c.barrier, c.combine,
                     c.alpha, c.method, main.regularization, g.q, min_h(part1.plan.X),
                     float(prob.cost.total(X, res.U)), float(part1.plan.cost),
                     [{"name": n, "center": list(cc), "radius": r} for cc, r, n in SPHERES],
                     clearance(X), clearance(part1.plan.X), in_words(res.reason),
                     segment_clearance_m=segment_clearance(X),
                     longest_step_m=float(np.linalg.norm(np.diff(X[:, :3], axis=0), axis=1).max()),
                     **regularization_trace(res.log), rejections=rejections(res.log),
                     unguarded=unguarded(config, prob),
                     first_pass=first_pass(g, main.cost, main.z0, prob.U0, main.regularization,
                                           res.log[0] if res.log else None, res.costs[0]),
                     overshoot=overshoot(X, prob.t, prob.goal))
    notes = [main.note]
    solved = {variant_key(c.barrier, c.combine): res}
    if c.compare:
        s.variants = []
        for barrier in BARRIERS:
            for combine in COMBINES:
                key = variant_key(barrier, combine)
                b = main if key in solved else solve_barrier(config, prob, combine=combine,
                                                             barrier=barrier)
                if key not in solved:
                    notes.append(b.note)
                solved[key] = b.result
                s.variants.append(_variant(b, barrier, combine, prob))
    if c.alphas:
        s.alphas = []
        for a in c.alphas:
            b = main if a == c.alpha else solve_barrier(replace(config, part3=replace(c, alpha=a)),
                                                        prob)
            Xa = b.result.X[:, :12]
            s.alphas.append(AlphaRow(a, float(prob.cost.total(Xa, b.result.U)), min(clearance(Xa)),
                                     b.result.iterations, b.result.converged, b.solve_time_s,
                                     *extra_work(b.result.log, b.regularization)))
    summaries = {"part3": s}
    arrays = {"trajectory_part3.npz": dict(t=prob.t, X=X, W=res.X[:, 12:], U=res.U)}
    constrained = None
    if c.constrained:
        s.routes, constrained = solve_routes(prob, main)
        s.constrained_options = {k: getattr(AL_OPTIONS, k) for k in AL_QUOTED}
        arrays["trajectory_part3_constrained.npz"] = dict(t=prob.t, X=constrained.X,
                                                           U=constrained.U)
    out = [n for n in notes if n] + lines(s)
    errors_routes = [f"part 3's constrained route from {r.start} did not converge"
                     for r in s.routes or [] if not r.converged]
    errors = missed("part 3", config, s.converged, s.stop, s.final_position_error_m,
                    s.final_speed_mps)
    errors += errors_routes
    if not s.strictly_safe:
        errors.append(f"part 3's path enters a sphere (clearances "
                      f"{[round(v, 3) for v in s.clearance_m]} m)")
    mpc_run = failure = None
    if c.mpc:
        m = mpc.run_mpc(config, prob, res, progress, augment=augmenter(config, prob.goal),
                        alpha=c.alpha)
        base = m.summary(config, prob.goal, res.U.shape[0])
        h = min_h(m.X)
        sm = Part3MPCSummary(**{f: getattr(base, f) for f in base.__dataclass_fields__},
                             min_h=h, strictly_safe=bool(min(h) > 0), clearance_m=clearance(m.X))
        summaries["part3_mpc"] = sm
        arrays["trajectory_part3_mpc.npz"] = dict(t=prob.t[: m.X.shape[0]], X=m.X, U=m.U)
        out.append(f"part 3 MPC: final error {sm.final_position_error_m * 100:.3f} cm, "
                   f"min h {[round(v, 4) for v in h]}, step time p50 "
                   f"{sm.step_time_ms['p50']:.2f} ms, re-plan failures {sm.replan_failures}")
        mpc_run = m.X
        failure = m.failure(config, "part 3 MPC")
        if sm.diverged_at_s is not None:
            errors.append(f"the MPC of part 3 diverged at {sm.diverged_at_s:.2f} s")
        else:
            errors += missed("the MPC of part 3", config, True, "", sm.final_position_error_m,
                             sm.final_speed_mps)
        if not sm.strictly_safe:
            errors.append(f"the MPC of part 3 enters a sphere (clearances "
                          f"{[round(v, 3) for v in sm.clearance_m]} m)")
    settings = as_dict(config)
    main_key = variant_key(c.barrier, c.combine)
    others = {"plan": part1.plan.X} | ({"part3_mpc": mpc_run} if mpc_run is not None else {})
    return PartResult(
        "part3", "Part 3: obstacle avoidance with barrier states", summaries,
        figures(config, prob, part1.plan, solved, s, mpc_run,
                None if constrained is None else constrained.X), arrays,
        {k: settings[k] for k in ("model", "part1", "part3")}, out, [],
        errors + ([failure] if failure else []), text=TEXT, tables=tables(s, c.mpc),
        references=REFERENCES, answers=answers(s), parameters=PARAMETERS,
        discussion=discussion(s) + (variant_discussion(s.variants) if c.compare else [])
        + (alpha_discussion(s) if s.alphas else []) + (route_discussion(s) if s.routes else [])
        + timing_discussion(s)
        + (mpc_discussion(config) if c.mpc else []),
        videos={"quadrotor_part3.mp4": lambda path: animation.animate(
            path, prob.t, X, main_key, "Part 3: around the spheres with barrier states",
            spheres=SPHERES, others=others, rotation=config.model.rotation,
            params=prob.params)}, position=30, limits=limits(s))


def limits(s) -> list:
    """What part 3's results do not show, for the Conclusion, from its summary."""
    out = ["The spheres are known exactly and stand still. The barrier states hold the path "
           "off them at the time steps. Between the steps, the path is checked only on the "
           "straight segments that join them."]
    same = [i for i, r in enumerate(s.routes or [])
            if r.route == "constraints" and r.start == "the barrier-state path"]
    if same:
        i = same[0]
        touches = min(s.routes[i].clearance_m) <= 1e-6
        dearer = s.routes[0].part1_cost > s.routes[i].part1_cost
        out.append(("The barrier keeps a margin. The barrier-state path costs more than"
                    if dearer else "The barrier-state path costs no more than")
                   + " the constrained optimum on the same side of the spheres."
                   + (" That optimum touches a sphere." if touches else ""))
    return out


def variant_key(barrier: str, combine: str) -> str:
    """The run's key in `plots.RUNS`: "inverse-product", ..."""
    return f"{barrier}-{combine}"


def _variant(b: BarrierSolve, barrier, combine, prob) -> Variant:
    r = b.result
    return Variant(barrier, combine, float(r.cost), float(prob.cost.total(r.X[:, :12], r.U)),
                   r.iterations, r.converged, r.reason, b.solve_time_s, b.regularization,
                   r.info["min_h"], final_errors(r.X[:, :12], prob.goal).final_position_error_m,
                   bool(b.note))


def lines(s: Part3Summary) -> list[str]:
    out = [f"part 3: {s.iterations} iterations, {s.solve_time_s:.3f} s, cost {s.cost:.6g}, "
           f"converged {s.converged} ({s.reason})",
           f"        final position error {s.final_position_error_m * 100:.3f} cm, final speed "
           f"{s.final_speed_mps * 100:.3f} cm/s; min h {[round(v, 4) for v in s.min_h]} "
           f"(part 1: {[round(v, 4) for v in s.part1_min_h]})"]
    for v in s.variants or []:
        if (v.barrier, v.combine) != (s.barrier, s.combine):
            out.append(f"        {v.barrier}, {v.combine}: cost {v.cost:.6g} (part-1 cost "
                       f"{v.part1_cost:.4g}), {v.iterations} iterations, {v.solve_time_s:.3f} "
                       f"s, min h {[round(h, 4) for h in v.min_h]}")
    return out


TEXT = [
    "Part 3 flies part 1's task around the sheet's three spheres. The start, goal, horizon "
    "and step are part 1's. Each sphere has the radius $\\rho_i$ = 1 m, and its safe set is "
    "given by",
    "$$h_i = \\|(x, y, z) - o_i\\|^2 - \\rho_i^2 > 0$$ #spheres",
    "with the centers $o_1$ = (2.2, 2.2, 1), $o_2$ = (0, -0.2, 0) and $o_3$ = (3, 0, 0.5) m. "
    "The sheet writes the second term of $h_1$ as $(q_y - 2.2)^2$. It is read here as "
    "$(y - 2.2)^2$, with $y$ the position's second coordinate, as in $h_2$ and $h_3$. "
    "The avoidance uses discrete barrier states, DBaS [@almubarak2022], as in the sheet's "
    "eqs. 15 to 17. A barrier state $w$ is appended to the state, which gives "
    "$\\zeta_t = (x_t, w_t)$. The barrier state is propagated with the dynamics. The cost of "
    "every step penalizes it, the last step included. A barrier state watches one safety "
    "function $h$. That is the product $h = h_1 h_2 h_3$, or one $h_i$ per state when each "
    "sphere has its own. The sheet writes the barrier of a state as $B_h(x)$. This report "
    "writes it $B(h(x))$, the barrier function $B$ of the safety function's value. The "
    "update and the costs are",
    "$$w_{t+1} = B(h(f(x_t, u_t))) - B(h(x_{g})), \\qquad "
    "\\ell(\\zeta_t, u_t) = c(x_t, u_t) + \\alpha\\,\\|w_t\\|^2, \\qquad "
    "\\ell_N(\\zeta_N) = c_N(x_N) + \\alpha\\,\\|w_N\\|^2$$ #barrierstate",
    "with $\\alpha$ = {part3.alpha}. Here $c$ and $c_N$ are part 1's cost [#cost], and $w$ "
    "is zero at the goal. The barrier function $B$ blows up at a sphere's surface, where "
    "$h \\to 0$. So a DDP step that would enter a sphere meets a rising cost. "
    "The line search also rejects every rollout that enters a sphere, whatever $B$ is. "
    "The barrier state is undefined wherever some $h \\leq 0$, and a rollout through "
    "such a state fails. This holds even for $B = 1/h$ alone, whose value inside a sphere would "
    "be finite. So every state of an accepted path is strictly safe at its time step. "
    "The augmented state $\\zeta_{t+1} = (f(x_t, u_t), w_{t+1})$ is the sheet's augmented "
    "system, and DDP runs on it unchanged.",
    "The sheet gives three barrier functions. They are $B = -\\log h$ (log), $B = 1/h$ "
    "(inverse) and $B = -\\log(h/(h+1))$ (log-ratio). The spheres enter either through one "
    "barrier state on the product of the $h_i$ (product) or through one state per sphere "
    "(each). The main solution uses the {part3.barrier} barrier and the {part3.combine} "
    "combination, with {part3.barrier_states:#barrier state}. It runs full DDP with "
    "{part3.regularization} regularization. Should $\\mu$ reach its limit, the solve "
    "starts again with the other kind of regularization. A clearance is a distance to a "
    "sphere's surface, "
    "$\\|(x, y, z) - o_i\\| - \\rho_i$, in meters.",
]

def answers(s: Part3Summary) -> list:
    """The report's Conclusion row: the sheet's task, what was found."""
    kept = "keeps every sphere clear at its time steps" if min(s.clearance_m) > 0 else \
        "enters a sphere"
    return [("3. Part 1's task around the sheet's three spheres with discrete barrier states",
             f"The barrier-state path {kept}. Its clearances are "
             "({part3.clearance_m:.3f}) m. It ends {part3.final_position_error_m:.3cm} from "
             "the goal after {part3.iterations:#iteration}." + (
                 "" if s.unguarded is None else
                 " The line search's rejection of unsafe rollouts is part of that: without "
                 "it, the same solve " + ("ends on a path through a sphere."
                                          if min(s.unguarded["clearance_m"]) < 0 else
                                          "still ends outside the spheres.")))]


PARAMETERS = [   # Appendix A's rows of part 3
    ["$o_i$, $\\rho_i$", "sphere centers and radius",
     "({part3.spheres.0.center}), ({part3.spheres.1.center}), ({part3.spheres.2.center}); "
     "{part3.spheres.0.radius}", "m"],
    ["$\\alpha$", "weight of the barrier states", "{part3.alpha}", "-"],
    ["$B$", "barrier function, and how the spheres combine",
     "{part3.barrier}, {part3.combine}", "-"],
]


REFERENCES = {
    "almubarak2022": "H. Almubarak, K. Stachowicz, N. Sadegh and E. A. Theodorou. Safety "
                     "embedded differential dynamic programming using discrete barrier "
                     "states. IEEE Robotics and Automation Letters, 2022.",
    "howell2019": "T. A. Howell, B. E. Jackson and Z. Manchester. ALTRO: a fast solver for "
                  "constrained trajectory optimization. IEEE/RSJ International Conference "
                  "on Intelligent Robots and Systems (IROS), 2019.",
}

def first_pass(g, cost, z0, U0, regularization: str, first, cost0: float) -> dict:
    """The first backward pass along the initial guess at mu = 0, full DDP and Gauss-Newton
    (without the second-order term sum_i V'_x,i d2 f_i), and the full pass at the mu of
    the first iteration (`first`, its IterationRecord; cost0 the guess's cost):
    {"steps", "full_fails_at" (the step whose Q_uu fails lambda_min > xi, counted back
    from the end; None: none fails), "gauss_newton_ok", "step_max" (the largest |k_t,i|
    at that mu, N), "mu_over_quu" (mu over the largest eigenvalue of the unregularized
    Q_uu there; None where mu = 0 or the pass fails), "q_u_max" (the largest |Q_u| of
    that pass, Q_u = -Q^mu_uu k, per N), "q_u_at" (its t), "q_u_collective" (the share
    of that Q_u along the rotors' sum (1, 1, 1, 1) / 2: the rest is in their
    differences, which tilt the body), "q_u_model" (sum_t |Q_u|^2 / mu, what k ~ -Q_u / mu
    makes of the expected reduction), "cost_before", "cost_after", "expected" and
    "actual" (the first iteration's reductions)}."""
    mu = first.mu if first is not None else 0.0
    X, U, _ = rollout(g, z0, U0)
    exp = expand(g, cost, X, U, "ddp")
    opts = Options(regularization=regularization)
    full, gn, at_mu = (backward_pass(exp, m, opts, second, None, U, np.zeros_like(U))
                       for m, second in ((0.0, True), (0.0, False), (mu, True)))
    top = None
    if at_mu.ok and mu > 0 and regularization == "control":
        Q_uu = at_mu.Q_uu - mu * np.eye(U.shape[1])           # eq. 12 undone
        top = float(mu / np.linalg.eigvalsh(Q_uu)[:, -1].max())
    Q_u = -np.einsum("tij,tj->ti", at_mu.Q_uu, at_mu.k)                # eq. 10 undone
    size = np.linalg.norm(Q_u, axis=1)
    t = int(size.argmax())
    collective = abs(Q_u[t].sum()) / np.sqrt(U.shape[1]) / max(size[t], 1e-300)
    out = {"steps": len(U), "full_fails_at": None if full.ok else int(full.failed_at),
           "gauss_newton_ok": bool(gn.ok), "step_max": float(np.abs(at_mu.k).max()),
           "mu_over_quu": top, "cost_before": float(cost0), "q_u_max": float(size[t]),
           "q_u_at": t, "q_u_collective": float(collective),
           "q_u_model": float((size ** 2).sum() / mu) if mu > 0 else None}
    if first is not None:
        out.update(cost_after=float(first.cost), expected=float(first.expected),
                   actual=float(first.actual),
                   model_gap=abs(float(first.actual) / float(first.expected) - 1.0)
                   if first.expected else None)
    return out


REGULARIZATION_WORDS = {"control": "the control regularization of the sheet's eq. 20",
                        "state": "the state regularization of the sheet's eqs. 21 and 22"}


def convergence_caption(shown: dict, regularization: dict = None) -> str:
    """The convergence figure's caption, saying which passes it has and, where its solves
    ran with different kinds ({key: "control" | "state"}), which mu each panel's line is
    (the figure adds what its panels draw)."""
    kinds = ("circles are full DDP passes, crosses Gauss-Newton passes" if any(
        r.gauss_newton for res in shown.values() for r in res.log) else
        "every pass is a full DDP pass (circles)")
    said = ("Per iteration: each solve's cost above its own final cost $J^*$ and the "
            f"accepted step size; {kinds}.")
    regularization = {k: v for k, v in (regularization or {}).items() if k in shown}
    if len(set(regularization.values())) > 1:
        said += " The solves' $\\mu$ are of two kinds." + "".join(
            f" {REGULARIZATION_WORDS[v][0].upper()}{REGULARIZATION_WORDS[v][1:]} is used for "
            f"{'; '.join(plots.label(k) for k, w in regularization.items() if w == v)}."
            for v in dict.fromkeys(regularization.values()))
    return said


def regularization_trace(log) -> dict:
    """Of a solve's log: the largest mu a pass ran at, the iterations after the first where
    mu rose (a pass failed below it), and the iteration from which it stays 0."""
    mu = [r.mu for r in log]
    zero = next((i for i in range(len(mu)) if not any(mu[i:])), None)
    return {"mu_peak": float(max(mu, default=0.0)),
            "mu_rises": [log[i].iteration for i in range(1, len(mu)) if mu[i] > mu[i - 1]],
            "mu_zero_from": None if zero is None else log[zero].iteration}


def rejections(log, eps=Options().eps) -> dict:
    """Of a solve's log: the step sizes its line searches tried (an accepted iteration
    tries eps[0], eps[1], ... down to the one it took, a rejected one all of eps), the
    trials whose rollout entered a sphere (not finite: a barrier state outside the safe
    set), the iterations they were in, and whether each of those iterations then
    accepted a shorter step."""
    tried = sum(eps.index(r.eps) + 1 if r.accepted else len(eps) for r in log)
    hit = [r for r in log if r.non_finite]
    return {"trials": tried, "unsafe": sum(r.non_finite for r in log),
            "iterations": [r.iteration for r in hit],
            "recovered": all(r.accepted for r in hit)}


def unguarded(config: Config, prob: Problem) -> dict:
    """The main solve again with `Unguarded` barrier states (only where B = 1/h, finite
    inside a sphere), repeated as `solve_barrier` repeats it: how its last solve stops, its
    path's clearances (m, per sphere), whether the first solve stopped at mu_max and the
    last ran with the other regularization, and the first iterate of the first solve, if
    any, whose path passes through a sphere, with how deep it goes (m)."""
    if config.part3.barrier != "inverse":
        return None
    seen = []                            # (iteration, the path's smallest clearance)
    b = solve_barrier(config, prob, guarded=False, callback=lambda info: seen.append(
        (info.record.iteration, min(clearance(info.X[:, :12])))))
    first = seen[: next((i for i in range(1, len(seen)) if seen[i][0] == 1), len(seen))]
    inside = [(it, d) for it, d in first if d < 0]
    return {"iterations": b.result.iterations, "converged": b.result.converged,
            "stop": in_words(b.result.reason), "regularization": b.regularization,
            "repeated": b.regularization != config.part3.regularization,
            "clearance_m": clearance(b.result.X[:, :12]),
            "first_inside": inside[0][0] if inside else None,
            "first_inside_depth_m": -inside[0][1] if inside else None}


def rejection_sentence(s: Part3Summary) -> str:
    """What the line search's rejections did in the main solve (`rejections`)."""
    r = s.rejections
    if not r["unsafe"]:
        return (" Over the solve, the line search tried {part3.rejections.trials} step sizes, "
                "and no rollout of them entered a sphere. The barrier state's cost alone kept "
                "every trial step out, and the rejection never acted.")
    return (" Over the solve, the line search tried {part3.rejections.trials} step sizes. "
            "{part3.rejections.unsafe} of those rollouts entered a sphere and were rejected, "
            "in iterations {part3.rejections.iterations}." + (
                " Each of those iterations then took a shorter step that stays outside."
                if r["recovered"] else "") +
            " So the barrier state's cost alone does not keep every trial step out of the "
            "spheres. It is the rejection that makes every accepted path strictly safe."
            + unguarded_sentence(s.unguarded))


def unguarded_sentence(u: dict | None) -> str:
    """What the solve does without the rejection (`unguarded`)."""
    if u is None:
        return ""
    if u["first_inside"] is None:
        return (" An ablation solves it again with $B = 1/h$ evaluated inside the spheres "
                "too, so that no rollout is rejected. No iterate enters a sphere: the barrier "
                "state alone keeps this solve safe. It ends after "
                "{part3.unguarded.iterations:#iteration}, because {part3.unguarded.stop}.")
    return (" An ablation solves it again with $B = 1/h$ evaluated inside the spheres too, "
            "so that no rollout is rejected. Its iteration {part3.unguarded.first_inside} "
            "steps into a sphere: its path comes "
            "{part3.unguarded.first_inside_depth_m:.3length} inside the surface. The barrier "
            "state's cost is large only near the surface, where $h$ is near 0. Inside, away "
            "from it, $1/h$ is finite again, and one step can carry the whole path across the "
            "surface, without any iterate near it."
            + (" That solve stops at $\\mu_{max}$. Solved once more with {part3.unguarded."
               "regularization} regularization, as the main solve would be, it" if u["repeated"]
               else " The solve") + " ends after {part3.unguarded.iterations:#iteration}, "
            "because {part3.unguarded.stop}, "
            + ("on a path outside the spheres." if min(u["clearance_m"]) > 0 else
               "on a path that passes through a sphere: its clearances are "
               "({part3.unguarded.clearance_m:.3f}) m."))


def discussion(s: Part3Summary) -> list:
    """The first paragraphs, worded from the data: whether the paths enter a sphere, and
    how much closer the path comes between its time steps than at them."""
    enters = "passes through the spheres" if min(s.part1_clearance_m) < 0 else \
        "stays outside the spheres"
    kept = "keeps every clearance positive" if min(s.clearance_m) > 0 else \
        "does not keep every clearance positive"
    closer = max(a - b for a, b in zip(s.clearance_m, s.segment_clearance_m))
    between = f"at most {closer * 1000:.1f} mm closer than at the steps"
    return [
        f"The part-1 path {enters}, as [#tab:spheres] shows. The barrier-state path {kept}. "
        "It still ends {part3.final_position_error_m:.3cm} from the goal. The solve takes "
        "{part3.iterations:#iteration} and {part3.solve_time_s:.2f} s. It stops because "
        "{part3.stop}. [#fig:part3_convergence] shows each iteration. [#fig:part3_states] "
        "and [#fig:part3_thrusts] show the path's states and thrusts." + overshoot_sentence(s)
        + " Safety costs little. By part 1's cost, the safe path costs {part3.part1_cost:.4f}, "
        "against {part3.part1_plan_cost:.4f} for the optimum that ignores the spheres.",
        "[#fig:part3_safety] draws each path's clearance to each sphere against time. "
        "[#fig:part3_barrier_states] draws the barrier states. The barrier states see the "
        "path only at its time steps. To first order, the path between two consecutive steps "
        "is the straight segment that joins them. The longest segment is "
        "{part3.longest_step_m:.2cm}. "
        + ("On the segments, the clearances are the same as at the steps, to the millimeter."
           if closer < 5e-4 else
           f"On the segments, the clearances are ({{part3.segment_clearance_m:.3f}}) m. "
           f"That is {between}.") + rejection_sentence(s),
        regularization_sentence(s),
    ]


def overshoot_sentence(s: Part3Summary) -> str:
    """The path's rise in y above the goal's, tied to the sphere nearest the path then
    (where that is within 0.5 s of its closest approach to it), from `overshoot`."""
    o = s.overshoot
    if not o:
        return ""
    near = o["nearest"]
    if abs(o["closest_s"][near] - o["at_s"]) > 0.5:
        return ""
    return (" Its y rises to {part3.overshoot.y_m:.2f} m at {part3.overshoot.at_s:.2f} s, "
            "above the goal's. This happens as it goes around $h_" + str(near + 1) + "$, "
            "to which it comes closest at {part3.overshoot.closest_s." + str(near) + ":.2f} "
            "s. Then it comes back down to the goal.")


def regularization_sentence(s: Part3Summary) -> str:
    """How the regularization ran, from `regularization_trace`."""
    rises = s.mu_rises or []
    again = "It never rises again." if not rises else (
        f"It rises again in iteration{'s' if len(rises) > 1 else ''} "
        f"{', '.join(map(str, rises[:-1]))}{' and ' if len(rises) > 1 else ''}{rises[-1]}, "
        "because a pass failed below it there.")
    zero = ("It is zero from iteration {part3.mu_zero_from} of {part3.iterations} on."
            if s.mu_zero_from is not None else "It never returns to zero.")
    p = s.first_pass or {}
    cause = ("" if p.get("full_fails_at") is None or not p.get("gauss_newton_ok") else
             " Without regularization, the full pass along the hover guess finds $Q_{uu}$ "
             "not positive definite at step {part3.first_pass.full_fails_at} of "
             "{part3.first_pass.steps}. A Gauss-Newton pass along the same guess goes "
             "through. So it is the second-order term $\\Sigma_i V'_{x,i} \\nabla^2 f_i$ of the "
             "full pass that needs the regularization.")
    return ("The regularization does its work at the start, as the lower panel of "
            "[#fig:part3_convergence] shows. In the first iteration, the backward passes find "
            "no positive-definite $Q^\\mu_{uu}$ until $\\mu$ reaches {part3.mu_peak:.2g}. From "
            f"there, $\\mu$ decays by the schedule's factor. {again} {zero}{cause}"
            f"{first_step_sentence(p)}")


def first_step_sentence(p: dict) -> str:
    """Why the first iteration lowers J at a mu that large: from `first_pass`'s "step_max",
    "mu_over_quu", "gradient_*" and the first iteration's costs."""
    if p.get("mu_over_quu") is None or p.get("expected") is None or p["mu_over_quu"] < 10:
        return ""
    near = abs(p["actual"] / p["expected"] - 1) <= 0.1
    model = (" The quadratic model [#expected] predicted that fall to within "
             "{part3.first_pass.model_gap:.2pct}." if near else " The quadratic model "
             "[#expected] predicted a fall of {part3.first_pass.expected:.3g}.")
    return (" The first iteration's $\\mu$ is {part3.first_pass.mu_over_quu:.0f} times the "
            "largest eigenvalue of $Q_{uu}$ along the guess. So the first step moves the "
            "thrusts little: none by more than {part3.first_pass.step_max:.2g} N. Still, $J$ "
            "falls from {part3.first_pass.cost_before:.2g} to "
            "{part3.first_pass.cost_after:.2g}." + model + " The thrusts move little, but $J$ "
            "is steep in them. At this $\\mu$, [#gains] and [#regularization] make the step "
            "$k_t \\approx -Q_u / \\mu$, and [#expected] then predicts a fall of about "
            "$\\Sigma_t \\|Q_u\\|^2 / \\mu$. That sum is "
            "{part3.first_pass.q_u_model:.2g}. $Q_u$ is largest at step "
            "{part3.first_pass.q_u_at}, with a norm of {part3.first_pass.q_u_max:.2g} per N."
            + (" Almost all of $Q_u$ is in the differences between the rotors. Their sum "
               "carries only {part3.first_pass.q_u_collective:.2%} of it at that step. The "
               "differences tilt the quadrotor. A tilt carries through the velocity into the "
               "position for the rest of the flight." if p["q_u_collective"] <= 0.1 else ""))


VARIANT_DISCUSSION = [
    "The barrier functions differ far from the spheres, as [#tab:variants] and "
    "[#fig:part3_barriers] show. $1/h$ and $-\\log(h/(h+1))$ tend to 0 as $h$ grows. So "
    "away from the spheres, their barrier states level off at $-B(h(x_g))$. That floor is "
    "small where $h(x_g)$ is large, as on the product. On the product, the two barriers give "
    "nearly the same path and nearly the same part-1 cost. $-\\log h$ has no such floor. Its state "
    "is $\\log(h(x_g)/h(x_t))$, which is zero only where $h$ equals its value at the goal. That "
    "state grows both towards the spheres and away from them. So the path is pulled to keep "
    "$h$ near its value at the goal all alongLOG_COST. One state per sphere keeps each "
    "sphere's $h$ near its goal value separately.EACH",
]


def variant_discussion(variants: list) -> list:
    """VARIANT_DISCUSSION with what the variants' part-1 costs show: the log barrier's far
    above the others' (tenfold), and one state per sphere above one on the product."""
    cost = {(v.barrier, v.combine): v.part1_cost for v in variants if v.converged}
    log = [c for (b, _), c in cost.items() if b == "log"]
    rest = [c for (b, _), c in cost.items() if b != "log"]
    far = bool(log and rest) and min(log) > 10 * max(rest)
    kinds = sorted({b for b, _ in cost if (b, "each") in cost and (b, "product") in cost})
    more = [b for b in kinds if cost[(b, "each")] > cost[(b, "product")]]
    each = (" With every barrier function, that costs more by part 1's cost than one state "
            "on the product." if kinds and more == kinds else
            " With " + " and ".join(more) + ", that costs more by part 1's cost than one state "
            "on the product." if more else "")
    return [t.replace("LOG_COST", ", and part 1's cost of its path is far higher" if far
                      else "").replace("EACH", each) for t in VARIANT_DISCUSSION]

def mpc_discussion(config: Config) -> list:
    """The recursive MPC with barrier states: its setup (part 2's, `config.part2`) and its
    results, quoted."""
    c = config.part2
    return [
        "Part 3's path is then flown by part 2's recursive MPC, on the same disturbed plant, "
        f"with its window of H = {c.horizon} steps, "
        f"{c.iterations} DDP {'iteration' if c.iterations == 1 else 'iterations'} per "
        "re-plan and its disturbance estimate. Its windows aim at the barrier-state path "
        "instead of the part-1 plan, and carry the barrier states: each window's barrier "
        "state starts from the measured state. A measured state inside a sphere, which the "
        "noise could give, has no barrier state. Its re-plan then fails and keeps the "
        "previous policy. The path stays clear of the spheres ([#tab:spheres]) and ends "
        "{part3_mpc.final_position_error_m:.3cm} from the goal, with "
        "{part3_mpc.replan_failures:#failed re-plan|failed re-plans|no failed re-plan}. Its "
        "re-plans take {part3_mpc.step_time_ms.p50:.2f} ms at the median, and "
        "{part3_mpc.step_time_ms.max:.2f} ms at most."]


def alpha_discussion(s: Part3Summary) -> list:
    """The weight's effect, quoted from the rows of the alpha comparison."""
    rows = s.alphas
    lo, hi = min(rows, key=lambda r: r.alpha), max(rows, key=lambda r: r.alpha)
    trend = ("keeps the path further from the spheres at a higher part-1 cost"
             if hi.clearance_m > lo.clearance_m and hi.part1_cost > lo.part1_cost else
             "changes the path little" if abs(hi.part1_cost - lo.part1_cost)
             < 0.01 * lo.part1_cost else "moves the path")
    i, j = rows.index(lo), rows.index(hi)

    def q(k, field):
        return f"{{part3.alphas.{k}.{field}}}"
    return [f"The barrier weight trades clearance against cost. [#tab:alphas] solves the "
            f"main barrier with $\\alpha$ from {q(i, 'alpha:g')} to {q(j, 'alpha:g')}. A "
            f"larger $\\alpha$ {trend}. Every weight gives a strictly safe path. Safety does "
            f"not depend on $\\alpha$, because the line search rejects every rollout that "
            f"enters a sphere."]


def timing_discussion(s: Part3Summary) -> list:
    """What the solve times of part 3's tables hold, from the rows of those tables."""
    tabs = [t for t, rows in (("variants", s.variants), ("routes", s.routes),
                              ("alphas", s.alphas)) if rows]
    if not tabs:
        return []
    refs = [f"[#tab:{t}]" for t in tabs]
    out = (f"The times in {', '.join(refs[:-1])}{' and ' if len(refs) > 1 else ''}{refs[-1]} "
           "are for whole solves. They include the backward passes that failed and the step "
           "sizes that the line search rejected. The iteration counts leave both out. So the "
           "time per iteration differs from solve to solve.")
    if s.alphas:
        out += (" [#tab:alphas] counts the failed passes and the rejected step sizes of each "
                "weight's solve.")
    again = [f"{v.barrier} {'on the product' if v.combine == 'product' else 'per sphere'}"
             for v in s.variants or [] if v.repeated]
    if again:
        out += (f" The solve{'s' if len(again) > 1 else ''} of "
                f"{', '.join(again[:-1])}{' and ' if len(again) > 1 else ''}{again[-1]} in "
                f"[#tab:variants] first stopped at the regularization's limit. "
                f"{'Each' if len(again) > 1 else 'It'} then ran again with the other kind of "
                f"regularization. {'Their times hold' if len(again) > 1 else 'Its time holds'} "
                f"both solves, {'their' if len(again) > 1 else 'its'} iterations only the "
                f"second.")
    return [out]


def route_discussion(s: Part3Summary) -> list:
    """The barrier-state route against the constrained one, quoted from the routes' rows."""
    dbas, hover, warm = s.routes
    side = ("a cheaper local optimum, on another side of the spheres"
            if hover.part1_cost < warm.part1_cost - 1e-6 else
            "the same optimum" if abs(hover.part1_cost - warm.part1_cost) < 1e-6 else
            "a costlier local optimum")
    return [
        "The same task can be posed as a constrained problem, with $h_i(x_t) \\geq 0$ at "
        "every state after the first and no barrier. An augmented-Lagrangian DDP, as in "
        "ALTRO [@howell2019], solves it. Each DDP solve minimizes part 1's cost plus "
        "one term per constraint. That term is the augmented Lagrangian of $h \\geq 0$, with "
        "the multiplier $\\nu$ and the penalty $\\sigma$. After each solve the multiplier is "
        "updated. The term $\\psi$ and the update are",
        "$$\\psi(h; \\nu, \\sigma) = \\frac{1}{2\\sigma}\\left(\\max(0, \\nu - \\sigma h)^2 - "
        "\\nu^2\\right), \\qquad \\nu \\leftarrow \\max(0, \\nu - \\sigma h)$$ #augmented",
        "Let $v_k$ be the largest violation $\\max(0, -h_j)$ over the constraints j after "
        "solve k, with "
        "$v_0 = \\infty$. The penalty starts at $\\sigma_0$ and is updated after each solve by",
        "$$\\sigma \\leftarrow \\kappa \\sigma \\quad \\mathrm{if} \\quad v_k > \\max(\\tau, "
        "\\eta\\, v_{k-1}), \\qquad \\mathrm{else} \\quad \\sigma \\leftarrow \\sigma$$ #penalty",
        "The solver's defaults set $\\sigma_0$ = {part3.constrained_options.rho_init:g}, "
        "$\\kappa$ = {part3.constrained_options.rho_factor:g}, $\\eta$ = "
        "{part3.constrained_options.progress:g} and $\\tau$ = "
        "{part3.constrained_options.tol_violation:g} m$^2$. The solves stop when $v_k \\leq "
        "\\tau$, or after {part3.constrained_options.max_outer} solves. [#tab:routes] "
        "compares the routes. Started from the barrier-state path, the constrained solve "
        "keeps that path's side of the spheres and reaches that side's constrained optimum. "
        + ("The barrier-state path costs more than that optimum. The difference is the "
           "price of the room the barrier keeps from the spheres. "
           if dbas.part1_cost > warm.part1_cost else "")
        + f"From the hover guess, the constrained solve ends at {side}. The constrained "
        "paths touch a sphere, with a clearance of zero to the tolerance. "
        + ("The barrier-state path keeps room from every sphere, as its row of [#tab:routes] "
           "shows. A "
           "tracking controller on a disturbed plant needs that room. That is why part 3 "
           "flies the barrier-state path." if min(dbas.clearance_m) > 0 else
           "The barrier-state path enters a sphere, as its row of [#tab:routes] shows."),
    ]


def tables(s: Part3Summary, with_mpc: bool):
    from appkit.document import Table
    out = [Table("The spheres and each path's clearance, its smallest distance to the "
                 "sphere's surface (negative: the path enters the sphere)",
                 ["sphere", "center (m), radius (m)", "part-1 path", "DBaS path"]
                 + (["MPC with DBaS"] if with_mpc else []),
                 [[f"$h_{i + 1}$",
                   f"({{part3.spheres.{i}.center}}), {{part3.spheres.{i}.radius}}",
                   f"{{part3.part1_clearance_m.{i}:.3f}} m", f"{{part3.clearance_m.{i}:.3f}} m"]
                  + ([f"{{part3_mpc.clearance_m.{i}:.3f}} m"] if with_mpc else [])
                  for i in range(len(SPHERES))], label="spheres")]
    if s.variants:
        out.append(Table(
            "The three barrier functions, each with one state on the product of the $h_i$ "
            "and with one state per sphere: part 1's cost of the path (the price of safety; "
            "part 1's own optimum is {part3.part1_plan_cost:.4f}), the DBaS cost, "
            "iterations, solve time and the smallest $h$ of each sphere (m$^2$). A solve that "
            "stopped at $\\mu_{max}$ and ran again with the other kind of regularization "
            "counts the time of both solves and the iterations of the second",
            ["barrier, combination", "part-1 cost", "DBaS cost", "iterations", "time",
             "smallest $h_1, h_2, h_3$"],
            [[f"{{part3.variants.{i}.barrier}}, {{part3.variants.{i}.combine}}",
              f"{{part3.variants.{i}.part1_cost:.4f}}", f"{{part3.variants.{i}.cost:.4g}}",
              f"{{part3.variants.{i}.iterations}}",
              f"{{part3.variants.{i}.solve_time_s:.2f}} s",
              f"{{part3.variants.{i}.min_h:.2f}}"] for i in range(len(s.variants))],
            label="variants"))
    if s.routes:
        out.append(Table(
            "Part 3 two ways: the barrier states, and the constrained problem "
            "$h_i(x_t) \\geq 0$ by the augmented-Lagrangian DDP from two starts",
            ["route, start", "part-1 cost", "clearances to $h_1, h_2, h_3$", "iterations",
             "time"],
            [[f"{{part3.routes.{i}.route}}, from {{part3.routes.{i}.start}}",
              f"{{part3.routes.{i}.part1_cost:.4f}}", f"{{part3.routes.{i}.clearance_m:.3f}} m",
              f"{{part3.routes.{i}.iterations}}" + (f" ({{part3.routes.{i}.outer_iterations}}"
                                                  f" outer)" if r.outer_iterations else ""),
              f"{{part3.routes.{i}.solve_time_s:.2f}} s"] for i, r in enumerate(s.routes)],
            label="routes"))
    if s.alphas:
        out.append(Table(
            "The main barrier solved with each weight $\\alpha$: the smallest clearance over "
            "the spheres, the iterations, the backward passes that failed and the line-search "
            "step sizes rejected (neither counted in the iterations) and the solve time",
            ["$\\alpha$", "part-1 cost", "clearance", "iterations", "failed passes",
             "rejected steps", "time"],
            [[f"{{part3.alphas.{i}.alpha:g}}", f"{{part3.alphas.{i}.part1_cost:.4f}}",
              f"{{part3.alphas.{i}.clearance_m:.3f}} m", f"{{part3.alphas.{i}.iterations}}",
              f"{{part3.alphas.{i}.failed_passes}}", f"{{part3.alphas.{i}.rejected_steps}}",
              f"{{part3.alphas.{i}.solve_time_s:.2f}} s"] for i in range(len(s.alphas))],
            label="alphas"))
    return out


def figures(config, prob, plan1, solved: dict, s: Part3Summary, mpc_X, constrained_X=None):
    t = prob.t
    c = config.part3
    main = variant_key(c.barrier, c.combine)
    other = variant_key(c.barrier, "each" if c.combine == "product" else "product")
    res = solved[main]
    X = res.X[:, :12]
    shown = {k: solved[k] for k in (main, other) if k in solved}   # in the convergence figure
    spheres = [(np.array(cc), r, n) for cc, r, n in SPHERES]
    runs = {"plan": plan1.X, main: X}
    if other in solved:
        runs[other] = solved[other].X[:, :12]
    if mpc_X is not None:
        runs["part3_mpc"] = mpc_X
    if constrained_X is not None:
        runs["constrained"] = constrained_X
    figs = [
        plots.paths(runs, prob.x0, prob.goal, "Part 3: around the spheres", "part3_path3d",
                    "The part-1 path (wide, light), the barrier-state paths, the MPC path "
                    "and the constrained optimum from hover around the three spheres, in 3D, "
                    "from the top and from the side. In the two flat views each sphere is "
                    "drawn as its projection, a disc. A path that crosses a disc can still "
                    "miss the sphere along the axis the view hides." + overlap_sentence()
                    + " The clearances are in [#tab:spheres] and [#fig:part3_safety].",
                    spheres=spheres),
        plots.safety(t, runs, SPHERES, "Part 3: clearance to each sphere along each path",
                     "part3_safety", "The distance to each sphere's surface against time, "
                     f"on a scale linear within {plots.SAFETY_LINEAR_M:g} m of the surface and "
                     "logarithmic beyond. The shaded band is inside the sphere. A dot marks "
                     "each run's closest approach. A closest approach inside a sphere is "
                     "labelled with its clearance."),
        plots.barrier_states(t, {k: solved[k].X[:, 12:] for k in (main, other) if k in solved},
                             "Part 3: barrier states", "part3_barrier_states",
                             "The barrier states $w$ along the main solution and along the "
                             "other way of combining the spheres, on a scale linear within "
                             "0.001 of zero and logarithmic beyond (the two differ by "
                             "decades)."),
        plots.states(t, {main: X}, "Part 3: the twelve states of the barrier-state path",
                     "part3_states", "The states of the barrier-state path against time, "
                     "the components of each group by line style."),
        plots.thrusts(t, {main: res.U}, prob.params.hover_thrust, "Part 3: rotor thrusts",
                      "part3_thrusts", "The rotor thrusts of the barrier-state solution; "
                      "the thin gray line is the hover thrust."),
        plots.convergence(shown, "Part 3: convergence", "part3_convergence",
                          convergence_caption(shown, {main: s.regularization, **{
                              variant_key(v.barrier, v.combine): v.regularization
                              for v in s.variants or [] if v.combine != c.combine}})),
    ]
    if s.variants:
        rows = [(variant_key(v.barrier, v.combine), v.part1_cost, min(v.min_h))
                for v in s.variants]
        figs.append(plots.barrier_comparison(
            {k: solved[k].X[:, :12] for k, _, _ in rows}, rows, prob.x0, prob.goal, spheres,
            "Part 3: the three barrier functions, on the product and per sphere",
            "part3_barriers", "Left: the paths of every barrier function and combination "
            "from the top (colors as in the legend; the main solution wide and light, under "
            "the others, which may coincide with it). Right: part 1's cost of each path (log "
            "scale).", main=variant_key(config.part3.barrier, config.part3.combine)))
    return figs


def overlap_sentence() -> str:
    """The spheres whose discs overlap in the top (x, y) or side (x, z) view while the
    spheres themselves stay apart, from SPHERES."""
    said = []
    for view, axes in (("top", [0, 1]), ("side", [0, 2])):
        pairs = [f"$h_{i + 1}$ and $h_{j + 1}$" for i, (a, ra, _) in enumerate(SPHERES)
                 for j, (b, rb, _) in enumerate(SPHERES) if i < j
                 and np.linalg.norm(np.subtract(a, b)[axes]) < ra + rb
                 < np.linalg.norm(np.subtract(a, b))]
        if pairs:
            said.append(f" In the {view} view the discs of {' and of '.join(pairs)} overlap, "
                        "though the spheres do not touch.")
    return "".join(said)


def augmenter(config: Config, goal):
    """For MPC: (base dynamics) -> BarrierDynamics with part 3's settings."""
    c = config.part3

    def augment(base):
        return BarrierDynamics(base, safety_functions(), goal, c.barrier, c.combine)

    return augment
