"""The quadrotor of the course sheet (eqs. 4-10), written once as a continuous definition.

State x = (x, y, z, xd, yd, zd, phi, theta, psi, p, q, r) [12], controls
u = (u1, u2, u3, u4) rotor thrusts [4] (N). Inertial frame NWU (z up).

Rotation (see README, "Model notes"): the sheet's matrix is
C = R1(phi) R2(theta) R3(psi), which maps inertial to body coordinates, with a
typo in row 3, column 2. The body-to-inertial R of eq. 6 is C^T (typo fixed),
so the thrust direction is b = R e3 = C^T e3 =
(cphi stheta cpsi + sphi spsi, cphi stheta spsi - sphi cpsi, cphi ctheta):
``rotation="transposed"`` (default). ``rotation="printed"`` uses the matrix as
printed, untransposed: b = C e3 = (-stheta, sphi ctheta, cphi ctheta),
independent of psi, as many public solutions of this task did.

`quadrotor(rotation)` is the definition (F of eqs. 6-10, in the functions of
`core_ddp.define.sym`, so the same formulas work on floats and symbols);
`dynamics(...)` discretizes it with generated exact derivatives. Near the
Euler-angle singularity (|theta| > theta_max) eq. 10 is undefined in
practice: the domain cos(theta)^2 > cos(theta_max)^2 makes a step there NaN,
which the solver's line search rejects, and `check_state` raises a ValueError
naming the angle.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from functools import lru_cache

import numpy as np

from core_ddp.define import continuous, sym
from core_ddp.generated import GeneratedDynamics

ROTATIONS = ("transposed", "printed")
INTEGRATORS = ("euler", "semi-implicit", "rk4")
STATE_NAMES = ("x", "y", "z", "xd", "yd", "zd", "phi", "theta", "psi", "p", "q", "r")
VELOCITIES = ("xd", "yd", "zd", "p", "q", "r")   # stepped first by semi-implicit Euler
S2 = math.sqrt(2.0) / 2.0


@dataclass(frozen=True)
class Params:
    """Physical parameters of the sheet (SI units)."""

    m: float = 0.5          # mass, kg
    Ixx: float = 0.0032     # kg m^2
    Iyy: float = 0.0032     # kg m^2
    Izz: float = 0.0055     # kg m^2
    kt: float = 0.01691     # rotor torque constant, m
    l: float = 0.17         # rotor moment arm, m
    g: float = 9.81         # m / s^2

    def __post_init__(self):
        for name in ("m", "Ixx", "Iyy", "Izz", "kt", "l", "g"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"quadrotor parameter {name} must be a positive number, got {v!r}")

    @property
    def hover_thrust(self) -> float:
        """m g / 4 per rotor."""
        return self.m * self.g / 4.0


def rotation_matrix(phi, theta, psi, rotation="transposed"):
    """The body-to-inertial matrix R of eq. 6: [3, 3], of floats or of symbols.

    "transposed": C^T with the typo fixed (orthonormal). "printed": the
    sheet's matrix exactly as printed, typo included (not orthonormal).
    """
    cf, sf, ct, st = sym.cos(phi), sym.sin(phi), sym.cos(theta), sym.sin(theta)
    cp, sp = sym.cos(psi), sym.sin(psi)
    row3_col2 = st * sp * cf - sf * (cp if rotation == "transposed" else sp)   # the typo
    C = np.array([[ct * cp, ct * sp, -st],
                  [st * sf * cp - cf * sp, st * sf * sp + cf * cp, sf * ct],
                  [sf * sp + cf * st * cp, row3_col2, ct * cf]])
    return C.T if rotation == "transposed" else C


def euler_rate_matrix(phi, theta):
    """W of eq. 10: d(phi, theta, psi)/dt = W (p, q, r). [3, 3]."""
    cf, sf, ct, tt = sym.cos(phi), sym.sin(phi), sym.cos(theta), sym.tan(theta)
    return np.array([[1.0, tt * sf, tt * cf], [0.0, cf, -sf], [0.0, sf / ct, cf / ct]])


@lru_cache(maxsize=None)
def quadrotor(rotation: str = "transposed"):
    """The definition xdot = F(x, u) of eqs. 6-10 for one reading of the rotation, with a
    constant inertial force `force` (N) added to eq. 6 (wind for a plant, its estimate
    for an offset-free controller)."""
    if rotation not in ROTATIONS:
        raise ValueError(f"rotation must be one of {ROTATIONS}, got {rotation!r}")
    params = {**asdict(Params()), "force": (0.0, 0.0, 0.0),
              "cos_max": math.cos(math.radians(85.0))}

    def domain(x, u, p):
        return [sym.cos(x.theta) ** 2 - p.cos_max ** 2]    # |theta| < theta_max

    @continuous(states=STATE_NAMES, controls=("u1", "u2", "u3", "u4"), params=params,
                domain=domain, name=f"quadrotor_{rotation}")
    def F(x, u, p):
        b = rotation_matrix(x.phi, x.theta, x.psi, rotation)[:, 2]      # thrust direction
        thrust = u.u1 + u.u2 + u.u3 + u.u4
        acc = thrust / p.m * b + p.force / p.m - np.array([0.0, 0.0, p.g])          # eq. 6
        eta_dot = euler_rate_matrix(x.phi, x.theta) @ np.array([x.p, x.q, x.r])    # eq. 10
        p_dot = (S2 * (u.u1 + u.u3 - u.u2 - u.u4) * p.l - (p.Izz - p.Iyy) * x.q * x.r) / p.Ixx
        q_dot = (S2 * (u.u3 + u.u4 - u.u1 - u.u2) * p.l + (p.Izz - p.Ixx) * x.p * x.r) / p.Iyy
        r_dot = p.kt * (u.u1 + u.u4 - u.u2 - u.u3) / p.Izz                          # eqs. 7-9
        return [x.xd, x.yd, x.zd, *acc, *eta_dot, p_dot, q_dot, r_dot]

    return F


def dynamics(rotation="transposed", integrator="euler", dt=0.01, params: Params = Params(),
             force=(0.0, 0.0, 0.0), theta_max: float = math.radians(85.0)) -> GeneratedDynamics:
    """The quadrotor discretized by `integrator` ("euler", "semi-implicit", "rk4") with step
    dt (s), parameters `params`, a constant force [3] (N) and the largest trusted |theta|."""
    if integrator not in INTEGRATORS:
        raise ValueError(f"integrator must be one of {INTEGRATORS}, got {integrator!r}")
    force = np.asarray(force, dtype=float)
    if force.shape != (3,) or not np.all(np.isfinite(force)):
        raise ValueError(f"force must be 3 finite numbers, got {force!r}")
    if not 0 < theta_max < math.pi / 2:
        raise ValueError(f"theta_max must be in (0, pi/2), got {theta_max!r}")
    values = {**asdict(params), "force": force, "cos_max": math.cos(theta_max)}
    return quadrotor(rotation).discretize(integrator, dt, params=values,
                                          velocities=VELOCITIES if integrator == "semi-implicit"
                                          else ())


def thrust_direction(x, rotation="transposed") -> np.ndarray:
    """b = R e3 [3] for one state x [12]: the inertial direction of the thrust."""
    return np.array(thrust_components(float(x[6]), float(x[7]), float(x[8]), rotation))


def thrust_components(phi: float, theta: float, psi: float, rotation="transposed") -> tuple:
    """R e3 of eq. 6 as three floats: the third column of `rotation_matrix`, which is C's
    third row when R = C^T ("transposed") and C's third column when R = C ("printed").
    Plain floats: a control loop's estimator calls it at every step."""
    cf, sf, ct, st = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta)
    if rotation != "transposed":
        return -st, sf * ct, ct * cf
    cp, sp = math.cos(psi), math.sin(psi)
    return sf * sp + cf * st * cp, st * sp * cf - sf * cp, ct * cf


def check_state(x, name="x", theta_max: float = math.radians(85.0)):
    """Raise ValueError when x is not 12 finite numbers or is near the singularity."""
    x = np.asarray(x, dtype=float)
    if x.shape != (12,) or not np.all(np.isfinite(x)):
        raise ValueError(f"{name} must be 12 finite numbers, got {x!r}")
    if abs(math.cos(x[7])) < math.cos(theta_max):
        raise ValueError(f"{name} has pitch theta = {x[7]:.4f} rad, beyond theta_max = "
                         f"{theta_max:.4f}: eq. 10 is singular at |theta| = pi/2")
