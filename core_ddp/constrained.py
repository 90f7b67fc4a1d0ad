"""`solve_constrained`: state and control constraints h(x_k) >= 0, g(u_k) >= 0 by an
augmented-Lagrangian DDP.

The outer loop of Howell, Jackson and Manchester's ALTRO ("ALTRO: A Fast Solver for
Constrained Trajectory Optimization", IROS 2019), without its projection phase, around
`core_ddp.solve` as the inner solver. Each inequality c >= 0 (c one of the h_j(x_k),
k = 1..N, or g_j(u_k), k = 0..N-1) adds the Powell-Hestenes-Rockafellar term

    psi(c; lam, rho) = (max(0, lam - rho c)^2 - lam^2) / (2 rho),
    psi' = -max(0, lam - rho c),   psi'' = rho [lam - rho c > 0],

to the cost (Nocedal and Wright, Numerical Optimization, 2nd ed., ch. 17, written for
c >= 0); with a = max(0, lam - rho c) its derivatives are

    l_x += -a c_x,   l_xx += rho [a > 0] c_x c_x^T - a c_xx.

After each inner solve the multipliers take the first-order update lam <- max(0, lam -
rho c) (ibid.), and the penalty grows by `ALOptions.rho_factor` unless the
largest violation fell below `progress` times the previous one. The inner tolerance
tightens from `tol_cost_first` to the solver's tol_cost as the outer loop goes on.
Control bounds stay with the box QP of the backward pass (exact at every iteration).
"""

from __future__ import annotations

import time

import numpy as np

from .models import Cost
from .options import ALOptions, Options
from .policy import Policy
from .solver import Result, solve


class AugmentedCost(Cost):
    """cost + the PHR terms of the constraints (module docstring) at multipliers lam_x
    [N+1, p] (row 0, the fixed x_0, has no term), lam_u [N, q] and penalty rho."""

    def __init__(self, cost: Cost, state, control, N: int, rho: float):
        self.base, self.state, self.control = cost, list(state), list(control)
        self.n, self.m = cost.n, cost.m
        self.lam_x = np.zeros((N + 1, len(self.state)))
        self.lam_u = np.zeros((N, len(self.control)))
        self.mask_x = np.ones((N + 1, 1), dtype=bool)
        self.mask_x[0] = False             # x_0 is given: its h may even be undefined
        self.rho = float(rho)
        self.hint = getattr(cost, "hint", "")

    def prepare(self) -> float:
        return self.base.prepare()

    # ---- the constraints' values --------------------------------------------------
    def state_values(self, X) -> np.ndarray:
        """h_j(x_k): [B, p] for the rows of X [B, n] (B = N + 1 along a trajectory)."""
        return np.stack([s.h(X) for s in self.state], axis=1) if self.state else \
            np.zeros((X.shape[0], 0))

    def control_values(self, U) -> np.ndarray:
        """g_j(u_k): [B, q]."""
        return np.stack([g.h(U) for g in self.control], axis=1) if self.control else \
            np.zeros((U.shape[0], 0))

    def violation(self, X, U) -> float:
        """The largest violation max(0, -c) over every constraint along X, U."""
        cx = self.state_values(X)[1:]
        cu = self.control_values(U)
        return float(max(np.max(-cx, initial=0.0), np.max(-cu, initial=0.0)))

    def update(self, X, U):
        """The first-order multiplier update lam <- max(0, lam - rho c)."""
        self.lam_x = np.where(self.mask_x,
                              np.maximum(0.0, self.lam_x - self.rho * self.state_values(X)), 0.0)
        self.lam_u = np.maximum(0.0, self.lam_u - self.rho * self.control_values(U))

    # ---- the PHR terms ---------------------------------------------------------------
    def _psi(self, c, lam):
        a = np.maximum(0.0, lam - self.rho * c)
        return (a * a - lam * lam) / (2.0 * self.rho)

    def _terms(self, functions, Y, lam, mask=None):
        """(sum_j psi [B], d/dy [B, d], d2/dy2 [B, d, d]) of the PHR terms at Y [B, d]."""
        B, d = Y.shape
        grad, hess = np.zeros((B, d)), np.zeros((B, d, d))
        for j, f in enumerate(functions):
            c = f.h(Y)
            a = np.maximum(0.0, lam[:, j] - self.rho * c)
            if mask is not None:
                a = np.where(mask, a, 0.0)
            active = a > 0
            if not active.any():
                continue
            rows = np.flatnonzero(active)
            cy = f.gradient(Y[rows])
            cyy = np.asarray(f.hessian(Y[rows]))
            k = cy.shape[1]
            grad[rows, :k] -= a[rows, None] * cy
            hess[rows, :k, :k] += self.rho * cy[:, :, None] * cy[:, None, :] \
                - a[rows, None, None] * cyy
        return grad, hess

    def running(self, X, U):
        out = self.base.running(X, U)
        B = X.shape[0]
        if self.state:
            out = out + np.where(self.mask_x[:B], self._psi(self.state_values(X),
                                                            self.lam_x[:B]), 0.0).sum(axis=1)
        if self.control:
            out = out + self._psi(self.control_values(U), self.lam_u[:B]).sum(axis=1)
        return out

    def terminal(self, x):
        out = self.base.terminal(x)
        if self.state:
            out += float(self._psi(self.state_values(x[None]), self.lam_x[-1:]).sum())
        return out

    def running_derivatives(self, X, U):
        l_x, l_u, l_xx, l_ux, l_uu = self.base.running_derivatives(X, U)
        B = X.shape[0]
        if self.state:
            g, H = self._terms(self.state, X, self.lam_x[:B], self.mask_x[:B, 0])
            l_x, l_xx = l_x + g, l_xx + H
        if self.control:
            g, H = self._terms(self.control, U, self.lam_u[:B])
            l_u, l_uu = l_u + g, l_uu + H
        return l_x, l_u, l_xx, l_ux, l_uu

    def terminal_derivatives(self, x):
        lN_x, lN_xx = self.base.terminal_derivatives(x)
        if self.state:
            g, H = self._terms(self.state, x[None], self.lam_x[-1:])
            lN_x, lN_xx = lN_x + g[0], lN_xx + H[0]
        return lN_x, lN_xx


def _check_functions(functions, y, what):
    """The constraint functions as a list, each checked on two copies of y [d]: h [2],
    gradient [2, >= its width], hessian [2, w, w] (a single function may come unlisted)."""
    if callable(getattr(functions, "h", None)):
        functions = [functions]
    out = []
    Y = np.stack([y, y])
    for i, f in enumerate(functions):
        for attr in ("h", "gradient", "hessian"):
            if not callable(getattr(f, attr, None)):
                raise ValueError(f"{what}[{i}] must be a SafetyFunction (h, gradient, hessian of "
                                 f"a batch), got {f!r}")
        name = f"{what}[{i}] ({getattr(f, 'name', type(f).__name__)})"
        width = getattr(f, "n", None)
        if width is not None and width > y.shape[0]:
            raise ValueError(f"{name} reads {width} entries, more than the {y.shape[0]} there "
                             f"are")
        shapes = [np.shape(f.h(Y)), np.shape(f.gradient(Y)), np.shape(f.hessian(Y))]
        w = shapes[1][1] if len(shapes[1]) == 2 else -1
        if shapes[0] != (2,) or len(shapes[1]) != 2 or not 0 < w <= y.shape[0] \
                or shapes[2] != (2, w, w):
            raise ValueError(f"{name} must give h [B], gradient [B, w] and hessian [B, w, w] "
                             f"for B rows, w <= {y.shape[0]}; on 2 rows it gave shapes "
                             f"{shapes[0]}, {shapes[1]}, {shapes[2]}")
        out.append(f)
    return out


def solve_constrained(dynamics, cost: Cost, x0, U0, *, state_constraints=(),
                      control_constraints=(), control_bounds=None, al: ALOptions | None = None,
                      options: Options | None = None, **overrides) -> Result:
    """Minimise cost.total(X, U) subject to X[t+1] = f(X[t], U[t]), X[0] = x0,
    h_j(X[k]) >= 0 for k = 1..N, g_j(U[k]) >= 0 for k = 0..N-1, and control_bounds.

    state_constraints: `SafetyFunction`s h of the state (`Ball`, `HalfSpace`,
    `QuadraticSafety`, `DefinedSafety`); control_constraints: the same kind of functions,
    of the control; control_bounds: as in `solve` (kept by the box QP). U0: [N, m] or a
    `Policy`, feasible or not (x_0 is given, so no constraint applies to it). al: the
    outer loop's settings (`ALOptions`); options / overrides: the inner solver's
    (`Options`; verbose also prints a line per outer iteration).

    Returns a `Result` of the original cost: iterations and timings summed over the
    inner solves, log their records one after the other, costs [outer] the cost after
    each outer iteration; info["constraints"]: the outer iterations,
    the largest violation, the final penalty rho, the multipliers lam_x [N+1, p] and
    lam_u [N, q], and min_h [p] (each h_j's smallest value over x_1..x_N).
    """
    al = ALOptions() if al is None else al
    if not isinstance(al, ALOptions):
        raise ValueError(f"al must be an ALOptions, got {al!r}")
    opts = Options() if options is None else options
    if not isinstance(opts, Options):
        raise ValueError(f"options must be an Options, got {options!r}")
    opts = opts.updated(**overrides) if overrides else opts
    U_start = np.asarray(U0.U if isinstance(U0, Policy) else U0)
    if U_start.ndim != 2 or U_start.shape[0] < 1:
        raise ValueError(f"U0 must have shape (N, {dynamics.m}), got {U_start.shape}")
    x_probe = np.asarray(x0, dtype=float).reshape(-1)
    if x_probe.shape != (dynamics.n,):
        raise ValueError(f"x0 must have shape ({dynamics.n},), got {np.shape(x0)}")
    state = _check_functions(state_constraints, x_probe, "state_constraints")
    control = _check_functions(control_constraints, np.asarray(U_start[0], dtype=float),
                               "control_constraints")
    aug = AugmentedCost(cost, state, control, U_start.shape[0], al.rho_init)
    t_start = time.perf_counter()
    timings = {"derivatives": 0.0, "backward": 0.0, "rollout": 0.0, "compile": 0.0}
    log, costs, guess, iterations = [], [], U0, 0
    violation, previous, tol = np.inf, np.inf, al.tol_cost_first
    converged, reason = False, "max_outer: outer iteration limit reached"
    for outer in range(1, al.max_outer + 1):
        inner = opts.updated(tol_cost=max(opts.tol_cost, tol))
        res = solve(dynamics, aug, x0, guess, control_bounds=control_bounds, options=inner)
        costs.append(float(cost.total(res.X, res.U)))
        for key in timings:
            timings[key] += res.timings.get(key, 0.0)
        iterations += res.iterations
        log.extend(res.log)
        violation = aug.violation(res.X, res.U)
        if opts.verbose:
            print(f"outer {outer}: {res.iterations} inner iterations, J {costs[-1]:.10g}, "
                  f"largest violation {violation:.3g}, rho {aug.rho:g}")
        if not np.isfinite(violation):
            reason = "constraints: the constraint values are not finite"
            break
        if violation <= al.tol_violation and inner.tol_cost <= opts.tol_cost and res.converged:
            converged, reason = True, f"constraints: satisfied to tol_violation ({res.reason})"
            break
        if violation > al.tol_violation and violation > al.progress * previous \
                and aug.rho * al.rho_factor > al.rho_max:
            reason = (f"rho_max: the penalty would pass {al.rho_max:g} with the largest "
                      f"violation at {violation:.3g}")
            break
        aug.update(res.X, res.U)                       # lam <- max(0, lam - rho c)
        if violation > al.tol_violation and violation > al.progress * previous:
            aug.rho *= al.rho_factor
        previous = violation
        tol = 0.0 if violation <= al.tol_violation else tol * al.tol_cost_factor
        guess = res.U
    timings["total"] = time.perf_counter() - t_start - timings["compile"]   # as in `solve`
    info = dict(res.info)
    info["constraints"] = {"outer_iterations": outer, "max_violation": violation,
                           "rho": aug.rho, "lam_x": aug.lam_x, "lam_u": aug.lam_u,
                           "min_h": aug.state_values(res.X)[1:].min(axis=0).tolist()}
    return Result(X=res.X, U=res.U, K=res.K, k=res.k, cost=costs[-1], costs=np.array(costs),
                  iterations=iterations, converged=converged, reason=reason, mu=res.mu,
                  timings=timings, log=log, info=info)

