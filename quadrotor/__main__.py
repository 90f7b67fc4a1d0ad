"""python -m quadrotor part1|part2|all [--config FILE] [--out DIR] [--method M] [--show]"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def parse(argv):
    ap = argparse.ArgumentParser(prog="python -m quadrotor",
                                 description="DDP for the quadrotor tasks of the course project.")
    ap.add_argument("task", choices=("part1", "part2", "all"),
                    help="part1: DDP to the goal; part2: recursive MPC vs the plan; all: both")
    ap.add_argument("--config", type=Path, help="TOML file overriding the defaults")
    ap.add_argument("--out", type=Path, default=Path("results"), help="output folder (results/)")
    ap.add_argument("--method", choices=("hybrid", "ddp", "ilqr"),
                    help="core_ddp method (default: part1.method of the config, hybrid)")
    ap.add_argument("--show", action="store_true", help="also open the figures in windows")
    ap.add_argument("--verbose", action="store_true", help="print the solver's iteration table")
    return ap.parse_args(argv)


def main(argv=None):
    args = parse(argv)
    import matplotlib
    if not args.show:
        matplotlib.use("Agg")
    from . import config as config_mod
    try:
        overrides = {"part1": {"method": args.method}} if args.method else None
        cfg = config_mod.load(args.config, overrides)
    except (ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    from .tasks import run_tasks
    try:
        run_tasks(cfg, args.task, args.out, verbose=args.verbose, keep_figures=args.show)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.show:
        import matplotlib.pyplot as plt
        plt.show()
    return 0


if __name__ == "__main__":
    sys.exit(main())
