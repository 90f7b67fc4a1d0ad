"""The numba backward pass against the numpy one, step for step (where numba is installed)."""

import numpy as np
import pytest

from core_ddp import QuadraticCost, barrier_problem, Ball, LinearDynamics
from core_ddp.backward import backward_pass
from core_ddp.solver import _expand
from tests.problems import BentInput, Pendulum, random_lq

pytest.importorskip("numba")


def expansions():
    rng = np.random.default_rng(0)
    pend = Pendulum()
    cost = QuadraticCost(np.diag([0.1, 0.0]), [[0.01]], np.diag([1000.0, 100.0]),
                         x_ref=np.array([np.pi, 0.0]))
    X = np.cumsum(0.05 * rng.standard_normal((41, 2)), axis=0)
    yield "pendulum", _expand(pend, cost, X, 0.3 * rng.standard_normal((40, 1)), "ddp")
    A, B, Q, R, Qf, x0, N = random_lq(rng, 4, 2, 30)
    yield "lq", _expand(LinearDynamics(A, B), QuadraticCost(Q, R, Qf),
                        rng.standard_normal((31, 4)), rng.standard_normal((30, 2)), "ddp")
    yield "bent", _expand(BentInput(), QuadraticCost(np.zeros((2, 2)), 0.1 * np.eye(2),
                                                     100 * np.eye(2)),
                          np.tile([10.0, -10.0], (6, 1)), np.zeros((5, 2)), "ddp")
    g, c, z0 = barrier_problem(Pendulum(), cost, [Ball((1.0, 0.0), 0.4, (0, 1), 2)], np.zeros(2),
                               np.array([0.0, 0.1]), 0.5)
    Z = np.tile(z0, (41, 1))
    yield "barrier", _expand(g, c, Z, np.zeros((40, 1)), "ddp")


@pytest.mark.parametrize("name, exp", list(expansions()))
@pytest.mark.parametrize("mu, reg", [(0.0, "control"), (0.3, "control"), (0.3, "state"),
                                     (2e3, "state")])
@pytest.mark.parametrize("second_order", [True, False])
def test_compiled_equals_numpy(name, exp, mu, reg, second_order):
    fast = backward_pass(exp, mu, reg, 1e-9, second_order, compiled=True)
    slow = backward_pass(exp, mu, reg, 1e-9, second_order, compiled=False)
    assert fast.ok == slow.ok and fast.failed_at == slow.failed_at
    if slow.ok:
        np.testing.assert_allclose(fast.K, slow.K, rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(fast.k, slow.k, rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(fast.dV, slow.dV, rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(fast.Q_uu, slow.Q_uu, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("mu", [0.0, 0.5])
def test_compiled_box_qp_path_equals_numpy(seed, mu):
    rng = np.random.default_rng(seed)
    A, B, Q, R, Qf, x0, N = random_lq(rng, 4, 3, 25)
    X = 3 * rng.standard_normal((N + 1, 4))
    U = 0.2 * rng.standard_normal((N, 3))
    exp = _expand(LinearDynamics(A, B), QuadraticCost(Q, R, Qf), X, U, "ddp")
    lim = rng.uniform(0.1, 0.5)
    bounds = (np.full((N, 3), -lim), np.full((N, 3), lim))
    k_warm = np.zeros((N, 3))
    args = dict(bounds=bounds, U=U, k_warm=k_warm)
    fast = backward_pass(exp, mu, "control", 1e-9, True, compiled=True, **args)
    slow = backward_pass(exp, mu, "control", 1e-9, True, compiled=False, **args)
    assert fast.ok == slow.ok
    assert np.any(np.isclose(np.abs(U + slow.k), lim)), "the box must be active somewhere"
    np.testing.assert_allclose(fast.k, slow.k, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(fast.K, slow.K, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(fast.dV, slow.dV, rtol=1e-8, atol=1e-10)
