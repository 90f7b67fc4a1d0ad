"""Part 3: obstacle avoidance with discrete barrier states around the sheet's three spheres.

h1 = (x - 2.2)^2 + (y - 2.2)^2 + (z - 1)^2 - 1   (the sheet's "q_y" is y)
h2 = x^2 + (y + 0.2)^2 + z^2 - 1
h3 = (x - 3)^2 + y^2 + (z - 0.5)^2 - 1

Same start, goal, horizon and dt as part 1; cost: part 1's plus alpha ||w||^2.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from appkit.results import PartResult, omit_if_none
from appkit.settings import as_dict
from core_ddp import Ball, BarrierDynamics, Result, barrier_problem, check_memory, solve

from . import mpc, plots
from .config import Config
from .part1 import Part1Result, Problem, build, endpoints, final_errors, reading

SPHERES = (((2.2, 2.2, 1.0), 1.0, "h1"), ((0.0, -0.2, 0.0), 1.0, "h2"),
           ((3.0, 0.0, 0.5), 1.0, "h3"))


def safety_functions():
    return [Ball(c, r, (0, 1, 2), 12, name) for c, r, name in SPHERES]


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


def solve_barrier(config: Config, prob: Problem, combine=None, verbose=False) -> BarrierSolve:
    """Solve the barrier-state problem with part 3's settings (`combine` overriding its own).

    A solve that stops at mu_max (Q_uu not positive definite up to mu_max) is
    repeated once with the other regularization kind.
    """
    c = config.part3
    g, cost, z0 = barrier_problem(prob.dynamics, prob.cost, safety_functions(), prob.x0,
                                  prob.goal, c.alpha, barrier=c.barrier,
                                  combine=combine or c.combine)
    regularization = c.regularization
    res = solve(g, cost, z0, prob.U0, method=c.method, regularization=regularization,
                max_iter=c.max_iter, verbose=verbose)
    elapsed, note = res.timings["total"], ""
    if res.reason.startswith("mu_max"):
        regularization = "state" if regularization == "control" else "control"
        note = (f"part 3 ({combine or c.combine}): {res.reason}; repeating with "
                f"{regularization} regularization")
        res = solve(g, cost, z0, prob.U0, method=c.method, regularization=regularization,
                    max_iter=c.max_iter, verbose=verbose)
        elapsed += res.timings["total"]
    return BarrierSolve(g, res, elapsed, regularization, note)


@dataclass
class Comparison:
    """The other way of combining the spheres, solved for the report."""

    combine: str
    regularization: str
    cost: float
    iterations: int
    converged: bool
    reason: str
    solve_time_s: float
    min_h: list
    final_position_error_m: float
    final_speed_mps: float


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
    comparison: Comparison | None = omit_if_none()


@dataclass
class Part3MPCSummary(mpc.MPCSummary):
    """summary.json's part3_mpc entry: recursive MPC with barrier states."""

    min_h: list = None
    strictly_safe: bool = None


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
    """Part 3, the other combination if `compare`, and recursive MPC with barrier states
    if `mpc`."""
    c = config.part3
    prob = build(config)
    main = solve_barrier(config, prob, verbose=verbose)
    g, res = main.dynamics, main.result
    X = res.X[:, :12]
    err = final_errors(X, prob.goal)
    s = Part3Summary(res.cost, res.iterations, res.converged, res.reason, main.solve_time_s,
                     X[-1].tolist(), err.final_position_error_m, err.final_speed_mps,
                     res.info["min_h"], bool(min(res.info["min_h"]) > 0), c.barrier, c.combine,
                     c.alpha, c.method, main.regularization, g.q, min_h(part1.plan.X))
    notes = [main.note]
    other = None
    if c.compare:
        comb = "each" if c.combine == "product" else "product"
        second = solve_barrier(config, prob, combine=comb)
        res2 = second.result
        e2 = final_errors(res2.X[:, :12], prob.goal)
        s.comparison = Comparison(comb, second.regularization, res2.cost, res2.iterations,
                                  res2.converged, res2.reason, second.solve_time_s,
                                  res2.info["min_h"], e2.final_position_error_m,
                                  e2.final_speed_mps)
        notes.append(second.note)
        other = res2
    summaries = {"part3": s}
    arrays = {"trajectory_part3.npz": dict(t=prob.t, X=X, W=res.X[:, 12:], U=res.U)}
    out = [n for n in notes if n] + lines(s)
    mpc_run = failure = None
    if c.mpc:
        m = mpc.run_mpc(config, prob, res, progress, augment=augmenter(config, prob.goal),
                        alpha=c.alpha)
        base = m.summary(config, prob.goal, res.U.shape[0])
        h = min_h(m.X)
        sm = Part3MPCSummary(**{f: getattr(base, f) for f in base.__dataclass_fields__},
                             min_h=h, strictly_safe=bool(min(h) > 0))
        summaries["part3_mpc"] = sm
        arrays["trajectory_part3_mpc.npz"] = dict(t=prob.t[: m.X.shape[0]], X=m.X, U=m.U)
        out.append(f"part 3 MPC: final error {sm.final_position_error_m * 100:.3f} cm, "
                   f"min h {[round(v, 4) for v in h]}, step time p50 "
                   f"{sm.step_time_ms['p50']:.2f} ms, re-plan failures {sm.replan_failures}")
        mpc_run = m.X
        failure = m.failure(config, "part 3 MPC")
    warnings = [] if s.strictly_safe and s.converged else \
        [f"part 3 converged {s.converged}, strictly safe {s.strictly_safe}"]
    settings = as_dict(config)
    return PartResult("part3", "Part 3", summaries,
                      figures(config, prob, part1.plan, res, s, other, mpc_run), arrays,
                      {k: settings[k] for k in ("model", "part1", "part3")}, out, warnings,
                      [failure] if failure else [])


def lines(s: Part3Summary) -> list[str]:
    out = [f"part 3: {s.iterations} iterations, {s.solve_time_s:.3f} s, cost {s.cost:.6g}, "
           f"converged {s.converged} ({s.reason})",
           f"        final position error {s.final_position_error_m * 100:.3f} cm, final speed "
           f"{s.final_speed_mps * 100:.3f} cm/s; min h {[round(v, 4) for v in s.min_h]} "
           f"(part 1: {[round(v, 4) for v in s.part1_min_h]})"]
    if s.comparison is not None:
        o = s.comparison
        out.append(f"        combine {o.combine}: cost {o.cost:.6g}, {o.iterations} iterations, "
                   f"{o.solve_time_s:.3f} s, min h {[round(v, 4) for v in o.min_h]}")
    return out


def figures(config, prob, plan1, res, s: Part3Summary, other, mpc_X):
    t = prob.t
    tag = (f"Barrier {s.barrier}, combine {s.combine} ({s.barrier_states} barrier "
           f"state(s)), alpha = {s.alpha}, method {s.method} with {s.regularization} "
           f"regularization; {reading(config)}.")
    mh = ", ".join(f"{v:.3f}" for v in s.min_h)
    p1 = ", ".join(f"{v:.3f}" for v in s.part1_min_h)
    X = res.X[:, :12]
    paths = {f"DBaS DDP ({s.combine})": (X, {"color": "tab:blue", "lw": 2}),
             "part 1 (no obstacles)": (plan1.X, {"color": "0.5", "ls": "--"})}
    dist_runs = {f"DBaS DDP ({s.combine})": X, "part 1": plan1.X}
    W_runs = {s.combine: res.X[:, 12:]}
    cmp = ""
    if other is not None:
        o = s.comparison
        paths[f"DBaS DDP ({o.combine})"] = (other.X[:, :12], {"color": "tab:green"})
        dist_runs[f"DBaS DDP ({o.combine})"] = other.X[:, :12]
        W_runs[o.combine] = other.X[:, 12:]
        cmp = (f" Comparison, combine {o.combine} ({o.regularization} regularization): "
               f"cost {o.cost:.4g}, {o.iterations} iterations, {o.solve_time_s:.2f} s, "
               f"min h ({', '.join(f'{v:.3f}' for v in o.min_h)}).")
    if mpc_X is not None:
        paths["recursive MPC with DBaS (disturbed plant)"] = (mpc_X, {"color": "tab:red"})
        dist_runs["MPC with DBaS"] = mpc_X
    spheres = [(np.array(cc), r) for cc, r, _ in SPHERES]
    return [
        plots.path3d(paths, prob.x0, prob.goal, "Part 3: obstacle avoidance with barrier states",
                     "part3_path3d", f"Paths around the spheres h1, h2, h3 (surfaces). Minimum h "
                     f"along the DBaS path: ({mh}); part 1's path has ({p1}), so it crosses "
                     f"obstacles wherever a value is negative.{cmp} {tag}", spheres=spheres),
        plots.sphere_distances(t, dist_runs, SPHERES, "Part 3: distance to each sphere",
                               "part3_distances", f"||p - c_i|| - 1 against time; below zero "
                               f"is inside sphere i. {tag}"),
        plots.barrier_states(t, W_runs, "Part 3: barrier states", "part3_barrier_states",
                             f"The barrier states w of eq. 15 along the solutions. {tag}"),
        plots.states(t, X, "Part 3: states of the DBaS trajectory", "part3_states",
                     f"The 12 quadrotor states. Final position error "
                     f"{s.final_position_error_m * 100:.3f} cm, final speed "
                     f"{s.final_speed_mps * 100:.3f} cm/s. {tag}"),
        plots.thrusts(t, res.U, prob.params.hover_thrust, "Part 3: rotor thrusts",
                      "part3_thrusts", f"Rotor thrusts of the DBaS solution. {tag}"),
        plots.convergence(res, "Part 3: convergence history", "part3_convergence",
                          f"{s.iterations} iterations, {s.solve_time_s:.2f} s, stop "
                          f"reason: {s.reason}. {tag}"),
    ]


def augmenter(config: Config, goal):
    """For MPC: (base dynamics) -> BarrierDynamics with part 3's settings."""
    c = config.part3

    def augment(base):
        return BarrierDynamics(base, safety_functions(), goal, c.barrier, c.combine)

    return augment
