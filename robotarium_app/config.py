"""Settings of the Robotarium app: one documented defaults block per section.

TOML files (`python -m robotarium_app --config FILE`) have the sections
[plan], [experiment] and [disturbance]; unknown keys, wrong lengths and
non-finite values are refused with the key named.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace


@dataclass(frozen=True)
class PlanConfig:
    start: tuple = (-1.2, -0.6, 0.0)       # start pose (x m, y m, theta rad); the robot starts here
    goal: tuple = (1.1, 0.55, 0.0)         # goal pose
    N: int = 600                           # steps of TIME_STEP (0.033 s): 19.8 s
    Q: tuple = (0.0, 0.0, 0.0)             # running weights on x - goal
    R: tuple = (1e-3, 1e-3)                # weights on the wheel speeds (rad/s)^2
    Qf: tuple = (1e4, 1e4, 1e3)            # terminal weights on x_N - goal
    wheel_margin: float = 0.9              # plan within this fraction of the wheel-speed limit
    wall_clearance: float = 0.05           # m kept from the walls beyond the robot radius
    obstacles: tuple = ((0.0, 0.0, 0.25),) # discs (x, y, radius m) drawn on the floor, avoided
    obstacle_clearance: float = 0.03       # m kept from an obstacle beyond the robot radius
    barrier: str = "inverse"               # barrier function of the barrier states
    alpha: float = 1e-3                    # barrier-state cost weight
    warmup_scale: float = 0.1              # warm-up solve: terminal weights Qf scaled by this ...
    warmup_iterations: int = 30            # ... for this many Gauss-Newton (iLQR) iterations
    max_iter: int = 300                    # then DDP ("hybrid") on the full cost, warm started


@dataclass(frozen=True)
class ExperimentConfig:
    mode: str = "both"          # "ff", "ffb" or "both" (ff, drive back to the start, ffb)
    return_N: int = 500         # steps of the planned drive back to the start (mode both)


@dataclass(frozen=True)
class DisturbanceConfig:
    """A local simulator is ideal: these make it imperfect (never used in the upload)."""

    enabled: bool = True
    wheel_scale: tuple = (1.0, 0.995)    # executed / commanded wheel speed, left and right
    wheel_bias: tuple = (0.01, -0.01)    # rad/s added to each wheel
    velocity_noise: tuple = (0.004, 0.04)  # std of noise on (v m/s, omega rad/s) per step
    pose_offset: tuple = (0.03, -0.04, 0.08)  # initial pose offset of local runs
    seed: int = 0


@dataclass(frozen=True)
class AppConfig:
    plan: PlanConfig = field(default_factory=PlanConfig)
    experiment: ExperimentConfig = field(default_factory=ExperimentConfig)
    disturbance: DisturbanceConfig = field(default_factory=DisturbanceConfig)

    def as_dict(self):
        return asdict(self)


LENGTHS = {"start": 3, "goal": 3, "Q": 3, "R": 2, "Qf": 3, "wheel_scale": 2, "wheel_bias": 2,
           "velocity_noise": 2, "pose_offset": 3}
CHOICES = {"barrier": ("log", "inverse", "log-ratio"), "mode": ("ff", "ffb", "both")}
POSITIVE = {"N", "return_N", "wheel_margin", "max_iter", "alpha", "warmup_scale"}
NONNEGATIVE = {"wall_clearance", "obstacle_clearance", "warmup_iterations"}


def _finite(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _check(section, key, default, value):
    name = f"{section}.{key}"
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ValueError(f"{name} must be true or false, got {value!r}")
    elif isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{name} must be an integer, got {value!r}")
    elif isinstance(default, float):
        if not _finite(value):
            raise ValueError(f"{name} must be a finite number, got {value!r}")
        value = float(value)
    elif isinstance(default, str):
        if value not in CHOICES[key]:
            raise ValueError(f"{name} must be one of {CHOICES[key]}, got {value!r}")
    elif key == "obstacles":
        if not isinstance(value, (list, tuple)) or any(
                not isinstance(o, (list, tuple)) or len(o) != 3 or not all(map(_finite, o))
                or o[2] <= 0 for o in value):
            raise ValueError(f"{name} must be a list of [x, y, radius] with radius > 0, "
                             f"got {value!r}")
        value = tuple(tuple(float(v) for v in o) for o in value)
    elif isinstance(default, tuple):
        if not isinstance(value, (list, tuple)) or len(value) != LENGTHS[key] \
                or not all(map(_finite, value)):
            raise ValueError(f"{name} must be {LENGTHS[key]} finite numbers, got {value!r}")
        value = tuple(float(v) for v in value)
    if key in POSITIVE and not value > 0:
        raise ValueError(f"{name} must be positive, got {value!r}")
    if key in NONNEGATIVE and not value >= 0:
        raise ValueError(f"{name} must be >= 0, got {value!r}")
    if key == "wheel_margin" and value > 1:
        raise ValueError(f"{name} must be in (0, 1], got {value!r}")
    return value


def apply(config: AppConfig, data: dict, source="config") -> AppConfig:
    sections = {f.name for f in fields(config)}
    new = {}
    if not isinstance(data, dict):
        raise ValueError(f"{source} must map sections to settings, got {data!r}")
    for section, values in data.items():
        if section not in sections:
            raise ValueError(f"unknown section [{section}] in {source}; known: {sorted(sections)}")
        if not isinstance(values, dict):
            raise ValueError(f"[{section}] in {source} must map keys to values, "
                             f"got {values!r}")
        current = getattr(config, section)
        known = {f.name: getattr(current, f.name) for f in fields(current)}
        for key in values:
            if key not in known:
                raise ValueError(f"unknown key {section}.{key} in {source}; known: {sorted(known)}")
        new[section] = replace(current, **{k: _check(section, k, known[k], v)
                                           for k, v in values.items()})
    return replace(config, **new)


def load(path=None, overrides=None) -> AppConfig:
    config = AppConfig()
    if path is not None:
        try:
            import tomllib
        except ImportError:  # Python 3.10
            import tomli as tomllib
        with open(path, "rb") as fh:
            try:
                data = tomllib.load(fh)
            except tomllib.TOMLDecodeError as exc:
                raise ValueError(f"{path} is not valid TOML: {exc}") from None
        config = apply(config, data, str(path))
    if overrides:
        config = apply(config, overrides, "command line")
    return config
