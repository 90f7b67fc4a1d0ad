"""The robots of a session: their starts and goals, from [fleet] (or [plan] for one robot),
checked before any robot exists.

Several robots are one joint system for the planner: the joint state is
(x_1, y_1, theta_1, ..., x_M, y_M, theta_M) [3 M] and the controls the 2 M wheel speeds
(omega_l1, omega_r1, ...); plans, data files and logs use that order.

The default layout for M > 1 puts the robots on an ellipse around the arena's centre,
the first at 45 degrees, each facing the centre, with its goal across it: for four
robots, the corners swap along the diagonals, whose straight lines cross at the
centre's obstacle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .config import AppConfig

ELLIPSE = (1.2, 0.7)                 # semi-axes (m) of the default layout
GOAL_TOLERANCE = 0.05                # m: a robot within this of its goal has reached it


@dataclass(frozen=True)
class Fleet:
    """starts, goals: [M, 3] poses; margin: m between two robots' centres; keys: how an
    error names robot i's start and goal ("plan.start" for one robot, else
    "fleet.starts[i]")."""

    starts: np.ndarray
    goals: np.ndarray
    margin: float
    keys: tuple = ("plan.start", "plan.goal")

    @property
    def M(self) -> int:
        return self.starts.shape[0]

    def key(self, which: str, i: int) -> str:
        return self.keys[which == "goal"] if self.M == 1 and self.keys[0] == "plan.start" \
            else f"fleet.{which}s[{i}]"


def layout(M: int) -> tuple[np.ndarray, np.ndarray]:
    """The default (starts, goals) [M, 3] on the ellipse: goal r across the centre."""
    phi = math.pi / 4 + 2 * math.pi * np.arange(M) / M
    a, b = ELLIPSE
    starts = np.stack([a * np.cos(phi), b * np.sin(phi), phi + math.pi], axis=1)
    goals = np.stack([-starts[:, 0], -starts[:, 1], starts[:, 2]], axis=1)
    starts[:, 2] = goals[:, 2] = np.arctan2(np.sin(starts[:, 2]), np.cos(starts[:, 2]))
    return starts, goals


def fleet(cfg: AppConfig) -> Fleet:
    """The session's robots: [plan] start and goal for one robot without [fleet] poses, else
    [fleet] (its default layout when empty). ValueError naming the key when they are not
    M poses each, or two robots are closer than fleet.margin at the start or the goal."""
    f = cfg.fleet
    M = f.robots
    if M == 1 and not f.starts and not f.goals:
        return Fleet(np.array([cfg.plan.start]), np.array([cfg.plan.goal]), f.margin)
    if bool(f.starts) != bool(f.goals):
        raise ValueError("fleet.starts and fleet.goals are given together or not at all")
    if f.starts:
        starts, goals = np.array(f.starts), np.array(f.goals)
        for key, poses in (("fleet.starts", starts), ("fleet.goals", goals)):
            if poses.shape[0] != M:
                raise ValueError(f"{key} has {poses.shape[0]} poses for fleet.robots = {M}")
    else:
        starts, goals = layout(M)
    for key, poses in (("fleet.starts", starts), ("fleet.goals", goals)):
        for i in range(M):
            for j in range(i + 1, M):
                d = float(np.hypot(*(poses[i, :2] - poses[j, :2])))
                if d <= f.margin:
                    what = "the same position" if d == 0 else f"{d:.3f} m apart"
                    raise ValueError(
                        f"{key}[{i}] and {key}[{j}] are {what}, not more than fleet.margin = "
                        f"{f.margin} m" + ("" if f.starts else
                                           f": {M} robots do not fit the default layout; "
                                           f"give fleet.starts and fleet.goals"))
    return Fleet(starts, goals, f.margin, ("fleet.starts", "fleet.goals"))


@dataclass(frozen=True)
class FleetMetrics:
    """How a run of several robots went, comparable between planners and controllers."""

    time_to_goals_s: float | None    # from which on every robot stayed within GOAL_TOLERANCE
    #                                  of its goal (None: not by the end of the run)
    path_length_m: float             # driven, summed over the robots
    min_pair_distance_m: float       # between two robots' centres, over the run
    min_obstacle_clearance_m: float  # robot edge to a floor obstacle (< 0: drove over it)
    final_position_errors_m: list    # robot by robot


def pair_distance(X) -> np.ndarray:
    """The closest two robots' centre distance at each time [T] of the poses X [T, 3 M]
    (M >= 2)."""
    P = np.asarray(X).reshape(len(X), -1, 3)[:, :, :2]
    i, j = np.triu_indices(P.shape[1], 1)
    return np.linalg.norm(P[:, i] - P[:, j], axis=2).min(axis=1)


def min_pair_distance(X) -> float | None:
    """The smallest centre distance between two robots over the poses X [T, 3 M] (None:
    one robot)."""
    return None if np.asarray(X).shape[1] < 6 else float(pair_distance(X).min())


def fleet_metrics(t, X, goals, cfg: AppConfig) -> FleetMetrics:
    """t [T] s, X [T, 3 M] measured poses, goals [M, 3] -> FleetMetrics."""
    from .model import ROBOT_RADIUS
    P = np.asarray(X).reshape(len(X), -1, 3)[:, :, :2]
    far = (np.linalg.norm(P - np.asarray(goals)[None, :, :2], axis=2) > GOAL_TOLERANCE).any(1)
    late = np.flatnonzero(far)
    reached = 0 if late.size == 0 else late[-1] + 1
    clearance = [float((np.linalg.norm(P - (cx, cy), axis=2) - r - ROBOT_RADIUS).min())
                 for cx, cy, r in cfg.plan.obstacles]
    return FleetMetrics(
        time_to_goals_s=float(t[reached]) if reached < len(t) else None,
        path_length_m=float(np.linalg.norm(np.diff(P, axis=0), axis=2).sum()),
        min_pair_distance_m=min_pair_distance(np.asarray(X)),
        min_obstacle_clearance_m=min(clearance, default=float("inf")),
        final_position_errors_m=[float(e) for e in
                                 np.linalg.norm(P[-1] - np.asarray(goals)[:, :2], axis=1)])
