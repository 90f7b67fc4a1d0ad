"""The robot as a unicycle driven by its wheel speeds: constants, the model from its
generated code (`definition` writes it once), wheel-speed conversions, pose errors.

Planning in wheel speeds makes the wheel-speed limit |omega_l|, |omega_r| <= limit a box,
which is exactly the coupled (v, omega) limit of the robot ((2 v -+ L omega) / (2 r)
within +-limit). The step is the simulator's own Euler step at its TIME_STEP:

    x+ = x + dt (v cos theta, v sin theta, omega).
"""

from __future__ import annotations

import math

import numpy as np

from core_ddp.generated import GeneratedDynamics

from .generated_unicycle import WHEEL_UNICYCLE_EULER

WHEEL_RADIUS = 0.016     # m
AXLE_LENGTH = 0.11       # m (the testbed's 2.1.0 value; the 2020 release says 0.105)
WHEEL_LIMIT = 12.5       # rad/s
COMMAND_LIMIT = 0.99 * WHEEL_LIMIT   # wheel speeds sent are clipped here (rad/s)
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


def body_velocities(U) -> np.ndarray:
    """Wheel speeds [..., 2 M] -> (v, omega) [..., 2 M], robot by robot."""
    U = np.asarray(U, dtype=float)
    return wheels_to_unicycle(U.reshape(U.shape[:-1] + (-1, 2))).reshape(U.shape)


def wrap(a):
    """Angles to (-pi, pi]."""
    return -np.remainder(-np.asarray(a) + math.pi, 2 * math.pi) + math.pi


def pose_difference(x, x_ref) -> np.ndarray:
    """x - x_ref of poses (x_1, y_1, theta_1, ..., theta_M) [..., 3 M], headings wrapped."""
    d = x - x_ref
    d[..., 2::3] = wrap(d[..., 2::3])
    return d


class WheelUnicycle(GeneratedDynamics):
    """The unicycle under the simulator's Euler step of dt (s), wheel radius r, axle L (m)."""

    def __init__(self, dt=TIME_STEP, r=WHEEL_RADIUS, L=AXLE_LENGTH):
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be positive, got {dt!r}")
        super().__init__(WHEEL_UNICYCLE_EULER,
                         WHEEL_UNICYCLE_EULER.parameters({"r": r, "L": L}, dt))
