"""`solve`: DDP / iLQR with regularization, line search and box control limits.

DDP is Jacobson and Mayne's ("Differential Dynamic Programming", 1970); the
regularization schedule, the line search and the stopping tests follow Tassa,
Erez and Todorov (IROS 2012), the control limits Tassa, Mansard and Todorov
("Control-Limited Differential Dynamic Programming", ICRA 2014). The loop is the
course sheet's Algorithm 2 (IADP with line search), one small function a phase:

1. `compute_direction`: the derivatives along the nominal trajectory (kept after
   a rejected step), then the backward pass; where some Q_uu fails
   lambda_min > xi, raise mu (eq. 20) and repeat;
2. `negligible_step`: stop when the feed-forward step is negligible;
3. `try_step`: roll out u_t = U_t + eps k_t + K_t (x_t - X_t) (eq. 19) for
   eps = 1 > ... > eps_M, accepting on the ratio of actual to expected reduction;
4. `accept_or_regularize`: accepted, lower mu; none accepted, raise mu;
5. `stopping_criterion`: the relative cost change, or mu past mu_max.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ._checks import (
    InfeasibleStart,
    ModelError,
    as_finite_array,
    check_memory,
    check_symmetric_block,
    finite_view,
)
from .backward import (
    BackwardResult,
    Expansion,
    backward_compiled,
    backward_pass,
    ensure_compiled,
    kernel_of_pattern,
    q_kernel,
)
from .models import Cost, Dynamics, check_entries
from .options import Options
from .policy import Policy
from .rollout import rollout


@dataclass
class IterationRecord:
    """One line of the solver log (also what `verbose` prints)."""

    iteration: int
    cost: float            # cost after this iteration
    expected: float        # expected reduction of the accepted (or last tried) step
    actual: float          # actual reduction (0 when rejected)
    eps: float             # accepted step size (0 when rejected)
    mu: float              # regularization used by this iteration's backward pass
    time_s: float          # wall time since solve() started
    accepted: bool
    gauss_newton: bool     # this iteration's backward pass dropped the second-order term


@dataclass
class IterationInfo:
    """What a callback receives: the record plus the policy and regularised Q_uu: [N, m, m]."""

    record: IterationRecord
    X: np.ndarray
    U: np.ndarray
    K: np.ndarray
    k: np.ndarray
    Q_uu: np.ndarray


@dataclass
class Result:
    """Outcome of `solve`.

    X: [N+1, n], U: [N, m] the final trajectory; K: [N, m, n], k: [N, m] the last
    backward pass's gains (u = U + k + K (x - X) about the previous nominal; as a
    tracking controller, `policy`); cost; costs: [iterations + 1] before the first and
    after every iteration; reason: why the solver stopped; timings: seconds in
    'derivatives', 'backward', 'rollout', 'total', and 'compile' (numba's compilation
    or cache loading before the clock started); info: the dynamics' optional
    ``summary(X, U)`` of the final trajectory (barrier states: the minimum of each h_i).
    """

    X: np.ndarray
    U: np.ndarray
    K: np.ndarray
    k: np.ndarray
    cost: float
    costs: np.ndarray
    iterations: int
    converged: bool
    reason: str
    mu: float
    timings: dict
    log: list = field(default_factory=list)
    info: dict = field(default_factory=dict)

    @property
    def policy(self) -> Policy:
        """The tracking policy u_t = U_t + K_t (x_t - X_t) (feed-forward already applied:
        k None)."""
        return Policy(self.X, self.U, self.K)


class _Mu:
    """The regularization schedule of Tassa et al.: one mu and one growing factor delta per
    agent, A of them (`solve` has one: float(mu) is its value). increase and decrease
    act on the agents `which` (all by default); exhausted() [A]: mu above mu_max."""

    def __init__(self, opts: Options, A: int = 1):
        self.o = opts
        self.value = np.full(A, float(opts.mu_init))
        self.delta = np.ones(A)

    def __float__(self) -> float:
        return float(self.value[0])

    def increase(self, which=slice(None)):
        o = self.o
        self.delta[which] = np.maximum(o.mu_factor, self.delta[which] * o.mu_factor)
        self.value[which] = np.maximum(o.mu_min, self.value[which] * self.delta[which])

    def decrease(self, which=slice(None)):
        o = self.o
        self.delta[which] = np.minimum(1.0 / o.mu_factor, self.delta[which] / o.mu_factor)
        v = self.value[which] * self.delta[which]
        self.value[which] = np.where(v > o.mu_min, v, 0.0)

    def exhausted(self) -> np.ndarray:
        return self.value > self.o.mu_max


@dataclass
class _Loop:
    """What the iterations carry: the problem, the nominal trajectory and its cost, its
    derivatives (None after an accepted step), the last gains, mu, the log."""

    dynamics: Dynamics
    cost: Cost
    x0: np.ndarray
    bounds: tuple | None
    opts: Options
    X: np.ndarray
    U: np.ndarray
    J: float
    mu: _Mu
    t_start: float
    timings: dict
    exp: Expansion | None = None
    K: np.ndarray | None = None
    k: np.ndarray | None = None
    use_gn: bool = True       # hybrid: a Gauss-Newton pass where Q_uu fails, while it pays
    costs: list = field(default_factory=list)
    log: list = field(default_factory=list)


@dataclass
class _Trial:
    """The outcome of one line search."""

    accepted: bool
    eps: float
    expected: float
    actual: float
    X: np.ndarray | None = None
    U: np.ndarray | None = None
    J: float = np.inf


def solve(dynamics: Dynamics, cost: Cost, x0, U0, *, control_bounds=None, callback=None,
          options: Options | None = None, **overrides) -> Result:
    """Minimise cost.total(X, U) subject to X[t+1] = dynamics.f(X[t], U[t]), X[0] = x0.

    x0: [n]. U0: [N, m] initial controls, or a `Policy` (X [N+1, n], U [N, m],
    K [N, m, n], k [N, m]) whose closed-loop rollout from x0 is the initial
    trajectory (the warm start of IADP(x0, K, k, N) and of recursive MPC).
    control_bounds: (lower, upper), each a scalar, [m] or [N, m]. callback:
    called with an `IterationInfo` after every iteration; returning True stops
    the solver. Options: an `Options`, and/or its fields as keywords
    (method=, regularization=, max_iter=, verbose=, ...).
    """
    opts = options or Options()
    if overrides:
        opts = opts.updated(**overrides)
    compile_s = 0.0   # numba's one-time compilation (backward pass, model): not in the timings
    if opts.compiled and backward_compiled is not None:
        compile_s = ensure_compiled() + dynamics.prepare() + (
            cost.prepare() if hasattr(cost, "prepare") else 0.0)
        t0 = time.perf_counter()
        if opts.q_kernel:
            q_kernel(dynamics)                    # the Q-block kernel, built or loaded once
        compile_s += time.perf_counter() - t0
    t_start = time.perf_counter()
    loop = _start(dynamics, cost, x0, U0, control_bounds, opts, t_start)
    loop.timings["compile"] = compile_s
    converged, reason = False, "max_iter: iteration limit reached"
    if opts.verbose:
        print(f"{'iter':>4} {'cost':>14} {'expected':>11} {'actual':>11} {'eps':>8} "
              f"{'mu':>9} {'pass':>4} {'time s':>8}")

    for it in range(1, opts.iteration_limit + 1):
        bp, gauss_newton = compute_direction(loop, it)
        if not bp.ok:
            reason = _not_finite(loop.exp, dynamics) or (
                f"mu_max: Q_uu stayed below lambda_min > xi at step {bp.failed_at} "
                f"up to mu = {opts.mu_max:g}")
            break
        if negligible_step(loop, bp):
            converged, reason = True, "step: feed-forward step below tol_step"
            break
        trial = try_step(loop, bp)
        J_old, mu_used = loop.J, float(loop.mu)
        accept_or_regularize(loop, trial, gauss_newton)
        record = _record(loop, it, trial, mu_used, gauss_newton)
        if callback is not None and callback(IterationInfo(record, loop.X, loop.U, bp.K, bp.k,
                                                           bp.Q_uu)):
            reason = "callback: stopped by the callback"
            break
        converged, why = stopping_criterion(loop, trial, J_old)
        if why:
            reason = why
            break

    info = dynamics.summary(loop.X, loop.U) if hasattr(dynamics, "summary") else {}
    loop.timings["total"] = time.perf_counter() - t_start
    return Result(X=loop.X, U=loop.U, K=loop.K, k=loop.k, cost=loop.J,
                  costs=np.array(loop.costs), iterations=len(loop.log), converged=converged,
                  reason=reason, mu=float(loop.mu), timings=loop.timings, log=loop.log,
                  info=info)


STOPS = {    # a Result's reason, before its colon, in words for a reader
    "step": "the feed-forward step fell below its tolerance",
    "cost": "the relative change of the cost fell below its tolerance",
    "max_iter": "it reached the iteration limit without converging",
    "mu_max": "the regularization reached its limit without a positive-definite Q_uu",
    "callback": "the caller stopped it",
    "residuals": "the primal and dual residuals fell below their tolerance",
    "constraints": "every constraint held to its tolerance and the last inner solve converged",
    "rho_max": "the penalty reached its limit with a constraint still violated",
    "max_outer": "it reached the outer iteration limit before every constraint held and the "
                 "inner solve converged",
}


def in_words(reason: str) -> str:
    """A Result's `reason` as a reader reads it ("the feed-forward step fell below ...")."""
    return STOPS.get(reason.split(":")[0], reason)


def _start(dynamics, cost, x0, U0, control_bounds, opts, t_start) -> _Loop:
    """Check the inputs and roll out the initial trajectory (from U0 or its policy)."""
    n, m = _dimensions(dynamics, cost)
    x0 = as_finite_array(x0, "x0", shape=(n,))
    if isinstance(U0, Policy):
        U0 = _checked_policy(U0, n, m, opts.check)
    else:
        U0 = as_finite_array(U0, "U0", ndim=2)
        if U0.shape[1] != m or U0.shape[0] < 1:
            raise ValueError(f"U0 must have shape (N, {m}) with N >= 1, got {U0.shape}")
    N = U0.U.shape[0] if isinstance(U0, Policy) else U0.shape[0]
    check_memory(N, n, m, "the horizon of U0")
    bounds = _check_bounds(control_bounds, N, m)
    X, U, finite = rollout(dynamics, x0, U0, 1.0, bounds, opts.compiled)
    if not finite:
        bad = int(np.argmax(~np.isfinite(X).all(axis=1)))
        raise InfeasibleStart(f"the initial rollout from x0 with U0 is not finite (first at "
                              f"step {bad})")
    J = cost.total(X, U)
    if not np.isfinite(J):
        raise InfeasibleStart(f"the cost of the initial trajectory is not finite (J = {J})")
    return _Loop(dynamics, cost, x0, bounds, opts, X, U, J, _Mu(opts), t_start,
                 {"derivatives": 0.0, "backward": 0.0, "rollout": 0.0}, K=np.zeros((N, m, n)),
                 k=np.zeros((N, m)), use_gn=opts.method != "ddp", costs=[J])


def compute_direction(loop: _Loop, it: int) -> tuple[BackwardResult, bool]:
    """Lines 3-4 of Algorithm 2: the derivatives along the nominal (kept after a rejected
    step), then the backward pass, raising mu (eq. 20) until every Q_uu passes
    lambda_min(Q_uu) > xi or mu passes mu_max. Returns (the pass, Gauss-Newton used);
    a pass that is ok updates the gains K, k."""
    opts = loop.opts
    if loop.exp is None:
        t0 = time.perf_counter()
        loop.exp = expand(loop.dynamics, loop.cost, loop.X, loop.U, opts.method,
                          first=it == 1, compiled=opts.compiled, scan=opts.check,
                          kernel=opts.q_kernel)
        loop.timings["derivatives"] += time.perf_counter() - t0
    t0 = time.perf_counter()
    while True:
        bp, gauss_newton = backward(loop.exp, float(loop.mu), opts, loop.bounds, loop.U,
                                    loop.k, loop.use_gn)
        if bp.ok:
            break
        loop.mu.increase()
        if loop.mu.exhausted()[0]:
            break
    loop.timings["backward"] += time.perf_counter() - t0
    if bp.ok:
        loop.K, loop.k = bp.K, bp.k
    return bp, gauss_newton


def negligible_step(loop: _Loop, bp: BackwardResult) -> bool:
    """Converged: no regularization left and Tassa's measure of the feed-forward step
    below tol_step."""
    return float(loop.mu) <= loop.opts.mu_min and step_size(bp.k, loop.U) < loop.opts.tol_step


def try_step(loop: _Loop, bp: BackwardResult) -> _Trial:
    """Lines 5-10 of Algorithm 2: roll out eq. 19 for eps = eps_1 = 1 > eps_2 > ... and
    accept the first whose actual reduction is more than accept_ratio of the expected
    -(eps dV_1 + eps^2 dV_2)."""
    t0 = time.perf_counter()
    nominal = Policy(loop.X, loop.U, bp.K, bp.k)
    trial = _Trial(False, 0.0, 0.0, 0.0)
    for eps in loop.opts.eps:
        expected = -(eps * bp.dV[0] + eps**2 * bp.dV[1])
        trial = _Trial(False, eps, expected, 0.0)
        Xn, Un, finite = rollout(loop.dynamics, loop.x0, nominal, eps, loop.bounds,
                                 loop.opts.compiled)
        with np.errstate(over="ignore", invalid="ignore"):   # a trial that blows up: rejected
            Jn = loop.cost.total(Xn, Un) if finite else np.inf
        if not np.isfinite(Jn):
            continue
        actual = loop.J - Jn
        ratio = actual / expected if expected > 0 else np.sign(actual)
        trial = _Trial(False, eps, expected, actual)
        if ratio > loop.opts.accept_ratio:
            trial = _Trial(True, eps, expected, actual, Xn, Un, Jn)
            break
    loop.timings["rollout"] += time.perf_counter() - t0
    return trial


def accept_or_regularize(loop: _Loop, trial: _Trial, gauss_newton: bool):
    """Accepted: the trial is the new nominal (its derivatives to be computed), mu
    decreases. Rejected: mu increases. Hybrid: no more Gauss-Newton passes once one is
    rejected or cuts J by less than hybrid_progress."""
    J_old = loop.J
    if trial.accepted:
        loop.X, loop.U, loop.J = trial.X, trial.U, trial.J
        loop.exp = None
        loop.mu.decrease()
    else:
        loop.mu.increase()
    if gauss_newton and loop.opts.method == "hybrid" and (
            not trial.accepted or J_old - loop.J < loop.opts.hybrid_progress * abs(J_old)):
        loop.use_gn = False      # Gauss-Newton stalls: DDP with regularization from here on


def stopping_criterion(loop: _Loop, trial: _Trial, J_old: float) -> tuple[bool, str]:
    """(converged, reason) after an iteration: the relative cost change of an accepted
    step below tol_cost, or no step accepted up to mu_max; ("", False) to go on."""
    if trial.accepted and abs(J_old - loop.J) <= loop.opts.tol_cost * abs(J_old):
        return True, "cost: relative cost change below tol_cost"
    if not trial.accepted and loop.mu.exhausted()[0]:
        return False, (f"mu_max: line search found no decrease (or only non-finite rollouts) "
                       f"up to mu = {loop.opts.mu_max:g}")
    return False, ""


def _record(loop: _Loop, it: int, trial: _Trial, mu_used: float, gauss_newton: bool):
    """The iteration's log line (printed when verbose)."""
    record = IterationRecord(it, loop.J, trial.expected,
                             trial.actual if trial.accepted else 0.0,
                             trial.eps if trial.accepted else 0.0, mu_used,
                             time.perf_counter() - loop.t_start, trial.accepted, gauss_newton)
    loop.log.append(record)
    loop.costs.append(loop.J)
    if loop.opts.verbose:
        print(f"{it:4d} {loop.J:14.8g} {record.expected:11.4g} {record.actual:11.4g} "
              f"{record.eps:8.4g} {mu_used:9.3g} {'GN' if gauss_newton else 'DDP':>4} "
              f"{record.time_s:8.3f}")
    return record


def backward(exp: Expansion, mu: float, options: Options, bounds=None, U=None, k_warm=None,
             use_gn=True) -> tuple[BackwardResult, bool]:
    """One backward pass by options.method; returns (BackwardResult, Gauss-Newton used).

    "hybrid" tries the full DDP pass and, where some Q_uu fails the test at
    this mu, takes the Gauss-Newton pass for this iteration instead (while
    `use_gn`). bounds, U, k_warm: as `backward_pass`.
    """
    def run(second_order):
        return backward_pass(exp, mu, options, second_order, bounds, U, k_warm)

    if options.method == "ilqr":
        return run(False), True
    bp = run(True)
    if bp.ok or options.method == "ddp" or not use_gn:
        return bp, False
    return run(False), True


def step_size(k, U):
    """Tassa's measure of the feed-forward step: mean_t max_i |k_t,i| / (|u_t,i| + 1)."""
    r = np.abs(U)
    r += 1.0
    np.divide(np.abs(k), r, out=r)
    return float(r.max(axis=1).sum()) / r.shape[0]


def expand(dynamics: Dynamics, cost: Cost, X, U, method: str, first=False,
           compiled=True, scan=True, kernel=True) -> Expansion:
    """All derivatives along X [N+1, n], U [N, m], batched over the horizon; the second
    derivatives of the dynamics unless method is "ilqr". first: also check their shapes
    (the first iteration) and, with scan, that they are finite and the Hessians
    symmetric. kernel: give the compiled pass the model's Q-block kernel (`q_kernel`)."""
    N, m = U.shape
    n = X.shape[1]
    Xr = X[:-1]
    f_x, f_u, T_index, T_values = dynamics.derivatives(Xr, U, method != "ilqr", compiled)
    l_x, l_u, l_xx, l_ux, l_uu = cost.running_derivatives(Xr, U)
    lN_x, lN_xx = cost.terminal_derivatives(X[-1])
    if first:
        _check_derivatives(dynamics, N, n, m, f_x, f_u, l_x, l_u, l_xx, l_ux, l_uu, lN_x, lN_xx,
                           getattr(cost, "hint", ""), scan)
    if method != "ilqr":
        if first:
            check_entries(T_index, T_values, N, n, m, _name(dynamics))
            if scan and not np.all(np.isfinite(T_values)):
                raise ValueError(_not_finite_message(dynamics, "the second derivatives",
                                                     T_values, T_index))
        T_index, T_values = np.asarray(T_index, dtype=np.int64), np.asarray(T_values, dtype=float)
    q = None
    if compiled and kernel and kernel_of_pattern is not None:   # numba: the Q-block kernel
        q = q_kernel(dynamics)
        if first and scan and q is not None:
            _check_pattern(dynamics, f_x, f_u)
    return Expansion(l_x, l_u, l_xx, l_ux, l_uu, f_x, f_u, np.asarray(lN_x, float),
                     np.asarray(lN_xx, float), T_index, T_values, q)


def _check_pattern(dynamics, f_x, f_u):
    """That f_x, f_u [N, n, .] are zero wherever the model's `jacobian_pattern` says so."""
    pattern = dynamics.jacobian_pattern()
    outside = np.concatenate([np.any(f_x != 0, axis=0), np.any(f_u != 0, axis=0)],
                             axis=1) & ~pattern
    if outside.any():
        i, j = np.argwhere(outside)[0]
        step = int(np.argmax(np.concatenate([f_x, f_u], axis=2)[:, i, j] != 0))
        names = getattr(dynamics, "state_names", None)
        what = f" (d {names[i]}+ / d {names[j]})" if names and j < len(names) else ""
        raise ModelError(f"{_name(dynamics)}: jacobian_pattern() says entry ({i}, {j}) of "
                         f"[f_x, f_u]{what} is zero everywhere, but it is not at step {step}")


def _name(dynamics) -> str:
    return getattr(dynamics, "name", None) or type(dynamics).__name__


def _not_finite_message(dynamics, what, values, index=None) -> str:
    """Where `values` [N, ...] first is not finite, said with the model's state names."""
    bad = np.argwhere(~np.isfinite(values))[0]
    names = getattr(dynamics, "state_names", None)
    row = int(index[bad[1]][0]) if index is not None else (int(bad[1]) if len(bad) > 1 else None)
    where = f", output {row}" + (f" ({names[row]})" if names and row is not None else "") \
        if row is not None else ""
    return (f"{what} of {_name(dynamics)}: not finite at step {bad[0]}{where}; the model is not "
            f"differentiable there (or overflows){getattr(dynamics, 'hint', '')}")


def _not_finite(exp: Expansion, dynamics) -> str | None:
    """A reason naming the derivatives that are not finite, or None when all are."""
    for what, values, index in (("f_x", exp.f_x, None), ("f_u", exp.f_u, None),
                                ("the second derivatives", exp.T_values, exp.T_index)):
        if values is not None and not np.all(np.isfinite(values)):
            return "derivatives: " + _not_finite_message(dynamics, what, values, index)
    for what, values in (("l_x", exp.l_x), ("l_u", exp.l_u), ("l_xx", exp.l_xx),
                         ("l_ux", exp.l_ux), ("l_uu", exp.l_uu)):
        if not np.all(np.isfinite(values)):
            step = int(np.argwhere(~np.isfinite(values))[0][0])
            return f"derivatives: {what} from the cost is not finite at step {step}"
    for what, values in (("l_x", exp.Vx_N), ("l_xx", exp.Vxx_N)):
        if not np.all(np.isfinite(values)):
            return f"derivatives: the terminal {what} from the cost is not finite"
    return None


def _check_derivatives(dynamics, N, n, m, f_x, f_u, l_x, l_u, l_xx, l_ux, l_uu, lN_x, lN_xx,
                       cost_hint="", scan=True):
    """Shapes always (the compiled pass reads by them); with scan, finite values and
    symmetric Hessians too."""
    got = {"f_x": f_x, "f_u": f_u, "l_x": l_x, "l_u": l_u, "l_xx": l_xx, "l_ux": l_ux,
           "l_uu": l_uu, "terminal l_x": lN_x, "terminal l_xx": lN_xx}
    expected = ((N, n, n), (N, n, m), (N, n), (N, m), (N, n, n), (N, m, n), (N, m, m), (n,),
                (n, n))
    for (name, arr), shape in zip(got.items(), expected):
        arr = np.asarray(arr)
        if arr.shape != shape:
            raise ValueError(f"{name} from the model has shape {arr.shape}, expected {shape}")
        if scan and not np.all(np.isfinite(arr)):
            if name in ("f_x", "f_u"):
                raise ValueError(_not_finite_message(dynamics, name, arr))
            raise ValueError(f"{name} from the cost is not finite along the initial "
                             f"trajectory{cost_hint}")
    for name in ("l_xx", "l_uu", "terminal l_xx") if scan else ():   # first and last step
        block = np.asarray(got[name])
        check_symmetric_block(block if block.ndim == 2 else block[[0, -1]], name,
                              rtol=1e-7, atol=1e-10)


def _dimensions(dynamics, cost):
    for obj, what in ((dynamics, "dynamics"), (cost, "cost")):
        for attr in ("n", "m"):
            value = getattr(obj, attr, None)
            if not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{what}.{attr} must be a positive integer, "
                                 f"got {value!r}")
    if (dynamics.n, dynamics.m) != (cost.n, cost.m):
        raise ValueError(f"dynamics (n, m) = {(dynamics.n, dynamics.m)} does not match "
                         f"cost (n, m) = {(cost.n, cost.m)}")
    return int(dynamics.n), int(dynamics.m)


def _checked_policy(policy: Policy, n, m, scan=True) -> Policy:
    """The warm-start policy with its arrays checked (float, shaped, and finite unless not
    `scan`; read only, so the caller's are not copied when they are float arrays already)."""
    U = finite_view(policy.U, "U0.U", ndim=2, scan=scan)
    N = U.shape[0]
    if U.shape[1] != m or N < 1:
        raise ValueError(f"U0.U must have shape (N, {m}), got {U.shape}")
    k = None if policy.k is None else finite_view(policy.k, "U0.k", shape=(N, m), scan=scan)
    return Policy(finite_view(policy.X, "U0.X", shape=(N + 1, n), scan=scan), U,
                  finite_view(policy.K, "U0.K", shape=(N, m, n), scan=scan), k,
                  policy.difference, policy.bounds)


def _check_bounds(control_bounds, N, m):
    """(lower, upper) broadcast to [N, m] each, or None."""
    if control_bounds is None:
        return None
    if not (isinstance(control_bounds, (tuple, list)) and len(control_bounds) == 2):
        raise ValueError(f"control_bounds must be a pair (lower, upper), got {control_bounds!r}")
    out = []
    for name, b in zip(("lower", "upper"), control_bounds):
        arr = np.array(b, dtype=float)
        if np.isnan(arr).any():
            raise ValueError(f"control_bounds {name} contains NaN: {arr}")
        try:
            out.append(np.array(np.broadcast_to(arr, (N, m))))
        except ValueError:
            raise ValueError(f"control_bounds {name} must be a scalar, ({m},) or ({N}, {m}); "
                             f"got shape {arr.shape}") from None
    lower, upper = out
    if np.any(lower > upper):
        i = np.argwhere(lower > upper)[0]
        raise ValueError(f"control_bounds lower > upper at step {i[0]}, control {i[1]}: "
                         f"{lower[tuple(i)]} > {upper[tuple(i)]}")
    return lower, upper
