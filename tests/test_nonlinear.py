"""A nonlinear problem (pendulum swing-up): monotone costs, one optimum for both
methods, and DDP's second-order convergence against iLQR's linear one."""

import numpy as np
import pytest

from core_ddp import QuadraticCost, solve
from tests.problems import Pendulum

N = 60


def swing_up(method, **kw):
    cost = QuadraticCost(np.zeros((2, 2)), [[0.01]], np.diag([1000.0, 100.0]),
                         x_ref=np.array([np.pi, 0.0]))
    return solve(Pendulum(), cost, np.zeros(2), np.zeros((N, 1)), method=method,
                 tol_cost=1e-13, max_iter=500, **kw)


@pytest.fixture(scope="module")
def results():
    return {m: swing_up(m) for m in ("ddp", "ilqr", "hybrid")}


@pytest.mark.parametrize("method", ["ddp", "ilqr", "hybrid"])
def test_costs_decrease_monotonically_and_converge(results, method):
    res = results[method]
    assert res.converged, res.reason
    assert np.all(np.diff(res.costs) <= 0.0)
    assert abs(res.X[-1, 0] - np.pi) < 0.01


def test_ddp_and_ilqr_reach_the_same_optimum(results):
    ddp, ilqr = results["ddp"], results["ilqr"]
    assert ddp.cost == pytest.approx(ilqr.cost, rel=1e-8)
    np.testing.assert_allclose(ddp.U, ilqr.U, atol=1e-4)


def test_ddp_converges_second_order_ilqr_linearly(results):
    ddp, ilqr = results["ddp"], results["ilqr"]
    J_star = min(ddp.cost, ilqr.cost)
    # Iterations until the cost is within 1e-9 (relative) of the optimum.
    def iterations_to(res, tol=1e-9):
        return int(np.argmax(res.costs - J_star <= tol * J_star))
    assert iterations_to(ddp) * 3 < iterations_to(ilqr)
    # Near the optimum the DDP error ratio e_{k+1}/e_k goes to zero (superlinear),
    # while iLQR's stays bounded away from zero (linear).
    e_ddp = ddp.costs - J_star
    e_ddp = e_ddp[e_ddp > 1e-12 * J_star]
    ratios_ddp = e_ddp[1:] / e_ddp[:-1]
    assert ratios_ddp[-1] < 1e-2
    e_il = ilqr.costs - J_star
    e_il = e_il[(e_il > 1e-9 * J_star) & (e_il < 1e-4 * J_star)]
    assert np.median(e_il[1:] / e_il[:-1]) > 0.3


def test_the_returned_policy_tracks_the_plan():
    res = swing_up("ddp")
    # Closed-loop rollout of u = U + K (x - X) from a perturbed start: the
    # feedback must bring the end closer to the plan than open loop does.
    dyn = Pendulum()
    x_ff = x_fb = np.array([0.05, 0.0])
    for t in range(N):
        x_ff = dyn.step(x_ff, res.U[t])
        x_fb = dyn.step(x_fb, res.U[t] + res.K[t] @ (x_fb - res.X[t]))
    assert np.linalg.norm(x_fb - res.X[-1]) < 0.2 * np.linalg.norm(x_ff - res.X[-1])
