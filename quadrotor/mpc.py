"""Part 2: recursive MPC (the course's Algorithm 1) on a disturbed plant, against
the part-1 plan applied open loop and with its DDP feedback gains.

Each step t: measure x_hat_t, re-plan with DDP over a window of `horizon`
steps from it (warm started from the previous plan shifted by one step, with
its feedback policy, `iterations` DDP iterations), apply the first control.

Reference: a window ending before tf asks, through the terminal cost, for the
part-1 plan's state at the window's end; the last `horizon` steps shrink onto
the goal at tf (or, with shrink off, keep their length and ask for the goal).

Offset-free: `DisturbanceEstimator` fits the velocity residual between the
measured state and the nominal model's prediction,
    (v_t - v_{t-1}) / dt - (T b(eta_{t-1}) / m - g e3) = c T b(eta_{t-1}) + d,
by recursive least squares with forgetting: d [3] is the unmodelled constant
acceleration (wind / m) and c the error of 1/m. The controller plans with
mass 1 / (1/m + c) and the force (that mass) * d added to its model.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field, replace

import numpy as np

from core_ddp import (BarrierStateCost, LiftedCost, Options, Policy, QuadraticCost, Result,
                      solve)

from .config import Config
from . import model as quad
from .model import Params
from .part1 import Problem, final_errors, make_dynamics


@dataclass
class Plant:
    """The true system: the model's parameters scaled, a wind force, noisy measurements."""

    dynamics: object
    noise_std: np.ndarray  # [12] per-component measurement noise std
    rng: np.random.Generator

    def measure(self, x):
        return x + self.noise_std * self.rng.standard_normal(12)


def make_plant(config: Config, seed_offset=0) -> Plant:
    c = config.part2
    p = Params()
    if c.disturbances:
        p = replace(p, m=p.m * c.mass_scale, Ixx=p.Ixx * c.inertia_scale,
                    Iyy=p.Iyy * c.inertia_scale, Izz=p.Izz * c.inertia_scale)
        wind = np.array(c.wind)
        noise = np.repeat(np.array(c.noise_std), 3)
    else:
        wind, noise = np.zeros(3), np.zeros(12)
    return Plant(make_dynamics(config, p, force=wind), noise,
                 np.random.default_rng(c.seed + seed_offset))


def simulate(controller, plant: Plant, x0, N):
    """Run `controller(t, x_meas) -> u` on the plant for up to N steps.

    Returns X [T+1, 12], U [T, 4] and `diverged_at`: None, or the step T < N at
    which the plant left the model's domain (non-finite state or |theta| past
    theta_max, e.g. after flipping over); the arrays then stop at the last
    valid state.
    """
    X = np.empty((N + 1, 12))
    U = np.empty((N, 4))
    X[0] = x0
    for t in range(N):
        U[t] = controller(t, plant.measure(X[t]))
        X[t + 1] = plant.dynamics.step(X[t], U[t])
        if not np.all(np.isfinite(X[t + 1])):
            return X[: t + 1], U[:t], t
    return X, U, None


class OpenLoop:
    """u_t = U_plan[t]."""

    def __init__(self, plan: Result):
        self.plan = plan

    def __call__(self, t, x_meas):
        return self.plan.U[t]


class PlanFeedback:
    """u_t = U_plan[t] + K_t (x_meas - X_plan[t]): the part-1 plan with its DDP gains."""

    def __init__(self, plan: Result):
        self.plan = plan

    def __call__(self, t, x_meas):
        p = self.plan
        return p.U[t] + p.K[t] @ (x_meas - p.X[t])


@dataclass
class MPCStats:
    step_time_s: list = field(default_factory=list)
    failures: int = 0
    failure_reasons: list = field(default_factory=list)
    theta_hat: list = field(default_factory=list)   # (c, d) estimates per step


class DisturbanceEstimator:
    """Recursive least squares for theta = (c, d) in a_res = c T b + d (see module doc).

    forgetting: lambda in (0, 1], the weight of past residuals per step.
    """

    def __init__(self, params: Params, dt: float, forgetting: float, estimate_mass: bool,
                 rotation: str):
        self.params, self.dt, self.lam = params, dt, forgetting
        self.theta = np.zeros(4)
        # Prior std: 1/m off by 20 %, accelerations of 1 m/s^2.
        self.P = np.diag([(0.2 / params.m) ** 2, 1.0, 1.0, 1.0])
        self.mask = np.array([1.0 if estimate_mass else 0.0, 1.0, 1.0, 1.0])
        self.P *= np.outer(self.mask, self.mask)
        self.rotation = rotation

    def update(self, x_prev, u_prev, x_now):
        p = self.params
        Tb = u_prev.sum() * quad.thrust_direction(x_prev, self.rotation)
        a_res = (x_now[3:6] - x_prev[3:6]) / self.dt - Tb / p.m + np.array([0.0, 0.0, p.g])
        phi = np.hstack([Tb[:, None], np.eye(3)]) * self.mask   # [3, 4]
        S = self.lam * np.eye(3) + phi @ self.P @ phi.T
        K = np.linalg.solve(S, phi @ self.P).T                   # [4, 3]
        self.theta = self.theta + K @ (a_res - phi @ self.theta)
        self.P = (self.P - K @ phi @ self.P) / self.lam

    def model_params(self) -> tuple[Params, np.ndarray]:
        """(Params with the estimated mass, the estimated constant force [3])."""
        inv_m = 1.0 / self.params.m + self.theta[0]
        m = 1.0 / inv_m if inv_m > 0.5 / self.params.m else 2.0 * self.params.m
        return replace(self.params, m=m), m * self.theta[1:]


class RecursiveMPC:
    """Algorithm 1 with warm starts and an offset-free disturbance estimate."""

    def __init__(self, config: Config, problem: Problem, plan: Result, progress=True,
                 augment=None, alpha=None):
        """augment: None, or base dynamics -> `core_ddp.BarrierDynamics` (part 3), whose
        barrier states are then costed alpha ||w||^2 and lifted from each measurement."""
        self.c = config.part2
        self.config = config
        self.problem = problem
        self.plan = plan
        self.N = plan.U.shape[0]
        self.dt = config.model.dt
        self.params = problem.params
        self.estimator = DisturbanceEstimator(self.params, self.dt, self.c.estimator_forgetting,
                                              self.c.estimate_mass, config.model.rotation)
        self.prev = None       # previous plan as a Policy (k = 0)
        self.prev_x = self.prev_u = None
        self.stats = MPCStats()
        self.progress = progress
        c1 = config.part1
        self.cost = QuadraticCost(np.diag(c1.Q), np.diag(c1.R), np.diag(c1.Qf))
        # Reference: the plan, then the goal held after tf.
        self.augment, self.alpha = augment, alpha
        self.options = Options(max_iter=self.c.iterations, method=config.part1.method,
                               regularization="control")
        self.barrier_options = Options(max_iter=self.c.iterations, method=config.part3.method,
                                       regularization=config.part3.regularization)
        self.X_ref = np.vstack([plan.X[:, :12], np.repeat(problem.goal[None], self.c.horizon, axis=0)])
        self.X_ref[self.N:] = problem.goal

    def _window(self, t):
        H = self.c.horizon
        return min(H, self.N - t) if self.c.shrink else H

    def _guess(self, H):
        """Warm start: the previous plan shifted by one step, cut or padded to H."""
        if self.prev is None:
            t0 = 0
            P = Policy(self.plan.X[t0 : t0 + H + 1].copy(), self.plan.U[t0 : t0 + H].copy(),
                       self.plan.K[t0 : t0 + H].copy(), np.zeros((H, 4)))
            return P
        P = self.prev.shifted(1)
        if P.U.shape[0] > H:
            P = Policy(P.X[: H + 1], P.U[:H], P.K[:H], P.k[:H])
        return P

    def __call__(self, t, x_meas):
        t_start = time.perf_counter()
        if self.prev_x is not None:
            self.estimator.update(self.prev_x, self.prev_u, x_meas)
        H = self._window(t)
        params, force = self.estimator.model_params()
        dynamics = quad.with_params(self.problem.dynamics, params, force)
        barrier = self.augment(dynamics) if self.augment is not None else None
        # Controls are penalised about the estimated hover thrust (no steady offset).
        u_h = np.full(4, max(params.m * params.g - force[2], 0.0) / 4.0)
        cost = self.cost.with_reference(self.X_ref[t + H], u_h)
        guess = self._guess(H)
        options = self.options
        try:
            z = x_meas
            if barrier is not None:
                dynamics = barrier
                cost = LiftedCost(cost, barrier.q) + BarrierStateCost(12, barrier.q, 4, self.alpha)
                z = barrier.lift(x_meas, "the measured state")
                options = self.barrier_options
            res = solve(dynamics, cost, z, guess, options=options)
            failed = res.iterations > 0 and not any(r.accepted for r in res.log) \
                and res.reason.startswith("mu_max")
        except ValueError as exc:
            res, failed = None, True
            reason = str(exc)
        if failed:
            self.stats.failures += 1
            self.stats.failure_reasons.append(f"t={t}: {res.reason if res else reason}")
            P = guess
            K0 = P.K[:1] if barrier is None else barrier.gains_on_x(P.K[:1], P.X[:1])
            u = P.U[0] + K0[0] @ (x_meas - P.X[0][:12])
            self.prev = P
        else:
            self.prev = res.policy
            u = res.U[0]
        self.prev_x, self.prev_u = x_meas, u
        self.stats.step_time_s.append(time.perf_counter() - t_start)
        self.stats.theta_hat.append(self.estimator.theta.copy())
        if self.progress:
            _progress(t + 1, self.N)
        return u


def _progress(done, total, width=40):
    """A progress bar on stderr: redrawn in place on a terminal, every 10 % elsewhere."""
    tty = sys.stderr.isatty()
    every = max(1, total // (100 if tty else 10))
    if done % every and done != total:
        return
    filled = int(width * done / total)
    bar = f"recursive MPC [{'#' * filled}{'.' * (width - filled)}] {done}/{total} steps"
    sys.stderr.write(("\r" + bar) if tty else (bar + "\n"))
    if tty and done == total:
        sys.stderr.write("\n")
    sys.stderr.flush()


def run_mpc_only(config: Config, problem: Problem, plan: Result, progress=True, **kw):
    """Recursive MPC alone on the disturbed plant: (X, U, diverged_at, controller, wall s)."""
    controller = RecursiveMPC(config, problem, plan, progress, **kw)
    t0 = time.perf_counter()
    X, U, diverged_at = simulate(controller, make_plant(config), problem.x0, plan.U.shape[0])
    return X, U, diverged_at, controller, time.perf_counter() - t0


def mpc_summary(config, problem, X, diverged_at, controller, wall, N) -> dict:
    st = np.array(controller.stats.step_time_s) * 1e3
    params, force = controller.estimator.model_params()
    return {**final_errors(X, problem.goal),
            "diverged_at_s": None if diverged_at is None else diverged_at * config.model.dt,
            "step_time_ms": {"p50": float(np.percentile(st, 50)),
                             "p99": float(np.percentile(st, 99)), "max": float(st.max())},
            "realtime_factor": float(N * config.model.dt / wall),
            "replan_failures": controller.stats.failures,
            "replan_failure_examples": controller.stats.failure_reasons[:5],
            "estimated_mass_kg": float(params.m), "estimated_force_N": force.tolist()}


def run(config: Config, problem: Problem, plan: Result, progress=True):
    """The three controllers on the same disturbed plant (same noise seed).

    Returns (trajectories {name: (X, U)}, summary dict, MPC stats). A run that
    diverged reports its errors at its last valid state and `diverged_at_s`.
    """
    N = plan.U.shape[0]
    out, summary = {}, {}
    for name, make in (("open_loop", lambda: OpenLoop(plan)),
                       ("feedback", lambda: PlanFeedback(plan))):
        X, U, diverged_at = simulate(make(), make_plant(config), problem.x0, N)
        out[name] = (X, U)
        summary[name] = {**final_errors(X, problem.goal),
                         "diverged_at_s": None if diverged_at is None
                         else diverged_at * config.model.dt}
    X, U, diverged_at, controller, wall = run_mpc_only(config, problem, plan, progress)
    out["mpc"] = (X, U)
    summary["mpc"] = mpc_summary(config, problem, X, diverged_at, controller, wall, N)
    mpc_stats = controller.stats
    c = config.part2
    summary["disturbances"] = {
        "enabled": c.disturbances, "mass_scale": c.mass_scale, "inertia_scale": c.inertia_scale,
        "wind_N": list(c.wind), "noise_std": list(c.noise_std), "seed": c.seed}
    summary["horizon"], summary["iterations"], summary["shrink"] = c.horizon, c.iterations, c.shrink
    return out, summary, mpc_stats
