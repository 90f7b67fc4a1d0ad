"""M agents solved at once: one model shared by every agent, each agent with its own initial
state, its own cost, its own regularization and its own line search.

The agents' problems are independent: they run through the one loop of `core_ddp.solver`
(`iterate`, Algorithm 2 of the course sheet, over an agent axis), each with its own mu,
line search and stop. What is shared is the work: the model's derivatives, the costs and
the rollouts are evaluated for all agents and steps in one batch ([A N] rows), and the
backward recursion runs agent by agent in numba or batched over the agents in numpy. This
is the robot step of a consensus (`core_ddp.consensus`), where each agent's cost carries
its share of the coupling as a time-varying quadratic.

Shapes: A agents, N steps, n states, m controls; X: [A, N+1, n], U: [A, N, m],
K: [A, N, m, n], k: [A, N, m].
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ._checks import as_finite_array, as_weight_matrix
from .models import Dynamics
from .options import Options
from .policy import Policy
from .solver import _check_bounds, iterate


@dataclass
class AgentCosts:
    """Every agent's cost, a diagonal quadratic with time-varying weights and references:

        J_a = sum_{t<N} [0.5 sum_j q[a,t,j] (x_j - r[a,t,j])^2 + 0.5 u^T R u]
              + 0.5 sum_j q[a,N,j] (x_N,j - r[a,N,j])^2.

    q: [A, N+1, n] state weights >= 0 (row N: the terminal ones); r: [A, N+1, n] references;
    R: [m, m] control weights, shared. A consensus adds its pull on some states by raising
    their weights and moving their references (`with_pull`).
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
        """(l_x [A, N, n], l_u [A, N, m], l_xx [A, N, n, n], l_ux [A, N, m, n], l_uu [A, N,
        m, m], lN_x [A, n], lN_xx [A, n, n]); l_ux and l_uu are broadcast views."""
        A, N, n, m = self.shape
        g = self.q * (X - self.r)
        H = np.zeros((A, N + 1, n, n))
        H[:, :, np.arange(n), np.arange(n)] = self.q
        return (g[:, :N], U @ self.R, H[:, :N], np.broadcast_to(np.zeros((m, n)), (A, N, m, n)),
                np.broadcast_to(self.R, (A, N, m, m)), g[:, N], H[:, N])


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
    X[a, 0] = x0[a], each control within control_bounds: `core_ddp.solver.iterate` over A
    agents.

    dynamics: one model for every agent (its f, derivatives and compiled step work on rows;
    a model that depends on time is refused). x0: [A, n]. U0: [A, N, m], or a `Policy` whose
    arrays carry the agent axis first (X [A, N+1, n], U, K, k): the warm start of each
    agent. control_bounds: (lower, upper), each a scalar, [m] or [N, m], the same for every
    agent. options: as `solve` (method, regularization, max_iter and the tolerances apply to
    each agent).
    """
    opts = options or Options()
    if overrides:
        opts = opts.updated(**overrides)
    if getattr(dynamics, "timed", False):
        raise ValueError("solve_agents needs a model that does not depend on time")
    A, N, n, m = costs.shape
    if (dynamics.n, dynamics.m) != (n, m):
        raise ValueError(f"the costs are for (n, m) = {(n, m)}, the model has "
                         f"{(dynamics.n, dynamics.m)}")
    x0 = as_finite_array(x0, "x0", shape=(A, n))
    if isinstance(U0, Policy):
        shapes = {"U0.X": (A, N + 1, n), "U0.U": (A, N, m), "U0.K": (A, N, m, n)}
        for name, arr in (("U0.X", U0.X), ("U0.U", U0.U), ("U0.K", U0.K)):
            as_finite_array(arr, name, shape=shapes[name])
    else:
        U0 = as_finite_array(U0, "U0", shape=(A, N, m))
    loop = iterate(dynamics, costs, x0, U0, _check_bounds(control_bounds, N, m), opts)
    return AgentsResult(np.stack(loop.X), np.stack(loop.U), np.stack(loop.K), np.stack(loop.k),
                        np.array(loop.J), np.array([len(log) for log in loop.log]),
                        np.array(loop.converged), loop.reasons, loop.timings)
