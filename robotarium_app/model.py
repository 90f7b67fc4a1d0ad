"""The Robotarium robot as a unicycle driven by its wheel speeds.

State x = (x, y, theta) [3] (m, m, rad); control u = (omega_l, omega_r) [2],
the left and right wheel speeds (rad/s). Body velocities
(v, omega) = (r/2 (omega_l + omega_r), r/L (omega_r - omega_l)), and the
simulator's own Euler step at its TIME_STEP:

    x+ = x + dt (v cos theta, v sin theta, omega).

Planning in wheel speeds makes the wheel-speed limit |omega_l|, |omega_r| <=
limit a box, which is exactly the coupled (v, omega) limit of the robot
((2 v -+ L omega) / (2 r) within +-limit).
"""

from __future__ import annotations

import math

import numpy as np

from core_ddp import Dynamics
from core_ddp.models import CompiledStep
from core_ddp.rollout import step_kernel

WHEEL_RADIUS = 0.016     # m
AXLE_LENGTH = 0.11       # m (the testbed's 2.1.0 value; the 2020 release says 0.105)
WHEEL_LIMIT = 12.5       # rad/s
ROBOT_RADIUS = 0.055     # m (robot diameter 0.11)
TIME_STEP = 0.033        # s


def wheels_to_unicycle(U, r=WHEEL_RADIUS, L=AXLE_LENGTH):
    """U [..., 2] wheel speeds -> [..., 2] (v, omega)."""
    U = np.asarray(U, dtype=float)
    return np.stack([0.5 * r * (U[..., 0] + U[..., 1]), r / L * (U[..., 1] - U[..., 0])], axis=-1)


def unicycle_to_wheels(V, r=WHEEL_RADIUS, L=AXLE_LENGTH):
    """V [..., 2] (v, omega) -> [..., 2] wheel speeds (omega_l, omega_r)."""
    V = np.asarray(V, dtype=float)
    return np.stack([(2 * V[..., 0] - L * V[..., 1]) / (2 * r),
                     (2 * V[..., 0] + L * V[..., 1]) / (2 * r)], axis=-1)


def wrap(a):
    """Angles to (-pi, pi]."""
    return -np.remainder(-np.asarray(a) + math.pi, 2 * math.pi) + math.pi


class WheelUnicycle(Dynamics):
    """x+ = x + dt (v cos theta, v sin theta, omega) with (v, omega) from wheel speeds."""

    n, m = 3, 2

    def __init__(self, dt=TIME_STEP, r=WHEEL_RADIUS, L=AXLE_LENGTH):
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be positive, got {dt!r}")
        self.dt, self.r, self.L = float(dt), float(r), float(L)
        self.W = np.array([[0.5 * r, 0.5 * r], [-r / L, r / L]])   # (v, omega) = W u

    def f(self, X, U):
        V = U @ self.W.T
        c, s = np.cos(X[:, 2]), np.sin(X[:, 2])
        return X + self.dt * np.stack([V[:, 0] * c, V[:, 0] * s, V[:, 1]], axis=1)

    def step(self, x, u):
        xs, ys, th = x.tolist()
        v = self.W[0, 0] * (u[0] + u[1])
        w = self.W[1, 1] * (u[1] - u[0])
        dt = self.dt
        return np.array([xs + dt * v * math.cos(th), ys + dt * v * math.sin(th), th + dt * w])

    def compiled_step(self):
        if _step_kernel is None:
            return None
        return CompiledStep(_step_kernel, np.array([self.dt, self.W[0, 0], self.W[1, 1]]))

    def jacobians(self, X, U):
        B = X.shape[0]
        v = U @ self.W[0]
        c, s = np.cos(X[:, 2]), np.sin(X[:, 2])
        f_x = np.broadcast_to(np.eye(3), (B, 3, 3)).copy()
        f_x[:, 0, 2] = -self.dt * v * s
        f_x[:, 1, 2] = self.dt * v * c
        f_u = np.zeros((B, 3, 2))
        f_u[:, 0, :] = self.dt * c[:, None] * self.W[0]
        f_u[:, 1, :] = self.dt * s[:, None] * self.W[0]
        f_u[:, 2, :] = self.dt * self.W[1]
        return f_x, f_u

    def hessian_entries(self, X, U):
        """x+ and y+ in (theta, theta) and (theta, u_j) (`core_ddp.models.SecondOrder`)."""
        v = U @ self.W[0]
        dc, ds = self.dt * np.cos(X[:, 2]), self.dt * np.sin(X[:, 2])
        index = np.array([(0, 2, 2), (1, 2, 2), (0, 2, 3), (0, 2, 4), (1, 2, 3), (1, 2, 4)])
        values = np.stack([-v * dc, -v * ds, -ds * self.W[0, 0], -ds * self.W[0, 1],
                           dc * self.W[0, 0], dc * self.W[0, 1]], axis=1)
        return index, values

@step_kernel
def _step_kernel(x, u, p, out):
    """`WheelUnicycle.step` compiled, p = (dt, r / 2, r / L)."""
    dt, v, w = p[0], p[1] * (u[0] + u[1]), p[2] * (u[1] - u[0])
    out[0] = x[0] + dt * v * math.cos(x[2])
    out[1] = x[1] + dt * v * math.sin(x[2])
    out[2] = x[2] + dt * w
