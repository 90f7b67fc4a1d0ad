"""Standard problems from the literature (benchmarks/problems.py), short horizons: core_ddp
against IPOPT on the same discrete problem, from the same definitions."""

import numpy as np
import pytest

from benchmarks import peers, problems
from core_ddp import solve
from core_ddp.rollout import rollout

pytest.importorskip("casadi")
PROBLEMS = problems.all_problems(short=True)


@pytest.fixture(scope="module", params=PROBLEMS, ids=[p.name for p in PROBLEMS])
def solved(request):
    prob = request.param
    res = solve(prob.dynamics(), prob.cost, prob.x0, prob.guess(), control_bounds=prob.bounds)
    return prob, res


def test_the_default_method_converges_and_keeps_the_limits(solved):
    prob, res = solved
    assert res.converged, res.reason
    if prob.bounds is not None:
        assert np.all(res.U >= prob.bounds[0] - 1e-12) and np.all(res.U <= prob.bounds[1] + 1e-12)
        assert np.any(np.isclose(np.abs(res.U), prob.bounds[1])), "the limits must bind"


def test_ipopt_started_at_our_solution_stays_there(solved):
    # A local optimum of the discrete problem is a KKT point of IPOPT's NLP: started there,
    # IPOPT (exact Hessian, tol 1e-9) finds nothing lower nearby.
    prob, res = solved
    _, run = peers.ipopt(prob, warm=(res.X, res.U), max_iter=200)
    r = run()
    assert r["success"], r["status"]
    assert abs(r["cost"] - res.cost) <= 1e-7 * abs(res.cost)


@pytest.mark.parametrize("name", ["pendulum |u| <= 1.5", "pendulum", "cart-pole", "car parking"])
def test_equal_to_or_better_than_ipopt_from_the_same_guess(name):
    prob = next(p for p in PROBLEMS if p.name == name)
    res = solve(prob.dynamics(), prob.cost, prob.x0, prob.guess(), control_bounds=prob.bounds)
    _, run = peers.ipopt(prob, max_iter=500)
    r = run()
    assert r["success"], r["status"]
    X, U, ok = rollout(prob.dynamics(), prob.x0, r["U"], compiled=False)   # its U, our model
    assert ok
    assert res.cost <= prob.cost.total(X, U) * (1 + 1e-7)


def test_the_hybrid_does_not_stall_on_gauss_newton_passes():
    # On the acrobot, Q_uu is indefinite for many iterations: Gauss-Newton passes in their
    # place made slow progress (129 iterations against DDP's 78 before hybrid_progress).
    prob = next(p for p in PROBLEMS if p.name == "acrobot")
    runs = {m: solve(prob.dynamics(), prob.cost, prob.x0, prob.guess(), method=m, max_iter=500)
            for m in ("hybrid", "ddp")}
    assert runs["hybrid"].converged and runs["ddp"].converged
    assert runs["hybrid"].iterations <= 1.1 * runs["ddp"].iterations
    assert runs["hybrid"].cost == pytest.approx(runs["ddp"].cost, rel=1e-8)
