"""`solve`: DDP / iLQR with regularization, line search and box control limits; `iterate`:
the same loop for A agents at once.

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

Every phase works on arrays with a leading agent axis (X [A, N+1, n], U [A, N, m], mu [A])
and a `live` mask: an agent that converged or failed stops moving, the others go on. `solve`
is one agent; `core_ddp.agents.solve_agents` (the robots of a consensus) is A of one model,
each with its own cost. One backward pass (numpy batched over the agents, or the compiled
one agent by agent), one rollout and one regularization schedule serve both.
"""

from __future__ import annotations

import math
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
    backward_agents,
    backward_compiled,
    backward_pass,
    ensure_compiled,
    kernel_of_pattern,
    q_kernel,
)
from .models import Cost, Dynamics, check_entries
from .options import Options
from .policy import Policy
from .rollout import rollout, rollout_compiled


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
    non_finite: int = 0    # line-search trials rejected as not finite (unsafe, overflowed)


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

    X: [N+1, n], U: [N, m] the final trajectory; K: [N, m, n], k: [N, m] the last backward
    pass's gains (u = U + k + K (x - X) about the previous nominal; as a tracking
    controller, `policy`); cost; costs: [iterations + 1] before the first and after every
    iteration; reason: why the solver stopped; timings: seconds in 'derivatives',
    'backward', 'rollout', 'total', and 'compile' (numba's compilation or cache loading
    before the clock started); info: the dynamics' optional ``summary(X, U)`` of the final
    trajectory (barrier states: the minimum of each h_i).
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
    agent, A of them (`solve` has one: float(mu) is its value); increase, decrease and
    exhausted (mu above mu_max) act on one agent a."""

    def __init__(self, opts: Options, A: int = 1):
        self.o = opts
        self.value = [float(opts.mu_init)] * A
        self.delta = [1.0] * A

    def __float__(self) -> float:
        return self.value[0]

    def increase(self, a: int):
        o = self.o
        if o.regularization == "none":          # nothing to raise: the solve ends here
            self.value[a] = math.inf
            return
        self.delta[a] = max(o.mu_factor, self.delta[a] * o.mu_factor)
        self.value[a] = max(o.mu_min, self.value[a] * self.delta[a])

    def decrease(self, a: int):
        o = self.o
        self.delta[a] = min(1.0 / o.mu_factor, self.delta[a] / o.mu_factor)
        v = self.value[a] * self.delta[a]
        self.value[a] = v if v > o.mu_min else 0.0

    def exhausted(self, a: int) -> bool:
        return self.value[a] > self.o.mu_max


class _Each:
    """One `Cost` as the costs of agents that all share it (the one agent of `solve`, the
    rows of its line search): `select`, `totals` [A] and `derivatives`, each part a list of
    the agents' arrays."""

    def __init__(self, cost: Cost):
        self.cost = cost
        self.hint = getattr(cost, "hint", "")

    def select(self, agents) -> "_Each":
        return self

    def totals(self, X, U) -> np.ndarray:
        return np.array([self.cost.total(x, u) for x, u in zip(X, U)], dtype=float)

    def derivatives(self, X, U) -> tuple:
        rows = [tuple(self.cost.running_derivatives(x[:-1], u))
                + tuple(self.cost.terminal_derivatives(x[-1])) for x, u in zip(X, U)]
        return tuple(list(part) for part in zip(*rows))


@dataclass
class _Loop:
    """What the iterations carry for A agents (`solve`: A = 1), agent by agent: the problem
    (one model, the agents' costs, x0 [A, n], bounds (lower [N, m], upper [N, m]) or None);
    each nominal X_a [N+1, n], U_a [N, m], its cost J_a, its derivatives (absent after an
    accepted step), its last gains K_a [N, m, n], k_a [N, m], its mu, whether it goes on
    (`live`), converged and why it stopped, its costs and log: one list entry per agent,
    so that an accepted step or a new gain replaces a reference, not a copy."""

    dynamics: Dynamics
    costs: object
    x0: np.ndarray
    bounds: tuple | None
    opts: Options
    X: list
    U: list
    J: list
    mu: _Mu
    t_start: float
    timings: dict
    K: list
    k: list
    use_gn: list        # hybrid: a Gauss-Newton pass where Q_uu fails, while it pays
    live: list
    converged: list
    reasons: list
    costs_log: list
    log: list
    exp: dict = field(default_factory=dict)

    @property
    def eps_groups(self) -> list:
        """The line search's step sizes in the groups rolled out together: eps_batch at once
        in numpy (rows of one rollout), one by one compiled or for a model of time."""
        b = 1 if getattr(self.dynamics, "timed", False) else self.opts.eps_batch
        if self.opts.compiled and rollout_compiled is not None:
            if self.dynamics.compiled_step() is not None:
                b = 1
        return [self.opts.eps[i:i + b] for i in range(0, len(self.opts.eps), b)]

    def rows(self, arrays: list, agents: list) -> np.ndarray:
        """The agents' entries of `arrays` stacked [len(agents), ...] (one agent: a view)."""
        if len(agents) == 1:
            return arrays[agents[0]][None]
        return np.stack([arrays[a] for a in agents])


@dataclass
class _Trial:
    """The outcome of one agent's line search."""

    accepted: bool
    eps: float
    expected: float
    actual: float
    non_finite: int = 0     # trials before it whose rollout was not finite


def solve(dynamics: Dynamics, cost: Cost, x0, U0, *, control_bounds=None, callback=None,
          options: Options | None = None, **overrides) -> Result:
    """Minimise cost.total(X, U) subject to X[t+1] = dynamics.f(X[t], U[t]), X[0] = x0.

    x0: [n]. U0: [N, m] initial controls, or a `Policy` (X [N+1, n], U [N, m], K [N, m, n],
    k [N, m]) whose closed-loop rollout from x0 is the initial trajectory (the warm start of
    IADP(x0, K, k, N) and of recursive MPC). control_bounds: (lower, upper), each a scalar,
    [m] or [N, m]. callback: called with an `IterationInfo` after every iteration; returning
    True stops the solver. Options: an `Options`, and/or its fields as keywords (method=,
    regularization=, max_iter=, verbose=, ...). This is `iterate` with one agent.
    """
    opts = options or Options()
    if overrides:
        opts = opts.updated(**overrides)
    n, m = _dimensions(dynamics, cost)
    x0 = as_finite_array(x0, "x0", shape=(n,))
    if isinstance(U0, Policy):
        U0 = _checked_policy(U0, n, m, opts.check)
        warm = Policy(U0.X[None], U0.U[None], U0.K[None], None if U0.k is None else U0.k[None],
                      U0.difference, U0.bounds)
    else:
        U0 = as_finite_array(U0, "U0", ndim=2)
        if U0.shape[1] != m or U0.shape[0] < 1:
            raise ValueError(f"U0 must have shape (N, {m}) with N >= 1, got {U0.shape}")
        warm = U0[None]
    N = U0.U.shape[0] if isinstance(U0, Policy) else U0.shape[0]
    check_memory(N, n, m, "the horizon of U0")
    bounds = _check_bounds(control_bounds, N, m)
    loop = iterate(dynamics, _Each(cost), x0[None], warm, bounds, opts, callback)
    X, U = loop.X[0], loop.U[0]
    info = dynamics.summary(X, U) if hasattr(dynamics, "summary") else {}
    return Result(X=X, U=U, K=loop.K[0], k=loop.k[0], cost=loop.J[0],
                  costs=np.array(loop.costs_log[0]), iterations=len(loop.log[0]),
                  converged=loop.converged[0], reason=loop.reasons[0], mu=float(loop.mu),
                  timings=loop.timings, log=loop.log[0], info=info)


def iterate(dynamics: Dynamics, costs, x0, U0, bounds, opts: Options, callback=None) -> _Loop:
    """Algorithm 2 for A agents at once, each with its own mu, line search and stop.

    costs: the agents' costs (`select(agents)`, `totals(X, U)` [A] and `derivatives`, each
    with the agent axis first: `_Each`, `core_ddp.agents.AgentCosts`); x0: [A, n], checked;
    U0: [A, N, m] or a `Policy` with the agent axis first, checked; bounds: (lower [N, m],
    upper [N, m]) or None, checked. The phases below run over the agents still live;
    an agent that converged or failed stops moving and the others go on. callback: as
    `solve` (one agent)."""
    compile_s = 0.0   # numba's one-time compilation (backward pass, model): not in the timings
    if opts.compiled and backward_compiled is not None:
        cost = getattr(costs, "cost", None)
        compile_s = ensure_compiled() + dynamics.prepare() + (
            cost.prepare() if hasattr(cost, "prepare") else 0.0)
        t0 = time.perf_counter()
        if opts.q_kernel:
            q_kernel(dynamics)                    # the Q-block kernel, built or loaded once
        compile_s += time.perf_counter() - t0
    t_start = time.perf_counter()
    loop = _start(dynamics, costs, x0, U0, bounds, opts, t_start)
    loop.timings["compile"] = compile_s
    if opts.verbose:
        print(f"{'iter':>4} {'cost':>14} {'expected':>11} {'actual':>11} {'eps':>8} "
              f"{'mu':>9} {'pass':>4} {'time s':>8}")
    for it in range(1, opts.iteration_limit + 1):
        passes = compute_direction(loop, it)
        for a, (bp, _) in passes.items():
            if not bp.ok:
                _stop(loop, a, False, _not_finite(loop.exp[a], dynamics) or (
                    f"{_stop_key(opts)}: Q_uu stayed below lambda_min > xi at step "
                    f"{bp.failed_at} {_up_to(opts)}"))
            elif negligible_step(loop, a, bp):
                _stop(loop, a, True, "step: feed-forward step below tol_step")
        searching = [a for a in passes if loop.live[a]]
        if not searching:
            break
        J_old, mu_used = list(loop.J), list(loop.mu.value)
        trials = try_step(loop, searching, passes)
        accept_or_regularize(loop, trials, passes)
        records = [_record(loop, a, it, trials[a], mu_used[a], passes[a][1]) for a in searching]
        if callback is not None:
            bp = passes[0][0]
            if callback(IterationInfo(records[0], loop.X[0], loop.U[0], bp.K, bp.k, bp.Q_uu)):
                _stop(loop, 0, False, "callback: stopped by the callback")
                break
        stopping_criterion(loop, trials, J_old)
        if not any(loop.live):
            break
    loop.timings["total"] = time.perf_counter() - t_start
    return loop


STOPS = {    # a Result's reason, before its colon, in words for a reader
    "step": "the feed-forward step fell below its tolerance",
    "cost": "the relative change of the cost fell below its tolerance",
    "max_iter": "it reached the iteration limit without converging",
    "mu_max": "the regularization reached its limit without a positive-definite Q_uu",
    "unregularized": "without regularization, the first failed backward pass or line search "
                     "ended it",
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


def _start(dynamics, costs, x0, U0, bounds, opts, t_start) -> _Loop:
    """Roll out the initial trajectories (from U0 or its policy; a policy whose X already is
    the rollout of its U is kept) and their costs."""
    A, n = x0.shape
    warm = U0 if isinstance(U0, Policy) else None
    U_bar = warm.U if warm is not None else U0
    N, m = U_bar.shape[1], U_bar.shape[2]
    if warm is not None and _is_trajectory(dynamics, x0, warm, bounds):
        X, U, finite = np.array(warm.X, dtype=float), np.array(U_bar, dtype=float), [True] * A
    else:
        X, U, finite = rollout(dynamics, x0, U0, 1.0, bounds, opts.compiled)
    if not all(finite):
        a = int(np.argmin(finite))
        bad = int(np.argmax(~np.isfinite(X[a]).all(axis=1)))
        who = "" if A == 1 else f" of agent {a}"
        raise InfeasibleStart(f"the initial rollout{who} from x0 with U0 is not finite (first "
                              f"at step {bad})")
    J = [float(j) for j in costs.totals(X, U)]
    for a, j in enumerate(J):
        if not math.isfinite(j):
            who = "" if A == 1 else f" of agent {a}"
            raise InfeasibleStart(f"the cost of the initial trajectory{who} is not finite "
                                  f"(J = {j})")
    K, k = np.zeros((N, m, n)), np.zeros((N, m))
    return _Loop(dynamics, costs, x0, bounds, opts, list(X), list(U), J, _Mu(opts, A), t_start,
                 {"derivatives": 0.0, "backward": 0.0, "rollout": 0.0}, K=[K] * A, k=[k] * A,
                 use_gn=[opts.method != "ddp"] * A, live=[True] * A, converged=[False] * A,
                 reasons=["max_iter: iteration limit reached"] * A,
                 costs_log=[[j] for j in J], log=[[] for _ in range(A)])


def _is_trajectory(dynamics, x0, warm: Policy, bounds, rtol=1e-12) -> bool:
    """Whether the warm start's X [A, N+1, n] is the rollout of its U [A, N, m] (within
    bounds, no step k, no state difference) from x0 [A, n] to rtol of each state's size,
    checked in one batch of f over every step: the warm start from the agents' last plans
    (a consensus's), which a rollout would give back."""
    if warm.k is not None or warm.bounds is not None or getattr(dynamics, "timed", False):
        return False
    X, U = np.asarray(warm.X, dtype=float), np.asarray(warm.U, dtype=float)
    A, N, m = U.shape
    if (X[:, 0] != x0).any() or (bounds is not None and (
            np.any(U < bounds[0]) or np.any(U > bounds[1]))):
        return False
    with np.errstate(all="ignore"):
        Y = dynamics.f(X[:, :N].reshape(A * N, -1), U.reshape(A * N, m)).reshape(X[:, 1:].shape)
    return bool(np.all(np.abs(Y - X[:, 1:]) <= rtol * (1.0 + np.abs(X[:, 1:]))))


def _stop_key(opts: Options) -> str:
    return "unregularized" if opts.regularization == "none" else "mu_max"


def _up_to(opts: Options) -> str:
    """How far mu went before a stop at mu_max, in its reason."""
    return "without regularization" if opts.regularization == "none" else \
        f"up to mu = {opts.mu_max:g}"


def _stop(loop: _Loop, a: int, converged: bool, reason: str):
    loop.live[a], loop.converged[a], loop.reasons[a] = False, converged, reason


def compute_direction(loop: _Loop, it: int) -> dict:
    """Lines 3-4 of Algorithm 2 for every live agent: the derivatives along its nominal
    (kept after a rejected step; the agents whose nominal moved in one batch), then the
    backward pass, raising the agent's mu (eq. 20) until every Q_uu passes lambda_min(Q_uu)
    > xi or mu passes mu_max. Returns {agent: (its pass, Gauss-Newton used)}; a pass that
    is ok updates the agent's gains K, k."""
    opts = loop.opts
    live = [a for a, on in enumerate(loop.live) if on]
    moved = [a for a in live if a not in loop.exp]
    if moved:
        t0 = time.perf_counter()
        loop.exp.update(zip(moved, expand(
            loop.dynamics, loop.costs.select(moved), loop.rows(loop.X, moved),
            loop.rows(loop.U, moved), opts.method, first=it == 1, compiled=opts.compiled,
            scan=opts.check, kernel=opts.q_kernel)))
        loop.timings["derivatives"] += time.perf_counter() - t0
    t0 = time.perf_counter()
    passes = {}
    second = {a: opts.method != "ilqr" for a in live}     # hybrid: the full pass first
    todo = live
    while todo:
        results = _passes(loop, todo, second)
        retry = []
        for a in todo:
            bp = results[a]
            if bp.ok:
                passes[a] = (bp, not second[a])
            elif second[a] and opts.method == "hybrid" and loop.use_gn[a]:
                second[a] = False                # where it fails, Gauss-Newton at this mu
                retry.append(a)
            else:
                loop.mu.increase(a)
                if loop.mu.exhausted(a):
                    passes[a] = (bp, not second[a])
                else:
                    second[a] = opts.method != "ilqr"
                    retry.append(a)
        todo = retry
    loop.timings["backward"] += time.perf_counter() - t0
    for a, (bp, _) in passes.items():
        if bp.ok:
            loop.K[a], loop.k[a] = bp.K, bp.k
    return passes


def _passes(loop: _Loop, agents: list, second: dict) -> dict:
    """One backward pass of each agent in `agents` at its own mu: compiled agent by agent,
    else the agents of one order (with or without the DDP term) batched in numpy."""
    opts, exp, mu = loop.opts, loop.exp, loop.mu.value
    if opts.compiled and backward_compiled is not None:
        return {a: backward_pass(exp[a], mu[a], opts, second[a], loop.bounds, loop.U[a],
                                 loop.k[a]) for a in agents}
    results = {}
    for order in (True, False):
        group = [a for a in agents if second[a] == order]
        if group:
            results.update(zip(group, backward_agents(
                [exp[a] for a in group], [mu[a] for a in group], opts, order, loop.bounds,
                loop.rows(loop.U, group), loop.rows(loop.k, group))))
    return results


def negligible_step(loop: _Loop, a: int, bp: BackwardResult) -> bool:
    """Converged: no regularization left and Tassa's measure of agent a's feed-forward step
    below tol_step."""
    return loop.mu.value[a] <= loop.opts.mu_min and \
        step_size(bp.k, loop.U[a]) < loop.opts.tol_step


def try_step(loop: _Loop, searching: list, passes: dict) -> dict:
    """Lines 5-10 of Algorithm 2 for the agents `searching`: roll out eq. 19 for eps =
    eps_1 = 1 > eps_2 > ... and accept each agent's first step whose actual reduction is
    more than accept_ratio of the expected -(eps dV_1 + eps^2 dV_2). Compiled, one step size
    at a time; in numpy eps_batch at a time, each (agent, step size) a row of one rollout.
    An accepted trial is the agent's new nominal (X, U, J). Returns {agent: _Trial}."""
    t0 = time.perf_counter()
    opts = loop.opts
    trials = {}
    for eps in loop.eps_groups:
        if not searching:
            break
        agents = [a for a in searching for _ in eps]             # an agent's rows, by eps
        Xt, Ut, finite = rollout(loop.dynamics, loop.x0[agents], Policy(
            loop.rows(loop.X, agents), loop.rows(loop.U, agents), loop.rows(loop.K, agents),
            loop.rows(loop.k, agents)), np.array(eps * len(searching)), loop.bounds, opts.compiled)
        with np.errstate(over="ignore", invalid="ignore"):       # a trial that blows up
            if finite.all():
                Jt = loop.costs.select(agents).totals(Xt, Ut)
            else:
                Jt = np.full(len(agents), np.inf)
                if finite.any():
                    Jt[finite] = loop.costs.select(np.array(agents)[finite]).totals(
                        Xt[finite], Ut[finite])
        still, row = [], 0
        for a in searching:
            dV1, dV2 = passes[a][0].dV
            J, accepted = loop.J[a], False
            for step in eps:
                expected = -(step * dV1 + step**2 * dV2)
                J_new = float(Jt[row])
                row += 1
                if accepted:
                    continue
                bad = trials[a].non_finite if a in trials else 0
                if not math.isfinite(J_new):                     # rejected
                    trials[a] = _Trial(False, step, expected, 0.0, bad + 1)
                    continue
                actual = J - J_new
                ratio = actual / expected if expected > 0 else np.sign(actual)
                accepted = bool(ratio > opts.accept_ratio)
                trials[a] = _Trial(accepted, step, expected, actual, bad)
                if accepted:                                     # the largest step accepted
                    loop.X[a], loop.U[a], loop.J[a] = Xt[row - 1], Ut[row - 1], J_new
            if not accepted:
                still.append(a)
        searching = still
    loop.timings["rollout"] += time.perf_counter() - t0
    return trials


def accept_or_regularize(loop: _Loop, trials: dict, passes: dict):
    """Accepted: the trial is the agent's new nominal (its derivatives to be computed), its
    mu decreases. Rejected: its mu increases. Hybrid: no more Gauss-Newton passes for an
    agent once one is rejected or cuts J by less than hybrid_progress."""
    for a, trial in trials.items():
        J_old = loop.costs_log[a][-1]    # before this iteration
        if trial.accepted:
            loop.exp.pop(a, None)
            loop.mu.decrease(a)
        else:
            loop.mu.increase(a)
        if passes[a][1] and loop.opts.method == "hybrid" and (
                not trial.accepted or J_old - loop.J[a] < loop.opts.hybrid_progress * abs(J_old)):
            loop.use_gn[a] = False   # Gauss-Newton stalls: DDP with regularization from here on


def stopping_criterion(loop: _Loop, trials: dict, J_old: list):
    """Each agent's stop after an iteration: the relative cost change of an accepted step
    below tol_cost (converged), or no step accepted up to mu_max."""
    for a, trial in trials.items():
        if not loop.live[a]:
            continue
        if trial.accepted and abs(J_old[a] - loop.J[a]) <= loop.opts.tol_cost * abs(J_old[a]):
            _stop(loop, a, True, "cost: relative cost change below tol_cost")
        elif not trial.accepted and loop.mu.exhausted(a):
            _stop(loop, a, False, f"{_stop_key(loop.opts)}: line search found no decrease "
                                  f"(or only non-finite rollouts) {_up_to(loop.opts)}")


def _record(loop: _Loop, a: int, it: int, trial: _Trial, mu_used: float, gauss_newton: bool):
    """Agent a's log line of the iteration (printed when verbose)."""
    J = loop.J[a]
    record = IterationRecord(it, J, trial.expected, trial.actual if trial.accepted else 0.0,
                             trial.eps if trial.accepted else 0.0, mu_used,
                             time.perf_counter() - loop.t_start, trial.accepted,
                             gauss_newton, trial.non_finite)
    loop.log[a].append(record)
    loop.costs_log[a].append(J)
    if loop.opts.verbose:
        who = f"{a:3d} " if len(loop.log) > 1 else ""
        print(f"{who}{it:4d} {J:14.8g} {record.expected:11.4g} {record.actual:11.4g} "
              f"{record.eps:8.4g} {mu_used:9.3g} {'GN' if gauss_newton else 'DDP':>4} "
              f"{record.time_s:8.3f}")
    return record


def step_size(k, U):
    """Tassa's measure of the feed-forward step: mean_t max_i |k_t,i| / (|u_t,i| + 1) of k,
    U [N, m] (worked on [m, N] copies: numpy's max over a short last axis is slow)."""
    r = np.abs(U.T, order="C")
    r += 1.0
    np.divide(np.abs(k.T), r, out=r)
    return float(r.max(axis=0).sum()) / r.shape[1]


def expand(dynamics: Dynamics, costs, X, U, method: str, first=False, compiled=True,
           scan=True, kernel=True):
    """All derivatives along X [N+1, n], U [N, m] of a `Cost` (one Expansion), or along A
    agents' X [A, N+1, n], U [A, N, m] of their costs (`iterate`; a list of A), batched over
    the agents and the horizon; the second derivatives of the dynamics unless method is
    "ilqr". first: also check their shapes (the first iteration) and, with scan, that they
    are finite and the Hessians symmetric. kernel: give the compiled pass the model's
    Q-block kernel (`q_kernel`)."""
    one = np.ndim(X) == 2
    if one:
        costs, X, U = _Each(costs), np.asarray(X)[None], np.asarray(U)[None]
    A, N, m = U.shape
    n = X.shape[2]
    second = method != "ilqr"
    f_x, f_u, T_index, T_values = dynamics.derivatives(X[:, :N].reshape(A * N, n),
                                                       U.reshape(A * N, m), second, compiled)
    parts = costs.derivatives(X, U)  # l_x, l_u, l_xx, l_ux, l_uu, lN_x, lN_xx: by agent
    if first:
        _check_derivatives(dynamics, A, N, n, m, f_x, f_u, parts,
                           getattr(costs, "hint", ""), scan)
    if second:
        if first:
            check_entries(T_index, T_values, A * N, n, m, _name(dynamics))
            if scan and not np.all(np.isfinite(T_values)):
                raise ValueError(_not_finite_message(dynamics, "the second derivatives",
                                                     T_values, T_index))
        T_index = np.asarray(T_index, dtype=np.int64)
        T_values = np.asarray(T_values, dtype=float).reshape(A, N, -1)
    q = None
    if compiled and kernel and kernel_of_pattern is not None:   # numba: the Q-block kernel
        q = q_kernel(dynamics)
        if first and scan and q is not None:
            _check_pattern(dynamics, f_x, f_u)
    f_x, f_u = np.asarray(f_x).reshape(A, N, n, n), np.asarray(f_u).reshape(A, N, n, m)
    l_x, l_u, l_xx, l_ux, l_uu, lN_x, lN_xx = parts
    out = [Expansion(l_x[a], l_u[a], l_xx[a], l_ux[a], l_uu[a], f_x[a], f_u[a],
                     np.asarray(lN_x[a], float), np.asarray(lN_xx[a], float),
                     T_index if second else None, T_values[a] if second else None, q)
           for a in range(A)]
    return out[0] if one else out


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


def _check_derivatives(dynamics, A, N, n, m, f_x, f_u, parts, cost_hint="", scan=True):
    """Shapes always (the compiled pass reads by them): f_x [A N, n, n], f_u [A N, n, m] and
    each agent's cost parts (l_x, l_u, l_xx, l_ux, l_uu, lN_x, lN_xx); with scan, finite
    values and symmetric Hessians too."""
    names = ("l_x", "l_u", "l_xx", "l_ux", "l_uu", "terminal l_x", "terminal l_xx")
    expected = ((N, n), (N, m), (N, n, n), (N, m, n), (N, m, m), (n,), (n, n))
    checks = [("f_x", np.asarray(f_x), (A * N, n, n)), ("f_u", np.asarray(f_u), (A * N, n, m))]
    checks += [(name, np.asarray(part[a]), shape) for a in range(A)
               for name, part, shape in zip(names, parts, expected)]
    for name, arr, shape in checks:
        if arr.shape != shape:
            raise ValueError(f"{name} from the model has shape {arr.shape}, expected {shape}")
        if scan and not np.all(np.isfinite(arr)):
            if name in ("f_x", "f_u"):
                raise ValueError(_not_finite_message(dynamics, name, arr))
            raise ValueError(f"{name} from the cost is not finite along the initial "
                             f"trajectory{cost_hint}")
    for name, block, _ in checks if scan else ():   # first and last step
        if name in ("l_xx", "l_uu", "terminal l_xx"):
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
