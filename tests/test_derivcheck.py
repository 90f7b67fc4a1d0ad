"""The derivative checker against central differences: it passes exact
derivatives and catches wrong ones, block by block."""

import numpy as np
import pytest

from core_ddp import QuadraticCost, assert_derivatives, check_cost, check_dynamics
from tests.problems import BentInput, Pendulum

rng = np.random.default_rng(0)


def test_exact_models_pass():
    X, U = rng.standard_normal((6, 2)), rng.standard_normal((6, 1))
    assert_derivatives(check_dynamics(Pendulum(), X, U), tol=1e-7)
    assert_derivatives(check_dynamics(BentInput(), X, rng.standard_normal((6, 2))), tol=1e-7)
    cost = QuadraticCost(np.diag([1.0, 2.0]), [[0.5]], np.eye(2), x_ref=rng.standard_normal((7, 2)))
    assert_derivatives(check_cost(cost, rng.standard_normal((7, 2)), rng.standard_normal((7, 1))))


class WrongCurvature(Pendulum):
    def hessian_contraction(self, X, U, lam):
        f_xx, f_ux, f_uu = super().hessian_contraction(X, U, lam)
        return 2 * f_xx, f_ux, f_uu


class WrongJacobian(Pendulum):
    def jacobians(self, X, U):
        f_x, f_u = super().jacobians(X, U)
        return f_x, 1.01 * f_u


@pytest.mark.parametrize("model, block", [(WrongCurvature(), "f_xx"), (WrongJacobian(), "f_u")])
def test_wrong_derivatives_are_caught_and_named(model, block):
    X, U = rng.standard_normal((4, 2)), rng.standard_normal((4, 1))
    with pytest.raises(AssertionError, match=block):
        assert_derivatives(check_dynamics(model, X, U), tol=1e-6)
