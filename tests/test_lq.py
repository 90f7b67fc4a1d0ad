"""Linear dynamics + quadratic cost: the solver against a QP solved by cvxpy and
against the discrete Riccati recursion."""

import cvxpy as cp
import numpy as np
import pytest

from core_ddp import LinearDynamics, QuadraticCost, solve
from tests.problems import random_lq, riccati

CLARABEL_TIGHT = dict(solver=cp.CLARABEL, tol_gap_abs=1e-12, tol_gap_rel=1e-12,
                      tol_feas=1e-12, max_iter=500)


def qp_oracle(A, B, Q, R, Qf, x0, N, x_ref=None, u_ref=None, bounds=None):
    """The same problem as a convex QP in (X, U), solved by cvxpy."""
    n, m = B.shape
    x_ref = np.zeros((N + 1, n)) if x_ref is None else np.broadcast_to(x_ref, (N + 1, n))
    u_ref = np.zeros((N, m)) if u_ref is None else np.broadcast_to(u_ref, (N, m))
    X = cp.Variable((N + 1, n))
    U = cp.Variable((N, m))
    J = 0
    for t in range(N):
        J += 0.5 * cp.quad_form(X[t] - x_ref[t], Q) + 0.5 * cp.quad_form(U[t] - u_ref[t], R)
    J += 0.5 * cp.quad_form(X[N] - x_ref[N], Qf)
    cons = [X[0] == x0] + [X[t + 1] == A @ X[t] + B @ U[t] for t in range(N)]
    if bounds is not None:
        cons += [U >= bounds[0], U <= bounds[1]]
    prob = cp.Problem(cp.Minimize(J), cons)
    prob.solve(**CLARABEL_TIGHT)
    assert prob.status == cp.OPTIMAL
    return prob.value, U.value


@pytest.mark.parametrize("method", ["ddp", "ilqr", "hybrid"])
def test_one_iteration_lands_on_the_qp_optimum(method):
    A, B, Q, R, Qf, x0, N = random_lq(np.random.default_rng(1), 4, 2, 30)
    res = solve(LinearDynamics(A, B), QuadraticCost(Q, R, Qf), x0, np.zeros((N, 2)),
                method=method, max_iter=1)
    J_qp, U_qp = qp_oracle(A, B, Q, R, Qf, x0, N)
    assert res.log[0].eps == 1.0
    assert res.cost == pytest.approx(J_qp, rel=1e-6)
    np.testing.assert_allclose(res.U, U_qp, rtol=1e-5, atol=1e-6 * np.abs(U_qp).max())


def test_gains_equal_the_riccati_recursion():
    A, B, Q, R, Qf, x0, N = random_lq(np.random.default_rng(2), 3, 2, 25)
    res = solve(LinearDynamics(A, B), QuadraticCost(Q, R, Qf), x0, np.ones((N, 2)), max_iter=1)
    K_riccati, P0 = riccati(A, B, Q, R, Qf, N)
    np.testing.assert_allclose(res.K, K_riccati, rtol=1e-9, atol=1e-10)
    assert res.cost == pytest.approx(0.5 * x0 @ P0 @ x0, rel=1e-9)


def test_time_varying_reference_tracking_matches_qp():
    rng = np.random.default_rng(3)
    A, B, Q, R, Qf, x0, N = random_lq(rng, 3, 1, 20)
    x_ref = rng.standard_normal((N + 1, 3))
    u_ref = rng.standard_normal((N, 1))
    res = solve(LinearDynamics(A, B), QuadraticCost(Q, R, Qf, x_ref=x_ref, u_ref=u_ref),
                x0, np.zeros((N, 1)), max_iter=1)
    J_qp, U_qp = qp_oracle(A, B, Q, R, Qf, x0, N, x_ref, u_ref)
    assert res.cost == pytest.approx(J_qp, rel=1e-6)
    np.testing.assert_allclose(res.U, U_qp, rtol=1e-5, atol=1e-6)


def test_offset_dynamics_match_qp():
    rng = np.random.default_rng(4)
    A, B, Q, R, Qf, x0, N = random_lq(rng, 2, 1, 15)
    c = np.array([0.3, -0.1])
    res = solve(LinearDynamics(A, B, c), QuadraticCost(Q, R, Qf), x0, np.zeros((N, 1)), max_iter=1)
    # Offset c is a constant input: augment B with it and fix that input to 1.
    X = cp.Variable((N + 1, 2))
    U = cp.Variable((N, 1))
    J = sum(0.5 * cp.quad_form(X[t], Q) + 0.5 * cp.quad_form(U[t], R) for t in range(N))
    J += 0.5 * cp.quad_form(X[N], Qf)
    cons = [X[0] == x0] + [X[t + 1] == A @ X[t] + B @ U[t] + c for t in range(N)]
    prob = cp.Problem(cp.Minimize(J), cons)
    prob.solve(**CLARABEL_TIGHT)
    assert res.cost == pytest.approx(prob.value, rel=1e-6)


@pytest.mark.parametrize("method", ["ddp", "ilqr"])
@pytest.mark.parametrize("bounds", [(-0.4, 0.4), (np.array([-0.2, -1.0]), np.array([0.5, 0.1]))])
def test_box_limits_match_the_box_qp(method, bounds):
    A, B, Q, R, Qf, x0, N = random_lq(np.random.default_rng(5), 4, 2, 30)
    x0 = 3.0 * x0
    res = solve(LinearDynamics(A, B), QuadraticCost(Q, R, Qf), x0, np.zeros((N, 2)),
                method=method, control_bounds=bounds, tol_cost=1e-14)
    lower = np.broadcast_to(bounds[0], (N, 2))
    upper = np.broadcast_to(bounds[1], (N, 2))
    J_qp, U_qp = qp_oracle(A, B, Q, R, Qf, x0, N, bounds=(lower, upper))
    assert res.converged, res.reason
    assert np.any(np.isclose(res.U, lower) | np.isclose(res.U, upper)), "limits never active"
    assert np.all(res.U >= lower) and np.all(res.U <= upper)
    assert res.cost == pytest.approx(J_qp, rel=1e-5)
    np.testing.assert_allclose(res.U, U_qp, atol=1e-4)


def test_feedback_gains_of_clamped_controls_are_zero():
    A, B, Q, R, Qf, x0, N = random_lq(np.random.default_rng(6), 3, 2, 20)
    res = solve(LinearDynamics(A, B), QuadraticCost(Q, R, Qf), 5.0 * x0, np.zeros((N, 2)),
                control_bounds=(-0.3, 0.3))
    # At convergence a control strictly at its limit, pushed outward by the
    # unconstrained gradient, is clamped: its row of K must be zero.
    at_limit = np.isclose(np.abs(res.U), 0.3, atol=1e-9)
    assert at_limit.any()
    clamped_rows = res.K[at_limit]
    interior_rows = res.K[~np.isclose(np.abs(res.U), 0.3, atol=1e-3)]
    assert np.all(clamped_rows == 0.0)
    assert np.all(np.any(interior_rows != 0.0, axis=1))
