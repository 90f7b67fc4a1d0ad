"""A local session of M robots in the Robotarium simulator, and what it leaves
(`appkit.results.PartResult`: summary, figures, arrays, report section, video). One robot
is a fleet of one.

The session runs the experiments of experiment.mode (ff, the drive back, ffb) on the
plan of all robots, in a simulator under the seeded disturbances of [disturbance]. With
several robots two more runs of the same scenario compare it, each in its own simulator
under the same draws:
  * "independent": every robot planned as if alone, run with feedback: what planning
    robot by robot gives (the simulator counts the collisions);
  * "certificates": the Robotarium's own pose controller filtered by its barrier
    certificates (`certificates`), the peer.
The command line (`python -m robotarium_app`) runs `run`; the testbed upload does not.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass

from appkit.fields import as_dict
from appkit.results import PartResult, inline, omit_if_none
from core_ddp.consensus import in_process
from robotarium_app.onboard.adapter import open_robotarium
from robotarium_app.onboard.fleet import fleet
from robotarium_app.onboard.model import AXLE_LENGTH, ROBOT_RADIUS, WHEEL_LIMIT, WHEEL_RADIUS
from robotarium_app.onboard.session import HOW, plan_from_here, planner_of, run_session, track

from . import certificates, figures, independent, planners, report, swap
from .config import AppConfig
from .disturbance import disturbed, offset
from .metrics import GOAL_TOLERANCE, summarize

POSITION = 40           # of the section in report.pdf, after the quadrotor's parts


@dataclass
class RobotariumSummary:
    """summary.json's entry of a session (`key`): the session, then one entry per run."""

    robots: int
    starts: list
    goals: list
    mode: str
    api: str                      # the module of the Robotarium class that ran
    figure: str                   # "shown", "off" or why the figure could not be drawn
    disturbance: dict             # DisturbanceConfig as used
    session_wall_time_s: float
    model: dict                   # the unicycle's wheel radius, axle, step, wheel limit, the
    #                               robot's radius and the arena (xmin, xmax, ymin, ymax)
    plan: dict                    # the task chosen: N, horizon_s, Q, R, Qf, alpha, obstacles,
    #                               the barrier and the clearances kept; the swap's swap_N,
    #                               swap_horizon_s where it ran
    experiments: dict = inline()  # {"ff" | "return" | "ffb" | "independent" |
    #                                "certificates": metrics.ExperimentSummary}
    margin_m: float | None = omit_if_none()   # between two robots' centres (several)
    planner: str | None = omit_if_none()      # of the session: "joint" or "consensus"
    planners: list | None = omit_if_none()    # [planners.PlannerRow]: the two side by side
    video: str | None = omit_if_none()        # the file, relative to the output folder


def key(M: int) -> str:
    """The session's summary.json key, report section and file prefix."""
    return "robotarium" if M == 1 else "fleet"


def check(cfg: AppConfig):
    """What the comparison runs of several robots can refuse, before a robot exists (and
    before the command opens its output folder): the margin the certificates can keep,
    the swap scenario's circle. ValueError naming the key."""
    if cfg.fleet.robots > 1:
        certificates.check_margin(cfg.fleet.margin)
        swap.config(cfg)


def _open(cfg, show=False):
    return open_robotarium(fleet(cfg).starts + offset(cfg.disturbance), show_figure=show)


def run(cfg: AppConfig, show=False, video: str | None = None, say=print,
        executor=in_process) -> PartResult:
    """The session at the robots' starts (plus the pose offset), with the comparison runs
    for several robots; the result carries the video as `video` (a file name, .mp4 or
    .gif; None: no video); executor: where a consensus plans its robots. Raises PlanError
    before a robot moves when a plan fails; the simulator's end-of-script call runs
    either way."""
    f = fleet(cfg)
    check(cfg)
    t0 = time.perf_counter()
    robot = _open(cfg, show)
    try:
        logs = run_session(disturbed(robot, cfg.disturbance), cfg, cfg.experiment.mode, say=say,
                           executor=executor)
    finally:
        robot.finish()
    rows = None
    if f.M > 1:
        logs.update(_comparison(cfg, f, say))
        logs.update(swap.run(cfg, say, executor))
        rows = planners.compare(cfg, f.M, robot.arena, robot.time_step, executor, say)
    part = result(cfg, robot, logs, time.perf_counter() - t0, rows)
    if video is not None:
        part.videos[video] = lambda path: figures.video(logs, robot.arena, cfg, path,
                                                        robot.time_step)
        part.summaries[key(f.M)].video = video
    return part


def _comparison(cfg, f, say) -> dict:
    """The independent plans and the certificates, each in a fresh simulator."""
    logs = {}
    robot = _open(cfg)
    try:
        p = plan_from_here(robot, f.goals, cfg, cfg.plan.N, say, planner=independent.plan_alone)
        say(f"experiment independent ({figures.label('independent', f.M)}) starts")
        logs["independent"] = track(disturbed(robot, cfg.disturbance), p, "independent", True,
                                    prefix="fleet")
    finally:
        robot.finish()
    robot = _open(cfg)
    try:
        say(f"experiment certificates ({figures.label('certificates', f.M)}) starts")
        logs["certificates"] = certificates.run(disturbed(robot, cfg.disturbance), f.goals,
                                                f.margin, int(certificates.TIME_LIMIT * cfg.plan.N))
    finally:
        robot.finish()
    return logs


def simulator_axle(robot) -> float | None:
    """The axle length by which the simulator turns a command back into wheel speeds (its
    Robotarium's `base_length`, m); None where its class has none."""
    value = getattr(robot.r, "base_length", None)
    return None if value is None else float(value)


def simulator_limits(robot) -> list | None:
    """The limits at which the 2020 release's simulator clips a command, each on its own
    (its `max_linear_velocity`, m/s, and `max_angular_velocity`, rad/s); None where its
    class has none (2.1.0 clips the wheel speeds instead)."""
    v, w = (getattr(robot.r, a, None) for a in ("max_linear_velocity", "max_angular_velocity"))
    return None if v is None or w is None else [float(v), float(w)]


def result(cfg: AppConfig, robot, logs: dict, wall: float, planner_rows=None) -> PartResult:
    """The session's summary, its figures with captions, report text, arrays and printout
    (planner_rows: `planners.compare`, several robots)."""
    f, d = fleet(cfg), cfg.disturbance
    M, k = f.M, key(f.M)
    runs = [n for n in figures.ORDER if n in logs]
    summaries = {n: summarize(logs[n], () if n in swap.RUNS else cfg.plan.obstacles)
                 for n in runs}
    summary = RobotariumSummary(
        robots=M, starts=f.starts.tolist(), goals=f.goals.tolist(), mode=cfg.experiment.mode,
        api=type(robot.r).__module__,
        figure=robot.figure_note or ("shown" if robot.axes is not None else "off"),
        disturbance={k_: list(v) if isinstance(v, tuple) else v for k_, v in asdict(d).items()},
        session_wall_time_s=wall, model={
            "wheel_radius_m": WHEEL_RADIUS, "axle_length_m": AXLE_LENGTH,
            "time_step_s": robot.time_step, "wheel_limit_radps": WHEEL_LIMIT,
            "robot_radius_m": ROBOT_RADIUS, "arena_m": list(asdict(robot.arena).values()),
            "plan_limit_radps": cfg.plan.wheel_margin * WHEEL_LIMIT,
            "simulator_axle_length_m": simulator_axle(robot),
            "simulator_limits": simulator_limits(robot)},
        plan={"N": cfg.plan.N, "horizon_s": cfg.plan.N * robot.time_step,
              "Q": list(cfg.plan.Q), "R": list(cfg.plan.R), "Qf": list(cfg.plan.Qf),
              "alpha": cfg.plan.alpha, "obstacles": [list(o) for o in cfg.plan.obstacles],
              "warmup_scale": cfg.plan.warmup_scale,
              "warmup_iterations": cfg.plan.warmup_iterations,
              "max_iter": cfg.plan.max_iter, "wheel_margin": cfg.plan.wheel_margin,
              "barrier": cfg.plan.barrier, "wall_clearance_m": cfg.plan.wall_clearance,
              "obstacle_clearance_m": cfg.plan.obstacle_clearance,
              **({"swap_N": swap.steps(cfg), "swap_horizon_s": swap.steps(cfg) * robot.time_step}
                 if set(swap.RUNS) <= set(runs) else {})},
        experiments=summaries,
        margin_m=f.margin if M > 1 else None, planner=planner_of(cfg, M) if M > 1 else None,
        planners=planner_rows)
    caps = report.captions(k, M, cfg, robot.time_step, runs)
    figs = [figures.paths(logs, robot.arena, cfg, k, caps["paths"])]
    if set(swap.RUNS) <= set(runs):
        figs.append(figures.paths(logs, robot.arena, swap.config(cfg), f"{k}_swap",
                                  caps["swap_paths"], panels=swap.RUNS))
    if {"ff", "ffb"} & set(runs):
        figs.append(figures.tracking_error(logs, k, caps["tracking_error"]))
    if M == 1 and {"ff", "ffb"} & set(runs):
        figs.append(figures.states(logs, k, caps["states"]))
        figs.append(figures.commands(logs, cfg, k, caps["commands"]))
    if M > 1:
        figs.append(figures.pair_distance(logs, cfg, k, caps["pair_distance"]))
    title = "Robotarium: a unicycle planned with DDP" if M == 1 else \
        f"Robotarium: {M} robots planned {HOW[planner_of(cfg, M)]}"
    clean = all(not any(summaries[n].simulator_errors.values()) for n in ("ff", "ffb")
                if n in summaries)
    failures = []
    for n in ("ff", "return", "ffb", "swap"):          # the planned runs; ff may miss
        s = summaries.get(n)
        if s is None:
            continue
        counts = {e: c for e, c in s.simulator_errors.items() if c}
        if counts:
            failures.append(f"{figures.label(n, M)}: the simulator counted {counts}")
        if n != "ff" and not s.final_position_error_m <= GOAL_TOLERANCE:
            failures.append(f"{figures.label(n, M)} ends {s.final_position_error_m * 100:.1f} "
                            f"cm from its goal (more than {GOAL_TOLERANCE * 100:.0f} cm)")
    return PartResult(k, title, {k: summary}, figs,
                      {log.file_name: log.arrays() for log in logs.values()}, as_dict(cfg),
                      _lines(k, M, summaries), errors=failures,
                      text=report.text(M, planner_of(cfg, M), cfg.disturbance.enabled,
                                       runs, len(cfg.plan.obstacles), robot.axes is not None),
                      tables=[report.table(k, M, summaries)] + (
                          [report.planner_table(k, planner_rows)] if planner_rows else []),
                      discussion=report.discussion(
                          M, runs, cfg.disturbance.enabled, clean,
                          "ffb" in summaries
                          and summaries["ffb"].max_wheel_speed_radps >= WHEEL_LIMIT)
                      + (report.planners_discussion(k, planner_rows) if planner_rows else []),
                      position=POSITION + (M > 1),
                      references=report.REFERENCES, answers=report.answers(M, runs, clean),
                      parameters=report.parameters(k) if M == 1 else [],
                      limits=report.limits(cfg.disturbance.enabled) if M == 1 else [],
                      appendix=M > 1)             # several robots: beyond the course sheet


def _lines(k, M, summaries) -> list:
    """What the command prints: a row per run."""
    lines = [f"{k}:" + " " * (21 - len(k)) + "final error (cm)  heading (rad)  RMS (cm)  "
             + ("closest pair (m)  " if M > 1 else "") + "sim errors (b, c, a)"]
    for n, s in summaries.items():
        e = s.simulator_errors
        rms = "-" if s.rms_tracking_error_m is None else f"{s.rms_tracking_error_m * 100:.2f}"
        lines.append(f"  {n:<18} {s.final_position_error_m * 100:>18.2f} "
                     f"{s.final_heading_error_rad:>14.3f} {rms:>9}"
                     + ("" if M == 1 else f" {s.min_pair_distance_m:>17.3f}")
                     + f"  {e['boundary']}, {e['collision']}, {e['actuator']}")
    return lines
