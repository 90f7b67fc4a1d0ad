"""python -m robotarium_app [--mode ff|ffb|both] [--config FILE] [--set SECTION.KEY=VALUE ...]
    [--out DIR] [--disturbance default|none|strong] [--video FILE | --no-video] [--show]

Runs the experiments in the installed Robotarium simulator (the registry's
`robotarium-python-simulator`), with local disturbances, and writes the
figures, a video, the data files and a `robotarium` entry in summary.json;
the report.pdf in the same folder gets a Robotarium section.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from appkit import cli

from .config import MODES
from .local import STRENGTHS


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m robotarium_app",
                                 description=__doc__.split("\n\n")[1])
    ap.add_argument("--mode", choices=MODES, help="experiments (default experiment.mode, both)")
    cli.add_common(ap, show_help="let the simulator open its figure")
    ap.add_argument("--disturbance", choices=STRENGTHS, default="default",
                    help="local imperfections: the defaults of [disturbance], none, or 3x "
                         "stronger")
    ap.add_argument("--video", type=Path, help="video file (.gif, or .mp4 with ffmpeg); "
                    "default OUT/robotarium.gif")
    ap.add_argument("--no-video", action="store_true", help="skip the video")
    return ap


def body(args) -> int:
    from dataclasses import replace

    from appkit import results, settings
    from appkit.output import Run

    from . import config, local
    from .experiment import SESSIONS
    from .planner import PlanError, check_settings
    overrides = settings.parse_set(args.set)
    if args.mode:
        overrides.setdefault("experiment", {})["mode"] = args.mode
    cfg = settings.load(config.AppConfig, args.config, overrides)
    cfg = replace(cfg, disturbance=local.disturbance(cfg.disturbance, args.disturbance))
    check_settings(cfg)
    video = None if args.no_video else (args.video or Path("robotarium.gif"))
    if video is not None:
        check_video(video)
    with Run(args.out) as run:
        results.check_existing(run)
        video_path = None if video is None else run.path(
            video.resolve() if args.video else video)            # its folder checked now
        this = {name for name, _ in SESSIONS[cfg.experiment.mode]}
        for name in {name for name, _ in SESSIONS["both"]} - this:
            run.remove(f"robotarium_{name}.npz")                # an earlier run's, not this one's
        if video is None:
            run.remove("robotarium.gif")
        try:
            part = local.run(cfg, show=args.show, video=video_path)
        except PlanError as exc:
            print(f"error: the run did not start or could not go on: {exc}", file=sys.stderr)
            return 1
        if video is not None:
            part.summaries["robotarium"].video = str(args.video or args.out / video)
        results.write(run, [part], args.command, settings.as_dict(cfg))
        run.commit()
    for line in part.lines:
        print(line)
    if video is not None:
        print(f"wrote the video {part.summaries['robotarium'].video}")
    print(f"wrote {args.out}/: robotarium figures, data files robotarium_*.npz, summary.json, "
          f"report.pdf")
    return 0


def check_video(path: Path):
    """A .gif, or an .mp4 where ffmpeg is installed; ValueError naming --video otherwise."""
    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ValueError(f"--video must end in .gif or .mp4, got {str(path)!r}")
    if suffix == ".mp4":
        from matplotlib.animation import FFMpegWriter
        if not FFMpegWriter.isAvailable():
            raise ValueError(f"--video {path}: an .mp4 needs ffmpeg, which is not installed "
                             f"(a .gif needs nothing)")


def main(argv=None) -> int:
    return cli.run(parser(), body, argv)


if __name__ == "__main__":
    sys.exit(main())
