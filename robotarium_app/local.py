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
    experiments: dict = inline()  # {"ff" | "return" | "ffb": ExperimentSummary}
    video: str | None = omit_if_none()    # the file, relative to the output folder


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


def run(cfg: AppConfig, show=False, video: str | None = None, say=print) -> PartResult:
    """Open the simulator at cfg.plan.start (plus the pose offset), run the experiments of
    cfg.experiment.mode with cfg.disturbance; the result carries the session's video as
    `video` (a file name, .mp4 or .gif; None: no video). Raises PlanError before the robot
    moves when a plan fails; the simulator's end-of-script call runs either way. Several
    robots ([fleet]): `fleet_local.run`."""
    from .fleet import fleet
    if fleet(cfg).M > 1:
        from . import fleet_local
        return fleet_local.run(cfg, show, video, say)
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
    part = result(cfg, robot, logs, wall)
    if video is not None:
        from . import figures
        part.videos[video] = lambda path: figures.video(logs, robot.arena, cfg, path,
                                                        robot.time_step)
        part.summaries["robotarium"].video = video
    return part


def result(cfg: AppConfig, robot, logs: dict, wall: float) -> PartResult:
    """The session's summary, its figures with captions, report text, arrays and printout."""
    from appkit.settings import as_dict

    from . import figures
    d = cfg.disturbance
    shown = robot.figure_note or ("shown" if robot.axes is not None else "off")
    summary = RobotariumSummary(
        mode=cfg.experiment.mode, api=type(robot.r).__module__, figure=shown,
        disturbance={k: list(v) if isinstance(v, tuple) else v for k, v in asdict(d).items()},
        session_wall_time_s=wall,
        experiments={name: log.summary() for name, log in logs.items()})
    s = summary.experiments
    names = [n for n in ("ff", "ffb") if n in logs]
    tag = ("Disturbance {robotarium.disturbance.enabled} (wheel scale "
           "{robotarium.disturbance.wheel_scale}, bias {robotarium.disturbance.wheel_bias} "
           "rad/s, velocity noise {robotarium.disturbance.velocity_noise}, seed "
           f"{{robotarium.disturbance.seed}}); wheel speeds planned within "
           f"{cfg.plan.wheel_margin:.0%} of 12.5 rad/s; {cfg.plan.N} steps of "
           f"{robot.time_step} s.")
    res = "; ".join(f"{n}: final {{robotarium.{n}.final_position_error_m:.2cm}}, RMS "
                    f"{{robotarium.{n}.rms_tracking_error_m:.2cm}}" for n in names)
    figs = [
        figures.paths(logs, robot.arena, cfg, "Planned (black, dashed) and executed paths in "
                      "the arena; dotted grey: the walls and the obstacle kept at the robot "
                      f"radius plus the clearance. {res}. {tag}"),
        figures.tracking_error(logs, "Distance between the measured and the planned "
                               f"position. {res}. {tag}"),
        figures.commands(logs, cfg, "Commanded v, omega and wheel speeds with the limits; "
                         f"feedback corrections are clipped in wheel-speed space. {tag}"),
    ]
    lines = ["robotarium:            final error (cm)  heading (rad)  RMS (cm)  max (cm)  "
             "sim errors"]
    for n in names:
        e = s[n]
        lines.append(f"  {n:<4} {e.final_position_error_m * 100:>26.2f} "
                     f"{e.final_heading_error_rad:>14.3f} "
                     f"{e.rms_tracking_error_m * 100:>9.2f} "
                     f"{e.max_tracking_error_m * 100:>9.2f}  {e.simulator_errors}")
    return PartResult("robotarium", "Robotarium: a unicycle planned with DDP",
                      {"robotarium": summary}, figs,
                      {log.file_name: log.arrays() for log in logs.values()},
                      as_dict(cfg), lines, text=TEXT, tables=[_table(list(s))],
                      discussion=DISCUSSION if {"ff", "ffb"} <= set(s) else [])


TEXT = [
    "One Robotarium robot, a unicycle driven by its two wheel speeds, drives from its start "
    "pose to a goal pose around a disc on the arena floor. The path is planned with the same "
    "DDP core as the quadrotor: state (x, y, theta), controls the wheel speeds (so the "
    "wheel-speed limit is a box, handled by the control-limited backward pass), the "
    "simulator's own Euler step, and barrier states for the four walls and the obstacle. "
    "Each experiment is planned from the pose measured at its start, before the robot "
    "moves; the planned path, the start, the goal and the obstacle are drawn on the figure "
    "the testbed projects on the floor.",
    "Two experiments: feed-forward only (ff) replays the planned wheel speeds; feed-forward "
    "plus feedback (ffb) adds the DDP gains, u = u_k + K_k (x - x_k). Mode both runs ff, "
    "drives back to the start with feedback, then ffb, in one session. This run is the "
    "local simulator (API {robotarium.api}); a simulator is ideal, so the local run adds "
    "seeded imperfections: wheel-speed scale {robotarium.disturbance.wheel_scale}, bias "
    "{robotarium.disturbance.wheel_bias} rad/s, noise on (v, omega) of "
    "{robotarium.disturbance.velocity_noise} and an initial pose offset "
    "({robotarium.disturbance.pose_offset}) (on: {robotarium.disturbance.enabled}).",
]

DISCUSSION = [
    "Feed-forward alone cannot correct anything: the small wheel asymmetry and bias turn "
    "the heading a little at every step, the error grows along the path (RMS "
    "{robotarium.ff.rms_tracking_error_m:.2cm}) and the robot ends "
    "{robotarium.ff.final_position_error_m:.2cm} from the goal. With the DDP feedback gains "
    "the same disturbances are corrected as they arise: the tracking error stays at "
    "{robotarium.ffb.rms_tracking_error_m:.2cm} RMS and the robot ends "
    "{robotarium.ffb.final_position_error_m:.2cm} from the goal. The simulator's own error "
    "counts (boundary, collision, actuator) are {robotarium.ff.simulator_errors.boundary}, "
    "{robotarium.ff.simulator_errors.collision}, {robotarium.ff.simulator_errors.actuator} "
    "for ff and {robotarium.ffb.simulator_errors.boundary}, "
    "{robotarium.ffb.simulator_errors.collision}, {robotarium.ffb.simulator_errors.actuator} "
    "for ffb; zeros mean the wheel speeds stayed inside their limit and the robot inside "
    "the arena and off the obstacle.",
]


def _table(names):
    from appkit.document import Table
    rows = []
    for n in [m for m in ("ff", "return", "ffb") if m in names]:
        e = f"robotarium.{n}"
        rows.append([n, f"{{{e}.final_position_error_m:.2cm}}",
                     f"{{{e}.final_heading_error_rad:.3f}} rad",
                     f"{{{e}.rms_tracking_error_m:.2cm}}", f"{{{e}.max_tracking_error_m:.2cm}}",
                     f"{{{e}.simulator_errors.boundary}}, {{{e}.simulator_errors.collision}}, "
                     f"{{{e}.simulator_errors.actuator}}",
                     f"{{{e}.plan_iterations}} it, {{{e}.plan_time_s:.2f}} s"])
    return Table("The experiments (the drive back is planned and tracked with feedback)",
                 ["experiment", "final position error", "final heading error", "RMS tracking",
                  "max tracking", "simulator errors (boundary, collision, actuator)",
                  "plan"], rows)
