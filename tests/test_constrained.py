"""The constrained route (`core_ddp.solve_constrained`, an augmented-Lagrangian DDP) against
independent solvers: cvxpy on a convex problem (its global optimum), IPOPT on the same
nonconvex NLP (from the same guess, and started at our answer: a KKT point stays put)."""

import cvxpy as cp
import numpy as np
import pytest

from core_ddp import (
    ALOptions,
    Ball,
    HalfSpace,
    LinearDynamics,
    QuadraticCost,
    QuadraticSafety,
    solve_constrained,
)

DT, N = 0.1, 40


def double_integrator():
    """A point in the plane, x = (p_x, p_y, v_x, v_y), u = acceleration."""
    A = np.eye(4)
    A[0, 2] = A[1, 3] = DT
    B = np.zeros((4, 2))
    B[0, 0] = B[1, 1] = 0.5 * DT**2
    B[2, 0] = B[3, 1] = DT
    return A, B


def test_a_convex_problem_reaches_cvxpys_optimum_and_keeps_every_constraint():
    # Linear dynamics, quadratic cost, a half-space on the state (y <= 0.3), a disk on the
    # control (|u| <= 1) and a box on u_x: a convex QCQP whose optimum cvxpy finds.
    A, B = double_integrator()
    x0, goal = np.array([0.0, 0.0, 0.0, 0.0]), np.array([3.0, 1.0, 0.0, 0.0])
    Q, R, Qf = 0.1 * np.eye(4), 0.05 * np.eye(2), 200.0 * np.eye(4)
    cost = QuadraticCost(Q, R, Qf, x_ref=goal)
    wall = HalfSpace([0.0, -1.0, 0.0, 0.0], -0.3, name="y <= 0.3")
    disk = QuadraticSafety(-np.eye(2), np.zeros(2), 1.0, name="|u| <= 1")
    bounds = (np.array([-0.8, -np.inf]), np.array([0.8, np.inf]))
    res = solve_constrained(LinearDynamics(A, B), cost, x0, np.zeros((N, 2)),
                            state_constraints=[wall], control_constraints=[disk],
                            control_bounds=bounds, tol_cost=1e-13)

    X, U = cp.Variable((N + 1, 4)), cp.Variable((N, 2))
    dx, dxN = X[:N] - goal, X[N] - goal
    J = 0.5 * (0.1 * cp.sum_squares(dx) + 0.05 * cp.sum_squares(U) + 200 * cp.sum_squares(dxN))
    cons = [X[0] == x0, X[1:].T == A @ X[:N].T + B @ U.T, X[1:, 1] <= 0.3,
            cp.sum_squares(U, axis=1) <= 1, cp.abs(U[:, 0]) <= 0.8]
    best = cp.Problem(cp.Minimize(J), cons)
    best.solve(solver=cp.CLARABEL)
    assert best.status == "optimal"

    assert res.converged, res.reason
    assert res.cost == pytest.approx(best.value, rel=1e-6)
    assert np.max(res.X[1:, 1]) <= 0.3 + 1e-6                    # the wall, to tol_violation
    assert np.max(np.sum(res.U**2, axis=1)) <= 1 + 1e-6           # the disk
    assert np.all(np.abs(res.U[:, 0]) <= 0.8 + 1e-12)              # the box, exactly
    # every kind of constraint binds somewhere (else this test checks less than it says)
    assert np.isclose(res.X[1:, 1], 0.3, atol=1e-5).any()
    assert np.isclose(np.sum(res.U**2, axis=1), 1.0, atol=1e-5).any()
    assert np.isclose(np.abs(res.U[:, 0]), 0.8).any()
    lam = res.info["constraints"]["lam_x"]
    assert lam[0].max() == 0 and lam.min() >= 0                  # x_0 is given; lam >= 0


def _unicycle_problem():
    from benchmarks import problems
    from benchmarks.cases import v_unicycle
    x0 = np.array([-1.5, 0.1, 0.0])
    cost = QuadraticCost(np.diag([0.0, 0.0, 0.0]), 0.1 * np.eye(2), 500.0 * np.eye(3),
                         x_ref=np.array([1.5, 0.0, 0.0]))
    return problems.Problem("unicycle around a disk", v_unicycle, "euler", 0.05, 80, x0, cost)


def test_a_nonconvex_problem_meets_ipopt_on_the_same_nlp():
    pytest.importorskip("casadi")
    from benchmarks import peers
    prob = _unicycle_problem()
    obstacle = Ball((0.0, 0.0), 0.5, (0, 1), 3, name="disk")
    res = solve_constrained(prob.dynamics(), prob.cost, prob.x0, prob.guess(),
                            state_constraints=[obstacle], tol_cost=1e-13)
    assert res.converged, res.reason
    assert min(res.info["constraints"]["min_h"]) >= -1e-6
    assert min(res.info["constraints"]["min_h"]) < 1e-4          # the disk binds
    _, run = peers.ipopt(prob, tol=1e-10, state_constraints=[obstacle])
    cold = run()                                                  # from the same guess
    assert cold["success"], cold["status"]
    assert res.cost == pytest.approx(cold["cost"], rel=1e-6)
    _, run = peers.ipopt(prob, tol=1e-10, warm=(res.X, res.U), state_constraints=[obstacle])
    warm = run()                                                  # started at our answer
    assert warm["success"] and warm["cost"] == pytest.approx(res.cost, rel=1e-6)


@pytest.fixture(scope="module")
def part3():
    from quadrotor import config, part1
    from quadrotor import part3 as p3
    cfg = config.load()
    return cfg, part1.build(cfg), p3


def test_part3_from_hover_reaches_a_constrained_optimum_ipopt_confirms(part3):
    # From the hover guess (where IPOPT alone finds no feasible point in 3000 iterations)
    # the route ends on sphere h2, at a cost below the barrier states' optimum.
    pytest.importorskip("casadi")
    from benchmarks import peers, problems
    cfg, prob, p3 = part3
    res = solve_constrained(prob.dynamics, prob.cost, prob.x0, prob.U0,
                            state_constraints=p3.safety_functions())
    assert res.converged, res.reason
    assert min(p3.min_h(res.X[1:])) >= -1e-6
    _, run = peers.ipopt(problems.quadrotor_part1(cfg), tol=1e-9, warm=(res.X, res.U),
                         state_constraints=p3.safety_functions())
    r = run()
    assert r["success"], r["status"]
    assert res.cost == pytest.approx(r["cost"], rel=1e-6)


def test_part3_from_the_barrier_states_path_reaches_the_optimum_ipopt_finds_from_there():
    # On a coarse horizon (part 3 over the same 8 s in 200 steps of 0.04 s, instead of 800
    # of 0.01 s, so IPOPT takes seconds), both solvers start from the barrier-state
    # solution: its controls for us, and (X, U) for IPOPT, where X is the rollout of U
    # through the same model (the augmented state's first 12 entries), so it is the same
    # guess. From there the route must end at the constrained optimum on that path's side
    # of the spheres, the one IPOPT (a solver of its own, on the NLP of `peers._nlp`)
    # finds from the same start. rel 1e-6 on the cost (as this file's other comparisons
    # with IPOPT): both end at a KKT point of the same local optimum, ours with h >= -1e-6
    # (tol_violation), IPOPT's to its tol 1e-9, so their costs differ by about the
    # multipliers times those residuals (1e-7 relative here); another local optimum is far
    # outside it (the one reached from the hover guess costs 6% less).
    pytest.importorskip("casadi", reason="the oracle is IPOPT through casadi")
    from benchmarks import peers, problems
    from quadrotor import config, part1
    from quadrotor import part3 as p3
    cfg = config.load(overrides={"part1": {"N": 200}, "model": {"dt": 0.04}})
    prob = part1.build(cfg)
    b = p3.solve_barrier(cfg, prob)
    assert b.result.converged, b.result.reason
    X0, U0 = b.result.X[:, :12], b.result.U
    res = solve_constrained(prob.dynamics, prob.cost, prob.x0, U0,
                            state_constraints=p3.safety_functions())
    assert res.converged, res.reason
    _, run = peers.ipopt(problems.quadrotor_part1(cfg), tol=1e-9, warm=(X0, U0),
                         state_constraints=p3.safety_functions())
    r = run()
    assert r["success"], r["status"]
    assert min(p3.min_h(r["X"][1:])) < 1e-4        # a sphere binds: a constrained optimum
    assert res.cost == pytest.approx(r["cost"], rel=1e-6)
    assert min(p3.min_h(res.X[1:])) >= -1e-6        # every sphere kept, to tol_violation
    assert np.abs(res.X[:, :3] - r["X"][:, :3]).max() < 1e-3   # the same path, not a twin
    assert res.cost < prob.cost.total(X0, U0)       # the margin the barrier states give up


@pytest.mark.parametrize("kwargs, words", [
    ({"al": {"rho_init": 1}}, "al must be an ALOptions"),
    ({"state_constraints": [object()]}, "state_constraints[0] must be a SafetyFunction"),
    ({"control_constraints": [Ball((0, 0, 0), 1, (0, 1, 2), 3)]},
     "control_constraints[0] (ball) reads 3 entries, more than the 2"),
    ({"U0": np.zeros(5)}, "U0 must have shape (N, 2)"),
    ({"options": {"max_iter": 3}}, "options must be an Options"),
    ({"state_constraints": [type("Column", (HalfSpace,), {"h": lambda self, X: X[:, :1]})(
        [0.0, 1.0, 0.0, 0.0], 0.0, name="column")]},
     "state_constraints[0] (column) must give h [B]"),
])
def test_bad_input_is_refused_naming_the_argument(kwargs, words):
    A, B = double_integrator()
    args = {"U0": np.zeros((N, 2)), **kwargs}
    U0 = args.pop("U0")
    with pytest.raises(ValueError) as err:
        solve_constrained(LinearDynamics(A, B), QuadraticCost(np.eye(4), np.eye(2), np.eye(4)),
                          np.zeros(4), U0, **args)
    assert words in str(err.value)


def test_a_constraint_undefined_at_the_given_x0_does_not_matter():
    # x_0 is given: no constraint applies there, even one that is -inf at x_0 (log p_x).
    A, B = double_integrator()

    class LogPx(HalfSpace):          # h = log p_x + 5 >= 0, -inf at p_x = 0
        def h(self, X):
            with np.errstate(divide="ignore"):
                return np.log(np.maximum(X[:, 0], 0.0)) + 5.0

        def gradient(self, X):
            g = np.zeros((X.shape[0], 4))
            with np.errstate(divide="ignore"):
                g[:, 0] = 1.0 / X[:, 0]
            return g

        def hessian(self, X):
            H = np.zeros((X.shape[0], 4, 4))
            with np.errstate(divide="ignore"):
                H[:, 0, 0] = -1.0 / X[:, 0] ** 2
            return H

    cost = QuadraticCost(0.1 * np.eye(4), 0.05 * np.eye(2), 200.0 * np.eye(4),
                         x_ref=np.array([3.0, 1.0, 0.0, 0.0]))
    res = solve_constrained(LinearDynamics(A, B), cost, np.zeros(4), np.full((N, 2), 1.0),
                            state_constraints=[LogPx([1.0, 0.0, 0.0, 0.0], 0.0, name="log")])
    assert res.converged and np.isfinite(res.cost), res.reason


@pytest.mark.parametrize("field, value", [("rho_init", 0), ("rho_factor", 1), ("progress", 1.5),
                                          ("max_outer", 0), ("tol_violation", float("nan")),
                                          ("rho_factor", float("inf")), ("rho_init", True)])
def test_al_options_refuse_nonsense(field, value):
    with pytest.raises(ValueError, match=f"al.{field}"):
        ALOptions(**{field: value})
