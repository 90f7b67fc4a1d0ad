"""One run of a robustness sweep (an `appkit.sweep.SweepTask`): the Robotarium experiments
ff and ffb, each in a fresh simulator from the start under the disturbances of one seed;
a pure function of (settings, seed) returning one row of metrics."""

from __future__ import annotations

import math

from .figures import COLORS

RUNS = ("ff-ffb",)
SEED_KEY = "disturbance.seed"
_EACH = ("final_position_error_m", "rms_tracking_error_m", "simulator_errors",
         "min_pair_distance_m", "safety_layer_steps")
METRICS = {"ff-ffb": tuple(f"{e}.{k}" for e in ("ff", "ffb") for k in _EACH)}
SUCCESS = {"ff-ffb": {"ffb.final_position_error_m": 0.05, "ffb.simulator_errors": 0}}
# the closest two robots' centres over the run (inf for one robot): a bound from below
LOWER_BOUNDS = ("ff.min_pair_distance_m", "ffb.min_pair_distance_m")
TIMINGS = ()
PANELS = tuple(
    (f"{what}: ff against ffb under the same disturbance draws",
     [(f"{e}.{key}", 100.0, f"{what} (cm)", e, COLORS[e]) for e in ("ff", "ffb")])
    for key, what in (("final_position_error_m", "final position error"),
                      ("rms_tracking_error_m", "RMS tracking error")))


def load(overrides: dict, run: str = "ff-ffb"):
    """The config of one cell; ValueError naming a bad key or value."""
    from appkit.settings import load as load_settings
    from robotarium_app.onboard.planner import check_settings

    from .config import AppConfig
    cfg = load_settings(AppConfig, None, overrides)
    check_settings(cfg)
    return cfg


def run_one(cfg, run: str = "ff-ffb") -> dict:
    """ff, then ffb, each from the start pose (plus the offset) in its own simulator with
    the same seeded disturbances."""
    from robotarium_app.onboard.adapter import open_robotarium
    from robotarium_app.onboard.fleet import fleet
    from robotarium_app.onboard.session import run_session

    from .disturbance import disturbed, offset
    from .metrics import summarize
    row = {}
    for mode in ("ff", "ffb"):
        robot = open_robotarium(fleet(cfg).starts + offset(cfg.disturbance), show_figure=False)
        log = run_session(disturbed(robot, cfg.disturbance), cfg, mode, say=lambda s: None)[mode]
        s = summarize(log, cfg.plan.obstacles)
        row[f"{mode}.final_position_error_m"] = s.final_position_error_m
        row[f"{mode}.rms_tracking_error_m"] = s.rms_tracking_error_m
        row[f"{mode}.simulator_errors"] = int(sum(s.simulator_errors.values()))
        row[f"{mode}.min_pair_distance_m"] = (math.inf if s.min_pair_distance_m is None
                                              else s.min_pair_distance_m)
        row[f"{mode}.safety_layer_steps"] = 0 if s.safety_layer is None else \
            s.safety_layer["steps"]
    return row


def warm():
    from robotarium_app.onboard.config import PlanConfig
    from robotarium_app.onboard.planner import plan
    c = PlanConfig()
    plan(c.start, c.goal, c)
    return 1.0
