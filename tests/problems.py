"""Small problems for the core's tests, with hand-derived exact derivatives."""

import numpy as np

from core_ddp import Dynamics


class Pendulum(Dynamics):
    """Damped pendulum, explicit Euler: x = (angle, rate), u = torque.

    x+ = (x0 + dt x1, x1 + dt (-a sin x0 - b x1 + c u)), a = g/l, c = 1/(m l^2).
    """

    n, m = 2, 1

    def __init__(self, dt=0.05, a=9.81, b=0.1, c=1.0):
        self.dt, self.a, self.b, self.c = dt, a, b, c

    def f(self, X, U):
        dt = self.dt
        return np.stack([X[:, 0] + dt * X[:, 1],
                         X[:, 1] + dt * (-self.a * np.sin(X[:, 0]) - self.b * X[:, 1]
                                         + self.c * U[:, 0])], axis=1)

    def jacobians(self, X, U):
        B, dt = X.shape[0], self.dt
        f_x = np.zeros((B, 2, 2))
        f_x[:, 0, 0] = 1.0
        f_x[:, 0, 1] = dt
        f_x[:, 1, 0] = -dt * self.a * np.cos(X[:, 0])
        f_x[:, 1, 1] = 1.0 - dt * self.b
        f_u = np.zeros((B, 2, 1))
        f_u[:, 1, 0] = dt * self.c
        return f_x, f_u

    def hessian_contraction(self, X, U, lam):
        B = X.shape[0]
        f_xx = np.zeros((B, 2, 2))
        f_xx[:, 0, 0] = lam[:, 1] * self.dt * self.a * np.sin(X[:, 0])
        return f_xx, np.zeros((B, 1, 2)), np.zeros((B, 1, 1))


class BentInput(Dynamics):
    """x+ = x + u - gamma u * u (elementwise, n = m): f_uu = -2 gamma I.

    With a large terminal gradient, V_x f_uu makes Q_uu indefinite.
    """

    def __init__(self, size=2, gamma=0.1):
        self.n = self.m = size
        self.gamma = gamma

    def f(self, X, U):
        return X + U - self.gamma * U * U

    def jacobians(self, X, U):
        B = X.shape[0]
        eye = np.broadcast_to(np.eye(self.n), (B, self.n, self.n))
        return eye, np.einsum("bi,ij->bij", 1.0 - 2.0 * self.gamma * U, np.eye(self.n))

    def hessian_contraction(self, X, U, lam):
        B = X.shape[0]
        return (np.zeros((B, self.n, self.n)), np.zeros((B, self.m, self.n)),
                np.einsum("bi,ij->bij", -2.0 * self.gamma * lam, np.eye(self.n)))


def random_lq(rng, n, m, N):
    """A random stabilisable LQ problem: (A, B, Q, R, Qf, x0, N)."""
    A = np.eye(n) + 0.2 * rng.standard_normal((n, n))
    B = rng.standard_normal((n, m))
    Mq = rng.standard_normal((n, n))
    Q = Mq @ Mq.T / n
    Mr = rng.standard_normal((m, m))
    R = Mr @ Mr.T / m + 0.1 * np.eye(m)
    Qf = 10.0 * np.eye(n) + Q
    x0 = rng.standard_normal(n)
    return A, B, Q, R, Qf, x0, N


def riccati(A, B, Q, R, Qf, N):
    """Finite-horizon discrete Riccati recursion: gains K_t [N, m, n] and P_0."""
    P = Qf
    K = np.empty((N, B.shape[1], A.shape[0]))
    for t in range(N - 1, -1, -1):
        S = R + B.T @ P @ B
        K[t] = -np.linalg.solve(S, B.T @ P @ A)
        P = Q + A.T @ P @ (A + B @ K[t])
        P = 0.5 * (P + P.T)
    return K, P
