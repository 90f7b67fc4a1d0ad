"""Costs: quadratic with cross and linear terms, from definitions, residuals; oracles are
central differences and a cvxpy QP."""

import cvxpy as cp
import numpy as np
import pytest

from core_ddp import LinearDynamics, QuadraticCost, assert_derivatives, check_cost, solve
from core_ddp.costs import DefinedCost, ResidualCost
from core_ddp.define import ModelError, function, sym
from tests.problems import random_lq

rng = np.random.default_rng(5)


def test_quadratic_cost_with_cross_and_linear_terms_is_solved_to_the_qp_optimum():
    A, B, Q, R, Qf, x0, N = random_lq(rng, 3, 2, 20)
    S, q, r, qf = 0.1 * rng.standard_normal((3, 2)), rng.standard_normal(3), \
        rng.standard_normal(2), rng.standard_normal(3)
    cost = QuadraticCost(Q, R, Qf, S=S, q=q, r=r, qf=qf)
    X, U = rng.standard_normal((6, 3)), rng.standard_normal((6, 2))
    assert_derivatives(check_cost(cost, X, U), tol=1e-7)
    res = solve(LinearDynamics(A, B), cost, x0, np.zeros((N, 2)))
    x, u = cp.Variable((N + 1, 3)), cp.Variable((N, 2))
    M = np.block([[Q, S], [S.T, R]])
    J = sum(0.5 * cp.quad_form(cp.hstack([x[k], u[k]]), M) + q @ x[k] + r @ u[k]
            for k in range(N)) + 0.5 * cp.quad_form(x[N], Qf) + qf @ x[N]
    prob = cp.Problem(cp.Minimize(J), [x[0] == x0] + [x[k + 1] == A @ x[k] + B @ u[k]
                                                      for k in range(N)])
    prob.solve(solver=cp.CLARABEL)
    assert res.converged
    assert res.cost == pytest.approx(prob.value, rel=1e-8, abs=1e-8)
    np.testing.assert_allclose(res.U, u.value, atol=1e-6)


def test_diagonal_quadratic_cost_about_references_is_its_formula_and_solves_to_the_qp():
    """Diagonal weights about constant references (the compiled total where numba is): the
    total is its sum written out, and DDP reaches cvxpy's optimum with it."""
    A, B, _, _, _, x0, N = random_lq(rng, 3, 2, 20)
    q, r, qN, qf = rng.random(3) + 0.1, rng.random(2) + 0.1, rng.random(3) + 1, rng.random(3)
    x_ref, u_ref = rng.standard_normal(3), rng.standard_normal(2)
    cost = QuadraticCost(np.diag(q), np.diag(r), np.diag(qN), x_ref, u_ref, qf=qf)
    X, U = rng.standard_normal((N + 1, 3)), rng.standard_normal((N, 2))
    dx, du = X - x_ref, U - u_ref
    by_hand = sum(0.5 * (dx[t] @ (q * dx[t]) + du[t] @ (r * du[t])) for t in range(N)) + \
        0.5 * dx[N] @ (qN * dx[N]) + qf @ dx[N]
    assert cost.total(X, U) == pytest.approx(by_hand, rel=1e-13)
    assert cost.total(np.asfortranarray(X), U) == pytest.approx(by_hand, rel=1e-13)  # layout
    res = solve(LinearDynamics(A, B), cost, x0, np.zeros((N, 2)))
    x, u = cp.Variable((N + 1, 3)), cp.Variable((N, 2))
    J = sum(0.5 * cp.sum(cp.multiply(q, cp.square(x[k] - x_ref)))
            + 0.5 * cp.sum(cp.multiply(r, cp.square(u[k] - u_ref))) for k in range(N)) \
        + 0.5 * cp.sum(cp.multiply(qN, cp.square(x[N] - x_ref))) + qf @ (x[N] - x_ref)
    prob = cp.Problem(cp.Minimize(J), [x[0] == x0] + [x[k + 1] == A @ x[k] + B @ u[k]
                                                      for k in range(N)])
    prob.solve(solver=cp.CLARABEL)
    assert res.converged
    assert res.cost == pytest.approx(prob.value, rel=1e-8, abs=1e-8)


@function(inputs=("x", "v"), controls=("a",), params={"w": 0.3})
def smooth(x, u, p, t):
    """A non-quadratic running cost that depends on t."""
    return [0.5 * u.a ** 2 + p.w * (sym.sqrt(x.x ** 2 + 0.01) - 0.1) + sym.cos(t) * x.v * u.a
            + 0.1 * x.v ** 4]


@function(inputs=("x", "v"))
def goal(x, u, p):
    return [sym.log(sym.cosh(x.x - 1.0)) + 2.0 * x.v ** 2]


def test_a_defined_cost_has_exact_derivatives():
    cost = DefinedCost(smooth, goal, params={"w": 0.7}, t_step=0.1)
    X, U = rng.standard_normal((8, 2)), rng.standard_normal((8, 1))
    assert_derivatives(check_cost(cost, X, U), tol=1e-7)
    t = 0.1 * np.arange(8)
    expected = 0.5 * U[:, 0] ** 2 + 0.7 * (np.sqrt(X[:, 0] ** 2 + 0.01) - 0.1) \
        + np.cos(t) * X[:, 1] * U[:, 0] + 0.1 * X[:, 1] ** 4
    np.testing.assert_allclose(cost.running(X, U), expected, rtol=1e-13)


@function(inputs=("x", "y"), controls=("u",), outputs=("rx", "ry", "ru"))
def residual(x, u, p):
    return [sym.sin(x.x) - u.u, x.x * x.y, 0.5 * u.u]


def test_a_residual_cost_has_the_exact_gradient_and_the_gauss_newton_hessian():
    W = np.array([2.0, 1.0, 0.5])
    cost = ResidualCost(residual, W)
    X, U = rng.standard_normal((6, 2)), rng.standard_normal((6, 1))
    errors = check_cost(cost, X, U)
    assert max(errors["l_x"], errors["l_u"]) < 1e-7
    # The Hessian is J^T W J with J the residual's Jacobian from central differences.
    Z = np.hstack([X, U])
    h = 1e-6
    J = np.stack([(residual_values(Z + h * e) - residual_values(Z - h * e)) / (2 * h)
                  for e in np.eye(3)], axis=2)
    H = np.einsum("bkz,k,bkw->bzw", J, W, J)
    l_x, l_u, l_xx, l_ux, l_uu = cost.running_derivatives(X, U)
    np.testing.assert_allclose(l_xx, H[:, :2, :2], atol=1e-8)
    np.testing.assert_allclose(l_ux, H[:, 2:, :2], atol=1e-8)
    np.testing.assert_allclose(l_uu, H[:, 2:, 2:], atol=1e-8)
    assert np.all(np.linalg.eigvalsh(H) > -1e-9)          # positive semi-definite


def residual_values(Z):
    return np.array([residual.value(z[:2], z[2:]) for z in Z])


def test_costs_of_the_wrong_shape_are_refused():
    with pytest.raises(ModelError, match="running cost residual must have 1 output, has 3"):
        DefinedCost(residual)
    with pytest.raises(ModelError, match="terminal cost smooth must depend on x only"):
        DefinedCost(smooth, smooth)
    with pytest.raises(ValueError, match=r"W must be 3x3"):
        ResidualCost(residual, np.eye(2))
    with pytest.raises(ValueError, match=r"S must have shape \(3, 2\)"):
        QuadraticCost(np.eye(3), np.eye(2), np.eye(3), S=np.zeros((2, 3)))
