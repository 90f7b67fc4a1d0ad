"""Property-based tests on random LQ problems (hypothesis): the Riccati value,
the box QP against cvxpy, and controls that never leave the box."""

import cvxpy as cp
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from core_ddp import LinearDynamics, QuadraticCost, box_qp, solve
from tests.problems import random_lq, riccati

SETTINGS = settings(max_examples=40, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])
problem = st.tuples(st.integers(0, 2**32 - 1), st.integers(1, 5), st.integers(1, 3),
                    st.integers(1, 25))


@SETTINGS
@given(problem, st.sampled_from(["ddp", "ilqr", "hybrid"]),
       st.sampled_from(["control", "state"]))
def test_one_iteration_gives_the_riccati_optimum(spec, method, regularization):
    seed, n, m, N = spec
    A, B, Q, R, Qf, x0, N = random_lq(np.random.default_rng(seed), n, m, N)
    res = solve(LinearDynamics(A, B), QuadraticCost(Q, R, Qf), x0, np.zeros((N, m)),
                method=method, regularization=regularization, max_iter=1)
    K, P0 = riccati(A, B, Q, R, Qf, N)
    J_star = 0.5 * x0 @ P0 @ x0
    assert abs(res.cost - J_star) <= 1e-8 * max(1.0, J_star)
    np.testing.assert_allclose(res.K, K, rtol=1e-7, atol=1e-8)


@SETTINGS
@given(problem, st.floats(0.05, 2.0))
def test_controls_never_leave_the_box(spec, limit):
    seed, n, m, N = spec
    A, B, Q, R, Qf, x0, N = random_lq(np.random.default_rng(seed), n, m, N)
    res = solve(LinearDynamics(A, B), QuadraticCost(Q, R, Qf), 4 * x0, np.zeros((N, m)),
                control_bounds=(-limit, limit), max_iter=30)
    assert np.all(np.abs(res.U) <= limit)
    assert np.all(np.isfinite(res.X))
    assert np.all(np.diff(res.costs) <= 1e-12 * abs(res.costs[0]))


@SETTINGS
@given(st.integers(0, 2**32 - 1), st.integers(1, 6))
def test_box_qp_matches_cvxpy(seed, m):
    rng = np.random.default_rng(seed)
    M = rng.standard_normal((m, m))
    H = M @ M.T + 0.1 * np.eye(m)
    g = 3 * rng.standard_normal(m)
    lower = -rng.uniform(0.05, 1.0, m)
    upper = rng.uniform(0.05, 1.0, m)
    qp = box_qp(H, g, lower, upper, np.zeros(m))
    x = cp.Variable(m)
    prob = cp.Problem(cp.Minimize(0.5 * cp.quad_form(x, H) + g @ x), [x >= lower, x <= upper])
    prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
    assert qp.result >= 1, qp.message
    value = 0.5 * qp.x @ H @ qp.x + g @ qp.x
    assert value <= prob.value + 1e-9 * (1 + abs(prob.value))
    np.testing.assert_allclose(qp.x, x.value, atol=1e-6)
    assert np.all(qp.x >= lower) and np.all(qp.x <= upper)
