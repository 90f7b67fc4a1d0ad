"""Part 1: DDP from (-3, -2, -1) to (5, 3, 2) with zero velocity at tf = N dt.

Cost: sum_k 0.5 (u_k - u_h)^T R (u_k - u_h) + 0.5 (x_k - x_g)^T Q (x_k - x_g)
      + 0.5 (x_N - x_g)^T Qf (x_N - x_g), u_h = m g / 4; guess: hover thrust.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from core_ddp import QuadraticCost, Result, solve
from core_ddp.generated import GeneratedDynamics

from . import model as quad
from .config import Config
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


def build(config: Config) -> Problem:
    c = config.part1
    params = Params()
    x0, goal = full_state(c.x0, "part1.x0"), full_state(c.goal, "part1.goal")
    theta_max = math.radians(config.model.theta_max_deg)
    quad.check_state(x0, "part1.x0", theta_max)
    quad.check_state(goal, "part1.goal", theta_max)
    u_h = params.hover_thrust
    cost = QuadraticCost(np.diag(c.Q), np.diag(c.R), np.diag(c.Qf), x_ref=goal,
                         u_ref=np.full(4, u_h))
    U0 = np.full((c.N, 4), u_h)
    return Problem(params, make_dynamics(config), cost, x0, goal, U0, config.model.dt)


def final_errors(X, goal) -> dict:
    """Distance of the last position to the goal (m) and the last speed (m/s)."""
    return {"final_position_error_m": float(np.linalg.norm(X[-1, :3] - goal[:3])),
            "final_speed_mps": float(np.linalg.norm(X[-1, 3:6]))}


def run(config: Config, method: str | None = None, verbose=False):
    """Solve part 1; returns (Problem, core_ddp.Result, summary dict)."""
    prob = build(config)
    method = method or config.part1.method
    res: Result = solve(prob.dynamics, prob.cost, prob.x0, prob.U0, method=method,
                        max_iter=config.part1.max_iter, verbose=verbose)
    summary = {"cost": res.cost, "iterations": res.iterations, "converged": res.converged,
               "reason": res.reason, "method": method, "solve_time_s": res.timings["total"],
               "compile_s": res.timings["compile"], "generation_s": prob.dynamics.generation_s,
               "final_state": res.X[-1].tolist(), **final_errors(res.X, prob.goal),
               "rotation": config.model.rotation, "integrator": config.model.integrator}
    return prob, res, summary
