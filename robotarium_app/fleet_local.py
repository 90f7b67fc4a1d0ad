"""A local session of several robots in the Robotarium simulator, and what it leaves.

Four runs of the same scenario, each in its own simulator object, under the same seeded
disturbances:
  * the joint DDP plan (robots kept fleet.margin apart by one barrier state per pair),
    run as the experiments of experiment.mode (ff, the drive back, ffb);
  * "independent": every robot planned as if alone, run with feedback: what planning
    robot by robot gives (the simulator counts the collisions);
  * "certificates": the Robotarium's own pose controller filtered by its barrier
    certificates (`certificates`), the peer.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import numpy as np

from appkit.results import PartResult, inline, omit_if_none

from . import certificates
from .adapter import open_robotarium
from .config import AppConfig
from .experiment import Disturbance, plan_from_here, run_session, track
from .fleet import GOAL_TOLERANCE, fleet

RUNS = ("independent", "ff", "ffb", "certificates")      # in the figures and the table
LABELS = {"independent": "each robot planned alone (ffb)", "ff": "joint plan, feed-forward "
          "(ff)", "ffb": "joint plan, feed-forward + feedback (ffb)", "return":
          "joint plan, drive back (with feedback)", "certificates": "Robotarium pose "
          "controller + barrier certificates"}


@dataclass
class FleetSummary:
    """summary.json's "fleet" entry: the session, then one entry per run."""

    robots: int
    margin_m: float
    starts: list
    goals: list
    api: str
    disturbance: dict
    session_wall_time_s: float
    experiments: dict = inline()   # {"ff" | "return" | "ffb" | "independent": ExperimentSummary,
    #                                 "certificates": CertificateSummary}
    video: str | None = omit_if_none()


def _disturbance(cfg):
    d = cfg.disturbance
    return Disturbance(d, np.random.default_rng(d.seed)) if d.enabled else None


def _open(cfg, starts, show):
    d = cfg.disturbance
    offset = np.array(d.pose_offset) if d.enabled else np.zeros(3)
    return open_robotarium(starts + offset, show_figure=show)


def run(cfg: AppConfig, show=False, video: str | None = None, say=print) -> PartResult:
    """The joint session, the independent plans and the certificates, each in a fresh
    simulator at the fleet's starts (plus the pose offset). Raises PlanError before a robot
    moves when the joint plan fails."""
    f = fleet(cfg)
    t0 = time.perf_counter()
    robot = _open(cfg, f.starts, show)
    try:
        logs = run_session(robot, cfg, cfg.experiment.mode, _disturbance(cfg), say=say)
    finally:
        robot.finish()
    api, note = type(robot.r).__module__, robot.figure_note
    robot = _open(cfg, f.starts, False)
    try:
        p = plan_from_here(robot, f.goals, cfg, cfg.plan.N, say, margin=None)
        say(f"experiment independent ({LABELS['independent']}) starts")
        logs["independent"] = track(robot, p, "independent", True, _disturbance(cfg),
                                    prefix="fleet")
    finally:
        robot.finish()
    robot = _open(cfg, f.starts, False)
    try:
        say(f"experiment certificates ({LABELS['certificates']}) starts")
        logs["certificates"] = certificates.run(robot, f.goals, f.margin,
                                                int(certificates.TIME_LIMIT * cfg.plan.N),
                                                _disturbance(cfg))
    finally:
        robot.finish()
    for name, log in logs.items():
        s = log.summary(cfg)
        say(f"{name}: largest final error {s.final_position_error_m * 100:.2f} cm, closest "
            f"pair {s.fleet.min_pair_distance_m:.3f} m, simulator errors {s.simulator_errors}")
    if note:
        say(f"note: {note}")
    part = result(cfg, robot.arena, logs, api, time.perf_counter() - t0)
    if video is not None:
        from . import fleet_figures
        part.videos[video] = lambda path: fleet_figures.video(logs, robot.arena, cfg, path,
                                                              robot.time_step)
        part.summaries["fleet"].video = video
    return part


def result(cfg: AppConfig, arena, logs: dict, api: str, wall: float) -> PartResult:
    """The fleet's summary, figures, table, report text, arrays and printout."""
    from appkit.document import Table
    from appkit.settings import as_dict

    from . import fleet_figures
    f, d = fleet(cfg), cfg.disturbance
    summaries = {name: log.summary(cfg) for name, log in logs.items()}
    summary = FleetSummary(
        robots=f.M, margin_m=f.margin, starts=f.starts.tolist(), goals=f.goals.tolist(),
        api=api,
        disturbance={k: list(v) if isinstance(v, tuple) else v for k, v in asdict(d).items()},
        session_wall_time_s=wall, experiments=summaries)
    runs = [n for n in RUNS if n in logs]
    tag = (f"{f.M} robots, kept {f.margin} m apart in the joint plan; the simulator counts "
           f"robots closer than its robot diameter as a collision. Disturbance "
           "{fleet.disturbance.enabled}, seed {fleet.disturbance.seed}.")
    figs = [fleet_figures.paths(logs, arena, cfg, runs,
                                "Planned (dashed) and executed (solid) paths, one colour per "
                                "robot; circles: starts, stars: goals; red crosses: where two "
                                "robots collided. " + tag),
            fleet_figures.pair_distance(logs, cfg, runs,
                                        "The closest pair of robots over time in each run. "
                                        + tag)]
    rows = []
    for n in runs:
        e = f"fleet.{n}"
        plan = "-" if n == "certificates" else \
            f"{{{e}.plan_iterations}} it, {{{e}.plan_time_s:.2f}} s"
        reached = summaries[n].fleet.time_to_goals_s
        rows.append([LABELS[n], "not reached" if reached is None else
                     f"{{{e}.fleet.time_to_goals_s:.1f}} s",
                     f"{{{e}.fleet.path_length_m:.2f}} m",
                     f"{{{e}.fleet.min_pair_distance_m:.3f}} m",
                     f"{{{e}.fleet.min_obstacle_clearance_m:.3f}} m",
                     f"{{{e}.final_position_error_m:.2cm}}",
                     f"{{{e}.simulator_errors.boundary}}, {{{e}.simulator_errors.collision}}, "
                     f"{{{e}.simulator_errors.actuator}}",
                     f"{{{e}.loop_time_ms.p50:.2f}} / {{{e}.loop_time_ms.p99:.2f}} ms", plan])
    table = Table(f"The runs (time to goals: from when every robot stays within "
                  f"{GOAL_TOLERANCE * 100:.0f} cm of its goal)",
                  ["run", "time to goals", "path length (all robots)", "closest pair",
                   "obstacle clearance", "largest final error",
                   "simulator errors (boundary, collision, actuator)",
                   "compute per step p50 / p99", "plan"], rows)
    lines = ["fleet:                         final error (cm)  closest pair (m)  "
             "sim errors (b, c, a)"]
    for n in runs:
        s = summaries[n]
        e = s.simulator_errors
        lines.append(f"  {n:<13} {s.final_position_error_m * 100:>26.2f} "
                     f"{s.fleet.min_pair_distance_m:>17.3f}  "
                     f"{e['boundary']}, {e['collision']}, {e['actuator']}")
    arrays = {log.file_name: log.arrays() for log in logs.values()}
    return PartResult("fleet", f"Robotarium: {f.M} robots planned jointly",
                      {"fleet": summary}, figs, arrays, as_dict(cfg), lines, text=TEXT,
                      tables=[table],
                      discussion=DISCUSSION if {"ff", "ffb"} <= set(logs) else [])


TEXT = [
    "{fleet.robots} robots swap places across the arena's centre, around the obstacle there. "
    "They are planned jointly with the same DDP core as one system: the state stacks every "
    "robot's pose (x, y, theta), the controls every robot's two wheel speeds (each robot's "
    "box as for one robot), each robot keeps off the walls and the obstacle with one barrier "
    "state on the product of its safety functions, and every pair of robots has one barrier "
    "state on its squared centre distance, which keeps the two centres more than "
    "{fleet.margin_m} m apart. The cost takes each robot to its goal.",
    "The same scenario runs three more ways, each in a fresh simulator under the same "
    "seeded disturbances: the joint plan with feedback (ffb); every robot planned as if "
    "alone, run with feedback (independent); and the Robotarium's own answer, its pose "
    "controller filtered at every step by its barrier certificates (a QP on the commands "
    "that keeps the robots {fleet.margin_m} m apart and inside the arena; it does not know "
    "the floor obstacle).",
]

DISCUSSION = [
    "Planned alone, the robots meet in the middle: the closest pair comes within "
    "{fleet.independent.fleet.min_pair_distance_m:.3f} m and the simulator counts "
    "{fleet.independent.simulator_errors.collision} collision steps. Planned jointly, the "
    "closest pair keeps {fleet.ffb.fleet.min_pair_distance_m:.3f} m with feedback "
    "({fleet.ff.fleet.min_pair_distance_m:.3f} m without), with "
    "{fleet.ffb.simulator_errors.collision} collisions, and every robot ends within "
    "{fleet.ffb.final_position_error_m:.2cm} of its goal with feedback "
    "({fleet.ff.final_position_error_m:.2cm} without). The barrier certificates keep the "
    "reactive controller {fleet.certificates.fleet.min_pair_distance_m:.3f} m apart and end "
    "within {fleet.certificates.final_position_error_m:.2cm}, but the controller knows "
    "nothing of the obstacle: its closest approach to it is "
    "{fleet.certificates.fleet.min_obstacle_clearance_m:.3f} m (negative: over it), "
    "against {fleet.ffb.fleet.min_obstacle_clearance_m:.3f} m for the plan.",
]
