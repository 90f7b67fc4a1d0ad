"""Recursive MPC (the course's Algorithm 1) with warm starts and an offset-free
disturbance estimate, and the plant it runs on (part 2, and part 3 with --mpc).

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

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from core_ddp import (
    BarrierStateCost,
    InfeasibleStart,
    LiftedCost,
    Options,
    Policy,
    QuadraticCost,
    Result,
    solve,
)

from . import model as quad
from .config import Config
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


def make_plant(config: Config, seed_offset=0, integrator: str | None = None) -> Plant:
    """The disturbed plant of config.part2 (its noise seeded part2.seed + seed_offset),
    stepped by `integrator` (one of the model's; None: the model's own)."""
    c = config.part2
    if integrator is not None:
        config = replace(config, model=replace(config.model, integrator=integrator))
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


def simulate(controller, plant: Plant, x0, N, bar=None):
    """Run `controller(t, x_meas) -> u` on the plant for up to N steps (`bar`: a progress
    bar to advance each step).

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
        if bar is not None:
            bar.update()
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
        self.policy = plan.policy

    def __call__(self, t, x_meas):
        return self.policy.action(t, x_meas)


class TrackingLQR:
    """u_t = U_plan[t] + K_t (x_meas - X_plan[t]) with K the time-varying LQR about the plan:
    the Riccati recursion of the model linearized along it, with the tracking cost
    sum_t |x_t - X_t|^2_Q + |u_t - U_t|^2_R + |x_N - X_N|^2_Qf (Q > 0, part 1's R and Qf),
    which is one Gauss-Newton backward pass of core_ddp about the plan (its gradient there
    is zero: k = 0, and K is the Riccati gain)."""

    def __init__(self, problem: Problem, plan: Result, Q, R, Qf):
        cost = QuadraticCost(np.diag(Q), np.diag(R), np.diag(Qf), x_ref=plan.X, u_ref=plan.U)
        self.gains = solve(problem.dynamics, cost, problem.x0, Policy(plan.X, plan.U, plan.K),
                           method="ilqr", max_iter=1).K     # [N, 4, 12]
        self.policy = Policy(plan.X, plan.U, self.gains)

    def __call__(self, t, x_meas):
        return self.policy.action(t, x_meas)


@dataclass
class MPCStats:
    step_time_s: list = field(default_factory=list)
    failures: int = 0
    failure_reasons: list = field(default_factory=list)
    failure_steps: list = field(default_factory=list)     # t of each failed re-plan
    iterations: list = field(default_factory=list)        # DDP iterations of each re-plan
    costs: list = field(default_factory=list)             # each re-plan's window cost J (NaN:
                                                          # none, a start that failed)
    converged: int = 0                                    # re-plans that met a tolerance


PRIOR_INV_MASS_SHARE = 0.2   # the estimate's prior std: on 1/m, this share of it
PRIOR_ACCEL_MPS2 = 1.0       # and on each component of the constant acceleration (m/s^2)


class DisturbanceEstimator:
    """Recursive least squares for theta = (c, d) in a_res = c T b + d (see module doc).

    forgetting: lambda in (0, 1], the weight of past residuals per step. The three rows
    of a residual are taken one at a time: with noise lambda on each, the same update as
    the block one with lambda I + phi P phi^T, and no 3 x 3 solve. theta [4] and P [4, 4]
    are kept as Python floats: a handful of numbers, cheaper than numpy's calls on them.
    """

    def __init__(self, params: Params, dt: float, forgetting: float, estimate_mass: bool,
                 rotation: str):
        self.params, self.dt, self.lam = params, dt, forgetting
        self.mass_weight = 1.0 if estimate_mass else 0.0     # phi's first column: T b or 0
        self._theta = [0.0] * 4
        prior = [self.mass_weight * (PRIOR_INV_MASS_SHARE / params.m) ** 2] + \
            [PRIOR_ACCEL_MPS2 ** 2] * 3
        self._P = [[prior[r] if r == c else 0.0 for c in range(4)] for r in range(4)]
        self.rotation = rotation

    @property
    def theta(self) -> np.ndarray:
        """The estimate (c, d): [4]."""
        return np.array(self._theta)

    @property
    def P(self) -> np.ndarray:
        """Its covariance: [4, 4]."""
        return np.array(self._P)

    def update(self, x_prev, u_prev, x_now):
        """One RLS step with the residual of the step x_prev -> x_now under u_prev."""
        p, lam, theta, P = self.params, self.lam, self._theta, self._P
        T = float(u_prev.sum())
        b = quad.thrust_components(*x_prev[6:9].tolist(), self.rotation)
        v_prev, v_now = x_prev[3:6].tolist(), x_now[3:6].tolist()
        for i in range(3):                     # row i: phi_i = (w T b_i, e_i)
            a = (v_now[i] - v_prev[i]) / self.dt - T * b[i] / p.m + (p.g if i == 2 else 0.0)
            f = self.mass_weight * T * b[i]
            Pf = [P[r][0] * f + P[r][1 + i] for r in range(4)]          # P phi_i^T
            s = lam + f * Pf[0] + Pf[1 + i]
            k = [v / s for v in Pf]
            e = a - f * theta[0] - theta[1 + i]
            theta = [t + kr * e for t, kr in zip(theta, k)]
            P = [[P[r][c] - k[r] * Pf[c] for c in range(4)] for r in range(4)]
        self._theta = theta
        self._P = [[v / lam for v in row] for row in P]

    def estimated(self) -> tuple[float, np.ndarray]:
        """(the estimated mass, the estimated constant force [3])."""
        inv_m = 1.0 / self.params.m + self._theta[0]
        m = 1.0 / inv_m if inv_m > 0.5 / self.params.m else 2.0 * self.params.m
        return m, m * np.array(self._theta[1:])

    def model_params(self) -> tuple[Params, np.ndarray]:
        """(Params with the estimated mass, the estimated constant force [3])."""
        m, force = self.estimated()
        return replace(self.params, m=m), force


class RecursiveMPC:
    """Algorithm 1 with warm starts and an offset-free disturbance estimate."""

    def __init__(self, config: Config, problem: Problem, plan: Result, augment=None,
                 alpha=None, estimate=True, warm=True):
        """augment: None, or base dynamics -> `core_ddp.BarrierDynamics` (part 3), whose
        barrier states are then costed alpha ||w||^2 and lifted from each measurement;
        estimate: False for a plain MPC, its model the nominal one throughout; warm: False
        for a cold start at every step (the hover guess of part 1, no policy)."""
        self.estimate, self.warm = estimate, warm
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
        c1 = config.part1
        self.cost = QuadraticCost(np.diag(c1.Q), np.diag(c1.R), np.diag(c1.Qf))
        # Reference: the plan, then the goal held after tf.
        self.augment, self.alpha = augment, alpha
        self.options = Options(max_iter=self.c.iterations, method=config.part1.method,
                               regularization="control")
        self.barrier_options = Options(max_iter=self.c.iterations, method=config.part3.method,
                                       regularization=config.part3.regularization)
        self.X_ref = np.vstack([plan.X[:, :12],
                                np.repeat(problem.goal[None], self.c.horizon, axis=0)])
        self.X_ref[self.N:] = problem.goal

    def _window(self, t):
        H = self.c.horizon
        return min(H, self.N - t) if self.c.shrink else H

    def _guess(self, H) -> Policy:
        """Warm start: the previous plan shifted by one step (the part-1 plan at first), cut
        to H steps or padded by repeating its last step; cold: hover thrust at every step."""
        if not self.warm:
            return np.full((H, 4), self.params.hover_thrust)
        previous = self.plan.policy if self.prev is None else self.prev.shifted(1)
        return previous.window(H)

    def __call__(self, t, x_meas):
        t_start = time.perf_counter()
        if self.prev_x is not None and self.estimate:
            self.estimator.update(self.prev_x, self.prev_u, x_meas)
        H = self._window(t)
        if self.estimate:
            m, force = self.estimator.estimated()
            dynamics = self.problem.dynamics.with_params(m=m, force=force)
        else:
            m, force, dynamics = self.params.m, np.zeros(3), self.problem.dynamics
        barrier = self.augment(dynamics) if self.augment is not None else None
        # Controls are penalized about the estimated hover thrust (no steady offset).
        u_h = np.full(4, max(m * self.params.g - force[2], 0.0) / 4.0)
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
            try:
                res = solve(dynamics, cost, z, guess, options=options)
            except InfeasibleStart:
                if not isinstance(guess, Policy):
                    raise
                # the warm start's gains leave the domain within the window from this
                # state: the same warm start without them, its controls open loop
                res = solve(dynamics, cost, z, guess.feedforward(), options=options)
            failed = res.iterations > 0 and not any(r.accepted for r in res.log) \
                and res.reason.startswith("mu_max")
        except InfeasibleStart as exc:     # a noisy measurement inside an obstacle, a blow-up
            res, failed = None, True
            reason = str(exc)
        self.stats.iterations.append(res.iterations if res is not None else 0)
        self.stats.costs.append(res.cost if res is not None else math.nan)
        self.stats.converged += bool(res is not None and res.converged)
        if res is not None and options.check:    # checked once: later steps skip the check
            self.options = self.options.updated(check=False)
            self.barrier_options = self.barrier_options.updated(check=False)
        if failed:
            self.stats.failures += 1
            self.stats.failure_reasons.append(f"t={t}: {res.reason if res else reason}")
            self.stats.failure_steps.append(t)
            if isinstance(guess, Policy):
                first = guess.window(1)       # its first step, as feedback on the measured x
                u = (first if barrier is None else barrier.policy_on_x(first)).action(0, x_meas)
            else:                             # a cold guess: its first control
                u = guess[0]
            self.prev = guess if isinstance(guess, Policy) else None
        else:
            self.prev = res.policy
            u = res.U[0]
        self.prev_x, self.prev_u = x_meas, u
        self.stats.step_time_s.append(time.perf_counter() - t_start)
        return u


@dataclass
class MPCSummary:
    """summary.json's entry of one recursive-MPC run."""

    final_position_error_m: float
    final_speed_mps: float
    diverged_at_s: float | None
    step_time_ms: dict          # p50, p99, max
    realtime_factor: float
    replan_failures: int
    replan_failure_examples: list
    estimated_mass_kg: float
    estimated_force_N: list
    first_replan_failure_s: float | None = None     # when the first re-plan failed
    max_plan_distance_m: float | None = None        # largest distance from the part-1 plan
    iterations: dict = None                         # DDP iterations per re-plan: p50, max
    converged_share: float | None = None            # share of re-plans that converged
    window_cost: dict = None                        # the re-plans' window costs (`settling`)


@dataclass
class MPCRun:
    """One recursive-MPC run on the disturbed plant."""

    X: np.ndarray               # [T+1, 12] true states
    U: np.ndarray               # [T, 4] applied controls
    diverged_at: int | None
    controller: RecursiveMPC
    wall_s: float

    def failure(self, config: Config, what: str) -> str | None:
        """A one-line error when more re-plans failed than part2.max_failed_share allows."""
        stats, steps = self.controller.stats, len(self.controller.stats.step_time_s)
        share = config.part2.max_failed_share
        if steps == 0 or stats.failures <= share * steps:
            return None
        return (f"{what}: {stats.failures} of {steps} re-plans failed "
                f"({100 * stats.failures / steps:.1f} % > part2.max_failed_share = "
                f"{100 * share:g} %); first: {stats.failure_reasons[0]}")

    def summary(self, config: Config, goal, N: int) -> MPCSummary:
        st = np.array(self.controller.stats.step_time_s) * 1e3
        params, force = self.controller.estimator.model_params()
        err = final_errors(self.X, goal)
        return MPCSummary(
            err.final_position_error_m, err.final_speed_mps,
            None if self.diverged_at is None else self.diverged_at * config.model.dt,
            {"p50": float(np.percentile(st, 50)), "p99": float(np.percentile(st, 99)),
             "max": float(st.max())}, float(N * config.model.dt / self.wall_s),
            self.controller.stats.failures, self.controller.stats.failure_reasons[:5],
            float(params.m), force.tolist(),
            self.controller.stats.failure_steps[0] * config.model.dt
            if self.controller.stats.failure_steps else None,
            self.plan_distance(),
            {"p50": float(np.median(self.controller.stats.iterations)),
             "max": int(max(self.controller.stats.iterations))},
            self.controller.stats.converged / len(self.controller.stats.iterations),
            settling(self.controller.stats.costs, config.model.dt, self.U))

    def plan_distance(self) -> float | None:
        """The largest distance of the true position from the part-1 plan's (m), over the
        steps both have; None when no step is finite."""
        P, plan = self.X[:, :3], self.controller.plan.X[:, :3]
        n = min(len(P), len(plan))
        d = np.linalg.norm(P[:n] - plan[:n], axis=1)
        d = d[np.isfinite(d)]
        return float(d.max()) if d.size else None


SETTLE_STEPS = 5     # a window cost that halves within this many re-plans is still settling


def settling(costs, dt: float, U=None) -> dict:
    """Of the re-plans' window costs J_t [T] over the first half of the flight: the
    largest (its time, s), and the last time t at which J_t fell below half of J_{t - SETTLE_STEPS}
    ("settled_s", None: never), with the costs SETTLE_STEPS re-plans before it and at it
    ("settled_from", "settled_to"). (Later, a window of a few steps left has a cost of a
    few of its steps, which halves with the noise.) With the applied thrusts U [T, 4]:
    the time of their largest change of sum over SETTLE_STEPS in that half, after the
    first SETTLE_STEPS ("thrust_step_s")."""
    J = np.asarray(costs, dtype=float)[: len(costs) // 2]
    ok = np.isfinite(J)
    if not ok.any():
        return {"peak": None, "peak_s": None, "settled_s": None}
    k = int(np.nanargmax(J))
    out = {"peak": float(J[k]), "peak_s": k * dt, "settled_s": None}
    if U is not None and len(J) > 3 * SETTLE_STEPS:
        total = np.asarray(U)[: len(J)].sum(axis=1)
        change = np.abs(total[2 * SETTLE_STEPS:] - total[SETTLE_STEPS:-SETTLE_STEPS])
        out["thrust_step_s"] = float((int(np.nanargmax(change)) + 2 * SETTLE_STEPS) * dt)
    with np.errstate(invalid="ignore"):
        halved = np.flatnonzero(J[SETTLE_STEPS:] < 0.5 * J[:-SETTLE_STEPS])
    if halved.size:
        t = int(halved[-1]) + SETTLE_STEPS
        out.update(settled_s=t * dt, settled_from=float(J[t - SETTLE_STEPS]),
                   settled_to=float(J[t]))
    return out


def run_mpc(config: Config, problem: Problem, plan: Result, progress=True,
            plant_integrator: str | None = None, **kw) -> MPCRun:
    """Recursive MPC alone on the disturbed plant, stepped by plant_integrator (None: the
    model's own; kw: `augment`, `alpha` for barrier states, `estimate`, `warm`); a progress
    bar on a terminal."""
    from appkit.progress import progress as bar
    controller = RecursiveMPC(config, problem, plan, **kw)
    N = plan.U.shape[0]
    t0 = time.perf_counter()
    with bar(N, "recursive MPC", enabled=progress) as b:
        X, U, diverged_at = simulate(controller, make_plant(config, 0, plant_integrator),
                                     problem.x0, N, b)
    return MPCRun(X, U, diverged_at, controller, time.perf_counter() - t0)
