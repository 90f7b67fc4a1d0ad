"""M agents solved at once: one model shared by every agent, each agent with its own initial
state, its own cost, its own regularization and its own line search.

The agents' problems are independent, so every phase of `core_ddp.solver` (Algorithm 2
of the course sheet) applies agent by agent; what is shared is the work: the model's
derivatives, the costs and the rollouts are evaluated for all agents and steps in one
batch ([A N] rows), and the backward recursion runs agent by agent in numba or batched
over the agents in numpy (`backward.backward_agents`: one Python loop over the steps
serves every agent). This is the robot step of a consensus (`core_ddp.consensus`), where
each agent's cost carries its share of the coupling as a time-varying quadratic.

Shapes: A agents, N steps, n states, m controls; X: [A, N+1, n], U: [A, N, m], K: [A, N,
m, n], k: [A, N, m].
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ._checks import InfeasibleStart, as_finite_array, as_weight_matrix
from .backward import Expansion, backward_agents, backward_compiled, backward_pass, ensure_compiled
from .models import Dynamics
from .options import Options
from .policy import Policy
from .rollout import _EMPTY2, _EMPTY3
from .solver import _Mu, step_size

try:  # the compiled rollout, where numba is installed (not in the Robotarium upload)
    from ._compiled import rollout_compiled, rollout_settings
except ImportError:
    rollout_compiled = rollout_settings = None



@dataclass
class AgentCosts:
    """Every agent's cost, a diagonal quadratic with time-varying weights and references:

        J_a = sum_{t<N} [0.5 sum_j q[a,t,j] (x_j - r[a,t,j])^2 + 0.5 u^T R u]
              + 0.5 sum_j q[a,N,j] (x_N,j - r[a,N,j])^2.

    q: [A, N+1, n] state weights >= 0 (row N: the terminal ones); r: [A, N+1, n]
    references; R: [m, m] control weights, shared. A consensus adds its pull on some
    states by raising their weights and moving their references (`with_pull`).
    """

    q: np.ndarray
    r: np.ndarray
    R: np.ndarray

    def __post_init__(self):
        self.q = as_finite_array(self.q, "q", ndim=3)
        self.r = as_finite_array(self.r, "r", shape=self.q.shape)
        if np.any(self.q < 0):
            raise ValueError("q must be >= 0")
        self.R = as_weight_matrix(self.R, "R")

    @property
    def shape(self) -> tuple[int, int, int, int]:
        """(A, N, n, m)."""
        A, N1, n = self.q.shape
        return A, N1 - 1, n, self.R.shape[0]

    def with_pull(self, weight, target, states) -> "AgentCosts":
        """The costs plus 0.5 weight[a,t] |x_S - target[a,t]|^2 on the states S (indices):
        weight [A, N+1] >= 0, target [A, N+1, |S|]; for diagonal weights, the sum of two
        quadratics in x_S is one quadratic, about the weighted mean of the references."""
        q, r = self.q.copy(), self.r.copy()
        S = np.asarray(states)
        w = np.asarray(weight, dtype=float)[:, :, None]
        total = q[:, :, S] + w
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = np.where(total > 0, (q[:, :, S] * r[:, :, S] + w * target) / total,
                            r[:, :, S])
        q[:, :, S], r[:, :, S] = total, mean
        return AgentCosts(q, r, self.R)

    def select(self, agents) -> "AgentCosts":
        return AgentCosts(self.q[agents], self.r[agents], self.R)

    def totals(self, X, U) -> np.ndarray:
        """J_a [A] of X [A, N+1, n], U [A, N, m]."""
        d = X - self.r
        state = 0.5 * np.einsum("atj,atj->a", self.q * d, d)
        control = 0.5 * np.einsum("ati,ij,atj->a", U, self.R, U)
        return state + control

    def derivatives(self, X, U):
        """(l_x [A, N, n], l_u [A, N, m], l_xx [A, N, n, n], lN_x [A, n], lN_xx [A, n, n])."""
        A, N, n, m = self.shape
        g = self.q * (X - self.r)
        H = np.zeros((A, N + 1, n, n))
        H[:, :, np.arange(n), np.arange(n)] = self.q
        return g[:, :N], U @ self.R, H[:, :N], g[:, N], H[:, N]


@dataclass
class AgentsResult:
    """Outcome of `solve_agents`: X [A, N+1, n], U [A, N, m], K [A, N, m, n], k [A, N, m]
    (the last backward pass of each agent), cost [A], iterations [A], converged [A],
    reasons [A] (why each agent stopped), timings (s: 'derivatives', 'backward',
    'rollout', 'total', 'compile')."""

    X: np.ndarray
    U: np.ndarray
    K: np.ndarray
    k: np.ndarray
    cost: np.ndarray
    iterations: np.ndarray
    converged: np.ndarray
    reasons: list
    timings: dict = field(default_factory=dict)

    def policy(self, a: int) -> Policy:
        """Agent a's tracking policy u_t = U_t + K_t (x_t - X_t)."""
        return Policy(self.X[a], self.U[a], self.K[a])


def solve_agents(dynamics: Dynamics, costs: AgentCosts, x0, U0, *, control_bounds=None,
                 options: Options | None = None, **overrides) -> AgentsResult:
    """Minimise every agent's cost J_a subject to X[a, t+1] = f(X[a, t], U[a, t]),
    X[a, 0] = x0[a], each control within control_bounds.

    dynamics: one model for every agent (its f, derivatives and compiled step work on
    rows; a model that depends on time is refused). x0: [A, n]. U0: [A, N, m], or a
    `Policy` whose arrays carry the agent axis first (X [A, N+1, n], U, K, k): the
    warm start of each agent. control_bounds: (lower, upper), each a scalar or [m], the
    same for every agent. options: as `solve` (method, regularization, max_iter and the
    tolerances apply to each agent).
    """
    opts = options or Options()
    if overrides:
        opts = opts.updated(**overrides)
    if getattr(dynamics, "timed", False):
        raise ValueError("solve_agents needs a model that does not depend on time")
    compile_s = 0.0
    if opts.compiled and backward_compiled is not None:
        compile_s = ensure_compiled() + dynamics.prepare()
    t_start = time.perf_counter()
    A, N, n, m = costs.shape
    if (dynamics.n, dynamics.m) != (n, m):
        raise ValueError(f"the costs are for (n, m) = {(n, m)}, the model has "
                         f"{(dynamics.n, dynamics.m)}")
    x0 = as_finite_array(x0, "x0", shape=(A, n))
    warm = U0 if isinstance(U0, Policy) else None
    U0 = as_finite_array(warm.U if warm else U0, "U0", shape=(A, N, m))
    bounds = None if control_bounds is None else tuple(
        np.broadcast_to(np.asarray(b, dtype=float), (m,)).copy() for b in control_bounds)
    if bounds is not None and np.any(bounds[0] > bounds[1]):
        raise ValueError(f"control_bounds lower > upper: {bounds[0]} > {bounds[1]}")
    timings = {"derivatives": 0.0, "backward": 0.0, "rollout": 0.0, "compile": compile_s}
    everyone = np.arange(A)
    if warm is not None and _is_trajectory(dynamics, x0, warm, U0, bounds):
        X, U, finite = np.array(warm.X, dtype=float), U0.copy(), np.ones(A, dtype=bool)
    else:
        X, U, finite = rollout_agents(dynamics, x0, U0, bounds, *(
            (warm.X, warm.K, warm.k) if warm else ()), compiled=opts.compiled)
    if not finite.all():
        raise InfeasibleStart(f"the initial rollout of agent {int(np.argmin(finite))} is not "
                              f"finite")
    J = costs.totals(X, U)
    mu = _Mu(opts, A)
    K, k = np.zeros((A, N, m, n)), np.zeros((A, N, m))
    active = np.ones(A, dtype=bool)
    converged = np.zeros(A, dtype=bool)
    reasons = ["max_iter: iteration limit reached"] * A
    iterations = np.zeros(A, dtype=int)
    use_gn = np.full(A, opts.method != "ddp")
    exp: dict = {}                       # agent -> its Expansion (kept after a rejection)
    for it in range(opts.iteration_limit):
        live = everyone[active]
        if live.size == 0:
            break
        # 1. derivatives of the agents whose nominal moved, in one batch
        moved = np.array([a for a in live if a not in exp], dtype=int)
        if moved.size:
            t0 = time.perf_counter()
            exp.update(_expand(dynamics, costs, X, U, moved, opts.method))
            timings["derivatives"] += time.perf_counter() - t0
        # 2. backward passes, raising each failing agent's mu until it passes
        t0 = time.perf_counter()
        passes, gauss_newton = _backward(exp, live, mu, opts, bounds, U, k, use_gn)
        timings["backward"] += time.perf_counter() - t0
        for a in live:
            if passes[a] is None:
                active[a] = False
                reasons[a] = (f"mu_max: Q_uu stayed below lambda_min > xi up to mu = "
                              f"{opts.mu_max:g}")
                continue
            K[a], k[a] = passes[a].K, passes[a].k
            # 3. a negligible step: converged
            if mu.value[a] <= opts.mu_min and step_size(k[a], U[a]) < opts.tol_step:
                active[a], converged[a] = False, True
                reasons[a] = "step: feed-forward step below tol_step"
        live = everyone[active]
        if live.size == 0:
            break
        # 4. line search, agent by agent, all agents of one step size in one rollout
        t0 = time.perf_counter()
        accepted, Xn, Un, Jn = _line_search(dynamics, costs, x0, X, U, K, k, J, passes, live,
                                            bounds, opts)
        timings["rollout"] += time.perf_counter() - t0
        # 5. accept or regularize; stop on the relative cost change or mu_max
        iterations[live] += 1
        for a in live:
            J_old = J[a]
            if accepted[a]:
                X[a], U[a], J[a] = Xn[a], Un[a], Jn[a]
                exp.pop(a, None)
                mu.decrease([a])
            else:
                mu.increase([a])
            if gauss_newton[a] and opts.method == "hybrid" and (
                    not accepted[a] or J_old - J[a] < opts.hybrid_progress * abs(J_old)):
                use_gn[a] = False
            if accepted[a] and abs(J_old - J[a]) <= opts.tol_cost * abs(J_old):
                active[a], converged[a] = False, True
                reasons[a] = "cost: relative cost change below tol_cost"
            elif not accepted[a] and mu.exhausted()[a]:
                active[a] = False
                reasons[a] = (f"mu_max: line search found no decrease up to mu = "
                              f"{opts.mu_max:g}")
    timings["total"] = time.perf_counter() - t_start
    return AgentsResult(X, U, K, k, J.copy(), iterations, converged, reasons, timings)


def _expand(dynamics, costs, X, U, agents, method) -> dict:
    """{agent: Expansion} along X [A, N+1, n], U [A, N, m] for `agents`, one batch."""
    A_, N, n, m = len(agents), U.shape[1], X.shape[2], U.shape[2]
    Xs, Us = X[agents], U[agents]
    second = method != "ilqr"
    f_x, f_u, index, values = dynamics.derivatives(Xs[:, :N].reshape(-1, n),
                                                   Us.reshape(-1, m), second)
    if not (np.all(np.isfinite(f_x)) and np.all(np.isfinite(f_u))):
        raise ValueError("the model's derivatives are not finite along an agent's trajectory")
    f_x, f_u = f_x.reshape(A_, N, n, n), f_u.reshape(A_, N, n, m)
    if second:
        index = np.asarray(index, dtype=np.int64)
        values = np.asarray(values, dtype=float).reshape(A_, N, -1)
    l_x, l_u, l_xx, lN_x, lN_xx = costs.select(agents).derivatives(Xs, Us)
    l_ux = np.broadcast_to(np.zeros((m, n)), (N, m, n))
    l_uu = np.broadcast_to(costs.R, (N, m, m))
    return {int(a): Expansion(l_x[i], l_u[i], l_xx[i], l_ux, l_uu, f_x[i], f_u[i], lN_x[i],
                              lN_xx[i], index if second else None,
                              values[i] if second else None)
            for i, a in enumerate(agents)}


def _backward(exp, live, mu, opts, bounds, U, k_warm, use_gn):
    """Every live agent's backward pass ({agent: BackwardResult or None when mu ran out})
    and whether it was a Gauss-Newton pass; numba agent by agent, else batched."""
    N, m = U.shape[1], U.shape[2]
    box = None if bounds is None else (np.broadcast_to(bounds[0], (N, m)),
                                       np.broadcast_to(bounds[1], (N, m)))
    out, gauss_newton = {}, {}
    todo = list(live)
    # hybrid: try the full pass; where it fails at this mu, the Gauss-Newton pass
    second = {a: opts.method != "ilqr" for a in todo}
    while todo:
        results = _passes(exp, todo, mu, opts, box, U, k_warm, second)
        retry = []
        for a in todo:
            bp = results[a]
            if bp.ok:
                out[a], gauss_newton[a] = bp, not second[a]
            elif second[a] and opts.method == "hybrid" and use_gn[a]:
                second[a] = False
                retry.append(a)
            else:
                mu.increase([a])
                if mu.exhausted()[a]:
                    out[a], gauss_newton[a] = None, False
                else:
                    second[a] = opts.method != "ilqr"
                    retry.append(a)
        todo = retry
    return out, gauss_newton


def _passes(exp, agents, mu, opts, box, U, k_warm, second):
    """One backward pass of each agent in `agents` at its own mu."""
    if opts.compiled and backward_compiled is not None:
        return {a: backward_pass(exp[a], mu.value[a], opts, second[a], box, U[a], k_warm[a])
                for a in agents}
    results = {}
    for order in (True, False):            # agents with and without the DDP term
        group = [a for a in agents if second[a] == order]
        if group:
            results.update(zip(group, backward_agents(
                [exp[a] for a in group], mu.value[group], opts, order, box, U[group],
                k_warm[group])))
    return results


def _line_search(dynamics, costs, x0, X, U, K, k, J, passes, live, bounds, opts):
    """For eps = 1 > eps_2 > ...: roll out every agent still searching with its own step
    eps k, accept where the actual reduction is more than accept_ratio of the expected
    -(eps dV_1 + eps^2 dV_2). Compiled rollouts go one step size at a time; in numpy every
    (agent, step size) is one row of a single rollout. Returns (accepted [A], X, U, J of
    the accepted trials)."""
    A = X.shape[0]
    accepted = np.zeros(A, dtype=bool)
    Xn, Un, Jn = X.copy(), U.copy(), J.copy()
    dV = np.array([[passes[a].dV[0], passes[a].dV[1]] if passes.get(a) is not None else [0.0, 0.0]
                   for a in range(A)])
    steps = [np.array(opts.eps)]
    if opts.compiled and rollout_compiled is not None and dynamics.compiled_step() is not None:
        steps = [np.array([e]) for e in opts.eps]     # compiled: agent by agent, eps by eps
    searching = np.array(live, dtype=int)
    for eps in steps:
        if searching.size == 0:
            break
        s = np.repeat(searching, len(eps))                       # agent of each row
        e = np.tile(eps, len(searching))                         # its step size
        Xt, Ut, finite = rollout_agents(dynamics, x0[s], U[s], bounds, X[s], K[s],
                                        e[:, None, None] * k[s], 1.0, opts.compiled)
        with np.errstate(over="ignore", invalid="ignore"):
            Jt = np.where(finite, costs.select(s).totals(Xt, Ut), np.inf)
        expected = -(e * dV[s, 0] + e**2 * dV[s, 1])
        actual = J[s] - Jt
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(expected > 0, actual / expected, np.sign(actual))
        ok = (np.isfinite(Jt) & (ratio > opts.accept_ratio)).reshape(len(searching), len(eps))
        for i, a in enumerate(searching):
            if ok[i].any():
                row = i * len(eps) + int(np.argmax(ok[i]))       # the largest step accepted
                accepted[a] = True
                Xn[a], Un[a], Jn[a] = Xt[row], Ut[row], Jt[row]
        searching = searching[~ok.any(axis=1)]
    return accepted, Xn, Un, Jn


def rollout_agents(dynamics, x0, U_bar, bounds=None, X_bar=None, K=None, k=None, eps=1.0,
                   compiled=True):
    """Every agent's rollout: u_t = U_bar_t + eps k_t + K_t (x_t - X_bar_t) (the feedback
    and the step only when given), clipped into bounds (lower [m], upper [m]); x0 [A, n],
    U_bar [A, N, m], X_bar [A, N+1, n], K [A, N, m, n], k [A, N, m]. Compiled agent by
    agent where the model has a compiled step, else all agents stepped together in numpy.
    Returns X [A, N+1, n], U [A, N, m], finite [A]."""
    A, N, m = U_bar.shape
    U_ff = U_bar if k is None else U_bar + eps * k
    if compiled and rollout_compiled is not None:
        spec = dynamics.compiled_step()
        if spec is not None:
            return _rollouts_compiled(spec, x0, U_ff, bounds, X_bar, K)
    X = np.empty((A, N + 1, x0.shape[1]))
    U = np.empty((A, N, m))
    X[:, 0] = x = x0
    with np.errstate(all="ignore"):
        for t in range(N):
            u = U_ff[:, t] if K is None else \
                U_ff[:, t] + (K[:, t] @ (x - X_bar[:, t])[:, :, None])[:, :, 0]
            if bounds is not None:
                u = np.minimum(np.maximum(u, bounds[0]), bounds[1])
            x = dynamics.f(x, u)
            U[:, t] = u
            X[:, t + 1] = x
    return X, U, np.isfinite(X).all(axis=(1, 2))


def _is_trajectory(dynamics, x0, warm: Policy, U, bounds, rtol=1e-12) -> bool:
    """Whether the warm start's X [A, N+1, n] is the rollout of U [A, N, m] (within bounds,
    no step k) from x0 [A, n] to rtol of each state's size, checked in one batch of f over
    every step: a warm start from the agents' last plans (the consensus's), which a rollout
    would give back."""
    A, N, m = U.shape
    X = np.asarray(warm.X, dtype=float)
    if warm.k is not None or X.shape != (A, N + 1, x0.shape[1]) or not np.array_equal(
            X[:, 0], x0) or (bounds is not None and (np.any(U < bounds[0])
                             or np.any(U > bounds[1]))):
        return False
    with np.errstate(all="ignore"):
        Y = dynamics.f(X[:, :N].reshape(A * N, -1), U.reshape(A * N, m)).reshape(X[:, 1:].shape)
    return bool(np.all(np.abs(Y - X[:, 1:]) <= rtol * (1.0 + np.abs(X[:, 1:]))))


def _rollouts_compiled(spec, x0, U_ff, bounds, X_bar, K):
    """`rollout_agents` agent by agent in the compiled kernel."""
    A, N, m = U_ff.shape
    box = _EMPTY3 if bounds is None else np.ascontiguousarray(
        np.stack([np.broadcast_to(bounds[0], (N, m)), np.broadcast_to(bounds[1], (N, m))]))
    settings = rollout_settings(spec.t0, spec.t_step)
    X = np.empty((A, N + 1, x0.shape[1]))
    U = np.empty((A, N, m))
    finite = np.empty(A, dtype=bool)
    for a in range(A):
        feedback = (_EMPTY3, _EMPTY2) if K is None else \
            (np.ascontiguousarray(K[a]), np.ascontiguousarray(X_bar[a]))
        X[a], U[a], finite[a] = rollout_compiled(
            spec.fn, spec.params, settings, np.ascontiguousarray(x0[a], dtype=float),
            np.ascontiguousarray(U_ff[a], dtype=float), *feedback, box)
    return X, U, finite
