"""The Robotarium robot as a unicycle driven by its wheel speeds.

State x = (x, y, theta) [3] (m, m, rad); control u = (omega_l, omega_r) [2],
the left and right wheel speeds (rad/s). Body velocities
(v, omega) = (r/2 (omega_l + omega_r), r/L (omega_r - omega_l)), and the
simulator's own Euler step at its TIME_STEP:

    x+ = x + dt (v cos theta, v sin theta, omega).

Planning in wheel speeds makes the wheel-speed limit |omega_l|, |omega_r| <=
limit a box, which is exactly the coupled (v, omega) limit of the robot
((2 v -+ L omega) / (2 r) within +-limit).

The model is written once, `wheel_unicycle`; its code (step, exact
derivatives) is generated into `generated_unicycle.py`, committed so that the
Robotarium upload carries it (`python -m core_ddp.codegen write
robotarium_app.model` regenerates it; a test fails when it is stale).
"""

from __future__ import annotations

import math

import numpy as np

from core_ddp.define import continuous, sym
from core_ddp.generated import GeneratedDynamics

from .generated_unicycle import WHEEL_UNICYCLE_EULER

WHEEL_RADIUS = 0.016     # m
AXLE_LENGTH = 0.11       # m (the testbed's 2.1.0 value; the 2020 release says 0.105)
WHEEL_LIMIT = 12.5       # rad/s
ROBOT_RADIUS = 0.055     # m (robot diameter 0.11)
TIME_STEP = 0.033        # s


@continuous(states=("x", "y", "theta"), controls=("omega_l", "omega_r"),
            params={"r": WHEEL_RADIUS, "L": AXLE_LENGTH})
def wheel_unicycle(x, u, p):
    """xdot of the unicycle driven by its wheel speeds."""
    v = p.r / 2 * (u.omega_l + u.omega_r)
    omega = p.r / p.L * (u.omega_r - u.omega_l)
    return [v * sym.cos(x.theta), v * sym.sin(x.theta), omega]


GENERATED = {"generated_unicycle.py": (wheel_unicycle, "euler")}   # committed generated code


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


class WheelUnicycle(GeneratedDynamics):
    """`wheel_unicycle` under the simulator's Euler step of dt (s), wheel radius r, axle L (m)."""

    def __init__(self, dt=TIME_STEP, r=WHEEL_RADIUS, L=AXLE_LENGTH):
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be positive, got {dt!r}")
        super().__init__(WHEEL_UNICYCLE_EULER,
                         WHEEL_UNICYCLE_EULER.parameters({"r": r, "L": L}, dt))
