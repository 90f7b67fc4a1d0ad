"""python -m quadrotor part1|part2|part3|all [--config FILE] [--out DIR] [--method M] [--show]
                     [--barrier B] [--combine C] [--alpha A] [--mpc]"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def parse(argv):
    ap = argparse.ArgumentParser(prog="python -m quadrotor",
                                 description="DDP for the quadrotor tasks of the course project.")
    ap.add_argument("task", choices=("part1", "part2", "part3", "all"),
                    help="part1: DDP to the goal; part2: recursive MPC vs the plan; "
                         "part3: obstacle avoidance with barrier states; all: every part")
    ap.add_argument("--config", type=Path, help="TOML file overriding the defaults")
    ap.add_argument("--out", type=Path, default=Path("results"), help="output folder (results/)")
    ap.add_argument("--method", choices=("hybrid", "ddp", "ilqr"),
                    help="core_ddp method (default: part1.method of the config, hybrid)")
    ap.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                    help="override one setting, e.g. --set part1.N=400 --set model.integrator=rk4 "
                         "(repeatable; applied after --config)")
    ap.add_argument("--show", action="store_true", help="also open the figures in windows")
    ap.add_argument("--verbose", action="store_true", help="print the solver's iteration table")
    p3 = ap.add_argument_group("part 3")
    p3.add_argument("--barrier", choices=("log", "inverse", "log-ratio"),
                    help="barrier function B(h): -log h, 1/h or -log(h/(h+1)) (default inverse)")
    p3.add_argument("--combine", choices=("product", "each"),
                    help="one barrier state on prod h_i, or one per obstacle (default product)")
    p3.add_argument("--alpha", type=float, help="barrier-state cost weight (default 1)")
    p3.add_argument("--mpc", action="store_true", help="also run recursive MPC with barrier states")
    return ap.parse_args(argv)


def main(argv=None):
    args = parse(argv)
    import matplotlib
    if not args.show:
        matplotlib.use("Agg")
    from . import config as config_mod
    try:
        overrides = config_mod.parse_set(args.set)
        if args.method:
            overrides.setdefault("part1", {})["method"] = args.method
        p3 = {k: v for k, v in (("barrier", args.barrier), ("combine", args.combine),
                                ("alpha", args.alpha), ("mpc", args.mpc or None)) if v is not None}
        if p3:
            overrides.setdefault("part3", {}).update(p3)
        cfg = config_mod.load(args.config, overrides)
    except (ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    from core_ddp.allocator import tune_allocator
    from .tasks import run_tasks
    tune_allocator()           # fewer page faults per solver iteration (core_ddp/allocator.py)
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
