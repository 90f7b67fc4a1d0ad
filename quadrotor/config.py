"""Settings of the quadrotor tasks: defaults, TOML files and command-line overrides.

A config file has the sections below, each optional; every key is checked
(unknown keys, wrong lengths, NaN, non-positive dt or horizon are refused with
the key named) before anything runs.

    [model]   rotation, integrator, dt, theta_max_deg
    [part1]   N, x0, goal, Q, R, Qf, method, max_iter
    [part2]   horizon, iterations, shrink, disturbances, mass_scale, inertia_scale,
              wind, noise_std, seed, estimate_mass, estimator_forgetting
    [part3]   barrier, combine, alpha, method, regularization, max_iter, compare, mpc

Vectors: x0 and goal take 3 numbers (a position, the rest zero) or 12; Q and
Qf are 12 diagonal weights, R 4.
"""

from __future__ import annotations

import math
import sys
from dataclasses import asdict, dataclass, field, fields, replace

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

QF_DEFAULT = (1e3, 1e3, 1e3, 1e2, 1e2, 1e2, 1e2, 1e2, 1e2, 1e1, 1e1, 1e1)


@dataclass(frozen=True)
class ModelConfig:
    rotation: str = "transposed"    # "transposed" (C^T, typo fixed) or "printed" (see model.py)
    integrator: str = "euler"       # "euler", "semi-implicit" (symplectic) or "rk4"
    dt: float = 0.01                # s
    theta_max_deg: float = 85.0     # the model refuses |theta| beyond this


@dataclass(frozen=True)
class Part1Config:
    N: int = 800                                     # steps (tf = N dt = 8 s)
    x0: tuple = (-3.0, -2.0, -1.0)                   # start position (or full state)
    goal: tuple = (5.0, 3.0, 2.0)                    # goal position, zero velocity
    Q: tuple = (0.0,) * 12                           # running state weights (diagonal)
    R: tuple = (1.0, 1.0, 1.0, 1.0)                  # weights on u - u_hover
    Qf: tuple = QF_DEFAULT                           # terminal weights
    method: str = "hybrid"                           # core_ddp method
    max_iter: int = 200


@dataclass(frozen=True)
class Part2Config:
    horizon: int = 100               # MPC window, steps
    iterations: int = 1              # DDP iterations per re-plan (warm started)
    shrink: bool = True              # the window shrinks onto tf in the last `horizon` steps
    disturbances: bool = True        # the plant differs from the model (below)
    mass_scale: float = 1.1          # plant mass / model mass
    inertia_scale: float = 1.0       # plant inertia / model inertia
    wind: tuple = (0.0, 0.3, 0.0)    # constant force on the plant, N (inertial)
    noise_std: tuple = (0.002, 0.005, 0.002, 0.005)  # measurement noise std: position m, velocity m/s, angles rad, rates rad/s
    seed: int = 0                    # of the measurement noise
    estimate_mass: bool = True       # offset-free MPC: estimate the mass error besides a constant force
    estimator_forgetting: float = 0.995  # RLS forgetting factor of the disturbance estimate, (0, 1]


@dataclass(frozen=True)
class Part3Config:
    barrier: str = "inverse"         # "log" (-log h), "inverse" (1/h), "log-ratio" (-log(h/(h+1)))
    combine: str = "product"         # "product" (one barrier state on prod h_i) or "each" (one per h_i)
    alpha: float = 1.0               # barrier-state cost d(w) = alpha ||w||^2 (running and terminal)
    method: str = "ddp"              # core_ddp method for the barrier problem
    regularization: str = "control"  # "control" or "state"; a solve that stops at mu_max is repeated once with the other
    max_iter: int = 300
    compare: bool = True             # also solve with the other `combine`, for the report
    mpc: bool = False                # also run recursive MPC with barrier states (part3 --mpc)


@dataclass(frozen=True)
class Config:
    model: ModelConfig = field(default_factory=ModelConfig)
    part1: Part1Config = field(default_factory=Part1Config)
    part2: Part2Config = field(default_factory=Part2Config)
    part3: Part3Config = field(default_factory=Part3Config)

    def as_dict(self) -> dict:
        return asdict(self)


CHOICES = {
    ("model", "rotation"): ("transposed", "printed"),
    ("model", "integrator"): ("euler", "semi-implicit", "rk4"),
    ("part1", "method"): ("hybrid", "ddp", "ilqr"),
    ("part3", "barrier"): ("log", "inverse", "log-ratio"),
    ("part3", "combine"): ("product", "each"),
    ("part3", "method"): ("hybrid", "ddp", "ilqr"),
    ("part3", "regularization"): ("state", "control"),
}
LENGTHS = {("part1", "x0"): (3, 12), ("part1", "goal"): (3, 12), ("part1", "Q"): (12,),
           ("part1", "R"): (4,), ("part1", "Qf"): (12,), ("part2", "wind"): (3,),
           ("part2", "noise_std"): (4,)}
POSITIVE = {("model", "dt"), ("part1", "N"), ("part1", "max_iter"), ("part2", "horizon"),
            ("part2", "iterations"), ("part2", "mass_scale"), ("part2", "inertia_scale"),
            ("model", "theta_max_deg"), ("part3", "alpha"), ("part2", "estimator_forgetting")}
NON_NEGATIVE_VECTORS = {("part1", "Q"), ("part1", "R"), ("part1", "Qf"), ("part2", "noise_std")}


def _check_value(section, key, default, value):
    name = f"{section}.{key}"
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ValueError(f"{name} must be true or false, got {value!r}")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{name} must be an integer, got {value!r}")
    elif isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ValueError(f"{name} must be a finite number, got {value!r}")
        value = float(value)
    elif isinstance(default, str):
        if value not in CHOICES[(section, key)]:
            raise ValueError(f"{name} must be one of {CHOICES[(section, key)]}, got {value!r}")
    elif isinstance(default, tuple):
        if not isinstance(value, (list, tuple)) or len(value) not in LENGTHS[(section, key)]:
            raise ValueError(f"{name} must be a list of {' or '.join(map(str, LENGTHS[(section, key)]))}"
                             f" numbers, got {value!r}")
        for v in value:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"{name} must hold finite numbers, got {value!r}")
        if (section, key) in NON_NEGATIVE_VECTORS and min(value) < 0:
            raise ValueError(f"{name} must be non-negative, got {value!r}")
        value = tuple(float(v) for v in value)
    if (section, key) in POSITIVE and not value > 0:
        raise ValueError(f"{name} must be positive, got {value!r}")
    if (section, key) == ("part2", "estimator_forgetting") and value > 1:
        raise ValueError(f"{name} must be in (0, 1], got {value!r}")
    return value


def apply(config: Config, data: dict, source="config") -> Config:
    """A copy of `config` with the nested dict `data` ({section: {key: value}}) applied."""
    if not isinstance(data, dict):
        raise ValueError(f"{source} must be a table of sections")
    sections = {f.name: f for f in fields(config)}
    updated = {}
    for section, values in data.items():
        if section not in sections:
            raise ValueError(f"unknown section [{section}] in {source}; known: {sorted(sections)}")
        if not isinstance(values, dict):
            raise ValueError(f"[{section}] in {source} must be a table")
        current = getattr(config, section)
        known = {f.name: getattr(current, f.name) for f in fields(current)}
        for key, value in values.items():
            if key not in known:
                raise ValueError(f"unknown key {section}.{key} in {source}; known: {sorted(known)}")
        checked = {k: _check_value(section, k, known[k], v) for k, v in values.items()}
        updated[section] = replace(current, **checked)
    return replace(config, **updated)


def load(path=None, overrides: dict | None = None) -> Config:
    """Defaults, then the TOML file at `path`, then `overrides` ({section: {key: value}})."""
    config = Config()
    if path is not None:
        try:
            with open(path, "rb") as fh:
                data = tomllib.load(fh)
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"{path} is not valid TOML: {exc}") from None
        config = apply(config, data, source=str(path))
    if overrides:
        config = apply(config, overrides, source="command line")
    return config


def parse_set(items) -> dict:
    """["section.key=VALUE", ...] (VALUE in TOML syntax: 400, 0.02, [5, 3, 2], "rk4", true)
    -> {section: {key: value}}, for the command line's --set."""
    out: dict = {}
    for item in items or ():
        name, sep, text = item.partition("=")
        section, dot, key = name.strip().partition(".")
        if not sep or not dot or not section or not key:
            raise ValueError(f"--set takes section.key=VALUE, got {item!r}")
        try:
            value = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            value = text.strip()       # a bare word: a string
        out.setdefault(section, {})[key] = value
    return out
