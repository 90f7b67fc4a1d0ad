"""Standard problems from the literature, each written once as a definition, solved by
core_ddp and (in `benchmarks.peers`) by IPOPT on the same discrete problem.

* pendulum swing-up, with and without a torque limit: the simple pendulum of
  R. Tedrake, Underactuated Robotics (MIT 6.832 notes), ch. 2,
  m l^2 theta'' + b theta' + m g l sin(theta) = u, with m = 1 kg, l = 0.5 m,
  b = 0.1 N m s (our choice); |u| <= 1.5 N m is below m g l = 4.9 N m, so the
  solution pumps energy; 999 RK4 steps of 0.01 s;
* cart-pole swing-up: the cart-pole of Tedrake's ch. 3 (m_c = 10 kg, m_p = 1 kg,
  l = 0.5 m), RK4;
* acrobot swing-up: the acrobot of M. W. Spong, "The swing up control problem
  for the Acrobot", IEEE Control Systems 1995, in the manipulator form and with
  the parameters of Tedrake's ch. 3 (l1 = 1, l2 = 2, lc1 = 0.5, lc2 = 1 m,
  m1 = m2 = 1 kg, Ic1 = 0.083, Ic2 = 0.33 kg m^2, b1 = b2 = 0.1), RK4;
* car parking with control limits: the car-parking example of Y. Tassa,
  N. Mansard and E. Todorov, "Control-limited differential dynamic
  programming", ICRA 2014, with the dynamics, smooth-abs costs, limits and
  start of demo_car.m in Tassa's iLQG MATLAB package (a discrete model).

The pendulum, cart-pole and acrobot costs (quadratic, the weights below) are
ours; the cost of the car is the paper's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from core_ddp import QuadraticCost
from core_ddp.costs import DefinedCost
from core_ddp.define import Definition, continuous, discrete, function, sym


@dataclass
class Problem:
    """One benchmark problem: the definition, its discretization, the cost, the start."""

    name: str
    definition: Definition
    scheme: str                   # "discrete", "euler", "semi-implicit" or "rk4"
    dt: float
    N: int
    x0: np.ndarray
    cost: object                  # QuadraticCost or DefinedCost
    bounds: tuple | None = None   # (lower [m], upper [m])
    U0: np.ndarray | None = None  # [N, m]; zeros by default
    params: dict = field(default_factory=dict)
    cost_definitions: tuple = ()  # (running, terminal) definitions of a DefinedCost

    def dynamics(self):
        if self.scheme == "discrete":
            return self.definition.dynamics(self.params)
        return self.definition.discretize(self.scheme, self.dt, params=self.params)

    def guess(self) -> np.ndarray:
        return np.zeros((self.N, self.definition.m)) if self.U0 is None else self.U0


# ---- the pendulum --------------------------------------------------------------------------
@continuous(states=("theta", "omega"), controls=("tau",),
            params={"m": 1.0, "l": 0.5, "b": 0.1, "g": 9.81})
def pendulum(x, u, p):
    """theta'' = (tau - b theta' - m g l sin theta) / (m l^2); theta = 0 hangs down."""
    return [x.omega, (u.tau - p.b * x.omega - p.m * p.g * p.l * sym.sin(x.theta))
            / (p.m * p.l ** 2)]


def pendulum_swing_up(limit: float | None = 1.5, N=999, dt=0.01) -> Problem:
    cost = QuadraticCost(np.diag([0.0, 0.0]), [[0.1]], np.diag([100.0, 10.0]),
                         x_ref=np.array([math.pi, 0.0]))
    bounds = None if limit is None else (np.array([-limit]), np.array([limit]))
    return Problem(f"pendulum{'' if limit is None else ' |u| <= ' + str(limit)}", pendulum,
                   "rk4", dt, N, np.zeros(2), cost, bounds)


# ---- the cart-pole -----------------------------------------------------------------------------
@continuous(states=("x", "theta", "xd", "thetad"), controls=("f",),
            params={"mc": 10.0, "mp": 1.0, "l": 0.5, "g": 9.81})
def cart_pole(x, u, p):
    """Tedrake's cart-pole, theta = 0 hanging down."""
    s, c = sym.sin(x.theta), sym.cos(x.theta)
    den = p.mc + p.mp * s ** 2
    xdd = (u.f + p.mp * s * (p.l * x.thetad ** 2 + p.g * c)) / den
    tdd = (-u.f * c - p.mp * p.l * x.thetad ** 2 * c * s - (p.mc + p.mp) * p.g * s) / (p.l * den)
    return [x.xd, x.thetad, xdd, tdd]


def cart_pole_swing_up(N=250, dt=0.02) -> Problem:
    cost = QuadraticCost(np.zeros((4, 4)), [[0.01]], np.diag([100.0, 1000.0, 10.0, 100.0]),
                         x_ref=np.array([0.0, math.pi, 0.0, 0.0]))
    return Problem("cart-pole", cart_pole, "rk4", dt, N, np.zeros(4), cost)


# ---- the acrobot -------------------------------------------------------------------------------
@continuous(states=("q1", "q2", "qd1", "qd2"), controls=("tau",),
            params={"m1": 1.0, "m2": 1.0, "l1": 1.0, "lc1": 0.5, "lc2": 1.0, "Ic1": 0.083,
                    "Ic2": 0.33, "b1": 0.1, "b2": 0.1, "g": 9.81})
def acrobot(x, u, p):
    """M(q) q'' + C(q, q') q' = tau_g(q) + B u - b q' (Spong 1995), q1 = 0 hanging down."""
    s1, s2, c2 = sym.sin(x.q1), sym.sin(x.q2), sym.cos(x.q2)
    s12 = sym.sin(x.q1 + x.q2)
    I1, I2 = p.Ic1 + p.m1 * p.lc1 ** 2, p.Ic2 + p.m2 * p.lc2 ** 2
    h = p.m2 * p.l1 * p.lc2
    M11, M12, M22 = I1 + I2 + p.m2 * p.l1 ** 2 + 2 * h * c2, I2 + h * c2, I2
    C1 = -2 * h * s2 * x.qd2 * x.qd1 - h * s2 * x.qd2 ** 2
    C2 = h * s2 * x.qd1 ** 2
    g1 = -p.m1 * p.g * p.lc1 * s1 - p.m2 * p.g * (p.l1 * s1 + p.lc2 * s12)
    g2 = -p.m2 * p.g * p.lc2 * s12
    r1 = g1 - C1 - p.b1 * x.qd1
    r2 = g2 - C2 - p.b2 * x.qd2 + u.tau
    det = M11 * M22 - M12 ** 2
    return [x.qd1, x.qd2, (M22 * r1 - M12 * r2) / det, (M11 * r2 - M12 * r1) / det]


def acrobot_swing_up(N=400, dt=0.0125) -> Problem:
    cost = QuadraticCost(np.zeros((4, 4)), [[0.01]], np.diag([1000.0, 1000.0, 100.0, 100.0]),
                         x_ref=np.array([math.pi, 0.0, 0.0, 0.0]))
    return Problem("acrobot", acrobot, "rk4", dt, N, np.zeros(4), cost)


# ---- the car (Tassa, Mansard and Todorov 2014) -------------------------------------------------
@discrete(states=("x", "y", "angle", "v"), controls=("w", "a"), params={"h": 0.03, "d": 2.0})
def car(x, u, p):
    """demo_car.m: front-wheel angle w and acceleration a; d the axle distance, h the step."""
    f = p.h * x.v                                               # front wheel rolling distance
    b = p.d + f * sym.cos(u.w) - sym.sqrt(p.d ** 2 - (f * sym.sin(u.w)) ** 2)   # back wheel
    return [x.x + b * sym.cos(x.angle), x.y + b * sym.sin(x.angle),
            x.angle + sym.asin(sym.sin(u.w) * f / p.d), x.v + p.h * u.a]


def _sabs(z, s):
    """The smooth absolute value sqrt(z^2 + s^2) - s of demo_car.m."""
    return sym.sqrt(z ** 2 + s ** 2) - s


@function(inputs=("x", "y", "angle", "v"), controls=("w", "a"))
def car_running(x, u, p):
    return [1e-2 * (u.w ** 2 + 0.01 * u.a ** 2) + 1e-3 * (_sabs(x.x, 0.1) + _sabs(x.y, 0.1))]


@function(inputs=("x", "y", "angle", "v"))
def car_final(x, u, p):
    return [0.1 * _sabs(x.x, 0.01) + 0.1 * _sabs(x.y, 0.01) + _sabs(x.angle, 0.01)
            + 0.3 * _sabs(x.v, 1.0)]


def car_parking(N=500) -> Problem:
    cost = DefinedCost(car_running, car_final)
    x0 = np.array([1.0, 1.0, 1.5 * math.pi, 0.0])
    return Problem("car parking", car, "discrete", 0.03, N, x0,
                   cost, (np.array([-0.5, -2.0]), np.array([0.5, 2.0])),
                   cost_definitions=(car_running, car_final))


def all_problems(short: bool = False) -> list[Problem]:
    """The set; `short`: horizons cut for the tests."""
    if short:
        return [pendulum_swing_up(1.5, N=300, dt=0.02), pendulum_swing_up(None, N=150, dt=0.02),
                cart_pole_swing_up(N=100, dt=0.04), acrobot_swing_up(N=200, dt=0.025),
                car_parking(N=200)]
    return [pendulum_swing_up(1.5), pendulum_swing_up(None), cart_pole_swing_up(),
            acrobot_swing_up(), car_parking()]


def quadrotor_part1(config=None) -> Problem:
    """Part 1 of the course task (quadrotor/part1.py) as a benchmark problem."""
    from dataclasses import asdict

    from quadrotor import config as qconfig
    from quadrotor import model as quad
    from quadrotor import part1
    cfg = config or qconfig.load()
    prob = part1.build(cfg)
    params = {**asdict(prob.params), "force": np.zeros(3),
              "cos_max": math.cos(math.radians(cfg.model.theta_max_deg))}
    return Problem("quadrotor part 1", quad.quadrotor(cfg.model.rotation), cfg.model.integrator,
                   cfg.model.dt, prob.U0.shape[0], prob.x0, prob.cost, None, prob.U0, params)
