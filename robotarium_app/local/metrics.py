"""How a run went, in numbers comparable between planners and controllers and between one
robot and several: the summary.json entry of every run (`ExperimentSummary`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from appkit.results import omit_if_none
from robotarium_app.onboard.fleet import min_pair_distance
from robotarium_app.onboard.model import ROBOT_RADIUS, TIME_STEP
from robotarium_app.onboard.session import ExperimentLog

GOAL_TOLERANCE = 0.05                # m: a robot within this of its goal has reached it
FINAL_TURN_S = 0.5                   # s: the end of a plan, where it turns to the goal heading


@dataclass(frozen=True)
class LoopTime:
    """This code's compute per loop iteration (ms): median, 99th percentile, maximum."""

    p50: float
    p99: float
    max: float


@dataclass(frozen=True)
class ExperimentSummary:
    """One run of M robots; errors are the largest over the robots, the RMS over all of
    them. A run with a plan measures its errors from the plan's end; one without (the
    certificates peer) from the goals, and leaves the plan's entries out."""

    final_position_error_m: float
    final_heading_error_rad: float
    simulator_errors: dict           # {"boundary": n, "collision": n, "actuator": n}
    loop_time_ms: LoopTime
    time_to_goals_s: float | None    # the first time every robot was within GOAL_TOLERANCE
    #                                  of its goal (None: not in the run)
    path_length_m: float             # driven, summed over the robots
    min_obstacle_clearance_m: float | None   # robot edge to a floor obstacle (< 0: over it)
    final_position_errors_m: list    # robot by robot
    max_wheel_speed_radps: float     # the largest wheel speed commanded (limit 12.5)
    rms_tracking_error_m: float | None = omit_if_none()
    max_tracking_error_m: float | None = omit_if_none()
    plan_time_s: float | None = omit_if_none()
    plan_cost: float | None = omit_if_none()
    plan_iterations: int | None = omit_if_none()
    plan_final_turn_rad: float | None = omit_if_none()       # the plan's largest heading
    plan_final_turn_rate_radps: float | None = omit_if_none()  # change, and |omega|, over
    #                                                          its last FINAL_TURN_S
    min_pair_distance_m: float | None = omit_if_none()   # between two robots' centres
    start_pair_distance_m: float | None = omit_if_none()  # ... at the run's first step
    safety_layer: dict | None = omit_if_none()   # {"steps": n, "robots": [1-based]}: where
    #                                              the safety layer changed the commands


def loop_time(ms) -> LoopTime:
    return LoopTime(float(np.percentile(ms, 50)), float(np.percentile(ms, 99)), float(ms.max()))


def final_turn(plan) -> dict:
    """The plan's largest heading change (rad) and turn rate |omega| (rad/s) of a robot over
    its last FINAL_TURN_S."""
    n = max(1, round(FINAL_TURN_S / TIME_STEP))
    psi = plan.X[:, 2::3]
    return dict(plan_final_turn_rad=float(np.abs(psi[-1] - psi[-1 - n]).max()),
                plan_final_turn_rate_radps=float(np.abs(plan.V[-n:, 1::2]).max()))


def summarize(log: ExperimentLog, obstacles) -> ExperimentSummary:
    """The summary of a run among the discs `obstacles` ((x, y, radius), ...)."""
    P = np.asarray(log.X).reshape(len(log.X), -1, 3)[:, :, :2]
    goals = np.asarray(log.goals)
    position, heading = log.final_errors()
    there = np.flatnonzero((np.linalg.norm(P - goals[None, :, :2], axis=2)
                            <= GOAL_TOLERANCE).all(axis=1))
    clearance = [float((np.linalg.norm(P - (cx, cy), axis=2) - r - ROBOT_RADIUS).min())
                 for cx, cy, r in obstacles]
    planned = {}
    if log.plan is not None:
        err = log.tracking_errors()
        planned = dict(rms_tracking_error_m=float(np.sqrt(np.mean(err**2))),
                       max_tracking_error_m=float(err.max()), plan_time_s=log.plan.plan_time_s,
                       plan_cost=log.plan.cost, plan_iterations=log.plan.iterations,
                       **final_turn(log.plan))
    return ExperimentSummary(
        final_position_error_m=float(position.max()),
        final_heading_error_rad=float(heading.max()),
        simulator_errors=dict(log.errors), loop_time_ms=loop_time(log.loop_ms),
        time_to_goals_s=float(log.t[there[0]]) if there.size else None,
        path_length_m=float(np.linalg.norm(np.diff(P, axis=0), axis=2).sum()),
        min_obstacle_clearance_m=min(clearance) if clearance else None,
        final_position_errors_m=[float(e) for e in position],
        max_wheel_speed_radps=float(np.abs(log.wheels).max()) if log.wheels.size else 0.0,
        min_pair_distance_m=min_pair_distance(np.asarray(log.X)),
        start_pair_distance_m=min_pair_distance(np.asarray(log.X)[:1]), safety_layer=log.safety,
        **planned)
