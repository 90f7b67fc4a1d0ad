"""Agents solved at once against each agent solved alone by `solve` (the oracle: the same
problem, one at a time), in numpy and compiled; the batched backward pass against the
single one; costs against central differences."""

import numpy as np
import pytest

from core_ddp import Ball, BarrierDynamics, HalfSpace, Options, QuadraticCost, solve
from core_ddp.agents import AgentCosts, solve_agents
from core_ddp.backward import backward_agents, backward_pass
from robotarium_app.onboard.model import WheelUnicycle

N = 120
STARTS = np.array([[-1.2, -0.6, 0.0], [1.0, 0.6, 3.0], [-1.0, 0.5, -0.5]])
GOALS = np.array([[1.1, 0.5, 0.0], [-1.1, -0.4, 3.1], [1.0, -0.6, 0.3]])


def problem():
    safety = [HalfSpace([1.0, 0, 0], -1.45), HalfSpace([-1.0, 0, 0], -1.45),
              HalfSpace([0, 1.0, 0], -0.85), HalfSpace([0, -1.0, 0], -0.85),
              Ball((0.0, 0.0), 0.3, (0, 1), 3)]
    g = BarrierDynamics(WheelUnicycle(), safety, np.array([1.2, 0.0, 0.0]), "inverse",
                        "product")
    z0 = np.stack([g.lift(s) for s in STARTS])
    zg = np.stack([g.lift(s) for s in GOALS])
    A, n = z0.shape
    q = np.zeros((A, N + 1, n))
    q[:, :, 3] = 2e-3                          # alpha ||w - w_goal||^2, alpha = 1e-3
    q[:, N] = [1e3, 1e3, 1e2, 2e-3]
    r = np.repeat(zg[:, None], N + 1, axis=1)
    return g, AgentCosts(q, r, 1e-3 * np.eye(2)), z0


@pytest.mark.parametrize("compiled", [False, True])
def test_agents_solved_at_once_are_each_agent_solved_alone(compiled):
    g, costs, z0 = problem()
    opts = Options(method="ilqr", regularization="state", max_iter=60, compiled=compiled)
    together = solve_agents(g, costs, z0, np.zeros((3, N, 2)), control_bounds=(-10.0, 10.0),
                            options=opts)
    for a in range(3):
        qa = costs.q[a]
        cost = QuadraticCost(np.diag(qa[0]), costs.R, np.diag(qa[N]), x_ref=costs.r[a])
        alone = solve(g, cost, z0[a], np.zeros((N, 2)), control_bounds=(-10.0, 10.0),
                      options=opts)
        assert together.iterations[a] == alone.iterations, a
        assert together.cost[a] == pytest.approx(alone.cost, rel=1e-9)
        np.testing.assert_allclose(together.U[a], alone.U, rtol=1e-7, atol=1e-9)
        np.testing.assert_allclose(together.K[a], alone.K, rtol=1e-6, atol=1e-8)


def test_the_numpy_line_search_takes_the_same_steps_however_its_step_sizes_are_batched():
    """Algorithm 2 accepts each agent's largest acceptable step: rolling out 1, 4 or all 11
    step sizes at a time must give the same iterates (only the work differs)."""
    g, costs, z0 = problem()
    runs = [solve_agents(g, costs, z0, np.zeros((3, N, 2)), control_bounds=(-10.0, 10.0),
                         options=Options(method="ilqr", regularization="state", max_iter=25,
                                         compiled=False, eps_batch=b)) for b in (1, 4, 11)]
    for other in runs[1:]:
        np.testing.assert_array_equal(other.iterations, runs[0].iterations)
        np.testing.assert_array_equal(other.U, runs[0].U)
    assert runs[0].iterations.max() > 3       # more than a few steps


def test_the_batched_backward_pass_is_the_single_one():
    from core_ddp.rollout import rollout
    from core_ddp.solver import expand
    g, costs, z0 = problem()
    rng = np.random.default_rng(4)
    U = rng.uniform(-6, 6, (3, N, 2))
    X, U, ok = rollout(g, z0, U, compiled=False)
    assert ok.all()
    exps = expand(g, costs, X, U, "ddp", compiled=False)
    opts = Options(compiled=False)
    box = (np.full((N, 2), -5.0), np.full((N, 2), 5.0))
    k_warm = np.zeros((3, N, 2))
    compared = 0
    for regularization, second in (("control", True), ("state", True), ("state", False)):
        o = opts.updated(regularization=regularization)
        mus = np.array([0.0, 1.0, 1e3])
        many = backward_agents([exps[a] for a in range(3)], mus, o, second, box, U, k_warm)
        for a in range(3):
            one = backward_pass(exps[a], mus[a], o, second, box, U[a], k_warm[a])
            assert many[a].ok == one.ok and many[a].failed_at == one.failed_at
            if not one.ok:
                continue
            compared += 1
            np.testing.assert_allclose(many[a].k, one.k, rtol=1e-8, atol=1e-10)
            np.testing.assert_allclose(many[a].K, one.K, rtol=1e-8, atol=1e-10)
            np.testing.assert_allclose(many[a].dV, one.dV, rtol=1e-8)
    assert compared >= 5


def test_agent_cost_derivatives_are_central_differences():
    g, costs, z0 = problem()
    rng = np.random.default_rng(2)
    X = z0[:, None] + 0.1 * rng.standard_normal((3, N + 1, 4))
    U = rng.standard_normal((3, N, 2))
    l_x, l_u, l_xx, _, _, lN_x, lN_xx = costs.derivatives(X, U)
    h = 1e-6
    for j in range(4):
        E = np.zeros_like(X)
        E[:, :, j] = h
        fd = (costs.totals(X + E, U) - costs.totals(X - E, U)) / (2 * h)
        np.testing.assert_allclose(fd, l_x[:, :, j].sum(axis=1) + lN_x[:, j], rtol=1e-6,
                                   atol=1e-6)
    for j in range(2):
        E = np.zeros_like(U)
        E[:, :, j] = h
        fd = (costs.totals(X, U + E) - costs.totals(X, U - E)) / (2 * h)
        np.testing.assert_allclose(fd, l_u[:, :, j].sum(axis=1), rtol=1e-6, atol=1e-6)


def test_a_robots_subproblem_with_its_pull_is_central_differences_of_the_sum():
    """The agent step's cost: its own plus 0.5 w |x_S - target|^2, written as one quadratic
    (`with_pull`); its derivatives against central differences of the sum itself."""
    g, costs, z0 = problem()
    rng = np.random.default_rng(5)
    A = len(z0)
    weight = rng.uniform(0, 50, (A, N + 1)) * (rng.random((A, N + 1)) < 0.5)
    target = rng.uniform(-1, 1, (A, N + 1, 2))
    pulled = costs.with_pull(weight, target, [0, 1])

    def total(X, U):
        pull = 0.5 * (weight * ((X[:, :, :2] - target) ** 2).sum(axis=2)).sum(axis=1)
        return costs.totals(X, U) + pull

    X = z0[:, None] + 0.1 * rng.standard_normal((A, N + 1, 4))
    U = rng.standard_normal((A, N, 2))
    l_x, l_u, l_xx, _, _, lN_x, lN_xx = pulled.derivatives(X, U)
    h = 1e-6
    for j in range(4):
        for t in (0, 7, N):
            E = np.zeros_like(X)
            E[:, t, j] = h
            fd = (total(X + E, U) - total(X - E, U)) / (2 * h)
            exact = lN_x[:, j] if t == N else l_x[:, t, j]
            np.testing.assert_allclose(fd, exact, rtol=1e-6, atol=1e-6)
            E2 = 1e3 * E                       # a quadratic: a wide step is exact
            fd2 = (total(X + E2, U) - 2 * total(X, U) + total(X - E2, U)) / (1e3 * h) ** 2
            exact2 = lN_xx[:, j, j] if t == N else l_xx[:, t, j, j]
            np.testing.assert_allclose(fd2, exact2, rtol=1e-5, atol=1e-5)
    # the one quadratic differs from the sum by a constant only
    X2 = X + rng.standard_normal(X.shape)
    np.testing.assert_allclose(pulled.totals(X, U) - total(X, U),
                               pulled.totals(X2, U) - total(X2, U), rtol=1e-9, atol=1e-6)
