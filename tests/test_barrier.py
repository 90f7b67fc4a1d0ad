"""Discrete barrier states: augmented derivatives, a small avoidance problem
with a known unconstrained crossing, unsafe rollouts rejected, unsafe starts refused."""

import numpy as np
import pytest

from core_ddp import (
    Ball,
    BarrierDynamics,
    BarrierStateCost,
    HalfSpace,
    LiftedCost,
    LinearDynamics,
    QuadraticCost,
    QuadraticSafety,
    assert_derivatives,
    barrier_problem,
    check_cost,
    check_dynamics,
    solve,
)
from tests.problems import Pendulum

DT = 0.1
A = np.block([[np.eye(2), DT * np.eye(2)], [np.zeros((2, 2)), np.eye(2)]])
B = np.vstack([0.5 * DT**2 * np.eye(2), DT * np.eye(2)])
POINT_MASS = LinearDynamics(A, B)
X0 = np.array([-2.0, 0.05, 0.0, 0.0])
GOAL = np.array([2.0, 0.0, 0.0, 0.0])
DISC = Ball((0.0, 0.0), 0.5, (0, 1), 4, name="disc")
COST = QuadraticCost(np.zeros((4, 4)), 0.1 * np.eye(2), 100.0 * np.eye(4), x_ref=GOAL)
N = 40
rng = np.random.default_rng(3)


def test_safety_function_derivatives():
    X = rng.standard_normal((6, 4))
    for s in (DISC, HalfSpace([1.0, -2.0, 0.0, 0.5], 0.3)):
        h = lambda Z: s.h(Z)  # noqa: E731
        for j in range(4):
            e = np.zeros(4)
            e[j] = 1e-6
            np.testing.assert_allclose(s.gradient(X)[:, j], (h(X + e) - h(X - e)) / 2e-6, atol=1e-6)
            np.testing.assert_allclose(s.hessian(X)[:, :, j],
                                       (s.gradient(X + e) - s.gradient(X - e)) / 2e-6, atol=1e-6)


@pytest.mark.parametrize("barrier", ["log", "inverse", "log-ratio"])
@pytest.mark.parametrize("combine", ["product", "each"])
@pytest.mark.parametrize("base", ["point_mass", "pendulum", "unicycle"])
def test_augmented_derivatives_match_central_differences(barrier, combine, base):
    if base == "unicycle":   # the support {y, theta}: one of two rows with curvature, and theta
        from robotarium_app.onboard.model import WheelUnicycle
        dyn = WheelUnicycle()
        safety = [HalfSpace([0.0, -1.0, 0.0], -1.0, "y < 1"),
                  QuadraticSafety(np.diag([0.0, 0.0, -1.0]), np.zeros(3), 4.0, "|theta| < 2")]
        X = np.column_stack([rng.uniform(-1, 1, 8), rng.uniform(-1, 0.5, 8), rng.uniform(-1, 1, 8)])
        x_eq = np.zeros(3)
    elif base == "point_mass":
        dyn, safety = POINT_MASS, [DISC, Ball((1.0, 1.0), 0.3, (0, 1), 4, "disc2"),
                                   HalfSpace([0.0, -1.0, 0.0, 0.0], -3.0, "wall")]
        X = np.column_stack([rng.uniform(-3, -1, 8), rng.uniform(-2, 2, 8),
                             rng.standard_normal((8, 2))])
        x_eq = GOAL
    else:
        dyn, safety = Pendulum(), [Ball((1.0, 0.0), 0.5, (0, 1), 2, "b"),
                                   HalfSpace([1.0, 0.2], -2.0, "hs")]
        X = np.column_stack([rng.uniform(-0.4, 0.3, 8), rng.uniform(-1, 1, 8)])
        x_eq = np.array([0.0, 0.0])
    g = BarrierDynamics(dyn, safety, x_eq, barrier, combine)
    U = 0.3 * rng.standard_normal((8, dyn.m))
    Z = np.hstack([X, rng.standard_normal((8, g.q))])
    assert np.all(np.isfinite(g.f(Z, U)))
    assert_derivatives(check_dynamics(g, Z, U, h=1e-6), tol=1e-6)


@pytest.mark.parametrize("barrier", ["log", "inverse", "log-ratio"])
@pytest.mark.parametrize("combine", ["product", "each", [[0, 2], [1]]])
@pytest.mark.parametrize("second_order", [True, False])
def test_compiled_barrier_rows_are_the_numpy_ones(barrier, combine, second_order, monkeypatch):
    """The compiled derivatives (a product rule per step) against the numpy ones (each
    product's leave-one-out and leave-two-out factors): the same index, the same blocks
    and entries to rounding, for every barrier, way of combining and pass kind."""
    import core_ddp.barrier as module
    if module.barrier_derivatives is None:
        pytest.skip("numba is not installed")
    g = BarrierDynamics(POINT_MASS, [DISC, Ball((1.0, 1.0), 0.3, (0, 1), 4, "disc2"),
                                     HalfSpace([0.0, -1.0, 0.0, 0.0], -3.0, "wall")],
                        GOAL, barrier, combine)
    X = np.column_stack([rng.uniform(-3, -1, 50), rng.uniform(-2, 2, 50),
                         rng.standard_normal((50, 2))])
    Z, U = np.hstack([X, rng.standard_normal((50, g.q))]), rng.standard_normal((50, 2))
    compiled = g.derivatives(Z, U, second_order)
    monkeypatch.setattr(module, "barrier_derivatives", None)
    numpy_rows = g.derivatives(Z, U, second_order)
    for a, b in zip(compiled, numpy_rows):
        if b is None:
            assert a is None
        elif b.dtype.kind == "i":
            assert np.array_equal(a, b)
        else:
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.abs(b).max())


def test_barrier_costs_have_exact_derivatives():
    Z = rng.standard_normal((5, 6))
    U = rng.standard_normal((5, 2))
    cost = LiftedCost(COST, 2) + BarrierStateCost(4, 2, 2, alpha=0.7, alpha_f=3.0)
    assert_derivatives(check_cost(cost, Z, U))
    assert cost.running(Z, U)[0] == pytest.approx(COST.running(Z[:1, :4], U[:1])[0]
                                                  + 0.7 * Z[0, 4:] @ Z[0, 4:])


def test_unconstrained_optimum_crosses_the_disc_and_the_barrier_solution_does_not():
    free = solve(POINT_MASS, COST, X0, np.zeros((N, 2)))
    assert DISC.h(free.X).min() < 0, "the problem must be real: the free optimum crosses"
    accepted = []
    g, cost, z0 = barrier_problem(POINT_MASS, COST, [DISC], X0, GOAL, alpha=0.1, barrier="log")
    res = solve(g, cost, z0, np.zeros((N, 2)), method="ddp",
                callback=lambda info: accepted.append(DISC.h(info.X).min()))
    assert res.converged, res.reason
    assert res.info["min_h"][0] > 0 and min(accepted) > 0
    assert np.linalg.norm(res.X[-1, :2] - GOAL[:2]) < 0.05
    # The full first step (the straight line) would have crossed: the line
    # search had to reject it.
    assert res.log[0].eps < 1.0


@pytest.mark.parametrize("barrier", ["inverse", "log-ratio"])
def test_every_barrier_function_avoids_the_disc(barrier):
    g, cost, z0 = barrier_problem(POINT_MASS, COST, [DISC], X0, GOAL, alpha=0.1, barrier=barrier)
    res = solve(g, cost, z0, np.zeros((N, 2)), method="ddp")
    assert res.converged, res.reason
    assert res.info["min_h"][0] > 0
    assert np.linalg.norm(res.X[-1, :2] - GOAL[:2]) < 0.05


def test_a_rollout_into_the_obstacle_has_non_finite_barrier_states():
    g = BarrierDynamics(POINT_MASS, [DISC], GOAL)
    z = g.lift(np.array([-0.6, 0.0, 1.0, 0.0]))
    z_next = g.step(z, np.array([10.0, 0.0]))     # into the disc
    assert DISC.h(z_next[None, :4])[0] < 0 and np.isnan(z_next[4])


def test_product_with_two_violations_is_still_unsafe():
    s1 = HalfSpace([1.0, 0, 0, 0], 0.0, "x>0")
    s2 = HalfSpace([0, 1.0, 0, 0], 0.0, "y>0")
    g = BarrierDynamics(POINT_MASS, [s1, s2], np.array([1.0, 1.0, 0, 0]), combine="product")
    Z = np.array([[-1.0, -1.0, 0, 0, 0]])               # both h < 0: product > 0
    assert np.isnan(g.f(Z, np.zeros((1, 2)))[0, 4])


def test_unsafe_start_is_refused_naming_the_function():
    with pytest.raises(ValueError, match=r"x0 is not strictly safe: disc\(x0\) = -0.25"):
        barrier_problem(POINT_MASS, COST, [DISC], np.zeros(4), GOAL, alpha=1.0)
    with pytest.raises(ValueError, match="x_eq is not strictly safe: disc"):
        BarrierDynamics(POINT_MASS, [DISC], np.zeros(4))


@pytest.mark.parametrize("kwargs, match", [
    (dict(barrier="exp"), "barrier must be one of"),
    (dict(combine="sum"), "combine must be one of"),
])
def test_bad_barrier_options(kwargs, match):
    with pytest.raises(ValueError, match=match):
        BarrierDynamics(POINT_MASS, [DISC], GOAL, **kwargs)


def test_bad_ball_is_refused():
    with pytest.raises(ValueError, match="radius must be positive"):
        Ball((0.0, 0.0), -1.0, (0, 1), 4)
    with pytest.raises(ValueError, match="outside the state"):
        Ball((0.0, 0.0), 1.0, (3, 4), 4)


def test_gains_on_x_are_the_chain_rule_of_the_z_policy():
    """u(x) = K (z(x) - z_bar) with z(x) = (x, beta(x) - beta_eq): its Jacobian in x,
    by central differences, is what gains_on_x returns."""
    g = BarrierDynamics(POINT_MASS, [DISC, HalfSpace([0, 1.0, 0, 0], -1.0, "wall")], GOAL,
                        "inverse", "each")
    rng = np.random.default_rng(5)
    K = rng.standard_normal((1, 2, g.n))
    x_bar = np.array([-1.0, 0.3, 0.2, -0.1])
    z_bar = g.lift(x_bar)
    G = g.gains_on_x(K, z_bar[None])[0]
    fd = np.empty((2, 4))
    for j in range(4):
        e = np.zeros(4)
        e[j] = 1e-6
        fd[:, j] = (K[0] @ (g.lift(x_bar + e) - z_bar) - K[0] @ (g.lift(x_bar - e) - z_bar)) / 2e-6
    np.testing.assert_allclose(G, fd, rtol=1e-6, atol=1e-8)


def test_a_defined_safety_function_has_exact_derivatives_and_is_avoided():
    from core_ddp import DefinedSafety
    from core_ddp.define import function

    @function(inputs=("px", "py", "vx", "vy"), params={"r": 0.5, "c": (0.0, 0.0)})
    def superellipse(x, u, p):
        """Outside a rounded square around c: (x - cx)^4 + (y - cy)^4 > r^4."""
        return [(x.px - p.c[0]) ** 4 + (x.py - p.c[1]) ** 4 - p.r ** 4]

    s = DefinedSafety(superellipse, {"r": 0.6, "c": (0.0, -0.3)})
    X = rng.standard_normal((6, 4))
    for j in range(4):
        e = np.zeros(4)
        e[j] = 1e-6
        np.testing.assert_allclose(s.gradient(X)[:, j], (s.h(X + e) - s.h(X - e)) / 2e-6,
                                   rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(s.hessian(X)[:, :, j],
                                   (s.gradient(X + e) - s.gradient(X - e)) / 2e-6,
                                   rtol=1e-6, atol=1e-6)
    start = np.array([-2.0, 0.05, 0.0, 0.0])
    g, cost, z0 = barrier_problem(POINT_MASS, COST, [s], start, GOAL, alpha=0.1,
                                  barrier="inverse")
    Z = np.tile(z0, (5, 1)) + 0.01 * rng.standard_normal((5, g.n))
    assert_derivatives(check_dynamics(g, Z, rng.standard_normal((5, 2))), tol=1e-6)
    res = solve(g, cost, z0, np.zeros((N, 2)), method="ddp")
    assert res.converged
    P = res.X[:, :2]
    assert np.min(P[:, 0] ** 4 + (P[:, 1] + 0.3) ** 4) > 0.6 ** 4    # the square was avoided
    assert np.linalg.norm(res.X[-1, :2] - GOAL[:2]) < 0.05


def _drifting_point():
    """x+ = x + dt (u + (0.5 sin(dt t), 0)): a model whose step depends on the time."""
    from core_ddp.define import discrete, sym

    @discrete(states=("px", "py"), controls=("ux", "uy"), params={"dt": 0.1})
    def drift(x, u, p, t):
        return [x.px + p.dt * (u.ux + 0.5 * sym.sin(p.dt * t)), x.py + p.dt * u.uy]
    return drift.dynamics()


def _rounded_square():
    from core_ddp import DefinedSafety
    from core_ddp.define import function

    @function(inputs=("px", "py"), params={"r": 0.4, "c": (1.0, 1.0)})
    def square(x, u, p):
        """Outside a rounded square around c: (x - cx)^4 + (y - cy)^4 > r^4."""
        return [(x.px - p.c[0]) ** 4 + (x.py - p.c[1]) ** 4 - p.r ** 4]
    return DefinedSafety(square)


@pytest.mark.parametrize("combine", ["each", "product"])
def test_a_time_varying_model_keeps_its_time_through_barrier_states(combine):
    # The oracle: the definition's recursion and eq. 15 written out by hand. The numpy and
    # the compiled rollouts (a quadric and a definition: one composed kernel) must both be it.
    from core_ddp.rollout import rollout
    safety = [Ball((0.0, 0.0), 0.3, (0, 1), 2, "disc"), _rounded_square()]
    g = BarrierDynamics(_drifting_point(), safety, np.array([2.0, -1.0]), "inverse", combine)
    assert g.compiled_step() is not None, "a definition keeps the compiled rollout"
    U = np.column_stack([np.full(30, 0.8), np.linspace(-0.2, 0.3, 30)])
    x = np.array([-1.0, -0.8])
    X, W = [x], []

    def h(y):
        return np.array([y @ y - 0.09, (y[0] - 1) ** 4 + (y[1] - 1) ** 4 - 0.4 ** 4])

    def beta(y):
        return 1.0 / h(y) if combine == "each" else np.array([1.0 / np.prod(h(y))])
    for k in range(30):
        x = x + 0.1 * (U[k] + np.array([0.5 * np.sin(0.1 * k), 0.0]))
        X.append(x)
        W.append(beta(x) - beta(np.array([2.0, -1.0])))
    expected = np.hstack([np.array(X[1:]), np.array(W)])
    z0 = g.lift(np.array([-1.0, -0.8]))
    for compiled in (False, True):
        Z, _, finite = rollout(g, z0, U, compiled=compiled)
        assert finite
        np.testing.assert_allclose(Z[1:], expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(g.f(Z[:-1], U), Z[1:], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(g.step(Z[7], U[7], 7), Z[8], rtol=1e-12, atol=1e-12)


def test_the_compiled_rollout_stops_where_a_defined_safety_function_is_violated():
    from core_ddp.rollout import rollout
    g = BarrierDynamics(_drifting_point(), [_rounded_square()], np.array([2.0, -1.0]), "log")
    U = np.tile([1.0, 1.0], (30, 1))                       # straight into the square
    z0 = g.lift(np.array([0.0, 0.0]))
    fast, slow = (rollout(g, z0, U, compiled=c) for c in (True, False))
    assert not fast[2] and not slow[2]
    first = np.argmax(~np.isfinite(fast[0]).all(axis=1))
    assert first == np.argmax(~np.isfinite(slow[0]).all(axis=1)) > 1
    np.testing.assert_allclose(fast[0][:first], slow[0][:first], rtol=1e-12)
