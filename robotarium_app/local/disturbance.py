"""What an ideal simulator lacks: wheel-speed asymmetry and bias, velocity noise and an
initial pose offset (the [disturbance] settings), at three strengths."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from robotarium_app.onboard.model import COMMAND_LIMIT, unicycle_to_wheels, wheels_to_unicycle

from .config import DisturbanceConfig

STRENGTHS = ("default", "none", "strong")


class Disturbance:
    """Commanded wheel speeds [2 M] -> the (v, omega) [2 M] the simulator executes: scaled,
    biased, within the wheel limit, with noise on (v, omega) (the same for every robot,
    drawn robot by robot)."""

    def __init__(self, cfg: DisturbanceConfig, rng):
        self.scale = np.array(cfg.wheel_scale)
        self.bias = np.array(cfg.wheel_bias)
        self.noise = np.array(cfg.velocity_noise)
        self.rng = rng

    def __call__(self, wheels):
        W = np.asarray(wheels, dtype=float).reshape(-1, 2)
        executed = np.clip(self.scale * W + self.bias, -COMMAND_LIMIT, COMMAND_LIMIT)
        V = wheels_to_unicycle(executed) + self.noise * self.rng.standard_normal(W.shape)
        return wheels_to_unicycle(np.clip(unicycle_to_wheels(V), -COMMAND_LIMIT,
                                          COMMAND_LIMIT)).reshape(-1)


def seeded(cfg: DisturbanceConfig) -> Disturbance | None:
    """The disturbance of a run, its noise drawn from cfg.seed (None: switched off)."""
    return Disturbance(cfg, np.random.default_rng(cfg.seed)) if cfg.enabled else None


class DisturbedRobot:
    """A robot (`onboard.adapter.Robot`) whose commands pass through a `Disturbance`: the
    body velocities [2 M] it is sent, as wheel speeds, are executed as the disturbance
    makes them; everything else is the robot's."""

    def __init__(self, robot, disturbance: Disturbance):
        self.robot, self.disturbance = robot, disturbance

    def __getattr__(self, name):
        return getattr(self.robot, name)

    def command(self, V):
        wheels = unicycle_to_wheels(np.asarray(V, dtype=float).reshape(-1, 2)).reshape(-1)
        self.robot.command(self.disturbance(wheels))


def disturbed(robot, cfg: DisturbanceConfig):
    """The robot under the seeded disturbances of one run (itself when they are off)."""
    d = seeded(cfg)
    return robot if d is None else DisturbedRobot(robot, d)


def offset(cfg: DisturbanceConfig) -> np.ndarray:
    """The initial pose offset [3] of a local run (zero when switched off)."""
    return np.array(cfg.pose_offset) if cfg.enabled else np.zeros(3)


def strength(d: DisturbanceConfig, name: str = "default") -> DisturbanceConfig:
    """[disturbance] as set ("default"), switched off ("none"), or 3x stronger ("strong")."""
    if name not in STRENGTHS:
        raise ValueError(f"--disturbance must be one of {STRENGTHS}, got {name!r}")
    if name == "none" or not d.enabled:
        return replace(d, enabled=False)
    if name == "strong":
        return replace(d, wheel_scale=tuple(1 + 3 * (s - 1) for s in d.wheel_scale),
                       wheel_bias=tuple(3 * b for b in d.wheel_bias),
                       velocity_noise=tuple(3 * v for v in d.velocity_noise))
    return d
