"""Regularization: a problem whose Q_uu is indefinite at the initial guess."""

import numpy as np
import pytest

from core_ddp import QuadraticCost, solve
from tests.problems import BentInput

X0 = np.array([10.0, -10.0])
COST = QuadraticCost(np.zeros((2, 2)), 0.1 * np.eye(2), 100.0 * np.eye(2))


def q_uu_of_last_step_at_guess():
    """Q_uu at step N-1 along the zero-control guess, assembled by hand."""
    dyn = BentInput()
    x = X0.copy()
    for _ in range(5):
        x = dyn.step(x, np.zeros(2))
    V_x = 100.0 * x
    V_xx = 100.0 * np.eye(2)
    return 0.1 * np.eye(2) + V_xx + np.diag(-2 * dyn.gamma * V_x)  # f_u = I at u = 0


def test_the_problem_is_indefinite_at_the_guess():
    assert np.linalg.eigvalsh(q_uu_of_last_step_at_guess()).min() < 0


@pytest.mark.parametrize("regularization", ["control", "state"])
def test_mu_rises_and_lambda_min_exceeds_xi(regularization):
    seen = []
    xi = 1e-6
    res = solve(BentInput(), COST, X0, np.zeros((5, 2)), method="ddp",
                regularization=regularization, xi=xi,
                callback=lambda info: seen.append((info.record.mu,
                                                   np.linalg.eigvalsh(info.Q_uu).min())))
    assert res.converged, res.reason
    mus = np.array([s[0] for s in seen])
    lam_min = np.array([s[1] for s in seen])
    assert mus[0] > 0.0, "the first backward pass must have needed mu > 0"
    assert np.all(lam_min > xi)
    assert mus[-1] == 0.0, "mu must decrease again once Q_uu is positive definite"


def test_hybrid_needs_no_mu_where_ddp_does():
    seen = []
    res = solve(BentInput(), COST, X0, np.zeros((5, 2)), method="hybrid",
                callback=lambda info: seen.append((info.record.mu,
                                                   info.record.gauss_newton)))
    assert res.converged
    assert all(mu == 0.0 for mu, _ in seen)
    assert seen[0][1], "the hybrid must have taken a Gauss-Newton pass at first"
    assert not seen[-1][1], "and full DDP passes near the optimum"


def test_mu_max_stops_with_a_reason():
    res = solve(BentInput(), COST, X0, np.zeros((5, 2)), method="ddp", mu_max=1.0)
    assert not res.converged
    assert res.reason.startswith("mu_max")
    assert np.all(np.isfinite(res.X))


def test_without_regularization_an_indefinite_q_uu_ends_the_solve_at_its_first_pass():
    """regularization="none": mu stays 0, so the first pass of the indefinite problem
    fails and the solve stops there, naming it; the guess is returned untouched."""
    res = solve(BentInput(), COST, X0, np.zeros((5, 2)), method="ddp", regularization="none")
    assert res.iterations == 0 and not res.converged
    assert res.reason.startswith("unregularized: Q_uu stayed below lambda_min > xi at step 4")
    assert np.all(res.U == 0.0)


def test_without_regularization_a_convex_problem_is_solved_as_the_riccati_recursion():
    """An LQ problem has a positive definite Q_uu everywhere: no regularization needed, and
    the solve without it reaches the Riccati recursion's optimal gains and cost."""
    from core_ddp.linear import LinearDynamics
    from tests.problems import random_lq, riccati
    A, B, Q, R, Qf, x0, N = random_lq(np.random.default_rng(3), 4, 2, 25)
    res = solve(LinearDynamics(A, B), QuadraticCost(Q, R, Qf), x0, np.zeros((N, 2)),
                method="ddp", regularization="none")
    K, P0 = riccati(A, B, Q, R, Qf, N)
    assert res.converged, res.reason
    assert res.cost == pytest.approx(0.5 * x0 @ P0 @ x0, rel=1e-9)
    np.testing.assert_allclose(res.K, K, rtol=1e-6, atol=1e-9)
