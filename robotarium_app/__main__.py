"""python -m robotarium_app [--mode ff|ffb|both] [--robots M] [--config FILE]
    [--set SECTION.KEY=VALUE ...] [--out DIR] [--disturbance default|none|strong]
    [--video FILE | --no-video] [--show] [--workers N | --scheduler ADDRESS]

Runs the experiments in the installed Robotarium simulator (the registry's
`robotarium-python-simulator`), with local disturbances, and writes the
figures, a video, the data files and a `robotarium` entry in summary.json;
the report.pdf in the same folder gets a Robotarium section. With several
robots (--robots M, or [fleet]) they are planned together (jointly up to four,
by consensus beyond: fleet.planner) and compared with
plans made robot by robot and with the Robotarium's barrier certificates: a
`fleet` entry, fleet_* files and a section of its own.
"""

from __future__ import annotations

from appkit.cli import early_signals

early_signals()      # before the heavy imports below

import argparse
import contextlib
import sys
from pathlib import Path

from appkit import cli

from .local.disturbance import STRENGTHS
from .onboard.config import MODES


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m robotarium_app",
                                 description=__doc__.split("\n\n")[1])
    ap.add_argument("--mode", choices=MODES, help="experiments (default experiment.mode, both)")
    ap.add_argument("--robots", type=int, metavar="M", help="robots planned and run "
                    "together (default fleet.robots, 1), 1 to 20")
    cli.add_common(ap, show_help="let the simulator open its figure")
    ap.add_argument("--disturbance", choices=STRENGTHS, default="default",
                    help="local imperfections: the defaults of [disturbance], none, or 3x "
                         "stronger")
    ap.add_argument("--video", type=Path, help="video file, .mp4 (default OUT/robotarium.mp4) "
                    "or .gif")
    ap.add_argument("--no-video", action="store_true", help="skip the video")
    ap.add_argument("--workers", type=int, metavar="N", help="plan a consensus on a local Dask "
                    "cluster of N worker processes (default: in this process)")
    ap.add_argument("--scheduler", metavar="ADDRESS", help="plan a consensus on the Dask "
                    "cluster at ADDRESS, e.g. tcp://10.0.0.5:8786")
    return ap


def body(args) -> int:
    from dataclasses import replace

    from appkit import fields, results, settings
    from appkit.output import Run

    from .local import run as local_run
    from .local.config import AppConfig
    from .local.disturbance import strength
    from .onboard.planner import PlanError, check_settings
    from .onboard.session import SESSIONS
    overrides = settings.parse_set(args.set)
    if args.mode:
        overrides.setdefault("experiment", {})["mode"] = args.mode
    if args.robots is not None:
        overrides.setdefault("fleet", {})["robots"] = args.robots
    cfg = settings.load(AppConfig, args.config, overrides)
    cfg = replace(cfg, disturbance=strength(cfg.disturbance, args.disturbance))
    f = check_settings(cfg)
    local_run.check(cfg)
    if f.warning:
        print(f"warning: {f.warning}")
    prefix = local_run.key(f.M)
    video = None if args.no_video else video_name(args.video, args.out, prefix)
    with Run(args.out) as run:
        results.check_existing(run)
        if video is not None:
            run.path(video)                                       # its folder checked now
        this = {name for name, _ in SESSIONS[cfg.experiment.mode]}
        for name in {name for name, _ in SESSIONS["both"]} - this:
            run.remove(f"{prefix}_{name}.npz")                  # an earlier run's, not this one's
        for old in (f"{prefix}.gif", f"{prefix}.mp4"):
            if old != video:
                run.remove(old)
        try:
            with planning(args) as executor:
                part = local_run.run(cfg, show=args.show, video=video, executor=executor)
        except PlanError as exc:
            print(f"error: the run did not start or could not go on: {exc}", file=sys.stderr)
            return 1
        results.write(run, [part], args.command, fields.as_dict(cfg),
                      report_config=cfg.report, say=print)
        run.commit()
    for line in part.lines:
        print(line)
    print(f"wrote {args.out}/: {prefix} figures, data files {prefix}_*.npz, summary.json, "
          f"report.pdf")
    if results.cover_note(args.out):
        print(results.cover_note(args.out))
    for line in part.errors:
        print(f"error: {line}", file=sys.stderr)
    return 1 if part.errors else 0


@contextlib.contextmanager
def planning(args):
    """Where a consensus plans its robots: this process, or a Dask cluster (--workers,
    --scheduler), opened for the session and closed after it."""
    from core_ddp.consensus import in_process
    if args.workers is None and args.scheduler is None:
        yield in_process
        return
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers must be at least 1, got {args.workers}")
    from appkit.cluster import cluster, executor
    try:
        with cluster(args.workers, args.scheduler) as client:
            yield executor(client)
    except OSError as exc:                     # the scheduler did not answer
        raise ValueError(f"--scheduler {args.scheduler}: {exc}") from None


def video_name(video: Path | None, out: Path, prefix="robotarium") -> str:
    """The video's name for the run: relative to the output folder when inside it (the
    default, robotarium.mp4 or fleet.mp4), else absolute; ValueError naming --video for a
    bad suffix."""
    if video is None:
        return f"{prefix}.mp4"
    from appkit.video import check_path
    try:
        check_path(video)
    except ValueError:
        raise ValueError(f"--video must end in .mp4 or .gif, got {str(video)!r}") from None
    path = video.resolve()
    try:
        return str(path.relative_to(out.resolve()))
    except ValueError:
        return str(path)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["sweep"]:                 # a robustness sweep: appkit/sweep.py
        from appkit import sweep
        return sweep.main(argv[1:], "robotarium_app.local.sweep_task", "python -m robotarium_app")
    return cli.run(parser(), body, argv)


if __name__ == "__main__":
    sys.exit(cli.entry(main))
