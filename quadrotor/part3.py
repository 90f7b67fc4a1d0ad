"""Part 3: obstacle avoidance with discrete barrier states around the sheet's three spheres.

h1 = (x - 2.2)^2 + (y - 2.2)^2 + (z - 1)^2 - 1   (the sheet's "q_y" is y)
h2 = x^2 + (y + 0.2)^2 + z^2 - 1
h3 = (x - 3)^2 + y^2 + (z - 0.5)^2 - 1

Same start, goal, horizon and dt as part 1; cost: part 1's plus alpha ||w||^2.
"""

from __future__ import annotations

from core_ddp import Ball, BarrierDynamics, barrier_problem, solve

from .config import Config
from .part1 import Problem, build, final_errors

SPHERES = (((2.2, 2.2, 1.0), 1.0, "h1"), ((0.0, -0.2, 0.0), 1.0, "h2"),
           ((3.0, 0.0, 0.5), 1.0, "h3"))


def safety_functions():
    return [Ball(c, r, (0, 1, 2), 12, name) for c, r, name in SPHERES]


def min_h(X) -> list:
    """Minimum of h1, h2, h3 over the positions of X [T, >=3]."""
    return [float(s.h(X[:, :12] if X.shape[1] >= 12 else X).min()) for s in safety_functions()]


def solve_barrier(config: Config, prob: Problem, combine=None, verbose=False):
    """Solve the barrier-state problem: (augmented dynamics, Result, seconds, regularization).

    A solve that stops at mu_max (Q_uu not positive definite up to mu_max) is
    repeated once with the other regularization kind; the one used is returned.
    """
    c = config.part3
    g, cost, z0 = barrier_problem(prob.dynamics, prob.cost, safety_functions(), prob.x0,
                                  prob.goal, c.alpha, barrier=c.barrier,
                                  combine=combine or c.combine)
    regularization = c.regularization
    res = solve(g, cost, z0, prob.U0, method=c.method, regularization=regularization,
                max_iter=c.max_iter, verbose=verbose)
    elapsed = res.timings["total"]
    if res.reason.startswith("mu_max"):
        regularization = "state" if regularization == "control" else "control"
        print(f"part 3 ({combine or c.combine}): {res.reason}; repeating with "
              f"{regularization} regularization")
        res = solve(g, cost, z0, prob.U0, method=c.method, regularization=regularization,
                    max_iter=c.max_iter, verbose=verbose)
        elapsed += res.timings["total"]
    return g, res, elapsed, regularization


def run(config: Config, part1_X, verbose=False):
    """Part 3 and, if `compare`, the other combination. Returns (prob, g, res, summary, other)."""
    c = config.part3
    prob = build(config)
    g, res, elapsed, regularization = solve_barrier(config, prob, verbose=verbose)
    X = res.X[:, :12]
    summary = {"cost": res.cost, "iterations": res.iterations, "converged": res.converged,
               "reason": res.reason, "solve_time_s": elapsed, "final_state": X[-1].tolist(),
               **final_errors(X, prob.goal), "min_h": res.info["min_h"],
               "strictly_safe": bool(min(res.info["min_h"]) > 0), "barrier": c.barrier,
               "combine": c.combine, "alpha": c.alpha, "method": c.method,
               "regularization": regularization, "barrier_states": g.q,
               "part1_min_h": min_h(part1_X)}
    other = None
    if c.compare:
        comb = "each" if c.combine == "product" else "product"
        g2, res2, el2, reg2 = solve_barrier(config, prob, combine=comb)
        summary["comparison"] = {
            "combine": comb, "regularization": reg2, "cost": res2.cost, "iterations": res2.iterations,
            "converged": res2.converged, "reason": res2.reason, "solve_time_s": el2,
            "min_h": res2.info["min_h"], **final_errors(res2.X[:, :12], prob.goal)}
        other = (g2, res2)
    return prob, g, res, summary, other


def augmenter(config: Config, goal):
    """For MPC: (base dynamics) -> BarrierDynamics with part 3's settings."""
    c = config.part3

    def augment(base):
        return BarrierDynamics(base, safety_functions(), goal, c.barrier, c.combine)

    return augment
