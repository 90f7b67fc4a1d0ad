"""The settings of what runs on the robot: [plan], [fleet] and [experiment], one
documented, checked field each (`appkit.fields`). The upload's SETTINGS block lists
them with their help texts and is checked whole (`apply`) before a robot exists.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from appkit.fields import setting
from core_ddp.barrier import BARRIERS

MODES = ("ff", "ffb", "both")
PLANNER_CHOICES = ("auto", "joint", "consensus")   # fleet.planner
JOINT_UP_TO = 4          # robots: "auto" plans this many jointly, more by consensus


def _discs(value) -> tuple:
    """Obstacles as ((x, y, radius), ...) with finite numbers and radius > 0."""
    if not isinstance(value, (list, tuple)) or any(
            not isinstance(o, (list, tuple)) or len(o) != 3
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                       and math.isfinite(v) for v in o) or o[2] <= 0 for o in value):
        raise ValueError("must be a list of [x, y, radius] with radius > 0")
    return tuple(tuple(float(v) for v in o) for o in value)


@dataclass(frozen=True)
class PlanConfig:
    start: tuple = setting((-1.2, -0.6, 0.0), "start pose (x m, y m, theta rad); the robot "
                           "starts here", length=3)
    goal: tuple = setting((1.1, 0.55, 0.0), "goal pose", length=3)
    N: int = setting(600, "steps of TIME_STEP (0.033 s): 19.8 s", positive=True)
    Q: tuple = setting((0.0, 0.0, 0.0), "running weights on x - goal", length=3,
                       nonnegative=True)
    R: tuple = setting((1e-3, 1e-3), "weights on the wheel speeds (rad/s)^2", length=2,
                       nonnegative=True)
    Qf: tuple = setting((1e4, 1e4, 1e3), "terminal weights on x_N - goal", length=3,
                        nonnegative=True)
    wheel_margin: float = setting(0.9, "plan within this fraction of the wheel-speed limit",
                                  positive=True, at_most=1.0)
    wall_clearance: float = setting(0.05, "m kept from the walls beyond the robot radius",
                                    nonnegative=True)
    obstacles: tuple = setting(((0.0, 0.0, 0.25),), "discs (x, y, radius m) drawn on the "
                               "floor, avoided", check=_discs)
    obstacle_clearance: float = setting(0.03, "m kept from an obstacle beyond the robot "
                                        "radius", nonnegative=True)
    barrier: str = setting("inverse", "barrier function of the barrier states",
                           choices=BARRIERS)
    alpha: float = setting(1e-3, "barrier-state cost weight", positive=True)
    warmup_scale: float = setting(0.1, "warm-up solve: terminal weights Qf scaled by this ...",
                                  positive=True)
    warmup_iterations: int = setting(30, "... for this many Gauss-Newton (iLQR) iterations",
                                     nonnegative=True)
    max_iter: int = setting(300, "then DDP (\"hybrid\") on the full cost, warm started",
                            positive=True)


def _poses(value) -> tuple:
    """Poses as ((x, y, theta), ...) of finite numbers; empty: the default layout."""
    if not isinstance(value, (list, tuple)) or any(
            not isinstance(p, (list, tuple)) or len(p) != 3
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                       and math.isfinite(v) for v in p) for p in value):
        raise ValueError("must be a list of [x, y, theta] poses")
    return tuple(tuple(float(v) for v in p) for p in value)


@dataclass(frozen=True)
class FleetConfig:
    robots: int = setting(1, "robots planned and run together (1: plan.start to "
                          "plan.goal)", positive=True, at_most=20)
    starts: tuple = setting((), "start poses [[x, y, theta], ...] ([]: a layout the testbed "
                            "reaches)", check=_poses)
    goals: tuple = setting((), "goal poses, given with fleet.starts ([]: the layout's, across "
                           "y = 0)", check=_poses)
    margin: float = setting(0.2, "m between two robots' centres (about 0.135 m collide)",
                            positive=True)
    planner: str = setting("auto", "\"joint\", \"consensus\" (a DDP per robot) or "
                           "\"auto\" (joint up to 4)", choices=PLANNER_CHOICES)


@dataclass(frozen=True)
class ExperimentConfig:
    mode: str = setting("both", "\"ff\", \"ffb\" or \"both\" (ff, drive back to the start, "
                        "ffb)", choices=MODES)
    return_N: int = setting(500, "steps of the drive back (mode both; several robots: "
                            "plan.N at least)", positive=True)

    def return_steps(self, plan_N: int, M: int) -> int:
        """The drive back's horizon: return_N, for several robots at least plan_N (they
        drive the way they came, around each other)."""
        return self.return_N if M == 1 else max(self.return_N, plan_N)


@dataclass(frozen=True)
class OnboardConfig:
    """What the upload's SETTINGS block sets."""

    plan: PlanConfig = field(default_factory=PlanConfig)
    fleet: FleetConfig = field(default_factory=FleetConfig)
    experiment: ExperimentConfig = field(default_factory=ExperimentConfig)
