"""The quadrotor model: rotation readings, kinematics, equilibrium, derivatives, integrators."""

import math

import numpy as np
import pytest

from core_ddp import QuadraticCost, assert_derivatives, check_dynamics, solve
from quadrotor import model as quad
from quadrotor.model import Params, euler_rate_matrix, rotation_matrix

rng = np.random.default_rng(7)
ANGLES = rng.uniform([-1.2, -1.2, -math.pi], [1.2, 1.2, math.pi], (20, 3))


def skew(w):
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


def states(B):
    return np.hstack([rng.standard_normal((B, 6)), rng.uniform(-1, 1, (B, 3)),
                      rng.standard_normal((B, 3))])


@pytest.mark.parametrize("angles", ANGLES)
def test_rotation_is_orthonormal_with_det_one(angles):
    R = rotation_matrix(*angles)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-14)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)


def test_the_printed_matrix_is_not_orthonormal_but_its_third_column_is_the_printed_thrust():
    phi, theta, psi = 0.4, -0.3, 1.0
    C = rotation_matrix(phi, theta, psi, "printed")
    assert np.abs(C.T @ C - np.eye(3)).max() > 1e-2          # the typo in row 3, column 2
    b = quad.thrust_direction(np.r_[np.zeros(6), phi, theta, psi, 0, 0, 0], "printed")
    np.testing.assert_allclose(b, [-math.sin(theta), math.sin(phi) * math.cos(theta),
                                   math.cos(phi) * math.cos(theta)], atol=1e-15)
    # The transposed reading is the printed matrix, typo fixed, transposed.
    C_fixed = C.copy()
    C_fixed[2, 1] = (math.sin(theta) * math.sin(psi) * math.cos(phi)
                     - math.sin(phi) * math.cos(psi))
    np.testing.assert_allclose(rotation_matrix(phi, theta, psi), C_fixed.T, atol=1e-15)


@pytest.mark.parametrize("rotation", ["transposed", "printed"])
def test_the_thrust_direction_is_the_third_column_of_the_rotation_matrix(rotation):
    for angles in ANGLES:
        x = np.r_[np.zeros(6), angles, np.zeros(3)]
        np.testing.assert_allclose(quad.thrust_direction(x, rotation),
                                   rotation_matrix(*angles, rotation) @ [0.0, 0.0, 1.0],
                                   atol=1e-15)


@pytest.mark.parametrize("angles", ANGLES[:8])
def test_euler_rates_of_eq10_give_dR_dt_equal_R_times_skew_omega(angles):
    omega = rng.standard_normal(3)
    eta_dot = euler_rate_matrix(angles[0], angles[1]) @ omega
    h = 1e-6
    dR = (rotation_matrix(*(angles + h * eta_dot))
          - rotation_matrix(*(angles - h * eta_dot))) / (2 * h)
    np.testing.assert_allclose(dR, rotation_matrix(*angles) @ skew(omega), atol=1e-8)


@pytest.mark.parametrize("rotation", ["transposed", "printed"])
def test_the_generated_step_is_the_definition_and_the_thrust_is_R_e3(rotation):
    # Oracle: the definition evaluated in floats (no generated code), and R e3 for eq. 6.
    model = quad.dynamics(rotation, "euler", 0.01, force=(0.1, -0.2, 0.05))
    X, U = states(6), rng.uniform(0.5, 2.0, (6, 4))
    F = np.array([quad.quadrotor(rotation).value(x, u, {"force": (0.1, -0.2, 0.05)})
                  for x, u in zip(X, U)])
    np.testing.assert_allclose(model.f(X, U), X + 0.01 * F, rtol=1e-13, atol=1e-13)
    for x, u, row in zip(X, U, F):
        b = rotation_matrix(*x[6:9], rotation)[:, 2]
        np.testing.assert_allclose(row[3:6], u.sum() / 0.5 * b + np.array([0.2, -0.4, 0.1])
                                   - [0, 0, 9.81], atol=1e-12)
        np.testing.assert_allclose(model.step(x, u), x + 0.01 * row, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("rotation", ["transposed", "printed"])
def test_hover_thrust_is_an_equilibrium(rotation):
    p = Params()
    X = np.zeros((5, 12))
    X[:, :3] = rng.standard_normal((5, 3))
    X[:, 8] = rng.uniform(-3, 3, 5)   # any yaw
    U = np.full((5, 4), p.m * p.g / 4)
    for integrator in ("euler", "semi-implicit"):
        np.testing.assert_allclose(quad.dynamics(rotation, integrator).f(X, U), X, atol=1e-14)


@pytest.mark.parametrize("rotation", ["transposed", "printed"])
@pytest.mark.parametrize("integrator, dt", [("euler", 0.01), ("semi-implicit", 0.02),
                                            ("rk4", 0.05)])
def test_derivatives_match_central_differences(rotation, integrator, dt):
    X, U = states(6), rng.uniform(0.5, 2.0, (6, 4))
    dyn = quad.dynamics(rotation, integrator, dt, force=(0.1, -0.2, 0.05))
    if integrator == "rk4" and rotation == "printed":   # numba's first RK4 compile takes ~40 s:
        dyn.compiled = False                           # one reading is enough in the tests
    assert_derivatives(check_dynamics(dyn, X, U), tol=1e-7)


@pytest.mark.parametrize("integrator", ["euler", "semi-implicit", "rk4"])
def test_compiled_derivatives_equal_the_numpy_ones(integrator):
    pytest.importorskip("numba")
    X, U = states(50), rng.uniform(0.5, 2.0, (50, 4))
    dyn = quad.dynamics("transposed", integrator, 0.02, force=(0.1, -0.2, 0.05))
    fast = dyn.derivatives(X, U, compiled=True)
    slow = dyn.derivatives(X, U, compiled=False)
    for a, b in zip(fast, slow):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-13)


def test_semi_implicit_euler_steps_the_velocities_first():
    x, u = states(1)[0], rng.uniform(0.5, 2.0, 4)
    dt = 0.02
    F = quad.quadrotor().value(x, u)
    v = np.r_[x[3:6], x[9:12]] + dt * np.r_[F[3:6], F[9:12]]      # velocities and rates first
    y = x.copy()
    y[3:6], y[9:12] = v[:3], v[3:]
    G = quad.quadrotor().value(y, u)                               # then the rest, with them
    expected = y.copy()
    expected[0:3] = x[0:3] + dt * G[0:3]
    expected[6:9] = x[6:9] + dt * G[6:9]
    np.testing.assert_allclose(quad.dynamics(integrator="semi-implicit", dt=dt).step(x, u),
                               expected, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("integrator, order", [("rk4", 4), ("euler", 1), ("semi-implicit", 1)])
def test_integrators_have_their_order_against_scipy(integrator, order):
    from scipy.integrate import solve_ivp
    d = quad.quadrotor()
    x = np.r_[0, 0, 0, 1, -1, 0.5, 0.3, -0.2, 0.5, 1.0, -0.5, 0.2]
    u = np.array([1.3, 1.1, 1.4, 1.2])
    ref = solve_ivp(lambda t, y: d.value(y, u), (0, 0.1), x, method="DOP853",
                    rtol=1e-13, atol=1e-13).y[:, -1]

    def error(h):
        model, y = quad.dynamics(integrator=integrator, dt=h), x.copy()
        for _ in range(round(0.1 / h)):
            y = model.step(y, u)
        return np.linalg.norm(y - ref)

    ratio = error(0.05 / 4) / error(0.05 / 8)
    assert 2 ** order * 0.75 < ratio < 2 ** order * 1.25


def test_near_the_singularity_the_model_refuses():
    x = np.zeros(12)
    x[7] = math.radians(89.0)
    with pytest.raises(ValueError, match="theta = 1.5533 rad, beyond theta_max"):
        quad.check_state(x, "x0")
    model = quad.dynamics()
    assert np.all(np.isnan(model.f(x[None], np.ones((1, 4)))))
    assert np.all(np.isnan(model.step(x, np.ones(4))))
    cost = QuadraticCost(np.zeros((12, 12)), np.eye(4), np.eye(12))
    with pytest.raises(ValueError, match="initial rollout"):
        solve(model, cost, x, np.ones((5, 4)))


@pytest.mark.parametrize("bad, match", [
    (dict(rotation="R"), "rotation must be one of"),
    (dict(integrator="leapfrog"), "integrator must be one of"),
    (dict(force=(1.0, 2.0)), "force must be 3 finite numbers"),
    (dict(theta_max=2.0), "theta_max"),
    (dict(dt=-0.01), "dt must be a positive"),
])
def test_bad_model_arguments(bad, match):
    with pytest.raises(ValueError, match=match):
        quad.dynamics(**bad)


def test_bad_parameters():
    with pytest.raises(ValueError, match="parameter m must be a positive number"):
        Params(m=-1.0)
