"""One run of a robustness sweep (`appkit.sweep`): the Robotarium experiments ff and ffb,
each in a fresh simulator from the start under the disturbances of one seed; a pure
function of (settings, seed) returning one row of metrics."""

from __future__ import annotations

import numpy as np

RUNS = ("ff-ffb",)
SEED_KEY = "disturbance.seed"
_EACH = ("final_position_error_m", "rms_tracking_error_m", "simulator_errors")
METRICS = {"ff-ffb": tuple(f"{e}.{k}" for e in ("ff", "ffb") for k in _EACH)}
SUCCESS = {"ff-ffb": {"ffb.final_position_error_m": 0.05, "ffb.simulator_errors": 0}}
LOWER_BOUNDS = ()
TIMINGS = ()
PANELS = tuple(
    (f"{what}: ff against ffb under the same disturbance draws",
     [(f"{e}.{key}", 100.0, f"{what} (cm)", e) for e in ("ff", "ffb")])
    for key, what in (("final_position_error_m", "final position error"),
                      ("rms_tracking_error_m", "RMS tracking error")))


def load(overrides: dict, run: str = "ff-ffb"):
    """The config of one cell; ValueError naming a bad key or value."""
    from appkit.settings import load as load_settings

    from .config import AppConfig
    from .planner import check_settings
    cfg = load_settings(AppConfig, None, overrides)
    check_settings(cfg)
    return cfg


def run_one(cfg, run: str = "ff-ffb") -> dict:
    """ff, then ffb, each from the start pose (plus the offset) in its own simulator with
    the same seeded disturbances."""
    from .adapter import open_robotarium
    from .experiment import Disturbance, run_session
    from .fleet import fleet
    d = cfg.disturbance
    offset = np.array(d.pose_offset) if d.enabled else np.zeros(3)
    f = fleet(cfg)
    row = {}
    for mode in ("ff", "ffb"):
        robot = open_robotarium((f.starts if f.M > 1 else f.starts[0]) + offset,
                                show_figure=False)
        dist = Disturbance(d, np.random.default_rng(d.seed)) if d.enabled else None
        log = run_session(robot, cfg, mode, dist, say=lambda s: None)[mode]
        s = log.summary(cfg)
        row[f"{mode}.final_position_error_m"] = s.final_position_error_m
        row[f"{mode}.rms_tracking_error_m"] = s.rms_tracking_error_m
        row[f"{mode}.simulator_errors"] = int(sum(s.simulator_errors.values()))
    return row


def warm():
    from .config import AppConfig
    from .planner import plan
    c = AppConfig().plan
    plan(c.start, c.goal, c)
    return 1.0
