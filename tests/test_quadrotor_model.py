"""The quadrotor model: rotation readings, kinematics, equilibrium, derivatives."""

import math

import numpy as np
import pytest

from core_ddp import QuadraticCost, assert_derivatives, check_dynamics, solve
from core_ddp.discretize import RK4, Euler
from quadrotor.model import Params, Quadrotor, euler_rate_matrix, rotation_matrix

rng = np.random.default_rng(7)
ANGLES = rng.uniform([-1.2, -1.2, -math.pi], [1.2, 1.2, math.pi], (20, 3))


def skew(w):
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


@pytest.mark.parametrize("angles", ANGLES)
def test_rotation_is_orthonormal_with_det_one(angles):
    R = rotation_matrix(*angles)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-14)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)


def test_the_printed_matrix_is_not_orthonormal_but_its_third_column_is_the_printed_thrust():
    phi, theta, psi = 0.4, -0.3, 1.0
    C = rotation_matrix(phi, theta, psi, "printed")
    assert np.abs(C.T @ C - np.eye(3)).max() > 1e-2          # the typo in row 3, column 2
    b = Quadrotor(rotation="printed").thrust_direction(np.r_[np.zeros(6), phi, theta, psi, 0, 0, 0])
    np.testing.assert_allclose(b, C[:, 2], atol=1e-15)
    np.testing.assert_allclose(b, [-math.sin(theta), math.sin(phi) * math.cos(theta),
                                   math.cos(phi) * math.cos(theta)], atol=1e-15)
    # The transposed reading is the printed matrix, typo fixed, transposed.
    C_fixed = C.copy()
    C_fixed[2, 1] = (math.sin(theta) * math.sin(psi) * math.cos(phi)
                     - math.sin(phi) * math.cos(psi))
    np.testing.assert_allclose(rotation_matrix(phi, theta, psi), C_fixed.T, atol=1e-15)


@pytest.mark.parametrize("angles", ANGLES[:8])
def test_thrust_direction_is_R_e3(angles):
    x = np.r_[np.zeros(6), angles, np.zeros(3)]
    np.testing.assert_allclose(Quadrotor().thrust_direction(x), rotation_matrix(*angles)[:, 2],
                               atol=1e-15)


@pytest.mark.parametrize("angles", ANGLES[:8])
def test_euler_rates_of_eq10_give_dR_dt_equal_R_times_skew_omega(angles):
    omega = rng.standard_normal(3)
    eta_dot = euler_rate_matrix(angles[0], angles[1]) @ omega
    h = 1e-6
    dR = (rotation_matrix(*(angles + h * eta_dot)) - rotation_matrix(*(angles - h * eta_dot))) / (2 * h)
    np.testing.assert_allclose(dR, rotation_matrix(*angles) @ skew(omega), atol=1e-8)


@pytest.mark.parametrize("rotation", ["transposed", "printed"])
def test_hover_thrust_is_an_equilibrium(rotation):
    p = Params()
    model = Quadrotor(p, rotation)
    X = np.zeros((5, 12))
    X[:, :3] = rng.standard_normal((5, 3))
    X[:, 8] = rng.uniform(-3, 3, 5)   # any yaw
    U = np.full((5, 4), p.m * p.g / 4)
    np.testing.assert_allclose(model.F(X, U), 0.0, atol=1e-14)


@pytest.mark.parametrize("rotation", ["transposed", "printed"])
@pytest.mark.parametrize("scheme, dt", [(Euler, 0.01), (RK4, 0.05)])
def test_derivatives_match_central_differences(rotation, scheme, dt):
    X = np.hstack([rng.standard_normal((6, 6)), rng.uniform(-1, 1, (6, 3)), rng.standard_normal((6, 3))])
    U = rng.uniform(0.5, 2.0, (6, 4))
    dyn = scheme(Quadrotor(rotation=rotation, force=(0.1, -0.2, 0.05)), dt)
    assert_derivatives(check_dynamics(dyn, X, U), tol=1e-7)


def test_scalar_and_batched_dynamics_agree():
    model = Quadrotor(force=(0.1, 0.2, -0.3))
    X = np.hstack([rng.standard_normal((6, 6)), rng.uniform(-1, 1, (6, 3)), rng.standard_normal((6, 3))])
    U = rng.uniform(0.5, 2.0, (6, 4))
    for x, u, F in zip(X, U, model.F(X, U)):
        np.testing.assert_allclose(model.F_point(x, u), F, rtol=1e-13, atol=1e-13)


def test_rk4_is_fourth_order_against_scipy():
    from scipy.integrate import solve_ivp
    model = Quadrotor()
    x = np.r_[0, 0, 0, 1, -1, 0.5, 0.3, -0.2, 0.5, 1.0, -0.5, 0.2]
    u = np.array([1.3, 1.1, 1.4, 1.2])
    ref = solve_ivp(lambda t, y: model.F_point(y, u), (0, 0.1), x, method="DOP853",
                    rtol=1e-13, atol=1e-13).y[:, -1]

    def error(h):
        y = x.copy()
        for _ in range(round(0.1 / h)):
            y = RK4(model, h).step(y, u)
        return np.linalg.norm(y - ref)

    ratio = error(0.05) / error(0.025)
    assert 12 < ratio < 20      # 2^4 = 16 for a fourth-order method


def test_near_the_singularity_the_model_refuses():
    model = Quadrotor()
    x = np.zeros(12)
    x[7] = math.radians(89.0)
    with pytest.raises(ValueError, match="theta = 1.5533 rad, beyond theta_max"):
        model.check_state(x, "x0")
    assert np.all(np.isnan(model.F(x[None], np.ones((1, 4)))))
    assert np.all(np.isnan(model.F_point(x, np.ones(4))))
    cost = QuadraticCost(np.zeros((12, 12)), np.eye(4), np.eye(12))
    with pytest.raises(ValueError, match="initial rollout"):
        solve(Euler(model, 0.01), cost, x, np.ones((5, 4)))


@pytest.mark.parametrize("bad, match", [
    (dict(rotation="R"), "rotation must be one of"),
    (dict(force=(1.0, 2.0)), "force must be 3 finite numbers"),
    (dict(theta_max=2.0), "theta_max"),
])
def test_bad_model_arguments(bad, match):
    with pytest.raises(ValueError, match=match):
        Quadrotor(**bad)


def test_bad_parameters():
    with pytest.raises(ValueError, match="parameter m must be a positive number"):
        Params(m=-1.0)
