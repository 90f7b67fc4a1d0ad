"""Bad input is refused before any iteration, with the argument named; a
non-finite rollout is rejected by the line search and never returned."""

import numpy as np
import pytest

from core_ddp import Dynamics, LinearDynamics, Options, Policy, QuadraticCost, check_dynamics, solve
from core_ddp.models import FiniteDifferenceWarning

A, B = np.eye(2), np.array([[0.0], [1.0]])
DYN = LinearDynamics(A, B)
COST = QuadraticCost(np.eye(2), [[1.0]], np.eye(2))
X0 = np.array([1.0, 0.0])
U0 = np.zeros((10, 1))


@pytest.mark.parametrize("kwargs, match", [
    (dict(x0=np.zeros(3)), "x0 must have shape"),
    (dict(x0=np.array([np.nan, 0.0])), "x0 must be finite"),
    (dict(U0=np.zeros((10, 2))), r"U0 must have shape \(N, 1\)"),
    (dict(U0=np.zeros(10)), "U0 must be 2-dimensional"),
    (dict(U0=np.full((10, 1), np.inf)), "U0 must be finite"),
    (dict(U0=np.zeros((0, 1))), "U0 must have shape"),
    (dict(control_bounds=(1.0, -1.0)), "lower > upper"),
    (dict(control_bounds=(np.nan, 1.0)), "contains NaN"),
    (dict(control_bounds=(np.zeros(3), 1.0)), "control_bounds lower must be"),
    (dict(control_bounds=1.0), "must be a pair"),
    (dict(method="newton"), "method must be one of"),
    (dict(regularization="both"), "regularization must be one of"),
    (dict(eps=(0.5, 0.25)), "eps must decrease strictly from 1"),
    (dict(eps_batch=0), "eps_batch must be an integer >= 1, got 0"),
    (dict(eps_batch=2.5), "eps_batch must be an integer >= 1, got 2.5"),
    (dict(max_iter=-1), "max_iter"),
    (dict(xi=np.nan), "xi must be a finite number"),
    (dict(mu_factor=1.0), "mu_factor must be > 1"),
    (dict(toleranse=1e-3), "unknown solver option"),
])
def test_bad_solver_input_is_refused(kwargs, match):
    args = dict(x0=X0, U0=U0)
    args.update({k: kwargs.pop(k) for k in list(kwargs) if k in args})
    with pytest.raises(ValueError, match=match):
        solve(DYN, COST, args["x0"], args["U0"], **kwargs)


@pytest.mark.parametrize("make, match", [
    (lambda: QuadraticCost(np.ones((2, 3)), [[1.0]], np.eye(2)), "Q must be a square matrix"),
    (lambda: QuadraticCost([[1.0, 2.0], [0.0, 1.0]], [[1.0]], np.eye(2)), "Q must be symmetric"),
    (lambda: QuadraticCost(np.eye(2), [[np.nan]], np.eye(2)), "R must be finite"),
    (lambda: QuadraticCost(np.eye(2), [[1.0]], np.eye(3)), "Qf must be 2x2"),
    (lambda: QuadraticCost(np.eye(2), [[1.0]], np.eye(2), x_ref=np.zeros(3)),
     "x_ref must have shape"),
    (lambda: LinearDynamics(np.ones((2, 3)), B), "A must be square"),
    (lambda: LinearDynamics(A, np.ones((3, 1))), "B must have 2 rows"),
    (lambda: LinearDynamics(A, B, c=[np.inf, 0.0]), "c must be finite"),
])
def test_bad_model_input_is_refused(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_mismatched_dimensions_are_refused():
    with pytest.raises(ValueError, match=r"dynamics \(n, m\) = \(2, 1\) does not match"):
        solve(DYN, QuadraticCost(np.eye(3), [[1.0]], np.eye(3)), X0, U0)


def test_bad_policy_warm_start_is_refused():
    bad = Policy(np.zeros((11, 2)), U0, np.zeros((10, 1, 3)), np.zeros((10, 1)))
    with pytest.raises(ValueError, match=r"U0.K must have shape \(10, 1, 2\)"):
        solve(DYN, COST, X0, bad)


class AsymmetricHessianCost(QuadraticCost):
    def running_derivatives(self, X, U):
        l_x, l_u, l_xx, l_ux, l_uu = super().running_derivatives(X, U)
        return l_x, l_u, l_xx + np.array([[0.0, 1.0], [0.0, 0.0]]), l_ux, l_uu


def test_a_model_returning_a_non_symmetric_hessian_is_refused():
    with pytest.raises(ValueError, match="l_xx must be symmetric"):
        solve(DYN, AsymmetricHessianCost(np.eye(2), [[1.0]], np.eye(2)), X0, U0)


def test_a_model_with_only_f_is_solved_by_finite_differences_with_one_warning():
    from tests.problems import Pendulum
    exact = Pendulum()

    class OnlyF(Dynamics):
        n, m = 2, 1

        def f(self, X, U):
            return exact.f(X, U)

    cost = QuadraticCost(np.diag([0.1, 0.0]), [[0.01]], np.diag([1000.0, 100.0]),
                         x_ref=np.array([np.pi, 0.0]))
    U = np.zeros((60, 1))
    with pytest.warns(FiniteDifferenceWarning) as caught:
        fd = solve(OnlyF(), cost, np.zeros(2), U, method="hybrid")
        solve(OnlyF(), cost, np.zeros(2), U, method="ddp", max_iter=3)
    assert len(caught) == 2            # jacobians and second derivatives, each said once
    ref = solve(exact, cost, np.zeros(2), U, method="hybrid")
    assert fd.converged and ref.converged
    assert fd.cost == pytest.approx(ref.cost, rel=1e-7)
    np.testing.assert_allclose(fd.U, ref.U, atol=1e-4)


class Transposed(Dynamics):
    """A model whose hessian_contraction returns f_xu (rows x) instead of f_ux (rows u)."""

    n, m = 3, 1

    def f(self, X, U):
        return X + U

    def jacobians(self, X, U):
        B = X.shape[0]
        return np.broadcast_to(np.eye(3), (B, 3, 3)), np.ones((B, 3, 1))

    def hessian_contraction(self, X, U, lam):
        B = X.shape[0]
        return np.zeros((B, 3, 3)), np.zeros((B, 3, 1)), np.zeros((B, 1, 1))


def test_a_transposed_f_ux_is_named_in_solve_and_check_dynamics():
    cost = QuadraticCost(np.eye(3), [[1.0]], np.eye(3))
    for call in (lambda: solve(Transposed(), cost, np.ones(3), np.zeros((5, 1)), method="ddp"),
                 lambda: check_dynamics(Transposed(), np.ones((4, 3)), np.zeros((4, 1)))):
        with pytest.raises(ValueError, match=r"f_ux of shape \(\d+, 3, 1\), expected \(\d+, 1, 3\) "
                                             r"\(that is f_xu"):
            call()


class BadEntries(Dynamics):
    """A linear model that returns the given second-derivative entries."""

    n, m = 2, 1

    def __init__(self, index, values):
        self.index, self.values = np.array(index), values

    def f(self, X, U):
        return DYN.f(X, U)

    def jacobians(self, X, U):
        return DYN.jacobians(X, U)

    def hessian_entries(self, X, U):
        return self.index, self.values(X.shape[0])


@pytest.mark.parametrize("index, values, match", [
    ([[0, 1, 0]], lambda B: np.zeros((B, 1)), r"0 <= j <= k < 3"),        # j > k
    ([[2, 0, 0]], lambda B: np.zeros((B, 1)), r"0 <= i < 2"),            # no f_2
    ([[0, 0, 1], [0, 0, 1]], lambda B: np.zeros((B, 2)), "more than once"),
    ([[0, 0, 1]], lambda B: np.zeros((B, 2)), r"values \(10, E\)"),
    ([[0, 0, 1]], lambda B: np.full((B, 1), np.nan), "not finite"),
])
def test_bad_hessian_entries_are_refused(index, values, match):
    with pytest.raises(ValueError, match=match):
        solve(BadEntries(index, values), COST, X0, U0, method="ddp")


class Cliff(Dynamics):
    """x+ = x + u, but the state becomes NaN beyond x = 1.5 (say, a model
    leaving its domain). The goal x = 3 lies beyond the cliff."""

    n, m = 1, 1

    def f(self, X, U):
        Xn = X + U
        return np.where(Xn > 1.5, np.nan, Xn)

    def jacobians(self, X, U):
        b = X.shape[0]
        return np.ones((b, 1, 1)), np.ones((b, 1, 1))

    def hessian_contraction(self, X, U, lam):
        b = X.shape[0]
        return np.zeros((b, 1, 1)), np.zeros((b, 1, 1)), np.zeros((b, 1, 1))


def test_non_finite_rollouts_are_rejected_never_returned():
    cost = QuadraticCost([[0.0]], [[0.01]], [[100.0]], x_ref=np.array([3.0]))
    res = solve(Cliff(), cost, np.zeros(1), np.zeros((5, 1)), max_iter=50)
    assert np.all(np.isfinite(res.X)) and np.all(np.isfinite(res.U))
    assert np.isfinite(res.cost)
    assert res.X.max() <= 1.5
    assert np.all(np.diff(res.costs) <= 0)
    assert res.reason


def test_a_non_finite_initial_rollout_is_refused():
    cost = QuadraticCost([[0.0]], [[0.01]], [[100.0]])
    with pytest.raises(ValueError, match="initial rollout .* not finite"):
        solve(Cliff(), cost, np.zeros(1), np.full((5, 1), 2.0))


def test_options_object_and_overrides_combine():
    opts = Options(method="ilqr", max_iter=3)
    res = solve(DYN, COST, X0, U0, options=opts, verbose=False)
    assert res.iterations <= 3


def test_check_dynamics_refuses_the_entries_that_solve_refuses():
    bad = BadEntries([[0, 1, 0]], lambda B: np.zeros((B, 1)))       # j > k
    with pytest.raises(ValueError, match=r"0 <= j <= k < 3"):
        check_dynamics(bad, np.ones((4, 2)), np.zeros((4, 1)))


class SteepCost(QuadraticCost):
    """0.5 u^2 R, and 0.5 (x_N - 2000)^2 + exp(x_N) at the end: the first Newton step (to
    x_N near 1000) makes exp overflow in a trial the line search must reject quietly."""

    def terminal(self, x):
        return super().terminal(x) + float(np.exp(x[0]))

    def terminal_derivatives(self, x):
        l_x, l_xx = super().terminal_derivatives(x)
        e = np.exp(x[0])
        return l_x + e, l_xx + e


def test_rejected_line_search_trials_do_not_leak_overflow_warnings():
    import warnings
    cost = SteepCost([[0.0]], [[1e-3]], [[1.0]], x_ref=np.array([2000.0]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")                  # any RuntimeWarning fails the test
        res = solve(LinearDynamics([[1.0]], [[1.0]]), cost, np.array([0.0]), np.zeros((5, 1)),
                    max_iter=50)
    assert np.isfinite(res.cost) and res.log[0].eps < 1.0   # the full first step was rejected


class NaNLater(Dynamics):
    """x+ = x + u whose Jacobians turn NaN once x passes 0.5 (a model bug)."""

    n, m = 1, 1

    def f(self, X, U):
        return X + U

    def jacobians(self, X, U):
        f_x = np.where(X[:, :, None] > 0.5, np.nan, 1.0)
        return f_x, np.ones((X.shape[0], 1, 1))

    def hessian_entries(self, X, U):
        return np.zeros((0, 3), dtype=np.int64), np.zeros((X.shape[0], 0))


def test_nan_jacobians_after_the_first_iteration_are_named():
    cost = QuadraticCost([[1.0]], [[1.0]], [[100.0]], x_ref=np.array([1.0]))
    res = solve(NaNLater(), cost, np.array([0.0]), np.zeros((5, 1)))
    assert not res.converged
    assert res.reason.startswith("derivatives: f_x of NaNLater: not finite at step"), res.reason


def test_unbatched_points_for_the_derivative_checks_are_refused_by_name():
    from core_ddp import check_cost
    dyn = LinearDynamics(np.eye(2), np.ones((2, 1)))
    with pytest.raises(ValueError, match="X must be 2-dimensional, got shape"):
        check_dynamics(dyn, np.zeros(2), np.zeros(1))
    with pytest.raises(ValueError, match=r"X and U must be batches of points, \[B, 2\] and"):
        check_cost(QuadraticCost(np.eye(2), [[1.0]], np.eye(2)), np.zeros((3, 2)),
                   np.zeros((4, 1)))


def test_integer_options_of_any_kind_are_taken_and_bools_are_not():
    assert Options(max_iter=np.int64(5)).max_iter == 5
    assert Options(boxqp={"max_iter": np.int32(7)}).boxqp.max_iter == 7
    with pytest.raises(ValueError, match="max_iter must be a non-negative integer, got True"):
        Options(max_iter=True)


def test_a_horizon_that_cannot_fit_in_memory_is_refused_with_the_estimate():
    from core_ddp import check_memory
    from core_ddp._checks import physical_memory
    if physical_memory() is None:
        pytest.skip("this system does not say its memory size")
    with pytest.raises(ValueError, match=r"part1.N = 1000000000000 steps \(n = 12, m = 4\) "
                                         r"need about .* TB of memory; this machine has"):
        check_memory(10**12, 12, 4, "part1.N")
    check_memory(800, 12, 4, "part1.N")


def test_ilqr_gets_the_iterations_gauss_newton_needs_by_default():
    """Part 1 by Gauss-Newton alone takes about 390 iterations (docs/performance.md): with
    no max_iter, iLQR's own limit lets it converge; DDP's stays 200."""
    from core_ddp.options import MAX_ITER
    from quadrotor import config, part1
    prob = part1.build(config.load())
    res = solve(prob.dynamics, prob.cost, prob.x0, prob.U0, method="ilqr")
    assert res.converged and 200 < res.iterations <= MAX_ITER["ilqr"], res.reason
    assert Options().iteration_limit == 200 and Options(max_iter=7).iteration_limit == 7
