"""A local session in the Robotarium simulator: the disturbances a simulator lacks, the
experiments, and what they leave (`appkit.results.PartResult`: summary, figures, arrays).
The command line (`python -m robotarium_app`) runs `run`; the testbed upload does not."""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, replace

import numpy as np

from appkit.results import PartResult, inline, omit_if_none

from .adapter import open_robotarium
from .config import AppConfig, DisturbanceConfig
from .experiment import Disturbance, run_session

STRENGTHS = ("default", "none", "strong")


@dataclass
class RobotariumSummary:
    """summary.json's "robotarium" entry: the session, then one entry per experiment."""

    mode: str
    api: str                      # the module of the Robotarium class that ran
    figure: str                   # "shown", "off" or why the figure could not be drawn
    disturbance: dict             # DisturbanceConfig as used
    session_wall_time_s: float
    plan_time_s: float            # of the first experiment
    plan_cost: float
    experiments: dict = inline()  # {"ff" | "return" | "ffb": ExperimentSummary}
    video: str | None = omit_if_none()


def disturbance(d: DisturbanceConfig, strength: str = "default") -> DisturbanceConfig:
    """[disturbance] as set ("default"), switched off ("none"), or 3x stronger ("strong")."""
    if strength not in STRENGTHS:
        raise ValueError(f"--disturbance must be one of {STRENGTHS}, got {strength!r}")
    if strength == "none" or not d.enabled:
        return replace(d, enabled=False)
    if strength == "strong":
        return replace(d, wheel_scale=tuple(1 + 3 * (s - 1) for s in d.wheel_scale),
                       wheel_bias=tuple(3 * b for b in d.wheel_bias),
                       velocity_noise=tuple(3 * v for v in d.velocity_noise))
    return d


def run(cfg: AppConfig, show=False, video=None, say=print) -> PartResult:
    """Open the simulator at cfg.plan.start (plus the pose offset), run the experiments of
    cfg.experiment.mode with cfg.disturbance, and draw the session's video into the file
    `video` (.gif, or .mp4 with ffmpeg; None: no video). Raises PlanError before the robot
    moves when a plan fails; the simulator's end-of-script call runs either way."""
    d = cfg.disturbance
    offset = np.array(d.pose_offset) if d.enabled else np.zeros(3)
    robot = open_robotarium(np.array(cfg.plan.start) + offset, show_figure=show)
    rng_disturbance = Disturbance(d, np.random.default_rng(d.seed)) if d.enabled else None
    t0 = time.perf_counter()
    try:
        logs = run_session(robot, cfg, cfg.experiment.mode, rng_disturbance, say=say)
    finally:
        robot.finish()
    wall = time.perf_counter() - t0
    if video is not None:
        from . import figures
        figures.video(logs, robot.arena, cfg, video)
    return result(cfg, robot, logs, wall)


def result(cfg: AppConfig, robot, logs: dict, wall: float) -> PartResult:
    """The session's summary, its three figures with captions, its arrays and printout."""
    from . import figures
    d = cfg.disturbance
    first = logs.get("ff") or logs.get("ffb")
    shown = robot.figure_note or ("shown" if robot.axes is not None else "off")
    summary = RobotariumSummary(
        mode=cfg.experiment.mode, api=type(robot.r).__module__, figure=shown,
        disturbance={k: list(v) if isinstance(v, tuple) else v for k, v in asdict(d).items()},
        session_wall_time_s=wall, plan_time_s=first.plan.plan_time_s,
        plan_cost=first.plan.cost,
        experiments={name: log.summary() for name, log in logs.items()})
    s = summary.experiments
    tag = (f"Disturbance {'on' if d.enabled else 'off'} (wheel scale {list(d.wheel_scale)}, "
           f"bias {list(d.wheel_bias)} rad/s, velocity noise {list(d.velocity_noise)}, seed "
           f"{d.seed}); wheel speeds planned within {cfg.plan.wheel_margin:.0%} of "
           f"12.5 rad/s; {cfg.plan.N} steps of {robot.time_step} s.")
    res = ", ".join(f"{n}: final {s[n].final_position_error_m * 100:.2f} cm, RMS "
                    f"{s[n].rms_tracking_error_m * 100:.2f} cm, simulator errors "
                    f"{s[n].simulator_errors}" for n in ("ff", "ffb") if n in logs)
    figs = [
        figures.paths(logs, robot.arena, cfg, f"Planned (dashed) and executed paths in the "
                      f"arena; dotted: the walls and obstacle kept at the robot radius plus "
                      f"clearance. {res}. {tag}"),
        figures.tracking_error(logs, f"Distance between the measured and the planned position. "
                               f"{res}. {tag}"),
        figures.commands(logs, cfg, f"Commanded v, omega and wheel speeds with the limits; "
                         f"feedback corrections are clipped in wheel-speed space. {tag}"),
    ]
    lines = ["robotarium:            final error (cm)  heading (rad)  RMS (cm)  max (cm)  "
             "sim errors"]
    for n in ("ff", "ffb"):
        if n in s:
            e = s[n]
            lines.append(f"  {n:<4} {e.final_position_error_m * 100:>26.2f} "
                         f"{e.final_heading_error_rad:>14.3f} "
                         f"{e.rms_tracking_error_m * 100:>9.2f} "
                         f"{e.max_tracking_error_m * 100:>9.2f}  {e.simulator_errors}")
    from appkit.settings import as_dict
    return PartResult("robotarium", "Robotarium", {"robotarium": summary}, figs,
                      {log.file_name: log.arrays() for log in logs.values()},
                      as_dict(cfg), lines)
