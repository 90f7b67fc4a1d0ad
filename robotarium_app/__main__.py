"""python -m robotarium_app [--mode ff|ffb|both] [--config FILE] [--out DIR]
                           [--disturbance default|none|strong] [--video FILE] [--show]

Runs the experiments in the installed Robotarium simulator (the registry's
`robotarium-python-simulator`), with local disturbances, and writes the
figures, a video, the data files and a `robotarium` entry in summary.json;
the report.pdf in the same folder gets a Robotarium section.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np


def parse(argv):
    ap = argparse.ArgumentParser(prog="python -m robotarium_app", description=__doc__.split("\n\n")[1])
    ap.add_argument("--mode", choices=("ff", "ffb", "both"), help="experiments (default both)")
    ap.add_argument("--config", type=Path, help="TOML file with [plan], [experiment], [disturbance]")
    ap.add_argument("--out", type=Path, default=Path("results"), help="output folder (results/)")
    ap.add_argument("--disturbance", choices=("default", "none", "strong"), default="default",
                    help="local imperfections: the defaults of [disturbance], none, or 3x stronger")
    ap.add_argument("--video", type=Path, help="video file (.gif, or .mp4 with ffmpeg); "
                    "default OUT/robotarium.gif")
    ap.add_argument("--no-video", action="store_true", help="skip the video")
    ap.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                    help="override one setting, e.g. --set plan.N=700 (repeatable)")
    ap.add_argument("--show", action="store_true", help="let the simulator open its figure")
    return ap.parse_args(argv)


def main(argv=None):
    args = parse(argv)
    import matplotlib
    if not args.show:
        matplotlib.use("Agg")
    from core_ddp.allocator import tune_allocator
    from . import config as config_mod
    from .adapter import open_robotarium
    from .experiment import Disturbance, run_session
    from .planner import PlanError, check_settings
    try:
        from quadrotor.config import parse_set
        overrides = parse_set(args.set)
        if args.mode:
            overrides.setdefault("experiment", {})["mode"] = args.mode
        cfg = config_mod.load(args.config, overrides)
        d = cfg.disturbance
        if args.disturbance == "none" or not d.enabled:
            d = replace(d, enabled=False)
        elif args.disturbance == "strong":
            d = replace(d, wheel_scale=tuple(1 + 3 * (s - 1) for s in d.wheel_scale),
                        wheel_bias=tuple(3 * b for b in d.wheel_bias),
                        velocity_noise=tuple(3 * v for v in d.velocity_noise))
        check_settings(cfg)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    tune_allocator()           # fewer page faults per solver iteration (core_ddp/allocator.py)
    offset = np.array(d.pose_offset) if d.enabled else np.zeros(3)
    robot = open_robotarium(np.array(cfg.plan.start) + offset, show_figure=args.show)
    disturbance = Disturbance(d, np.random.default_rng(d.seed)) if d.enabled else None
    t0 = time.perf_counter()
    try:
        logs = run_session(robot, cfg, cfg.experiment.mode, disturbance, out)
    except (PlanError, ValueError) as exc:
        print(f"error: the run did not start or could not go on: {exc}", file=sys.stderr)
        return 1
    robot.finish()
    wall = time.perf_counter() - t0
    write_outputs(out, cfg, d, robot, logs, wall, args)
    return 0


def write_outputs(out, cfg, d, robot, logs, wall, args):
    import matplotlib.pyplot as plt

    from quadrotor import report
    from . import figures
    summary = {"mode": cfg.experiment.mode, "api": type(robot.r).__module__,
               "figure": robot.figure_note or "shown" if robot.axes is not None else
               (robot.figure_note or "off"),
               "disturbance": {"enabled": d.enabled, "wheel_scale": list(d.wheel_scale),
                               "wheel_bias": list(d.wheel_bias),
                               "velocity_noise": list(d.velocity_noise),
                               "pose_offset": list(d.pose_offset), "seed": d.seed},
               "session_wall_time_s": wall}
    first = logs.get("ff") or logs.get("ffb")
    summary["plan_time_s"] = first.plan.plan_time_s
    summary["plan_cost"] = first.plan.cost
    for name, log in logs.items():
        summary[name] = log.summary()
    tag = (f"Disturbance {'on' if d.enabled else 'off'} (wheel scale {list(d.wheel_scale)}, "
           f"bias {list(d.wheel_bias)} rad/s, velocity noise {list(d.velocity_noise)}, seed "
           f"{d.seed}); wheel speeds planned within {cfg.plan.wheel_margin:.0%} of "
           f"12.5 rad/s; {cfg.plan.N} steps of {robot.time_step} s.")
    res = ", ".join(f"{n}: final {summary[n]['final_position_error_m'] * 100:.2f} cm, RMS "
                    f"{summary[n]['rms_tracking_error_m'] * 100:.2f} cm, simulator errors "
                    f"{summary[n]['simulator_errors']}" for n in ("ff", "ffb") if n in logs)
    figs = [
        figures.paths(logs, robot.arena, cfg, f"Planned (dashed) and executed paths in the "
                      f"arena; dotted: the walls and obstacle kept at the robot radius plus "
                      f"clearance. {res}. {tag}"),
        figures.tracking_error(logs, f"Distance between the measured and the planned position. "
                               f"{res}. {tag}"),
        figures.commands(logs, cfg, f"Commanded v, omega and wheel speeds with the limits; "
                         f"feedback corrections are clipped in wheel-speed space. {tag}"),
    ]
    report.save_section(out, "robotarium", "Robotarium", figs, cfg.as_dict())
    for _, fig, _ in figs:
        plt.close(fig)
    if not args.no_video:
        video = args.video or out / "robotarium.gif"
        figures.video(logs, robot.arena, cfg, video)
        summary["video"] = str(video)
        print(f"wrote the video {video}")
    report.update_summary(out, {"robotarium": summary})
    report.build(out)
    print("robotarium:            final error (cm)  heading (rad)  RMS (cm)  max (cm)  sim errors")
    for n in ("ff", "ffb"):
        if n in logs:
            s = summary[n]
            print(f"  {n:<4} {s['final_position_error_m'] * 100:>26.2f} "
                  f"{s['final_heading_error_rad']:>14.3f} {s['rms_tracking_error_m'] * 100:>9.2f} "
                  f"{s['max_tracking_error_m'] * 100:>9.2f}  {s['simulator_errors']}")
    print(f"wrote {out}/: robotarium figures, data files robotarium_*.npz, summary.json, report.pdf")


if __name__ == "__main__":
    sys.exit(main())
