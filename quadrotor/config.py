"""Settings of the quadrotor tasks: one documented, checked field per setting.

A config file (`--config FILE`, TOML) has the sections below, each optional;
`--set section.key=VALUE` changes one setting. Every value is checked before
anything runs (unknown keys, wrong lengths, NaN, out-of-range values are
refused with the key named; `appkit.settings`).

    [model]   rotation, integrator, dt, theta_max_deg
    [part1]   N, x0, goal, Q, R, Qf, method, max_iter, goal_tolerance
    [part2]   horizon, iterations, cold_iterations, shrink, disturbances, mass_scale, inertia_scale,
              wind, noise_std, seed, estimate_mass, estimator_forgetting,
              max_failed_share, tradeoff_horizons, tradeoff_iterations,
              tradeoff_repeats
    [part3]   barrier, combine, alpha, method, regularization, max_iter, compare, mpc,
              constrained, alphas
    [report]  title, course, team, page_size (the cover page of report.pdf)

Vectors: x0 and goal take 3 numbers (a position, the rest zero) or 12; Q and
Qf are 12 diagonal weights, R 4.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from appkit.document import ReportConfig
from appkit.fields import setting
from core_ddp.barrier import BARRIERS, COMBINES
from core_ddp.options import METHODS, REGULARIZATIONS

from .model import INTEGRATORS, ROTATIONS

QF_DEFAULT = (1e3, 1e3, 1e3, 1e2, 1e2, 1e2, 1e2, 1e2, 1e2, 1e1, 1e1, 1e1)


def _steps(value) -> tuple:
    """At most 8 distinct positive integers (a list of step counts)."""
    if not isinstance(value, (list, tuple)) or len(value) > 8 or not all(
            isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in value):
        raise ValueError("must be a list of at most 8 positive integers")
    if len(set(value)) < len(value):
        raise ValueError("must not repeat a value")
    return tuple(value)


@dataclass(frozen=True)
class ModelConfig:
    rotation: str = setting("transposed", "C^T, typo fixed, or the matrix as printed",
                            choices=ROTATIONS)
    integrator: str = setting("euler", "euler, semi-implicit (symplectic) or rk4",
                              choices=INTEGRATORS)
    dt: float = setting(0.01, "step, s", positive=True)
    theta_max_deg: float = setting(85.0, "the model refuses |theta| beyond this", positive=True,
                                   at_most=89.9)


@dataclass(frozen=True)
class Part1Config:
    N: int = setting(800, "steps (tf = N dt = 8 s)", positive=True)
    x0: tuple = setting((-3.0, -2.0, -1.0), "start position (or full state)", length=(3, 12))
    goal: tuple = setting((5.0, 3.0, 2.0), "goal position, zero velocity (or full state)",
                          length=(3, 12))
    Q: tuple = setting((0.0,) * 12, "running state weights (diagonal)", length=12,
                       nonnegative=True)
    R: tuple = setting((1.0, 1.0, 1.0, 1.0), "weights on u - u_hover", length=4,
                       nonnegative=True)
    Qf: tuple = setting(QF_DEFAULT, "terminal weights", length=12, nonnegative=True)
    method: str = setting("hybrid", "core_ddp method", choices=METHODS)
    max_iter: int = setting(200, "iteration limit", positive=True)
    goal_tolerance: tuple = setting((0.01, 0.05), "a plan (part 1, part 3) or an MPC run "
                                    "ending farther from the goal than this (m, m/s) fails "
                                    "the command (exit 1)", length=2, positive=True)


@dataclass(frozen=True)
class Part2Config:
    horizon: int = setting(100, "MPC window, steps", positive=True)
    iterations: int = setting(1, "DDP iterations per re-plan (warm started)", positive=True)
    cold_iterations: int = setting(200, "iteration limit per re-plan of the cold-started MPC "
                                   "run to convergence (the baseline of the warm start)",
                                   positive=True)
    shrink: bool = setting(True, "the window shrinks onto tf in the last `horizon` steps")
    disturbances: bool = setting(True, "the plant differs from the model (below)")
    mass_scale: float = setting(1.1, "plant mass / model mass", positive=True)
    inertia_scale: float = setting(1.0, "plant inertia / model inertia", positive=True)
    wind: tuple = setting((0.0, 0.3, 0.0), "constant force on the plant, N (inertial)", length=3)
    noise_std: tuple = setting((0.002, 0.005, 0.002, 0.005), "measurement noise std: position "
                               "m, velocity m/s, angles rad, rates rad/s", length=4,
                               nonnegative=True)
    seed: int = setting(0, "of the measurement noise", nonnegative=True)
    seeds: int = setting(20, "the offset-free MPC again on this many seeds of the noise, "
                         "from seed on, for its spread (mean, sd, worst); 0: none",
                         nonnegative=True)
    tracking_Q: tuple = setting((10.0, 10.0, 10.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.1, 0.1, 0.1),
                                "state weights of the time-varying LQR baseline about the "
                                "plan (with part1.R and part1.Qf)", length=12, nonnegative=True)
    estimate_mass: bool = setting(True, "offset-free MPC: estimate the mass error besides a "
                                  "constant force")
    estimator_forgetting: float = setting(0.995, "RLS forgetting factor of the disturbance "
                                          "estimate, (0, 1]", positive=True, at_most=1.0)
    max_failed_share: float = setting(0.01, "the command fails (exit 1) when a larger share "
                                      "of re-plans fails", nonnegative=True, at_most=1.0)
    tradeoff_horizons: tuple = setting((25, 50, 100, 200), "windows of the trade-off runs "
                                       "(the MPC on the disturbed plant for each of them and "
                                       "each of tradeoff_iterations); [] for none",
                                       check=_steps)
    tradeoff_iterations: tuple = setting((1, 3), "DDP iterations per step of the trade-off "
                                         "runs", check=_steps)
    tradeoff_repeats: int = setting(3, "times each trade-off run is timed, the runs taking "
                                    "turns (its median and range are reported)", positive=True)


@dataclass(frozen=True)
class Part3Config:
    barrier: str = setting("inverse", "log (-log h), inverse (1/h), log-ratio "
                           "(-log(h/(h+1)))", choices=BARRIERS)
    combine: str = setting("product", "product (one barrier state on prod h_i) or each (one "
                           "per h_i)", choices=COMBINES)
    alpha: float = setting(1.0, "barrier-state cost d(w) = alpha ||w||^2", positive=True)
    method: str = setting("ddp", "core_ddp method for the barrier problem", choices=METHODS)
    regularization: str = setting("control", "control or state (a solve that stops at "
                                  "mu_max is repeated once with the other), or none",
                                  choices=REGULARIZATIONS)
    max_iter: int = setting(300, "iteration limit", positive=True)
    compare: bool = setting(True, "also solve every other barrier function and combine, "
                            "for the report's comparison")
    mpc: bool = setting(False, "also run recursive MPC with barrier states (part3 --mpc)")
    constrained: bool = setting(True, "also solve the constrained problem h_i(x_k) >= 0 by "
                                "the augmented-Lagrangian DDP, from hover and from the "
                                "barrier-state path, for the report's comparison")
    alphas: tuple = setting((0.1, 1.0, 10.0), "barrier weights of the report's alpha "
                            "comparison (the main barrier and combination solved with each); "
                            "[] for none", positive=True)


@dataclass(frozen=True)
class Config:
    model: ModelConfig = field(default_factory=ModelConfig)
    part1: Part1Config = field(default_factory=Part1Config)
    part2: Part2Config = field(default_factory=Part2Config)
    part3: Part3Config = field(default_factory=Part3Config)
    report: ReportConfig = field(default_factory=ReportConfig)


def load(path=None, overrides: dict | None = None) -> Config:
    """Defaults, then the TOML file at `path`, then `overrides` ({section: {key: value}})."""
    from appkit.settings import load as load_settings
    return load_settings(Config, path, overrides)
